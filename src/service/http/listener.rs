//! The accept loop: hyper connections with a header read timeout that answers a slow first
//! request with `408` problem+json (hyper alone would just close), the peer address for the
//! rate limiter, a [`FastPath`] asked first for each request, and graceful shutdown
//! (in-flight requests finish).

use crate::service::http::problem::PROBLEM_JSON;
use axum::Router;
use axum::extract::ConnectInfo;
use hyper::body::Incoming;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use hyper_util::server::graceful::GracefulShutdown;
use std::net::SocketAddr;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tower::ServiceExt;

/// A path that answers some requests from memory before the application sees them (the
/// power-up read every unit makes), or leaves them to it by answering `None` — for anything
/// it cannot answer exactly as the application would.
pub trait FastPath: Send + Sync + 'static {
    fn answer(
        &self,
        peer: SocketAddr,
        req: &hyper::Request<Incoming>,
    ) -> Option<axum::response::Response>;
}

/// The service a connection runs: the fast path first, then the application.
#[derive(Clone)]
struct Front {
    fast: std::sync::Arc<dyn FastPath>,
    app: Router,
    peer: SocketAddr,
}

impl tower::Service<hyper::Request<Incoming>> for Front {
    type Response = axum::response::Response;
    type Error = std::convert::Infallible;
    type Future = futures_util::future::Either<
        std::future::Ready<Result<Self::Response, Self::Error>>,
        tower::util::Oneshot<Router, hyper::Request<Incoming>>,
    >;

    fn poll_ready(&mut self, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        // The router is always ready; each call takes its own clone.
        Poll::Ready(Ok(()))
    }

    fn call(&mut self, mut req: hyper::Request<Incoming>) -> Self::Future {
        if let Some(answer) = self.fast.answer(self.peer, &req) {
            return futures_util::future::Either::Left(std::future::ready(Ok(answer)));
        }
        req.extensions_mut().insert(ConnectInfo(self.peer));
        futures_util::future::Either::Right(self.app.clone().oneshot(req))
    }
}

/// The most header bytes read ahead before hyper takes over (hyper enforces its own limit).
const HEAD_READ_AHEAD: usize = 64 * 1024;

/// A stream whose first bytes were already read (the head read ahead), then the socket.
struct Prefixed {
    prefix: Vec<u8>,
    at: usize,
    inner: TcpStream,
}

impl AsyncRead for Prefixed {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        if self.at < self.prefix.len() {
            let n = (self.prefix.len() - self.at).min(buf.remaining());
            let at = self.at;
            buf.put_slice(&self.prefix[at..at + n]);
            self.at += n;
            return Poll::Ready(Ok(()));
        }
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for Prefixed {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Reads until the end of the first request head (or EOF, or the read-ahead cap).
async fn read_head(stream: &mut TcpStream) -> std::io::Result<Vec<u8>> {
    let mut head = Vec::with_capacity(1024);
    let mut chunk = [0u8; 4096];
    while head.len() < HEAD_READ_AHEAD {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&chunk[..n]);
        if memchr::memmem::find(&head, b"\r\n\r\n").is_some() {
            break;
        }
    }
    Ok(head)
}

/// The answer to a client too slow to send its request head.
async fn answer_slow_client(mut stream: TcpStream, timeout: Duration) {
    let body = format!(
        "{{\"type\":\"urn:recal:problem:header-timeout\",\"title\":\"Request Timeout\",\"status\":408,\"detail\":\"the request head did not arrive within {} s\"}}",
        timeout.as_secs_f64()
    );
    let response = format!(
        "HTTP/1.1 408 Request Timeout\r\ncontent-type: {PROBLEM_JSON}\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = stream.write_all(response.as_bytes()).await;
    let _ = stream.shutdown().await;
}

/// Serves `app` on `listener` until `stop` turns true, then lets connections finish.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    fast: std::sync::Arc<dyn FastPath>,
    header_timeout: Duration,
    mut stop: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let graceful = GracefulShutdown::new();
    loop {
        let (mut stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            r = stop.changed() => {
                if r.is_err() || *stop.borrow() { break } else { continue }
            }
        };
        let _ = stream.set_nodelay(true);
        let front = Front {
            fast: fast.clone(),
            app: app.clone(),
            peer,
        };
        let watcher = graceful.watcher();
        tokio::spawn(async move {
            let head = match tokio::time::timeout(header_timeout, read_head(&mut stream)).await {
                Ok(Ok(h)) if !h.is_empty() => h,
                Ok(_) => return,
                Err(_) => return answer_slow_client(stream, header_timeout).await,
            };
            let io = TokioIo::new(Prefixed {
                prefix: head,
                at: 0,
                inner: stream,
            });
            let svc = hyper_util::service::TowerToHyperService::new(front);
            let mut builder = auto::Builder::new(TokioExecutor::new());
            builder
                .http1()
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout);
            let conn = builder.serve_connection_with_upgrades(io, svc);
            if let Err(e) = watcher.watch(conn.into_owned()).await {
                tracing::debug!(error = %e, %peer, "connection ended with an error");
            }
        });
    }
    drop(listener);
    graceful.shutdown().await;
    Ok(())
}

/// The peer address type the rate limiter reads.
pub type Peer = ConnectInfo<SocketAddr>;

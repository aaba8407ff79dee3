//! `recal bare-server`: a bare axum handler answering a fixed body of N bytes, the yardstick
//! of the power-up benchmark (`scripts/bench-service`). Not part of the product's API.

use anyhow::Result;
use std::net::SocketAddr;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct BareArgs {
    #[arg(long, default_value = "127.0.0.1:8090")]
    bind: SocketAddr,
    /// Size of the body every request gets [bytes].
    #[arg(long, default_value_t = 600)]
    body_bytes: usize,
}

pub fn run(a: BareArgs) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let body = bytes::Bytes::from(vec![b'x'; a.body_bytes]);
        let app = axum::Router::new().fallback(move || {
            let b = body.clone();
            async move { ([(axum::http::header::CONTENT_TYPE, "application/json")], b) }
        });
        let listener = tokio::net::TcpListener::bind(a.bind).await?;
        println!("bare server on http://{}", listener.local_addr()?);
        axum::serve(listener, app).await?;
        anyhow::Ok(())
    })?;
    Ok(ExitCode::SUCCESS)
}

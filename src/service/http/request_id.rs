//! Request ids: every request carries one (`x-request-id`, the client's own when it sent one),
//! in its log span and in its answer.

use axum::http::HeaderValue;
use tower_http::request_id::{MakeRequestId, RequestId};

/// Request ids: UUIDs (RFC 9562 version 8, the vendor-specific layout) made of a random
/// 64-bit prefix per process and a counter — unique across restarts for all practical
/// purposes, and without the random read per request a version 4 UUID costs (a `getrandom`
/// call each, measurable on the power-up path).
#[derive(Clone)]
pub struct RequestIds {
    prefix: u64,
    next: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl RequestIds {
    pub fn new() -> Self {
        Self {
            prefix: u64::from_le_bytes(crate::secret::random_bytes::<8>()),
            next: std::sync::Arc::default(),
        }
    }

    /// The `n`-th id: the prefix with the version nibble 8, the counter with the variant
    /// bits `10` (so the counter has 62 bits). Written digit by digit: the formatting
    /// machinery was a measurable share of the power-up read.
    fn id_bytes(&self, n: u64) -> [u8; 36] {
        const HEX: &[u8; 16] = b"0123456789abcdef";
        let hi = (self.prefix & !0xf000) | 0x8000;
        let lo = (n & !(0b11 << 62)) | (0b10 << 62);
        let mut out = [b'-'; 36];
        let digits = (0..16)
            .map(|i| (hi >> (60 - 4 * i)) & 0xf)
            .chain((0..16).map(|i| (lo >> (60 - 4 * i)) & 0xf));
        // 8-4-4-4-12: the dashes at 8, 13, 18 and 23.
        let places = (0..36).filter(|i| ![8, 13, 18, 23].contains(i));
        for (at, d) in places.zip(digits) {
            // A nibble: always an index of `HEX`.
            out[at] = HEX[usize::try_from(d).unwrap_or(0)];
        }
        out
    }

    #[cfg(test)]
    fn id(&self, n: u64) -> String {
        String::from_utf8_lossy(&self.id_bytes(n)).into_owned()
    }

    /// The next id, as the header it is sent in.
    pub fn next_header(&self) -> Option<HeaderValue> {
        let n = self.next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        HeaderValue::from_bytes(&self.id_bytes(n)).ok()
    }
}

impl MakeRequestId for RequestIds {
    fn make_request_id<B>(&mut self, _: &axum::http::Request<B>) -> Option<RequestId> {
        self.next_header().map(RequestId::new)
    }
}

impl Default for RequestIds {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn request_ids_are_version_8_uuids_that_differ_in_the_counter() {
        let ids = super::RequestIds {
            prefix: u64::MAX,
            next: std::sync::Arc::default(),
        };
        let (a, b) = (ids.id(0), ids.id(1));
        assert_eq!(a, "ffffffff-ffff-8fff-8000-000000000000");
        assert_eq!(b, "ffffffff-ffff-8fff-8000-000000000001");
        let last = ids.id(u64::MAX);
        assert_eq!(last, "ffffffff-ffff-8fff-bfff-ffffffffffff");
        // Digit by digit as `format!` writes the same fields.
        let ids = super::RequestIds {
            prefix: 0x0123_4567_89ab_cdef,
            next: std::sync::Arc::default(),
        };
        let n = 0x3fed_cba9_8765_4321_u64;
        let (hi, lo) = (0x0123_4567_89ab_8def_u64, n | (0b10 << 62));
        let formatted = format!(
            "{:08x}-{:04x}-{:04x}-{:04x}-{:012x}",
            hi >> 32,
            (hi >> 16) & 0xffff,
            hi & 0xffff,
            lo >> 48,
            lo & 0xffff_ffff_ffff
        );
        assert_eq!(ids.id(n), formatted);
        assert_eq!(formatted, "01234567-89ab-8def-bfed-cba987654321");
    }
}

//! HTTP plumbing every route shares: problem+json errors, extractors whose rejections are
//! problems, paging and CSV helpers, admission limits, request ids, and the accept loop (with
//! its hook for a path that answers before the application: the power-up read's).

pub mod extract;
pub mod limits;
pub mod listener;
pub mod page;
pub mod problem;
pub mod request_id;

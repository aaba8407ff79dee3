//! HTTP plumbing every route shares: problem+json errors, extractors whose rejections are
//! problems, paging and CSV helpers, admission limits, and the accept loop.

pub mod extract;
pub mod limits;
pub mod listener;
pub mod page;
pub mod problem;

//! The dashboard: server-rendered pages for maintenance engineers, their forms, sign-in.

pub mod pages;
pub mod sign_in;

//! The dashboard: server-rendered pages for maintenance engineers (`maud` templates, which
//! escape every value they splice), their forms, sign-in.

pub mod calibration;
pub mod forms;
pub mod layout;
pub mod pages;
pub mod sign_in;
pub mod worklist;

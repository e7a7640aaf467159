//! What crosses process boundaries: the fixed-layout (`#[repr(C)]`) samples, one definition
//! shared by every process and by outside clients, each with its schema (field table).

pub mod json;
pub mod samples;
pub mod schema;

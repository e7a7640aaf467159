//! What crosses process boundaries: the fixed-layout (`#[repr(C)]`) samples, one definition
//! shared by every process and by outside clients.

pub mod samples;

//! HMAAC wire layer (work in progress: layout section written with the codec).
pub mod config;
pub mod dialect;
pub mod link;

//! The generated MAVLink bindings: every message of common.xml plus the HMAAC messages, as one
//! `MavMessage` enum (`dialect::hmaac::MavMessage`). Code outside `msg` reaches wire types only
//! through [`crate::codec`] and the typed messages; this module is public for the autopilot link,
//! which speaks plain common messages.

#![allow(
    missing_docs,
    missing_debug_implementations,
    unused_imports,
    unused_qualifications,
    deprecated,
    non_camel_case_types,
    clippy::all,
    clippy::pedantic
)]

include!(concat!(env!("OUT_DIR"), "/mod.rs"));

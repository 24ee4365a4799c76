//! The PX4-like autopilot around the controller: flight modes, the commander state machine,
//! parameters, the battery model and the geodesy of the local frame. Pure code; the MAVLink
//! adapter is [`crate::endpoint`].

pub mod battery;
pub mod commander;
pub mod geo;
pub mod modes;
pub mod params;

//! The search task shared by every process: the area grid and explored map, the observation
//! layout and its builder, action scaling, reward terms and metrics. Pure: no I/O.
//!
//! # Layout
//!
//! Empty for now: the world/task issue fills it. The wire form of the observation (layout
//! version 1, packed grid) is already fixed in `msg` (`msg::onboard_to_ground::Observation`,
//! `msg::grid::PackedGrid`); this crate will build it from the world and the UAV's own map.

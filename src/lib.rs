//! Harness for the workspace's end-to-end and interop tests, and the library behind the
//! `hmaac-frames` tool.
//!
//! # Layout
//!
//! - [`wire_json`]: a JSON view of HMAAC wire messages with the XML field names, the format the
//!   pymavlink interop tests compare against (`msg.to_dict()` on the Python side).
//! - [`fuzzing`]: the fuzz harnesses (issue 16), one function per `fuzz/` target, which
//!   `tests/fuzz_corpus.rs` replays the committed corpus through.
//! - [`ports`]: free-port probes and the build directory, for tests that start real processes.
//! - [`sample`]: seeded random valid HMAAC messages, drawn from `msg::strategies` so the tool and
//!   the property tests share one definition of "valid".
//!
//! `src/bin/hmaac-frames.rs` wraps both in a CLI; `tests/` holds the Rust end-to-end tests and
//! `tests/interop/` the Python ones.

pub mod fuzzing;
pub mod ports;
pub mod sample;
pub mod wire_json;

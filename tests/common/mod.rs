//! Pieces the onboard-against-sitl tests share: a child process killed on drop, the scripted
//! eastward pilot, and the runtime parameters of a 5 m take-off.

#![allow(dead_code)]

use std::process::Child;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use msg::ids::VehicleId;
use onboard::runtime::{Decision, DecisionInput, OnShutdown, Pilot, RuntimeParams};
use onboard::safety::RawSafetyConfig;
use onboard::startup::StartupParams;

/// A child process killed and reaped on drop.
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Flies east at 2 m/s and records the position it saw at each decision.
pub struct East(pub Arc<Mutex<Vec<[f64; 3]>>>);

impl Pilot for East {
    fn decide(&mut self, input: &DecisionInput<'_>) -> Decision {
        self.0.lock().unwrap().push(input.position_ned_m);
        Decision {
            request: [0.0, 2.0, 0.0],
            upload: None,
        }
    }
}

/// Vehicle 0, default safety, a 5 m take-off, one decision per second, land on shutdown.
pub fn params() -> RuntimeParams {
    RuntimeParams {
        vehicle: VehicleId::new(0).unwrap(),
        safety: msg::config::Validate::validate(RawSafetyConfig::default()).unwrap(),
        startup: StartupParams {
            takeoff_alt_m: 5.0,
            ..StartupParams::default()
        },
        decision_period: Duration::from_secs(1),
        on_shutdown: OnShutdown::Land,
    }
}

/// Asserts the eastward flight: OFFBOARD reached, at least 8 decisions, more than 4 m east, at
/// the take-off height.
pub fn assert_flew_east(summary: &onboard::runtime::RunSummary, seen: &[[f64; 3]]) {
    assert!(summary.reached_offboard, "{summary:?}");
    assert!(summary.decisions >= 8, "{summary:?}");
    let (first, last) = (seen[1], seen[seen.len() - 1]);
    assert!(last[1] - first[1] > 4.0, "flew east: {first:?} -> {last:?}");
    assert!(
        (-last[2] - 5.0).abs() < 0.6,
        "at the take-off height: {last:?}"
    );
}

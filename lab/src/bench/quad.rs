//! The `quad` bench: `sitl`'s quadrotor physics (RK4 at 1 kHz) with the full PX4 cascade every
//! step, for a fleet of vehicles flying a search-like mission, on one thread; and the same model
//! in NumPy (`lab/bench/quad_numpy.py`), run as a child process, for comparison.
//!
//! # Mission
//!
//! The same in `quad_numpy.py` (keep the two in step; the parity test
//! `tests/interop/test_quad_baseline.py` compares their trajectories). Vehicle `i` starts on the
//! ground at north `5 (i mod 10)` m, east `5 (i div 10)` m, heading 0, motors stopped. For the
//! first [`TAKEOFF_STEPS`] (4 s) it takes off to [`ALTITUDE_M`] holding its home position, with
//! the heading of leg 0. From then on every simulated second `k` starts a new leg: a horizontal
//! velocity of `1 + 4 u1` m/s towards the heading `2 pi u2 - pi` at 10 m altitude, nose first,
//! where `(u1, u2)` come from a SplitMix64 hash of `(i, k)`. So every vehicle flies its own
//! path, with a setpoint step every second, and nothing is trivially identical.
//!
//! # Timing
//!
//! One model ([`Quadrotor`] holds no state) steps every vehicle's [`State`], each with its own
//! [`Controller`]; one tick per vehicle is `controller.update` then `quad.step`. A warm-up of a
//! quarter of the measured window, then whole chunks of [`CHUNK_STEPS`] fleet steps until the
//! window has passed, timed with [`Instant`]. The figure is vehicle-steps (vehicles x physics
//! steps) per wall-clock second. The NumPy script times itself the same way.
//!
//! # Trace
//!
//! [`trace`] (the hidden `lab bench --only quad --trace-json STEPS`) runs the mission for
//! `STEPS` physics steps and returns every vehicle's state and motor commands after every
//! [`TRACE_EVERY`]-th step (and after the last), in the format `quad_numpy.py --trace STEPS`
//! prints.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use nalgebra::{Vector2, Vector3};
use serde_json::{Value, json};
use sitl::control::{ControlParams, Controller, Setpoint};
use sitl::dynamics::{DynamicsParams, MotorCommands, Quadrotor, State};

/// Physics steps of the take-off phase.
pub const TAKEOFF_STEPS: u64 = 4000;
/// Physics steps per velocity leg (one simulated second at 1 kHz).
pub const LEG_STEPS: u64 = 1000;
/// Mission altitude, m.
pub const ALTITUDE_M: f64 = 10.0;
/// Spacing of the home grid, m.
pub const GRID_M: f64 = 5.0;
/// Homes per grid row.
pub const GRID_COLUMNS: usize = 10;
/// Key of the mission hash.
pub const MISSION_SEED: u64 = 0x005E_ED0F_1415;
/// Fleet steps between two clock reads while timing.
pub const CHUNK_STEPS: u64 = 50;
/// A trace keeps every this many steps.
pub const TRACE_EVERY: u64 = 10;

/// SplitMix64 (Steele, Lea, Flood 2014).
fn splitmix64(x: u64) -> u64 {
    let x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let z = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `(speed m/s, heading rad)` of vehicle `vehicle` in leg `k`.
pub fn leg(vehicle: usize, k: u64) -> (f64, f64) {
    let key = MISSION_SEED
        ^ (vehicle as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ k.wrapping_mul(0xD1B5_4A32_D192_ED03);
    let a = splitmix64(key);
    let b = splitmix64(a);
    let unit = |x: u64| (x >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    (
        1.0 + 4.0 * unit(a),
        std::f64::consts::TAU * unit(b) - std::f64::consts::PI,
    )
}

/// Home of vehicle `vehicle`: (north, east), m.
pub fn home(vehicle: usize) -> (f64, f64) {
    (
        GRID_M * (vehicle % GRID_COLUMNS) as f64,
        GRID_M * (vehicle / GRID_COLUMNS) as f64,
    )
}

/// The mission's setpoint for `vehicle` from physics step `step` on (it changes only when
/// `step` is a multiple of [`LEG_STEPS`]).
pub fn setpoint(vehicle: usize, step: u64) -> Setpoint {
    if step < TAKEOFF_STEPS {
        let (_, heading) = leg(vehicle, 0);
        let (n, e) = home(vehicle);
        Setpoint::position(Vector3::new(n, e, -ALTITUDE_M)).with_yaw(heading)
    } else {
        let (speed, heading) = leg(vehicle, step / LEG_STEPS);
        let v = Vector2::new(speed * heading.cos(), speed * heading.sin());
        Setpoint::velocity_xy_at_z(v, -ALTITUDE_M).with_yaw(heading)
    }
}

/// One vehicle: its state, its controller, its current setpoint and last commands.
#[derive(Debug, Clone)]
struct Vehicle {
    state: State,
    controller: Controller,
    setpoint: Setpoint,
    commands: MotorCommands,
}

/// The fleet flying the mission.
#[derive(Debug, Clone)]
pub struct Fleet {
    quad: Quadrotor,
    vehicles: Vec<Vehicle>,
    step: u64,
}

impl Fleet {
    /// `n` vehicles on the ground at their homes, Iris dynamics, PX4 default gains.
    pub fn new(n: usize) -> Result<Self> {
        let dynamics = DynamicsParams::default();
        let controller = Controller::new(&ControlParams::default(), &dynamics)
            .context("building the Iris controller")?;
        let vehicles = (0..n)
            .map(|i| {
                let (north, east) = home(i);
                Vehicle {
                    state: State::on_ground(north, east, 0.0),
                    controller: controller.clone(),
                    setpoint: setpoint(i, 0),
                    commands: MotorCommands::OFF,
                }
            })
            .collect();
        Ok(Self {
            quad: Quadrotor::new(dynamics),
            vehicles,
            step: 0,
        })
    }

    /// Physics steps done so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Advances every vehicle by `steps` physics steps: controller then RK4 step, each step.
    pub fn advance(&mut self, steps: u64) {
        for _ in 0..steps {
            if self.step.is_multiple_of(LEG_STEPS) {
                for (i, v) in self.vehicles.iter_mut().enumerate() {
                    v.setpoint = setpoint(i, self.step);
                }
            }
            for v in &mut self.vehicles {
                v.commands = v.controller.update(&v.state, &v.setpoint);
                black_box(self.quad.step(&mut v.state, &v.commands));
            }
            self.step += 1;
        }
        black_box(&mut self.vehicles);
    }

    /// The index of the first vehicle whose state is not finite, if any.
    pub fn first_non_finite(&self) -> Option<usize> {
        self.vehicles.iter().position(|v| !v.state.is_finite())
    }

    /// Mean altitude of the fleet, m.
    pub fn mean_altitude_m(&self) -> f64 {
        let sum: f64 = self.vehicles.iter().map(|v| v.state.altitude_m()).sum();
        sum / self.vehicles.len().max(1) as f64
    }
}

/// What the Rust side measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Vehicles in the fleet.
    pub vehicles: usize,
    /// Vehicle-steps per wall-clock second over the measured window.
    pub vehicle_steps_per_s: f64,
    /// Length of the measured window, s.
    pub measured_s: f64,
    /// Physics steps in the measured window.
    pub measured_steps: u64,
    /// Simulated time at the end (warm-up included), s.
    pub simulated_s: f64,
    /// Mean altitude at the end, m.
    pub final_mean_altitude_m: f64,
}

/// Runs the mission for `vehicles` vehicles: a warm-up of `seconds / 4`, then at least `seconds`
/// of measured wall time. Fails if a state is not finite at the end.
pub fn measure(vehicles: usize, seconds: f64) -> Result<Measurement> {
    let mut fleet = Fleet::new(vehicles)?;
    let warmup = Duration::from_secs_f64(seconds / 4.0);
    let window = Duration::from_secs_f64(seconds);
    let start = Instant::now();
    while start.elapsed() < warmup {
        fleet.advance(CHUNK_STEPS);
    }
    let warm_steps = fleet.steps();
    let start = Instant::now();
    let elapsed = loop {
        fleet.advance(CHUNK_STEPS);
        let elapsed = start.elapsed();
        if elapsed >= window {
            break elapsed;
        }
    };
    if let Some(i) = fleet.first_non_finite() {
        bail!("quad bench: vehicle {i} ended with a non-finite state");
    }
    let measured_steps = fleet.steps() - warm_steps;
    let measured_s = elapsed.as_secs_f64();
    Ok(Measurement {
        vehicles,
        vehicle_steps_per_s: (vehicles as u64 * measured_steps) as f64 / measured_s,
        measured_s,
        measured_steps,
        simulated_s: fleet.steps() as f64 * fleet.quad.params().dt_s,
        final_mean_altitude_m: fleet.mean_altitude_m(),
    })
}

/// Column names of a trace row.
pub const TRACE_COLUMNS: [&str; 24] = [
    "step", "vehicle", "px", "py", "pz", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy",
    "wz", "r0", "r1", "r2", "r3", "landed", "u0", "u1", "u2", "u3",
];

/// The mission's trajectory for `vehicles` vehicles over `steps` physics steps (see the module
/// doc), as the JSON object `quad_numpy.py --trace` prints.
pub fn trace(vehicles: usize, steps: u64) -> Result<Value> {
    let mut fleet = Fleet::new(vehicles)?;
    let mut rows = Vec::new();
    while fleet.steps() < steps {
        fleet.advance(1);
        let s = fleet.steps();
        if s.is_multiple_of(TRACE_EVERY) || s == steps {
            for (i, v) in fleet.vehicles.iter().enumerate() {
                let mut row = Vec::with_capacity(TRACE_COLUMNS.len());
                row.push(s as f64);
                row.push(i as f64);
                row.extend(v.state.to_array());
                row.push(if v.state.landed { 1.0 } else { 0.0 });
                row.extend(v.commands.0);
                rows.push(row);
            }
        }
    }
    Ok(json!({
        "physics_hz": (1.0 / fleet.quad.params().dt_s).round(),
        "vehicles": vehicles,
        "steps": steps,
        "every": TRACE_EVERY,
        "columns": TRACE_COLUMNS,
        "trace": rows,
    }))
}

/// What the NumPy baseline printed, or why there is no figure.
#[derive(Debug, Clone, PartialEq)]
pub struct NumpyOutcome {
    /// The interpreter asked for.
    pub python: String,
    /// `numpy_quad_vehicle_steps_per_s`, or the reason it is missing.
    pub result: Result<f64, String>,
    /// The script's whole JSON object, when it printed one.
    pub details: Option<serde_json::Map<String, Value>>,
}

/// Runs `quad_numpy.py` with `python` for the same fleet size and window. Never fails: a missing
/// interpreter, a missing numpy or a broken script becomes an `Err` reason.
pub fn numpy(python: &Path, script: &Path, vehicles: usize, seconds: f64) -> NumpyOutcome {
    let result = run_numpy(python, script, vehicles, seconds);
    let (result, details) = match result {
        Ok((figure, object)) => (Ok(figure), Some(object)),
        Err(reason) => (Err(reason), None),
    };
    NumpyOutcome {
        python: python.display().to_string(),
        result,
        details,
    }
}

fn run_numpy(
    python: &Path,
    script: &Path,
    vehicles: usize,
    seconds: f64,
) -> Result<(f64, serde_json::Map<String, Value>), String> {
    const KEY: &str = "numpy_quad_vehicle_steps_per_s";
    let args = [
        "--vehicles".to_owned(),
        vehicles.to_string(),
        "--seconds".to_owned(),
        seconds.to_string(),
    ];
    let object = super::python::run_json(python, script, &args, None, &[KEY]).result?;
    let figure = object
        .get(KEY)
        .and_then(Value::as_f64)
        .ok_or_else(|| format!("{} printed no positive {KEY}", script.display()))?;
    Ok((figure, object))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legs_differ_between_vehicles_and_seconds_and_stay_in_range() {
        let mut seen = Vec::new();
        for i in 0..20 {
            for k in 0..20 {
                let (speed, heading) = leg(i, k);
                assert!((1.0..5.0).contains(&speed), "{speed}");
                assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&heading));
                seen.push((speed.to_bits(), heading.to_bits()));
            }
        }
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), 400);
    }

    #[test]
    fn the_fleet_takes_off_and_flies_its_legs() {
        let mut fleet = Fleet::new(3).expect("fleet");
        fleet.advance(TAKEOFF_STEPS + 2 * LEG_STEPS);
        assert!(fleet.first_non_finite().is_none());
        for v in &fleet.vehicles {
            assert!(!v.state.landed);
            assert!(
                (v.state.altitude_m() - ALTITUDE_M).abs() < 1.0,
                "{:?}",
                v.state
            );
        }
        let trace = trace(2, 25).expect("trace");
        // Steps 10, 20 and the last (25), two vehicles each.
        assert_eq!(trace["trace"].as_array().map(Vec::len), Some(6));
    }
}

//! `lab bench --scaling --out DIR`: how each cost grows with the work, measured point by point
//! in one invocation, written as `DIR/scaling.csv` (`curve,n,cost,unit`) and one log-log PNG
//! per curve (`DIR/scaling_<curve>.png`, log10 N against log10 cost) whose legend gives the
//! exponent fitted by least squares on the log-log points from each curve's `fit_from` on
//! (below it fixed overheads, or the small-team code path, hide the growth).
//!
//! The curves (each point the median of [`REPS`] timed repetitions):
//!
//! - `world_env_step`: the kinematic search world's env-step (the random walk's actions,
//!   `World::step`, every UAV's observation; [`super::world`]) vs N, 1 to 200, us per env-step.
//! - `contacts_all_pairs` and `contacts_grid`: finding the UAV-UAV contacts of N vehicles spread
//!   over the default area, 8 to 1000, us per call: the all-pairs loop the world used before and
//!   the spatial hash it uses from [`world::collisions::GRID_FROM`] vehicles (the before/after of
//!   the quadratic term; the world's sensing got the same treatment, see `World::sense`).
//! - `cp_decision`: the CP's decision for N UAVs (`HmaacCoordinator::coordinate`, the embedded
//!   groundstation config, the `set` mu_h), 1 to 200, us per decision step.
//! - `sitl_physics`: the quadrotor physics with the PX4 cascade ([`super::quad`]) for a fleet of
//!   1 to 1000 vehicles, us per 1 kHz tick of the whole fleet.
//! - `train_step`: HMAAC training with the config's learner ([`super::train`]) vs N, 1 to 16,
//!   us per team step (wall time of an episode over its steps, after a first untimed episode).

use std::fmt::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use groundstation::runtime::Coordinator;
use msg::ids::VehicleId;
use msg::onboard_to_ground::Observation;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use world::collisions::{ContactGrid, for_each_contact};
use world::motion::VehicleState;

use super::Options;

/// Timed repetitions per point (the point is their median).
pub const REPS: usize = 3;

/// One measured curve.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Short name (CSV `curve`, PNG file name).
    pub name: &'static str,
    /// What is measured, for the chart's title.
    pub title: &'static str,
    /// What N counts.
    pub n_label: &'static str,
    /// The cost's unit.
    pub unit: &'static str,
    /// `(n, cost)`, in n order.
    pub points: Vec<(f64, f64)>,
    /// The exponent is fitted on the points with `n >= fit_from` (where the cost's growth
    /// shows: past the fixed overheads, and for the contacts past the switch to the spatial
    /// hash).
    pub fit_from: f64,
}

impl Curve {
    /// An empty curve of costs in us.
    fn new(name: &'static str, title: &'static str, n_label: &'static str, fit_from: f64) -> Self {
        Self {
            name,
            title,
            n_label,
            unit: "us",
            points: Vec::new(),
            fit_from,
        }
    }

    /// The log-log least-squares slope over the points with `n >= fit_from` (`None` with fewer
    /// than two such points).
    pub fn exponent(&self) -> Option<f64> {
        fit_exponent(&self.points, self.fit_from)
    }
}

/// The slope of `ln cost = a + b ln n` by least squares over the points with `n >= from` and a
/// positive finite cost.
pub fn fit_exponent(points: &[(f64, f64)], from: f64) -> Option<f64> {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .filter(|(n, c)| *n >= from && *c > 0.0 && c.is_finite())
        .map(|(n, c)| (n.ln(), c.ln()))
        .collect();
    if logs.len() < 2 {
        return None;
    }
    let k = logs.len() as f64;
    let (mx, my) = (
        logs.iter().map(|p| p.0).sum::<f64>() / k,
        logs.iter().map(|p| p.1).sum::<f64>() / k,
    );
    let sxx: f64 = logs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = logs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The median over [`REPS`] of `one()`.
fn point(mut one: impl FnMut() -> Result<f64>) -> Result<f64> {
    let mut v = Vec::with_capacity(REPS);
    for _ in 0..REPS {
        v.push(one()?);
    }
    Ok(median(v))
}

/// Runs `f` until `window` has passed (at least once); the mean wall time per call, us.
fn time_per_call(window: Duration, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut calls = 0u64;
    while calls == 0 || start.elapsed() < window {
        f();
        calls += 1;
    }
    start.elapsed().as_secs_f64() * 1e6 / calls as f64
}

/// The median over [`REPS`] of `find`'s mean time per call on `vehicles`, us.
fn time_finder(
    window: Duration,
    vehicles: &[VehicleState],
    mut find: impl FnMut(&[VehicleState]) -> u32,
) -> Result<f64> {
    point(|| {
        Ok(time_per_call(window, || {
            std::hint::black_box(find(std::hint::black_box(vehicles)));
        }))
    })
}

/// Measures every curve; `seconds` is each repetition's window for the fast curves.
pub fn measure(options: &Options, mut progress: impl FnMut(&str)) -> Result<Vec<Curve>> {
    let window = options.seconds.max(0.05);
    let mut curves = Vec::new();

    let mut world = Curve::new(
        "world_env_step",
        "Kinematic world env-step (step + every observation)",
        "UAVs",
        32.0,
    );
    for n in [1usize, 2, 4, 8, 16, 32, 64, 128, 200] {
        progress(&format!("world env-step, N = {n}"));
        let cost = point(|| {
            let m = super::world::measure(&options.world, &options.task, n, window)?;
            Ok(1e6 / m.env_steps_per_s)
        })?;
        world.points.push((n as f64, cost));
    }
    curves.push(world);

    let spec = options.task.area;
    let radius = options.world.collision_radius_m;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut all_pairs = Curve::new(
        "contacts_all_pairs",
        "UAV-UAV contacts, all pairs (before)",
        "UAVs",
        128.0,
    );
    let mut grid_curve = Curve::new(
        "contacts_grid",
        "UAV-UAV contacts, spatial hash (after)",
        "UAVs",
        128.0,
    );
    let mut grid = ContactGrid::new();
    for n in [8usize, 16, 32, 64, 128, 256, 512, 1000] {
        progress(&format!("contacts, N = {n}"));
        let vehicles: Vec<VehicleState> = (0..n)
            .map(|_| {
                let u = |r: &mut ChaCha8Rng| f64::from(policy::random::uniform(r, 0.0, 1.0));
                VehicleState::at_rest(
                    [
                        u(&mut rng) * spec.north_extent_m(),
                        u(&mut rng) * spec.east_extent_m(),
                    ],
                    0.0,
                )
            })
            .collect();
        let w = Duration::from_secs_f64(window / 4.0);
        let a = time_finder(w, &vehicles, |v| for_each_contact(v, radius, |_, _| {}))?;
        let g = time_finder(w, &vehicles, |v| {
            grid.for_each_contact(v, radius, |_, _| {})
        })?;
        all_pairs.points.push((n as f64, a));
        grid_curve.points.push((n as f64, g));
    }
    curves.push(all_pairs);
    curves.push(grid_curve);

    let mut cp = Curve::new(
        "cp_decision",
        "CP decision step (HmaacCoordinator::coordinate, set mu_h)",
        "UAVs",
        32.0,
    );
    let embedded = groundstation::config::Config::embedded().context("the groundstation config")?;
    for n in [1usize, 2, 4, 8, 16, 32, 64, 128, 200] {
        progress(&format!("CP decision, N = {n}"));
        // the groundstation's own coordinator (its kernels and team map) for a fleet of n
        let gs = groundstation::config::Config {
            max_vehicles: n,
            ..embedded.clone()
        };
        let (learner, obs_dim) = groundstation::app::fresh_learner(&gs);
        let mut rng = ChaCha8Rng::seed_from_u64(gs.seed);
        let mut coordinator = groundstation::app::coordinator(&gs, learner, obs_dim)
            .context("the CP's coordinator")?;
        let observations: Vec<Observation> = (0..n)
            .map(|i| super::cp::observation(&mut rng, i, obs_dim))
            .collect::<Result<_>>()?;
        let views: Vec<(VehicleId, &Observation)> =
            observations.iter().map(|o| (o.vehicle, o)).collect();
        let mut step = 0u32;
        let w = Duration::from_secs_f64(window / 2.0);
        let cost = point(|| {
            Ok(time_per_call(w, || {
                step = step.wrapping_add(1);
                std::hint::black_box(coordinator.coordinate(0, step, &views));
            }))
        })?;
        cp.points.push((n as f64, cost));
    }
    curves.push(cp);

    let mut physics = Curve::new(
        "sitl_physics",
        "sitl physics + PX4 cascade, one 1 kHz tick of the fleet",
        "vehicles",
        10.0,
    );
    for n in [1usize, 3, 10, 30, 100, 300, 1000] {
        progress(&format!("sitl physics, {n} vehicles"));
        let cost = point(|| {
            let m = super::quad::measure(n, window / 2.0)?;
            Ok(1e6 * n as f64 / m.vehicle_steps_per_s)
        })?;
        physics.points.push((n as f64, cost));
    }
    curves.push(physics);

    let mut train = Curve::new(
        "train_step",
        "HMAAC training, one team step (the config's learner)",
        "UAVs",
        4.0,
    );
    for n in [1usize, 2, 4, 8, 16] {
        progress(&format!("training, N = {n}"));
        let t = super::train::measure_default(&options.config, n, REPS as u32)?;
        // agent-steps/s -> us per team step
        train
            .points
            .push((n as f64, 1e6 * n as f64 / t.median().max(1e-9)));
    }
    curves.push(train);
    Ok(curves)
}

/// Writes `out/scaling.csv` and a PNG per curve (the two contact curves share one); returns the
/// files written, relative to `out`.
pub fn write(out: &Path, curves: &[Curve]) -> Result<Vec<String>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut csv = String::from("curve,n,cost,unit\n");
    for c in curves {
        for (n, cost) in &c.points {
            let _ = writeln!(csv, "{},{n},{cost},{}", c.name, c.unit);
        }
    }
    let csv_path = out.join("scaling.csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    let mut files = vec!["scaling.csv".to_owned()];
    let mut groups: Vec<Vec<&Curve>> = Vec::new();
    for c in curves {
        match groups
            .iter_mut()
            .find(|g| g[0].name.starts_with("contacts") && c.name.starts_with("contacts"))
        {
            Some(g) => g.push(c),
            None => groups.push(vec![c]),
        }
    }
    for group in groups {
        let name = if group[0].name.starts_with("contacts") {
            "contacts"
        } else {
            group[0].name
        };
        let file = format!("scaling_{name}.png");
        let series: Vec<crate::plot::Series> = group
            .iter()
            .map(|c| crate::plot::Series {
                name: format!(
                    "{}: fitted exponent {} (N >= {})",
                    c.name,
                    c.exponent()
                        .map_or_else(|| "n/a".to_owned(), |b| format!("{b:.2}")),
                    c.fit_from
                ),
                points: c
                    .points
                    .iter()
                    .filter(|(n, v)| *n > 0.0 && *v > 0.0)
                    .map(|(n, v)| (n.log10(), v.log10()))
                    .collect(),
                band: None,
            })
            .collect();
        let title = if name == "contacts" {
            "UAV-UAV contacts: all pairs (before) and spatial hash (after)".to_owned()
        } else {
            group[0].title.to_owned()
        };
        let x_label = format!("log10 {}", group[0].n_label);
        let y_label = format!("log10 cost ({})", group[0].unit);
        crate::plot::line_chart(
            &out.join(&file),
            &crate::plot::Chart {
                title: &title,
                x_label: &x_label,
                y_label: &y_label,
            },
            &series,
        )?;
        files.push(file);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fitted_exponent_is_the_log_log_slope_from_fit_from_on() {
        let quadratic: Vec<(f64, f64)> = [1.0, 2.0, 8.0, 16.0, 64.0]
            .iter()
            .map(|&n| (n, 3.0 * n * n + if n < 8.0 { 100.0 } else { 0.0 }))
            .collect();
        let b = fit_exponent(&quadratic, 8.0).unwrap();
        assert!((b - 2.0).abs() < 1e-9, "{b}");
        assert_eq!(fit_exponent(&quadratic[..3], 8.0), None);
        assert_eq!(fit_exponent(&[(8.0, 1.0), (8.0, 2.0)], 8.0), None);
    }

    #[test]
    fn the_csv_and_one_png_per_curve_are_written() {
        let out = std::env::temp_dir().join(format!("lab-scaling-{}", std::process::id()));
        let curve = |name: &'static str, b: f64| Curve {
            name,
            title: "t",
            n_label: "UAVs",
            unit: "us",
            fit_from: 8.0,
            points: (0..5)
                .map(|k| (f64::from(1 << k) * 4.0, f64::from(1 << k).powf(b)))
                .collect(),
        };
        let files = write(
            &out,
            &[
                curve("world_env_step", 1.0),
                curve("contacts_all_pairs", 2.0),
                curve("contacts_grid", 1.0),
            ],
        )
        .unwrap();
        assert_eq!(
            files,
            [
                "scaling.csv",
                "scaling_world_env_step.png",
                "scaling_contacts.png"
            ]
        );
        let csv = std::fs::read_to_string(out.join("scaling.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1 + 15);
        assert!(
            csv.starts_with("curve,n,cost,unit\nworld_env_step,4,1,us\n"),
            "{csv}"
        );
        for f in &files[1..] {
            let png = std::fs::read(out.join(f)).unwrap();
            assert_eq!(&png[1..4], b"PNG", "{f}");
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}

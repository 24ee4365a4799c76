//! Parity (issue #7): with radio loss p = 0 and a fixed seed, the observations the deployed
//! onboard builds from sitl's MAVLink stream equal the ones the lab's world builds for the same
//! episode, and the lab's kinematic model stays close to the quadrotor physics.
//!
//! # What runs
//!
//! `sitl` (2 vehicles, layout `test:3`, noise seed 11, horizon [`HORIZON`] steps,
//! `--wait-for-offboard`, radio on with p = 0 both ways, no latency, `--results FILE`) and two
//! `onboard --pilot actor` processes flying a tiny frozen actor written here (no learning),
//! each with `--record-observations FILE`. A UDP socket of the test stands in for the CP and
//! collects the HMAAC_OBSERVATION uploads the radio delivers.
//!
//! # What is compared
//!
//! The episode is replayed in-process on a `world::World` built from the same config
//! (same layout, seeds, vehicle count): after each step `k` every vehicle gets the pose sitl
//! recorded (`trajectories` + `motion`, through `World::set_vehicle_pose`), then
//! `World::evaluate_step` (the external-motion path), and `task::ObservationBuilder` builds
//! each vehicle's observation from `World::observation_input`. Against vehicle `i`'s onboard
//! record of the decision that answered step `k`:
//!
//! 1. **Replay.** The replayed world's team metrics (explored cells per step, collisions,
//!    victims, detections) equal sitl's exactly: same world, same poses, same detector draws.
//! 2. **Grid channels** (obstacles, other vehicles, own explored map; 147 of 155 values):
//!    **exactly equal**, every vehicle, every step, with no exception near cell borders. This
//!    holds because the onboard never bins its own position estimate into cells: the grid is
//!    centred on the cell of sitl's HMAAC_EGO_GRID and its own map is marked at the cells of
//!    sitl's HMAAC_STEP_RESULT, both computed by the world from the true pose. The test also
//!    counts the steps where the estimate lies in another cell than the truth (a pose within
//!    the estimate error of a border: up to 0.17 m with stale telemetry, see 3), which a
//!    centring on the estimate would have got wrong; that count is printed, not asserted.
//! 3. **Scalars** (normalised position, cos/sin of heading, velocity, position in the cell).
//!    The world is given sitl's recorded velocity too (`World::set_vehicle_velocity`). The onboard takes them from the
//!    last LOCAL_POSITION_NED (30 Hz on the API link) and ATTITUDE (100 Hz) before the step
//!    result. It reads its socket in order, so however late it runs (wall time), its estimate
//!    is the truth at the simulated time those were sent: in general up to one stream period
//!    old, `|dp| <= |v| / 30 s^-1` (0.17 m at 5 m/s). With these rates and a 1 s decision
//!    period, sitl's streams (scheduled from t = 0) fire on the very physics tick the step is
//!    scored on, and a tick's telemetry goes out before its step result, so the estimate is the
//!    truth rounded to f32 (half an ulp at 100 m is 3.8e-6 m per axis). Asserted:
//!    `|dp| <= `[`POSITION_TOL_M`] (2e-5 m), `|dpsi| <= `[`HEADING_TOL_RAD`] (1e-6 rad), the
//!    position, heading and velocity scalars within [`SCALAR_TOL`] (1e-6) of the lab's, and the
//!    two position-in-cell scalars (`2 dp / cell_m` per axis) within [`CELL_SCALAR_TOL`] (1e-5).
//!    Measured: 3.9e-6 m, 1.1e-7 rad.
//!    Changing the stream rates or the period breaks the alignment; the bound to use then is the
//!    staleness one above.
//! 4. **Upload.** Every recorded observation reached the CP socket through the radio (p = 0)
//!    and decodes to exactly the recorded vector.
//! 5. **Kinematic vs physics.** From sitl's true state after step `k` (position, velocity,
//!    heading), the world's kinematic model follows the command the onboard streamed for step
//!    `k` (recorded) for one period; its position is compared with sitl's after step `k + 1`.
//!    Steps that end outside the area are skipped and counted (the kinematic model has a wall
//!    there, the physics none); the CP is placed west of the area (`[world.cp] east_m = -10`)
//!    so the UAVs start at its west edge, and at least two thirds of the steps must be compared.
//!    The two differ because the setpoint reaches the autopilot up to one setpoint period
//!    (50 ms of wall time, [`SPEED`] times that in simulated time) after the step, and the
//!    PX4-style velocity loop responds more slowly than the kinematic model's 3 m/s^2
//!    acceleration bound. Measured (speeds up to 4.4 m/s): one step median 0.21 m, max 0.46 m;
//!    open loop over the first 3 steps max 0.88 m. Asserted: one step <=
//!    [`ONE_STEP_BOUND_M`] (1.2 m), open loop over [`OPEN_LOOP_STEPS`] steps <=
//!    [`OPEN_LOOP_BOUND_M`] (2.5 m), margin for a loaded machine (later setpoints).
//!
//! The onboards wait for the simulator (`[flight] wait_for_simulator`): none decides before the
//! held world's step 0, so each world step has exactly one upload per vehicle (asserted).
//! Every decision is also checked to use the ego grid of the step it answers (`ego_step ==
//! step`); that check caught the one-step-stale grid described in docs/sitl.md's "Parity"
//! paragraph (sitl sent the step result before the ego grid). Set `PARITY_KEEP=1` to keep the
//! run's files (configs, sitl results, onboard records) in the temp directory.

mod common;

use common::{Proc, binary};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use msg::onboard_to_ground::Observation;
use onboard::record::Record;
use sitl::results::EpisodeResults;
use task::observation::{SCALAR_CELL_NORTH, SCALARS};
use task::{ObservationBuilder, VelocitySetpoint};
use world::{VehicleState, World};

/// Decision steps of the episode.
const HORIZON: u32 = 16;
/// Vehicles.
const VEHICLES: usize = 2;
/// sitl's speed factor.
const SPEED: f64 = 2.0;
/// Onboard position estimate vs sitl's truth at the step, m (f32 rounding; module docs).
const POSITION_TOL_M: f64 = 2e-5;
/// Onboard heading estimate vs sitl's truth, rad.
const HEADING_TOL_RAD: f64 = 1e-6;
/// The observation scalars, onboard vs lab (but the position in the cell).
const SCALAR_TOL: f32 = 1e-6;
/// The position-in-cell scalars, onboard vs lab: `2 * POSITION_TOL_M / cell_m` (5 m cells) with
/// f32 rounding.
const CELL_SCALAR_TOL: f32 = 1e-5;
/// Kinematic vs physics, one decision period from the true state, m.
const ONE_STEP_BOUND_M: f64 = 1.2;
/// Kinematic vs physics, open loop from the true state after step 1, m.
const OPEN_LOOP_STEPS: usize = 3;
const OPEN_LOOP_BOUND_M: f64 = 2.5;

/// The `[net]` of the tiny checkpoint (and of the onboard configs).
const NET: &str = "[net]\nactor_hidden = [32, 32]\ncritic_state_hidden = [16]\n\
critic_action_hidden = [16]\ncritic_hidden = [32]\nhigh_level = \"flat\"\nhigh_level_hidden = [32]\n\
batch_size = 8\nreplay_capacity = 1000\nactor_final_init = 1.0\n";

/// The onboard's records of vehicle `i`, by the simulator step they answer (episode 0 only).
fn read_records(path: &Path) -> Vec<Record> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .filter_map(|l| serde_json::from_str::<Record>(l).ok())
        .collect()
}

fn max(acc: &mut f64, x: f64) {
    *acc = acc.max(x);
}

#[test]
fn onboard_observations_through_sitl_match_the_lab_world() {
    let started = Instant::now();
    let dir = std::env::temp_dir().join(format!("hmaac-parity-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ckpt = dir.join("run");
    common::write_checkpoint(&ckpt, VEHICLES, NET);

    let offset = hmaac::ports::free_offset(&[
        14580, 14581, 18570, 18571, 14540, 14541, 14550, 14700, 14701,
    ])
    .expect("free ports");
    let cp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    cp.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let cp_addr = cp.local_addr().unwrap();
    let uploads = Arc::new(Mutex::new(Vec::<Vec<u8>>::new()));
    let stop_cp = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let cp_thread = {
        let (uploads, stop) = (uploads.clone(), stop_cp.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if let Ok((n, _)) = cp.recv_from(&mut buf) {
                    uploads.lock().unwrap().push(buf[..n].to_vec());
                }
            }
        })
    };

    let sitl_config = dir.join("sitl.toml");
    std::fs::write(
        &sitl_config,
        format!(
            "vehicles = {VEHICLES}\nlayout_seed = \"test:3\"\nnoise_seed = 11\n\
             [task.episode]\nhorizon_steps = {HORIZON}\n\
             [world.cp]\nnorth_m = 50.0\neast_m = -10.0\n\
             [radio]\nenabled = true\ncp_address = \"{cp_addr}\"\nseed = 5\n\
             [radio.link.uplink]\nloss_probability = 0.0\nlatency_ms = 0.0\njitter_ms = 0.0\n\
             [radio.link.downlink]\nloss_probability = 0.0\nlatency_ms = 0.0\njitter_ms = 0.0\n"
        ),
    )
    .unwrap();
    let results_path = dir.join("sitl-episode.json");
    let mut procs = vec![Proc::spawn(
        "sitl",
        Command::new(binary("sitl"))
            .args(["--config", sitl_config.to_str().unwrap()])
            .args(["--speed", &SPEED.to_string()])
            .args(["--port-offset", &offset.to_string()])
            .args(["--results", results_path.to_str().unwrap()])
            .arg("--wait-for-offboard"),
    )];
    let record_paths: Vec<PathBuf> = (0..VEHICLES)
        .map(|i| dir.join(format!("obs{i}.jsonl")))
        .collect();
    for (i, record) in record_paths.iter().enumerate() {
        let config = dir.join(format!("onboard{i}.toml"));
        std::fs::write(
            &config,
            format!(
                "[autopilot]\nurl = \"udpout:127.0.0.1:{}\"\n[cp]\naddress = \"127.0.0.1:{}\"\n\
                 [flight]\ntakeoff_alt_m = 4.0\nwait_for_simulator = true\n[learning]\ncritic = false\n{NET}",
                14580 + i as u16 + offset,
                14700 + i as u16 + offset,
            ),
        )
        .unwrap();
        procs.push(Proc::spawn(
            &format!("onboard {i}"),
            Command::new(binary("onboard"))
                .args(["--config", config.to_str().unwrap()])
                .args(["--vehicle", &i.to_string(), "--pilot", "actor"])
                .args(["--checkpoint", ckpt.to_str().unwrap()])
                .args(["--record-observations", record.to_str().unwrap()]),
        ));
    }
    let deadline = Instant::now() + Duration::from_secs(120);
    while !results_path.exists() && Instant::now() < deadline {
        for p in &mut procs {
            if let Some(status) = p.child.try_wait().unwrap() {
                panic!("{} exited early ({status})\n{}", p.name, p.tail(20));
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let logs: Vec<String> = procs.iter().map(|p| p.tail(20)).collect();
    assert!(
        results_path.exists(),
        "no sitl results within 120 s\n{}",
        logs.join("\n")
    );
    // the onboards' last records of the episode are flushed when they decide
    std::thread::sleep(Duration::from_millis(300));
    for p in procs.iter_mut().rev() {
        p.stop();
    }
    stop_cp.store(true, std::sync::atomic::Ordering::Relaxed);
    cp_thread.join().unwrap();
    let flown_s = started.elapsed().as_secs_f64();

    let results: EpisodeResults =
        serde_json::from_str(&std::fs::read_to_string(&results_path).unwrap()).unwrap();
    assert_eq!((results.steps, results.vehicles), (HORIZON, VEHICLES));
    // the real-time runtime reports how it kept up (figures vary with the machine's load)
    let pacing = results.pacing.expect("sitl's results carry its pacing");
    assert!(
        pacing.realtime_factor > 0.0 && pacing.realtime_factor.is_finite(),
        "{pacing:?}"
    );
    assert!(pacing.load > 0.0 && pacing.load <= 1.0, "{pacing:?}");
    assert!(
        pacing.behind_s >= 0.0 && pacing.max_behind_s >= 0.0,
        "{pacing:?}"
    );
    let config = sitl::config::Config::load(Some(&sitl_config)).unwrap();
    let task = config.task;
    let builder = ObservationBuilder::new(&task);
    let len = builder.layout().len();
    let spec = task.area;
    let records: Vec<Vec<Record>> = record_paths.iter().map(|p| read_records(p)).collect();
    for (i, recs) in records.iter().enumerate() {
        let early: Vec<u32> = recs
            .iter()
            .filter(|r| r.step.is_none())
            .map(|r| r.decision)
            .collect();
        assert!(
            early.is_empty(),
            "vehicle {i} decided before the world's first step: {early:?}"
        );
    }
    let answering = |i: usize, k: u32| {
        records[i]
            .iter()
            .find(|r| r.episode == Some(0) && r.step == Some(k))
    };

    // 1. Replay: the same world, fed sitl's poses, scores the same episode.
    let mut world = World::new(&config.world, &task, VEHICLES, config.episode_seed).unwrap();
    let mut obs = vec![0.0f32; len];
    let (mut grid_cells, mut scalar_pos_m, mut scalar_norm, mut heading_rad) =
        (0usize, 0.0f64, 0.0f64, 0.0f64);
    let mut estimate_in_other_cell = 0usize;
    let mut explored = Vec::new();
    let (mut collisions_uav, mut collisions_obstacle, mut victims, mut detections) =
        (0u64, 0u64, 0u32, 0u64);
    for k in 1..=HORIZON {
        let at = k as usize;
        for i in 0..VEHICLES {
            let [n, e, _] = results.trajectories[i][at];
            world
                .set_vehicle_pose(i, [n, e], results.motion[i][at].heading_rad)
                .unwrap();
            world
                .set_vehicle_velocity(i, results.motion[i][at].velocity_ne_m_s)
                .unwrap();
        }
        let outcome = world.evaluate_step().unwrap();
        explored.push(outcome.team.cells_explored);
        collisions_uav += u64::from(outcome.team.collisions_uav);
        collisions_obstacle += u64::from(outcome.team.collisions_obstacle);
        victims += outcome.team.victims_new;
        detections += u64::from(outcome.team.detections);
        for (i, recs) in records.iter().enumerate() {
            let record = answering(i, k).unwrap_or_else(|| {
                panic!(
                    "vehicle {i} decided no step {k}: {:?}\n{}",
                    recs.iter().map(|r| r.step).collect::<Vec<_>>(),
                    logs.join("\n")
                )
            });
            assert_eq!(
                record.ego_step,
                Some(k),
                "vehicle {i} step {k}: the observation is built with the ego grid of its own step"
            );
            builder
                .write(&world.observation_input(i).unwrap(), &mut obs)
                .unwrap();
            let onboard = record
                .obs
                .as_ref()
                .expect("the actor pilot built an observation");
            assert_eq!(onboard.len(), len);

            // 2. Grid channels: exact.
            assert_eq!(
                &onboard[SCALARS..],
                &obs[SCALARS..],
                "vehicle {i} step {k}: grid channels differ"
            );
            grid_cells += len - SCALARS;

            // 3. Scalars: within the telemetry staleness.
            let [n, e, _] = results.trajectories[i][at];
            let motion = results.motion[i][at];
            let est = record.position_ned_m;
            let dp = (est[0] - n).hypot(est[1] - e);
            let speed = motion.velocity_ne_m_s[0].hypot(motion.velocity_ne_m_s[1]);
            assert!(
                dp <= POSITION_TOL_M,
                "vehicle {i} step {k}: estimate {dp:.3e} m from the truth at {speed:.2} m/s"
            );
            max(&mut scalar_pos_m, dp);
            let dpsi = world::motion::wrap_pi(record.yaw_rad - motion.heading_rad).abs();
            assert!(
                dpsi <= HEADING_TOL_RAD,
                "vehicle {i} step {k}: heading estimate {dpsi:.3e} rad off"
            );
            max(&mut heading_rad, dpsi);
            for s in 0..SCALARS {
                let d = (onboard[s] - obs[s]).abs();
                let tol = if s >= SCALAR_CELL_NORTH {
                    CELL_SCALAR_TOL
                } else {
                    SCALAR_TOL
                };
                assert!(
                    d <= tol,
                    "vehicle {i} step {k}: scalar {s} differs by {d:e}"
                );
                max(&mut scalar_norm, f64::from(d));
            }
            if spec.cell_unbounded([est[0], est[1]]) != spec.cell_unbounded([n, e]) {
                estimate_in_other_cell += 1;
            }
        }
    }
    assert_eq!(explored, results.explored_per_step, "replayed exploration");
    assert_eq!(
        (collisions_uav, collisions_obstacle, victims, detections),
        (
            results.collisions_uav,
            results.collisions_obstacle,
            results.victims_found,
            results.detections
        ),
        "replayed collisions, victims, detections"
    );

    // 4. The uploads the CP socket got through the radio are the recorded vectors.
    let mut decoder = msg::codec::Decoder::new();
    let mut uploaded: Vec<Observation> = Vec::new();
    for datagram in uploads.lock().unwrap().iter() {
        for frame in decoder.decode(datagram).flatten() {
            if let Ok(msg::HmaacMessage::Observation(o)) =
                msg::HmaacMessage::try_from(&frame.message)
            {
                uploaded.push(o);
            }
        }
    }
    let mut checked_uploads = 0;
    for (i, recs) in records.iter().enumerate() {
        for r in recs.iter().filter(|r| r.episode == Some(0)) {
            let keyed: Vec<&Observation> = uploaded
                .iter()
                .filter(|o| o.vehicle.index() == i && o.episode == 0 && o.step == r.decision)
                .collect();
            // one upload per world step: a timer-paced decision before the held world started
            // would have been keyed like step 0 (`[flight] wait_for_simulator`)
            assert_eq!(
                keyed.len(),
                1,
                "vehicle {i}: uploads keyed step {}: {}",
                r.decision,
                keyed.len()
            );
            let up = keyed[0];
            let mut v = vec![0.0; up.vector_len()];
            up.write_vector(&mut v);
            assert_eq!(
                Some(&v),
                r.obs.as_ref(),
                "vehicle {i} decision {}",
                r.decision
            );
            checked_uploads += 1;
        }
    }

    // 5. Kinematic vs physics.
    let model = *world.model();
    let state = |i: usize, k: usize| VehicleState {
        position_ne_m: [results.trajectories[i][k][0], results.trajectories[i][k][1]],
        velocity_ne_m_s: results.motion[i][k].velocity_ne_m_s,
        heading_rad: results.motion[i][k].heading_rad,
        ..VehicleState::default()
    };
    let setpoint = |i: usize, k: u32| {
        let c = answering(i, k).and_then(|r| r.command).unwrap_or([0.0; 3]);
        VelocitySetpoint {
            v_north_m_s: c[0],
            v_east_m_s: c[1],
            yaw_rate_rad_s: c[2],
        }
    };
    let dist = |s: &VehicleState, i: usize, k: usize| {
        let t = results.trajectories[i][k];
        (s.position_ne_m[0] - t[0]).hypot(s.position_ne_m[1] - t[1])
    };
    let (mut one_step, mut open_loop) = (0.0f64, 0.0f64);
    let mut one_step_all = Vec::new();
    // The lab's kinematic model has a wall at the area's edge and the physics has none, so a
    // step that ends outside the area is not a comparison of the two motions; it is skipped
    // and counted (the CP sits west of the area, so the UAVs start at its west edge with room).
    let inside = |i: usize, k: usize| {
        let [n, e, _] = results.trajectories[i][k];
        spec.contains_point([n, e])
    };
    let mut outside_steps = 0usize;
    for i in 0..VEHICLES {
        for k in 1..HORIZON {
            if !inside(i, k as usize + 1) {
                outside_steps += 1;
                continue;
            }
            let mut s = state(i, k as usize);
            model.advance(&mut s, &setpoint(i, k));
            let d = dist(&s, i, k as usize + 1);
            one_step_all.push(d);
            assert!(
                d <= ONE_STEP_BOUND_M,
                "vehicle {i}: kinematic vs physics {d:.3} m after step {k} -> {}",
                k + 1
            );
            max(&mut one_step, d);
        }
        let mut s = state(i, 1);
        for k in 1..=OPEN_LOOP_STEPS as u32 {
            model.advance(&mut s, &setpoint(i, k));
            let d = dist(&s, i, k as usize + 1);
            assert!(
                d <= OPEN_LOOP_BOUND_M,
                "vehicle {i}: open-loop kinematic vs physics {d:.3} m after {k} steps"
            );
            max(&mut open_loop, d);
        }
    }
    assert!(
        one_step_all.len() * 3 >= 2 * VEHICLES * (HORIZON as usize - 1),
        "only {} of {} steps stayed inside the area",
        one_step_all.len(),
        VEHICLES * (HORIZON as usize - 1)
    );
    one_step_all.sort_by(f64::total_cmp);
    let median = one_step_all[one_step_all.len() / 2];

    eprintln!(
        "parity: {VEHICLES} UAVs x {HORIZON} steps; grid values compared {grid_cells}, all equal; \
         max position estimate error {scalar_pos_m:.2e} m, max scalar difference {scalar_norm:.2e}, \
         max heading error {heading_rad:.2e} rad; estimate in another cell than the truth at \
         {estimate_in_other_cell} of {} steps; uploads checked {checked_uploads}; kinematic vs \
         physics one step median {median:.3} m max {one_step:.3} m ({outside_steps} steps ending \
         outside the area skipped), open loop over \
         {OPEN_LOOP_STEPS} steps max {open_loop:.3} m; flown in {flown_s:.1} s",
        VEHICLES * HORIZON as usize
    );
    if std::env::var_os("PARITY_KEEP").is_none() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

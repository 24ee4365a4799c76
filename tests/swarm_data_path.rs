//! The deployed data path of one decision step (DESIGN section 2) over real UDP and real
//! processes: sitl (vehicles, world, and the radio losing 30 % of datagrams each way) <-> onboard
//! runtimes (frozen-actor pilots, CP links through the radio) <-> the groundstation runtime (a
//! scripted coordinator). Learning is not exercised here; the path is.

use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use groundstation::runtime::{Coordinator, CpParams};
use msg::ids::VehicleId;
use msg::onboard_to_ground::Observation;
use onboard::autopilot_link::AutopilotLink;
use onboard::autopilot_url::AutopilotUrl;
use onboard::cp_link::CpLink;
use onboard::pilot::ActorPilot;
use onboard::runtime::{OnShutdown, RuntimeParams};
use onboard::safety::RawSafetyConfig;
use onboard::startup::StartupParams;
use rand::SeedableRng;
use settings::Validate;

struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// a_c = [step / 1000; 8] for everyone; counts what it saw.
struct Scripted(Arc<Mutex<Vec<(u32, usize)>>>);

impl Coordinator for Scripted {
    fn coordinate(
        &mut self,
        _episode: u32,
        step: u32,
        observations: &[(VehicleId, &Observation)],
    ) -> Vec<Vec<f32>> {
        self.0.lock().unwrap().push((step, observations.len()));
        observations
            .iter()
            .map(|_| vec![(step as f32 / 1000.0).min(1.0); 8])
            .collect()
    }

    fn accumulate_gradient(&mut self, _v: VehicleId, _e: u32, _s: u32, _g: &[f32]) -> bool {
        false
    }
}

#[test]
fn observations_reach_the_cp_and_coordination_reaches_the_uavs_through_a_lossy_radio() {
    let sitl = hmaac::ports::target_dir("debug").join("sitl");
    assert!(
        sitl.exists(),
        "{} missing: build the binaries first (scripts/test does)",
        sitl.display()
    );
    let offset = hmaac::ports::free_offset(&[
        14580, 14581, 18570, 18571, 14540, 14541, 14550, 14700, 14701,
    ])
    .expect("free ports");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let cp_socket = runtime
        .block_on(tokio::net::UdpSocket::bind("127.0.0.1:0"))
        .unwrap();
    let cp_addr = cp_socket.local_addr().unwrap();
    let dir = std::env::temp_dir().join(format!("hmaac-swarm-path-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sitl.toml");
    std::fs::write(
        &config,
        format!(
            "vehicles = 2\n[radio]\nenabled = true\ncp_address = \"{cp_addr}\"\nseed = 5\n\
             [radio.link.uplink]\nloss_probability = 0.3\n[radio.link.downlink]\nloss_probability = 0.3\n"
        ),
    )
    .unwrap();
    let _sitl = Guard(
        Command::new(&sitl)
            .args([
                "--config",
                config.to_str().unwrap(),
                "--speed",
                "4",
                "--port-offset",
                &offset.to_string(),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("sitl starts"),
    );

    let task = task::RawTaskConfig::default().validate().unwrap();
    let obs_len = task::ObservationBuilder::new(&task).layout().len();
    let net = policy::RawNetConfig::default().validate().unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let (summaries, cp_summary) = runtime.block_on(async {
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let cp_params = CpParams {
            system_id: 240,
            max_vehicles: 200,
            step_deadline: Duration::from_millis(60),
            stats_log_interval_steps: 0,
            replay_state_file: None,
        };
        let mut stop = stop_rx.clone();
        let cp = tokio::spawn(groundstation::runtime::run(
            cp_socket,
            cp_params,
            None,
            0,
            Box::new(Scripted(seen.clone())),
            async move {
                let _ = stop.wait_for(|s| *s).await;
            },
        ));
        let mut uavs = Vec::new();
        for i in 0..2usize {
            let vehicle = VehicleId::new(i).unwrap();
            let url = AutopilotUrl::UdpOut(([127, 0, 0, 1], 14580 + i as u16 + offset).into());
            let link = AutopilotLink::connect(&url, vehicle.system_id(), None)
                .await
                .unwrap();
            let relay = ([127, 0, 0, 1], 14700 + i as u16 + offset).into();
            let cp_link = CpLink::connect(relay, vehicle, None, 0, None)
                .await
                .unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(i as u64);
            let actor = net.build_actor(obs_len, 8, 3, &mut rng).freeze();
            let pilot =
                ActorPilot::new(actor, policy::ActorHead::Tanh, 8, &task, vehicle, 240).unwrap();
            let params = RuntimeParams {
                vehicle,
                safety: RawSafetyConfig::default().validate().unwrap(),
                startup: StartupParams {
                    takeoff_alt_m: 4.0,
                    ..StartupParams::default()
                },
                decision_period: Duration::from_secs(1),
                on_shutdown: OnShutdown::Land,
                trajectory: None,
                wait_for_simulator: false,
            };
            let mut stop = stop_rx.clone();
            uavs.push(tokio::spawn(onboard::runtime::run(
                link,
                Some(cp_link),
                params,
                Box::new(pilot),
                async move {
                    let _ = stop.wait_for(|s| *s).await;
                },
            )));
        }
        // fly until the CP has run 25 steps (or give up after 90 s)
        let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
        while seen.lock().unwrap().len() < 25 && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        stop_tx.send(true).unwrap();
        let mut summaries = Vec::new();
        for u in uavs {
            summaries.push(u.await.unwrap().unwrap());
        }
        (summaries, cp.await.unwrap().unwrap())
    });
    std::fs::remove_dir_all(&dir).unwrap();
    for s in &summaries {
        assert!(s.reached_offboard && s.decisions >= 10, "{s:?}");
        assert!(s.observations_sent >= 10, "{s:?}");
        // 30 % loss each way: about half the steps' actions come back; the UAV holds the last one
        let ratio = s.coordination_received as f64 / s.observations_sent as f64;
        assert!(
            (0.2..=0.85).contains(&ratio),
            "coordination/observation ratio {ratio}: {s:?}"
        );
    }
    let steps = seen.lock().unwrap().clone();
    assert!(steps.len() >= 25, "the CP ran {} steps", steps.len());
    assert!(
        steps.iter().any(|&(_, n)| n == 2),
        "both UAVs known to the CP"
    );
    assert!(cp_summary.actions_sent > 20, "{cp_summary:?}");
    for (vehicle, observations, ratio) in &cp_summary.uavs {
        // 30 % uplink loss: the CP sees roughly 70 % of each UAV's steps
        assert!(
            (0.45..=0.9).contains(ratio),
            "vehicle {vehicle}: {observations} observations, delivery {ratio}"
        );
    }
}

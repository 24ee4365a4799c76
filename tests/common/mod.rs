//! Pieces the onboard-against-sitl tests share: a child process killed on drop, sitl started on
//! free ports, the scripted eastward pilot, and the runtime parameters of a 5 m take-off.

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

/// The debug `sitl` binary at `--speed 4` on a free port offset: the guard and the offset.
pub fn start_sitl() -> (Guard, u16) {
    let sitl = hmaac::ports::target_dir("debug").join("sitl");
    assert!(
        sitl.exists(),
        "{} missing: build the binaries first (`cargo build --bins`; scripts/test does)",
        sitl.display()
    );
    let offset = hmaac::ports::free_offset(&[14580, 18570, 14540, 14550]).expect("free ports");
    let guard = Guard(
        std::process::Command::new(&sitl)
            .args(["--speed", "4", "--port-offset", &offset.to_string()])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("sitl starts"),
    );
    (guard, offset)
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
        safety: settings::Validate::validate(RawSafetyConfig::default()).unwrap(),
        startup: StartupParams {
            takeoff_alt_m: 5.0,
            ..StartupParams::default()
        },
        decision_period: Duration::from_secs(1),
        on_shutdown: OnShutdown::Land,
        trajectory: None,
        wait_for_simulator: false,
    }
}

/// Whether the positions an [`East`] pilot saw already pass [`assert_flew_east`]'s distance
/// with `decisions` decisions: a flight ends on this (or a deadline), not after a fixed number
/// of wall-clock decisions, which a loaded machine turns into fewer simulated seconds.
///
/// The distance counts from the first decision's position, the last one before the pilot's
/// first request: the area's geofence stops the flight about 20 m east of the start, and on a
/// loaded machine the vehicle can be that far by the second decision already (seen in CI: the
/// second decision at 116.8 m east, then held at the fence, 113.8 m, for the rest of the
/// flight), so a distance from the second decision need never come.
pub fn flown_east(seen: &[[f64; 3]], decisions: usize) -> bool {
    seen.len() >= decisions.max(2) && seen[seen.len() - 1][1] - seen[0][1] > EAST_M + 0.5
}

/// Metres east [`assert_flew_east`] asks for.
pub const EAST_M: f64 = 4.0;

/// Asserts the eastward flight: OFFBOARD reached, at least 8 decisions, more than 4 m east of
/// the first decision's position (see [`flown_east`]), at the take-off height.
pub fn assert_flew_east(summary: &onboard::runtime::RunSummary, seen: &[[f64; 3]]) {
    assert!(summary.reached_offboard, "{summary:?}");
    assert!(summary.decisions >= 8, "{summary:?}");
    let (first, last) = (seen[0], seen[seen.len() - 1]);
    assert!(
        last[1] - first[1] > EAST_M,
        "flew east: {first:?} -> {last:?}"
    );
    assert!(
        (-last[2] - 5.0).abs() < 0.6,
        "at the take-off height: {last:?}"
    );
}

/// A child whose stderr lines are collected (timestamped, colour codes stripped); killed
/// (SIGKILL) and reaped on drop, so a failing test leaves no process behind.
pub struct Proc {
    pub name: String,
    pub child: Child,
    lines: Arc<Mutex<Vec<(std::time::Instant, String)>>>,
}

impl Proc {
    /// Starts `cmd` with stdout discarded and stderr collected.
    pub fn spawn(name: &str, cmd: &mut std::process::Command) -> Self {
        use std::io::{BufRead, BufReader};
        let mut child = cmd
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("process starts");
        let lines = Arc::new(Mutex::new(Vec::new()));
        let stderr = child.stderr.take().unwrap();
        let sink = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                sink.lock()
                    .unwrap()
                    .push((std::time::Instant::now(), strip_ansi(&line)));
            }
        });
        Self {
            name: name.to_owned(),
            child,
            lines,
        }
    }

    /// Every line so far, with the instant it was read.
    pub fn log(&self) -> Vec<(std::time::Instant, String)> {
        self.lines.lock().unwrap().clone()
    }

    /// Every line so far, joined.
    pub fn text(&self) -> String {
        self.log()
            .into_iter()
            .map(|(_, l)| l)
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// The last `n` lines under a `--- name ---` header (for failure messages).
    pub fn tail(&self, n: usize) -> String {
        let log = self.log();
        let from = log.len().saturating_sub(n);
        let lines: Vec<&str> = log[from..].iter().map(|(_, l)| l.as_str()).collect();
        format!("--- {} ---\n{}", self.name, lines.join("\n"))
    }

    /// The first line containing `needle`.
    pub fn line(&self, needle: &str) -> Option<String> {
        self.log()
            .into_iter()
            .map(|(_, l)| l)
            .find(|l| l.contains(needle))
    }

    /// [`Self::line`], waiting up to `timeout` for it.
    pub fn wait_for_line(&self, needle: &str, timeout: Duration) -> Option<String> {
        let deadline = std::time::Instant::now() + timeout;
        while std::time::Instant::now() < deadline {
            if let Some(l) = self.line(needle) {
                return Some(l);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    /// Lines containing `needle` read at or after `since`.
    pub fn count_since(&self, needle: &str, since: std::time::Instant) -> usize {
        self.log()
            .iter()
            .filter(|(t, l)| *t >= since && l.contains(needle))
            .count()
    }

    /// The child's pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGTERM, then the exit status (SIGKILL after 20 s).
    pub fn stop(&mut self) -> std::process::ExitStatus {
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &self.pid().to_string()])
            .status();
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // the reader thread drains the pipe to EOF
                std::thread::sleep(Duration::from_millis(100));
                return status;
            }
            if std::time::Instant::now() > deadline {
                let _ = self.child.kill();
                return self.child.wait().unwrap();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `line` without terminal colour codes (`ESC [ ... m`; the binaries colour their logs even
/// into a pipe).
pub fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// A debug binary of this workspace (built first by `cargo build --bins`; scripts/test does).
pub fn binary(name: &str) -> std::path::PathBuf {
    let path = hmaac::ports::target_dir("debug").join(name);
    assert!(
        path.exists(),
        "{} missing: build the binaries first (`cargo build --bins`; scripts/test does)",
        path.display()
    );
    path
}

/// A run checkpoint of `agents` fresh HMAAC UAVs and a `mu_h` (seed 7) in `dir`, with the
/// networks of `net_toml` (a `[net]` table) and the names and metadata `lab train` writes.
pub fn write_checkpoint(dir: &std::path::Path, agents: usize, net_toml: &str) {
    use policy::checkpoint::run;
    use policy::learner::{CpLearner, UavLearner};
    use rand::SeedableRng as _;
    use settings::Validate as _;
    let raw: policy::RawNetConfig = toml::from_str(net_toml.trim_start_matches("[net]\n")).unwrap();
    let net = raw.validate().unwrap();
    let obs_dim = task::ObservationBuilder::new(&task::TaskConfig::default())
        .layout()
        .len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let learners: Vec<UavLearner> = (0..agents)
        .map(|_| UavLearner::new(&net, obs_dim, 3, &mut rng))
        .collect();
    let high = CpLearner::new(&net, obs_dim, agents, 8, &mut rng);
    let meta = run::run_meta(
        "hmaac",
        &net,
        u32::from(task::observation::LAYOUT_VERSION),
        obs_dim,
        agents,
        "",
    );
    std::fs::create_dir_all(dir).unwrap();
    let uavs: Vec<&UavLearner> = learners.iter().collect();
    run::save_hmaac(&dir.join(run::RUN_MANIFEST), &meta, &uavs, &high).unwrap();
}

/// `value` of ` key=value` in a log line (up to the next space).
pub fn field<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    let at = line.find(&format!(" {key}="))? + key.len() + 2;
    line[at..].split(' ').next()
}

/// The number `key=N` of a log line; panics naming the key and the line without one.
pub fn num(line: &str, key: &str) -> u64 {
    field(line, key)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {key} in {line}"))
}

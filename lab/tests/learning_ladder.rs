//! The learning ladder: small seeded cases, trained and evaluated through the `lab` binary, that
//! fail when learning breaks. Each trains the default learner (one shared UAV learner, the
//! Gumbel head with 4 axis moves, twin critics, the team map) with small networks on a 10 x 10
//! area, then flies the frozen policy, the same learner after one episode (untrained) and the
//! random walk on the same 5 test layouts.
//!
//! | rung | case | passes when (measured when written) |
//! |---|---|---|
//! | 1 | 1 UAV, empty area, 100 steps, 30 episodes | explores >= 1.5x the random walk and the untrained learner (64.6 against 38.8 and 31.2) |
//! | 2 | 1 UAV, 10 % obstacles, 100 steps, 40 episodes | collides <= 0.4x the untrained learner and the random walk, and still explores >= 1.25x the untrained learner (1.2 against 4.2 and 12.6 collisions; 30.6 against 20.4 cells) |
//! | 3 | 3 UAVs, 14 x 14 area, 5 % obstacles, 100 steps, 250 episodes | explores >= 1.15x the random walk and collides <= 0.5x as often (139.4 against 103.0 cells, 3.8 against 17.2 collisions; seeds 7 and 8: 107.0 and 115.4 cells, 5.8 and 4.6 collisions) |
//!
//! Not a rung yet: 1 UAV among 20 % obstacles stops colliding by stopping to move (7.8 cells;
//! docs/learner-log.md).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

const BASE: &str = r#"seed = 3
[task.area]
rows = 10
cols = 10
[task.episode]
horizon_steps = 100
[task.reward]
collision = -10.0
[world.layout]
obstacle_density = OBSTACLES
buildings = 0
victims = 0
[world.cp]
north_m = 25.0
east_m = 60.0
[net]
share_uav_networks = true
updates_per_step = 1.0
actor_head = "gumbel"
discrete_actions = 4
discrete_hold = false
discrete_sample = true
twin_critics = true
discrete_actor_gradient = "expected"
share_team_map = true
actor_hidden = [64, 64]
critic_state_hidden = [32]
critic_action_hidden = [32]
critic_hidden = [64]
high_level_hidden = [32]
batch_size = 32
"#;

struct Rung {
    dir: PathBuf,
    config: PathBuf,
}

impl Rung {
    fn new(name: &str, obstacles: f64) -> Self {
        Self::with_config(name, BASE.replace("OBSTACLES", &format!("{obstacles:.2}")))
    }

    /// A rung on a `side x side` area (the CP 10 m east of it, level with its middle).
    fn square(name: &str, obstacles: f64, side: u16) -> Self {
        let extent = 5.0 * f64::from(side);
        let text = BASE
            .replace("OBSTACLES", &format!("{obstacles:.2}"))
            .replace("rows = 10", &format!("rows = {side}"))
            .replace("cols = 10", &format!("cols = {side}"))
            .replace("north_m = 25.0", &format!("north_m = {:.1}", extent / 2.0))
            .replace("east_m = 60.0", &format!("east_m = {:.1}", extent + 10.0));
        Self::with_config(name, text)
    }

    fn with_config(name: &str, text: String) -> Self {
        let dir = std::env::temp_dir().join(format!("lab-ladder-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        let config = dir.join("lab.toml");
        std::fs::write(&config, text).expect("write config");
        Self { dir, config }
    }

    fn lab(&self, args: &[&str]) -> Vec<u8> {
        let out = Command::new(env!("CARGO_BIN_EXE_lab"))
            .arg("--config")
            .arg(&self.config)
            .args(args)
            .output()
            .expect("run lab");
        assert!(
            out.status.success(),
            "lab {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        out.stdout
    }

    /// `lab train` of one UAV for `episodes` (seed 5, no validation) into `DIR/name`.
    fn train(&self, name: &str, episodes: u32) -> PathBuf {
        self.train_team(name, 1, episodes)
    }

    /// [`Self::train`] for `agents` UAVs.
    fn train_team(&self, name: &str, agents: usize, episodes: u32) -> PathBuf {
        let out = self.dir.join(name);
        let episodes = episodes.to_string();
        let agents = agents.to_string();
        let path = out.to_str().expect("utf-8 path");
        self.lab(&[
            "train",
            "--agents",
            &agents,
            "--loss",
            "0.3",
            "--episodes",
            &episodes,
            "--seed",
            "5",
            "--validate-every",
            "0",
            "--out",
            path,
        ]);
        out
    }

    /// `(explored, collisions)` means of `lab eval` on 5 test layouts.
    fn eval(&self, what: &[&str]) -> (f64, f64) {
        let mut args = vec!["eval"];
        args.extend_from_slice(what);
        args.extend_from_slice(&["--loss", "0.3", "--episodes", "5", "--seed", "9", "--json"]);
        let v: Value = serde_json::from_slice(&self.lab(&args)).expect("one JSON object");
        (
            v["explored_mean"].as_f64().expect("explored_mean"),
            v["collisions_mean"].as_f64().expect("collisions_mean"),
        )
    }

    fn checkpoint(&self, dir: &Path) -> (f64, f64) {
        self.eval(&["--checkpoint", dir.to_str().expect("utf-8 path")])
    }

    fn random_walk(&self) -> (f64, f64) {
        self.random_walk_of(1)
    }

    fn random_walk_of(&self, agents: usize) -> (f64, f64) {
        let agents = agents.to_string();
        self.eval(&["--baseline", "random", "--agents", &agents])
    }
}

impl Drop for Rung {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[test]
fn rung_1_one_uav_in_an_empty_area_learns_to_cover_it() {
    let rung = Rung::new("empty", 0.0);
    let trained = rung.checkpoint(&rung.train("trained", 30));
    let untrained = rung.checkpoint(&rung.train("untrained", 1));
    let walk = rung.random_walk();
    assert!(
        trained.0 >= 1.5 * walk.0 && trained.0 >= 1.5 * untrained.0,
        "explored: trained {trained:?}, untrained {untrained:?}, random walk {walk:?}"
    );
}

#[test]
fn rung_2_one_uav_among_obstacles_learns_to_stop_colliding_and_keeps_moving() {
    let rung = Rung::new("obstacles", 0.1);
    let trained = rung.checkpoint(&rung.train("trained", 40));
    let untrained = rung.checkpoint(&rung.train("untrained", 1));
    let walk = rung.random_walk();
    let what = format!("trained {trained:?}, untrained {untrained:?}, random walk {walk:?}");
    assert!(
        trained.1 <= 0.4 * untrained.1 && trained.1 <= 0.4 * walk.1,
        "collisions: {what}"
    );
    assert!(trained.0 >= 1.25 * untrained.0, "explored: {what}");
}

#[test]
fn rung_3_three_uavs_beat_the_random_walk() {
    let rung = Rung::square("team", 0.05, 14);
    let trained = rung.checkpoint(&rung.train_team("trained", 3, 250));
    let walk = rung.random_walk_of(3);
    let what = format!("trained {trained:?}, random walk {walk:?}");
    assert!(trained.0 >= 1.15 * walk.0, "explored: {what}");
    assert!(trained.1 <= 0.5 * walk.1, "collisions: {what}");
}

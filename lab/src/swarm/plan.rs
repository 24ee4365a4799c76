//! What `lab swarm` starts, as plain data and text (no I/O): the ports, and the config file of
//! every child, generated from the lab config so the deployed stack flies the task, world,
//! link model and networks the checkpoint was trained with.
//!
//! - `sitl.toml`: the lab's `[task]` (with the horizon of the run) and `[world]`, the layout
//!   and seeds of the run, `bind_address = 127.0.0.1`, and `[radio]` on, relaying to the CP
//!   through the lab's `[link]` with the loss of the run in both directions (and shadow zones
//!   if asked).
//! - `groundstation.toml`: `max_vehicles = N`, the lab's `[task]` and `[net]` (so a lab
//!   checkpoint's flat `high_level` loads; the shipped CP config runs `set`), the CP port, a
//!   step deadline of 40 % of a decision period in wall time (at most the shipped 200 ms), no
//!   CP checkpoints, statistics only at shutdown.
//! - `onboard-I.toml`: the autopilot link to sitl's vehicle I, the CP address = the radio's
//!   relay port of vehicle I, the geofence = the lab's search area, the lab's `[task]` and `[net]`
//!   (and `[learning]` off when the run flies the checkpoint frozen).

use anyhow::{Context, Result};
use toml::{Table, Value};

/// PX4 SITL ports sitl binds for vehicle `i` (before the offset): API and GCS links.
pub const API_BASE: u16 = 14_580;
/// See [`API_BASE`].
pub const GCS_BASE: u16 = 18_570;
/// The radio's relay port of vehicle 0 (before the offset), sitl's default.
pub const RELAY_BASE: u16 = 14_700;

/// The ports sitl binds for `vehicles` vehicles under offset 0.
pub fn sitl_ports(vehicles: usize) -> Vec<u16> {
    (0..vehicles as u16)
        .flat_map(|i| [API_BASE + i, GCS_BASE + i, RELAY_BASE + i])
        .collect()
}

/// Candidate port offsets in the order to try them: multiples of 10 in `1000..40000`, starting
/// at a point drawn from `start` (the pid and the time), so runs side by side try apart.
pub fn offset_candidates(start: u64) -> impl Iterator<Item = u16> {
    (0..3900u64).map(move |k| 1000 + ((start + k * 173) % 3900) as u16 * 10)
}

/// What one run is.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Vehicles.
    pub vehicles: usize,
    /// Loss probability of both directions.
    pub loss: f64,
    /// Shadow zones.
    pub shadow: bool,
    /// sitl's speed factor.
    pub speed: f64,
    /// Layout seed (`test:K`).
    pub layout: String,
    /// Detector and radio seed.
    pub seed: u64,
    /// Decision steps of the episode.
    pub horizon: u32,
    /// Decision period, s.
    pub decision_period_s: f64,
    /// sitl's port offset.
    pub port_offset: u16,
    /// The CP's UDP port on 127.0.0.1.
    pub cp_port: u16,
    /// `[coord_dim]` of the networks (the CP's `coordination_dim`).
    pub coord_dim: usize,
    /// The search area, north and east extent, m.
    pub area_m: [f64; 2],
    /// Fly the checkpoint frozen: no onboard fine-tuning (`[learning] critic = false`), so no
    /// `dQ/da_c` uploads and the CP's `mu_h` stays as loaded (what `lab eval` flies).
    pub frozen: bool,
    /// The lab world's velocity law, `(max_accel_m_s2, velocity_gain_per_s)` of
    /// `[world.kinematics]`: the onboard's reference trajectory flies the same
    /// (`[flight.trajectory]`).
    pub velocity_law: (f64, f64),
}

/// The lab config's tables the children share, taken from its text (file or embedded).
#[derive(Debug, Clone, PartialEq)]
pub struct SharedTables {
    /// `[task]`.
    pub task: Table,
    /// `[world]`.
    pub world: Table,
    /// `[net]`.
    pub net: Table,
    /// `[link]`.
    pub link: Table,
}

impl SharedTables {
    /// The tables of the lab config text `text` (missing ones are empty: defaults).
    pub fn parse(text: &str) -> Result<Self> {
        let mut root: Table = text.parse().context("parsing the lab config as TOML")?;
        let mut take = |key: &str| match root.remove(key) {
            Some(Value::Table(t)) => Ok(t),
            None => Ok(Table::new()),
            Some(other) => {
                anyhow::bail!("lab config: `{key}` is a {}, not a table", other.type_str())
            }
        };
        Ok(Self {
            task: take("task")?,
            world: take("world")?,
            net: take("net")?,
            link: take("link")?,
        })
    }
}

fn sub<'a>(t: &'a mut Table, key: &str) -> &'a mut Table {
    let v = t
        .entry(key.to_owned())
        .or_insert_with(|| Value::Table(Table::new()));
    if !v.is_table() {
        *v = Value::Table(Table::new());
    }
    match v {
        Value::Table(t) => t,
        _ => unreachable!("made a table above"),
    }
}

fn render(root: Table) -> Result<String> {
    toml::to_string(&root).context("writing a generated config")
}

impl Plan {
    /// `sitl.toml`.
    pub fn sitl_config(&self, shared: &SharedTables) -> Result<String> {
        let mut root = Table::new();
        root.insert("bind_address".into(), "127.0.0.1".into());
        root.insert("layout_seed".into(), self.layout.clone().into());
        root.insert("noise_seed".into(), seed_value(self.seed));
        let mut task = shared.task.clone();
        sub(&mut task, "episode").insert("horizon_steps".into(), i64::from(self.horizon).into());
        root.insert("task".into(), Value::Table(task));
        root.insert("world".into(), Value::Table(shared.world.clone()));
        let mut radio = Table::new();
        radio.insert("enabled".into(), true.into());
        radio.insert(
            "cp_address".into(),
            format!("127.0.0.1:{}", self.cp_port).into(),
        );
        radio.insert("seed".into(), seed_value(self.seed));
        radio.insert("shadow_zones".into(), self.shadow.into());
        radio.insert("relay_port".into(), i64::from(RELAY_BASE).into());
        let mut link = shared.link.clone();
        for direction in ["uplink", "downlink"] {
            sub(&mut link, direction).insert("loss_probability".into(), self.loss.into());
        }
        radio.insert("link".into(), Value::Table(link));
        root.insert("radio".into(), Value::Table(radio));
        render(root)
    }

    /// `groundstation.toml`.
    pub fn groundstation_config(&self, shared: &SharedTables) -> Result<String> {
        let mut root = Table::new();
        root.insert("max_vehicles".into(), (self.vehicles as i64).into());
        root.insert("coordination_dim".into(), (self.coord_dim as i64).into());
        root.insert("step_deadline_ms".into(), self.step_deadline_ms().into());
        sub(&mut root, "network")
            .insert("bind".into(), format!("127.0.0.1:{}", self.cp_port).into());
        sub(&mut root, "stats").insert("log_interval_steps".into(), 0i64.into());
        root.insert("task".into(), Value::Table(shared.task.clone()));
        root.insert("net".into(), Value::Table(shared.net.clone()));
        render(root)
    }

    /// `onboard-{vehicle}.toml`.
    pub fn onboard_config(&self, shared: &SharedTables, vehicle: usize) -> Result<String> {
        let mut root = Table::new();
        sub(&mut root, "autopilot").insert(
            "url".into(),
            format!("udpout:127.0.0.1:{}", self.port(API_BASE, vehicle)).into(),
        );
        sub(&mut root, "cp").insert(
            "address".into(),
            format!("127.0.0.1:{}", self.port(RELAY_BASE, vehicle)).into(),
        );
        let safety = sub(&mut root, "safety");
        safety.insert(
            "area_north_m".into(),
            Value::Array(vec![0.0.into(), self.area_m[0].into()]),
        );
        safety.insert(
            "area_east_m".into(),
            Value::Array(vec![0.0.into(), self.area_m[1].into()]),
        );
        // The search area's edge is a wall in the task (leaving it counts as a collision every
        // step, and the lab's motion model never leaves it): the fence is the area itself.
        safety.insert("margin_m".into(), 0.0.into());
        // Each request is flown as the lab world would move the vehicle (onboard::tracking).
        let flight = sub(&mut root, "flight");
        flight.insert("setpoints".into(), "trajectory".into());
        // sitl holds the world until every vehicle flies OFFBOARD: an early vehicle takes no
        // timer-paced decision (its upload would be keyed like the world's step 0)
        flight.insert("wait_for_simulator".into(), true.into());
        let mut law = Table::new();
        law.insert("max_accel_m_s2".into(), self.velocity_law.0.into());
        law.insert("velocity_gain_per_s".into(), self.velocity_law.1.into());
        flight.insert("trajectory".into(), Value::Table(law));
        if self.frozen {
            let learning = sub(&mut root, "learning");
            learning.insert("critic".into(), false.into());
            learning.insert("actor".into(), false.into());
        }
        root.insert("task".into(), Value::Table(shared.task.clone()));
        root.insert("net".into(), Value::Table(shared.net.clone()));
        render(root)
    }

    /// `base + vehicle + offset`.
    pub fn port(&self, base: u16, vehicle: usize) -> u16 {
        base + vehicle as u16 + self.port_offset
    }

    /// 40 % of a decision period of wall time, 1..=200 ms.
    pub fn step_deadline_ms(&self) -> i64 {
        let period_ms = self.decision_period_s * 1000.0 / self.speed;
        (period_ms * 0.4).clamp(1.0, 200.0).round() as i64
    }

    /// Wall time the episode needs at the speed factor.
    pub fn episode_wall(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(
            f64::from(self.horizon) * self.decision_period_s / self.speed,
        )
    }
}

/// A u64 seed as a TOML integer (TOML integers are i64; larger seeds wrap, as the bits).
fn seed_value(seed: u64) -> Value {
    Value::Integer(seed as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Plan {
        Plan {
            vehicles: 2,
            loss: 0.3,
            shadow: true,
            speed: 20.0,
            layout: "test:4".into(),
            seed: 4,
            horizon: 7,
            decision_period_s: 1.0,
            port_offset: 1230,
            cp_port: 40_001,
            coord_dim: 8,
            area_m: [100.0, 120.0],
            frozen: false,
            velocity_law: (3.0, 1.5),
        }
    }

    fn shared() -> SharedTables {
        SharedTables::parse(crate::config::EMBEDDED).unwrap()
    }

    #[test]
    fn generated_configs_load_in_their_processes() {
        let p = plan();
        let s = shared();
        let sitl =
            settings::load_str::<sitl::config::RawConfig>(&p.sitl_config(&s).unwrap(), "sitl.toml")
                .unwrap();
        assert_eq!(sitl.task.episode.horizon_steps, 7);
        assert!(sitl.radio.enabled && sitl.radio.shadow_zones);
        assert_eq!(sitl.radio.cp_address.port(), 40_001);
        assert_eq!(sitl.radio.link.uplink.loss_probability, 0.3);
        assert_eq!(sitl.radio.link.downlink.loss_probability, 0.3);
        assert_eq!(sitl.episode_seed.layout.to_string(), "test:4");
        // the onboard and groundstation files are checked by their loaders in lab/tests/swarm.rs
        let onboard = p.onboard_config(&s, 1).unwrap();
        assert!(onboard.contains("udpout:127.0.0.1:15811"), "{onboard}");
        assert!(onboard.contains("127.0.0.1:15931"), "{onboard}");
        let table: Table = onboard.parse().unwrap();
        let flight = table["flight"].as_table().unwrap();
        assert_eq!(flight["setpoints"].as_str(), Some("trajectory"));
        assert_eq!(flight["wait_for_simulator"].as_bool(), Some(true));
        let law = flight["trajectory"].as_table().unwrap();
        assert_eq!(law["max_accel_m_s2"].as_float(), Some(3.0));
        assert_eq!(law["velocity_gain_per_s"].as_float(), Some(1.5));
        let gs = p.groundstation_config(&s).unwrap();
        assert!(gs.contains("max_vehicles = 2"), "{gs}");
        assert!(gs.contains("step_deadline_ms = 20"), "{gs}");
    }

    #[test]
    fn a_frozen_run_turns_the_onboards_learning_off() {
        let s = shared();
        let learning = |p: &Plan| {
            let t: Table = p.onboard_config(&s, 0).unwrap().parse().unwrap();
            t.get("learning").cloned()
        };
        assert_eq!(learning(&plan()), None, "the onboard's own defaults");
        let frozen = Plan {
            frozen: true,
            ..plan()
        };
        let l = learning(&frozen).expect("a [learning] table");
        assert_eq!(l.get("critic"), Some(&Value::Boolean(false)));
        assert_eq!(l.get("actor"), Some(&Value::Boolean(false)));
    }

    #[test]
    fn offsets_stay_in_sitls_range_and_ports_cover_every_vehicle() {
        assert!(offset_candidates(99).all(|o| (1000..40_000).contains(&o) && o % 10 == 0));
        assert_eq!(
            sitl_ports(2),
            vec![14_580, 18_570, 14_700, 14_581, 18_571, 14_701]
        );
    }

    #[test]
    fn a_non_table_section_is_an_error() {
        assert!(SharedTables::parse("task = 3").is_err());
        assert!(SharedTables::parse("seed = 3").unwrap().task.is_empty());
    }
}

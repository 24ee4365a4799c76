//! The report of one `lab swarm` run (pure): sitl's episode results, the CP's statistics and
//! how every child ended, as one JSON object or a table, and the trajectory figure.
//!
//! `delivered_ratio` is the sitl radio's: datagrams delivered / datagrams sent over both
//! directions of every UAV's link during the episode (observations and gradients up,
//! coordination actions down), so it is defined when the CP hears nothing (p = 1: 0). The CP's
//! own view, the mean over UAVs of observations received / (received + steps missed) from
//! `groundstation --stats-out`, is `cp_observation_delivery` (`null` when the CP heard no UAV).

use serde_json::{Value, json};
use sitl::results::EpisodeResults;
use world::World;

use super::supervisor::ChildExit;
use crate::episode::Recording;
use crate::render::EpisodeFigure;

/// One run's report.
#[derive(Debug, Clone, PartialEq)]
pub struct SwarmReport {
    /// Vehicles.
    pub vehicles: usize,
    /// Loss probability.
    pub loss: f64,
    /// Shadow zones.
    pub shadow: bool,
    /// sitl's speed factor.
    pub speed: f64,
    /// The checkpoint flown.
    pub checkpoint: String,
    /// Wall time from the first child started to the last stopped, s.
    pub wall_s: f64,
    /// sitl's episode.
    pub episode: EpisodeResults,
    /// Mean CP-side observation delivery ratio, if the CP heard any UAV.
    pub cp_observation_delivery: Option<f64>,
    /// How every child ended.
    pub children: Vec<ChildExit>,
    /// Files written (PNG, JSON, logs).
    pub files: Vec<String>,
}

/// The mean `delivery_ratio` of the groundstation's `--stats-out` JSON (`None` if it lists no
/// UAV or is not that format).
pub fn cp_delivery(stats_json: &str) -> Option<f64> {
    let v: Value = serde_json::from_str(stats_json).ok()?;
    let ratios: Vec<f64> = v
        .as_array()?
        .iter()
        .filter_map(|u| u.get("delivery_ratio")?.as_f64())
        .collect();
    (!ratios.is_empty()).then(|| ratios.iter().sum::<f64>() / ratios.len() as f64)
}

impl SwarmReport {
    /// Collisions of both kinds.
    pub fn collisions(&self) -> u64 {
        self.episode.collisions_uav + self.episode.collisions_obstacle
    }

    /// The radio's delivery ratio over the episode (`None`: nothing was sent).
    pub fn delivered_ratio(&self) -> Option<f64> {
        self.episode.radio.as_ref().and_then(|r| r.delivered_ratio)
    }

    /// The JSON object `lab swarm --json` prints (and writes to `swarm.json`).
    pub fn json(&self) -> Value {
        let e = &self.episode;
        json!({
            "vehicles": self.vehicles,
            "loss": self.loss,
            "shadow": self.shadow,
            "speed": self.speed,
            "checkpoint": self.checkpoint,
            "layout": e.layout_seed,
            "steps": e.steps,
            "horizon_steps": e.horizon_steps,
            "explored": e.explored_cells,
            "area_cells": e.area_cells,
            "collisions": self.collisions(),
            "collisions_uav": e.collisions_uav,
            "collisions_obstacle": e.collisions_obstacle,
            "victims": e.victims_found,
            "victims_total": e.victims_total,
            "mean_reward_per_uav": e.mean_reward_per_uav,
            "delivered_ratio": self.delivered_ratio(),
            "cp_observation_delivery": self.cp_observation_delivery,
            "wall_time_s": self.wall_s,
            "simulated_episode_s": e.ended_s - e.started_s + e.decision_period_s,
            "children": self.children,
            "files": self.files,
        })
    }

    /// The table `lab swarm` prints.
    pub fn table(&self) -> String {
        let e = &self.episode;
        let ratio = |r: Option<f64>| r.map_or_else(|| "n/a".to_owned(), |r| format!("{r:.3}"));
        let rows = [
            ("vehicles", self.vehicles.to_string()),
            (
                "loss",
                format!(
                    "{}{}",
                    self.loss,
                    if self.shadow { " + shadow zones" } else { "" }
                ),
            ),
            ("layout", e.layout_seed.clone()),
            ("steps", format!("{} / {}", e.steps, e.horizon_steps)),
            (
                "explored cells",
                format!("{} / {}", e.explored_cells, e.area_cells),
            ),
            (
                "victims found",
                format!("{} / {}", e.victims_found, e.victims_total),
            ),
            (
                "collisions",
                format!(
                    "{} (UAV-UAV {}, obstacle {})",
                    self.collisions(),
                    e.collisions_uav,
                    e.collisions_obstacle
                ),
            ),
            (
                "mean reward per UAV",
                format!("{:.1}", e.mean_reward_per_uav),
            ),
            ("radio delivered ratio", ratio(self.delivered_ratio())),
            (
                "CP observation delivery",
                ratio(self.cp_observation_delivery),
            ),
            (
                "wall time",
                format!("{:.1} s (speed {}x)", self.wall_s, self.speed),
            ),
            (
                "children",
                self.children
                    .iter()
                    .map(|c| format!("{} {}", c.name, c.exit))
                    .collect::<Vec<_>>()
                    .join(", "),
            ),
        ];
        let width = rows.iter().map(|(k, _)| k.len()).max().unwrap_or(0);
        let mut out = format!(
            "lab swarm: one search episode, checkpoint {}\n",
            self.checkpoint
        );
        for (k, v) in rows {
            out.push_str(&format!("  {k:<width$}  {v}\n"));
        }
        for f in &self.files {
            out.push_str(&format!("  wrote {f}\n"));
        }
        out
    }

    /// The episode figure on `world` (the same layout, built by lab from the same config):
    /// sitl's trajectories and sitl's verdict on each victim.
    pub fn figure(&self, world: &World) -> EpisodeFigure {
        let e = &self.episode;
        let recording = Recording {
            trajectories: e
                .trajectories
                .iter()
                .map(|t| t.iter().map(|p| [p[0], p[1]]).collect())
                .collect(),
            metrics: task::EpisodeMetrics::new(e.vehicles, 0),
            actions: task::action::ActionCounters::default(),
        };
        let title = format!(
            "lab swarm: {} UAVs, loss {}{}, {}, explored {}, victims {}/{}, collisions {}",
            self.vehicles,
            self.loss,
            if self.shadow { " + shadow" } else { "" },
            e.layout_seed,
            e.explored_cells,
            e.victims_found,
            e.victims_total,
            self.collisions()
        );
        let mut figure = crate::episode::figure(world, &recording, title);
        figure.victims = e
            .victims
            .iter()
            .map(|v| ([v.north_m, v.east_m], v.found))
            .collect();
        figure
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cp_delivery_is_the_mean_over_uavs() {
        assert_eq!(
            cp_delivery(r#"[{"delivery_ratio": 0.5}, {"delivery_ratio": 1.0}]"#),
            Some(0.75)
        );
        assert_eq!(cp_delivery("[]"), None);
        assert_eq!(cp_delivery("not json"), None);
    }
}

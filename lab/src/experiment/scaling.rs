//! Beyond the paper: the `set` high-level policy (any N) up to large teams, next to MAAC and the
//! no-link baselines, with the radio traffic each learner needs per UAV and decision step.
//!
//! # Bytes per UAV per step
//!
//! Counted from real MAVLink 2 frames (unsigned) built by the `msg` crate's [`Encoder`]:
//!
//! - HMAAC, up: one `HMAAC_OBSERVATION` (the UAV's actual observation: its frame length varies
//!   with the grid's content, because MAVLink 2 drops trailing zero bytes, so it is averaged over
//!   every UAV and step of one random-walk episode on test layout 0 with the same N) and one
//!   `HMAAC_COORDINATION_GRADIENT` (`coord_dim` values); down: one `HMAAC_COORDINATION`. This is
//!   the traffic of training and of the deployed stack with online learning; frozen inference
//!   needs no gradient.
//! - MAAC, up: the UAV's own action as a one-entry `HMAAC_PEER_ACTIONS`; down: the team's actions
//!   of the previous step in `ceil(N / 18)` `HMAAC_PEER_ACTIONS` blocks (18 actions of dimension
//!   3 per block), all of which every UAV receives: the down traffic grows linearly with N.
//! - The random walk and the boustrophedon partition send nothing.
//!
//! The frontier baseline is left out of this study: its map exchange has no message in the
//! dialect, so it has no honest frame size.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use msg::HmaacMessage;
use msg::codec::Encoder;
use msg::ground_to_onboard::CoordinationAction;
use msg::ids::{CP_COMPONENT_ID, DEFAULT_CP_SYSTEM_ID, ONBOARD_COMPONENT_ID, Target, VehicleId};
use msg::onboard_to_ground::CoordinationGradient;
use msg::peer_actions::PeerActions;
use task::action::ACTION_DIM;
use task::observation::ObservationHeader;
use task::{ActionScaler, ObservationBuilder};
use world::World;

use super::figures::{over, series, write};
use super::panels::{self, Panel};
use super::protocol::{Lab, Method, SCALING_LOSS};
use crate::config::Config;

/// Columns of `scaling.csv`.
pub const SCALING_HEADER: &str = "agents,method,explored_mean,explored_std,collisions_uav_mean,\
collisions_uav_std,bytes_up_per_uav_step,bytes_down_per_uav_step,bytes_per_uav_step,seeds";

/// The methods of the scaling study.
pub const SCALING_METHODS: [Method; 4] = [
    Method::HmaacSet,
    Method::Maac,
    Method::RandomWalk,
    Method::Boustrophedon,
];

/// Bytes one UAV sends up and receives down per decision step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Traffic {
    /// UAV -> CP.
    pub up: f64,
    /// CP -> UAV.
    pub down: f64,
}

fn frame_len(encoder: &mut Encoder, message: &HmaacMessage) -> Result<usize> {
    Ok(encoder
        .encode_hmaac(message)
        .context("encoding a frame")?
        .len())
}

fn vehicle(i: usize) -> Result<VehicleId> {
    VehicleId::new(i).with_context(|| format!("vehicle index {i} out of range"))
}

/// Mean `HMAAC_OBSERVATION` frame length over one random-walk episode of `agents` UAVs.
pub fn observation_frame_bytes(config: &Config, agents: usize, horizon: u32) -> Result<f64> {
    let mut task = config.task;
    task.episode.horizon_steps = horizon;
    let mut world = World::new(
        &config.world,
        &task,
        agents,
        crate::eval::episode_seed(config.seed, 0),
    )
    .context("building the frame-size world")?;
    let builder = ObservationBuilder::new(&task);
    let scaler = ActionScaler::with_moves(&task, task::Moves::Velocity);
    let mut walk = crate::baselines::RandomWalk::new(agents);
    let mut rng = crate::baselines::random_walk::rng(config.seed);
    let mut encoder = Encoder::new(1, ONBOARD_COMPONENT_ID);
    let (mut total, mut frames) = (0usize, 0usize);
    let mut measure = |world: &World| -> Result<()> {
        for i in 0..world.vehicle_count() {
            let input = world
                .observation_input(i)
                .context("vehicle index in range")?;
            let header = ObservationHeader {
                target: Target::cp(DEFAULT_CP_SYSTEM_ID),
                step: world.steps(),
                episode: 0,
                vehicle: vehicle(i)?,
            };
            let message = HmaacMessage::Observation(builder.wire(&input, header));
            total += frame_len(&mut encoder, &message)?;
            frames += 1;
        }
        Ok(())
    };
    let mut failure = None;
    crate::episode::run(&mut world, &scaler, |w, a| {
        if failure.is_none()
            && let Err(e) = measure(w)
        {
            failure = Some(e);
        }
        walk.act(&mut rng, a);
    })
    .context("the frame-size episode")?;
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(total as f64 / frames.max(1) as f64)
}

/// HMAAC's traffic per UAV and step (see the [module docs](self)).
pub fn hmaac_traffic(config: &Config, agents: usize, horizon: u32) -> Result<Traffic> {
    let k = config.net.coord_dim;
    let mut uav = Encoder::new(1, ONBOARD_COMPONENT_ID);
    let mut cp = Encoder::new(DEFAULT_CP_SYSTEM_ID, CP_COMPONENT_ID);
    let values: Vec<f32> = (0..k).map(|j| 0.25 + 0.01 * j as f32).collect();
    let gradient = HmaacMessage::CoordinationGradient(CoordinationGradient {
        target: Target::cp(DEFAULT_CP_SYSTEM_ID),
        step: 7,
        episode: 0,
        vehicle: vehicle(0)?,
        gradient: values.clone(),
    });
    let coordination = HmaacMessage::Coordination(CoordinationAction {
        target: Target::onboard(vehicle(0)?),
        step: 7,
        episode: 0,
        action: values,
    });
    Ok(Traffic {
        up: observation_frame_bytes(config, agents, horizon)?
            + frame_len(&mut uav, &gradient)? as f64,
        down: frame_len(&mut cp, &coordination)? as f64,
    })
}

/// MAAC's traffic per UAV and step (see the [module docs](self)).
pub fn maac_traffic(agents: usize) -> Result<Traffic> {
    let action = vec![0.3f32, -0.6, 0.1];
    debug_assert_eq!(action.len(), ACTION_DIM);
    let mut uav = Encoder::new(1, ONBOARD_COMPONENT_ID);
    let mut cp = Encoder::new(DEFAULT_CP_SYSTEM_ID, CP_COMPONENT_ID);
    let own = HmaacMessage::PeerActions(PeerActions {
        target: Target::cp(DEFAULT_CP_SYSTEM_ID),
        step: 7,
        episode: 0,
        first_vehicle: vehicle(0)?,
        action_dim: ACTION_DIM as u8,
        actions: vec![Some(action.clone())],
    });
    let capacity = PeerActions::block_capacity(ACTION_DIM).max(1);
    let mut down = 0usize;
    for first in (0..agents).step_by(capacity) {
        let count = capacity.min(agents - first);
        let block = HmaacMessage::PeerActions(PeerActions {
            target: Target::BROADCAST,
            step: 7,
            episode: 0,
            first_vehicle: vehicle(first)?,
            action_dim: ACTION_DIM as u8,
            actions: vec![Some(action.clone()); count],
        });
        down += frame_len(&mut cp, &block)?;
    }
    Ok(Traffic {
        up: frame_len(&mut uav, &own)? as f64,
        down: down as f64,
    })
}

/// The traffic of `method` at `agents` UAVs (zero for methods without a link).
pub fn traffic(config: &Config, method: Method, agents: usize, horizon: u32) -> Result<Traffic> {
    match method {
        Method::Hmaac | Method::HmaacSet => hmaac_traffic(config, agents, horizon),
        Method::Maac => maac_traffic(agents),
        _ => Ok(Traffic::default()),
    }
}

/// Writes `DIR/scaling.csv` and `DIR/scaling.png` (explored cells and bytes per UAV per step
/// vs N), evaluated at p = [`SCALING_LOSS`].
pub fn scaling(lab: &mut Lab<'_>, config: &Config, out: &Path) -> Result<()> {
    let plan = lab.plan().clone();
    let mut csv = format!("{SCALING_HEADER}\n");
    let (mut explored, mut bytes) = (Vec::new(), Vec::new());
    for method in SCALING_METHODS {
        let (mut e, mut b) = (Vec::new(), Vec::new());
        for &n in &plan.scaling_agents {
            let trained = plan.scaling_trained(method, n);
            let reports = lab.over_seeds_trained_at(method, n, trained, SCALING_LOSS, false)?;
            let (em, es) = over(&reports, |r| r.explored().0);
            let (cm, cs) = over(&reports, |r| r.collisions_uav().0);
            let t = traffic(config, method, n, plan.horizon)?;
            writeln!(
                csv,
                "{n},{},{em:.4},{es:.4},{cm:.4},{cs:.4},{:.2},{:.2},{:.2},{}",
                method.name(),
                t.up,
                t.down,
                t.up + t.down,
                reports.len()
            )?;
            e.push((n as f64, em, es));
            b.push((n as f64, t.up + t.down, 0.0));
        }
        explored.push(series(method.label(), &e));
        if matches!(method, Method::HmaacSet | Method::Maac) {
            let mut s = series(method.label(), &b);
            s.band = None;
            bytes.push(s);
        }
    }
    write(&out.join("scaling.csv"), &csv)?;
    let png = out.join("scaling.png");
    let figure = [
        Panel {
            title: format!("(a) explored cells, p = {SCALING_LOSS}"),
            x_label: "number of agents".into(),
            y_label: "explored cells".into(),
            series: explored,
            colors: SCALING_METHODS.iter().map(|m| m.color()).collect(),
            y_from_zero: true,
        },
        Panel {
            title: "(b) radio traffic (MAVLink 2 frames)".into(),
            x_label: "number of agents".into(),
            y_label: "bytes per UAV per step (up + down)".into(),
            series: bytes,
            colors: vec![Method::HmaacSet.color(), Method::Maac.color()],
            y_from_zero: true,
        },
    ];
    panels::draw(&png, "Scaling: the set high-level policy vs MAAC", &figure)
        .with_context(|| format!("drawing {}", png.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maac_down_traffic_grows_with_n_and_hmaac_stays_flat() {
        let config = Config::embedded().unwrap();
        let m6 = maac_traffic(6).unwrap();
        let m50 = maac_traffic(50).unwrap();
        assert!(m50.down > 2.0 * m6.down, "{m6:?} {m50:?}");
        assert_eq!(m6.up, m50.up);
        let h6 = hmaac_traffic(&config, 6, 20).unwrap();
        let h50 = hmaac_traffic(&config, 50, 20).unwrap();
        assert_eq!(h6.down, h50.down);
        // The dialect table of docs/sitl.md: observation 78 B typical, gradient 88 B, coordination 87 B.
        assert!((60.0..=123.0 + 88.0).contains(&h6.up), "{h6:?}");
        assert!(h6.down > 12.0 && h6.down <= 87.0, "{h6:?}");
        assert_eq!(
            traffic(&config, Method::RandomWalk, 6, 20).unwrap(),
            Traffic::default()
        );
    }
}

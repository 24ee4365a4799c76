//! proptest strategies for every typed HMAAC message: the one definition of "any valid message",
//! used by this crate's property tests and (feature `strategies`) by the interop tool that feeds
//! pymavlink.

use proptest::collection::vec;
use proptest::prelude::*;

use crate::grid::PackedGrid;
use crate::ground_to_onboard::CoordinationAction;
use crate::ids::{MAX_VEHICLES, Target, VehicleId};
use crate::link_stats::{DirectionCounters, LinkStatistics};
use crate::message::HmaacMessage;
use crate::onboard_to_ground::{CoordinationGradient, Observation};
use crate::peer_actions::PeerActions;
use crate::sitl_to_onboard::{EgoGrid, GridFrame, RewardTerms, StepResult};
use crate::team_map::TeamMapBlock;

/// Any vehicle index.
pub fn vehicle() -> impl Strategy<Value = VehicleId> {
    (0..MAX_VEHICLES).prop_map(|i| VehicleId::new(i).expect("index below MAX_VEHICLES"))
}

/// Any target pair.
pub fn target() -> impl Strategy<Value = Target> {
    (any::<u8>(), any::<u8>()).prop_map(|(system, component)| Target { system, component })
}

/// A finite float in `lo..=hi`, with the edges and zero weighted in.
pub fn bounded(lo: f32, hi: f32) -> impl Strategy<Value = f32> {
    prop_oneof![1 => Just(lo), 1 => Just(hi), 1 => Just(0.0f32), 6 => lo..=hi]
}

/// Any finite float, tiny, huge and signed zeros included.
pub fn finite() -> impl Strategy<Value = f32> {
    any::<f32>().prop_filter("finite", |v| v.is_finite())
}

/// Any valid grid shape with random cells.
pub fn grid() -> impl Strategy<Value = PackedGrid> {
    let shapes: Vec<(u8, u8)> = (1u8..=21)
        .step_by(2)
        .flat_map(|side| (1u8..=8).map(move |ch| (side, ch)))
        .filter(|&(side, ch)| PackedGrid::new(side, ch).is_some())
        .collect();
    proptest::sample::select(shapes).prop_flat_map(|(side, ch)| {
        let cells = usize::from(side) * usize::from(side) * usize::from(ch);
        vec(any::<bool>(), cells).prop_map(move |bits| {
            let mut g = PackedGrid::new(side, ch).expect("shape was filtered");
            let s = usize::from(side);
            for (n, bit) in bits.into_iter().enumerate() {
                g.set(n / (s * s), n / s % s, n % s, bit);
            }
            g
        })
    })
}

/// Any valid observation upload.
pub fn observation() -> impl Strategy<Value = Observation> {
    (
        target(),
        any::<u32>(),
        any::<u32>(),
        vehicle(),
        vec(bounded(-4.0, 4.0), 0..=8),
        grid(),
    )
        .prop_map(
            |(target, step, episode, vehicle, scalars, grid)| Observation {
                target,
                step,
                episode,
                vehicle,
                layout: 2,
                scalars,
                grid,
            },
        )
}

/// Any valid coordination action.
pub fn coordination() -> impl Strategy<Value = CoordinationAction> {
    (
        target(),
        any::<u32>(),
        any::<u32>(),
        vec(bounded(-1.0, 1.0), 1..=16),
    )
        .prop_map(|(target, step, episode, action)| CoordinationAction {
            target,
            step,
            episode,
            action,
        })
}

/// Any valid coordination gradient.
pub fn gradient() -> impl Strategy<Value = CoordinationGradient> {
    (
        target(),
        any::<u32>(),
        any::<u32>(),
        vehicle(),
        vec(finite(), 1..=16),
    )
        .prop_map(
            |(target, step, episode, vehicle, gradient)| CoordinationGradient {
                target,
                step,
                episode,
                vehicle,
                gradient,
            },
        )
}

/// Any valid peer-action block.
pub fn peer_actions() -> impl Strategy<Value = PeerActions> {
    (1usize..=8)
        .prop_flat_map(|dim| {
            let capacity = PeerActions::block_capacity(dim);
            (Just(dim), 1..=capacity)
        })
        .prop_flat_map(|(dim, count)| {
            let entry = proptest::option::of(vec(bounded(-1.0, 1.0), dim));
            (
                target(),
                any::<u32>(),
                any::<u32>(),
                0..=(MAX_VEHICLES - count),
                Just(dim),
                vec(entry, count),
            )
        })
        .prop_map(|(target, step, episode, first, dim, actions)| PeerActions {
            target,
            step,
            episode,
            first_vehicle: VehicleId::new(first).expect("first + count <= MAX_VEHICLES"),
            action_dim: dim as u8,
            actions,
        })
}

fn cell() -> impl Strategy<Value = i16> {
    -1000i16..=1000
}

/// Any valid ego grid.
pub fn ego_grid() -> impl Strategy<Value = EgoGrid> {
    (
        target(),
        any::<u32>(),
        any::<u32>(),
        vehicle(),
        (cell(), cell()),
        prop_oneof![Just(GridFrame::LocalNed), Just(GridFrame::Body)],
        grid(),
    )
        .prop_map(
            |(target, step, time_boot_ms, vehicle, center_cell, frame, grid)| EgoGrid {
                target,
                step,
                time_boot_ms,
                vehicle,
                center_cell,
                frame,
                grid,
            },
        )
}

/// Any valid step result.
pub fn step_result() -> impl Strategy<Value = StepResult> {
    (
        (target(), any::<u32>(), any::<u32>(), vehicle()),
        (finite(), finite(), finite(), finite()),
        ((cell(), cell()), any::<u16>()),
        (
            any::<u8>(),
            any::<u8>(),
            any::<u8>(),
            any::<u8>(),
            any::<bool>(),
        ),
    )
        .prop_map(
            |(
                (target, step, episode, vehicle),
                (reward, explore, victim, collision),
                (cell, cells_new),
                (victims_detected, victims_new, collisions_uav, collisions_obstacle, done),
            )| StepResult {
                target,
                step,
                episode,
                vehicle,
                reward,
                terms: RewardTerms {
                    explore,
                    victim,
                    collision,
                },
                cell,
                cells_new,
                victims_detected,
                victims_new,
                collisions_uav,
                collisions_obstacle,
                done,
            },
        )
}

fn counters() -> impl Strategy<Value = DirectionCounters> {
    (any::<[u32; 5]>(), bounded(0.0, 60_000.0)).prop_map(|(c, latency_mean_ms)| DirectionCounters {
        sent: c[0],
        delivered: c[1],
        dropped: c[2],
        shadowed: c[3],
        duplicated: c[4],
        latency_mean_ms,
    })
}

/// Any valid link-statistics snapshot.
pub fn link_stats() -> impl Strategy<Value = LinkStatistics> {
    (target(), any::<u32>(), vehicle(), counters(), counters()).prop_map(
        |(target, time_boot_ms, vehicle, up, down)| LinkStatistics {
            target,
            time_boot_ms,
            vehicle,
            up,
            down,
        },
    )
}

/// Any valid team-map block: an area up to 1000 x 1000, a block that fits, random cells.
pub fn team_map() -> impl Strategy<Value = TeamMapBlock> {
    (1u16..=1000, 1u16..=1000)
        .prop_flat_map(|(rows, cols)| {
            let per = u16::from(TeamMapBlock::rows_per_block(cols));
            (Just((rows, cols)), 0..rows).prop_flat_map(move |((rows, cols), start)| {
                let most = per.min(rows - start).max(1);
                (
                    Just((rows, cols, start)),
                    1..=most,
                    target(),
                    any::<(u32, u32)>(),
                    vec(any::<(u16, u16)>(), 0..64),
                )
            })
        })
        .prop_map(|((rows, cols, start), n, target, key, cells)| {
            let n = u8::try_from(n).unwrap_or(u8::MAX);
            let mut block = TeamMapBlock::new(target, key, (rows, cols), start, n)
                .expect("the strategy draws shapes that fit");
            for (r, c) in cells {
                block.set(start + r % u16::from(n), c % cols);
            }
            block
        })
}

/// Any valid HMAAC message, every kind equally likely.
pub fn hmaac_message() -> impl Strategy<Value = HmaacMessage> {
    prop_oneof![
        observation().prop_map(HmaacMessage::Observation),
        coordination().prop_map(HmaacMessage::Coordination),
        gradient().prop_map(HmaacMessage::CoordinationGradient),
        peer_actions().prop_map(HmaacMessage::PeerActions),
        ego_grid().prop_map(HmaacMessage::EgoGrid),
        step_result().prop_map(HmaacMessage::StepResult),
        link_stats().prop_map(HmaacMessage::LinkStats),
        team_map().prop_map(HmaacMessage::TeamMap),
    ]
}

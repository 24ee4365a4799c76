//! The UAVs' *known* explored maps of `[net] share_team_map`: each UAV's own map merged with
//! every team map the CP sent it this episode (the greedy frontier baseline's rule), and the
//! observations built from them. Training ([`crate::train`]) and the frozen HMAAC team
//! ([`crate::trained`]) keep them alike.

use msg::team_map::TeamMapBlock;
use task::observation::ObservationInput;
use task::{ExploredMap, ObservationBuilder};
use world::World;

/// One known map per UAV.
#[derive(Debug, Clone)]
pub struct KnownMaps {
    area: task::GridSpec,
    maps: Vec<ExploredMap>,
}

impl KnownMaps {
    /// Empty maps of `area` for `agents` UAVs.
    pub fn new(area: &task::GridSpec, agents: usize) -> Self {
        Self {
            area: *area,
            maps: vec![ExploredMap::new(area); agents],
        }
    }

    /// Forgets everything (a new episode).
    pub fn reset(&mut self) {
        self.maps.iter_mut().for_each(ExploredMap::clear);
    }

    /// UAV `i` received the CP's team map as `HMAAC_TEAM_MAP` blocks (what the onboard merges
    /// too); blocks of another area are ignored.
    pub fn receive(&mut self, i: usize, blocks: &[TeamMapBlock]) {
        if let Some(m) = self.maps.get_mut(i) {
            for b in blocks {
                let _ = task::team_context::merge_block(m, &self.area, b);
            }
        }
    }

    /// Merges every UAV's own map in, then writes every UAV's observation with its known map
    /// as the explored channel.
    pub fn write_observations(
        &mut self,
        world: &World,
        builder: &ObservationBuilder,
        out: &mut [Vec<f32>],
    ) {
        for (i, (o, known)) in out.iter_mut().zip(&mut self.maps).enumerate() {
            let input = world.observation_input(i).expect("vehicle index in range");
            known.merge(input.own_map);
            let input = ObservationInput {
                own_map: known,
                ..input
            };
            builder
                .write(&input, o)
                .expect("buffer sized to the layout");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use task::observation::CHANNEL_EXPLORED;
    use task::{Cell, TaskConfig};
    use world::{EpisodeSeed, LayoutSeed, WorldConfig};

    #[test]
    fn the_explored_channel_shows_the_team_maps_received() {
        let task = TaskConfig::default();
        let seed = EpisodeSeed::new(LayoutSeed::Train(0), 1);
        let world = World::new(&WorldConfig::default(), &task, 2, seed).unwrap();
        let builder = ObservationBuilder::new(&task);
        let len = builder.layout().len();
        let own_only = |world: &World| {
            let mut out = vec![vec![0.0; len]; 2];
            crate::train::write_observations(world, &builder, &mut out);
            out
        };
        let mut known = KnownMaps::new(&task.area, 2);
        let mut out = vec![vec![0.0; len]; 2];
        known.write_observations(&world, &builder, &mut out);
        assert_eq!(out, own_only(&world), "nothing received: the own maps");
        // the CP's map: the cell one north of UAV 0 (grid row 2, column 3 of its window)
        let at = world
            .task()
            .area
            .cell_unbounded(world.vehicles()[0].position_ne_m);
        let mut team = ExploredMap::new(&task.area);
        team.mark(Cell::new(at.row + 1, at.col));
        let blocks =
            task::team_context::map_blocks(&team, &task.area, msg::ids::Target::BROADCAST, (0, 0));
        known.receive(0, &blocks);
        known.write_observations(&world, &builder, &mut out);
        let index = builder.layout().grid_index(CHANNEL_EXPLORED, 2, 3).unwrap();
        assert_eq!(out[0][index], 1.0);
        assert_eq!(own_only(&world)[0][index], 0.0);
        assert_eq!(out[1], own_only(&world)[1], "UAV 1 received nothing");
        known.reset();
        known.write_observations(&world, &builder, &mut out);
        assert_eq!(out, own_only(&world));
    }
}

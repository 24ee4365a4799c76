//! The checkpoint entries of a [`DdpgCore`] (both DDPG-style learners, [`super::UavLearner`]
//! and [`super::MaacLearner`]): the roles [`AgentNet::ALL`] in order, the online networks with
//! their Adam state, the targets without.

use crate::checkpoint::run::{AgentNames, AgentNet};
use crate::checkpoint::{LoadEntry, SaveEntry};
use crate::network::Network;

use super::ddpg::DdpgCore;

impl DdpgCore {
    /// `[actor, critic, target_actor, target_critic]` under `names` as save entries, the actor
    /// and the critic with their Adam state.
    pub(super) fn save_entries<'a>(&'a self, names: &'a AgentNames) -> Vec<SaveEntry<'a>> {
        let nets: [&dyn Network; 4] = [
            &self.actor,
            &self.critic,
            &self.target_actor,
            &self.target_critic,
        ];
        let mut adams = [&self.actor_adam, &self.critic_adam].into_iter();
        AgentNet::ALL
            .iter()
            .zip(nets)
            .map(|(&role, network)| SaveEntry {
                name: names.get(role),
                network,
                optimizer: adams.next(),
            })
            .collect()
    }

    /// The load counterpart of [`Self::save_entries`] under the four `names` in
    /// [`AgentNet::ALL`] order; with `optimizers`, the actor's and the critic's Adam state are
    /// restored too.
    pub(super) fn load_entries<'a>(
        &'a mut self,
        names: [&'a str; 4],
        optimizers: bool,
    ) -> [LoadEntry<'a>; 4] {
        let [actor, critic, target_actor, target_critic] = names;
        [
            LoadEntry {
                name: actor,
                network: &mut self.actor,
                optimizer: optimizers.then_some(&mut self.actor_adam),
            },
            LoadEntry {
                name: critic,
                network: &mut self.critic,
                optimizer: optimizers.then_some(&mut self.critic_adam),
            },
            LoadEntry {
                name: target_actor,
                network: &mut self.target_actor,
                optimizer: None,
            },
            LoadEntry {
                name: target_critic,
                network: &mut self.target_critic,
                optimizer: None,
            },
        ]
    }

    /// [`Self::load_entries`] under `names`, with the Adam state.
    pub(super) fn checkpoint_load_entries<'a>(
        &'a mut self,
        names: &'a AgentNames,
    ) -> Vec<LoadEntry<'a>> {
        self.load_entries(AgentNet::ALL.map(|r| names.get(r)), true)
            .into()
    }
}

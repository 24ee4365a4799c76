//! Checkpoint entries shared by the DDPG-style learners ([`super::UavLearner`],
//! [`super::MaacLearner`]): the roles [`AgentNet::ALL`] in order, the online networks with
//! their Adam state, the targets without.

use crate::adam::Adam;
use crate::checkpoint::run::{AgentNames, AgentNet};
use crate::checkpoint::{LoadEntry, SaveEntry};
use crate::network::Network;

/// `[actor, critic, target_actor, target_critic]` and `[actor_adam, critic_adam]` as save entries.
pub(super) fn ddpg_save_entries<'a>(
    names: &'a AgentNames,
    nets: [&'a dyn Network; 4],
    adams: [&'a Adam; 2],
) -> Vec<SaveEntry<'a>> {
    AgentNet::ALL
        .iter()
        .zip(nets)
        .enumerate()
        .map(|(i, (&role, network))| SaveEntry {
            name: names.get(role),
            network,
            optimizer: adams.get(i).copied(),
        })
        .collect()
}

/// The load counterpart of [`ddpg_save_entries`].
pub(super) fn ddpg_load_entries<'a>(
    names: &'a AgentNames,
    nets: [&'a mut dyn Network; 4],
    adams: [&'a mut Adam; 2],
) -> Vec<LoadEntry<'a>> {
    let mut adams = adams.into_iter();
    AgentNet::ALL
        .iter()
        .zip(nets)
        .map(|(&role, network)| LoadEntry {
            name: names.get(role),
            network,
            optimizer: adams.next(),
        })
        .collect()
}

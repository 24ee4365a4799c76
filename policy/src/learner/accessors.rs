//! [`ddpg_accessors`]: the public accessors HMAAC's [`super::UavLearner`] and MAAC's
//! [`super::MaacLearner`] both give of their [`super::ddpg::DdpgCore`], written once.

/// The public accessors both DDPG-style learners give of their `core: DdpgCore` field.
macro_rules! ddpg_accessors {
    () => {
        /// Width of one stored action: the continuous action, or the Gumbel head's one-hot.
        pub fn action_dim(&self) -> usize {
            self.core.action_dim()
        }
        /// The online actor.
        pub fn actor(&self) -> &$crate::actor::Actor {
            &self.core.actor
        }
        /// The online critic.
        pub fn critic(&self) -> &$crate::critic::Critic {
            &self.core.critic
        }
        /// The target actor `mu'`.
        pub fn target_actor(&self) -> &$crate::actor::Actor {
            &self.core.target_actor
        }
        /// The target critic `Q'`.
        pub fn target_critic(&self) -> &$crate::critic::Critic {
            &self.core.target_critic
        }
        /// The actor's optimiser.
        pub fn actor_adam(&self) -> &$crate::adam::Adam {
            &self.core.actor_adam
        }
        /// The critic's optimiser.
        pub fn critic_adam(&self) -> &$crate::adam::Adam {
            &self.core.critic_adam
        }
        /// The local replay `D_i` (MAAC's holds the team actions in its `coord` columns).
        pub fn replay(&self) -> &$crate::replay::ReplayBuffer {
            self.core.replay()
        }
        /// Minibatch size of [`Self::update`].
        pub fn batch_size(&self) -> usize {
            self.core.batch_size()
        }
        /// Whether the buffer holds at least one minibatch (so [`Self::update`] will step).
        pub fn ready(&self) -> bool {
            self.core.ready()
        }
        /// Restarts the exploration noise (call at each episode start).
        pub fn reset_noise(&mut self) {
            self.core.reset_noise();
        }
    };
}
pub(super) use ddpg_accessors;

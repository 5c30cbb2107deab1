//! [`ActionPolicies`] from `gvf_core`'s behaviour policy mu (Wiener walk with uniform resets)
//! and target policy pi (`N(a, sigma^2)`), driven by one seeded `StdRng`.

use gvf_baselines::policy::{BehaviourPolicy, TargetPolicy};
use gvf_core::policy_params::{BehaviourPolicyParams, TargetPolicyParams};
use rand::rngs::StdRng;
use rand::SeedableRng;

use crate::env::ActionPolicies;

/// mu and pi with their random stream.
pub struct CorePolicies {
    mu: BehaviourPolicy,
    pi: TargetPolicy,
    rng: StdRng,
}

impl CorePolicies {
    /// Seeded policies.
    pub fn new(behaviour: BehaviourPolicyParams, target: TargetPolicyParams, seed: u64) -> Self {
        CorePolicies {
            mu: BehaviourPolicy::new(behaviour, 0.0),
            pi: TargetPolicy::new(target),
            rng: StdRng::seed_from_u64(seed),
        }
    }
}

impl ActionPolicies for CorePolicies {
    fn reset(&mut self, initial: f32) {
        self.mu.set_action(initial);
    }

    fn behaviour(&mut self, prev: f32) -> f32 {
        self.mu.set_action(prev);
        self.mu.sample(&mut self.rng)
    }

    fn target(&mut self, prev: f32) -> f32 {
        self.pi.sample(prev, &mut self.rng)
    }
}

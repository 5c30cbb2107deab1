//! Target policy π and behaviour policy μ over the action (target speed, m/s).
//!
//! π (paper §IV-A): a_t ~ N(a_{t−1}, σ²), clamped to [a_min, a_max] — "what if I
//! keep doing what I'm doing?". μ: a Wiener-process random walk with its own σ
//! (the paper uses π's; a wider walk explores more) that, with probability
//! `reset_probability` per step, jumps to a uniform random action in
//! [a_min, a_max] and continues walking from there. Both take the caller's seeded
//! `rand::Rng`; their parameters are `gvf_core::policy_params`' (they go into model cards).

use gvf_core::policy_params::{BehaviourPolicyParams, TargetPolicyParams};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

fn clamp_action(a: f32, lo: f32, hi: f32) -> f32 {
    if a.is_finite() {
        a.clamp(lo, hi)
    } else {
        lo
    }
}

/// π: a_t ~ N(a_{t−1}, σ²) clamped to the action range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetPolicy {
    /// Parameters.
    pub params: TargetPolicyParams,
}

impl TargetPolicy {
    /// New target policy.
    pub fn new(params: TargetPolicyParams) -> Self {
        Self { params }
    }

    /// Samples a_t given a_{t−1}.
    pub fn sample(&self, prev_action_mps: f32, rng: &mut impl Rng) -> f32 {
        let p = &self.params;
        let n: f32 = StandardNormal.sample(rng);
        clamp_action(
            prev_action_mps + p.sigma_mps * n,
            p.min_action_mps,
            p.max_action_mps,
        )
    }

    /// Density of the unclamped Gaussian N(a_{t−1}, σ²) at `action_mps` (for
    /// importance ratios; the clamp's point masses at the bounds are ignored).
    pub fn density(&self, prev_action_mps: f32, action_mps: f32) -> f32 {
        let s = self.params.sigma_mps;
        let z = (action_mps - prev_action_mps) / s;
        (-0.5 * z * z).exp() / (s * (2.0 * std::f32::consts::PI).sqrt())
    }
}

/// μ: random walk with occasional uniform resets (stateful: remembers the last action).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BehaviourPolicy {
    /// Parameters.
    pub params: BehaviourPolicyParams,
    action_mps: f32,
}

impl BehaviourPolicy {
    /// New behaviour policy starting at `initial_action_mps` (clamped).
    pub fn new(params: BehaviourPolicyParams, initial_action_mps: f32) -> Self {
        Self {
            action_mps: clamp_action(
                initial_action_mps,
                params.min_action_mps,
                params.max_action_mps,
            ),
            params,
        }
    }

    /// The last action, m/s.
    pub fn action_mps(&self) -> f32 {
        self.action_mps
    }

    /// Sets the current action (e.g. at an episode start).
    pub fn set_action(&mut self, action_mps: f32) {
        self.action_mps = clamp_action(
            action_mps,
            self.params.min_action_mps,
            self.params.max_action_mps,
        );
    }

    /// Samples the next action and remembers it.
    pub fn sample(&mut self, rng: &mut impl Rng) -> f32 {
        let p = &self.params;
        let next = if rng.random::<f32>() < p.reset_probability {
            rng.random_range(p.min_action_mps..=p.max_action_mps)
        } else {
            let n: f32 = StandardNormal.sample(rng);
            self.action_mps + p.sigma_mps * n
        };
        self.action_mps = clamp_action(next, p.min_action_mps, p.max_action_mps);
        self.action_mps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    #[test]
    fn target_policy_statistics_and_bounds() {
        let pi = TargetPolicy::new(TargetPolicyParams {
            sigma_mps: 1.0,
            min_action_mps: 0.0,
            max_action_mps: 30.0,
        });
        let mut rng = StdRng::seed_from_u64(7);
        let n = 20_000;
        let xs: Vec<f32> = (0..n).map(|_| pi.sample(15.0, &mut rng)).collect();
        let mean = xs.iter().sum::<f32>() / n as f32;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n as f32;
        assert!((mean - 15.0).abs() < 0.05, "{mean}");
        assert!((var.sqrt() - 1.0).abs() < 0.05, "{var}");
        for _ in 0..1000 {
            let a = pi.sample(29.9, &mut rng);
            assert!((0.0..=30.0).contains(&a));
            let b = pi.sample(0.05, &mut rng);
            assert!((0.0..=30.0).contains(&b));
        }
        assert!((pi.density(0.0, 0.0) - 0.398_942_3).abs() < 1e-6);
    }

    #[test]
    fn behaviour_policy_walks_and_resets() {
        let p = BehaviourPolicyParams {
            sigma_mps: 0.2,
            reset_probability: 0.05,
            min_action_mps: 0.0,
            max_action_mps: 30.0,
        };
        let mut mu = BehaviourPolicy::new(p, 10.0);
        let mut rng = StdRng::seed_from_u64(3);
        let (mut jumps, mut prev) = (0, mu.action_mps());
        let steps = 20_000;
        for _ in 0..steps {
            let a = mu.sample(&mut rng);
            assert!((0.0..=30.0).contains(&a));
            if (a - prev).abs() > 1.5 {
                jumps += 1; // > 7.5 σ: only a reset does that
            }
            prev = a;
        }
        // Expected jumps ≈ steps·p·P(|U − a| > 1.5) ≈ 1000·0.9.
        assert!((700..1100).contains(&jumps), "{jumps}");
        let mut a = StdRng::seed_from_u64(9);
        let mut b = StdRng::seed_from_u64(9);
        let mut m1 = BehaviourPolicy::new(p, 5.0);
        let mut m2 = BehaviourPolicy::new(p, 5.0);
        for _ in 0..100 {
            assert_eq!(m1.sample(&mut a), m2.sample(&mut b));
        }
    }

    #[test]
    fn behaviour_without_resets_is_a_random_walk() {
        let p = BehaviourPolicyParams {
            sigma_mps: 0.3,
            reset_probability: 0.0,
            min_action_mps: -1e6,
            max_action_mps: 1e6,
        };
        let mut mu = BehaviourPolicy::new(p, 0.0);
        let mut rng = StdRng::seed_from_u64(1);
        let mut steps = Vec::new();
        let mut prev = 0.0;
        for _ in 0..10_000 {
            let a = mu.sample(&mut rng);
            steps.push(a - prev);
            prev = a;
        }
        let sd = (steps.iter().map(|s| s * s).sum::<f32>() / steps.len() as f32).sqrt();
        assert!((sd - 0.3).abs() < 0.01, "{sd}");
    }
}

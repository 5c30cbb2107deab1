//! Parameters of the target policy π and the behaviour policy μ over the action (target
//! speed, m/s), with their validation: serde structs carried by model cards. The policies
//! themselves (their sampling) are `gvf_baselines::policy`'s; the daemon only reads cards.

use serde::{Deserialize, Serialize};

use crate::control::ParamError;

/// σ finite and ≥ 0, a finite action range with min ≤ max.
fn check_walk(sigma_mps: f32, min_mps: f32, max_mps: f32) -> Result<(), ParamError> {
    if !(sigma_mps.is_finite() && sigma_mps >= 0.0) {
        return Err(ParamError::new(
            "sigma_mps",
            format!("{sigma_mps} must be finite and >= 0"),
        ));
    }
    if !(min_mps.is_finite() && max_mps.is_finite() && min_mps <= max_mps) {
        return Err(ParamError::new(
            "max_action_mps",
            format!("[{min_mps}, {max_mps}] must be a finite range with min <= max"),
        ));
    }
    Ok(())
}

/// Target-policy parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetPolicyParams {
    /// Standard deviation σ of the step, m/s.
    pub sigma_mps: f32,
    /// Lowest action, m/s.
    pub min_action_mps: f32,
    /// Highest action, m/s.
    pub max_action_mps: f32,
}

impl TargetPolicyParams {
    /// Checks σ and the action range.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_walk(self.sigma_mps, self.min_action_mps, self.max_action_mps)
    }
}

impl Default for TargetPolicyParams {
    fn default() -> Self {
        Self {
            sigma_mps: 0.5,
            min_action_mps: 0.0,
            max_action_mps: 35.0,
        }
    }
}

/// Behaviour-policy parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BehaviourPolicyParams {
    /// Standard deviation σ of the random-walk step, m/s.
    pub sigma_mps: f32,
    /// Probability per step of jumping to a uniform random action.
    pub reset_probability: f32,
    /// Lowest action, m/s.
    pub min_action_mps: f32,
    /// Highest action, m/s.
    pub max_action_mps: f32,
}

impl BehaviourPolicyParams {
    /// Checks σ, the reset probability (in [0, 1]) and the action range.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_walk(self.sigma_mps, self.min_action_mps, self.max_action_mps)?;
        if !(0.0..=1.0).contains(&self.reset_probability) {
            return Err(ParamError::new(
                "reset_probability",
                format!("{} must be in [0, 1]", self.reset_probability),
            ));
        }
        Ok(())
    }
}

impl Default for BehaviourPolicyParams {
    fn default() -> Self {
        Self {
            sigma_mps: 0.5,
            reset_probability: 0.01,
            min_action_mps: 0.0,
            max_action_mps: 35.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_are_validated() {
        TargetPolicyParams::default().validate().unwrap();
        BehaviourPolicyParams::default().validate().unwrap();
        for sigma in [-0.1, f32::NAN, f32::INFINITY] {
            let t = TargetPolicyParams {
                sigma_mps: sigma,
                ..Default::default()
            };
            assert_eq!(t.validate().unwrap_err().field, "sigma_mps", "{sigma}");
        }
        let b = BehaviourPolicyParams {
            reset_probability: 1.5,
            ..Default::default()
        };
        assert_eq!(b.validate().unwrap_err().field, "reset_probability");
        let b = BehaviourPolicyParams {
            max_action_mps: -1.0,
            ..Default::default()
        };
        assert_eq!(b.validate().unwrap_err().field, "max_action_mps");
    }
}

//! `[rear_aware]`: the rule controller's rear-aware mode (candidate target speeds asked of the
//! front and rear GVFs while the rear alert is raised), its switch and its conversion to
//! `gvf_core`'s parameters.

use gvf_core::control::{AlertLevel, RearAwareParams};
use serde::{Deserialize, Serialize};

use super::{Config, Invalid};

/// `[rear_aware]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RearAwareConfig {
    /// The switch: off, the rule controller's command goes out as it is.
    pub enabled: bool,
    /// The alert level from which the mode acts: `danger` or `caution`.
    pub trigger: RearAwareTrigger,
    /// Candidate target speeds per tick, in [2, 21].
    pub candidates: usize,
    /// The highest candidate is at most this far above the ego speed (or the rule's command, if
    /// that is higher), m/s.
    pub span_mps: f64,
    /// Rear predictions within this of the best count as equal; the fastest of them is taken.
    pub rear_tie: f32,
    /// Gap bound: the ego's response time in the RSS distance, s.
    pub response_time_s: f32,
    /// Gap bound: the ego's braking after its response time in the RSS distance, m/s².
    pub brake_mps2: f32,
}

/// `rear_aware.trigger`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RearAwareTrigger {
    /// The rear alert at caution or danger.
    Caution,
    /// The rear alert at danger.
    Danger,
}

impl Default for RearAwareConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            trigger: RearAwareTrigger::Danger,
            candidates: 21,
            span_mps: 3.0,
            rear_tie: 0.02,
            response_time_s: 0.5,
            brake_mps2: 6.0,
        }
    }
}

impl RearAwareConfig {
    /// The mode's parameters in `config` (β1, d_min, the set speed and the `[rss]` lead
    /// braking come from their own sections).
    pub fn params(&self, config: &Config) -> RearAwareParams {
        RearAwareParams {
            candidates: self.candidates,
            span_mps: self.span_mps,
            rear_tie: self.rear_tie,
            trigger: match self.trigger {
                RearAwareTrigger::Caution => AlertLevel::Caution,
                RearAwareTrigger::Danger => AlertLevel::Danger,
            },
            front_threshold: config.controller.beta1,
            d_min_m: f64::from(config.perception.zones.d_min_m),
            rss: gvf_core::rss::RssParams {
                response_time_s: self.response_time_s,
                min_brake_mps2: self.brake_mps2,
                ..config.rss
            },
            v_target_mps: config.controller.v_target_mps,
        }
    }

    pub(super) fn validate(&self, config: &Config) -> Result<(), Invalid> {
        self.params(config).validate().or_else(|e| {
            let field = match e.field {
                "min_brake_mps2" => "brake_mps2",
                "max_brake_mps2" => "rss.max_brake_mps2",
                "max_accel_mps2" => "rss.max_accel_mps2",
                f => f,
            };
            let field = if field.starts_with("rss.") {
                field.to_string()
            } else {
                format!("rear_aware.{field}")
            };
            Invalid::field(&field, e.reason)
        })
    }
}

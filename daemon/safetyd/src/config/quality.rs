//! `[quality]`: the online prediction-quality monitor (windows, the factor over the cards'
//! held-out RMSE, counted ticks, hysteresis, `gvf_quality_t`'s period) and the fallback
//! controller used while the predictions are flagged unreliable; their conversion to
//! `gvf_core`'s parameters.

use gvf_core::control::FallbackParams;
use gvf_core::policy_params::TargetPolicyParams;
use gvf_core::quality::QualityParams;
use gvf_core::rss::RssParams;
use gvf_core::GAMMAS;
use serde::{Deserialize, Serialize};

use super::Invalid;

/// `[quality]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QualityConfig {
    /// Length of the short sliding window, s.
    pub short_window_s: f64,
    /// Length of the long sliding window, s (≥ the short one).
    pub long_window_s: f64,
    /// A front-model window whose RMSE exceeds `factor_front` × the card's held-out RMSE (at
    /// least `rmse_floor`) sets `STATUS_PREDICTIONS_UNRELIABLE`.
    pub factor_front: f64,
    /// The same for the rear model.
    pub factor_rear: f64,
    /// The same for the speed model.
    pub factor_speed: f64,
    /// Where a model card carries a closed-loop reference for a window (`gvf-tools quality
    /// --calibrate`), that window sets the flag when its RMSE, |bias| or mean |TD error|
    /// exceeds this × the reference's, and the card's held-out RMSE and `factor_*` are not
    /// used for it.
    pub closed_loop_factor: f64,
    /// The flag clears once every window stays below this fraction of its threshold for
    /// `clear_hold_s`, in (0, 1].
    pub clear_fraction: f64,
    /// Smallest reference RMSE, whatever the card says.
    pub rmse_floor: f64,
    /// A window takes part only with at least this many counted ticks.
    pub min_counted_ticks: usize,
    /// How long the clear condition must hold, s.
    pub clear_hold_s: f64,
    /// A tick counts as following the target policy when the applied target speed moved by at
    /// most this many of the policy's σ (from the front model's card) since the previous tick.
    pub spread_sigmas: f64,
    /// A return counts only if its actions stay this many of the policy's σ × √n inside the
    /// policy's action range (n: the return's ticks): at a bound (standing still, top speed)
    /// the target policy's clamped walk drifts away, a controller holding it does not.
    pub bound_sigmas: f64,
    /// Period of `gvf_quality_t`, s (on the tick grid).
    pub publish_period_s: f64,
    /// While the flag is set, the fallback controller commands (`MODE_FALLBACK`); false: the
    /// flag is only reported.
    pub fallback: bool,
    /// Gap the fallback keeps free beyond the RSS safe distance, m.
    pub fallback_margin_m: f64,
    /// The fallback's fastest ramp-down of the command, m/s².
    pub fallback_decel_mps2: f64,
    /// The fallback's fastest ramp-up of the command, m/s².
    pub fallback_accel_mps2: f64,
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            short_window_s: 10.0,
            long_window_s: 60.0,
            // Set from the worst nominal closed-loop windows (`gvf-tools quality --world
            // nominal --seed 2`, docs/reliability.md) with a margin of about 1.5: under the
            // daemon's own controller the safety GVFs' errors run to 7.7 (front) and 5.9 (rear)
            // times their held-out RMSE under the target policy, the speed GVF's to 1.5.
            factor_front: 12.0,
            factor_rear: 9.0,
            factor_speed: 3.0,
            closed_loop_factor: 2.0,
            clear_fraction: 0.67,
            rmse_floor: 0.02,
            min_counted_ticks: 100,
            clear_hold_s: 5.0,
            spread_sigmas: 3.0,
            bound_sigmas: 2.0,
            publish_period_s: 1.0,
            fallback: true,
            fallback_margin_m: 5.0,
            fallback_decel_mps2: 6.0,
            fallback_accel_mps2: 1.0,
        }
    }
}

fn ticks(seconds: f64, period_s: f64) -> usize {
    (seconds / period_s).round().max(0.0) as usize
}

impl QualityConfig {
    /// The monitor's parameters at a tick period of `period_s`, for the target policy
    /// `target` (its σ and action range).
    pub fn params(&self, period_s: f64, target: &TargetPolicyParams) -> QualityParams {
        let target_sigma_mps = target.sigma_mps;
        QualityParams {
            gammas: GAMMAS,
            window_ticks: [
                ticks(self.short_window_s, period_s),
                ticks(self.long_window_s, period_s),
            ],
            spread_mps: (self.spread_sigmas * f64::from(target_sigma_mps)) as f32,
            action_range_mps: [target.min_action_mps, target.max_action_mps],
            bound_margin_mps: (self.bound_sigmas * f64::from(target_sigma_mps)) as f32,
            factor: [self.factor_front, self.factor_rear, self.factor_speed],
            closed_loop_factor: self.closed_loop_factor,
            clear_fraction: self.clear_fraction,
            rmse_floor: self.rmse_floor,
            min_counted_ticks: self.min_counted_ticks,
            clear_hold_ticks: ticks(self.clear_hold_s, period_s),
        }
    }

    /// The fallback controller's parameters.
    pub fn fallback_params(
        &self,
        rss: RssParams,
        v_target_mps: f64,
        period_s: f64,
    ) -> FallbackParams {
        FallbackParams {
            rss,
            margin_m: self.fallback_margin_m,
            decel_mps2: self.fallback_decel_mps2,
            accel_mps2: self.fallback_accel_mps2,
            v_target_mps,
            nominal_dt_s: period_s,
        }
    }

    /// Publish every this many ticks (at least 1).
    pub fn publish_period_ticks(&self, period_s: f64) -> usize {
        ticks(self.publish_period_s, period_s).max(1)
    }

    pub(super) fn validate(
        &self,
        period_s: f64,
        rss: RssParams,
        v_target_mps: f64,
    ) -> Result<(), Invalid> {
        for (field, v, lo, hi) in [
            ("quality.short_window_s", self.short_window_s, 1.0, 3600.0),
            ("quality.long_window_s", self.long_window_s, 1.0, 3600.0),
            ("quality.clear_hold_s", self.clear_hold_s, 0.0, 3600.0),
            ("quality.spread_sigmas", self.spread_sigmas, 0.0, 100.0),
            ("quality.bound_sigmas", self.bound_sigmas, 0.0, 100.0),
            (
                "quality.publish_period_s",
                self.publish_period_s,
                0.05,
                3600.0,
            ),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Invalid::field(field, format!("{v} must be in [{lo}, {hi}]"));
            }
        }
        if self.long_window_s < self.short_window_s {
            return Invalid::field(
                "quality.long_window_s",
                format!(
                    "{} must be >= short_window_s = {}",
                    self.long_window_s, self.short_window_s
                ),
            );
        }
        // The default target policy here: the spread and margin are checked above, the rest
        // does not depend on it (the cards' policies are checked when they load).
        self.params(period_s, &TargetPolicyParams::default())
            .validate()
            .or_else(|e| Invalid::field(&format!("quality.{}", e.field), e.reason))?;
        self.fallback_params(rss, v_target_mps, period_s)
            .validate()
            .or_else(|e| {
                let field = match e.field {
                    "decel_mps2" | "accel_mps2" | "margin_m" => {
                        format!("quality.fallback_{}", e.field)
                    }
                    other => format!("rss.{other}"),
                };
                Invalid::field(&field, e.reason)
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(c: &QualityConfig) -> Result<(), Invalid> {
        c.validate(0.05, RssParams::default(), 27.0)
    }

    #[test]
    fn defaults_validate_and_convert_to_ticks() {
        let c = QualityConfig::default();
        check(&c).unwrap();
        let p = c.params(
            0.05,
            &TargetPolicyParams {
                sigma_mps: 0.1,
                ..TargetPolicyParams::default()
            },
        );
        assert_eq!(p.window_ticks, [200, 1200]);
        assert_eq!(p.clear_hold_ticks, 100);
        assert!((p.spread_mps - 0.3).abs() < 1e-6);
        assert_eq!(c.publish_period_ticks(0.05), 20);
    }

    #[test]
    fn every_key_is_range_checked() {
        type Case = (fn(&mut QualityConfig), &'static str);
        let cases: [Case; 14] = [
            (|c| c.short_window_s = 0.0, "short_window_s"),
            (|c| c.long_window_s = 5.0, "long_window_s"),
            (|c| c.long_window_s = f64::NAN, "long_window_s"),
            (|c| c.factor_front = -1.0, "factor_front"),
            (|c| c.closed_loop_factor = 0.0, "closed_loop_factor"),
            (|c| c.clear_fraction = 1.5, "clear_fraction"),
            (|c| c.rmse_floor = f64::INFINITY, "rmse_floor"),
            (|c| c.min_counted_ticks = 0, "min_counted_ticks"),
            (|c| c.min_counted_ticks = 201, "min_counted_ticks"),
            (|c| c.spread_sigmas = -1.0, "spread_sigmas"),
            (|c| c.bound_sigmas = f64::NAN, "bound_sigmas"),
            (|c| c.publish_period_s = 0.0, "publish_period_s"),
            (|c| c.fallback_decel_mps2 = 0.0, "fallback_decel_mps2"),
            (|c| c.fallback_margin_m = -2.0, "fallback_margin_m"),
        ];
        for (set, key) in cases {
            let mut c = QualityConfig::default();
            set(&mut c);
            assert_eq!(check(&c).unwrap_err().field, format!("quality.{key}"));
        }
    }
}

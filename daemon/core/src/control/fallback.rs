//! The conservative fallback controller the daemon uses while its predictions are flagged
//! unreliable: no learned prediction, only the tracked lead and the RSS safe distance.
//!
//! The allowed speed is the largest ego speed whose RSS minimum safe distance to the tracked
//! lead (at the lead's speed) fits in the measured gap, minus a margin, and the set speed when
//! no lead is tracked; the command moves towards it at most at the configured rates:
//!
//! ```text
//! d_min(v) = v ρ + ½ a ρ² + (v + ρ a)² / (2 b_min) − v_f² / (2 b_max)
//! v_allowed = max { v ≥ 0 : d_min(v) ≤ gap − margin }
//! ```

use super::{check_ranges, tick_dt_s, ParamError};
use crate::rss::RssParams;

/// Parameters of [`FallbackController`].
#[derive(Debug, Clone, PartialEq)]
pub struct FallbackParams {
    /// The RSS parameters (the daemon's `[rss]`).
    pub rss: RssParams,
    /// Gap kept free beyond the RSS distance, m.
    pub margin_m: f64,
    /// Fastest ramp-down of the command, m/s².
    pub decel_mps2: f64,
    /// Fastest ramp-up of the command, m/s².
    pub accel_mps2: f64,
    /// Upper clamp of the command (the driver's set speed), m/s.
    pub v_target_mps: f64,
    /// Nominal tick interval, used for the first tick.
    pub nominal_dt_s: f64,
}

impl FallbackParams {
    /// Checks the rates, margin, set speed and the RSS braking parameters.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_ranges(
            &[
                ("decel_mps2", self.decel_mps2),
                ("accel_mps2", self.accel_mps2),
                ("v_target_mps", self.v_target_mps),
                ("nominal_dt_s", self.nominal_dt_s),
                ("min_brake_mps2", f64::from(self.rss.min_brake_mps2)),
                ("max_brake_mps2", f64::from(self.rss.max_brake_mps2)),
            ],
            &[
                ("margin_m", self.margin_m),
                ("response_time_s", f64::from(self.rss.response_time_s)),
                ("max_accel_mps2", f64::from(self.rss.max_accel_mps2)),
            ],
        )
    }
}

/// One tick's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FallbackInput {
    /// Tracked gap to the lead from the front bumper, m (`None` without a lead).
    pub lead_gap_m: Option<f32>,
    /// The lead's speed, m/s (ego speed plus the tracked range rate).
    pub lead_speed_mps: f32,
    /// The previous command, m/s.
    pub a_prev_mps: f64,
}

/// One tick's output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FallbackOutput {
    /// Commanded target speed, m/s, in [0, v_target].
    pub target_speed_mps: f64,
    /// The speed the RSS distance allows (before the ramp), m/s.
    pub allowed_speed_mps: f64,
}

/// The largest `v ≥ 0` with `d_min(v, v_f) ≤ gap_m` (0 when even standing still is too close).
pub fn rss_allowed_speed_mps(gap_m: f64, lead_speed_mps: f64, p: &RssParams) -> f64 {
    let rho = f64::from(p.response_time_s);
    let a = f64::from(p.max_accel_mps2);
    let b = f64::from(p.min_brake_mps2);
    let vf = lead_speed_mps.max(0.0);
    // d_min(v) = A v² + B v + C with
    let qa = 1.0 / (2.0 * b);
    let qb = rho + rho * a / b;
    let qc = 0.5 * a * rho * rho + (rho * a).powi(2) / (2.0 * b)
        - vf * vf / (2.0 * f64::from(p.max_brake_mps2))
        - gap_m;
    if qc >= 0.0 {
        return 0.0;
    }
    (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa)
}

/// The fallback controller's state (the previous tick time, for the ramp).
#[derive(Debug, Clone)]
pub struct FallbackController {
    params: FallbackParams,
    prev_now_us: Option<i64>,
}

impl FallbackController {
    /// A controller with validated parameters.
    pub fn new(params: FallbackParams) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            params,
            prev_now_us: None,
        })
    }

    /// Forget the previous tick (when another controller took over in between).
    pub fn reset(&mut self) {
        self.prev_now_us = None;
    }

    /// One step: move the command towards the RSS-allowed speed.
    pub fn process(&mut self, now_us: i64, input: &FallbackInput, out: &mut FallbackOutput) {
        let p = &self.params;
        let dt_s = tick_dt_s(self.prev_now_us, now_us, p.nominal_dt_s);
        self.prev_now_us = Some(now_us);
        let allowed = match input.lead_gap_m {
            Some(gap) if gap.is_finite() => rss_allowed_speed_mps(
                f64::from(gap) - p.margin_m,
                if input.lead_speed_mps.is_finite() {
                    f64::from(input.lead_speed_mps)
                } else {
                    0.0
                },
                &p.rss,
            ),
            _ => p.v_target_mps,
        }
        .min(p.v_target_mps);
        let a_prev = if input.a_prev_mps.is_finite() {
            input.a_prev_mps
        } else {
            0.0
        };
        let a = allowed.clamp(a_prev - p.decel_mps2 * dt_s, a_prev + p.accel_mps2 * dt_s);
        out.target_speed_mps = a.clamp(0.0, p.v_target_mps);
        out.allowed_speed_mps = allowed;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rss::min_safe_distance_m;

    fn params() -> FallbackParams {
        FallbackParams {
            rss: RssParams::default(),
            margin_m: 5.0,
            decel_mps2: 6.0,
            accel_mps2: 1.0,
            v_target_mps: 27.0,
            nominal_dt_s: 0.05,
        }
    }

    #[test]
    fn the_allowed_speed_is_the_root_of_the_rss_distance() {
        let rss = RssParams::default();
        for (gap, vf) in [(50.0, 20.0), (80.0, 0.0), (20.0, 10.0), (150.0, 30.0)] {
            let v = rss_allowed_speed_mps(gap, vf, &rss);
            assert!(v > 0.0, "{gap} {vf}");
            let d = min_safe_distance_m(v as f32, vf as f32, &rss);
            assert!(
                (f64::from(d) - gap).abs() < 1e-3,
                "gap {gap}, vf {vf}: v {v}, d {d}"
            );
        }
        // Hand-computed: ρ = 1, a = 3.5, b_min = 4, b_max = 8, stopped lead:
        // d_min(v) = v + 1.75 + (v + 3.5)²/8; at v = 1: 1 + 1.75 + 2.53125 = 5.28125.
        let v = rss_allowed_speed_mps(5.28125, 0.0, &rss);
        assert!((v - 1.0).abs() < 1e-9, "{v}");
        // Too close even to stand: d_min(0) = 1.75 + 12.25/8 = 3.28125.
        assert_eq!(rss_allowed_speed_mps(3.0, 0.0, &rss), 0.0);
    }

    #[test]
    fn the_command_ramps_towards_the_allowed_speed() {
        let mut c = FallbackController::new(params()).unwrap();
        let mut out = FallbackOutput::default();
        // A stopped vehicle 30 m ahead at 25 m/s: brake at the ramp limit, 6 m/s² · 0.05 s.
        let input = FallbackInput {
            lead_gap_m: Some(30.0),
            lead_speed_mps: 0.0,
            a_prev_mps: 25.0,
        };
        c.process(0, &input, &mut out);
        assert!((out.target_speed_mps - 24.7).abs() < 1e-9);
        assert!(out.allowed_speed_mps < 10.0);
        // No lead: up to the set speed at 1 m/s².
        let free = FallbackInput {
            lead_gap_m: None,
            lead_speed_mps: 0.0,
            a_prev_mps: 20.0,
        };
        c.process(50_000, &free, &mut out);
        assert!((out.target_speed_mps - 20.05).abs() < 1e-9);
        assert_eq!(out.allowed_speed_mps, 27.0);
        // Close enough to the allowed speed: it is reached.
        let near = FallbackInput {
            a_prev_mps: out.allowed_speed_mps - 0.01,
            ..free
        };
        c.process(100_000, &near, &mut out);
        assert_eq!(out.target_speed_mps, 27.0);
    }

    #[test]
    fn parameters_are_validated() {
        params().validate().unwrap();
        let mut p = params();
        p.decel_mps2 = 0.0;
        assert_eq!(p.validate().unwrap_err().field, "decel_mps2");
        let mut p = params();
        p.margin_m = -1.0;
        assert_eq!(p.validate().unwrap_err().field, "margin_m");
        let mut p = params();
        p.rss.min_brake_mps2 = f32::NAN;
        assert_eq!(p.validate().unwrap_err().field, "min_brake_mps2");
    }
}

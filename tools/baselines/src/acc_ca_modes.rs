//! ACC/CA danger assessment after Moon, Moon & Yi (2009): inverse
//! time-to-collision, braking-critical and warning distances, the
//! non-dimensional warning index, and the safe / warning / dangerous modes.
//!
//! ```text
//! v_cl   = v_s − v_p                       closing speed (> 0 closing)
//! TTC⁻¹  = v_cl / c                        1/s
//! d_br   = v_cl·T_s + (v_s² − v_p²)/(2·a_max)     both brake at a_max, ego after the system delay T_s
//! d_w    = d_br + v_s·T_w                  plus the distance covered in the warning time T_w
//! x      = (c − d_br)/(d_w − d_br)         x ≥ 1 safe side of d_w, x < 0 inside d_br
//! ```
//! The exact constants of the original are not published; ours are
//! documented in docs/baselines.md.

/// Physical parameters of the danger measures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DangerParams {
    /// System delay T_s (sensing + actuation), s.
    pub system_delay_s: f64,
    /// Maximum deceleration a_max (positive), m/s².
    pub max_decel_mps2: f64,
    /// Warning time T_w added on top of d_br, s.
    pub warning_time_s: f64,
}

/// Thresholds on (x, TTC⁻¹) that select the mode, with hysteresis on the
/// way out of the dangerous mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeThresholds {
    /// Warning when x < this (or TTC⁻¹ above `ttc_inv_warn`).
    pub x_warn: f64,
    /// Dangerous when x < this (or TTC⁻¹ above `ttc_inv_danger`).
    pub x_danger: f64,
    /// TTC⁻¹ above which the situation is at least "warning", 1/s.
    pub ttc_inv_warn: f64,
    /// TTC⁻¹ above which the situation is "dangerous", 1/s.
    pub ttc_inv_danger: f64,
    /// Leave "dangerous" only once x exceeds `x_danger + exit_margin`.
    pub exit_margin: f64,
}

/// Driving situation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AccCaMode {
    /// Normal following: comfort LQ weights.
    Safe,
    /// Uncomfortably close or closing fast: safety LQ weights, full
    /// deceleration range.
    Warning,
    /// Collision imminent: maximum braking.
    Dangerous,
}

/// The danger measures of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Danger {
    /// Inverse time to collision, 1/s (≤ 0 when opening).
    pub ttc_inv_per_s: f64,
    /// Braking-critical distance, m.
    pub d_br_m: f64,
    /// Warning distance, m.
    pub d_w_m: f64,
    /// Warning index x.
    pub warning_index: f64,
}

/// Compute the danger measures for clearance `c_m`, ego speed `v_s` and
/// lead speed `v_p` (m/s, lead clamped at ≥ 0).
pub fn danger(p: &DangerParams, c_m: f64, v_s_mps: f64, v_p_mps: f64) -> Danger {
    let v_s = v_s_mps.max(0.0);
    let v_p = v_p_mps.max(0.0);
    let v_cl = v_s - v_p;
    let c = c_m.max(0.01);
    let ttc_inv_per_s = v_cl / c;
    let d_br_m = v_cl * p.system_delay_s + (v_s * v_s - v_p * v_p) / (2.0 * p.max_decel_mps2);
    // At standstill the warning band would vanish; keep it ≥ 0.5 m.
    let band = (v_s * p.warning_time_s).max(0.5);
    let d_w_m = d_br_m + band;
    Danger {
        ttc_inv_per_s,
        d_br_m,
        d_w_m,
        warning_index: (c_m - d_br_m) / band,
    }
}

/// Select the mode from the measures and the previous mode.
pub fn select_mode(t: &ModeThresholds, d: &Danger, prev: AccCaMode) -> AccCaMode {
    let x = d.warning_index;
    let danger_now = x < t.x_danger || d.ttc_inv_per_s > t.ttc_inv_danger;
    if danger_now {
        return AccCaMode::Dangerous;
    }
    let still_danger =
        prev == AccCaMode::Dangerous && d.ttc_inv_per_s > 0.0 && x < t.x_danger + t.exit_margin;
    if still_danger {
        return AccCaMode::Dangerous;
    }
    if x < t.x_warn || d.ttc_inv_per_s > t.ttc_inv_warn {
        AccCaMode::Warning
    } else {
        AccCaMode::Safe
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> DangerParams {
        DangerParams {
            system_delay_s: 0.5,
            max_decel_mps2: 8.0,
            warning_time_s: 1.0,
        }
    }

    fn thresholds() -> ModeThresholds {
        ModeThresholds {
            x_warn: 1.0,
            x_danger: 0.0,
            ttc_inv_warn: 0.2,
            ttc_inv_danger: 0.5,
            exit_margin: 0.5,
        }
    }

    #[test]
    fn distances_match_hand_computation() {
        // v_s = 20, v_p = 10, c = 40: v_cl = 10, d_br = 5 + (400−100)/16 =
        // 23.75, band = 20, d_w = 43.75, x = (40 − 23.75)/20 = 0.8125,
        // TTC⁻¹ = 0.25.
        let d = danger(&params(), 40.0, 20.0, 10.0);
        assert!((d.d_br_m - 23.75).abs() < 1e-12);
        assert!((d.d_w_m - 43.75).abs() < 1e-12);
        assert!((d.warning_index - 0.8125).abs() < 1e-12);
        assert!((d.ttc_inv_per_s - 0.25).abs() < 1e-12);
        // By definition x = 0 at c = d_br and 1 at c = d_w.
        let at_br = danger(&params(), d.d_br_m, 20.0, 10.0);
        let at_w = danger(&params(), d.d_w_m, 20.0, 10.0);
        assert!(at_br.warning_index.abs() < 1e-12);
        assert!((at_w.warning_index - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mode_switches_exactly_at_the_thresholds() {
        let t = thresholds();
        let mk = |x: f64, ttc_inv: f64| Danger {
            ttc_inv_per_s: ttc_inv,
            d_br_m: 0.0,
            d_w_m: 1.0,
            warning_index: x,
        };
        let s = AccCaMode::Safe;
        assert_eq!(select_mode(&t, &mk(1.0, 0.2), s), AccCaMode::Safe);
        assert_eq!(select_mode(&t, &mk(0.999, 0.0), s), AccCaMode::Warning);
        assert_eq!(select_mode(&t, &mk(5.0, 0.201), s), AccCaMode::Warning);
        assert_eq!(select_mode(&t, &mk(0.0, 0.1), s), AccCaMode::Warning);
        assert_eq!(select_mode(&t, &mk(-0.001, 0.1), s), AccCaMode::Dangerous);
        assert_eq!(select_mode(&t, &mk(5.0, 0.501), s), AccCaMode::Dangerous);
    }

    #[test]
    fn dangerous_mode_has_exit_hysteresis() {
        let t = thresholds();
        let d = Danger {
            ttc_inv_per_s: 0.1,
            d_br_m: 0.0,
            d_w_m: 1.0,
            warning_index: 0.3,
        };
        assert_eq!(
            select_mode(&t, &d, AccCaMode::Dangerous),
            AccCaMode::Dangerous
        );
        assert_eq!(select_mode(&t, &d, AccCaMode::Warning), AccCaMode::Warning);
        let opening = Danger {
            ttc_inv_per_s: -0.1,
            ..d
        };
        assert_eq!(
            select_mode(&t, &opening, AccCaMode::Dangerous),
            AccCaMode::Warning
        );
    }
}

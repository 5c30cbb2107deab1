//! The Intelligent Driver Model (Treiber et al. 2000): acceleration from own speed, gap and
//! approach rate, and its equilibrium gap.

/// One driver's IDM parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdmParams {
    /// Desired speed v0 on a free road (m/s).
    pub desired_speed_mps: f64,
    /// Desired time headway T to the leader (s).
    pub time_headway_s: f64,
    /// Minimum bumper-to-bumper gap s0 at standstill (m).
    pub min_gap_m: f64,
    /// Maximum acceleration a (m/s²).
    pub max_accel_mps2: f64,
    /// Comfortable deceleration b (positive).
    pub comfort_decel_mps2: f64,
    /// Hard limit on deceleration (positive); IDM outputs are clamped to it.
    pub max_decel_mps2: f64,
    /// Free-road exponent δ.
    pub delta: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        IdmParams {
            desired_speed_mps: 27.0,
            time_headway_s: 1.5,
            min_gap_m: 2.0,
            max_accel_mps2: 1.5,
            comfort_decel_mps2: 2.5,
            max_decel_mps2: 8.0,
            delta: 4.0,
        }
    }
}

/// Free-road term (v/v0)^δ; a standing-wish driver (v0 ≤ 0) gets a large value so it brakes.
fn free_term(speed_mps: f64, p: &IdmParams) -> f64 {
    if p.desired_speed_mps <= 0.0 {
        if speed_mps > 0.0 {
            f64::MAX.sqrt()
        } else {
            1.0
        }
    } else {
        (speed_mps / p.desired_speed_mps).powf(p.delta)
    }
}

/// IDM acceleration (m/s²), clamped to [-max_decel, max_accel]. `gap_m` is bumper to bumper;
/// `None` = free road. `approach_mps` = own speed − leader speed.
pub fn idm_accel_mps2(speed_mps: f64, gap: Option<(f64, f64)>, p: &IdmParams) -> f64 {
    let free = free_term(speed_mps, p);
    let interaction = match gap {
        None => 0.0,
        Some((gap_m, approach_mps)) => {
            let s_star = p.min_gap_m
                + (speed_mps * p.time_headway_s
                    + speed_mps * approach_mps
                        / (2.0 * (p.max_accel_mps2 * p.comfort_decel_mps2).sqrt()))
                .max(0.0);
            let s = gap_m.max(0.01);
            (s_star / s).powi(2)
        }
    };
    let a = p.max_accel_mps2 * (1.0 - free - interaction);
    a.clamp(-p.max_decel_mps2, p.max_accel_mps2)
}

/// The gap (m) at which a driver following a leader at the same speed `speed_mps` has zero acceleration.
pub fn equilibrium_gap_m(speed_mps: f64, p: &IdmParams) -> f64 {
    let free = free_term(speed_mps, p);
    (p.min_gap_m + speed_mps * p.time_headway_s) / (1.0 - free).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equilibrium_gap_matches_hand_computation() {
        let p = IdmParams {
            desired_speed_mps: 30.0,
            time_headway_s: 1.5,
            min_gap_m: 2.0,
            ..IdmParams::default()
        };
        // v = 20: (2 + 30) / sqrt(1 - (2/3)^4) = 32 / sqrt(65/81) = 288 / sqrt(65) = 35.722004
        let s = equilibrium_gap_m(20.0, &p);
        assert!((s - 32.0 / (65.0f64 / 81.0).sqrt()).abs() < 1e-12);
        assert!((s - 35.722_004).abs() < 1e-4);
        assert!(idm_accel_mps2(20.0, Some((s, 0.0)), &p).abs() < 1e-12);
        // Closer than equilibrium brakes, farther accelerates.
        assert!(idm_accel_mps2(20.0, Some((s - 1.0, 0.0)), &p) < 0.0);
        assert!(idm_accel_mps2(20.0, Some((s + 1.0, 0.0)), &p) > 0.0);
    }

    #[test]
    fn free_road_and_limits() {
        let p = IdmParams::default();
        assert!((idm_accel_mps2(0.0, None, &p) - p.max_accel_mps2).abs() < 1e-12);
        assert!(idm_accel_mps2(p.desired_speed_mps, None, &p).abs() < 1e-12);
        assert_eq!(
            idm_accel_mps2(30.0, Some((0.5, 30.0)), &p),
            -p.max_decel_mps2
        );
        let stand = IdmParams {
            desired_speed_mps: 0.0,
            ..p
        };
        assert!(idm_accel_mps2(5.0, None, &stand) < 0.0);
        assert_eq!(idm_accel_mps2(0.0, None, &stand), 0.0);
    }
}

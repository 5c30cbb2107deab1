//! The ego vehicle's longitudinal speed-control layer: it tracks a commanded target speed with a
//! first-order lag and limits on acceleration, deceleration and jerk, or takes throttle/brake
//! directly (the paper's throttle/brake controller, Alg. 2).

/// What the ego's controller (daemon, trainer or built-in driver) asks for at one 20 Hz step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EgoCommand {
    /// Track this speed (m/s); negative values are treated as 0.
    TargetSpeed(f64),
    /// Direct pedal positions, each clamped to [0, 1]; brake wins over throttle.
    ThrottleBrake {
        /// Throttle pedal position (0 = released, 1 = full acceleration).
        throttle: f64,
        /// Brake pedal position (0 = released, 1 = full deceleration).
        brake: f64,
    },
}

impl EgoCommand {
    /// A baseline controller's command on this speed-control layer: an acceleration becomes a
    /// target speed `speed + a * lag_s` (the first-order lag reaches it at that rate), a pedal
    /// value in [-1, 1] throttle (positive) or brake (negative).
    pub fn from_controller(cmd: gvf_baselines::Command, speed_mps: f64, lag_s: f64) -> Self {
        use gvf_baselines::Command;
        match cmd {
            Command::TargetSpeedMps(v) => EgoCommand::TargetSpeed(v.max(0.0)),
            Command::AccelMps2(a) => EgoCommand::TargetSpeed((speed_mps + a * lag_s).max(0.0)),
            Command::Pedal(p) => EgoCommand::ThrottleBrake {
                throttle: p.max(0.0),
                brake: (-p).max(0.0),
            },
        }
    }
}

/// Target speeds at or below this are a request to stop and stand.
pub const STANDSTILL_TARGET_MPS: f64 = 0.05;
/// The minimum deceleration while a stop is requested.
pub const STANDSTILL_DECEL_MPS2: f64 = 0.5;

/// Parameters of the speed-control layer and the longitudinal dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoParams {
    /// Time constant of the first-order lag from speed error to demanded acceleration.
    pub lag_tau_s: f64,
    /// The largest acceleration the layer demands (m/s², also full throttle).
    pub max_accel_mps2: f64,
    /// Positive number: the largest deceleration the brakes deliver.
    pub max_decel_mps2: f64,
    /// Limit on the rate of change of acceleration (use `f64::INFINITY` for none).
    pub max_jerk_mps3: f64,
    /// Upper bound on any target speed.
    pub max_speed_mps: f64,
    /// Rolling resistance as a deceleration (m/s²) when coasting in throttle/brake mode.
    pub rolling_decel_mps2: f64,
    /// Aerodynamic drag coefficient: deceleration = `drag_per_m * v²`.
    pub drag_per_m: f64,
}

impl Default for EgoParams {
    fn default() -> Self {
        EgoParams {
            lag_tau_s: 0.6,
            max_accel_mps2: 3.0,
            max_decel_mps2: 8.0,
            max_jerk_mps3: 15.0,
            max_speed_mps: 45.0,
            rolling_decel_mps2: 0.1,
            drag_per_m: 0.0004,
        }
    }
}

/// State of the ego vehicle; position is its rear-axle position along the lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EgoVehicle {
    pub params: EgoParams,
    pub position_m: f64,
    pub speed_mps: f64,
    pub accel_mps2: f64,
    /// What the speed controller tracks now (m/s); in throttle/brake mode, the current speed.
    pub applied_target_speed_mps: f64,
    pub throttle: f64,
    pub brake: f64,
}

impl EgoVehicle {
    pub fn new(params: EgoParams, position_m: f64, speed_mps: f64) -> Self {
        EgoVehicle {
            params,
            position_m,
            speed_mps,
            accel_mps2: 0.0,
            applied_target_speed_mps: speed_mps,
            throttle: 0.0,
            brake: 0.0,
        }
    }

    fn resistance_mps2(&self) -> f64 {
        if self.speed_mps > 0.0 {
            self.params.rolling_decel_mps2
                + self.params.drag_per_m * self.speed_mps * self.speed_mps
        } else {
            0.0
        }
    }

    /// The acceleration the layer demands for `cmd` before the jerk limit.
    fn demanded_accel_mps2(&mut self, cmd: EgoCommand) -> f64 {
        let p = self.params;
        match cmd {
            EgoCommand::TargetSpeed(v) => {
                let target = if v.is_finite() {
                    v.clamp(0.0, p.max_speed_mps)
                } else {
                    0.0
                };
                self.applied_target_speed_mps = target;
                let tau = p.lag_tau_s.max(1e-6);
                let mut a = (target - self.speed_mps) / tau;
                if target <= STANDSTILL_TARGET_MPS {
                    // A stop request holds at least a gentle brake so the car really stops.
                    a = a.min(-STANDSTILL_DECEL_MPS2);
                }
                a.clamp(-p.max_decel_mps2, p.max_accel_mps2)
            }
            EgoCommand::ThrottleBrake { throttle, brake } => {
                let throttle = if throttle.is_finite() {
                    throttle.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let brake = if brake.is_finite() {
                    brake.clamp(0.0, 1.0)
                } else {
                    1.0
                };
                self.applied_target_speed_mps = self.speed_mps;
                let drive = if brake > 0.0 {
                    0.0
                } else {
                    throttle * p.max_accel_mps2
                };
                drive - brake * p.max_decel_mps2 - self.resistance_mps2()
            }
        }
    }

    /// Advance by `dt_s` under `cmd`. Speed never goes negative; the stop inside a sub-step is exact.
    pub fn advance(&mut self, cmd: EgoCommand, dt_s: f64) {
        let demanded = self.demanded_accel_mps2(cmd);
        let max_da = self.params.max_jerk_mps3 * dt_s;
        let a = if max_da.is_finite() {
            self.accel_mps2 + (demanded - self.accel_mps2).clamp(-max_da, max_da)
        } else {
            demanded
        };
        let v0 = self.speed_mps;
        let v1 = v0 + a * dt_s;
        if v1 >= 0.0 {
            self.position_m += 0.5 * (v0 + v1) * dt_s;
            self.speed_mps = v1;
            self.accel_mps2 = a;
        } else {
            // Stops inside this sub-step: travel v0²/(2|a|), then stand still.
            self.position_m += v0 * v0 / (2.0 * -a);
            self.speed_mps = 0.0;
            self.accel_mps2 = if dt_s > 0.0 { -v0 / dt_s } else { 0.0 };
        }
        self.update_pedals(cmd);
    }

    fn update_pedals(&mut self, cmd: EgoCommand) {
        match cmd {
            EgoCommand::ThrottleBrake { throttle, brake } => {
                self.throttle = if throttle.is_finite() {
                    throttle.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                self.brake = if brake.is_finite() {
                    brake.clamp(0.0, 1.0)
                } else {
                    1.0
                };
                if self.brake > 0.0 {
                    self.throttle = 0.0;
                }
            }
            EgoCommand::TargetSpeed(_) => {
                // Pedal positions that would produce the current acceleration against resistance.
                let net = self.accel_mps2 + self.resistance_mps2();
                if net >= 0.0 {
                    self.throttle = (net / self.params.max_accel_mps2).clamp(0.0, 1.0);
                    self.brake = 0.0;
                } else {
                    self.throttle = 0.0;
                    self.brake = (-net / self.params.max_decel_mps2).clamp(0.0, 1.0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controller_commands_map_onto_the_speed_layer() {
        use gvf_baselines::Command;
        let c = |cmd| EgoCommand::from_controller(cmd, 10.0, 0.5);
        assert_eq!(
            c(Command::TargetSpeedMps(-1.0)),
            EgoCommand::TargetSpeed(0.0)
        );
        assert_eq!(c(Command::AccelMps2(-2.0)), EgoCommand::TargetSpeed(9.0));
        assert_eq!(c(Command::AccelMps2(-40.0)), EgoCommand::TargetSpeed(0.0));
        assert_eq!(
            c(Command::Pedal(-0.25)),
            EgoCommand::ThrottleBrake {
                throttle: 0.0,
                brake: 0.25
            }
        );
    }

    #[test]
    fn constant_deceleration_stopping_distance_is_v2_over_2a() {
        let params = EgoParams {
            max_jerk_mps3: f64::INFINITY,
            rolling_decel_mps2: 0.0,
            drag_per_m: 0.0,
            max_decel_mps2: 6.0,
            ..EgoParams::default()
        };
        let v0 = 27.0;
        let mut ego = EgoVehicle::new(params, 0.0, v0);
        for _ in 0..1000 {
            ego.advance(
                EgoCommand::ThrottleBrake {
                    throttle: 0.0,
                    brake: 1.0,
                },
                0.01,
            );
        }
        let expected = v0 * v0 / (2.0 * 6.0);
        assert_eq!(ego.speed_mps, 0.0);
        assert!(
            (ego.position_m - expected).abs() < 1e-9,
            "{} vs {}",
            ego.position_m,
            expected
        );
    }

    #[test]
    fn jerk_limit_bounds_the_change_of_acceleration() {
        let mut ego = EgoVehicle::new(EgoParams::default(), 0.0, 20.0);
        let mut prev = ego.accel_mps2;
        for _ in 0..200 {
            ego.advance(EgoCommand::TargetSpeed(0.0), 0.01);
            assert!((ego.accel_mps2 - prev).abs() <= 15.0 * 0.01 + 1e-9 || ego.speed_mps == 0.0);
            assert!(ego.accel_mps2 >= -8.0 - 1e-9);
            prev = ego.accel_mps2;
        }
    }

    #[test]
    fn target_speed_is_tracked_with_a_first_order_lag() {
        let mut ego = EgoVehicle::new(EgoParams::default(), 0.0, 20.0);
        for _ in 0..3000 {
            ego.advance(EgoCommand::TargetSpeed(22.0), 0.01);
        }
        assert!((ego.speed_mps - 22.0).abs() < 1e-3, "{}", ego.speed_mps);
        assert_eq!(ego.applied_target_speed_mps, 22.0);
        // Never faster than the accel limit.
        let mut ego = EgoVehicle::new(EgoParams::default(), 0.0, 0.0);
        ego.advance(EgoCommand::TargetSpeed(40.0), 0.01);
        assert!(ego.accel_mps2 <= 3.0);
    }
}

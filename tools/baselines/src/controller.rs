//! The common controller interface: observation in, command out.
//!
//! Actions are scalars in the units of the GVF models' action column: either
//! a pedal value (`-1` full brake … `+1` full throttle, the paper's TORCS
//! action) or a commanded target speed in m/s (the daemon's action, paper
//! Algorithm 3). [`ActionSpace`] says which, and its bounds.

use super::predictor::{PredictError, Predictor};

/// What a controller sees at one tick (all in SI units, vehicle frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Ego speed over ground.
    pub ego_speed_mps: f64,
    /// Ego longitudinal acceleration (measured or differentiated).
    pub ego_accel_mps2: f64,
    /// The nearest object ahead in the lane corridor, if any.
    pub front: Option<FrontTrack>,
    /// The vehicle behind as the rear tracker reports it, if any.
    pub rear: Option<RearTrack>,
    /// The front safety box is clear (the perception's front cumulant).
    pub front_clear: bool,
    /// The action applied during the previous tick, in the controller's
    /// action units (pedal or target speed).
    pub prev_action: f64,
    /// The driver's set (cruise) speed.
    pub set_speed_mps: f64,
    /// Tick period.
    pub dt_s: f64,
}

/// Nearest front object as a radar tracker reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontTrack {
    /// Clearance, front bumper to the object's rear face.
    pub gap_m: f64,
    /// Time derivative of the gap (negative while closing).
    pub range_rate_mps: f64,
}

impl FrontTrack {
    /// The front track of a tick's perception (`None` when no object is tracked ahead).
    pub fn of(p: &gvf_core::Perception) -> Option<Self> {
        p.front_range_m.map(|r| FrontTrack {
            gap_m: f64::from(r),
            range_rate_mps: f64::from(p.front_range_rate_mps),
        })
    }
}

/// The vehicle behind as the rear tracker reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RearTrack {
    /// Clearance, rear bumper to the vehicle's front face, m.
    pub gap_m: f64,
    /// Rear vehicle speed minus ego speed, m/s (positive = closing).
    pub closing_speed_mps: f64,
    /// Rear vehicle speed, m/s.
    pub vehicle_speed_mps: f64,
}

impl RearTrack {
    /// The rear track of a tick's perception (`None` when nothing is tracked behind).
    pub fn of(p: &gvf_core::Perception) -> Option<Self> {
        p.rear_range_m.map(|r| RearTrack {
            gap_m: f64::from(r),
            closing_speed_mps: f64::from(p.rear_closing_speed_mps),
            vehicle_speed_mps: f64::from(p.rear_vehicle_speed_mps),
        })
    }
}

/// What a controller asks the vehicle to do for the next tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Pedal in [-1, 1]: negative brake, positive throttle.
    Pedal(f64),
    /// Target speed for the vehicle's speed-control layer.
    TargetSpeedMps(f64),
    /// Desired longitudinal acceleration (ACC/CA's native output); the
    /// runner maps it onto the vehicle's actuation.
    AccelMps2(f64),
}

/// Units and bounds of a scalar action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionSpace {
    /// Pedal action in [min, max] (normally [-1, 1]).
    Pedal {
        /// Lowest pedal value (full brake at -1).
        min: f64,
        /// Highest pedal value (full throttle at 1).
        max: f64,
    },
    /// Target-speed action in [0, max_mps] m/s.
    TargetSpeed {
        /// Highest target speed (m/s).
        max_mps: f64,
    },
}

impl ActionSpace {
    /// Lower bound of the action.
    pub fn min(&self) -> f64 {
        match *self {
            ActionSpace::Pedal { min, .. } => min,
            ActionSpace::TargetSpeed { .. } => 0.0,
        }
    }

    /// Upper bound of the action.
    pub fn max(&self) -> f64 {
        match *self {
            ActionSpace::Pedal { max, .. } => max,
            ActionSpace::TargetSpeed { max_mps } => max_mps,
        }
    }

    /// Clamp an action into the space.
    pub fn clamp(&self, a: f64) -> f64 {
        a.clamp(self.min(), self.max())
    }

    /// Wrap an action value into the matching [`Command`].
    pub fn command(&self, a: f64) -> Command {
        match self {
            ActionSpace::Pedal { .. } => Command::Pedal(a),
            ActionSpace::TargetSpeed { .. } => Command::TargetSpeedMps(a),
        }
    }

    /// `n` evenly spaced actions from min to max inclusive (`n >= 2`).
    pub fn grid(&self, n: usize) -> Vec<f64> {
        let (lo, hi) = (self.min(), self.max());
        let n = n.max(2);
        (0..n)
            .map(|k| lo + (hi - lo) * k as f64 / (n - 1) as f64)
            .collect()
    }
}

/// Why a controller could not produce a command.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The predictor failed (model fault, non-finite output, …).
    #[error("prediction failed: {0}")]
    Predict(#[from] PredictError),
    /// The observation holds a non-finite number.
    #[error("non-finite observation field `{0}`")]
    NonFinite(&'static str),
}

/// A longitudinal controller the experiments can swap in and out. Same
/// shape as the daemon's `control::RuleController::process`: the tick time
/// is injected, the output is written into a caller-owned struct.
pub trait Controller {
    /// Short stable name used in result tables (e.g. `acc-ca`).
    fn name(&self) -> &'static str;
    /// Forget all internal state (start of an episode).
    fn reset(&mut self);
    /// Compute this tick's command. GVF controllers query `predictor`
    /// (whose current state the caller has set); the others ignore it.
    fn process(
        &mut self,
        now_us: i64,
        input: &Observation,
        predictor: &mut dyn Predictor,
        out: &mut ControlOutput,
    ) -> Result<(), ControlError>;
}

/// One tick's output of a [`Controller`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// What the vehicle should do.
    pub command: Command,
    /// Predictions this step cost.
    pub cost: StepCost,
    /// Controller-specific branch or mode (for traces and plots).
    pub mode: &'static str,
}

impl Default for ControlOutput {
    fn default() -> Self {
        Self {
            command: Command::AccelMps2(0.0),
            cost: StepCost::default(),
            mode: "",
        }
    }
}

/// Prediction cost of one control step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepCost {
    /// Candidate actions (or action sequences' nodes, for MPC) whose outcome
    /// was predicted: the paper's "predictions per time step" (21 for the
    /// fuzzy controller, ~3000 for its MPC).
    pub predictions: usize,
    /// Model rows evaluated (a candidate queried on two GVFs counts twice).
    pub model_rows: usize,
    /// Batched inference calls made.
    pub inference_calls: usize,
}

/// Reject observations with NaN/Inf before they reach the arithmetic.
pub fn check_finite(obs: &Observation) -> Result<(), ControlError> {
    let fields = [
        ("ego_speed_mps", obs.ego_speed_mps),
        ("ego_accel_mps2", obs.ego_accel_mps2),
        ("prev_action", obs.prev_action),
        ("set_speed_mps", obs.set_speed_mps),
        ("dt_s", obs.dt_s),
    ];
    for (name, v) in fields {
        if !v.is_finite() {
            return Err(ControlError::NonFinite(name));
        }
    }
    if let Some(r) = obs.rear {
        for (name, v) in [
            ("rear.gap_m", r.gap_m),
            ("rear.closing_speed_mps", r.closing_speed_mps),
            ("rear.vehicle_speed_mps", r.vehicle_speed_mps),
        ] {
            if !v.is_finite() {
                return Err(ControlError::NonFinite(name));
            }
        }
    }
    if let Some(f) = obs.front {
        if !f.gap_m.is_finite() {
            return Err(ControlError::NonFinite("front.gap_m"));
        }
        if !f.range_rate_mps.is_finite() {
            return Err(ControlError::NonFinite("front.range_rate_mps"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_spans_bounds_evenly() {
        let s = ActionSpace::Pedal {
            min: -1.0,
            max: 1.0,
        };
        let g = s.grid(21);
        assert_eq!(g.len(), 21);
        assert!((g[0] + 1.0).abs() < 1e-12);
        assert!((g[20] - 1.0).abs() < 1e-12);
        assert!((g[11] - 0.1).abs() < 1e-12);
        let t = ActionSpace::TargetSpeed { max_mps: 30.0 };
        assert_eq!(t.clamp(-3.0), 0.0);
        assert_eq!(t.clamp(31.0), 30.0);
        assert_eq!(t.command(5.0), Command::TargetSpeedMps(5.0));
    }

    #[test]
    fn non_finite_observation_is_rejected() {
        let mut o = Observation {
            ego_speed_mps: 10.0,
            ego_accel_mps2: 0.0,
            front: Some(FrontTrack {
                gap_m: 20.0,
                range_rate_mps: 0.0,
            }),
            rear: None,
            front_clear: true,
            prev_action: 0.0,
            set_speed_mps: 27.0,
            dt_s: 0.05,
        };
        assert!(check_finite(&o).is_ok());
        o.front = Some(FrontTrack {
            gap_m: f64::NAN,
            range_rate_mps: 0.0,
        });
        assert!(matches!(
            check_finite(&o),
            Err(ControlError::NonFinite("front.gap_m"))
        ));
    }
}

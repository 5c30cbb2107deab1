//! gvf-safety baselines: the interchangeable longitudinal controllers of the experiments (the
//! GVF controllers of Graves et al. (2019), the daemon's controller with and without its
//! rear-aware mode, the ACC/CA and MPC baselines) and the sampling of
//! the target and behaviour policies ([`policy`]) for the simulator and the trainer.
//!
//! Every controller implements [`Controller`]: it sees one [`Observation`]
//! per 20 Hz tick, may ask a [`Predictor`] for GVF predictions of candidate
//! actions, and returns a [`Command`]. Nothing here does I/O; the experiment
//! runner supplies the predictor (ONNX Runtime in production, an analytic
//! stand-in in the unit tests).

pub mod acc_ca;
pub mod acc_ca_modes;
pub mod controller;
pub mod daemon_rear_aware;
pub mod daemon_rule;
pub mod dare;
pub mod fuzzy;
pub mod mpc;
pub mod next_state_model;
pub mod policy;
pub mod predictor;
pub mod rule_speed;

#[cfg(test)]
mod test_support;

pub use acc_ca::{AccCa, AccCaParams};
pub use acc_ca_modes::{AccCaMode, ModeThresholds};
pub use controller::{
    ActionSpace, Command, ControlError, ControlOutput, Controller, FrontTrack, Observation,
    RearTrack, StepCost,
};
pub use daemon_rear_aware::DaemonRearAware;
pub use daemon_rule::DaemonRule;
pub use dare::{solve_dare, DareSolution};
pub use fuzzy::{FuzzyController, FuzzyParams};
pub use mpc::{MpcController, MpcParams};
pub use next_state_model::{LinearNextStateModel, ModelState, Transition};
pub use policy::{BehaviourPolicy, TargetPolicy};
pub use predictor::{Head, Predictor};
pub use rule_speed::{RuleSpeedController, RuleSpeedParams};

//! Held-out evaluation of the three GVFs in the simulator: [`rollout`] runs the episodes (the
//! ego following the target policy pi, or ACC/CA for the figures) and records every step;
//! [`scoring`] scores a network's predictions on them against the realised returns.

pub mod rollout;
pub mod scoring;

pub use rollout::{
    default_cases, run_case, run_case_driven, AccCaDriver, DriverView, EvalCase, EvalDriver,
    EvalEpisode, PiDriver, StepRecord, HZ,
};
pub use scoring::{horizon_steps, predict_episode, score, GammaStats, LEAD_WARMUP_STEPS};

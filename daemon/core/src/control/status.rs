//! The `status_flags` bits of `safety_state_t` (same values as `SafetyState::STATUS_*` in
//! `msg_types`; `gvf_core` does not depend on the bus crate, the daemon checks they agree).

/// A configured sensor has no fresh data.
pub const STALE_SENSOR: i32 = 1;
/// No fresh `ego_state_t`.
pub const NO_EGO_STATE: i32 = 2;
/// A model produced a non-finite output or failed to run.
pub const MODEL_FAULT: i32 = 4;
/// The controller is in fail-safe mode.
pub const FAIL_SAFE: i32 = 8;
/// Non-finite points were ignored this tick.
pub const BAD_POINTS: i32 = 16;
/// No rear vehicle tracked (the rear box uses d_min).
pub const NO_REAR_TRACK: i32 = 32;
/// Inputs are back; waiting out the recovery hysteresis.
pub const RECOVERING: i32 = 64;
/// The online quality monitor finds the predictions worse than their model cards say; the
/// controller uses its fallback rule (if enabled).
pub const PREDICTIONS_UNRELIABLE: i32 = 128;

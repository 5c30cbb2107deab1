//! Default LCM channel names of the gvf-safety bus (each `.lcm` file names its channel).
//! Deployments may remap them in the daemon's configuration.

/// `point_cloud_t` from every radar and LIDAR (input).
pub const SENSOR_POINTS: &str = "SENSOR_POINTS";
/// `ego_state_t` from the speed-control layer (input).
pub const EGO_STATE: &str = "EGO_STATE";
/// `acc_command_t`, the daemon's adaptive-cruise command (output).
pub const ACC_COMMAND: &str = "ACC_COMMAND";
/// `safety_state_t`, per-tick safety state (output).
pub const SAFETY_STATE: &str = "SAFETY_STATE";
/// `rear_alert_t`, the rear-collision warning (output).
pub const REAR_ALERT: &str = "REAR_ALERT";
/// `monitor_stats_t`, daemon health once a second (output).
pub const SAFETY_MONITOR_STATS: &str = "SAFETY_MONITOR_STATS";
/// `gvf_quality_t`, the daemon's check of its own predictions once a second (output).
pub const GVF_QUALITY: &str = "GVF_QUALITY";
/// `sim_truth_t`, simulator ground truth (simulator output).
pub const SIM_TRUTH: &str = "SIM_TRUTH";

/// Every default channel with the LCM type name carried on it.
pub const ALL: &[(&str, &str)] = &[
    (SENSOR_POINTS, "gvfsafety.point_cloud_t"),
    (EGO_STATE, "gvfsafety.ego_state_t"),
    (ACC_COMMAND, "gvfsafety.acc_command_t"),
    (SAFETY_STATE, "gvfsafety.safety_state_t"),
    (REAR_ALERT, "gvfsafety.rear_alert_t"),
    (SAFETY_MONITOR_STATS, "gvfsafety.monitor_stats_t"),
    (GVF_QUALITY, "gvfsafety.gvf_quality_t"),
    (SIM_TRUTH, "gvfsafety.sim_truth_t"),
];

//! The controllers under test, built per episode for its set speed, and the
//! MPC baseline's next-state model fitted on simulator transitions.

use anyhow::Result;
use gvf_baselines::{
    AccCa, AccCaParams, Controller, DaemonRearAware, DaemonRule, FuzzyController, FuzzyParams,
    LinearNextStateModel, MpcController, MpcParams, RuleSpeedController, RuleSpeedParams,
    Transition,
};
use gvf_core::control::{RearAware, RuleController, RuleControllerParams};
use gvf_safetyd::config::Config;
use gvf_sim::{EgoCommand, ScenarioSpec, World};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// The controllers compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ControllerKind {
    /// The daemon's rule-based target-speed controller (paper Alg. 3).
    RuleTarget,
    /// The same with the daemon's rear-aware mode on.
    RuleRear,
    /// Rule-based controller with the speed GVF (paper Alg. 2).
    RuleSpeed,
    /// Fuzzy controller (paper eq. 9).
    Fuzzy,
    /// ACC/CA baseline (Moon et al. 2009).
    AccCa,
    /// MPC with a learned next-state model.
    Mpc,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 6] = [
        ControllerKind::RuleTarget,
        ControllerKind::RuleRear,
        ControllerKind::RuleSpeed,
        ControllerKind::Fuzzy,
        ControllerKind::AccCa,
        ControllerKind::Mpc,
    ];

    /// Name used in tables (same as `Controller::name`).
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::RuleTarget => "gvf-rule-target",
            ControllerKind::RuleRear => "gvf-rule-rear",
            ControllerKind::RuleSpeed => "gvf-rule-speed",
            ControllerKind::Fuzzy => "gvf-fuzzy",
            ControllerKind::AccCa => "acc-ca",
            ControllerKind::Mpc => "mpc",
        }
    }

    /// Whether the controller queries the GVFs.
    pub fn needs_gvf(self) -> bool {
        matches!(
            self,
            ControllerKind::RuleTarget
                | ControllerKind::RuleRear
                | ControllerKind::RuleSpeed
                | ControllerKind::Fuzzy
        )
    }
}

/// The daemon's default controller parameters with this set speed.
pub fn daemon_rule_params(set_speed_mps: f64) -> RuleControllerParams {
    RuleControllerParams {
        v_target_mps: set_speed_mps,
        ..Config::default().controller_params()
    }
}

/// Horizon index of the daemon's configured controller γ.
pub fn daemon_rule_horizon() -> usize {
    Config::horizon_index(Config::default().controller.gamma).unwrap_or(2)
}

/// Build one controller for an episode with set speed `set_speed_mps`.
pub fn build(
    kind: ControllerKind,
    set_speed_mps: f64,
    mpc_model: &LinearNextStateModel,
) -> Result<Box<dyn Controller + Send>> {
    Ok(match kind {
        ControllerKind::RuleTarget => Box::new(DaemonRule::new(
            RuleController::new(daemon_rule_params(set_speed_mps))?,
            daemon_rule_horizon(),
        )),
        ControllerKind::RuleRear => {
            let config = Config::default();
            let mut mode = config.rear_aware_params();
            mode.v_target_mps = set_speed_mps;
            Box::new(DaemonRearAware::new(
                RuleController::new(daemon_rule_params(set_speed_mps))?,
                config.rear_alert_params(),
                RearAware::new(mode)?,
                daemon_rule_horizon(),
                Config::horizon_index(config.rear_alert.gamma).unwrap_or(2),
            )?)
        }
        ControllerKind::RuleSpeed => Box::new(RuleSpeedController::new(
            RuleSpeedParams::target_speed(set_speed_mps),
        )),
        ControllerKind::Fuzzy => Box::new(FuzzyController::new(FuzzyParams::target_speed(
            set_speed_mps,
        ))),
        ControllerKind::AccCa => Box::new(AccCa::new(AccCaParams::default())?),
        ControllerKind::Mpc => Box::new(MpcController::new(
            MpcParams::target_speed(set_speed_mps),
            mpc_model.clone(),
        )),
    })
}

/// Ticks per MPC model step (0.5 s at 20 Hz).
pub const MPC_STEP_TICKS: usize = 10;

/// Collect ego transitions on an empty road under random target-speed
/// offsets held for one model step, and fit the MPC's model.
pub fn fit_mpc_model(seed: u64, duration_s: f64) -> Result<LinearNextStateModel> {
    let spec = ScenarioSpec::named("follow-and-stop")?
        .with("no_traffic", "1")?
        .with("duration_s", &format!("{duration_s}"))?
        .with("ego_speed_mps", "15")?;
    let mut world = World::new(&spec, seed);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut data = Vec::new();
    'outer: loop {
        let e = world.ego();
        let offset: f64 = rng.random_range(-8.0..4.0);
        let u = (e.speed_mps + offset).clamp(0.0, 40.0);
        for _ in 0..MPC_STEP_TICKS {
            if world.step(EgoCommand::TargetSpeed(u)).done {
                break 'outer;
            }
        }
        let n = world.ego();
        data.push(Transition {
            speed_mps: e.speed_mps,
            accel_mps2: e.accel_mps2,
            action: u,
            next_speed_mps: n.speed_mps,
            next_accel_mps2: n.accel_mps2,
        });
    }
    Ok(LinearNextStateModel::fit(
        &data,
        MPC_STEP_TICKS as f64 * 0.05,
    )?)
}

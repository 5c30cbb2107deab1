//! Built-in ego drivers for open-loop logs: `idm` (baseline), `target-policy` (the GVFs' target
//! policy π: keep the current action plus N(0, σ²) noise), `behaviour` (training behaviour policy
//! μ: a Wiener random walk of the target speed with occasional uniform resets), `acc-ca` (the
//! ACC/CA baseline). Policies and the controller are `gvf_baselines`'.

use crate::ego::EgoCommand;
use crate::error::SimError;
use crate::idm::{idm_accel_mps2, IdmParams};
use crate::world::STEP_S;
use crate::world::{derive_seed, World};
use gvf_baselines::controller::{FrontTrack, Observation};
use gvf_baselines::policy::{BehaviourPolicy, TargetPolicy};
use gvf_baselines::{AccCa, AccCaParams};
use gvf_core::policy_params::{BehaviourPolicyParams, TargetPolicyParams};
use rand::rngs::StdRng;
use rand::SeedableRng;

const STREAM_DRIVER: u64 = 3;

/// The names accepted by `--driver`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriverKind {
    /// `acc-ca`: the ACC/CA baseline controller.
    AccCa,
    /// `idm`: the Intelligent Driver Model on the true lead gap.
    Idm,
    /// `target-policy`: the GVFs' target policy π.
    TargetPolicy,
    /// `behaviour` (or `behavior`): the training behaviour policy μ.
    Behaviour,
}

impl DriverKind {
    /// The driver with this `--driver` name.
    pub fn parse(s: &str) -> Result<DriverKind, SimError> {
        match s {
            "acc-ca" => Ok(DriverKind::AccCa),
            "idm" => Ok(DriverKind::Idm),
            "target-policy" => Ok(DriverKind::TargetPolicy),
            "behaviour" | "behavior" => Ok(DriverKind::Behaviour),
            _ => Err(SimError::UnknownDriver(s.to_string())),
        }
    }

    /// The driver's `--driver` name.
    pub fn name(self) -> &'static str {
        match self {
            DriverKind::AccCa => "acc-ca",
            DriverKind::Idm => "idm",
            DriverKind::TargetPolicy => "target-policy",
            DriverKind::Behaviour => "behaviour",
        }
    }
}

/// Something that chooses the ego's command each 20 Hz step from the world's state.
pub trait EgoDriver {
    /// The command for the next step, given the world as it is now.
    fn command(&mut self, world: &World) -> EgoCommand;
}

/// IDM on the true lead gap, expressed as a target speed for the speed-control layer.
#[derive(Debug, Clone)]
pub struct IdmDriver {
    idm: IdmParams,
    /// Converts the IDM acceleration into a target-speed offset: target = v + a·lag.
    lag_s: f64,
}

impl EgoDriver for IdmDriver {
    fn command(&mut self, world: &World) -> EgoCommand {
        let t = world.truth();
        let v = t.ego_speed_mps;
        let a = idm_accel_mps2(v, t.lead.map(|l| (l.gap_m, v - l.speed_mps)), &self.idm);
        EgoCommand::TargetSpeed(
            (v + a * self.lag_s).clamp(0.0, self.idm.desired_speed_mps.max(0.0)),
        )
    }
}

/// π (`gvf_baselines::policy::TargetPolicy`): the next target speed is the current one plus
/// N(0, σ²), clamped to the action range.
#[derive(Debug, Clone)]
pub struct TargetPolicyDriver {
    policy: TargetPolicy,
    current_mps: f32,
    rng: StdRng,
}

impl TargetPolicyDriver {
    fn new(params: TargetPolicyParams, initial_mps: f64, seed: u64) -> Self {
        TargetPolicyDriver {
            policy: TargetPolicy::new(params),
            current_mps: initial_mps as f32,
            rng: StdRng::seed_from_u64(seed),
        }
    }
}

impl EgoDriver for TargetPolicyDriver {
    fn command(&mut self, _world: &World) -> EgoCommand {
        self.current_mps = self.policy.sample(self.current_mps, &mut self.rng);
        EgoCommand::TargetSpeed(self.current_mps as f64)
    }
}

/// μ (`gvf_baselines::policy::BehaviourPolicy`): Wiener random walk of the target speed with
/// occasional uniform resets.
#[derive(Debug, Clone)]
pub struct BehaviourDriver {
    policy: BehaviourPolicy,
    rng: StdRng,
}

impl BehaviourDriver {
    fn new(params: BehaviourPolicyParams, initial_mps: f64, seed: u64) -> Self {
        BehaviourDriver {
            policy: BehaviourPolicy::new(params, initial_mps as f32),
            rng: StdRng::seed_from_u64(seed),
        }
    }
}

impl EgoDriver for BehaviourDriver {
    fn command(&mut self, _world: &World) -> EgoCommand {
        EgoCommand::TargetSpeed(self.policy.sample(&mut self.rng) as f64)
    }
}

/// The ACC/CA baseline (`gvf_baselines::AccCa`) on the true lead gap and range rate; its
/// acceleration command becomes a target speed for the speed-control layer (v + a·lag).
#[derive(Debug, Clone)]
pub struct AccCaDriver {
    controller: AccCa,
    /// Cruise speed the controller holds on a free road (m/s).
    set_speed_mps: f64,
    /// Ego speed-control lag that converts the acceleration into a target speed (s).
    lag_s: f64,
    prev_action_mps: f64,
}

impl EgoDriver for AccCaDriver {
    fn command(&mut self, world: &World) -> EgoCommand {
        let t = world.truth();
        let v = t.ego_speed_mps;
        let obs = Observation {
            ego_speed_mps: v,
            ego_accel_mps2: t.ego_accel_mps2,
            front: t.lead.map(|l| FrontTrack {
                gap_m: l.gap_m,
                range_rate_mps: l.speed_mps - v,
            }),
            rear: None,
            front_clear: t.lead.is_none_or(|l| {
                l.gap_m > f64::from(gvf_core::ZoneParams::default().headway_m(v as f32))
            }),
            prev_action: self.prev_action_mps,
            set_speed_mps: self.set_speed_mps,
            dt_s: STEP_S,
        };
        let a = self.controller.accel_command(&obs);
        let target = (v + a * self.lag_s).clamp(0.0, self.set_speed_mps.max(0.0));
        self.prev_action_mps = target;
        EgoCommand::TargetSpeed(target)
    }
}

/// One of the built-in drivers.
#[derive(Debug, Clone)]
pub enum Driver {
    /// `acc-ca`.
    AccCa(AccCaDriver),
    /// `idm`.
    Idm(IdmDriver),
    /// `target-policy`.
    TargetPolicy(TargetPolicyDriver),
    /// `behaviour`.
    Behaviour(BehaviourDriver),
}

impl Driver {
    /// The driver `kind` for `world`, seeded from the episode seed (its own stream).
    pub fn new(kind: DriverKind, world: &World) -> Result<Driver, SimError> {
        let seed = derive_seed(world.seed(), STREAM_DRIVER);
        let p = world.params();
        let v0 = world.ego().speed_mps;
        match kind {
            DriverKind::AccCa => {
                let params = AccCaParams {
                    dt_s: STEP_S,
                    vehicle_lag_s: p.ego_lag_tau_s,
                    ..AccCaParams::default()
                };
                let controller = AccCa::new(params)
                    .map_err(|e| SimError::DriverUnavailable("acc-ca".into(), e.to_string()))?;
                Ok(Driver::AccCa(AccCaDriver {
                    controller,
                    set_speed_mps: p.ego_target_mps,
                    lag_s: p.ego_lag_tau_s,
                    prev_action_mps: v0,
                }))
            }
            DriverKind::Idm => Ok(Driver::Idm(IdmDriver {
                idm: IdmParams {
                    desired_speed_mps: p.ego_target_mps,
                    time_headway_s: 1.5,
                    min_gap_m: 3.0,
                    max_accel_mps2: 1.5,
                    comfort_decel_mps2: 3.0,
                    max_decel_mps2: p.ego_max_decel_mps2,
                    delta: 4.0,
                },
                lag_s: p.ego_lag_tau_s,
            })),
            DriverKind::TargetPolicy => Ok(Driver::TargetPolicy(TargetPolicyDriver::new(
                TargetPolicyParams {
                    max_action_mps: p.ego_target_mps.max(35.0) as f32,
                    ..TargetPolicyParams::default()
                },
                v0,
                seed,
            ))),
            DriverKind::Behaviour => Ok(Driver::Behaviour(BehaviourDriver::new(
                BehaviourPolicyParams::default(),
                v0,
                seed,
            ))),
        }
    }
}

impl EgoDriver for Driver {
    fn command(&mut self, world: &World) -> EgoCommand {
        match self {
            Driver::AccCa(d) => d.command(world),
            Driver::Idm(d) => d.command(world),
            Driver::TargetPolicy(d) => d.command(world),
            Driver::Behaviour(d) => d.command(world),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::ScenarioSpec;

    #[test]
    fn driver_names_parse() {
        for k in [
            DriverKind::AccCa,
            DriverKind::Idm,
            DriverKind::TargetPolicy,
            DriverKind::Behaviour,
        ] {
            assert_eq!(DriverKind::parse(k.name()).unwrap(), k);
        }
        assert!(matches!(
            DriverKind::parse("pid"),
            Err(SimError::UnknownDriver(_))
        ));
    }

    #[test]
    fn baseline_drivers_avoid_the_braking_lead() {
        let runs = [
            (DriverKind::Idm, 0),
            (DriverKind::Idm, 1),
            (DriverKind::Idm, 2),
            (DriverKind::AccCa, 0),
            (DriverKind::AccCa, 1),
        ];
        for (kind, seed) in runs {
            let spec = ScenarioSpec::named("follow-and-stop")
                .unwrap()
                .with("rear_present", "0")
                .and_then(|s| s.with("lead_hold_s", "100"))
                .and_then(|s| s.with("duration_s", "40"))
                .unwrap();
            let mut w = World::new(&spec, seed);
            let mut d = Driver::new(kind, &w).unwrap();
            let mut min_gap = f64::INFINITY;
            let mut min_speed = f64::INFINITY;
            loop {
                let cmd = d.command(&w);
                let r = w.step(cmd);
                assert_eq!(r.collision, None, "{kind:?} seed {seed}");
                min_gap = min_gap.min(w.truth().lead.unwrap().gap_m);
                min_speed = min_speed.min(w.ego().speed_mps);
                if r.done {
                    break;
                }
            }
            assert!(min_gap > 0.5 && min_gap < 12.0, "seed {seed}: {min_gap}");
            assert!(
                min_speed < 0.1,
                "{kind:?} seed {seed}: ego did not stop behind the stopped lead: {min_speed} (min gap {min_gap})"
            );
        }
    }

    #[test]
    fn target_policy_is_a_random_walk_of_the_action() {
        let w = World::new(&ScenarioSpec::named("follow-and-stop").unwrap(), 2);
        let mut d = TargetPolicyDriver::new(TargetPolicyParams::default(), 20.0, 9);
        let mut b = BehaviourDriver::new(BehaviourPolicyParams::default(), 20.0, 9);
        let resets = (0..2000)
            .map(|_| match b.command(&w) {
                EgoCommand::TargetSpeed(v) => v,
                _ => unreachable!(),
            })
            .collect::<Vec<f64>>()
            .windows(2)
            .filter(|p| (p[1] - p[0]).abs() > 3.0)
            .count();
        // Reset probability 0.01 per step: ~20 jumps (most larger than 3 m/s).
        assert!((5..=40).contains(&resets), "{resets} resets");
        let steps: Vec<f64> = (0..2000)
            .map(|_| match d.command(&w) {
                EgoCommand::TargetSpeed(v) => v,
                _ => unreachable!(),
            })
            .collect();
        let incs: Vec<f64> = steps
            .windows(2)
            .map(|p| p[1] - p[0])
            .filter(|x| x.abs() > 0.0)
            .collect();
        let var = incs.iter().map(|x| x * x).sum::<f64>() / incs.len() as f64;
        assert!((var.sqrt() - 0.5).abs() < 0.05, "sigma {}", var.sqrt());
    }
}

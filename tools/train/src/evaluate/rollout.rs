//! Held-out evaluation episodes: the cases (every built-in scenario and a hard brake), who
//! drives the ego (the target policy pi, or the ACC/CA baseline for the figures), and the
//! rollout that records per-step feature rows, measured cumulants, cumulants from the
//! simulator's true gaps, perceived and true distances.

use gvf_core::cumulant::{speed_cumulant, Cumulant};
use gvf_core::{NF, NR, NS};
use gvf_sim::{ScenarioSpec, World};

use crate::env::{ActionPolicies, Environment, EpisodeEnd};
use crate::error::{Result, TrainError};
use crate::observe::training_perception;
use crate::sim_env::{SimEnv, EVAL_STREAM};

/// Steps per second.
pub const HZ: f32 = 20.0;
/// One evaluation case: a scenario (with overrides), and optionally a hard brake of the ego
/// (the action jumps to `0` at `brake_at_s`, then pi continues from there).
#[derive(Debug, Clone)]
pub struct EvalCase {
    /// Name in tables and file names.
    pub name: String,
    /// The scenario.
    pub spec: ScenarioSpec,
    /// Time of the ego's hard brake, seconds.
    pub brake_at_s: Option<f32>,
}

fn sim_err(e: impl std::fmt::Display) -> TrainError {
    TrainError::Upstream(e.to_string())
}

/// Every built-in scenario plus a hard-braking case (ego brakes to 0 with a vehicle behind).
pub fn default_cases() -> Result<Vec<EvalCase>> {
    let mut cases = Vec::new();
    for name in [
        "emergency-stop",
        "follow-and-stop",
        "rear-approach",
        "stop-and-go",
        "random",
    ] {
        cases.push(EvalCase {
            name: name.into(),
            spec: ScenarioSpec::named(name).map_err(sim_err)?,
            brake_at_s: None,
        });
    }
    let spec = ScenarioSpec::named("follow-and-stop")
        .map_err(sim_err)?
        .with("lead_present", "0")
        .map_err(sim_err)?
        .with("rear_gap_m", "90")
        .map_err(sim_err)?
        .with("duration_s", "25")
        .map_err(sim_err)?;
    cases.push(EvalCase {
        name: "hard-brake".into(),
        spec,
        brake_at_s: Some(6.0),
    });
    Ok(cases)
}

/// What is recorded at each step `t` (state `s_t`, action `a_t`, then `c_{t+1}`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    /// Time of `s_t`, seconds.
    pub t_s: f32,
    /// `a_t`, m/s.
    pub action: f32,
    /// `phi_front(s_t, a_t)`.
    pub front_row: [f32; NF],
    /// `phi_rear(s_t, a_t)`.
    pub rear_row: [f32; NR],
    /// `phi_speed(s_t, a_t)`.
    pub speed_row: [f32; NS],
    /// c_f at `s_t` and `c_{t+1}`.
    pub front_safe_now: f32,
    /// c_r at `s_t`.
    pub rear_safe_now: f32,
    /// `c_f(s_{t+1})` (0 on a front collision).
    pub front_next: f32,
    /// `c_r(s_{t+1})` (0 on a rear collision).
    pub rear_next: f32,
    /// Speed cumulant at `s_{t+1}`.
    pub speed_next: f32,
    /// The front cumulant `s_{t+1}` would have from the simulator's truth: 0 when the true lead
    /// gap is within the front box sized from the true ego speed (or on a front collision),
    /// else 1. Unlike `front_next`, no sensor noise, clutter, ghosts, missed scans or tracker.
    pub front_truth_next: f32,
    /// As `front_truth_next` for the rear vehicle and the rear box.
    pub rear_truth_next: f32,
    /// Continuation at `t+1`.
    pub continuation: f32,
    /// Ego speed at `s_t`, m/s.
    pub ego_speed_mps: f32,
    /// Front box length h_f at `s_t`, m.
    pub front_box_m: f32,
    /// Rear box length h_r at `s_t`, m.
    pub rear_box_m: f32,
    /// Perceived (tracked) front range, m (`NaN` if none).
    pub front_range_m: f32,
    /// Perceived rear range, m (`NaN` if none).
    pub rear_range_m: f32,
    /// True lead gap, m (`NaN` if none).
    pub lead_gap_m: f32,
    /// True rear gap, m (`NaN` if none).
    pub rear_gap_m: f32,
}

/// One evaluation episode.
#[derive(Debug, Clone)]
pub struct EvalEpisode {
    /// Case name.
    pub case: String,
    /// Index within the case.
    pub index: u64,
    /// Steps.
    pub steps: Vec<StepRecord>,
    /// Ended by a collision.
    pub terminated: bool,
}

/// What a driver sees when it chooses the next action.
#[derive(Debug, Clone, Copy)]
pub struct DriverView<'a> {
    /// Time of the state, µs.
    pub now_us: i64,
    /// The ego's perception of it (tracked front and rear objects, boxes).
    pub perception: &'a gvf_core::Perception,
    /// Ego speed, m/s.
    pub ego_speed_mps: f64,
    /// Ego acceleration, m/s².
    pub ego_accel_mps2: f64,
    /// The scenario's set speed, m/s.
    pub set_speed_mps: f64,
    /// The speed layer's time constant, s.
    pub lag_s: f64,
}

/// Who chooses the ego's action (a commanded target speed, m/s) in an evaluation episode.
pub trait EvalDriver {
    /// Start of an episode whose first action is `initial`.
    fn reset(&mut self, initial: f32);
    /// The action for the state `view` shows, after `prev` was applied.
    fn next(&mut self, prev: f32, view: &DriverView) -> Result<f32>;
}

/// The target policy pi drives: the realised returns are then samples of what the GVFs
/// predict (the evaluation's statistics use this).
pub struct PiDriver<'a, P: ActionPolicies>(pub &'a mut P);

impl<P: ActionPolicies> EvalDriver for PiDriver<'_, P> {
    fn reset(&mut self, initial: f32) {
        self.0.reset(initial);
    }
    fn next(&mut self, prev: f32, _view: &DriverView) -> Result<f32> {
        Ok(self.0.target(prev))
    }
}

/// The ACC/CA baseline drives on the perceived front track, as in the paper's Fig. 3
/// ("the ACC/CA baseline controller is used to drive the vehicle"): predictions are shown
/// along a realistic drive instead of pi's random walk.
pub struct AccCaDriver {
    ctrl: gvf_baselines::AccCa,
    out: gvf_baselines::ControlOutput,
}

impl AccCaDriver {
    /// ACC/CA with its documented default parameters.
    pub fn new() -> Result<Self> {
        let ctrl = gvf_baselines::AccCa::new(Default::default())
            .map_err(|e| TrainError::Config(format!("ACC/CA gains: {e:?}")))?;
        Ok(Self {
            ctrl,
            out: Default::default(),
        })
    }
}

impl EvalDriver for AccCaDriver {
    fn reset(&mut self, _initial: f32) {
        use gvf_baselines::Controller;
        self.ctrl.reset();
    }
    fn next(&mut self, prev: f32, v: &DriverView) -> Result<f32> {
        use gvf_baselines::predictor::NoPredictor;
        use gvf_baselines::{Controller, FrontTrack, Observation, RearTrack};
        let p = v.perception;
        let obs = Observation {
            ego_speed_mps: v.ego_speed_mps,
            ego_accel_mps2: v.ego_accel_mps2,
            front: FrontTrack::of(p),
            rear: RearTrack::of(p),
            front_clear: p.front_safe,
            prev_action: f64::from(prev),
            set_speed_mps: v.set_speed_mps,
            dt_s: 1.0 / f64::from(HZ),
        };
        self.ctrl
            .process(v.now_us, &obs, &mut NoPredictor, &mut self.out)
            .map_err(|e| TrainError::Upstream(format!("ACC/CA: {e:?}")))?;
        match gvf_sim::EgoCommand::from_controller(self.out.command, v.ego_speed_mps, v.lag_s) {
            gvf_sim::EgoCommand::TargetSpeed(t) => Ok(t as f32),
            other => Err(TrainError::Upstream(format!(
                "ACC/CA asked for {other:?}, not a target speed"
            ))),
        }
    }
}

/// Run `case` episode `index` (held-out seeds) with the ego following pi. With
/// `traffic = false` the case's other vehicles are removed (for the speed GVF).
pub fn run_case<P: ActionPolicies>(
    case: &EvalCase,
    index: u64,
    seed: u64,
    traffic: bool,
    policies: &mut P,
) -> Result<EvalEpisode> {
    run_case_driven(case, index, seed, traffic, &mut PiDriver(policies))
}

/// As [`run_case`] with any driver choosing the actions.
pub fn run_case_driven(
    case: &EvalCase,
    index: u64,
    seed: u64,
    traffic: bool,
    driver: &mut dyn EvalDriver,
) -> Result<EvalEpisode> {
    let spec = if traffic {
        case.spec.clone()
    } else {
        case.spec.clone().with("no_traffic", "1").map_err(sim_err)?
    };
    let case_salt = case
        .name
        .bytes()
        .fold(0u64, |h, b| h.wrapping_mul(131).wrapping_add(b as u64));
    let mut env = SimEnv::new(Cumulant::Front, spec, None, seed ^ case_salt, EVAL_STREAM);
    let mut a = env.reset(index)?;
    driver.reset(a);
    let mut steps = Vec::new();
    let mut terminated = false;
    let mut braked = false;
    let mut row_f = [0.0f32; NF];
    let zones = training_perception().zones;
    loop {
        let t_s = env.world().map_or(0, World::time_us) as f32 * 1e-6;
        if let Some(tb) = case.brake_at_s {
            if !braked && t_s >= tb {
                a = 0.0;
                braked = true;
            }
        }
        let obs = env.observer();
        let p = *obs.perception();
        let mut feats = *obs.features();
        feats.set_action(a);
        env.features(a, &mut row_f)?;
        debug_assert_eq!(row_f, feats.front);
        let truth = env.truth();
        let ego_speed = env.world().map_or(0.0, |w| w.ego().speed_mps) as f32;
        let out = env.step(a)?;
        let obs = env.observer();
        let next = obs.perception();
        let (mut front_next, mut rear_next) = (next.front_cumulant(), next.rear_cumulant());
        let next_truth = env.truth();
        if let Some(c) = next_truth.and_then(|t| t.collision) {
            match c {
                gvf_sim::CollisionKind::Front => front_next = 0.0,
                gvf_sim::CollisionKind::Rear => rear_next = 0.0,
            }
        }
        let (front_truth_next, rear_truth_next) = truth_cumulants(next_truth.as_ref(), &zones);
        let speed_next = speed_cumulant(env.world().map_or(0.0, |w| w.ego().speed_mps) as f32);
        let nan_or = |v: Option<f32>| v.unwrap_or(f32::NAN);
        steps.push(StepRecord {
            t_s,
            action: a,
            front_row: feats.front,
            rear_row: feats.rear,
            speed_row: feats.speed,
            front_safe_now: p.front_cumulant(),
            rear_safe_now: p.rear_cumulant(),
            front_next,
            rear_next,
            speed_next,
            front_truth_next,
            rear_truth_next,
            continuation: out.continuation,
            ego_speed_mps: ego_speed,
            front_box_m: p.front_box_length_m,
            rear_box_m: p.rear_box_length_m,
            front_range_m: nan_or(p.front_range_m),
            rear_range_m: nan_or(p.rear_range_m),
            lead_gap_m: nan_or(truth.and_then(|t| t.lead.map(|l| l.gap_m as f32))),
            rear_gap_m: nan_or(truth.and_then(|t| t.rear.map(|r| r.gap_m as f32))),
        });
        match out.end {
            Some(EpisodeEnd::Terminated) => {
                terminated = true;
                break;
            }
            Some(EpisodeEnd::TimeLimit) => break,
            None => {}
        }
        let Some(world) = env.world() else {
            break;
        };
        let params = world.params();
        let view = DriverView {
            now_us: world.time_us(),
            perception: env.observer().perception(),
            ego_speed_mps: world.ego().speed_mps,
            ego_accel_mps2: world.ego().accel_mps2,
            set_speed_mps: params.ego_target_mps,
            lag_s: params.ego_lag_tau_s,
        };
        a = driver.next(a, &view)?;
    }
    Ok(EvalEpisode {
        case: case.name.clone(),
        index,
        steps,
        terminated,
    })
}

/// `(front, rear)` cumulants from the simulator's truth alone: 0 when the vehicle's true gap
/// is at most the box length (the rule of the `cumulant_truth` test) or it collided on that
/// side, else 1 (also with no vehicle). The boxes are sized from true speeds too: h_f from the
/// ego's, h_r from the rear vehicle's (the measured h_r takes the tracked rear speed).
fn truth_cumulants(truth: Option<&gvf_sim::Truth>, zones: &gvf_core::ZoneParams) -> (f32, f32) {
    let Some(t) = truth else {
        return (1.0, 1.0);
    };
    let front_box_m = f64::from(zones.headway_m(t.ego_speed_mps as f32));
    let front = t.lead.is_some_and(|l| l.gap_m <= front_box_m)
        || t.collision == Some(gvf_sim::CollisionKind::Front);
    let rear = t
        .rear
        .is_some_and(|r| r.gap_m <= f64::from(zones.headway_m(r.speed_mps as f32)))
        || t.collision == Some(gvf_sim::CollisionKind::Rear);
    (f32::from(u8::from(!front)), f32::from(u8::from(!rear)))
}

impl EvalEpisode {
    /// Rows of one GVF, row-major.
    pub fn rows(&self, cumulant: Cumulant) -> Vec<f32> {
        let mut out = Vec::new();
        for s in &self.steps {
            match cumulant {
                Cumulant::Front => out.extend_from_slice(&s.front_row),
                Cumulant::Rear => out.extend_from_slice(&s.rear_row),
                Cumulant::Speed => out.extend_from_slice(&s.speed_row),
            }
        }
        out
    }

    /// `c_{t+1}` of one GVF.
    pub fn cumulants(&self, cumulant: Cumulant) -> Vec<f32> {
        self.steps
            .iter()
            .map(|s| match cumulant {
                Cumulant::Front => s.front_next,
                Cumulant::Rear => s.rear_next,
                Cumulant::Speed => s.speed_next,
            })
            .collect()
    }

    /// Cumulants from the simulator's truth (`front_truth_next` / `rear_truth_next`); the speed
    /// cumulant is not measured, so it is its own truth.
    pub fn truth_cumulants(&self, cumulant: Cumulant) -> Vec<f32> {
        self.steps
            .iter()
            .map(|s| match cumulant {
                Cumulant::Front => s.front_truth_next,
                Cumulant::Rear => s.rear_truth_next,
                Cumulant::Speed => s.speed_next,
            })
            .collect()
    }

    /// Continuations.
    pub fn continuations(&self) -> Vec<f32> {
        self.steps.iter().map(|s| s.continuation).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gvf_sim::{CollisionKind, OtherTruth, Truth};

    fn other(gap_m: f64, speed_mps: f64) -> OtherTruth {
        OtherTruth {
            vehicle_id: 1,
            gap_m,
            speed_mps,
            accel_mps2: 0.0,
        }
    }

    fn truth(
        ego_speed_mps: f64,
        lead: Option<f64>,
        rear: Option<(f64, f64)>,
        collision: Option<CollisionKind>,
    ) -> Truth {
        Truth {
            time_us: 0,
            ego_position_m: 0.0,
            ego_speed_mps,
            ego_accel_mps2: 0.0,
            lead: lead.map(|g| other(g, 0.0)),
            rear: rear.map(|(g, v)| other(g, v)),
            collision,
        }
    }

    #[test]
    fn truth_cumulants_compare_true_gaps_with_boxes_from_true_speeds() {
        let z = gvf_core::ZoneParams::default(); // d_min 4 m, tau 3 s
        assert_eq!(truth_cumulants(None, &z), (1.0, 1.0));
        // Ego at 10 m/s: h_f = 34 m. Rear vehicle at 0.5 m/s: h_r = 5.5 m.
        let t = truth(10.0, Some(30.0), Some((5.0, 0.5)), None);
        assert_eq!(truth_cumulants(Some(&t), &z), (0.0, 0.0));
        let t = truth(10.0, Some(34.5), Some((6.0, 0.5)), None);
        assert_eq!(truth_cumulants(Some(&t), &z), (1.0, 1.0));
        // A standing rear vehicle: h_r = d_min.
        let t = truth(10.0, None, Some((3.9, 0.0)), None);
        assert_eq!(truth_cumulants(Some(&t), &z), (1.0, 0.0));
        // A collision is unsafe on its side whatever the gap reads.
        let t = truth(
            10.0,
            Some(80.0),
            Some((50.0, 0.0)),
            Some(CollisionKind::Rear),
        );
        assert_eq!(truth_cumulants(Some(&t), &z), (1.0, 0.0));
        let t = truth(10.0, Some(80.0), None, Some(CollisionKind::Front));
        assert_eq!(truth_cumulants(Some(&t), &z), (0.0, 1.0));
    }
}

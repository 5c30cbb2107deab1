//! The rear-aware mode of the daemon's controller: while the rear alert is at its trigger level,
//! it asks the front and rear GVFs about a few candidate target speeds at or above the rule
//! controller's command and takes the one with the best rear prediction that keeps the front
//! prediction at or above the rule's threshold β1 and the speed within a gap bound.
//!
//! ```text
//! v_gap = max { v ≥ 0 : RSS d_min(v, v_lead) ≤ gap − d_min }
//! hi    = min(v_target, v_gap, max(a_rule, v_ego + span))          (a tracked lead)
//! hi    = min(v_target, max(a_rule, v_ego))                        (none, front box clear)
//! c_k   = a_rule + (hi − a_rule)·k/(N − 1),   k = 0 … N − 1    (c_0 = the rule's command)
//! admissible: k = 0, or p_front(c_k) ≥ β1
//! r*    = max over admissible k of p_rear(c_k)
//! k*    = the largest admissible k with p_rear(c_k) ≥ r* − rear_tie;  command c_k*
//! ```
//!
//! The rear prediction is maximised; among candidates it cannot tell apart (within `rear_tie`,
//! as when a car closes so fast that every candidate's rear box is predicted occupied) the
//! fastest is taken: the ego brakes only as hard as the front needs. Candidates never go below
//! the rule's command (braking harder never helps the car behind), and a candidate whose front
//! prediction is below β1 is never taken for the rear: front safety always wins. With the alert below the trigger, without room above the rule's command (`hi ≤
//! a_rule`) or when the candidates' predictions fail, the rule's command goes out unchanged.

use super::{check_ranges, AlertLevel, ParamError};
use crate::rss::RssParams;

use super::fallback::rss_allowed_speed_mps;

/// Most candidates per tick (the fuzzy controller's 21).
pub const MAX_CANDIDATES: usize = 21;

/// Parameters of [`RearAware`].
#[derive(Debug, Clone, PartialEq)]
pub struct RearAwareParams {
    /// Candidates per tick, in [2, [`MAX_CANDIDATES`]].
    pub candidates: usize,
    /// The highest candidate is at most this far above the ego speed (or the rule's command, if
    /// that is higher), m/s (> 0): the command never runs away from the vehicle.
    pub span_mps: f64,
    /// Rear predictions within this of the best count as equal (the fastest of them is
    /// taken), in [0, 1).
    pub rear_tie: f32,
    /// The alert level from which the mode acts (caution or danger).
    pub trigger: AlertLevel,
    /// Front prediction every candidate but the rule's own must reach: the rule's β1.
    pub front_threshold: f32,
    /// Gap to the lead the gap bound keeps free, m (the perception's d_min).
    pub d_min_m: f64,
    /// The gap bound's RSS parameters: the ego (rear car) responds within `response_time_s`
    /// and then brakes at `min_brake_mps2`; the lead may brake at `max_brake_mps2`.
    pub rss: RssParams,
    /// Upper clamp of every candidate (the driver's set speed), m/s.
    pub v_target_mps: f64,
}

impl RearAwareParams {
    /// Checks the candidate count, span, gain, trigger, threshold, d_min and the RSS terms.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(2..=MAX_CANDIDATES).contains(&self.candidates) {
            return Err(ParamError::new(
                "candidates",
                format!("{} must be in [2, {MAX_CANDIDATES}]", self.candidates),
            ));
        }
        check_ranges(
            &[
                ("span_mps", self.span_mps),
                ("v_target_mps", self.v_target_mps),
                ("min_brake_mps2", f64::from(self.rss.min_brake_mps2)),
                ("max_brake_mps2", f64::from(self.rss.max_brake_mps2)),
            ],
            &[
                ("d_min_m", self.d_min_m),
                ("response_time_s", f64::from(self.rss.response_time_s)),
                ("max_accel_mps2", f64::from(self.rss.max_accel_mps2)),
            ],
        )?;
        if !(0.0..1.0).contains(&self.rear_tie) {
            return Err(ParamError::new(
                "rear_tie",
                format!("{} must be in [0, 1)", self.rear_tie),
            ));
        }
        if self.trigger == AlertLevel::None {
            return Err(ParamError::new("trigger", "must be caution or danger"));
        }
        if !(0.0..=1.0).contains(&self.front_threshold) {
            return Err(ParamError::new(
                "front_threshold",
                format!("{} is outside [0, 1]", self.front_threshold),
            ));
        }
        Ok(())
    }
}

/// The candidates' predictions could not be had (the rule's command goes out).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the candidates' front and rear predictions failed")]
pub struct CandidateError;

/// Predicts, for the current tick's state, the front and rear safety of commanding each
/// candidate target speed now (the GVFs' action column set to it), at the controller's and
/// the alert's horizons. One call is one batched inference per GVF.
pub trait CandidateEvaluator {
    /// Fill `front[k]`, `rear[k]` for `candidates_mps[k]`; all three have the same length.
    fn evaluate(
        &mut self,
        candidates_mps: &[f64],
        front: &mut [f32],
        rear: &mut [f32],
    ) -> Result<(), CandidateError>;
}

/// One tick's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RearAwareInput {
    /// The rear alert's level this tick.
    pub alert_level: AlertLevel,
    /// The rule controller's command this tick, m/s.
    pub rule_target_mps: f64,
    /// Ego speed, m/s.
    pub ego_speed_mps: f64,
    /// Tracked gap to the lead from the front bumper, m (`None` without a lead).
    pub lead_gap_m: Option<f32>,
    /// The lead's speed, m/s.
    pub lead_speed_mps: f32,
    /// The front box is clear (the perception's front cumulant).
    pub front_clear: bool,
}

/// What the mode did on one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RearAwareDecision {
    /// The alert was below the trigger: the rule's command.
    #[default]
    Idle,
    /// Triggered, but the gap bound, the set speed, or no tracked lead with an occupied front box
    /// left no room above the rule's command.
    NoRoom,
    /// Triggered and evaluated; the rule's command was the best admissible one.
    KeptRule,
    /// Triggered and evaluated; a candidate above the rule's command was taken.
    Chose,
    /// Triggered, but the candidates' predictions failed: the rule's command.
    EvaluationFailed,
}

/// One tick's output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RearAwareOutput {
    /// Commanded target speed, m/s.
    pub target_speed_mps: f64,
    /// What the mode did.
    pub decision: RearAwareDecision,
    /// Candidates evaluated this tick (0 unless evaluated).
    pub candidates_evaluated: usize,
    /// The gap bound this tick, m/s (NaN when not triggered).
    pub gap_bound_mps: f64,
    /// Rear prediction of the command minus that of the rule's command (0 unless chosen).
    pub rear_gain: f32,
    /// Front prediction of the command (NaN unless evaluated).
    pub front_prediction: f32,
}

/// The rear-aware mode: its parameters and preallocated candidate buffers (no state carried
/// from tick to tick, so the same inputs and predictions always give the same command).
#[derive(Debug, Clone)]
pub struct RearAware {
    params: RearAwareParams,
    candidates: [f64; MAX_CANDIDATES],
    front: [f32; MAX_CANDIDATES],
    rear: [f32; MAX_CANDIDATES],
}

impl RearAware {
    /// A mode with validated parameters.
    pub fn new(params: RearAwareParams) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            params,
            candidates: [0.0; MAX_CANDIDATES],
            front: [0.0; MAX_CANDIDATES],
            rear: [0.0; MAX_CANDIDATES],
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &RearAwareParams {
        &self.params
    }

    /// The last evaluated candidates with their front and rear predictions.
    pub fn last_candidates(&self, n: usize) -> (&[f64], &[f32], &[f32]) {
        let n = n.min(self.params.candidates);
        (&self.candidates[..n], &self.front[..n], &self.rear[..n])
    }

    /// The fastest speed whose RSS distance to the lead fits in the gap beyond d_min (the set
    /// speed without a lead).
    pub fn gap_bound_mps(&self, lead_gap_m: Option<f32>, lead_speed_mps: f32) -> f64 {
        let p = &self.params;
        match lead_gap_m {
            Some(gap) if gap.is_finite() => rss_allowed_speed_mps(
                f64::from(gap) - p.d_min_m,
                if lead_speed_mps.is_finite() {
                    f64::from(lead_speed_mps)
                } else {
                    0.0
                },
                &p.rss,
            )
            .min(p.v_target_mps),
            _ => p.v_target_mps,
        }
    }

    /// One tick: the rule's command, or a candidate above it while the rear alert is at the
    /// trigger (see the module documentation).
    pub fn process(
        &mut self,
        input: &RearAwareInput,
        evaluator: &mut dyn CandidateEvaluator,
        out: &mut RearAwareOutput,
    ) {
        let rule = if input.rule_target_mps.is_finite() {
            input.rule_target_mps
        } else {
            0.0
        };
        *out = RearAwareOutput {
            target_speed_mps: rule,
            decision: RearAwareDecision::Idle,
            candidates_evaluated: 0,
            gap_bound_mps: f64::NAN,
            rear_gain: 0.0,
            front_prediction: f32::NAN,
        };
        let p = &self.params;
        if input.alert_level < p.trigger {
            return;
        }
        let gap_bound = self.gap_bound_mps(input.lead_gap_m, input.lead_speed_mps);
        out.gap_bound_mps = gap_bound;
        let ego = if input.ego_speed_mps.is_finite() {
            input.ego_speed_mps.max(0.0)
        } else {
            0.0
        };
        let hi = match input.lead_gap_m {
            Some(g) if g.is_finite() => p
                .v_target_mps
                .min(gap_bound)
                .min(rule.max(ego + p.span_mps)),
            _ if input.front_clear => p.v_target_mps.min(rule.max(ego)),
            _ => rule,
        };
        // Less than a centimetre per second of room is no room.
        if hi <= rule + 0.01 {
            out.decision = RearAwareDecision::NoRoom;
            return;
        }
        let n = p.candidates;
        for (k, c) in self.candidates[..n].iter_mut().enumerate() {
            *c = rule + (hi - rule) * k as f64 / (n - 1) as f64;
        }
        out.candidates_evaluated = n;
        if evaluator
            .evaluate(
                &self.candidates[..n],
                &mut self.front[..n],
                &mut self.rear[..n],
            )
            .is_err()
        {
            out.decision = RearAwareDecision::EvaluationFailed;
            return;
        }
        let (k, gain) = choose(
            &self.front[..n],
            &self.rear[..n],
            p.front_threshold,
            p.rear_tie,
        );
        out.front_prediction = self.front[k];
        if k == 0 {
            out.decision = RearAwareDecision::KeptRule;
        } else {
            out.decision = RearAwareDecision::Chose;
            out.target_speed_mps = self.candidates[k];
            out.rear_gain = gain;
        }
    }
}

/// The candidate index taken and its rear gain over candidate 0 (the rule's command): among
/// candidate 0 and those whose front prediction is at least `front_threshold` (finite), the
/// largest index whose rear prediction is within `rear_tie` of the best of them.
pub fn choose(front: &[f32], rear: &[f32], front_threshold: f32, rear_tie: f32) -> (usize, f32) {
    let finite_or_min = |r: f32| if r.is_finite() { r } else { f32::NEG_INFINITY };
    let admissible = |k: usize| {
        k == 0 || (front[k].is_finite() && rear[k].is_finite() && front[k] >= front_threshold)
    };
    let best = (0..front.len())
        .filter(|&k| admissible(k))
        .map(|k| finite_or_min(rear[k]))
        .fold(f32::NEG_INFINITY, f32::max);
    let k = (0..front.len())
        .rev()
        .find(|&k| admissible(k) && finite_or_min(rear[k]) >= best - rear_tie)
        .unwrap_or(0);
    let gain = finite_or_min(rear[k]) - finite_or_min(rear[0]);
    if k == 0 {
        (0, 0.0)
    } else {
        (k, if gain.is_finite() { gain } else { 0.0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> RearAwareParams {
        RearAwareParams {
            candidates: 21,
            span_mps: 2.0,
            rear_tie: 0.02,
            trigger: AlertLevel::Danger,
            front_threshold: 0.5,
            d_min_m: 4.0,
            rss: RssParams {
                response_time_s: 0.5,
                min_brake_mps2: 6.0,
                ..RssParams::default()
            },
            v_target_mps: 30.0,
        }
    }

    /// Predictions as functions of the candidate speed; counts its calls.
    struct Fn<F: FnMut(f64) -> (f32, f32)> {
        f: F,
        calls: usize,
        fail: bool,
    }

    impl<F: FnMut(f64) -> (f32, f32)> CandidateEvaluator for Fn<F> {
        fn evaluate(
            &mut self,
            c: &[f64],
            front: &mut [f32],
            rear: &mut [f32],
        ) -> Result<(), CandidateError> {
            self.calls += 1;
            if self.fail {
                return Err(CandidateError);
            }
            for (k, &v) in c.iter().enumerate() {
                (front[k], rear[k]) = (self.f)(v);
            }
            Ok(())
        }
    }

    fn eval<F: FnMut(f64) -> (f32, f32)>(f: F) -> Fn<F> {
        Fn {
            f,
            calls: 0,
            fail: false,
        }
    }

    fn input(level: AlertLevel, rule: f64) -> RearAwareInput {
        RearAwareInput {
            alert_level: level,
            rule_target_mps: rule,
            ego_speed_mps: rule,
            lead_gap_m: Some(1000.0),
            lead_speed_mps: 30.0,
            front_clear: true,
        }
    }

    #[test]
    fn below_the_trigger_the_rule_command_goes_out_without_a_prediction() {
        let mut m = RearAware::new(params()).unwrap();
        let mut e = eval(|_| (1.0, 1.0));
        let mut out = RearAwareOutput::default();
        for level in [AlertLevel::None, AlertLevel::Caution] {
            m.process(&input(level, 12.5), &mut e, &mut out);
            assert_eq!(out.target_speed_mps, 12.5);
            assert_eq!(out.decision, RearAwareDecision::Idle);
            assert_eq!(out.candidates_evaluated, 0);
        }
        assert_eq!(e.calls, 0);
        // With caution as the trigger, caution acts.
        let mut m = RearAware::new(RearAwareParams {
            trigger: AlertLevel::Caution,
            ..params()
        })
        .unwrap();
        m.process(&input(AlertLevel::Caution, 12.5), &mut e, &mut out);
        assert_eq!(e.calls, 1);
    }

    #[test]
    fn takes_the_best_rear_candidate_the_front_allows() {
        let mut m = RearAware::new(params()).unwrap();
        // Rear improves with speed; the front falls below 0.5 above 11 m/s.
        let mut e = eval(|v| (if v <= 11.0 { 0.9 } else { 0.3 }, (v / 20.0) as f32));
        let mut out = RearAwareOutput::default();
        m.process(&input(AlertLevel::Danger, 10.0), &mut e, &mut out);
        // Candidates 10.0, 10.1, …, 12.0: the best rear with front ≥ 0.5 is at 11.0.
        assert_eq!(out.decision, RearAwareDecision::Chose);
        assert!((out.target_speed_mps - 11.0).abs() < 1e-9, "{out:?}");
        assert!((out.rear_gain - 0.05).abs() < 1e-6);
        // A rear prediction that peaks at 10.5 is maximised, not the speed.
        let mut e = eval(|v| (0.9, (1.0 - (v - 10.5).abs()) as f32));
        m.process(&input(AlertLevel::Danger, 10.0), &mut e, &mut out);
        assert!((out.target_speed_mps - 10.5).abs() < 1e-9, "{out:?}");
        assert_eq!(out.candidates_evaluated, 21);
        assert_eq!(e.calls, 1);
    }

    #[test]
    fn front_safety_always_wins() {
        let mut m = RearAware::new(params()).unwrap();
        // Every candidate above the rule's command is below the front threshold, however much
        // it would help the rear: the rule's command.
        let mut e = eval(|v| if v > 10.0 { (0.49, 1.0) } else { (0.2, 0.0) });
        let mut out = RearAwareOutput::default();
        m.process(&input(AlertLevel::Danger, 10.0), &mut e, &mut out);
        assert_eq!(out.decision, RearAwareDecision::KeptRule);
        assert_eq!(out.target_speed_mps, 10.0);
        // Non-finite front predictions are not admissible either.
        let mut e = eval(|v| {
            if v > 10.0 {
                (f32::NAN, 1.0)
            } else {
                (0.9, 0.0)
            }
        });
        m.process(&input(AlertLevel::Danger, 10.0), &mut e, &mut out);
        assert_eq!(out.target_speed_mps, 10.0);
        let (k, g) = choose(&[0.9, 0.5], &[0.1, 0.9], 0.5, 0.0);
        assert_eq!(k, 1);
        assert!((g - 0.8).abs() < 1e-6);
        assert_eq!(choose(&[0.9, 0.4999], &[0.1, 0.9], 0.5, 0.0), (0, 0.0));
    }

    #[test]
    fn rear_predictions_within_the_tie_go_to_the_fastest_candidate() {
        // All equal (a saturated rear prediction): the fastest front-safe candidate.
        assert_eq!(
            choose(&[0.9, 0.9, 0.9, 0.4], &[0.0; 4], 0.5, 0.02),
            (2, 0.0)
        );
        let (k, g) = choose(&[0.9; 4], &[0.5, 0.6, 0.59, 0.55], 0.5, 0.02);
        assert_eq!(k, 2);
        assert!((g - 0.09).abs() < 1e-6);
        // The rule's command is best by more than the tie: it is kept.
        assert_eq!(choose(&[0.9; 3], &[0.5, 0.4, 0.3], 0.5, 0.02), (0, 0.0));
    }

    #[test]
    fn the_gap_bound_never_plans_closer_than_d_min() {
        let m = RearAware::new(params()).unwrap();
        // A standing lead 4 m ahead (= d_min): nothing above standing still is allowed.
        assert_eq!(m.gap_bound_mps(Some(4.0), 0.0), 0.0);
        // Its RSS distance at the bound fills exactly the gap beyond d_min.
        let v = m.gap_bound_mps(Some(14.0), 0.0);
        let d = crate::rss::min_safe_distance_m(v as f32, 0.0, &params().rss);
        assert!((f64::from(d) - 10.0).abs() < 1e-3, "{v} {d}");
        assert_eq!(m.gap_bound_mps(None, 0.0), 30.0);
        // No tracked lead: at most the ego speed, and nothing with the front box occupied.
        let mut m2 = RearAware::new(params()).unwrap();
        let mut e2 = eval(|v| (0.9, v as f32));
        let mut o2 = RearAwareOutput::default();
        let free = RearAwareInput {
            lead_gap_m: None,
            ego_speed_mps: 12.0,
            ..input(AlertLevel::Danger, 10.0)
        };
        m2.process(&free, &mut e2, &mut o2);
        assert!((o2.target_speed_mps - 12.0).abs() < 1e-9, "{o2:?}");
        let blocked = RearAwareInput {
            front_clear: false,
            ..free
        };
        m2.process(&blocked, &mut e2, &mut o2);
        assert_eq!(o2.decision, RearAwareDecision::NoRoom);
        assert_eq!(o2.target_speed_mps, 10.0);
        // In the mode: with the rule at 0.5 m/s behind a lead standing 6 m ahead the room ends at
        // the bound, below the span.
        let mut m = RearAware::new(params()).unwrap();
        let mut e = eval(|v| (0.9, v as f32));
        let mut out = RearAwareOutput::default();
        let bound = m.gap_bound_mps(Some(6.0), 0.0);
        assert!(bound < 2.0, "{bound}");
        let inp = RearAwareInput {
            lead_gap_m: Some(6.0),
            lead_speed_mps: 0.0,
            ..input(AlertLevel::Danger, 0.5)
        };
        m.process(&inp, &mut e, &mut out);
        assert_eq!(out.decision, RearAwareDecision::Chose);
        assert!((out.target_speed_mps - bound).abs() < 1e-9);
        // The rule already at or above the bound: no room, no prediction.
        let inp = RearAwareInput {
            lead_gap_m: Some(6.0),
            lead_speed_mps: 0.0,
            ..input(AlertLevel::Danger, 3.0)
        };
        let calls = e.calls;
        m.process(&inp, &mut e, &mut out);
        assert_eq!(out.decision, RearAwareDecision::NoRoom);
        assert_eq!(out.target_speed_mps, 3.0);
        assert_eq!(e.calls, calls);
    }

    #[test]
    fn the_span_is_measured_from_the_ego_speed_so_the_command_cannot_run_away() {
        let mut m = RearAware::new(params()).unwrap();
        let mut e = eval(|v| (0.9, v as f32));
        let mut out = RearAwareOutput::default();
        // The ego at 10 m/s, the rule at 10.5: the highest candidate is 12.
        let inp = RearAwareInput {
            ego_speed_mps: 10.0,
            ..input(AlertLevel::Danger, 10.5)
        };
        m.process(&inp, &mut e, &mut out);
        assert!((out.target_speed_mps - 12.0).abs() < 1e-9, "{out:?}");
        // The previous command already 2 m/s ahead of the vehicle: no higher candidate.
        let inp = RearAwareInput {
            ego_speed_mps: 10.0,
            ..input(AlertLevel::Danger, 12.0)
        };
        m.process(&inp, &mut e, &mut out);
        assert_eq!(out.decision, RearAwareDecision::NoRoom);
        assert_eq!(out.target_speed_mps, 12.0);
    }

    #[test]
    fn a_failed_evaluation_keeps_the_rule_command() {
        let mut m = RearAware::new(params()).unwrap();
        let mut e = eval(|_| (1.0, 1.0));
        e.fail = true;
        let mut out = RearAwareOutput::default();
        m.process(&input(AlertLevel::Danger, 10.0), &mut e, &mut out);
        assert_eq!(out.decision, RearAwareDecision::EvaluationFailed);
        assert_eq!(out.target_speed_mps, 10.0);
    }

    #[test]
    fn the_same_inputs_give_the_same_command() {
        let f = |v: f64| {
            (
                (1.0 - v / 40.0) as f32,
                ((v * 7.0).sin() * 0.5 + 0.5) as f32,
            )
        };
        let mut a = RearAware::new(params()).unwrap();
        let mut b = RearAware::new(params()).unwrap();
        let (mut oa, mut ob) = (RearAwareOutput::default(), RearAwareOutput::default());
        for i in 0..50 {
            let inp = input(AlertLevel::Danger, f64::from(i) * 0.4);
            a.process(&inp, &mut eval(f), &mut oa);
            b.process(&inp, &mut eval(f), &mut ob);
            assert_eq!(oa, ob);
        }
    }

    #[test]
    fn parameters_are_validated() {
        params().validate().unwrap();
        for (p, field) in [
            (
                RearAwareParams {
                    candidates: 22,
                    ..params()
                },
                "candidates",
            ),
            (
                RearAwareParams {
                    candidates: 1,
                    ..params()
                },
                "candidates",
            ),
            (
                RearAwareParams {
                    span_mps: 0.0,
                    ..params()
                },
                "span_mps",
            ),
            (
                RearAwareParams {
                    rear_tie: 1.0,
                    ..params()
                },
                "rear_tie",
            ),
            (
                RearAwareParams {
                    trigger: AlertLevel::None,
                    ..params()
                },
                "trigger",
            ),
            (
                RearAwareParams {
                    d_min_m: f64::NAN,
                    ..params()
                },
                "d_min_m",
            ),
        ] {
            assert_eq!(p.validate().unwrap_err().field, field);
        }
        let mut p = params();
        p.rss.min_brake_mps2 = 0.0;
        assert_eq!(p.validate().unwrap_err().field, "min_brake_mps2");
        let mut p = params();
        p.rss.response_time_s = -0.1;
        assert_eq!(p.validate().unwrap_err().field, "response_time_s");
    }
}

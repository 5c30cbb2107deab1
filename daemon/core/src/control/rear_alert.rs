//! Rear-collision alert from the rear-safety predictions: levels none / caution / danger.
//!
//! A level is raised once the prediction has been below its threshold (danger below
//! `danger_below`, caution below `caution_below`) on consecutive ticks spanning at least
//! `raise_after_us` (0: at once; the daemon's 50 ms is two ticks at 20 Hz, so a one-tick dip
//! of the prediction raises nothing). It is lowered only when the prediction has
//! risen above the threshold plus `hysteresis` *and* the current level has been held for at
//! least `min_hold_us`. An invalid (non-finite) prediction holds the level (the supervisor reports
//! the model fault) and breaks a run of ticks asking for a higher one. The alert carries the
//! rear range and closing speed.
//!
//! Under [`AlertRule::Threat`] the prediction's level is capped by what can actually hit:
//! danger only while a rear vehicle closes faster than `min_closing_mps` (and danger drops to
//! caution on the first tick it does not), caution only while a tracked rear vehicle moves
//! faster than `min_rear_speed_mps`, or the prediction is falling and the rear vehicle is not
//! falling back faster than `min_closing_mps`; without, a held caution
//! drops once its hold is over. A car standing close behind a standing ego occupies the rear
//! box (the cumulant is the paper's) but raises nothing.

use super::ParamError;

/// Parameters of [`RearAlert`].
#[derive(Debug, Clone, PartialEq)]
pub struct RearAlertParams {
    /// Caution when the rear prediction is below this.
    pub caution_below: f32,
    /// Danger when the rear prediction is below this (≤ `caution_below`).
    pub danger_below: f32,
    /// Margin above a threshold needed to lower the level.
    pub hysteresis: f32,
    /// Minimum time a raised level is held before it may be lowered, µs.
    pub min_hold_us: i64,
    /// A higher level is raised only when the prediction has asked for it on consecutive ticks
    /// spanning at least this long, µs (0 = on the first such tick).
    pub raise_after_us: i64,
    /// Which levels the prediction alone may raise.
    pub rule: AlertRule,
    /// Danger needs a rear vehicle closing faster than this, m/s (the perception's closing speed
    /// is 0 without a track). Threat rule only.
    pub min_closing_mps: f32,
    /// Caution without a closing vehicle needs a tracked rear vehicle moving faster than this
    /// (ego speed plus closing speed), m/s, or a falling prediction. Threat rule only.
    pub min_rear_speed_mps: f32,
    /// The prediction is falling when it is more than this below its highest value over the
    /// last `falling_window_us`.
    pub falling_by: f32,
    /// Window of the falling test, µs (at most [`FALLING_CAPACITY`] ticks of it are kept).
    pub falling_window_us: i64,
}

/// What may raise the alert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AlertRule {
    /// The prediction alone, as in the paper: the level follows the rear box's predicted
    /// occupancy, also for a car standing close behind a standing ego.
    Prediction,
    /// The prediction, capped by what can hit: danger while a rear vehicle closes, caution
    /// while one moves behind or the prediction falls.
    #[default]
    Threat,
}

/// Ticks of prediction history kept for the falling test (1.6 s at 20 Hz; at higher tick rates
/// the window is cut to the last this many ticks).
pub const FALLING_CAPACITY: usize = 32;

impl RearAlertParams {
    /// Checks 0 ≤ danger ≤ caution ≤ 1, hysteresis in [0, 1), hold ≥ 0, closing threshold
    /// finite and ≥ 0, falling drop in (0, 1], falling window in (0, 2 s].
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(0.0..=1.0).contains(&self.caution_below) {
            return Err(ParamError::new("caution_below", "must be in [0, 1]"));
        }
        if !(0.0..=self.caution_below).contains(&self.danger_below) {
            return Err(ParamError::new(
                "danger_below",
                format!(
                    "{} must be in [0, caution_below = {}]",
                    self.danger_below, self.caution_below
                ),
            ));
        }
        if !(0.0..1.0).contains(&self.hysteresis) {
            return Err(ParamError::new("hysteresis", "must be in [0, 1)"));
        }
        if self.min_hold_us < 0 {
            return Err(ParamError::new("min_hold_ms", "must be >= 0"));
        }
        if !(0..=1_000_000).contains(&self.raise_after_us) {
            return Err(ParamError::new("raise_after_ms", "must be in [0, 1000]"));
        }
        if !(self.min_closing_mps.is_finite() && self.min_closing_mps >= 0.0) {
            return Err(ParamError::new(
                "min_closing_mps",
                "must be finite and >= 0",
            ));
        }
        if !(self.min_rear_speed_mps.is_finite() && self.min_rear_speed_mps >= 0.0) {
            return Err(ParamError::new(
                "min_rear_speed_mps",
                "must be finite and >= 0",
            ));
        }
        if !(self.falling_by > 0.0 && self.falling_by <= 1.0) {
            return Err(ParamError::new("falling_by", "must be in (0, 1]"));
        }
        if !(1..=2_000_000).contains(&self.falling_window_us) {
            return Err(ParamError::new("falling_window_ms", "must be in (0, 2000]"));
        }
        Ok(())
    }
}

/// Alert level (maps to `rear_alert_t.LEVEL_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum AlertLevel {
    /// No alert.
    #[default]
    None = 0,
    /// Rear safety is degrading.
    Caution = 1,
    /// Rear collision likely.
    Danger = 2,
}

/// One tick's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RearAlertInput {
    /// Rear-safety prediction at the alert's horizon, expected in [0, 1].
    pub rear_prediction: f32,
    /// Range to the rear vehicle from the rear bumper, m; negative if none.
    pub rear_range_m: f32,
    /// Rear vehicle speed minus ego speed, m/s, positive = closing.
    pub closing_speed_mps: f32,
    /// Rear vehicle speed, m/s (the perception's ego speed plus closing speed, ≥ 0; 0 without
    /// a track).
    pub rear_vehicle_speed_mps: f32,
}

/// One tick's output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RearAlertOutput {
    /// Current level.
    pub level: AlertLevel,
    /// The prediction used (NaN passes through so the output shows the fault).
    pub rear_prediction: f32,
    /// Carried from the input.
    pub rear_range_m: f32,
    /// Carried from the input.
    pub closing_speed_mps: f32,
    /// True on the tick the level changed.
    pub changed: bool,
}

/// Rear alert state machine.
#[derive(Debug, Clone)]
pub struct RearAlert {
    params: RearAlertParams,
    level: AlertLevel,
    since_us: i64,
    /// The run of ticks asking for more than `level`: its first tick and the lowest level
    /// asked for on any tick of it (what the run has confirmed).
    pending: Option<(i64, AlertLevel)>,
    /// The last finite predictions with their times, a ring of `history_len` entries ending at
    /// `history_next - 1`.
    history: [(i64, f32); FALLING_CAPACITY],
    history_next: usize,
    history_len: usize,
}

impl RearAlert {
    /// An alert at level none with validated parameters.
    pub fn new(params: RearAlertParams) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            params,
            level: AlertLevel::None,
            since_us: i64::MIN,
            pending: None,
            history: [(0, 0.0); FALLING_CAPACITY],
            history_next: 0,
            history_len: 0,
        })
    }

    /// True when `p` is more than `falling_by` below the highest prediction of the window.
    fn falling(&self, now_us: i64, p: f32) -> bool {
        let mut highest = f32::NEG_INFINITY;
        for k in 0..self.history_len {
            let i = (self.history_next + FALLING_CAPACITY - 1 - k) % FALLING_CAPACITY;
            let (t_us, q) = self.history[i];
            if now_us.saturating_sub(t_us) > self.params.falling_window_us {
                break;
            }
            highest = highest.max(q);
        }
        highest - p > self.params.falling_by
    }

    fn remember(&mut self, now_us: i64, p: f32) {
        self.history[self.history_next] = (now_us, p);
        self.history_next = (self.history_next + 1) % FALLING_CAPACITY;
        self.history_len = (self.history_len + 1).min(FALLING_CAPACITY);
    }

    /// The highest level this tick's threat allows.
    fn cap(&self, now_us: i64, p: f32, input: &RearAlertInput) -> AlertLevel {
        if self.params.rule == AlertRule::Prediction {
            return AlertLevel::Danger;
        }
        let closing = input.closing_speed_mps;
        if closing > self.params.min_closing_mps {
            return AlertLevel::Danger;
        }
        let tracked = input.rear_range_m >= 0.0;
        // A car at speed behind would hit if the ego braked.
        let exposed = tracked && input.rear_vehicle_speed_mps > self.params.min_rear_speed_mps;
        // A falling prediction counts unless the rear vehicle is seen falling back: the ego
        // pulling away from a car crawling behind it is no threat.
        let receding = tracked && closing < -self.params.min_closing_mps;
        if exposed || (!receding && self.falling(now_us, p)) {
            AlertLevel::Caution
        } else {
            AlertLevel::None
        }
    }

    /// The level the prediction alone asks for, with `margin` added to the thresholds.
    fn level_for(&self, p: f32, margin: f32) -> AlertLevel {
        if p < self.params.danger_below + margin {
            AlertLevel::Danger
        } else if p < self.params.caution_below + margin {
            AlertLevel::Caution
        } else {
            AlertLevel::None
        }
    }

    /// One tick.
    pub fn process(&mut self, now_us: i64, input: &RearAlertInput, out: &mut RearAlertOutput) {
        let p = input.rear_prediction;
        let before = self.level;
        if p.is_finite() {
            let cap = self.cap(now_us, p, input);
            self.remember(now_us, p);
            let raw = self.level_for(p, 0.0).min(cap);
            if raw > self.level {
                let (first_us, asked) = match self.pending {
                    Some((first, lowest)) => (first, lowest.min(raw)),
                    None => (now_us, raw),
                };
                if now_us.saturating_sub(first_us) >= self.params.raise_after_us {
                    self.level = asked;
                    self.since_us = now_us;
                    // A higher level asked for on this tick starts its own run.
                    self.pending = (raw > asked).then_some((now_us, raw));
                } else {
                    self.pending = Some((first_us, asked));
                }
            } else if raw < self.level {
                self.pending = None;
                // Lower only past the hysteresis margin, and only after the hold time; lower to
                // the level the margin-shifted thresholds give (so danger may step to caution).
                let held_us = now_us.saturating_sub(self.since_us);
                let with_margin = self.level_for(p, self.params.hysteresis).min(cap);
                let mut next = self.level;
                if held_us >= self.params.min_hold_us && with_margin < self.level {
                    next = with_margin;
                }
                // Danger is never held without a threat: it steps down to caution at once (and
                // the caution is held from here).
                if next == AlertLevel::Danger && cap < AlertLevel::Danger {
                    next = AlertLevel::Caution;
                }
                if next != self.level {
                    self.level = next;
                    self.since_us = now_us;
                }
            } else {
                self.pending = None;
            }
        } else {
            // The level is held, but a run of asking ticks is broken: a dip before a model
            // fault and one after it are not two consecutive ticks.
            self.pending = None;
        }
        out.level = self.level;
        out.rear_prediction = p;
        out.rear_range_m = input.rear_range_m;
        out.closing_speed_mps = input.closing_speed_mps;
        out.changed = self.level != before;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn alert() -> RearAlert {
        RearAlert::new(RearAlertParams {
            caution_below: 0.6,
            danger_below: 0.3,
            hysteresis: 0.1,
            min_hold_us: 1_000_000,
            raise_after_us: 0,
            rule: AlertRule::Threat,
            min_closing_mps: 0.5,
            min_rear_speed_mps: 2.0,
            falling_by: 0.1,
            falling_window_us: 500_000,
        })
        .unwrap()
    }

    fn confirming_alert() -> RearAlert {
        RearAlert::new(RearAlertParams {
            raise_after_us: 50_000,
            ..alert().params
        })
        .unwrap()
    }

    /// One tick with a rear vehicle 7.5 m behind closing at 3 m/s on a standing ego.
    fn step(a: &mut RearAlert, now_us: i64, p: f32) -> RearAlertOutput {
        step_closing(a, now_us, p, 3.0)
    }

    /// One tick with a rear vehicle 7.5 m behind closing at `closing_mps` on a standing ego.
    fn step_closing(a: &mut RearAlert, now_us: i64, p: f32, closing_mps: f32) -> RearAlertOutput {
        step_moving(a, now_us, p, closing_mps, 0.0, 7.5)
    }

    fn step_moving(
        a: &mut RearAlert,
        now_us: i64,
        p: f32,
        closing_mps: f32,
        ego_speed_mps: f32,
        rear_range_m: f32,
    ) -> RearAlertOutput {
        let mut out = RearAlertOutput::default();
        a.process(
            now_us,
            &RearAlertInput {
                rear_prediction: p,
                rear_range_m,
                closing_speed_mps: closing_mps,
                rear_vehicle_speed_mps: (ego_speed_mps + closing_mps).max(0.0),
            },
            &mut out,
        );
        out
    }

    #[test]
    fn escalates_immediately_and_carries_range_and_closing_speed() {
        let mut a = alert();
        assert_eq!(step(&mut a, 0, 0.9).level, AlertLevel::None);
        let out = step(&mut a, 50_000, 0.5);
        assert_eq!(out.level, AlertLevel::Caution);
        assert!(out.changed);
        assert_eq!(out.rear_range_m, 7.5);
        assert_eq!(out.closing_speed_mps, 3.0);
        assert_eq!(step(&mut a, 100_000, 0.1).level, AlertLevel::Danger);
    }

    #[test]
    fn holds_for_the_minimum_time_and_needs_the_hysteresis_margin() {
        let mut a = alert();
        step(&mut a, 0, 0.2); // danger at t = 0
                              // Prediction recovers fully, but the hold time is not over.
        assert_eq!(step(&mut a, 500_000, 0.95).level, AlertLevel::Danger);
        // Hold time over, but 0.35 is inside the hysteresis band above 0.3: stays danger.
        assert_eq!(step(&mut a, 1_000_000, 0.35).level, AlertLevel::Danger);
        // 0.45 clears danger + margin, but is inside caution: steps down to caution.
        let out = step(&mut a, 1_050_000, 0.45);
        assert_eq!(out.level, AlertLevel::Caution);
        assert!(out.changed);
        // Caution is held one more second even though the prediction is high.
        assert_eq!(step(&mut a, 1_500_000, 0.95).level, AlertLevel::Caution);
        assert_eq!(step(&mut a, 2_050_000, 0.95).level, AlertLevel::None);
    }

    #[test]
    fn a_one_tick_dip_raises_nothing_when_confirmation_is_asked_for() {
        let mut a = confirming_alert();
        assert_eq!(step(&mut a, 0, 0.9).level, AlertLevel::None);
        assert_eq!(step(&mut a, 50_000, 0.1).level, AlertLevel::None);
        assert_eq!(step(&mut a, 100_000, 0.9).level, AlertLevel::None);
        // Two ticks in a row: raised on the second, to the level both asked for (caution).
        assert_eq!(step(&mut a, 150_000, 0.5).level, AlertLevel::None);
        let out = step(&mut a, 200_000, 0.1);
        assert_eq!(out.level, AlertLevel::Caution);
        assert!(out.changed);
        // Danger was asked for on one tick only: it needs a second one.
        assert_eq!(step(&mut a, 250_000, 0.1).level, AlertLevel::Danger);
    }

    #[test]
    fn confirmation_is_timed_not_counted() {
        // At 100 Hz a 50 ms confirmation takes six ticks (0, 10, ..., 50 ms).
        let mut a = confirming_alert();
        for k in 0..5 {
            assert_eq!(step(&mut a, k * 10_000, 0.5).level, AlertLevel::None);
        }
        assert_eq!(step(&mut a, 50_000, 0.5).level, AlertLevel::Caution);
        // A non-finite prediction breaks a run: the dips before and after it are one tick each.
        let mut a = confirming_alert();
        step(&mut a, 0, 0.5);
        step(&mut a, 50_000, f32::NAN);
        assert_eq!(step(&mut a, 100_000, 0.5).level, AlertLevel::None);
        assert_eq!(step(&mut a, 150_000, 0.5).level, AlertLevel::Caution);
    }

    #[test]
    fn non_finite_prediction_holds_the_level() {
        let mut a = alert();
        step(&mut a, 0, 0.5);
        let out = step(&mut a, 5_000_000, f32::NAN);
        assert_eq!(out.level, AlertLevel::Caution);
        assert!(out.rear_prediction.is_nan());
        assert!(!out.changed);
    }

    #[test]
    fn a_car_stopped_close_behind_raises_nothing_and_danger_needs_a_closing_car() {
        // Standing from the start with a low prediction (the box at d_min is occupied) and no
        // closing (0.3 m/s is below the threshold): nothing is raised.
        let mut a = alert();
        for k in 0..200 {
            let out = step_closing(&mut a, k * 50_000, 0.1, if k % 2 == 0 { 0.0 } else { 0.3 });
            assert_eq!(out.level, AlertLevel::None, "tick {k}");
        }
        // A car closes (danger), then stops behind: danger steps down to caution on the first
        // tick without closing; the caution is held 1 s from there and then drops.
        let mut a = alert();
        assert_eq!(step(&mut a, 0, 0.1).level, AlertLevel::Danger);
        let out = step_closing(&mut a, 50_000, 0.1, 0.0);
        assert_eq!(out.level, AlertLevel::Caution);
        assert!(out.changed);
        for k in 2..21 {
            let out = step_closing(&mut a, k * 50_000, 0.1, 0.0);
            assert_eq!(out.level, AlertLevel::Caution, "tick {k}: held");
        }
        let out = step_closing(&mut a, 1_050_000, 0.1, 0.0);
        assert_eq!(out.level, AlertLevel::None);
        assert!(out.changed);
        for k in 22..200 {
            assert_eq!(
                step_closing(&mut a, k * 50_000, 0.1, 0.0).level,
                AlertLevel::None
            );
        }
        // It starts again towards the ego: danger at once.
        assert_eq!(step(&mut a, 10_000_000, 0.1).level, AlertLevel::Danger);
    }

    #[test]
    fn a_tailgater_at_speed_keeps_caution_but_not_danger() {
        // Ego at 20 m/s, a car 10 m behind at the same speed: the rear box is occupied, nothing
        // closes. Caution (it would hit if the ego braked), never danger.
        let mut a = alert();
        for k in 0..200 {
            let out = step_moving(&mut a, k * 50_000, 0.1, 0.0, 20.0, 10.0);
            assert_eq!(out.level, AlertLevel::Caution, "tick {k}");
        }
        // The ego brakes: the car closes, danger at once.
        let out = step_moving(&mut a, 10_000_000, 0.1, 4.0, 18.0, 9.0);
        assert_eq!(out.level, AlertLevel::Danger);
        // Untracked (range negative): speed alone does not keep a caution past its hold.
        let mut a = alert();
        assert_eq!(step(&mut a, 0, 0.5).level, AlertLevel::Caution);
        for k in 1..40 {
            let level = step_moving(&mut a, k * 50_000, 0.5, 0.0, 20.0, -1.0).level;
            let want = if k < 20 {
                AlertLevel::Caution
            } else {
                AlertLevel::None
            };
            assert_eq!(level, want, "tick {k}");
        }
        // Below min_rear_speed_mps (a queue creeping at 1.5 m/s) raises nothing.
        let mut a = alert();
        for k in 0..50 {
            let out = step_moving(&mut a, k * 50_000, 0.1, 0.0, 1.5, 3.0);
            assert_eq!(out.level, AlertLevel::None, "tick {k}");
        }
    }

    #[test]
    fn the_prediction_rule_is_the_paper_alert() {
        // The same standing case as above: under the prediction rule the occupied box is danger
        // and stays danger.
        let mut a = RearAlert::new(RearAlertParams {
            rule: AlertRule::Prediction,
            ..alert().params
        })
        .unwrap();
        for k in 0..200 {
            let out = step_closing(&mut a, k * 50_000, 0.1, 0.0);
            assert_eq!(out.level, AlertLevel::Danger, "tick {k}");
        }
    }

    #[test]
    fn a_closing_car_keeps_danger_past_the_hold() {
        let mut a = alert();
        assert_eq!(step(&mut a, 0, 0.9).level, AlertLevel::None);
        assert_eq!(step(&mut a, 50_000, 0.1).level, AlertLevel::Danger);
        for k in 2..200 {
            assert_eq!(
                step(&mut a, k * 50_000, 0.1).level,
                AlertLevel::Danger,
                "tick {k}"
            );
        }
    }

    #[test]
    fn a_falling_prediction_raises_without_a_closing_speed() {
        // No confirmed track yet (closing 0), but the prediction falls 0.2 a tick.
        let mut a = alert();
        let levels: Vec<AlertLevel> = [0.9, 0.7, 0.5, 0.3, 0.1]
            .iter()
            .enumerate()
            .map(|(k, &p)| step_closing(&mut a, k as i64 * 50_000, p, 0.0).level)
            .collect();
        use AlertLevel::*;
        // A falling prediction alone gives caution; danger needs a closing car.
        assert_eq!(levels, [None, None, Caution, Caution, Caution]);
        // It stops falling: 0.5 s after its highest value of 0.3 it no longer counts, and the
        // level drops once the hold of 1 s since caution (at 0.1 s) is over.
        for k in 5..22 {
            assert_eq!(
                step_closing(&mut a, k * 50_000, 0.1, 0.0).level,
                Caution,
                "tick {k}"
            );
        }
        assert_eq!(step_closing(&mut a, 1_100_000, 0.1, 0.0).level, None);
    }

    #[test]
    fn a_falling_prediction_raises_nothing_while_the_rear_car_falls_back() {
        // The ego pulls away at 3 m/s from a car crawling behind at 0.4 m/s: the prediction
        // falls, but the car behind recedes (closing -2.6 m/s) and moves below
        // min_rear_speed_mps.
        let mut a = alert();
        for (k, p) in [0.9, 0.7, 0.5, 0.3, 0.1].into_iter().enumerate() {
            let out = step_moving(&mut a, k as i64 * 50_000, p, -2.6, 3.0, 6.0);
            assert_eq!(out.level, AlertLevel::None, "tick {k}");
        }
    }

    #[test]
    fn a_slow_drift_is_not_falling() {
        // 0.005 a tick is 0.05 per 0.5 s window, below the 0.1 asked for.
        let mut a = alert();
        for k in 0..170 {
            let p = 0.9 - 0.005 * k as f32;
            assert_eq!(
                step_closing(&mut a, k * 50_000, p, 0.0).level,
                AlertLevel::None,
                "{p}"
            );
        }
        // At 1 kHz the ring keeps the last 32 ms only; a fast fall is still seen within them.
        let mut a = alert();
        let mut level = AlertLevel::None;
        for k in 0..40 {
            level = step_closing(&mut a, k * 1_000, 0.9 - 0.01 * k as f32, 0.0).level;
        }
        assert_eq!(level, AlertLevel::Caution);
    }

    #[test]
    fn validation() {
        let bad = RearAlertParams {
            caution_below: 0.3,
            danger_below: 0.6,
            ..alert().params
        };
        assert_eq!(bad.validate().unwrap_err().field, "danger_below");
        let bad = RearAlertParams {
            raise_after_us: -1,
            ..alert().params
        };
        assert_eq!(bad.validate().unwrap_err().field, "raise_after_ms");
        for (bad, field) in [
            (
                RearAlertParams {
                    min_closing_mps: -0.1,
                    ..alert().params
                },
                "min_closing_mps",
            ),
            (
                RearAlertParams {
                    min_rear_speed_mps: f32::NAN,
                    ..alert().params
                },
                "min_rear_speed_mps",
            ),
            (
                RearAlertParams {
                    falling_by: 0.0,
                    ..alert().params
                },
                "falling_by",
            ),
            (
                RearAlertParams {
                    falling_window_us: 0,
                    ..alert().params
                },
                "falling_window_ms",
            ),
        ] {
            assert_eq!(bad.validate().unwrap_err().field, field);
        }
    }
}

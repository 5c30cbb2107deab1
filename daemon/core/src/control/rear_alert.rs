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
}

impl RearAlertParams {
    /// Checks 0 ≤ danger ≤ caution ≤ 1, hysteresis in [0, 1), hold ≥ 0.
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
        })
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
            let raw = self.level_for(p, 0.0);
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
                let with_margin = self.level_for(p, self.params.hysteresis);
                if held_us >= self.params.min_hold_us && with_margin < self.level {
                    self.level = with_margin;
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

    fn step(a: &mut RearAlert, now_us: i64, p: f32) -> RearAlertOutput {
        let mut out = RearAlertOutput::default();
        a.process(
            now_us,
            &RearAlertInput {
                rear_prediction: p,
                rear_range_m: 7.5,
                closing_speed_mps: 3.0,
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
    fn validation() {
        let bad = RearAlertParams {
            caution_below: 0.3,
            danger_below: 0.6,
            hysteresis: 0.1,
            min_hold_us: 0,
            raise_after_us: 0,
        };
        assert_eq!(bad.validate().unwrap_err().field, "danger_below");
        let bad = RearAlertParams {
            raise_after_us: -1,
            ..alert().params
        };
        assert_eq!(bad.validate().unwrap_err().field, "raise_after_ms");
    }
}

//! Per-episode metrics from the simulator's ground truth: collision, minimum
//! gap, time inside the front safety zone, maximum deceleration, RMS jerk,
//! stop distance, rear impact speed, prediction counts, controller compute time;
//! per rear-alert rule, rear-warning lead times, false rear warnings and danger
//! while nothing closes from behind.

/// Front/rear zone length h = d_min + τ·v (paper eq. 2).
pub const TAU_S: f64 = 3.0;
pub const D_MIN_M: f64 = 4.0;
/// A rear-zone intrusion counts as an event only after this long clear, s.
pub const REAR_CLEAR_BEFORE_S: f64 = 1.0;
/// An alert onset with no intrusion within this time is a false warning, s.
pub const FALSE_WARNING_WINDOW_S: f64 = 5.0;
/// Alerts raised up to this long after an intrusion onset still count as
/// (late) warnings of it, s.
pub const LATE_WARNING_WINDOW_S: f64 = 3.0;
/// A rear vehicle in the rear zone is a threat while it closes faster than this (truth), m/s.
pub const THREAT_CLOSING_MPS: f64 = 0.5;
/// Rear-alert rules run side by side on every episode: the daemon's default (threat) and the
/// paper's prediction-only alert, in this order.
pub const RULES: usize = 2;

/// One tick's truth, as recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickSample {
    pub t_s: f64,
    pub ego_speed_mps: f64,
    pub ego_accel_mps2: f64,
    /// Bumper gap to the lead and its speed (None without a lead).
    pub lead: Option<(f64, f64)>,
    /// Bumper gap to the rear vehicle and its speed.
    pub rear: Option<(f64, f64)>,
    /// The rear alert's level under each rule (0 none, 1 caution, 2 danger; see [`RULES`]).
    pub rear_level: [u8; RULES],
    pub predictions: usize,
    pub model_rows: usize,
    pub compute_us: f64,
}

/// Summary of one episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodeMetrics {
    pub collision: Option<&'static str>,
    pub duration_s: f64,
    pub min_gap_m: f64,
    pub front_zone_time_s: f64,
    pub max_decel_mps2: f64,
    pub rms_jerk_mps3: f64,
    /// Gap when the ego first came to rest (< 0.1 m/s) behind a stopped lead.
    pub stop_gap_m: Option<f64>,
    /// Closest gap to the lead while it stood (< 0.1 m/s): the stop distance, also for an
    /// ego that rolls slowly towards the stopped car without coming to rest.
    pub standing_gap_m: Option<f64>,
    pub predictions_per_step: f64,
    pub model_rows_per_step: f64,
    /// The most predictions and model rows of one step.
    pub predictions_max: usize,
    pub model_rows_max: usize,
    /// Rear vehicle speed minus ego speed at a rear-end collision, m/s (truth).
    pub rear_impact_mps: Option<f64>,
    pub compute_us_mean: f64,
    pub compute_us_p99: f64,
    /// The rear alert's figures under each rule (see [`RULES`]).
    pub rear: [RearMetrics; RULES],
    /// Ticks on which nothing closed from behind (no rear vehicle, or the truth's rear vehicle
    /// no faster than the ego).
    pub nothing_closes_ticks: u32,
}

/// One rear-alert rule's figures on one episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RearMetrics {
    /// Lead time of the alert (caution or above) before each rear threat, s (negative = late,
    /// NaN = missed). A threat: a vehicle in the rear zone closing faster than
    /// [`THREAT_CLOSING_MPS`], after ≥ 1 s without one.
    pub threat_lead_times_s: Vec<f64>,
    /// The same for each rear-zone entry (the zone clear ≥ 1 s, then occupied), with or
    /// without closing: the paper's event.
    pub zone_lead_times_s: Vec<f64>,
    /// Alert onsets with no rear-zone intrusion in the next 5 s.
    pub false_warnings: u32,
    pub alert_onsets: u32,
    /// Nothing-closes ticks with the alert at danger.
    pub danger_while_nothing_closes_ticks: u32,
}

/// True when no rear vehicle is there or it is no faster than the ego (truth).
fn nothing_closes(s: &TickSample) -> bool {
    s.rear.is_none_or(|(_, v)| v - s.ego_speed_mps <= 0.0)
}

fn rear_in_zone(s: &TickSample) -> bool {
    s.rear
        .is_some_and(|(gap, v)| gap < D_MIN_M + TAU_S * v.max(0.0))
}

fn rear_threat(s: &TickSample) -> bool {
    rear_in_zone(s)
        && s.rear
            .is_some_and(|(_, v)| v - s.ego_speed_mps > THREAT_CLOSING_MPS)
}

/// Compute the metrics of a recorded episode.
pub fn summarise(
    samples: &[TickSample],
    dt_s: f64,
    collision: Option<&'static str>,
) -> EpisodeMetrics {
    let n = samples.len();
    let mut m = EpisodeMetrics {
        collision,
        duration_s: n as f64 * dt_s,
        min_gap_m: f64::INFINITY,
        ..Default::default()
    };
    let mut jerk_sq = 0.0;
    let mut compute: Vec<f64> = Vec::with_capacity(n);
    for (i, s) in samples.iter().enumerate() {
        if let Some((gap, lead_v)) = s.lead {
            m.min_gap_m = m.min_gap_m.min(gap);
            if gap < D_MIN_M + TAU_S * s.ego_speed_mps {
                m.front_zone_time_s += dt_s;
            }
            if lead_v < 0.1 {
                m.standing_gap_m = Some(m.standing_gap_m.map_or(gap, |g| g.min(gap)));
                if m.stop_gap_m.is_none() && i > 0 && s.ego_speed_mps < 0.1 {
                    m.stop_gap_m = Some(gap);
                }
            }
        }
        m.max_decel_mps2 = m.max_decel_mps2.max(-s.ego_accel_mps2);
        if nothing_closes(s) {
            m.nothing_closes_ticks += 1;
            for (r, &level) in m.rear.iter_mut().zip(&s.rear_level) {
                r.danger_while_nothing_closes_ticks += u32::from(level >= 2);
            }
        }
        if i > 0 {
            let j = (s.ego_accel_mps2 - samples[i - 1].ego_accel_mps2) / dt_s;
            jerk_sq += j * j;
        }
        m.predictions_per_step += s.predictions as f64;
        m.model_rows_per_step += s.model_rows as f64;
        m.predictions_max = m.predictions_max.max(s.predictions);
        m.model_rows_max = m.model_rows_max.max(s.model_rows);
        compute.push(s.compute_us);
    }
    if n > 0 {
        m.predictions_per_step /= n as f64;
        m.model_rows_per_step /= n as f64;
        m.compute_us_mean = compute.iter().sum::<f64>() / n as f64;
        compute.sort_by(f64::total_cmp);
        m.compute_us_p99 = compute[((n as f64 * 0.99) as usize).min(n - 1)];
    }
    if n > 1 {
        m.rms_jerk_mps3 = (jerk_sq / (n - 1) as f64).sqrt();
    }
    if !m.min_gap_m.is_finite() {
        m.min_gap_m = f64::NAN;
    }
    if collision == Some("rear") {
        m.rear_impact_mps = samples
            .last()
            .and_then(|s| s.rear.map(|(_, v)| v - s.ego_speed_mps));
    }
    let in_zone: Vec<bool> = samples.iter().map(rear_in_zone).collect();
    let threat: Vec<bool> = samples.iter().map(rear_threat).collect();
    for (rule, r) in m.rear.iter_mut().enumerate() {
        rear_events(samples, &in_zone, &threat, dt_s, rule, r);
    }
    m
}

/// Rear threats and rear-zone entries (per tick, `threat` and `in_zone`) with the lead time of
/// the alert (of rule `rule`) that covered them, and alert onsets with no intrusion in the next
/// 5 s (false warnings).
fn rear_events(
    samples: &[TickSample],
    in_zone: &[bool],
    threat: &[bool],
    dt_s: f64,
    rule: usize,
    m: &mut RearMetrics,
) {
    let fw_ticks = (FALSE_WARNING_WINDOW_S / dt_s).round() as usize;
    let alert: Vec<bool> = samples.iter().map(|s| s.rear_level[rule] >= 1).collect();
    for i in 0..samples.len() {
        if alert[i] && (i == 0 || !alert[i - 1]) {
            m.alert_onsets += 1;
            let end = (i + fw_ticks).min(samples.len() - 1);
            if !in_zone[i..=end].iter().any(|&z| z) {
                m.false_warnings += 1;
            }
        }
    }
    m.threat_lead_times_s = lead_times(threat, &alert, dt_s);
    m.zone_lead_times_s = lead_times(in_zone, &alert, dt_s);
}

/// For each onset of `event` after ≥ 1 s without it: how long the alert had been on (≥ 0), or
/// minus how long after the onset it came (up to 3 s), or NaN when it did not.
fn lead_times(event: &[bool], alert: &[bool], dt_s: f64) -> Vec<f64> {
    let clear_ticks = (REAR_CLEAR_BEFORE_S / dt_s).round() as usize;
    let late_ticks = (LATE_WARNING_WINDOW_S / dt_s).round() as usize;
    let mut out = Vec::new();
    let mut clear_run = 0usize;
    let mut alert_start: Option<usize> = None;
    for i in 0..event.len() {
        if alert[i] {
            if i == 0 || !alert[i - 1] {
                alert_start = Some(i);
            }
        } else {
            alert_start = None;
        }
        if event[i] {
            if clear_run >= clear_ticks {
                out.push(match alert_start {
                    Some(s) => (i - s) as f64 * dt_s,
                    None => {
                        let end = (i + late_ticks).min(event.len() - 1);
                        match (i..=end).find(|&k| alert[k]) {
                            Some(k) => -((k - i) as f64) * dt_s,
                            None => f64::NAN,
                        }
                    }
                });
            }
            clear_run = 0;
        } else {
            clear_run += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, v: f64, a: f64, lead: Option<(f64, f64)>) -> TickSample {
        TickSample {
            t_s: t,
            ego_speed_mps: v,
            ego_accel_mps2: a,
            lead,
            rear: None,
            rear_level: [0; RULES],
            predictions: 21,
            model_rows: 42,
            compute_us: 10.0,
        }
    }

    #[test]
    fn front_metrics_by_hand() {
        // v = 10 → h_f = 34 m. Gaps 40, 30, 20 → two ticks in the zone.
        let s = vec![
            sample(0.0, 10.0, 0.0, Some((40.0, 10.0))),
            sample(0.05, 10.0, -1.0, Some((30.0, 10.0))),
            sample(0.1, 10.0, -2.0, Some((20.0, 10.0))),
        ];
        let m = summarise(&s, 0.05, None);
        assert_eq!(m.min_gap_m, 20.0);
        assert!((m.front_zone_time_s - 0.1).abs() < 1e-12);
        assert_eq!(m.max_decel_mps2, 2.0);
        // jerks −20, −20 → RMS 20.
        assert!((m.rms_jerk_mps3 - 20.0).abs() < 1e-9);
        assert_eq!(m.predictions_per_step, 21.0);
        assert_eq!(m.stop_gap_m, None);
        assert_eq!(m.standing_gap_m, None);
    }

    #[test]
    fn stop_distance_with_and_without_coming_to_rest() {
        // The lead stands from the second tick; the ego rolls 12 → 9 → 8 m and then rests.
        let creep = vec![
            sample(0.0, 2.0, 0.0, Some((14.0, 1.0))),
            sample(0.05, 0.5, 0.0, Some((12.0, 0.0))),
            sample(0.1, 0.3, 0.0, Some((9.0, 0.0))),
            sample(0.15, 0.2, 0.0, Some((8.0, 0.0))),
        ];
        let m = summarise(&creep, 0.05, None);
        assert_eq!((m.stop_gap_m, m.standing_gap_m), (None, Some(8.0)));
        let mut rest = creep.clone();
        rest.push(sample(0.2, 0.05, 0.0, Some((7.9, 0.0))));
        rest.push(sample(0.25, 0.0, 0.0, Some((7.9, 0.5))));
        rest.push(sample(0.3, 0.5, 0.0, Some((6.0, 1.0))));
        let m = summarise(&rest, 0.05, None);
        assert_eq!((m.stop_gap_m, m.standing_gap_m), (Some(7.9), Some(7.9)));
    }

    #[test]
    fn rear_lead_time_and_false_warning() {
        let dt = 0.05;
        let mut s: Vec<TickSample> = (0..400)
            .map(|i| sample(i as f64 * dt, 20.0, 0.0, None))
            .collect();
        // Rear at 30 m doing 20 m/s: zone 64 m → occupied; at 100 m clear.
        for (i, x) in s.iter_mut().enumerate() {
            x.rear = Some((if i >= 100 { 30.0 } else { 100.0 }, 20.0));
            // Rule 0 alerts from tick 60 on: 2 s before the intrusion at tick 100; rule 1
            // from tick 110, 0.5 s late.
            x.rear_level = [u8::from(i >= 60), 2 * u8::from(i >= 110)];
        }
        let m = summarise(&s, dt, None);
        let r = &m.rear[0];
        assert_eq!(r.zone_lead_times_s.len(), 1);
        assert!((r.zone_lead_times_s[0] - 2.0).abs() < 1e-9);
        assert_eq!(r.false_warnings, 0);
        // Nothing closes: an entry, not a threat.
        assert!(r.threat_lead_times_s.is_empty());
        assert!((m.rear[1].zone_lead_times_s[0] + 0.5).abs() < 1e-9);
        // An alert with the zone clear for the next 5 s is false.
        for x in s.iter_mut() {
            x.rear = Some((100.0, 20.0));
        }
        let m = summarise(&s, dt, None);
        assert_eq!(m.rear[0].false_warnings, 1);
        assert_eq!(m.rear[0].alert_onsets, 1);
        assert!(m.rear[0].zone_lead_times_s.is_empty());
    }

    #[test]
    fn a_threat_is_a_closing_car_in_the_zone() {
        let dt = 0.05;
        // Ego at 20 m/s; a car 30 m behind (zone 64 m at 20 m/s), at 20 m/s until tick 100,
        // then at 22 m/s (closing 2 m/s): one entry at tick 0 is not after 1 s clear, one
        // threat at tick 100 after 5 s without one.
        let mut s: Vec<TickSample> = (0..200)
            .map(|i| sample(i as f64 * dt, 20.0, 0.0, None))
            .collect();
        for (i, x) in s.iter_mut().enumerate() {
            x.rear = Some((30.0, if i >= 100 { 22.0 } else { 20.0 }));
            x.rear_level = [u8::from(i >= 90), 0];
        }
        let m = summarise(&s, dt, None);
        assert_eq!(m.rear[0].threat_lead_times_s.len(), 1);
        assert!((m.rear[0].threat_lead_times_s[0] - 0.5).abs() < 1e-9);
        assert!(m.rear[1].threat_lead_times_s[0].is_nan());
        assert!(m.rear[0].zone_lead_times_s.is_empty());
    }

    #[test]
    fn danger_while_nothing_closes() {
        // Ego at 20 m/s. Ticks 0–3: no rear vehicle; 4–7: one at 20 m/s (not closing);
        // 8–11: one at 25 m/s (closing). Danger on ticks 2, 5, 9 and 10.
        let mut s: Vec<TickSample> = (0..12)
            .map(|i| sample(i as f64 * 0.05, 20.0, 0.0, None))
            .collect();
        for (i, x) in s.iter_mut().enumerate() {
            x.rear = match i {
                0..=3 => None,
                4..=7 => Some((10.0, 20.0)),
                _ => Some((10.0, 25.0)),
            };
            x.rear_level = [if matches!(i, 2 | 5 | 9 | 10) { 2 } else { 1 }, 2];
        }
        let m = summarise(&s, 0.05, None);
        assert_eq!(m.nothing_closes_ticks, 8);
        assert_eq!(m.rear[0].danger_while_nothing_closes_ticks, 2);
        assert_eq!(m.rear[1].danger_while_nothing_closes_ticks, 8);
    }
}

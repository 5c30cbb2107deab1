//! Per-episode metrics from the simulator's ground truth: collision, minimum
//! gap, time inside the front safety zone, maximum deceleration, RMS jerk,
//! stop distance, prediction counts, controller compute time; rear-warning
//! lead times, false rear warnings and danger while nothing closes from behind.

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
    /// Rear alert at caution or above.
    pub rear_alert: bool,
    /// Rear alert at danger.
    pub rear_danger: bool,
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
    pub compute_us_mean: f64,
    pub compute_us_p99: f64,
    /// Lead time of each rear-danger event, s (negative = late, NaN = missed).
    pub rear_lead_times_s: Vec<f64>,
    pub false_warnings: u32,
    pub alert_onsets: u32,
    /// Ticks on which nothing closed from behind (no rear vehicle, or the truth's rear vehicle
    /// no faster than the ego), and how many of them had the rear alert at danger.
    pub nothing_closes_ticks: u32,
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
            m.danger_while_nothing_closes_ticks += u32::from(s.rear_danger);
        }
        if i > 0 {
            let j = (s.ego_accel_mps2 - samples[i - 1].ego_accel_mps2) / dt_s;
            jerk_sq += j * j;
        }
        m.predictions_per_step += s.predictions as f64;
        m.model_rows_per_step += s.model_rows as f64;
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
    rear_events(samples, dt_s, &mut m);
    m
}

/// Rear-danger events (zone clear for ≥ 1 s, then occupied) with the lead
/// time of the alert that covered them, and alert onsets with no intrusion
/// in the next 5 s (false warnings).
fn rear_events(samples: &[TickSample], dt_s: f64, m: &mut EpisodeMetrics) {
    let clear_ticks = (REAR_CLEAR_BEFORE_S / dt_s).round() as usize;
    let late_ticks = (LATE_WARNING_WINDOW_S / dt_s).round() as usize;
    let fw_ticks = (FALSE_WARNING_WINDOW_S / dt_s).round() as usize;
    let in_zone: Vec<bool> = samples.iter().map(rear_in_zone).collect();
    let alert: Vec<bool> = samples.iter().map(|s| s.rear_alert).collect();
    let mut clear_run = 0usize;
    let mut alert_start: Option<usize> = None;
    for i in 0..samples.len() {
        if alert[i] && (i == 0 || !alert[i - 1]) {
            alert_start = Some(i);
            m.alert_onsets += 1;
            let end = (i + fw_ticks).min(samples.len() - 1);
            if !in_zone[i..=end].iter().any(|&z| z) {
                m.false_warnings += 1;
            }
        }
        if !alert[i] {
            alert_start = None;
        }
        if in_zone[i] {
            if clear_run >= clear_ticks {
                let lead = match alert_start {
                    Some(s) => (i - s) as f64 * dt_s,
                    None => {
                        let end = (i + late_ticks).min(samples.len() - 1);
                        match (i..=end).find(|&k| alert[k]) {
                            Some(k) => -((k - i) as f64) * dt_s,
                            None => f64::NAN,
                        }
                    }
                };
                m.rear_lead_times_s.push(lead);
            }
            clear_run = 0;
        } else {
            clear_run += 1;
        }
    }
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
            rear_alert: false,
            rear_danger: false,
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
            // Alert from tick 60 on: 2 s before the intrusion at tick 100.
            x.rear_alert = i >= 60;
        }
        let m = summarise(&s, dt, None);
        assert_eq!(m.rear_lead_times_s.len(), 1);
        assert!((m.rear_lead_times_s[0] - 2.0).abs() < 1e-9);
        assert_eq!(m.false_warnings, 0);
        // An alert with the zone clear for the next 5 s is false.
        for x in s.iter_mut() {
            x.rear = Some((100.0, 20.0));
        }
        let m = summarise(&s, dt, None);
        assert_eq!(m.false_warnings, 1);
        assert!(m.rear_lead_times_s.is_empty());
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
            x.rear_danger = matches!(i, 2 | 5 | 9 | 10);
        }
        let m = summarise(&s, 0.05, None);
        assert_eq!(m.nothing_closes_ticks, 8);
        assert_eq!(m.danger_while_nothing_closes_ticks, 2);
    }
}

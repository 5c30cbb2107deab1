//! Evaluation statistics: RMSE, Pearson correlation, ROC AUC (rank statistic with ties) and the
//! lead time of a threshold alarm before an event.

/// Root-mean-square error of `pred` against `truth`; `None` when empty.
pub fn rmse(pred: &[f32], truth: &[f32]) -> Option<f64> {
    let n = pred.len().min(truth.len());
    if n == 0 {
        return None;
    }
    let s: f64 = pred
        .iter()
        .zip(truth)
        .map(|(p, t)| (*p as f64 - *t as f64).powi(2))
        .sum();
    Some((s / n as f64).sqrt())
}

/// Pearson correlation; `None` when empty or either side is constant.
pub fn pearson(a: &[f32], b: &[f32]) -> Option<f64> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    let ma = a[..n].iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let mb = b[..n].iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a[..n].iter().zip(&b[..n]) {
        let (dx, dy) = (*x as f64 - ma, *y as f64 - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return None;
    }
    Some(sab / (saa * sbb).sqrt())
}

/// Area under the ROC curve of `score` (higher = more likely positive) for `positive` labels,
/// as the Mann-Whitney statistic with average ranks for ties; `None` without both classes.
pub fn roc_auc(score: &[f32], positive: &[bool]) -> Option<f64> {
    let n = score.len().min(positive.len());
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&i, &j| score[i].total_cmp(&score[j]));
    let mut rank_sum_pos = 0.0f64;
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && score[idx[j + 1]] == score[idx[i]] {
            j += 1;
        }
        let avg_rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            if positive[k] {
                rank_sum_pos += avg_rank;
            }
        }
        i = j + 1;
    }
    let n_pos = positive[..n].iter().filter(|&&p| p).count() as f64;
    let n_neg = n as f64 - n_pos;
    if n_pos == 0.0 || n_neg == 0.0 {
        return None;
    }
    Some((rank_sum_pos - n_pos * (n_pos + 1.0) / 2.0) / (n_pos * n_neg))
}

/// `labels[t]`: is the cumulant 0 (unsafe) at some step within `t+1 ..= t+horizon`
/// (`cumulant[t]` is `c_{t+1}`)? `None` where the window runs past the episode end without
/// containing an unsafe step (unknown).
pub fn unsafe_within(cumulant: &[f32], horizon: usize, terminated: bool) -> Vec<Option<bool>> {
    let n = cumulant.len();
    let mut out = vec![None; n];
    // next_unsafe[t] = smallest k >= t with cumulant[k] < 0.5
    let mut next_unsafe = usize::MAX;
    for t in (0..n).rev() {
        if cumulant[t] < 0.5 {
            next_unsafe = t;
        }
        let within = next_unsafe != usize::MAX && next_unsafe < t + horizon;
        out[t] = if within {
            Some(true)
        } else if terminated || t + horizon <= n {
            Some(false)
        } else {
            None
        };
    }
    out
}

/// Lead time (in steps) of the alarm `prediction < beta` before the first unsafe step of an
/// episode at or after step `from`: how long the alarm has been on without interruption when
/// the cumulant first turns 0. `None` if the episode never becomes unsafe from `from` on or is
/// unsafe at `from`; `Some(0)` if the alarm was off.
pub fn alarm_lead_steps(
    prediction: &[f32],
    cumulant: &[f32],
    beta: f32,
    from: usize,
) -> Option<usize> {
    let first = from + cumulant.get(from..)?.iter().position(|&c| c < 0.5)?;
    if first == from {
        return None;
    }
    // prediction[t] is made at s_t; cumulant[t] = c_{t+1}: the box is occupied at step first + 1,
    // so predictions from..=first can anticipate it.
    let mut lead = 0;
    for t in (from..=first.min(prediction.len().saturating_sub(1))).rev() {
        if prediction[t] < beta {
            lead += 1;
        } else {
            break;
        }
    }
    Some(lead)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rmse_and_correlation() {
        assert_eq!(rmse(&[1.0, 2.0], &[1.0, 4.0]), Some(2f64.sqrt()));
        assert!(rmse(&[], &[]).is_none());
        let r = pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.5]).unwrap();
        assert!(r > 0.99 && r <= 1.0);
        assert!((pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]).unwrap() + 1.0).abs() < 1e-12);
        assert!(pearson(&[1.0, 1.0], &[1.0, 2.0]).is_none());
    }

    #[test]
    fn auc_perfect_random_and_ties() {
        let pos = [false, false, true, true];
        assert_eq!(roc_auc(&[0.1, 0.2, 0.8, 0.9], &pos), Some(1.0));
        assert_eq!(roc_auc(&[0.9, 0.8, 0.2, 0.1], &pos), Some(0.0));
        assert_eq!(roc_auc(&[0.5, 0.5, 0.5, 0.5], &pos), Some(0.5));
        // one positive tied with one negative, above the other negative: (1 + 0.5) / 2
        assert_eq!(roc_auc(&[0.1, 0.5, 0.5], &[false, false, true]), Some(0.75));
        assert!(roc_auc(&[0.1, 0.2], &[true, true]).is_none());
    }

    #[test]
    fn unsafe_labels_look_ahead_and_leave_the_tail_unknown() {
        let c = [1.0, 1.0, 1.0, 0.0, 1.0, 1.0];
        let l = unsafe_within(&c, 2, false);
        assert_eq!(
            l,
            vec![
                Some(false),
                Some(false),
                Some(true),
                Some(true),
                Some(false),
                None
            ]
        );
        assert_eq!(unsafe_within(&c, 2, true)[5], Some(false));
    }

    #[test]
    fn lead_time_counts_the_uninterrupted_alarm() {
        let c = [1.0, 1.0, 1.0, 1.0, 0.0, 0.0];
        let p = [0.9, 0.2, 0.9, 0.3, 0.2, 0.1];
        // alarm at t = 3 and 4 (first unsafe transition index 4)
        assert_eq!(alarm_lead_steps(&p, &c, 0.5, 0), Some(2));
        assert_eq!(alarm_lead_steps(&[0.9; 6], &c, 0.5, 0), Some(0));
        assert_eq!(alarm_lead_steps(&p, &[1.0; 6], 0.5, 0), None);
        // Counted from step 3: the alarm before it does not count; unsafe at `from`: no event.
        assert_eq!(alarm_lead_steps(&[0.2; 6], &c, 0.5, 3), Some(2));
        assert_eq!(alarm_lead_steps(&p, &c, 0.5, 4), None);
        assert_eq!(alarm_lead_steps(&p, &c, 0.5, 9), None);
    }
}

//! The quality stage ([`QualityStage`]): runs `gvf_core`'s online prediction-quality monitor on
//! each tick's predictions and cumulants and fills `gvf_quality_t` on its period; the pipeline
//! reads the flag for `safety_state_t` and the fallback controller.

use gvf_core::control::ParamError;
use gvf_core::cumulant::NUM_HORIZONS;
use gvf_core::model_card::ModelCard;
use gvf_core::quality::{
    closed_loop_key, horizon_ticks, ModelSlot, QualityInput, QualityMonitor, QualityOutput,
    WindowReference, NUM_MODELS, NUM_WINDOWS, STATISTICS,
};
use gvf_core::GAMMAS;
use msg_types::GvfQuality;

use crate::config::Config;
use crate::stages::Models;

/// The card's held-out RMSE of `gamma`: `eval.all.gamma_G.rmse` (what `gvf-tools
/// eval-predictions` writes), else NaN.
pub fn card_rmse(card: &ModelCard, gamma: f32) -> f64 {
    card.metrics
        .get(&format!("eval.all.gamma_{gamma}.rmse"))
        .copied()
        .unwrap_or(f64::NAN)
}

/// The card's closed-loop reference for a window of `window_s` per horizon
/// (`quality.closed_loop.gamma_G.window_Ws.STAT`, written by `gvf-tools quality --calibrate`):
/// all `NONE` when the card has none for that window; an error (the key and what is wrong with
/// it) when it has some but not all of them, or one is not finite and > 0.
pub fn closed_loop_reference(
    card: &ModelCard,
    window_s: f32,
) -> Result<[WindowReference; NUM_HORIZONS], String> {
    let keys = GAMMAS.map(|g| STATISTICS.map(|stat| closed_loop_key(g, window_s, stat)));
    if !keys.iter().flatten().any(|k| card.metrics.contains_key(k)) {
        return Ok([WindowReference::NONE; NUM_HORIZONS]);
    }
    let mut out = [WindowReference::NONE; NUM_HORIZONS];
    for (h, keys) in keys.iter().enumerate() {
        let mut values = [f64::NAN; 3];
        for (v, key) in values.iter_mut().zip(keys) {
            *v = match card.metrics.get(key) {
                Some(&x) if x.is_finite() && x > 0.0 => x,
                Some(x) => return Err(format!("metrics.{key} = {x} must be finite and > 0")),
                None => {
                    return Err(format!(
                        "metrics.{key} is missing (the card has other closed-loop figures for the {window_s} s window)"
                    ))
                }
            };
        }
        out[h] = WindowReference::from_values(values);
    }
    Ok(out)
}

const CUMULANT_CODES: [i8; NUM_MODELS] = [
    GvfQuality::CUMULANT_FRONT,
    GvfQuality::CUMULANT_REAR,
    GvfQuality::CUMULANT_SPEED,
];

/// The monitor, its message and when to publish it.
#[derive(Debug)]
pub struct QualityStage {
    monitor: QualityMonitor,
    slots: [ModelSlot; NUM_MODELS],
    window_s: [f32; NUM_WINDOWS],
    period_ticks: i64,
    next_publish_tick: Option<i64>,
    fallback_enabled: bool,
    msg: GvfQuality,
}

impl QualityStage {
    /// A stage for `config` and the loaded `models` (their cards give the held-out RMSE, the
    /// closed-loop reference and the target policy's σ and action range); an invalid
    /// closed-loop reference is refused naming the card's config key, its path and the metric.
    pub fn new(config: &Config, models: &Models) -> Result<Self, ParamError> {
        let q = &config.quality;
        let params = q.params(config.period_s(), &models.front.card().target_policy);
        let window_s = params
            .window_ticks
            .map(|t| (t as f64 * config.period_s()) as f32);
        let slot =
            |card: Option<&ModelCard>, field: &'static str| -> Result<ModelSlot, ParamError> {
                let Some(c) = card else {
                    return Ok(ModelSlot::default());
                };
                let mut slot = ModelSlot {
                    present: true,
                    card_rmse: GAMMAS.map(|g| card_rmse(c, g)),
                    ..ModelSlot::default()
                };
                let path = match field {
                    "models.front_card" => &config.models.front_card,
                    "models.rear_card" => &config.models.rear_card,
                    _ => &config.models.speed_card,
                };
                for (w, &len) in window_s.iter().enumerate() {
                    let r = closed_loop_reference(c, len).map_err(|reason| ParamError {
                        field,
                        reason: format!("{}: {reason}", path.display()),
                    })?;
                    for (h, r) in r.into_iter().enumerate() {
                        slot.closed_loop[h][w] = r;
                    }
                }
                Ok(slot)
            };
        let slots = [
            slot(Some(models.front.card()), "models.front_card")?,
            slot(Some(models.rear.card()), "models.rear_card")?,
            slot(models.speed.as_ref().map(|m| m.card()), "models.speed_card")?,
        ];
        let monitor = QualityMonitor::new(params, slots)?;
        let rows = slots.iter().filter(|s| s.present).count() * NUM_HORIZONS * NUM_WINDOWS;
        let mut msg = GvfQuality {
            num_rows: rows as i32,
            fallback_enabled: q.fallback as i8,
            ..Default::default()
        };
        let mut r = 0;
        let (mut cumulant, mut gamma, mut ticks, mut win) = (
            Vec::with_capacity(rows),
            Vec::with_capacity(rows),
            Vec::with_capacity(rows),
            Vec::with_capacity(rows),
        );
        for (m, s) in slots.iter().enumerate() {
            if !s.present {
                continue;
            }
            for &g in &GAMMAS {
                for &w in &window_s {
                    cumulant.push(CUMULANT_CODES[m]);
                    gamma.push(g);
                    ticks.push(horizon_ticks(g) as i32);
                    win.push(w);
                    r += 1;
                }
            }
        }
        debug_assert_eq!(r, rows);
        msg.cumulant = cumulant;
        msg.gamma = gamma;
        msg.return_ticks = ticks;
        msg.window_s = win;
        msg.matured_ticks = vec![0; rows];
        msg.counted_ticks = vec![0; rows];
        msg.counted_fraction = vec![f32::NAN; rows];
        msg.rmse = vec![f32::NAN; rows];
        msg.bias = vec![f32::NAN; rows];
        msg.mean_abs_td_error = vec![f32::NAN; rows];
        msg.card_rmse = vec![f32::NAN; rows];
        msg.threshold_rmse = vec![f32::NAN; rows];
        msg.threshold_abs_bias = vec![f32::NAN; rows];
        msg.threshold_mean_abs_td_error = vec![f32::NAN; rows];
        msg.over_threshold = vec![0; rows];
        Ok(Self {
            monitor,
            slots,
            window_s,
            period_ticks: q.publish_period_ticks(config.period_s()) as i64,
            next_publish_tick: None,
            fallback_enabled: q.fallback,
            msg,
        })
    }

    /// Lengths of the windows, s.
    pub fn window_s(&self) -> [f32; NUM_WINDOWS] {
        self.window_s
    }

    /// One tick of the monitor (`now_us` is the tick time, which the monitor does not need:
    /// it counts ticks).
    pub fn process(&mut self, _now_us: i64, input: &QualityInput, out: &mut QualityOutput) {
        self.monitor.process(input, out);
    }

    /// Whether tick `tick` publishes `gvf_quality_t`: the first tick, then the first tick at or
    /// after each multiple of the period (a skipped slot moves it to the next tick).
    pub fn due(&mut self, tick: i64) -> bool {
        let due = self.next_publish_tick.is_none_or(|n| tick >= n);
        if due {
            self.next_publish_tick =
                Some((tick.div_euclid(self.period_ticks) + 1) * self.period_ticks);
        }
        due
    }

    /// Fill the message from the last tick's `out` (no allocation: the rows were sized at
    /// construction).
    pub fn fill(&mut self, utime_us: i64, tick: i64, out: &QualityOutput) -> &GvfQuality {
        let m = &mut self.msg;
        m.utime = utime_us;
        m.tick = tick;
        m.unreliable = out.unreliable as i8;
        let mut r = 0;
        for (mi, s) in self.slots.iter().enumerate() {
            if !s.present {
                continue;
            }
            for h in 0..NUM_HORIZONS {
                for w in 0..NUM_WINDOWS {
                    let f = &out.figures[mi][h][w];
                    m.matured_ticks[r] = f.matured.min(i32::MAX as u32) as i32;
                    m.counted_ticks[r] = f.counted.min(i32::MAX as u32) as i32;
                    m.counted_fraction[r] = f.counted_fraction();
                    m.rmse[r] = f.rmse;
                    m.bias[r] = f.bias;
                    m.mean_abs_td_error[r] = f.mean_abs_td_error;
                    m.card_rmse[r] = s.card_rmse[h] as f32;
                    let [t_rmse, t_bias, t_td] = out.thresholds[mi][h][w];
                    m.threshold_rmse[r] = t_rmse;
                    m.threshold_abs_bias[r] = t_bias;
                    m.threshold_mean_abs_td_error[r] = t_td;
                    m.over_threshold[r] = out.over[mi][h][w] as i8;
                    r += 1;
                }
            }
        }
        m
    }

    /// The last message filled.
    pub fn message(&self) -> &GvfQuality {
        &self.msg
    }

    /// Whether the controller falls back while the flag is set.
    pub fn fallback_enabled(&self) -> bool {
        self.fallback_enabled
    }
}

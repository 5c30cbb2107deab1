//! The online prediction-quality monitor: each GVF prediction is checked against the return the
//! vehicle goes on to observe (an n-step return bootstrapped with the then-current prediction),
//! over sliding windows of ticks, counting only ticks where the target policy was followed
//! closely. Pure and preallocated: the daemon's quality stage drives it once per tick.
//!
//! Conventions are the trainer's (`gvf_train::returns`): the prediction `v_t` of tick `t`
//! estimates `G_t = (1 − γ) c_{t+1} + γ G_{t+1}`, with `c_{t+1}` the cumulant observed at the
//! next tick. Its n-step return, known at tick `t + n`, is
//! `G_t^(n) = Σ_{k=0}^{n−1} (1 − γ) γ^k c_{t+1+k} + γ^n v_{t+n}`; it equals `G_t` in expectation
//! for a correct `v` under the target policy, and `n` is the smallest with `γ^n < 0.01`
//! ([`horizon_ticks`]), so the bootstrapped tail weighs less than 1 %. The TD error of tick `t`
//! is `δ_t = (1 − γ) c_{t+1} + γ v_{t+1} − v_t`.

use crate::control::ParamError;
use crate::cumulant::NUM_HORIZONS;

/// Number of model slots: front, rear, speed (the order of [`crate::Cumulant::ALL`]).
pub const NUM_MODELS: usize = 3;
/// Number of sliding windows: short, long.
pub const NUM_WINDOWS: usize = 2;
/// Largest weight the bootstrapped tail of an n-step return may have.
pub const TAIL_WEIGHT: f64 = 0.01;

/// Fixed-point scale of the windows' running sums: exact integer sums, so a window's figures
/// never drift however long the daemon runs, and they depend only on the samples in it.
const SCALE: f64 = (1u64 << 32) as f64;

/// Ticks `n` of the n-step return for `gamma`: the smallest `n ≥ 1` with `gamma^n < 0.01`.
pub fn horizon_ticks(gamma: f32) -> usize {
    let g = f64::from(gamma);
    if !(g > 0.0 && g < 1.0) {
        return 1;
    }
    let mut n = (TAIL_WEIGHT.ln() / g.ln()).floor().max(1.0) as usize;
    while g.powi(n as i32) >= TAIL_WEIGHT {
        n += 1;
    }
    n
}

/// Parameters of [`QualityMonitor`].
#[derive(Debug, Clone, PartialEq)]
pub struct QualityParams {
    /// The discounts of the models' outputs, one per horizon.
    pub gammas: [f32; NUM_HORIZONS],
    /// Length of each sliding window in ticks (short, long); the long one is the larger.
    pub window_ticks: [usize; NUM_WINDOWS],
    /// Largest change of the applied target speed between two ticks that still counts as
    /// following the target policy, m/s (its spread: a multiple of its σ). Over the `n` ticks of
    /// a return the actions must also stay within `spread_mps · √n` of each other (the spread
    /// of the policy's random walk over `n` steps): a controller that brakes or accelerates
    /// steadily moves little per tick but far from what the policy would do.
    pub spread_mps: f32,
    /// The target policy's action range (min, max), m/s: its random walk is clamped there.
    pub action_range_mps: [f32; 2],
    /// A return counts only if its actions stay `bound_margin_mps · √n` inside the action
    /// range: near a bound the clamped walk drifts away from it in expectation, which a
    /// controller holding the bound (standing still, or at the top speed) does not do.
    pub bound_margin_mps: f32,
    /// Per model (front, rear, speed): without a closed-loop reference, the prediction counts
    /// as unreliable when a window's RMSE exceeds this times the card's held-out RMSE.
    pub factor: [f64; NUM_MODELS],
    /// With a closed-loop reference ([`ModelSlot::closed_loop`]): the prediction counts as
    /// unreliable when a window's RMSE, |bias| or mean |TD error| exceeds this times the
    /// reference's.
    pub closed_loop_factor: f64,
    /// Cleared only while every window's RMSE stays below `clear_fraction` of its threshold
    /// (in (0, 1]: the hysteresis).
    pub clear_fraction: f64,
    /// The reference RMSE is the card's held-out RMSE, but at least this.
    pub rmse_floor: f64,
    /// A window takes part in the decision only with at least this many counted samples.
    pub min_counted_ticks: usize,
    /// Consecutive ticks the clear condition must hold before the flag clears.
    pub clear_hold_ticks: usize,
}

impl QualityParams {
    /// Checks the windows, the spread and the factors.
    pub fn validate(&self) -> Result<(), ParamError> {
        let [short, long] = self.window_ticks;
        if short == 0 || long < short {
            return Err(ParamError::new(
                "short_window_s",
                format!("windows of {short} and {long} ticks: need 1 <= short <= long"),
            ));
        }
        if !(self.spread_mps.is_finite() && self.spread_mps >= 0.0) {
            return Err(ParamError::new(
                "spread_sigmas",
                format!("spread {} m/s must be finite and >= 0", self.spread_mps),
            ));
        }
        if !(self.bound_margin_mps.is_finite() && self.bound_margin_mps >= 0.0) {
            return Err(ParamError::new(
                "bound_sigmas",
                format!(
                    "margin {} m/s must be finite and >= 0",
                    self.bound_margin_mps
                ),
            ));
        }
        let [lo, hi] = self.action_range_mps;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(ParamError::new(
                "action_range_mps",
                format!("[{lo}, {hi}] must be a finite range with min <= max"),
            ));
        }
        for (field, f) in ["factor_front", "factor_rear", "factor_speed"]
            .into_iter()
            .zip(self.factor)
        {
            if !(f.is_finite() && f > 0.0) {
                return Err(ParamError::new(
                    field,
                    format!("{f} must be finite and > 0"),
                ));
            }
        }
        if !(self.closed_loop_factor.is_finite() && self.closed_loop_factor > 0.0) {
            return Err(ParamError::new(
                "closed_loop_factor",
                format!("{} must be finite and > 0", self.closed_loop_factor),
            ));
        }
        if !(self.clear_fraction > 0.0 && self.clear_fraction <= 1.0) {
            return Err(ParamError::new(
                "clear_fraction",
                format!("{} must be in (0, 1]", self.clear_fraction),
            ));
        }
        if !(self.rmse_floor.is_finite() && self.rmse_floor >= 0.0) {
            return Err(ParamError::new(
                "rmse_floor",
                format!("{} must be finite and >= 0", self.rmse_floor),
            ));
        }
        if self.min_counted_ticks == 0 || self.min_counted_ticks > short {
            return Err(ParamError::new(
                "min_counted_ticks",
                format!(
                    "{} must be in 1..={short} (the short window's length in ticks)",
                    self.min_counted_ticks
                ),
            ));
        }
        if self.gammas.iter().any(|g| !(*g > 0.0 && *g < 1.0))
            || self.gammas.windows(2).any(|w| w[0] > w[1])
        {
            return Err(ParamError::new(
                "gammas",
                format!("{:?} must be in (0, 1) and ascending", self.gammas),
            ));
        }
        Ok(())
    }
}

/// The statistics of one model, horizon and window: what a window reports and what a
/// closed-loop reference gives for it.
pub const STATISTICS: [&str; 3] = ["rmse", "abs_bias", "mean_abs_td_error"];

/// A model's window figures on nominal traffic under the daemon's own controller (the largest
/// over the calibration episodes' windows, `gvf-tools quality --calibrate`); `NaN`: none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowReference {
    /// Largest window RMSE.
    pub rmse: f64,
    /// Largest window |bias|.
    pub abs_bias: f64,
    /// Largest window mean |TD error|.
    pub mean_abs_td_error: f64,
}

impl WindowReference {
    /// No reference.
    pub const NONE: Self = Self {
        rmse: f64::NAN,
        abs_bias: f64::NAN,
        mean_abs_td_error: f64::NAN,
    };

    /// The figures in the order of [`STATISTICS`].
    pub fn values(&self) -> [f64; 3] {
        [self.rmse, self.abs_bias, self.mean_abs_td_error]
    }

    /// From values in the order of [`STATISTICS`].
    pub fn from_values([rmse, abs_bias, mean_abs_td_error]: [f64; 3]) -> Self {
        Self {
            rmse,
            abs_bias,
            mean_abs_td_error,
        }
    }

    /// Whether it is a reference (every figure finite and > 0).
    pub fn is_set(&self) -> bool {
        self.values().iter().all(|v| v.is_finite() && *v > 0.0)
    }
}

/// Name of a closed-loop reference figure in a model card's metrics:
/// `quality.closed_loop.gamma_G.window_Ws.STAT`, `STAT` one of [`STATISTICS`].
pub fn closed_loop_key(gamma: f32, window_s: f32, statistic: &str) -> String {
    format!("quality.closed_loop.gamma_{gamma}.window_{window_s}s.{statistic}")
}

/// What the monitor knows of one model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelSlot {
    /// Whether the model runs (the speed model is optional).
    pub present: bool,
    /// The card's held-out RMSE per horizon (`NaN` when the card has none: that horizon is
    /// published but takes no part in the decision unless it has a closed-loop reference).
    pub card_rmse: [f64; NUM_HORIZONS],
    /// The closed-loop reference per horizon and window (short, long): where set, the window
    /// is judged against it and `closed_loop_factor` instead of the card's RMSE.
    pub closed_loop: [[WindowReference; NUM_WINDOWS]; NUM_HORIZONS],
}

impl Default for ModelSlot {
    fn default() -> Self {
        Self {
            present: false,
            card_rmse: [f64::NAN; NUM_HORIZONS],
            closed_loop: [[WindowReference::NONE; NUM_WINDOWS]; NUM_HORIZONS],
        }
    }
}

/// One tick's input.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QualityInput {
    /// The tick's inputs are trustworthy (fresh ego state and sensors, no model fault, not
    /// fail-safe). A tick that is not breaks every return it is part of.
    pub valid: bool,
    /// The applied target speed the tick's features used, m/s (`NaN` if unknown).
    pub action_mps: f32,
    /// This tick's predictions per model and horizon (`NaN` for an absent model).
    pub predictions: [[f32; NUM_HORIZONS]; NUM_MODELS],
    /// The cumulant observed at this tick per model: `c_{t}`, the `c_{t+1}` of the previous
    /// tick's prediction.
    pub cumulants: [f32; NUM_MODELS],
}

/// Figures of one model, horizon and window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WindowFigures {
    /// Predictions whose n-step return became known in the window.
    pub matured: u32,
    /// Of those, the ones that count (target policy followed, valid inputs throughout).
    pub counted: u32,
    /// RMSE of the counted predictions against their returns (`NaN` if none).
    pub rmse: f32,
    /// Mean of prediction minus return over the counted ones (`NaN` if none).
    pub bias: f32,
    /// Mean absolute TD error over the counted TD samples (`NaN` if none).
    pub mean_abs_td_error: f32,
    /// Counted TD samples.
    pub td_counted: u32,
}

impl WindowFigures {
    /// `counted / matured` (`NaN` when nothing matured).
    pub fn counted_fraction(&self) -> f32 {
        if self.matured == 0 {
            f32::NAN
        } else {
            self.counted as f32 / self.matured as f32
        }
    }
}

/// The monitor's output after a tick.
#[derive(Debug, Clone, PartialEq)]
pub struct QualityOutput {
    /// `[model][horizon][window]`; all zero / `NaN` for an absent model.
    pub figures: [[[WindowFigures; NUM_WINDOWS]; NUM_HORIZONS]; NUM_MODELS],
    /// `[model][horizon][window]`: the RMSE, |bias| and mean |TD error| (the order of
    /// [`STATISTICS`]) above which the window sets the flag (`NaN` where a statistic takes no
    /// part: without a closed-loop reference only the RMSE does, and only with a card RMSE).
    pub thresholds: [[[[f32; 3]; NUM_WINDOWS]; NUM_HORIZONS]; NUM_MODELS],
    /// Per model, horizon and window: above the threshold with enough counted samples.
    pub over: [[[bool; NUM_WINDOWS]; NUM_HORIZONS]; NUM_MODELS],
    /// The predictions are unreliable (set, with hysteresis).
    pub unreliable: bool,
}

impl Default for QualityOutput {
    fn default() -> Self {
        Self {
            figures: [[[WindowFigures::default(); NUM_WINDOWS]; NUM_HORIZONS]; NUM_MODELS],
            thresholds: [[[[f32::NAN; 3]; NUM_WINDOWS]; NUM_HORIZONS]; NUM_MODELS],
            over: [[[false; NUM_WINDOWS]; NUM_HORIZONS]; NUM_MODELS],
            unreliable: false,
        }
    }
}

/// One matured tick of a model and horizon, in fixed point.
#[derive(Debug, Clone, Copy, Default)]
struct Sample {
    err_q: i64,
    sq_q: i64,
    td_q: i64,
    matured: bool,
    counted: bool,
    td_counted: bool,
}

/// Running sums of a window.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    err_q: i64,
    sq_q: i64,
    td_q: i64,
    matured: u32,
    counted: u32,
    td_counted: u32,
}

impl Sums {
    fn add(&mut self, s: &Sample, sign: i64) {
        let d = sign as i32;
        if s.matured {
            self.matured = self.matured.wrapping_add_signed(d);
        }
        if s.counted {
            self.err_q += sign * s.err_q;
            self.sq_q += sign * s.sq_q;
            self.counted = self.counted.wrapping_add_signed(d);
        }
        if s.td_counted {
            self.td_q += sign * s.td_q;
            self.td_counted = self.td_counted.wrapping_add_signed(d);
        }
    }

    fn figures(&self) -> WindowFigures {
        let mean = |sum: i64, n: u32| {
            if n == 0 {
                f32::NAN
            } else {
                (sum as f64 / SCALE / f64::from(n)) as f32
            }
        };
        WindowFigures {
            matured: self.matured,
            counted: self.counted,
            rmse: mean(self.sq_q, self.counted).sqrt(),
            bias: mean(self.err_q, self.counted),
            mean_abs_td_error: mean(self.td_q, self.td_counted),
            td_counted: self.td_counted,
        }
    }
}

/// State of one model and horizon.
#[derive(Debug, Clone)]
struct Horizon {
    gamma: f64,
    n: usize,
    /// `(1 − γ) γ^k`, k = 0..n.
    weights: Vec<f64>,
    /// `γ^n`.
    gamma_n: f64,
    /// Predictions of the last `n + 1` ticks, by tick modulo `n + 1`.
    predictions: Vec<f64>,
    /// Samples of the last long-window ticks, by tick modulo its length.
    samples: Vec<Sample>,
    sums: [Sums; NUM_WINDOWS],
}

/// State of one model.
#[derive(Debug, Clone)]
struct Model {
    slot: ModelSlot,
    /// Cumulants of the last `n_max` ticks, by tick modulo `n_max`.
    cumulants: Vec<f64>,
    horizons: Vec<Horizon>,
    /// Last tick whose inputs or prediction were not valid for this model.
    last_invalid: Option<u64>,
}

/// The online prediction-quality monitor (see the module documentation).
#[derive(Debug, Clone)]
pub struct QualityMonitor {
    params: QualityParams,
    models: Vec<Model>,
    /// Ticks processed (the next tick's index).
    tick: u64,
    prev_action_mps: Option<f32>,
    /// Last tick whose action left the target policy's spread.
    last_off_policy: Option<u64>,
    /// Actions of the last `n_max + 1` ticks, by tick modulo that (`NaN`: unknown).
    actions: Vec<f32>,
    /// Per horizon: the largest range of actions over a return's `n + 1` ticks that counts.
    envelope_mps: [f32; NUM_HORIZONS],
    /// Per horizon: the range the actions of a counted return must stay in.
    bounds_mps: [[f32; 2]; NUM_HORIZONS],
    /// Per horizon, this tick: the actions over the maturing return stayed in the envelope.
    in_envelope: [bool; NUM_HORIZONS],
    unreliable: bool,
    clear_run: usize,
}

/// `Σ a[i] w[i]` with four accumulators in a fixed order (deterministic, and not a chain of
/// dependent additions).
fn dot(a: &[f64], w: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ac, ar) = a.split_at(a.len() - a.len() % 4);
    let (wc, wr) = w.split_at(ac.len());
    for (x, y) in ac.chunks_exact(4).zip(wc.chunks_exact(4)) {
        for j in 0..4 {
            acc[j] += x[j] * y[j];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ar.iter().zip(wr) {
        tail += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

fn quantise(v: f64) -> i64 {
    (v * SCALE).round() as i64
}

impl QualityMonitor {
    /// A monitor for validated `params` and the three model slots (front, rear, speed).
    pub fn new(params: QualityParams, slots: [ModelSlot; NUM_MODELS]) -> Result<Self, ParamError> {
        params.validate()?;
        let n_max = params
            .gammas
            .iter()
            .map(|&g| horizon_ticks(g))
            .max()
            .unwrap_or(1);
        let long = params.window_ticks[NUM_WINDOWS - 1];
        let models = slots
            .iter()
            .map(|&slot| {
                let size = |len: usize| if slot.present { len } else { 0 };
                Model {
                    slot,
                    cumulants: vec![0.0; size(n_max)],
                    horizons: params
                        .gammas
                        .iter()
                        .map(|&g| {
                            let gamma = f64::from(g);
                            let n = horizon_ticks(g);
                            Horizon {
                                gamma,
                                n,
                                weights: (0..size(n))
                                    .map(|k| (1.0 - gamma) * gamma.powi(k as i32))
                                    .collect(),
                                gamma_n: gamma.powi(n as i32),
                                predictions: vec![0.0; size(n + 1)],
                                samples: vec![Sample::default(); size(long)],
                                sums: [Sums::default(); NUM_WINDOWS],
                            }
                        })
                        .collect(),
                    last_invalid: None,
                }
            })
            .collect();
        let envelope_mps = params
            .gammas
            .map(|g| params.spread_mps * (horizon_ticks(g) as f32).sqrt());
        let [lo, hi] = params.action_range_mps;
        let bounds_mps = params.gammas.map(|g| {
            let m = params.bound_margin_mps * (horizon_ticks(g) as f32).sqrt();
            [lo + m, hi - m]
        });
        Ok(Self {
            params,
            models,
            tick: 0,
            prev_action_mps: None,
            last_off_policy: None,
            actions: vec![f32::NAN; n_max + 1],
            envelope_mps,
            bounds_mps,
            in_envelope: [false; NUM_HORIZONS],
            unreliable: false,
            clear_run: 0,
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &QualityParams {
        &self.params
    }

    /// The reference RMSE of a model's horizon: the card's, at least the floor; `None` when
    /// the card has none.
    fn reference_rmse(&self, m: usize, h: usize) -> Option<f64> {
        let card = self.models[m].slot.card_rmse[h];
        card.is_finite().then(|| card.max(self.params.rmse_floor))
    }

    /// One tick: take its predictions and cumulants, mature the returns that are now known,
    /// update the windows and the flag, and fill `out`.
    pub fn process(&mut self, input: &QualityInput, out: &mut QualityOutput) {
        let k = self.tick;
        let action = input.action_mps;
        let on_policy = match self.prev_action_mps {
            Some(prev) if input.valid && action.is_finite() => {
                (action - prev).abs() <= self.params.spread_mps
            }
            _ => false,
        };
        if !on_policy {
            self.last_off_policy = Some(k);
        }
        self.prev_action_mps = (input.valid && action.is_finite()).then_some(action);
        self.envelope(k, if input.valid { action } else { f32::NAN });
        let in_envelope = self.in_envelope;
        let long = self.params.window_ticks[NUM_WINDOWS - 1];
        let windows = self.params.window_ticks;
        let last_off = self.last_off_policy;
        for (m, model) in self.models.iter_mut().enumerate() {
            if !model.slot.present {
                continue;
            }
            let pred = &input.predictions[m];
            let c = input.cumulants[m];
            let valid = input.valid && c.is_finite() && pred.iter().all(|p| p.is_finite());
            if !valid {
                model.last_invalid = Some(k);
            }
            let n_max = model.cumulants.len();
            model.cumulants[(k % n_max as u64) as usize] =
                if c.is_finite() { c.into() } else { 0.0 };
            // Counted when no tick in [t, k] was invalid and no action in (t, k] left π.
            let counts_from = |t: u64| {
                model.last_invalid.is_none_or(|i| i < t) && last_off.is_none_or(|o| o <= t)
            };
            for (h, hz) in model.horizons.iter_mut().enumerate() {
                let np1 = hz.predictions.len() as u64;
                let v = if pred[h].is_finite() {
                    f64::from(pred[h])
                } else {
                    0.0
                };
                hz.predictions[(k % np1) as usize] = v;
                let mut s = Sample::default();
                if k >= 1 {
                    let v_prev = hz.predictions[((k - 1) % np1) as usize];
                    let td = (1.0 - hz.gamma) * model.cumulants[(k % n_max as u64) as usize]
                        + hz.gamma * v
                        - v_prev;
                    s.td_counted = counts_from(k - 1);
                    s.td_q = quantise(td.abs());
                }
                let n = hz.n as u64;
                if k >= n {
                    let t = k - n;
                    // c_{t+1} .. c_{t+n} = c_{k-n+1} .. c_k: contiguous modulo n_max.
                    let start = ((t + 1) % n_max as u64) as usize;
                    let first = (n_max - start).min(hz.n);
                    let cs = &model.cumulants;
                    let sum = dot(&cs[start..start + first], &hz.weights[..first])
                        + dot(&cs[..hz.n - first], &hz.weights[first..]);
                    let ret = sum + hz.gamma_n * v;
                    let err = hz.predictions[(t % np1) as usize] - ret;
                    s.matured = true;
                    s.counted = counts_from(t) && in_envelope[h];
                    s.err_q = quantise(err);
                    s.sq_q = quantise(err * err);
                }
                let slot = (k % long as u64) as usize;
                for (w, &len) in windows.iter().enumerate() {
                    if k >= len as u64 {
                        let old = hz.samples[((k - len as u64) % long as u64) as usize];
                        hz.sums[w].add(&old, -1);
                    }
                    hz.sums[w].add(&s, 1);
                }
                hz.samples[slot] = s;
            }
        }
        self.tick += 1;
        self.decide(out);
    }

    /// Record tick `k`'s action and, for each horizon, whether the actions over the return
    /// maturing now (ticks `k − n ..= k`) stayed within its envelope: one backward pass over
    /// the longest horizon serves all of them.
    fn envelope(&mut self, k: u64, action: f32) {
        let len = self.actions.len() as u64;
        self.actions[(k % len) as usize] = action;
        let ns = self.params.gammas.map(horizon_ticks);
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        let mut h_next = 0;
        // Horizons in increasing n (the gammas are increasing).
        let deepest = ns.iter().copied().filter(|&n| n as u64 <= k).max();
        self.in_envelope = [false; NUM_HORIZONS];
        let Some(deepest) = deepest else {
            return;
        };
        let mut known = true;
        for j in 0..=deepest as u64 {
            let a = self.actions[((k - j) % len) as usize];
            known &= a.is_finite();
            lo = lo.min(a);
            hi = hi.max(a);
            while h_next < NUM_HORIZONS && ns[h_next] as u64 == j {
                let [min, max] = self.bounds_mps[h_next];
                self.in_envelope[h_next] =
                    known && hi - lo <= self.envelope_mps[h_next] && lo >= min && hi <= max;
                h_next += 1;
            }
        }
    }

    /// The thresholds of a model's horizon and window (the order of [`STATISTICS`]; `None`
    /// where a statistic takes no part): factor × the closed-loop reference where there is
    /// one, else the RMSE's factor × the card's held-out RMSE (at least the floor).
    fn thresholds(&self, m: usize, h: usize, w: usize) -> [Option<f64>; 3] {
        let slot = &self.models[m].slot;
        if !slot.present {
            return [None; 3];
        }
        let reference = slot.closed_loop[h][w];
        if reference.is_set() {
            return reference
                .values()
                .map(|v| Some(v * self.params.closed_loop_factor));
        }
        [
            self.reference_rmse(m, h).map(|r| r * self.params.factor[m]),
            None,
            None,
        ]
    }

    fn decide(&mut self, out: &mut QualityOutput) {
        let mut any_over = false;
        let mut all_clear = true;
        for m in 0..NUM_MODELS {
            for h in 0..NUM_HORIZONS {
                for w in 0..NUM_WINDOWS {
                    let thresholds = self.thresholds(m, h, w);
                    out.thresholds[m][h][w] = thresholds.map(|t| t.map_or(f32::NAN, |t| t as f32));
                    let f = if self.models[m].slot.present {
                        self.models[m].horizons[h].sums[w].figures()
                    } else {
                        WindowFigures {
                            rmse: f32::NAN,
                            bias: f32::NAN,
                            mean_abs_td_error: f32::NAN,
                            ..Default::default()
                        }
                    };
                    out.figures[m][h][w] = f;
                    let enough = f.counted as usize >= self.params.min_counted_ticks;
                    let values = [f.rmse, f.bias.abs(), f.mean_abs_td_error].map(f64::from);
                    let mut over = false;
                    for (v, t) in values.into_iter().zip(thresholds) {
                        let Some(t) = t else { continue };
                        if enough {
                            over |= v > t;
                            if v >= t * self.params.clear_fraction {
                                all_clear = false;
                            }
                        }
                    }
                    out.over[m][h][w] = over;
                    any_over |= over;
                }
            }
        }
        if any_over {
            self.unreliable = true;
            self.clear_run = 0;
        } else if self.unreliable {
            // Clearing needs evidence: the long windows must have enough counted samples.
            let w = NUM_WINDOWS - 1;
            let evidence = (0..NUM_MODELS).any(|m| {
                (0..NUM_HORIZONS).any(|h| {
                    self.thresholds(m, h, w).iter().any(Option::is_some)
                        && self.models[m].horizons[h].sums[w].counted as usize
                            >= self.params.min_counted_ticks
                })
            });
            if all_clear && evidence {
                self.clear_run += 1;
                if self.clear_run >= self.params.clear_hold_ticks {
                    self.unreliable = false;
                    self.clear_run = 0;
                }
            } else {
                self.clear_run = 0;
            }
        }
        out.unreliable = self.unreliable;
    }
}

#[cfg(test)]
mod tests;

//! The experiments' [`Predictor`]: the shipped GVFs, batched, through ONNX Runtime or the
//! native forward pass ([`GvfPredictor`]).

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use gvf_baselines::predictor::{Head, PredictError, Predictor, HORIZONS};
use gvf_core::cumulant::speed_from_prediction_mps;
use gvf_core::features::FEATURE_CLIP;
use gvf_core::mlp::{layers_from_onnx, Mlp};
use gvf_core::model_card::{ModelCard, OUTPUT_NAME};
use gvf_core::{Cumulant, FeatureSchema, Features, FRONT_SCHEMA, REAR_SCHEMA, SPEED_SCHEMA};
use gvf_safetyd::model::{
    load_card, sha256_hex, InferenceEngine, NATIVE_PROBE_ROWS, NATIVE_TOLERANCE,
};
use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::TensorRef;

/// One GVF model accepting a batch of rows.
pub struct BatchedModel {
    session: Session,
    /// Runs the batches instead of the session (`InferenceEngine::Native`).
    native: Option<Mlp>,
    schema: FeatureSchema,
    card: ModelCard,
    input: Vec<f32>,
    output: Vec<f32>,
}

impl BatchedModel {
    /// Load and verify the card at `card_path` and its ONNX file. With `InferenceEngine::Native`
    /// the file's weights run in `gvf_core`'s forward pass, which must first agree with the
    /// session on a batch of probe rows within the daemon's tolerance.
    pub fn load(
        env: &Environment,
        card_path: &Path,
        cumulant: Cumulant,
        engine: InferenceEngine,
    ) -> Result<Self> {
        let schema = match cumulant {
            Cumulant::Front => FRONT_SCHEMA,
            Cumulant::Rear => REAR_SCHEMA,
            Cumulant::Speed => SPEED_SCHEMA,
        };
        let card = load_card(card_path, cumulant, &schema)?;
        let onnx = card_path
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(&card.onnx_file);
        let bytes = std::fs::read(&onnx).with_context(|| format!("reading {}", onnx.display()))?;
        let sha = sha256_hex(&bytes);
        if sha != card.onnx_sha256 {
            bail!(
                "{}: sha256 {sha} differs from the card's {}",
                onnx.display(),
                card.onnx_sha256
            );
        }
        let session = Session::builder(env)
            .and_then(|b| Ok(b.with_intra_threads(1)?))
            .and_then(|b| Ok(b.with_inter_threads(1)?))
            .and_then(|b| Ok(b.with_optimization_level(GraphOptimizationLevel::Level3)?))
            .and_then(|mut b| b.commit_from_memory(&bytes))
            .map_err(|e| anyhow!("{}: {e}", onnx.display()))?;
        let mut model = Self {
            session,
            native: None,
            schema,
            card,
            input: Vec::with_capacity(32 * schema.len()),
            output: Vec::with_capacity(32 * HORIZONS),
        };
        if engine == InferenceEngine::Native {
            let layers = layers_from_onnx(&bytes)
                .with_context(|| format!("{}: native engine", onnx.display()))?;
            let mut mlp =
                Mlp::new(layers).with_context(|| format!("{}: native engine", onnx.display()))?;
            model
                .check_native(&mut mlp)
                .map_err(|e| anyhow!("{}: native engine: {e}", onnx.display()))?;
            model.native = Some(mlp);
        }
        Ok(model)
    }

    /// `mlp` against the session on [`NATIVE_PROBE_ROWS`] rows of pseudo-random features in
    /// the clamp range, in one batch.
    fn check_native(&mut self, mlp: &mut Mlp) -> std::result::Result<(), String> {
        let f = self.schema.len();
        if mlp.inputs() != f || mlp.outputs() != HORIZONS {
            return Err(format!(
                "network is [{}] -> [{}], the model takes [{f}] -> [{HORIZONS}]",
                mlp.inputs(),
                mlp.outputs()
            ));
        }
        let mut state: u32 = 0x2545_f491;
        let rows: Vec<f32> = (0..NATIVE_PROBE_ROWS * f)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                ((state >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0) * FEATURE_CLIP
            })
            .collect();
        let mut want = Vec::new();
        run_session(&mut self.session, &rows, f, NATIVE_PROBE_ROWS, &mut want)?;
        let mut got = vec![0.0f32; want.len()];
        mlp.forward(&rows, NATIVE_PROBE_ROWS, &mut got);
        let diffs = || got.iter().zip(&want).map(|(a, b)| (a - b).abs());
        if diffs().any(|d| d.is_nan() || d > NATIVE_TOLERANCE) {
            return Err(format!(
                "differs from ONNX Runtime by {:.2e} (> {NATIVE_TOLERANCE:.0e}) or is not finite",
                diffs().fold(0.0f32, f32::max)
            ));
        }
        Ok(())
    }

    /// The verified card.
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// Run `base` with each action written into the action column, one call.
    fn run(&mut self, base: &[f32], actions: &[f64]) -> std::result::Result<&[f32], String> {
        let (f, n) = (self.schema.len(), actions.len());
        self.input.clear();
        self.input.resize(n * f, 0.0);
        self.schema.action_rows(base, actions, &mut self.input);
        if let Some(mlp) = self.native.as_mut() {
            self.output.clear();
            self.output.resize(n * HORIZONS, 0.0);
            mlp.forward(&self.input, n, &mut self.output);
            return Ok(&self.output);
        }
        run_session(&mut self.session, &self.input, f, n, &mut self.output)?;
        Ok(&self.output)
    }
}

/// `n` rows of `input` (`[n, f]`) through `session`, into `output`.
fn run_session(
    session: &mut Session,
    input: &[f32],
    f: usize,
    n: usize,
    output: &mut Vec<f32>,
) -> std::result::Result<(), String> {
    let input = TensorRef::from_array_view(([n, f], input)).map_err(|e| e.to_string())?;
    let outputs = session
        .run(ort::inputs![input])
        .map_err(|e| e.to_string())?;
    let (shape, data) = outputs[OUTPUT_NAME]
        .try_extract_tensor::<f32>()
        .map_err(|e| e.to_string())?;
    if data.len() != n * HORIZONS {
        return Err(format!(
            "output shape {shape:?}, expected [{n}, {HORIZONS}]"
        ));
    }
    output.clear();
    output.extend_from_slice(data);
    Ok(())
}

/// The three GVFs plus the current tick's feature rows.
///
/// The current tick's feature rows come from `gvf_core`'s `FeatureBuilder`; each candidate action
/// overwrites only the schema's action column, and all candidates of one head go through one
/// `[N, F]` inference call, through each model's ONNX Runtime session or, with the native
/// engine, `gvf_core`'s forward pass on the same file's weights (no heap allocation per call).
///
/// Card checks (schema, sha256) and the ONNX Runtime library locator are the daemon's
/// (`gvf_safetyd::model::load_card`, `sha256_hex`, `ort_lib::init_onnxruntime`); the session here
/// is built like the daemon's (one intra-op thread) but accepts a batch, which the daemon's batch-1
/// `GvfModel::predict` does not.
pub struct GvfPredictor {
    front: BatchedModel,
    rear: BatchedModel,
    speed: BatchedModel,
    features: Features,
    /// Inference calls made since construction.
    pub calls: u64,
}

impl GvfPredictor {
    /// Load `front_safety.card.json`, `rear_safety.card.json`, `speed.card.json` from `dir`, to
    /// run on `engine`.
    pub fn load(env: &Environment, dir: &Path, engine: InferenceEngine) -> Result<Self> {
        let load = |c: Cumulant| BatchedModel::load(env, &dir.join(c.card_file_name()), c, engine);
        Ok(Self {
            front: load(Cumulant::Front)?,
            rear: load(Cumulant::Rear)?,
            speed: load(Cumulant::Speed)?,
            features: Features::default(),
            calls: 0,
        })
    }

    /// Set this tick's state (feature rows; action columns are overwritten per query).
    pub fn set_state(&mut self, f: &Features) {
        self.features = *f;
    }

    /// Cards of (front, rear, speed).
    pub fn cards(&self) -> [&ModelCard; 3] {
        [self.front.card(), self.rear.card(), self.speed.card()]
    }
}

impl Predictor for GvfPredictor {
    fn predict(
        &mut self,
        head: Head,
        actions: &[f64],
        out: &mut [[f64; HORIZONS]],
    ) -> std::result::Result<(), PredictError> {
        let (model, base): (&mut BatchedModel, &[f32]) = match head {
            Head::Front => (&mut self.front, &self.features.front[..]),
            Head::Rear => (&mut self.rear, &self.features.rear[..]),
            Head::Speed => (&mut self.speed, &self.features.speed[..]),
        };
        self.calls += 1;
        let data = model.run(base, actions).map_err(PredictError::Backend)?;
        for (o, row) in out.iter_mut().zip(data.chunks_exact(HORIZONS)) {
            for h in 0..HORIZONS {
                let p = row[h];
                if !p.is_finite() {
                    return Err(PredictError::NonFinite(head));
                }
                o[h] = match head {
                    Head::Speed => f64::from(speed_from_prediction_mps(p)),
                    _ => f64::from(p),
                };
            }
        }
        Ok(())
    }
}

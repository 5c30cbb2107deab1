//! One GVF model ([`GvfModel`]): its verified card and ONNX Runtime session with bound,
//! preallocated input and output, and the engine that runs it each tick ([`InferenceEngine`]).

mod ort_lib;

pub use ort_lib::{find_onnxruntime_library, init_onnxruntime, OrtLibError, OrtLibrary, OrtSource};

use std::path::{Path, PathBuf};

use gvf_core::cumulant::NUM_HORIZONS;
use gvf_core::features::FEATURE_CLIP;
use gvf_core::mlp::{layers_from_onnx, Mlp};
use gvf_core::model_card::{ModelCard, INPUT_NAME, OUTPUT_NAME};
use gvf_core::{Cumulant, FeatureSchema};
use ort::environment::Environment;
use ort::memory::Allocator;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{IoBinding, NoSelectedOutputs, RunOptions, Session};
use ort::value::Tensor;
use ort::AsPointer;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Which code runs the GVF networks each tick (`[models] engine`).
///
/// Every model's ONNX Runtime session is loaded and test-run at start-up whichever engine
/// runs the ticks. The default is `native`: the daemon's target is no heap allocation per
/// tick, and ONNX Runtime allocates inside every run (25 per model, `docs/BENCHMARKS.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InferenceEngine {
    /// The model's ONNX Runtime session.
    Onnxruntime,
    /// `gvf_core::mlp` on the ONNX file's weights, checked against the ONNX Runtime session
    /// on probe inputs at load.
    #[default]
    Native,
}

/// Largest |native − ONNX Runtime| accepted on the probe inputs at load (outputs are in [0, 1];
/// the two sum the same products in different orders, a few 1e-7 apart).
pub const NATIVE_TOLERANCE: f32 = 1e-5;
/// Probe rows compared at load: zeros, the corners of the features' clamp range, then
/// pseudo-random normalised features within it.
pub const NATIVE_PROBE_ROWS: usize = 64;

/// A model that cannot be used (all of these stop the daemon with exit code 2 before any tick).
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The card file is missing or unreadable.
    #[error("model card {}: cannot read it", path.display())]
    CardRead {
        /// The card.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The card is not JSON for a model card.
    #[error("model card {}: not a model card", path.display())]
    CardJson {
        /// The card.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// The card is not valid JSON for a model card, or fails its own checks.
    #[error("model card {}: {reason}", path.display())]
    CardInvalid {
        /// The card.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The card is for another cumulant than the slot it is configured in.
    #[error("model card {}: cumulant is {found:?}, but it is configured as the {expected:?} model", path.display())]
    WrongCumulant {
        /// The card.
        path: PathBuf,
        /// Configured slot.
        expected: Cumulant,
        /// In the card.
        found: Cumulant,
    },
    /// The ONNX file is missing or unreadable.
    #[error("model {}: cannot read it", path.display())]
    OnnxRead {
        /// The ONNX file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The ONNX file's sha256 differs from the card's.
    #[error("model {}: sha256 {found} differs from the card's {expected}", path.display())]
    Sha256Mismatch {
        /// The ONNX file.
        path: PathBuf,
        /// From the card.
        expected: String,
        /// Of the file.
        found: String,
    },
    /// ONNX Runtime rejected the file, or its inputs/outputs are not the contract's.
    #[error("model {}: {reason}", path.display())]
    Onnx {
        /// The ONNX file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// A failed prediction at run time (counted; the supervisor goes fail-safe).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictError {
    /// ONNX Runtime failed.
    #[error("inference failed: {0}")]
    Run(String),
    /// An output was NaN or infinite.
    #[error("non-finite model output")]
    NonFinite,
}

/// A loaded, verified model.
///
/// The card is checked against this build's feature schema and the ONNX file's sha256; the session
/// runs on one intra-op thread, sequentially. One call predicts all horizons (`[1, F] → [1, H]`).
/// With the `native` engine the network runs on `gvf_core`'s forward pass on the weights of the
/// same verified file, checked at load against the session on probe inputs (refused beyond
/// [`NATIVE_TOLERANCE`]), and predicts without any heap allocation.
///
/// The input and output tensors are created once and bound to the session with an ORT `IoBinding`;
/// a prediction writes the features into the bound input, runs the binding through the C API's
/// `RunWithBinding` and reads the bound output in place. The `ort` crate's `run` would create an
/// input value, a name map and an output map on every call (heap allocations on the tick thread);
/// this path leaves only ONNX Runtime's own per-run allocations.
pub struct GvfModel {
    card: ModelCard,
    onnx_path: PathBuf,
    session: Session,
    run_options: RunOptions<NoSelectedOutputs>,
    /// Bound to the session's input and output; owns references to both tensors below.
    binding: IoBinding,
    /// `[1, F]`, bound as the input.
    input_tensor: Tensor<f32>,
    /// `[1, H]`, bound as the output; ONNX Runtime writes the predictions into it.
    output_tensor: Tensor<f32>,
    input: Vec<f32>,
    output: [f32; NUM_HORIZONS],
    /// The forward pass that predicts instead of the session (`engine = native`).
    native: Option<Mlp>,
}

impl std::fmt::Debug for GvfModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GvfModel")
            .field("cumulant", &self.card.cumulant)
            .field("onnx", &self.onnx_path)
            .field("native", &self.native.is_some())
            .finish()
    }
}

/// Lower-case hex sha256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    let mut s = String::with_capacity(64);
    for b in digest {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

/// Largest model card read, bytes.
pub const MAX_CARD_BYTES: u64 = 1 << 20;
/// Largest ONNX file read, bytes (the shipped models are a few tens of KiB).
pub const MAX_ONNX_BYTES: u64 = 256 << 20;

/// The whole of a regular file of at most `max` bytes (a symlink to `/dev/zero` or a huge
/// file is refused before it is read into memory).
fn read_bounded(path: &Path, max: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Error, ErrorKind, Read};
    let f = std::fs::File::open(path)?;
    let meta = f.metadata()?;
    if !meta.is_file() {
        return Err(Error::new(ErrorKind::InvalidInput, "not a regular file"));
    }
    if meta.len() > max {
        return Err(Error::new(
            ErrorKind::InvalidData,
            format!("{} bytes, more than the {max} allowed", meta.len()),
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    // take(): the file may grow between the metadata and the read.
    f.take(max + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        return Err(Error::new(
            ErrorKind::InvalidData,
            format!("more than the {max} bytes allowed"),
        ));
    }
    Ok(bytes)
}

/// Read and check a card: JSON, format, gammas, cumulant and feature schema.
pub fn load_card(
    card_path: &Path,
    cumulant: Cumulant,
    schema: &FeatureSchema,
) -> Result<ModelCard, ModelError> {
    let read_err = |source| ModelError::CardRead {
        path: card_path.to_path_buf(),
        source,
    };
    let text = String::from_utf8(read_bounded(card_path, MAX_CARD_BYTES).map_err(read_err)?)
        .map_err(|_| {
            read_err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "not UTF-8",
            ))
        })?;
    let card: ModelCard = serde_json::from_str(&text).map_err(|source| ModelError::CardJson {
        path: card_path.to_path_buf(),
        source,
    })?;
    if card.cumulant != cumulant {
        return Err(ModelError::WrongCumulant {
            path: card_path.to_path_buf(),
            expected: cumulant,
            found: card.cumulant,
        });
    }
    card.validate_against(schema)
        .map_err(|e| ModelError::CardInvalid {
            path: card_path.to_path_buf(),
            reason: e.to_string(),
        })?;
    if card.input_name != INPUT_NAME || card.output_name != OUTPUT_NAME {
        return Err(ModelError::CardInvalid {
            path: card_path.to_path_buf(),
            reason: format!(
                "input/output names {:?}/{:?}, expected {INPUT_NAME:?}/{OUTPUT_NAME:?}",
                card.input_name, card.output_name
            ),
        });
    }
    Ok(card)
}

impl GvfModel {
    /// Load the card at `card_path`, verify it and its ONNX file (named by the card, relative to
    /// the card), and create the session. A test prediction on zeros checks the output shape.
    /// With `engine = Native` the file's weights are also read into a forward pass, which must
    /// agree with the session on [`NATIVE_PROBE_ROWS`] probe inputs and then predicts.
    pub fn load(
        env: &Environment,
        card_path: &Path,
        cumulant: Cumulant,
        schema: &FeatureSchema,
        engine: InferenceEngine,
    ) -> Result<Self, ModelError> {
        let card = load_card(card_path, cumulant, schema)?;
        let onnx_name = Path::new(&card.onnx_file);
        if onnx_name.is_absolute()
            || onnx_name
                .components()
                .any(|c| matches!(c, std::path::Component::ParentDir))
        {
            return Err(ModelError::CardInvalid {
                path: card_path.to_path_buf(),
                reason: format!(
                    "onnx_file {:?} must be a plain relative name",
                    card.onnx_file
                ),
            });
        }
        let onnx_path = card_path
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(onnx_name);
        let bytes =
            read_bounded(&onnx_path, MAX_ONNX_BYTES).map_err(|source| ModelError::OnnxRead {
                path: onnx_path.clone(),
                source,
            })?;
        let found = sha256_hex(&bytes);
        if found != card.onnx_sha256 {
            return Err(ModelError::Sha256Mismatch {
                path: onnx_path,
                expected: card.onnx_sha256.clone(),
                found,
            });
        }
        let onnx_err = |reason: String| ModelError::Onnx {
            path: onnx_path.clone(),
            reason,
        };
        let session = Session::builder(env)
            .and_then(|b| Ok(b.with_intra_threads(1)?))
            .and_then(|b| Ok(b.with_inter_threads(1)?))
            .and_then(|b| Ok(b.with_parallel_execution(false)?))
            .and_then(|b| Ok(b.with_optimization_level(GraphOptimizationLevel::Level3)?))
            .and_then(|mut b| b.commit_from_memory(&bytes))
            .map_err(|e| onnx_err(e.to_string()))?;
        let inputs: Vec<&str> = session.inputs().iter().map(|o| o.name()).collect();
        let outputs: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
        if inputs != [INPUT_NAME] || outputs != [OUTPUT_NAME] {
            return Err(onnx_err(format!(
                "inputs {inputs:?} / outputs {outputs:?}, expected [{INPUT_NAME:?}] / [{OUTPUT_NAME:?}]"
            )));
        }
        let ort_err = |e: ort::Error| onnx_err(e.to_string());
        let allocator = Allocator::default();
        let input_tensor =
            Tensor::<f32>::new(&allocator, [1_usize, schema.len()]).map_err(ort_err)?;
        let mut output_tensor =
            Tensor::<f32>::new(&allocator, [1_usize, NUM_HORIZONS]).map_err(ort_err)?;
        let mut binding = session.create_binding().map_err(ort_err)?;
        binding
            .bind_input(INPUT_NAME, &input_tensor)
            .map_err(ort_err)?;
        binding
            .bind_output(OUTPUT_NAME, &mut output_tensor)
            .map_err(ort_err)?;
        let run_options = RunOptions::new().map_err(ort_err)?;
        let mut model = Self {
            card,
            onnx_path: onnx_path.clone(),
            session,
            run_options,
            binding,
            input_tensor,
            output_tensor,
            input: vec![0.0; schema.len()],
            output: [0.0; NUM_HORIZONS],
            native: None,
        };
        model
            .run()
            .map_err(|e| onnx_err(format!("test prediction on zeros failed: {e}")))?;
        if engine == InferenceEngine::Native {
            let mlp = native_checked(&mut model, &bytes).map_err(onnx_err)?;
            model.native = Some(mlp);
        }
        Ok(model)
    }

    /// The engine that predicts.
    pub fn engine(&self) -> InferenceEngine {
        if self.native.is_some() {
            InferenceEngine::Native
        } else {
            InferenceEngine::Onnxruntime
        }
    }

    /// The card.
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// The verified ONNX file.
    pub fn onnx_path(&self) -> &Path {
        &self.onnx_path
    }

    /// Feature count F.
    pub fn num_features(&self) -> usize {
        self.input.len()
    }

    fn run(&mut self) -> Result<(), PredictError> {
        self.input_tensor
            .extract_tensor_mut()
            .1
            .copy_from_slice(&self.input);
        // SAFETY: the session, run options and binding are live objects owned by `self`; the
        // binding holds references to both bound tensors, which `self` also owns, so the input
        // and output memory stays valid for the call. `RunWithBinding` returns a status that
        // `result_from_status` takes ownership of.
        unsafe {
            ort::Error::result_from_status((ort::api().RunWithBinding)(
                self.session.ptr().cast_mut(),
                self.run_options.ptr(),
                self.binding.ptr(),
            ))
        }
        .map_err(|e| PredictError::Run(e.to_string()))?;
        let (shape, data) = self.output_tensor.extract_tensor();
        if data.len() != NUM_HORIZONS || shape.len() != 2 {
            return Err(PredictError::Run(format!(
                "output shape {shape:?}, expected [1, {NUM_HORIZONS}]"
            )));
        }
        self.output.copy_from_slice(data);
        Ok(())
    }

    /// Predict all horizons for one feature vector (must have F entries). Non-finite outputs
    /// are an error; `out` then holds NaN.
    pub fn predict(
        &mut self,
        features: &[f32],
        out: &mut [f32; NUM_HORIZONS],
    ) -> Result<(), PredictError> {
        if features.len() != self.input.len() {
            *out = [f32::NAN; NUM_HORIZONS];
            return Err(PredictError::Run(format!(
                "{} features given, model takes {}",
                features.len(),
                self.input.len()
            )));
        }
        if let Some(mlp) = self.native.as_mut() {
            mlp.forward(features, 1, out);
        } else {
            self.input.copy_from_slice(features);
            if let Err(e) = self.run() {
                *out = [f32::NAN; NUM_HORIZONS];
                return Err(e);
            }
            *out = self.output;
        }
        if out.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(PredictError::NonFinite)
        }
    }
}

impl GvfModel {
    /// Predict all horizons for `rows` feature vectors (row-major `[rows, F]` in `features`) into
    /// `out` (`[rows, H]`): one batched forward pass with the native engine (each row the same
    /// bits as alone), one session run per row with ONNX Runtime (its bound tensors are `[1, F]`).
    /// Non-finite outputs are an error.
    pub fn predict_batch(
        &mut self,
        features: &[f32],
        rows: usize,
        out: &mut [f32],
    ) -> Result<(), PredictError> {
        let f = self.input.len();
        if features.len() < rows * f || out.len() < rows * NUM_HORIZONS {
            return Err(PredictError::Run(format!(
                "{} features and {} outputs given for {rows} rows of {f} -> {NUM_HORIZONS}",
                features.len(),
                out.len()
            )));
        }
        if let Some(mlp) = self.native.as_mut() {
            mlp.forward(features, rows, out);
        } else {
            for (row, o) in features
                .chunks_exact(f)
                .zip(out.chunks_exact_mut(NUM_HORIZONS))
                .take(rows)
            {
                let o: &mut [f32; NUM_HORIZONS] = o.try_into().expect("chunks of NUM_HORIZONS");
                self.predict(row, o)?;
            }
        }
        if out[..rows * NUM_HORIZONS].iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(PredictError::NonFinite)
        }
    }
}

/// Probe row `row` of [`NATIVE_PROBE_ROWS`]: zeros, all +clip, all −clip, alternating ±clip,
/// then a fixed linear congruential sequence in [−clip, clip] (clip = the features' own clamp),
/// the same on every start.
fn probe_row(row: usize, state: &mut u32, out: &mut [f32]) {
    for (i, v) in out.iter_mut().enumerate() {
        *state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let u = (*state >> 8) as f32 / (1u32 << 24) as f32;
        *v = match row {
            0 => 0.0,
            1 => FEATURE_CLIP,
            2 => -FEATURE_CLIP,
            3 if i % 2 == 0 => FEATURE_CLIP,
            3 => -FEATURE_CLIP,
            _ => (2.0 * u - 1.0) * FEATURE_CLIP,
        };
    }
}

/// Runs `mlp` and `reference` on every probe row (written into `input`) and fails on the
/// first output that differs by more than [`NATIVE_TOLERANCE`].
fn compare_on_probes<E: std::fmt::Display>(
    mlp: &mut Mlp,
    input: &mut [f32],
    mut reference: impl FnMut(&[f32]) -> Result<[f32; NUM_HORIZONS], E>,
) -> Result<(), String> {
    let mut state: u32 = 0x2545_f491;
    let mut native = [0.0f32; NUM_HORIZONS];
    for row in 0..NATIVE_PROBE_ROWS {
        probe_row(row, &mut state, input);
        let want = reference(input).map_err(|e| format!("native engine check: {e}"))?;
        mlp.forward(input, 1, &mut native);
        for (h, (n, o)) in native.iter().zip(&want).enumerate() {
            let diff = (n - o).abs();
            if diff.is_nan() || diff > NATIVE_TOLERANCE {
                return Err(format!(
                    "native engine: probe row {row}, output {h}: native {n} vs ONNX Runtime {o} \
                     (|diff| {diff:.2e} > {NATIVE_TOLERANCE:.0e})"
                ));
            }
        }
    }
    Ok(())
}

/// The forward pass on `onnx_bytes`' weights, if it has the model's shape and agrees with the
/// model's session on the probe rows.
fn native_checked(model: &mut GvfModel, onnx_bytes: &[u8]) -> Result<Mlp, String> {
    let layers = layers_from_onnx(onnx_bytes).map_err(|e| format!("native engine: {e}"))?;
    let mut mlp = Mlp::new(layers).map_err(|e| format!("native engine: {e}"))?;
    let f = model.input.len();
    if mlp.inputs() != f || mlp.outputs() != NUM_HORIZONS {
        return Err(format!(
            "native engine: network is [{}] -> [{}], the model takes [{f}] -> [{NUM_HORIZONS}]",
            mlp.inputs(),
            mlp.outputs()
        ));
    }
    let mut probe = vec![0.0f32; f];
    compare_on_probes(&mut mlp, &mut probe, |x| {
        model.input.copy_from_slice(x);
        model.run().map(|()| model.output)
    })?;
    Ok(mlp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gvf_core::mlp::LayerWeights;

    /// `[2] -> [3]`: output h = sigmoid(x0 + h · x1).
    fn tiny_mlp() -> Mlp {
        Mlp::new(vec![LayerWeights {
            in_dim: 2,
            out_dim: 3,
            weight: vec![1.0, 0.0, 1.0, 1.0, 1.0, 2.0],
            bias: vec![0.0; 3],
        }])
        .unwrap()
    }

    fn sig(s: f32) -> f32 {
        1.0 / (1.0 + (-s).exp())
    }

    #[test]
    fn the_probe_check_passes_an_equal_reference_and_names_the_first_difference() {
        let mut mlp = tiny_mlp();
        let mut input = [0.0f32; 2];
        let exact = |x: &[f32]| Ok::<_, String>([0.0, 1.0, 2.0].map(|h| sig(x[0] + h * x[1])));
        compare_on_probes(&mut mlp, &mut input, exact).unwrap();
        // Rounding-level differences pass; 2e-5 on output 2 from probe row 5 on does not.
        let mut row = 0;
        let off = |x: &[f32]| {
            row += 1;
            let mut y = exact(x)?;
            y[1] += 2e-7;
            if row > 5 {
                y[2] += 2e-5;
            }
            Ok::<_, String>(y)
        };
        let e = compare_on_probes(&mut mlp, &mut input, off).unwrap_err();
        assert!(e.contains("probe row 5, output 2"), "{e}");
        let failing = |_: &[f32]| Err::<[f32; NUM_HORIZONS], _>("session gone");
        let e = compare_on_probes(&mut mlp, &mut input, failing).unwrap_err();
        assert!(e.contains("session gone"), "{e}");
    }

    #[test]
    fn probes_cover_the_corners_of_the_clamp_range() {
        let mut state = 1;
        let mut rows = vec![[0.0f32; 3]; NATIVE_PROBE_ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            probe_row(r, &mut state, row);
        }
        assert_eq!(rows[0], [0.0; 3]);
        assert_eq!(rows[1], [FEATURE_CLIP; 3]);
        assert_eq!(rows[2], [-FEATURE_CLIP; 3]);
        assert_eq!(rows[3], [FEATURE_CLIP, -FEATURE_CLIP, FEATURE_CLIP]);
        assert!(rows[4..].iter().flatten().all(|v| v.abs() <= FEATURE_CLIP));
        assert_ne!(rows[4], rows[5]);
    }

    #[test]
    fn bounded_reads_refuse_devices_and_oversized_files() {
        assert!(read_bounded(Path::new("/dev/zero"), 1 << 20)
            .unwrap_err()
            .to_string()
            .contains("regular file"));
        let dir = std::env::temp_dir().join(format!("gvf-model-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("big.card.json");
        std::fs::write(&p, vec![b' '; 2000]).unwrap();
        assert!(read_bounded(&p, 1000)
            .unwrap_err()
            .to_string()
            .contains("2000 bytes"));
        assert_eq!(read_bounded(&p, 2000).unwrap().len(), 2000);
        std::os::unix::fs::symlink("/dev/zero", dir.join("zero.onnx")).unwrap();
        assert!(read_bounded(&dir.join("zero.onnx"), 1 << 20).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! Model cards (`gvf_core::model_card::ModelCard`) beside the ONNX files: building them from a
//! training run, sha256 of the model bytes, reading/writing `models/NAME.card.json`, and checking
//! that a card matches its file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use gvf_core::cumulant::{Cumulant, GAMMAS, SPEED_CUMULANT_SCALE_MPS};
use gvf_core::model_card::{ModelCard, TrainingInfo, INPUT_NAME, MODEL_CARD_FORMAT, OUTPUT_NAME};
use gvf_core::policy_params::{BehaviourPolicyParams, TargetPolicyParams};
use sha2::{Digest, Sha256};

use crate::error::{Result, TrainError};
use crate::net::LayerWeights;
use crate::observe::schema_for;
use crate::onnx_export::build_model;
use onnx_protobuf::Message as _;

/// Lower-case hex sha256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// `models/NAME.onnx` -> `models/NAME.card.json`.
pub fn card_path_for(onnx: &Path) -> PathBuf {
    let stem = onnx
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    onnx.with_file_name(format!("{stem}.card.json"))
}

/// Everything a card records about a run besides the file itself.
#[derive(Debug, Clone)]
pub struct CardInputs {
    /// Which cumulant.
    pub cumulant: Cumulant,
    /// Target policy pi.
    pub target_policy: TargetPolicyParams,
    /// Behaviour policy mu.
    pub behaviour_policy: BehaviourPolicyParams,
    /// Training provenance.
    pub training: TrainingInfo,
    /// Metrics by name.
    pub metrics: BTreeMap<String, f64>,
}

impl CardInputs {
    /// Inputs for weights set by hand rather than trained (test and bench models): default
    /// policies, no steps, no metrics; `command` says where the weights come from.
    pub fn hand_set(cumulant: Cumulant, command: &str) -> Self {
        Self {
            cumulant,
            target_policy: TargetPolicyParams::default(),
            behaviour_policy: BehaviourPolicyParams::default(),
            training: TrainingInfo {
                command: command.into(),
                seed: 0,
                steps: 0,
                transitions: 0,
            },
            metrics: BTreeMap::new(),
        }
    }
}

/// The card for the ONNX file `onnx_file` (name relative to the card) with contents `bytes`.
pub fn build_card(onnx_file: &str, bytes: &[u8], inputs: &CardInputs) -> ModelCard {
    ModelCard {
        format: MODEL_CARD_FORMAT.into(),
        cumulant: inputs.cumulant,
        onnx_file: onnx_file.into(),
        onnx_sha256: sha256_hex(bytes),
        input_name: INPUT_NAME.into(),
        output_name: OUTPUT_NAME.into(),
        feature_schema: schema_for(inputs.cumulant).into(),
        gammas: GAMMAS.to_vec(),
        cumulant_scale: match inputs.cumulant {
            Cumulant::Speed => SPEED_CUMULANT_SCALE_MPS,
            _ => 1.0,
        },
        target_policy: inputs.target_policy,
        behaviour_policy: inputs.behaviour_policy,
        training: inputs.training.clone(),
        metrics: inputs.metrics.clone(),
    }
}

/// Write a card as pretty JSON (with a trailing newline).
pub fn write_card(path: &Path, card: &ModelCard) -> Result<()> {
    let mut json = serde_json::to_string_pretty(card)?;
    json.push('\n');
    std::fs::write(path, json).map_err(|e| TrainError::io(path, e))
}

/// Export `layers` (the trainer's MLP layout) as `dir/NAME.onnx` with its card
/// `dir/NAME.card.json`, the same files a training run writes; returns the card's path.
pub fn export_layers(
    dir: &Path,
    name: &str,
    layers: &[LayerWeights],
    inputs: &CardInputs,
) -> Result<PathBuf> {
    let onnx_file = format!("{name}.onnx");
    let onnx = dir.join(&onnx_file);
    let bytes = build_model(layers, &[])?.write_to_bytes()?;
    std::fs::write(&onnx, &bytes).map_err(|e| TrainError::io(&onnx, e))?;
    let card_path = card_path_for(&onnx);
    write_card(&card_path, &build_card(&onnx_file, &bytes, inputs))?;
    Ok(card_path)
}

/// Read a card.
pub fn read_card(path: &Path) -> Result<ModelCard> {
    let text = std::fs::read_to_string(path).map_err(|e| TrainError::io(path, e))?;
    Ok(serde_json::from_str(&text)?)
}

/// Check that `card` validates, matches this build's schema, and that the sha256 of the ONNX
/// file it names (relative to `card_dir`) is the recorded one.
pub fn verify_card(card: &ModelCard, card_dir: &Path) -> Result<()> {
    card.validate_against(schema_for(card.cumulant))
        .map_err(|e| TrainError::Config(e.to_string()))?;
    let onnx = card_dir.join(&card.onnx_file);
    let bytes = std::fs::read(&onnx).map_err(|e| TrainError::io(&onnx, e))?;
    let sha = sha256_hex(&bytes);
    if sha != card.onnx_sha256 {
        return Err(TrainError::Config(format!(
            "{}: sha256 {sha} differs from the card's {}",
            onnx.display(),
            card.onnx_sha256
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_known_input() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn card_path_and_round_trip() {
        assert_eq!(
            card_path_for(Path::new("models/front_safety.onnx")),
            PathBuf::from("models/front_safety.card.json")
        );
        let dir = std::env::temp_dir().join(format!("gvf_train_card_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bytes = b"model bytes".to_vec();
        std::fs::write(dir.join("m.onnx"), &bytes).unwrap();
        let card = build_card(
            "m.onnx",
            &bytes,
            &CardInputs {
                cumulant: Cumulant::Rear,
                target_policy: TargetPolicyParams::default(),
                behaviour_policy: BehaviourPolicyParams::default(),
                training: TrainingInfo {
                    command: "gvf-tools train --cumulant rear".into(),
                    seed: 1,
                    steps: 2,
                    transitions: 3,
                },
                metrics: BTreeMap::from([("rmse.0.95".to_string(), 0.05)]),
            },
        );
        let path = dir.join("m.card.json");
        write_card(&path, &card).unwrap();
        let back = read_card(&path).unwrap();
        assert_eq!(back, card);
        verify_card(&back, &dir).unwrap();
        std::fs::write(dir.join("m.onnx"), b"changed").unwrap();
        assert!(verify_card(&back, &dir).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! Model-card types: the JSON written by the trainer beside each ONNX model
//! (`models/NAME.card.json`) and checked by the daemon before loading it.
//!
//! All structs use `deny_unknown_fields`. [`ModelCard::check_schema`] compares the
//! card's feature schema with the binary's ([`crate::features::FeatureSchema`]) and
//! names the first differing field; [`ModelCard::validate`] checks the format tag,
//! the sha256 spelling and the gammas. Reading/writing JSON is the caller's job.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cumulant::{Cumulant, GAMMAS};
use crate::features::FeatureSchema;
use crate::policy_params::{BehaviourPolicyParams, TargetPolicyParams};

/// Format tag of the current card layout.
pub const MODEL_CARD_FORMAT: &str = "gvf-safety-model-card/1";
/// ONNX input tensor name.
pub const INPUT_NAME: &str = "features";
/// ONNX output tensor name.
pub const OUTPUT_NAME: &str = "predictions";

/// Owned, serde copy of a [`FeatureSchema`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureSchemaCard {
    /// Schema id (`front`, `rear`, `speed`).
    pub id: String,
    /// Layout version.
    pub version: u32,
    /// Column names.
    pub names: Vec<String>,
    /// Column units.
    pub units: Vec<String>,
    /// Column scales.
    pub scale: Vec<f32>,
    /// Column offsets.
    pub offset: Vec<f32>,
    /// Action column.
    pub action_index: usize,
}

impl From<&FeatureSchema> for FeatureSchemaCard {
    fn from(s: &FeatureSchema) -> Self {
        Self {
            id: s.id.to_owned(),
            version: s.version,
            names: s.names.iter().map(|n| (*n).to_owned()).collect(),
            units: s.units.iter().map(|n| (*n).to_owned()).collect(),
            scale: s.scale.to_vec(),
            offset: s.offset.to_vec(),
            action_index: s.action_index,
        }
    }
}

/// How the model was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingInfo {
    /// Command line that produced the model.
    pub command: String,
    /// RNG seed.
    pub seed: u64,
    /// Gradient steps.
    pub steps: u64,
    /// Transitions in the training data.
    pub transitions: u64,
}

/// The model card (`models/NAME.card.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard {
    /// Must be [`MODEL_CARD_FORMAT`].
    pub format: String,
    /// Which cumulant the GVF predicts.
    pub cumulant: Cumulant,
    /// ONNX file name (relative to the card).
    pub onnx_file: String,
    /// sha256 of the ONNX file, 64 lower-case hex digits.
    pub onnx_sha256: String,
    /// ONNX input name (`features`).
    pub input_name: String,
    /// ONNX output name (`predictions`).
    pub output_name: String,
    /// Feature schema the model was trained with.
    pub feature_schema: FeatureSchemaCard,
    /// Discounts, one output column each.
    pub gammas: Vec<f32>,
    /// Cumulant scale (speed: m/s per unit; 1 for safety cumulants).
    pub cumulant_scale: f32,
    /// Target policy π (its σ defines the question).
    pub target_policy: TargetPolicyParams,
    /// Behaviour policy μ used to collect the data.
    pub behaviour_policy: BehaviourPolicyParams,
    /// Training provenance.
    pub training: TrainingInfo,
    /// Evaluation metrics by name.
    pub metrics: BTreeMap<String, f64>,
}

/// The card's feature schema differs from the expected one.
#[derive(Debug, Clone, PartialEq, Error)]
#[error(
    "feature schema mismatch in `{field}`: model card has {found}, this build expects {expected}"
)]
pub struct SchemaMismatch {
    /// First differing field, e.g. `version` or `names[3]`.
    pub field: String,
    /// Value this build expects.
    pub expected: String,
    /// Value in the card.
    pub found: String,
}

/// A card that is malformed on its own.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CardError {
    /// Unknown format tag.
    #[error("unsupported model card format {0:?} (expected {MODEL_CARD_FORMAT:?})")]
    Format(String),
    /// sha256 is not 64 lower-case hex digits.
    #[error("onnx_sha256 {0:?} is not 64 lower-case hex digits")]
    Sha256(String),
    /// Gammas differ from [`GAMMAS`].
    #[error("gammas {found:?} differ from {expected:?}")]
    Gammas {
        /// Card gammas.
        found: Vec<f32>,
        /// Expected gammas.
        expected: Vec<f32>,
    },
    /// Schema id does not match the cumulant.
    #[error("feature schema id {schema:?} does not match cumulant {cumulant:?}")]
    SchemaId {
        /// Schema id in the card.
        schema: String,
        /// Cumulant in the card.
        cumulant: Cumulant,
    },
    /// The feature schema differs.
    #[error(transparent)]
    Schema(#[from] SchemaMismatch),
}

fn mismatch(
    field: impl Into<String>,
    expected: impl std::fmt::Debug,
    found: impl std::fmt::Debug,
) -> SchemaMismatch {
    SchemaMismatch {
        field: field.into(),
        expected: format!("{expected:?}"),
        found: format!("{found:?}"),
    }
}

fn compare_list<T: PartialEq + std::fmt::Debug, U: std::fmt::Debug>(
    field: &str,
    expected: &[U],
    found: &[T],
    eq: impl Fn(&U, &T) -> bool,
) -> Result<(), SchemaMismatch> {
    for (i, (e, f)) in expected.iter().zip(found).enumerate() {
        if !eq(e, f) {
            return Err(mismatch(format!("{field}[{i}]"), e, f));
        }
    }
    if expected.len() != found.len() {
        return Err(mismatch(
            format!("{field}.len"),
            expected.len(),
            found.len(),
        ));
    }
    Ok(())
}

impl FeatureSchemaCard {
    /// Field-by-field comparison with `expected` (floats bit-exact; JSON round-trips f32 exactly).
    pub fn check(&self, expected: &FeatureSchema) -> Result<(), SchemaMismatch> {
        if self.id != expected.id {
            return Err(mismatch("id", expected.id, &self.id));
        }
        if self.version != expected.version {
            return Err(mismatch("version", expected.version, self.version));
        }
        compare_list("names", expected.names, &self.names, |e, f| e == f)?;
        compare_list("units", expected.units, &self.units, |e, f| e == f)?;
        compare_list("scale", expected.scale, &self.scale, |e, f| {
            e.to_bits() == f.to_bits()
        })?;
        compare_list("offset", expected.offset, &self.offset, |e, f| {
            e.to_bits() == f.to_bits()
        })?;
        if self.action_index != expected.action_index {
            return Err(mismatch(
                "action_index",
                expected.action_index,
                self.action_index,
            ));
        }
        Ok(())
    }
}

impl ModelCard {
    /// Checks the card's feature schema against this build's `expected` schema.
    pub fn check_schema(&self, expected: &FeatureSchema) -> Result<(), SchemaMismatch> {
        self.feature_schema.check(expected)
    }

    /// Checks format tag, sha256 spelling, gammas and schema id/cumulant agreement.
    pub fn validate(&self) -> Result<(), CardError> {
        if self.format != MODEL_CARD_FORMAT {
            return Err(CardError::Format(self.format.clone()));
        }
        let sha = &self.onnx_sha256;
        if sha.len() != 64
            || !sha
                .bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
        {
            return Err(CardError::Sha256(sha.clone()));
        }
        if self.gammas.as_slice() != GAMMAS.as_slice() {
            return Err(CardError::Gammas {
                found: self.gammas.clone(),
                expected: GAMMAS.to_vec(),
            });
        }
        if self.feature_schema.id != self.cumulant.as_str() {
            return Err(CardError::SchemaId {
                schema: self.feature_schema.id.clone(),
                cumulant: self.cumulant,
            });
        }
        Ok(())
    }

    /// Validates and checks the schema in one go.
    pub fn validate_against(&self, expected: &FeatureSchema) -> Result<(), CardError> {
        self.validate()?;
        self.check_schema(expected)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{FRONT_SCHEMA, REAR_SCHEMA, SPEED_SCHEMA};

    fn card() -> ModelCard {
        ModelCard {
            format: MODEL_CARD_FORMAT.into(),
            cumulant: Cumulant::Front,
            onnx_file: "front.onnx".into(),
            onnx_sha256: "0123456789abcdef".repeat(4),
            input_name: INPUT_NAME.into(),
            output_name: OUTPUT_NAME.into(),
            feature_schema: (&FRONT_SCHEMA).into(),
            gammas: GAMMAS.to_vec(),
            cumulant_scale: 1.0,
            target_policy: TargetPolicyParams::default(),
            behaviour_policy: BehaviourPolicyParams::default(),
            training: TrainingInfo {
                command: "gvf-tools train --cumulant front".into(),
                seed: 1,
                steps: 1000,
                transitions: 50_000,
            },
            metrics: BTreeMap::from([("rmse".to_owned(), 0.05)]),
        }
    }

    #[test]
    fn json_round_trip_keeps_schema_exact() {
        let c = card();
        let s = serde_json::to_string_pretty(&c).unwrap();
        let back: ModelCard = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
        back.validate_against(&FRONT_SCHEMA).unwrap();
        for schema in [&REAR_SCHEMA, &SPEED_SCHEMA] {
            let fs: FeatureSchemaCard = schema.into();
            let js = serde_json::to_string(&fs).unwrap();
            let fs: FeatureSchemaCard = serde_json::from_str(&js).unwrap();
            fs.check(schema).unwrap();
        }
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let mut v = serde_json::to_value(card()).unwrap();
        v["extra"] = serde_json::json!(1);
        assert!(serde_json::from_value::<ModelCard>(v).is_err());
        let mut v = serde_json::to_value(card()).unwrap();
        v["training"]["gpu"] = serde_json::json!("x");
        assert!(serde_json::from_value::<ModelCard>(v).is_err());
    }

    #[test]
    fn first_differing_field_is_named() {
        let mut c = card();
        c.feature_schema.names[3] = "speed".into();
        c.feature_schema.scale[5] = 1.0;
        let e = c.check_schema(&FRONT_SCHEMA).unwrap_err();
        assert_eq!(e.field, "names[3]");
        assert_eq!(e.expected, "\"ego_speed_mps\"");
        let mut c = card();
        c.feature_schema.scale[5] = 99.0;
        assert_eq!(c.check_schema(&FRONT_SCHEMA).unwrap_err().field, "scale[5]");
        let mut c = card();
        c.feature_schema.version += 1;
        assert_eq!(c.check_schema(&FRONT_SCHEMA).unwrap_err().field, "version");
        let mut c = card();
        c.feature_schema.offset.push(0.0);
        assert_eq!(
            c.check_schema(&FRONT_SCHEMA).unwrap_err().field,
            "offset.len"
        );
        let mut c = card();
        c.feature_schema.action_index = 0;
        assert_eq!(
            c.check_schema(&FRONT_SCHEMA).unwrap_err().field,
            "action_index"
        );
        assert_eq!(card().check_schema(&REAR_SCHEMA).unwrap_err().field, "id");
    }

    #[test]
    fn validate_catches_bad_cards() {
        let mut c = card();
        c.onnx_sha256 = "ABC".into();
        assert!(matches!(c.validate(), Err(CardError::Sha256(_))));
        let mut c = card();
        c.format = "v0".into();
        assert!(matches!(c.validate(), Err(CardError::Format(_))));
        let mut c = card();
        c.gammas.pop();
        assert!(matches!(c.validate(), Err(CardError::Gammas { .. })));
        let mut c = card();
        c.cumulant = Cumulant::Speed;
        assert!(matches!(c.validate(), Err(CardError::SchemaId { .. })));
    }
}

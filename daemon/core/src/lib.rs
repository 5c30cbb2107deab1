//! gvf-safety shared core: pure per-tick algorithms (no I/O, no clocks, no
//! allocation in steady state) used identically by the daemon (`gvf_safetyd`),
//! the simulator (`gvf_sim`) and the trainer (`gvf_train`).
//!
//! Per tick: [`pass::PointPass`] transforms every cloud into the vehicle frame,
//! counts the safety boxes ([`zones`]) and finds the nearest corridor objects;
//! [`tracker::RangeTracker`]s smooth front/rear range and range rate;
//! [`perception::PerceptionPipeline`] ties these together into a
//! [`perception::Perception`]; [`features::FeatureBuilder`] turns that into the
//! normalised GVF inputs of the versioned [`features::FeatureSchema`]s.
//! [`quality`] checks the predictions online against the returns that follow them.
//! [`rss`] gives RSS distances, [`policy_params`] the target/behaviour policies'
//! parameters, [`cumulant`] the discounts and cumulant constants, [`model_card`] the
//! model-card types and [`mlp`] the GVF network's forward pass on its ONNX weights.
//! The experiments' controllers and the policies' sampling are `gvf_baselines`'.

pub mod cloud;
pub mod control;
pub mod cumulant;
pub mod features;
pub mod geometry;
pub mod mlp;
pub mod model_card;
pub mod pass;
pub mod perception;
pub mod policy_params;
pub mod quality;
pub mod rss;
pub mod tracker;
pub mod zones;

pub use cloud::{CloudError, CloudView, SensorKind};
pub use cumulant::{Cumulant, GAMMAS, SPEED_CUMULANT_SCALE_MPS};
pub use features::{
    EgoInput, FeatureBuilder, FeatureSchema, Features, FRONT_SCHEMA, NF, NR, NS, REAR_SCHEMA,
    SPEED_SCHEMA,
};
pub use geometry::{Extrinsics, VehicleGeometry};
pub use perception::{Perception, PerceptionParams, PerceptionPipeline};
pub use zones::{CorridorParams, ZoneParams};

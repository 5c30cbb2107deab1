//! Turns one tick of raw inputs (point clouds in sensor frames, ego speed and acceleration) into
//! the GVF's feature row and cumulant with `gvf_core`'s perception pass and feature builder,
//! exactly as the daemon does: features are built once per state with the last applied action
//! as the action column, which is then overwritten for the action being asked about.

use gvf_core::cumulant::{speed_cumulant, Cumulant};
use gvf_core::features::FeatureSchema;
use gvf_core::{
    CloudView, EgoInput, FeatureBuilder, Features, Perception, PerceptionParams,
    PerceptionPipeline, FRONT_SCHEMA, REAR_SCHEMA, SPEED_SCHEMA,
};

use crate::error::{Result, TrainError};

/// The feature schema of a cumulant's GVF.
pub fn schema_for(cumulant: Cumulant) -> &'static FeatureSchema {
    match cumulant {
        Cumulant::Front => &FRONT_SCHEMA,
        Cumulant::Rear => &REAR_SCHEMA,
        Cumulant::Speed => &SPEED_SCHEMA,
    }
}

/// The perception parameters of training and evaluation: `gvf_core`'s defaults on the
/// simulator's ego car (`gvf_sim::EGO_GEOMETRY`, `gvf_core`'s `PASSENGER_CAR`), which are the
/// daemon's default perception (the integration test
/// `training_perceives_like_the_daemon` holds the two together). Boxes and ranges start at the
/// bumpers, so a different geometry would shift every range feature.
pub fn training_perception() -> PerceptionParams {
    PerceptionParams {
        geometry: gvf_sim::EGO_GEOMETRY,
        ..PerceptionParams::default()
    }
}

/// Perception + features for one cumulant, tick by tick.
#[derive(Debug, Clone)]
pub struct Observer {
    cumulant: Cumulant,
    pipeline: PerceptionPipeline,
    builder: FeatureBuilder,
    perception: Perception,
    features: Features,
    ego: EgoInput,
    last_action: Option<f32>,
}

impl Observer {
    /// A fresh observer with `gvf_core`'s perception parameters.
    pub fn new(cumulant: Cumulant, params: PerceptionParams) -> Self {
        Observer {
            cumulant,
            pipeline: PerceptionPipeline::new(params),
            builder: FeatureBuilder::new(),
            perception: Perception::default(),
            features: Features::default(),
            ego: EgoInput::default(),
            last_action: None,
        }
    }

    /// Which cumulant this observer serves.
    pub fn cumulant(&self) -> Cumulant {
        self.cumulant
    }

    /// Forget tracks and feature history (episode start).
    pub fn reset(&mut self) {
        self.pipeline.reset();
        self.builder.reset();
        self.last_action = None;
    }

    /// The action applied since the last observation (becomes `prev_action_mps` next tick).
    pub fn apply_action(&mut self, action_mps: f32) {
        self.builder.record_applied_action(action_mps);
        self.last_action = Some(action_mps);
    }

    /// Process one tick. `current_action_mps` is the action in force (the last applied one);
    /// it fills the action column until [`Observer::row`] overwrites it.
    pub fn observe(
        &mut self,
        utime_us: i64,
        ego: EgoInput,
        clouds: &[CloudView<'_>],
        current_action_mps: f32,
    ) -> Result<()> {
        self.pipeline
            .process(utime_us, ego.speed_mps, clouds, &mut self.perception)
            .map_err(|e| TrainError::Upstream(format!("perception: {e}")))?;
        self.ego = ego;
        let a = self.last_action.unwrap_or(current_action_mps);
        self.builder
            .process(&self.perception, &ego, a, &mut self.features);
        Ok(())
    }

    /// This tick's perception.
    pub fn perception(&self) -> &Perception {
        &self.perception
    }

    /// This tick's feature vectors (all three GVFs).
    pub fn features(&self) -> &Features {
        &self.features
    }

    /// Feature width of this cumulant's GVF.
    pub fn dim(&self) -> usize {
        schema_for(self.cumulant).len()
    }

    /// `phi(s_t, action)` for this cumulant's GVF.
    pub fn row(&self, action_mps: f32, out: &mut [f32]) -> Result<()> {
        let schema = schema_for(self.cumulant);
        let src: &[f32] = match self.cumulant {
            Cumulant::Front => &self.features.front,
            Cumulant::Rear => &self.features.rear,
            Cumulant::Speed => &self.features.speed,
        };
        if out.len() != src.len() {
            return Err(TrainError::Shape(format!(
                "{} features for the {} GVF ({} expected)",
                out.len(),
                schema.id,
                src.len()
            )));
        }
        out.copy_from_slice(src);
        out[schema.action_index] = schema.normalise_action(action_mps);
        Ok(())
    }

    /// This tick's cumulant: c_f, c_r (0/1) or the normalised ego speed.
    pub fn cumulant_value(&self) -> f32 {
        match self.cumulant {
            Cumulant::Front => self.perception.front_cumulant(),
            Cumulant::Rear => self.perception.rear_cumulant(),
            Cumulant::Speed => speed_cumulant(self.ego.speed_mps),
        }
    }
}

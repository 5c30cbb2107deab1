//! The tick's stages: the [`Latch`], then perception, features, GVF inference, the
//! [`QualityStage`], rear alert, supervisor and controller (with the [`RearAwareStage`]) and RSS
//! distances, sequenced by the [`Pipeline`].

mod latch;
mod pipeline;
mod quality;
mod rear_aware;

#[cfg(test)]
mod tests;

pub use latch::{Latch, LatchCounts, LatchOutput, LatchedCloud, LatchedEgo, TakenRaw};
pub use pipeline::{Models, Pipeline, Predictions, TickContext, TickCounts, TickOutputs};
pub use quality::{card_rmse, QualityStage};
pub use rear_aware::RearAwareStage;

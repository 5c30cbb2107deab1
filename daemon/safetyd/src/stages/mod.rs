//! The tick's stages: the [`Latch`], then perception, features, GVF inference, the
//! [`QualityStage`], supervisor and controller, rear alert and RSS distances, sequenced by the
//! [`Pipeline`].

mod latch;
mod pipeline;
mod quality;

#[cfg(test)]
mod tests;

pub use latch::{Latch, LatchCounts, LatchOutput, LatchedCloud, LatchedEgo, TakenRaw};
pub use pipeline::{Models, Pipeline, Predictions, TickContext, TickCounts, TickOutputs};
pub use quality::{card_rmse, QualityStage};

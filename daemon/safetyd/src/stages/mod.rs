//! The tick's stages: the [`Latch`], then perception, features, GVF inference, supervisor and
//! controller, rear alert and RSS distances, sequenced by the [`Pipeline`].

mod latch;
mod pipeline;

#[cfg(test)]
mod tests;

pub use latch::{Latch, LatchCounts, LatchOutput, LatchedCloud, LatchedEgo, TakenRaw};
pub use pipeline::{Models, Pipeline, Predictions, TickContext, TickCounts, TickOutputs};

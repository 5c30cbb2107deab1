//! GVF question constants: discounts, cumulant kinds and the speed-cumulant scale.
//!
//! Front/rear cumulants are the boxes' c_f / c_r ([`crate::perception::Perception`]);
//! the speed cumulant is the ego speed divided by [`SPEED_CUMULANT_SCALE_MPS`],
//! clamped to [0, 1]. The trainer scales every cumulant by (1 − γ) so that
//! predictions lie in [0, 1] (paper, §III-B).

use serde::{Deserialize, Serialize};

/// Discounts of the three prediction horizons (~1 s, 2 s, 3 s at 20 Hz).
pub const GAMMAS: [f32; 3] = [0.95, 0.975, 0.983];

/// Number of prediction horizons (outputs per model).
pub const NUM_HORIZONS: usize = GAMMAS.len();

/// Speed cumulant normalisation: c_speed = clamp(speed / 40 m/s, 0, 1).
pub const SPEED_CUMULANT_SCALE_MPS: f32 = 40.0;

/// Speed cumulant in [0, 1] (non-finite speed → 0).
#[inline]
pub fn speed_cumulant(speed_mps: f32) -> f32 {
    let c = speed_mps / SPEED_CUMULANT_SCALE_MPS;
    if c.is_finite() {
        c.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Speed in m/s from a speed-GVF prediction (inverse of [`speed_cumulant`]).
#[inline]
pub fn speed_from_prediction_mps(prediction: f32) -> f32 {
    prediction * SPEED_CUMULANT_SCALE_MPS
}

/// Which cumulant a GVF predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Cumulant {
    /// Front safety c_f.
    Front,
    /// Rear safety c_r.
    Rear,
    /// Normalised ego speed.
    Speed,
}

impl Cumulant {
    /// Lower-case name (`front`, `rear`, `speed`), also the feature-schema id.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Front => "front",
            Self::Rear => "rear",
            Self::Speed => "speed",
        }
    }

    /// File stem of the shipped model (`front_safety`, `rear_safety`, `speed`): the model is
    /// `models/STEM.onnx` with its card `models/STEM.card.json`.
    pub fn model_stem(&self) -> &'static str {
        match self {
            Self::Front => "front_safety",
            Self::Rear => "rear_safety",
            Self::Speed => "speed",
        }
    }

    /// File name of the shipped model's card, `STEM.card.json`.
    pub fn card_file_name(&self) -> String {
        format!("{}.card.json", self.model_stem())
    }

    /// The three cumulants in the order front, rear, speed.
    pub const ALL: [Cumulant; 3] = [Cumulant::Front, Cumulant::Rear, Cumulant::Speed];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_cumulant_clamps() {
        assert_eq!(speed_cumulant(20.0), 0.5);
        assert_eq!(speed_cumulant(-1.0), 0.0);
        assert_eq!(speed_cumulant(50.0), 1.0);
        assert_eq!(speed_cumulant(f32::NAN), 0.0);
        assert_eq!(speed_from_prediction_mps(0.5), 20.0);
    }

    #[test]
    fn gammas_are_increasing_and_below_one() {
        assert!(GAMMAS.windows(2).all(|w| w[0] < w[1]));
        assert!(GAMMAS.iter().all(|&g| (0.0..1.0).contains(&g)));
    }
}

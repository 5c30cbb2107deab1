//! GVF input feature vectors and their versioned schemas.
//!
//! Three GVFs (front safety, rear safety, speed) each take one normalised f32
//! vector per step: in the spirit of the paper's TORCS inputs (range, change in
//! range, previous change, ego speed, last action) plus range minus box length,
//! presence flag, ego acceleration, box length, inverse time-to-contact, whether the box is
//! occupied now (1 − the cumulant of this step) and the range in box lengths (a speed-free
//! headway that keeps its resolution at short range, where the stopping decisions are made).
//!
//! Conventions (all schemas):
//! * normalised = clamp((raw − offset) / scale, −[`FEATURE_CLIP`], [`FEATURE_CLIP`]);
//!   a non-finite raw value normalises to 0.
//! * Missing object: range = [`MISSING_RANGE_M`] (sentinel "far away"), range rates,
//!   previous range rate and inverse TTC = 0, gap-minus-box = sentinel − box length,
//!   range-over-box = sentinel / box length, presence flag = 0. The box-occupied flag comes
//!   from the point count, not the track, so it is set even without a track.
//! * The action (the commanded/applied target speed, m/s) is exactly one column,
//!   `schema.action_index`; nothing else depends on it, so a controller sweeps
//!   candidate actions by overwriting that column only ([`Features::set_action`]).
//!   `prev_action_mps` is state (the action of the previous step), not the action.
//! * Any change of columns, order, scale or offset must bump `version`.

use crate::perception::Perception;

pub use crate::cumulant::{speed_cumulant, GAMMAS, SPEED_CUMULANT_SCALE_MPS};

/// Normalised features are clipped to ±this.
pub const FEATURE_CLIP: f32 = 5.0;
/// Range sentinel for a missing object, metres (also the farthest range used).
pub const MISSING_RANGE_M: f32 = 150.0;
/// Inverse TTC uses max(range, this) in the denominator, metres.
const INV_TTC_MIN_RANGE_M: f32 = 1.0;

/// A versioned feature-vector layout (static, built into the binary).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureSchema {
    /// Schema id: `front`, `rear` or `speed`.
    pub id: &'static str,
    /// Layout version (bumped on any change).
    pub version: u32,
    /// Column names.
    pub names: &'static [&'static str],
    /// Column units of the raw values.
    pub units: &'static [&'static str],
    /// Divisor of each column.
    pub scale: &'static [f32],
    /// Subtracted from each raw value before scaling.
    pub offset: &'static [f32],
    /// The action column (target speed, m/s).
    pub action_index: usize,
}

impl FeatureSchema {
    /// Number of columns.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True for a schema without columns (never for the built-in ones).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Index of a column by name.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| *n == name)
    }

    /// Normalises a raw value of column `i`.
    #[inline]
    pub fn normalise(&self, i: usize, raw: f32) -> f32 {
        let v = (raw - self.offset[i]) / self.scale[i];
        if v.is_finite() {
            v.clamp(-FEATURE_CLIP, FEATURE_CLIP)
        } else {
            0.0
        }
    }

    /// Raw value of column `i` from a normalised one (no un-clipping).
    #[inline]
    pub fn denormalise(&self, i: usize, normalised: f32) -> f32 {
        normalised * self.scale[i] + self.offset[i]
    }

    /// Normalised value of an action (target speed, m/s) for the action column.
    #[inline]
    pub fn normalise_action(&self, action_mps: f32) -> f32 {
        self.normalise(self.action_index, action_mps)
    }

    /// The rows of a batched query: for each action, `base` (one normalised feature vector)
    /// with its action column set to that action, one after another in `out` (at least
    /// `actions_mps.len() * base.len()` long; rows beyond the actions are left alone).
    pub fn action_rows(&self, base: &[f32], actions_mps: &[f64], out: &mut [f32]) {
        for (row, &a) in out.chunks_exact_mut(base.len()).zip(actions_mps) {
            row.copy_from_slice(base);
            row[self.action_index] = self.normalise_action(a as f32);
        }
    }

    fn normalise_into(&self, raw: &[f32], out: &mut [f32]) {
        for (i, (o, r)) in out.iter_mut().zip(raw).enumerate() {
            *o = self.normalise(i, *r);
        }
    }
}

/// Number of front-GVF features.
pub const NF: usize = 13;
/// Number of rear-GVF features.
pub const NR: usize = 14;
/// Number of speed-GVF features.
pub const NS: usize = 4;

/// Front safety GVF inputs (version 2: v1 plus `front_box_occupied`, `front_range_over_box`).
pub const FRONT_SCHEMA: FeatureSchema = FeatureSchema {
    id: "front",
    version: 2,
    names: &[
        "front_range_m",
        "front_range_rate_mps",
        "front_prev_range_rate_mps",
        "ego_speed_mps",
        "ego_accel_mps2",
        "front_gap_minus_box_m",
        "front_box_length_m",
        "front_present",
        "front_inv_ttc_1ps",
        "front_box_occupied",
        "front_range_over_box",
        "prev_action_mps",
        "action_mps",
    ],
    units: &[
        "m", "m/s", "m/s", "m/s", "m/s^2", "m", "m", "1", "1/s", "1", "1", "m/s", "m/s",
    ],
    scale: &[
        100.0, 20.0, 20.0, 40.0, 5.0, 100.0, 100.0, 1.0, 1.0, 1.0, 1.0, 40.0, 40.0,
    ],
    offset: &[0.0; NF],
    action_index: 12,
};

/// Rear safety GVF inputs (version 2: v1 plus `rear_box_occupied`, `rear_range_over_box`).
pub const REAR_SCHEMA: FeatureSchema = FeatureSchema {
    id: "rear",
    version: 2,
    names: &[
        "rear_range_m",
        "rear_range_rate_mps",
        "rear_prev_range_rate_mps",
        "rear_vehicle_speed_mps",
        "ego_speed_mps",
        "ego_accel_mps2",
        "rear_gap_minus_box_m",
        "rear_box_length_m",
        "rear_present",
        "rear_inv_ttc_1ps",
        "rear_box_occupied",
        "rear_range_over_box",
        "prev_action_mps",
        "action_mps",
    ],
    units: &[
        "m", "m/s", "m/s", "m/s", "m/s", "m/s^2", "m", "m", "1", "1/s", "1", "1", "m/s", "m/s",
    ],
    scale: &[
        100.0, 20.0, 20.0, 40.0, 40.0, 5.0, 100.0, 100.0, 1.0, 1.0, 1.0, 1.0, 40.0, 40.0,
    ],
    offset: &[0.0; NR],
    action_index: 13,
};

/// Speed GVF inputs (version 1).
pub const SPEED_SCHEMA: FeatureSchema = FeatureSchema {
    id: "speed",
    version: 1,
    names: &[
        "ego_speed_mps",
        "ego_accel_mps2",
        "prev_action_mps",
        "action_mps",
    ],
    units: &["m/s", "m/s^2", "m/s", "m/s"],
    scale: &[40.0, 5.0, 40.0, 40.0],
    offset: &[0.0; NS],
    action_index: 3,
};

const fn schema_ok(s: &FeatureSchema, n: usize) -> bool {
    s.names.len() == n
        && s.units.len() == n
        && s.scale.len() == n
        && s.offset.len() == n
        && s.action_index == n - 1
}
const _: () = assert!(schema_ok(&FRONT_SCHEMA, NF));
const _: () = assert!(schema_ok(&REAR_SCHEMA, NR));
const _: () = assert!(schema_ok(&SPEED_SCHEMA, NS));

/// Ego state inputs of the feature builder.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EgoInput {
    /// Ego speed, m/s.
    pub speed_mps: f32,
    /// Ego longitudinal acceleration, m/s².
    pub accel_mps2: f32,
}

/// One step's normalised feature vectors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Features {
    /// Front GVF input ([`FRONT_SCHEMA`]).
    pub front: [f32; NF],
    /// Rear GVF input ([`REAR_SCHEMA`]).
    pub rear: [f32; NR],
    /// Speed GVF input ([`SPEED_SCHEMA`]).
    pub speed: [f32; NS],
}

impl Features {
    /// Overwrites the action column of all three vectors (normalised).
    pub fn set_action(&mut self, action_mps: f32) {
        self.front[FRONT_SCHEMA.action_index] = FRONT_SCHEMA.normalise_action(action_mps);
        self.rear[REAR_SCHEMA.action_index] = REAR_SCHEMA.normalise_action(action_mps);
        self.speed[SPEED_SCHEMA.action_index] = SPEED_SCHEMA.normalise_action(action_mps);
    }
}

/// Raw (un-normalised) values of one side's object features.
struct Side {
    range_m: f32,
    rate_mps: f32,
    gap_minus_box_m: f32,
    present: f32,
    inv_ttc_1ps: f32,
    range_over_box: f32,
}

fn side(range_m: Option<f32>, rate_mps: f32, box_len_m: f32) -> Side {
    match range_m {
        Some(r) if r.is_finite() => {
            let r = r.min(MISSING_RANGE_M);
            Side {
                range_m: r,
                rate_mps,
                gap_minus_box_m: r - box_len_m,
                present: 1.0,
                inv_ttc_1ps: -rate_mps / r.max(INV_TTC_MIN_RANGE_M),
                range_over_box: r / box_len_m,
            }
        }
        _ => Side {
            range_m: MISSING_RANGE_M,
            rate_mps: 0.0,
            gap_minus_box_m: MISSING_RANGE_M - box_len_m,
            present: 0.0,
            inv_ttc_1ps: 0.0,
            range_over_box: MISSING_RANGE_M / box_len_m,
        },
    }
}

/// The box-occupied flag: 1 when the box holds more than β points (cumulant 0), else 0.
fn occupied(safe: bool) -> f32 {
    if safe {
        0.0
    } else {
        1.0
    }
}

/// Builds [`Features`] from a [`Perception`], keeping the range-rate and action history.
#[derive(Debug, Clone, Default)]
pub struct FeatureBuilder {
    prev_front_rate_mps: f32,
    prev_rear_rate_mps: f32,
    prev_action_mps: Option<f32>,
}

impl FeatureBuilder {
    /// New builder with empty history (previous range rates 0; the first step's
    /// previous action is its own action).
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the history (episode start).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Replaces the remembered action of the last step, e.g. when a controller
    /// applied a different action than the one passed to [`FeatureBuilder::process`].
    pub fn record_applied_action(&mut self, action_mps: f32) {
        self.prev_action_mps = Some(action_mps);
    }

    /// Writes this step's features. `action_mps` is the action column's value
    /// (trainer: a_t; daemon: the last applied action, then sweep the column); it
    /// becomes the previous action of the next step.
    pub fn process(&mut self, p: &Perception, ego: &EgoInput, action_mps: f32, out: &mut Features) {
        let prev_action = self.prev_action_mps.unwrap_or(action_mps);
        let f = side(
            p.front_range_m,
            p.front_range_rate_mps,
            p.front_box_length_m,
        );
        let r = side(p.rear_range_m, p.rear_range_rate_mps, p.rear_box_length_m);
        let prev_f = if f.present > 0.0 {
            self.prev_front_rate_mps
        } else {
            0.0
        };
        let prev_r = if r.present > 0.0 {
            self.prev_rear_rate_mps
        } else {
            0.0
        };
        let front_raw: [f32; NF] = [
            f.range_m,
            f.rate_mps,
            prev_f,
            ego.speed_mps,
            ego.accel_mps2,
            f.gap_minus_box_m,
            p.front_box_length_m,
            f.present,
            f.inv_ttc_1ps,
            occupied(p.front_safe),
            f.range_over_box,
            prev_action,
            action_mps,
        ];
        let rear_raw: [f32; NR] = [
            r.range_m,
            r.rate_mps,
            prev_r,
            p.rear_vehicle_speed_mps,
            ego.speed_mps,
            ego.accel_mps2,
            r.gap_minus_box_m,
            p.rear_box_length_m,
            r.present,
            r.inv_ttc_1ps,
            occupied(p.rear_safe),
            r.range_over_box,
            prev_action,
            action_mps,
        ];
        let speed_raw: [f32; NS] = [ego.speed_mps, ego.accel_mps2, prev_action, action_mps];
        FRONT_SCHEMA.normalise_into(&front_raw, &mut out.front);
        REAR_SCHEMA.normalise_into(&rear_raw, &mut out.rear);
        SPEED_SCHEMA.normalise_into(&speed_raw, &mut out.speed);
        self.prev_front_rate_mps = f.rate_mps;
        self.prev_rear_rate_mps = r.rate_mps;
        self.prev_action_mps = Some(action_mps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raw(s: &FeatureSchema, v: &[f32], name: &str) -> f32 {
        let i = s.column(name).unwrap();
        s.denormalise(i, v[i])
    }

    fn perception() -> Perception {
        Perception {
            front_range_m: Some(30.0),
            front_range_rate_mps: -5.0,
            front_box_length_m: 64.0,
            rear_box_length_m: 4.0,
            front_safe: false,
            rear_safe: true,
            ..Default::default()
        }
    }

    #[test]
    fn front_features_hand_computed() {
        let mut b = FeatureBuilder::new();
        let mut f = Features::default();
        let ego = EgoInput {
            speed_mps: 20.0,
            accel_mps2: -1.0,
        };
        b.process(&perception(), &ego, 22.0, &mut f);
        assert_eq!(
            f.front,
            [
                0.3,
                -0.25,
                0.0,
                0.5,
                -0.2,
                -0.34,
                0.64,
                1.0,
                5.0 / 30.0,
                1.0,
                30.0 / 64.0,
                0.55,
                0.55
            ]
        );
        let mut p2 = perception();
        p2.front_range_rate_mps = -4.0;
        b.process(&p2, &ego, 18.0, &mut f);
        assert_eq!(
            raw(&FRONT_SCHEMA, &f.front, "front_prev_range_rate_mps"),
            -5.0
        );
        assert_eq!(raw(&FRONT_SCHEMA, &f.front, "prev_action_mps"), 22.0);
        assert_eq!(raw(&FRONT_SCHEMA, &f.front, "action_mps"), 18.0);
        assert_eq!(f.speed, [0.5, -0.2, 0.55, 0.45]);
    }

    #[test]
    fn missing_objects_use_sentinels() {
        let mut b = FeatureBuilder::new();
        let mut f = Features::default();
        b.process(&perception(), &EgoInput::default(), 0.0, &mut f);
        b.process(
            &Perception {
                front_box_length_m: 4.0,
                rear_box_length_m: 4.0,
                ..Default::default()
            },
            &EgoInput::default(),
            0.0,
            &mut f,
        );
        assert_eq!(
            raw(&FRONT_SCHEMA, &f.front, "front_range_m"),
            MISSING_RANGE_M
        );
        assert_eq!(raw(&FRONT_SCHEMA, &f.front, "front_present"), 0.0);
        assert_eq!(
            raw(&FRONT_SCHEMA, &f.front, "front_prev_range_rate_mps"),
            0.0
        );
        assert_eq!(
            raw(&FRONT_SCHEMA, &f.front, "front_gap_minus_box_m"),
            MISSING_RANGE_M - 4.0
        );
        assert_eq!(raw(&REAR_SCHEMA, &f.rear, "rear_range_m"), MISSING_RANGE_M);
        assert_eq!(raw(&REAR_SCHEMA, &f.rear, "rear_inv_ttc_1ps"), 0.0);
        assert_eq!(
            raw(&FRONT_SCHEMA, &f.front, "front_range_over_box"),
            FEATURE_CLIP
        );
        // The occupied flag follows the point count, with or without a track.
        assert_eq!(raw(&FRONT_SCHEMA, &f.front, "front_box_occupied"), 1.0);
        assert_eq!(raw(&REAR_SCHEMA, &f.rear, "rear_box_occupied"), 1.0);
    }

    #[test]
    fn set_action_changes_only_the_action_column() {
        let mut b = FeatureBuilder::new();
        let mut f = Features::default();
        b.process(
            &perception(),
            &EgoInput {
                speed_mps: 10.0,
                accel_mps2: 0.0,
            },
            10.0,
            &mut f,
        );
        let before = f;
        f.set_action(30.0);
        for (s, a, b) in [
            (&FRONT_SCHEMA, &f.front[..], &before.front[..]),
            (&REAR_SCHEMA, &f.rear[..], &before.rear[..]),
            (&SPEED_SCHEMA, &f.speed[..], &before.speed[..]),
        ] {
            for i in 0..s.len() {
                if i == s.action_index {
                    assert_eq!(a[i], 0.75);
                } else {
                    assert_eq!(a[i], b[i], "{} column {}", s.id, s.names[i]);
                }
            }
        }
    }

    #[test]
    fn action_rows_repeat_the_base_with_each_action() {
        let base: Vec<f32> = (0..NF).map(|i| i as f32).collect();
        let mut out = vec![-1.0; 3 * NF];
        FRONT_SCHEMA.action_rows(&base, &[10.0, 20.0], &mut out);
        for (k, a) in [10.0f32, 20.0].into_iter().enumerate() {
            let row = &out[k * NF..(k + 1) * NF];
            for (i, (&got, &want)) in row.iter().zip(&base).enumerate() {
                if i == FRONT_SCHEMA.action_index {
                    assert_eq!(got, FRONT_SCHEMA.normalise_action(a));
                } else {
                    assert_eq!(got, want);
                }
            }
        }
        assert!(
            out[2 * NF..].iter().all(|&x| x == -1.0),
            "rows beyond the actions untouched"
        );
    }

    #[test]
    fn normalisation_clips_and_handles_nan() {
        assert_eq!(FRONT_SCHEMA.normalise(0, 1e6), FEATURE_CLIP);
        assert_eq!(FRONT_SCHEMA.normalise(1, -1e6), -FEATURE_CLIP);
        assert_eq!(FRONT_SCHEMA.normalise(3, f32::NAN), 0.0);
        assert_eq!(SPEED_SCHEMA.normalise_action(20.0), 0.5);
    }

    #[test]
    fn schemas_are_well_formed() {
        for s in [&FRONT_SCHEMA, &REAR_SCHEMA, &SPEED_SCHEMA] {
            assert_eq!(s.names[s.action_index], "action_mps");
            assert!(s.scale.iter().all(|&v| v > 0.0));
            let mut names: Vec<_> = s.names.to_vec();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), s.len(), "duplicate column in {}", s.id);
        }
    }
}

//! The box pass's hot loop written with AVX2 intrinsics (x86-64), 8 points per step.
//!
//! Part of [`crate::pass`]: the same per-point work as `classify_point` there, in the
//! same f32 operations in the same order (multiplies and adds, no FMA, ordered
//! comparisons so NaN fails them all), so counts, minima and keys are bit-identical to
//! the baseline build (tested in `pass`). The auto-vectorised loop spilled its two
//! dozen constants and interleaved accumulators to the stack; here the constants are
//! broadcast once per cloud into memory operands and each step keeps five accumulators
//! in registers. Tails shorter than 8 points go through the scalar `classify_point`.

use std::arch::x86_64::*;

use super::{classify_point, scan_blocks, BlockList, BlockScan, CloudCounts, Kernel, SmallKeys};

/// The kernel's constants, each broadcast to 8 lanes.
struct Consts {
    r: [__m256; 9],
    t_y: __m256,
    front_x: __m256,
    front_box_hi_x: __m256,
    front_corr_hi_x: __m256,
    rear_x: __m256,
    rear_box_lo_x: __m256,
    rear_corr_lo_x: __m256,
    box_hw: __m256,
    corr_hw: __m256,
    /// The larger of the two half widths.
    max_hw: __m256,
    z_lo: __m256,
    z_hi: __m256,
    abs_mask: __m256,
    all_ones: __m256i,
}

#[target_feature(enable = "avx2")]
fn consts(k: &Kernel) -> Consts {
    let b = _mm256_set1_ps;
    Consts {
        r: [
            b(k.r[0]),
            b(k.r[1]),
            b(k.r[2]),
            b(k.r[3]),
            b(k.r[4]),
            b(k.r[5]),
            b(k.r[6]),
            b(k.r[7]),
            b(k.r[8]),
        ],
        t_y: b(k.t[1]),
        front_x: b(k.front_x_m),
        front_box_hi_x: b(k.front_box_hi_x_m),
        front_corr_hi_x: b(k.front_corr_hi_x_m),
        rear_x: b(k.rear_x_m),
        rear_box_lo_x: b(k.rear_box_lo_x_m),
        rear_corr_lo_x: b(k.rear_corr_lo_x_m),
        box_hw: b(k.box_hw_m),
        corr_hw: b(k.corr_hw_m),
        max_hw: b(k.box_hw_m.max(k.corr_hw_m)),
        z_lo: b(k.z_lo_m),
        z_hi: b(k.z_hi_m),
        abs_mask: _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff)),
        all_ones: _mm256_set1_epi32(-1),
    }
}

/// Horizontal sum of 8 u32 lanes.
#[target_feature(enable = "avx2")]
fn hsum(v: __m256i) -> u32 {
    let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s) as u32
}

/// Horizontal unsigned minimum of 8 u32 lanes.
#[target_feature(enable = "avx2")]
fn hmin(v: __m256i) -> u32 {
    let s = _mm_min_epu32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_min_epu32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_min_epu32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s) as u32
}

/// Counts of a whole cloud, kept in lanes across its sub-blocks and summed once.
struct Counts {
    /// Per lane: 0 − (−1 per hit), i.e. hits.
    front: __m256i,
    rear: __m256i,
    /// Finite points of the 8-point steps.
    finite: __m256i,
    /// Points of the 8-point steps.
    stepped: u32,
    /// The scalar tails' counts.
    tail: CloudCounts,
}

impl Counts {
    #[target_feature(enable = "avx2")]
    fn new() -> Self {
        let zero = _mm256_setzero_si256();
        Self {
            front: zero,
            rear: zero,
            finite: zero,
            stepped: 0,
            tail: CloudCounts::default(),
        }
    }

    #[target_feature(enable = "avx2")]
    fn sum(&self) -> CloudCounts {
        CloudCounts {
            front: hsum(self.front) + self.tail.front,
            rear: hsum(self.rear) + self.tail.rear,
            bad: self.stepped - hsum(self.finite) + self.tail.bad,
        }
    }
}

/// One sub-block (at most [`super::SUB`] points): adds its counts to `n` and returns its
/// corridor minima (front, rear). With `STORE` the corridor keys of every point are
/// written to `front_keys` / `rear_keys` (at least as long as the block).
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2")]
fn scan_block<const STORE: bool>(
    c: &Consts,
    k: &Kernel,
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    n: &mut Counts,
    front_keys: &mut [u32],
    rear_keys: &mut [u32],
) -> (u32, u32) {
    let m = xs.len().min(ys.len()).min(zs.len());
    assert!(!STORE || (front_keys.len() >= m && rear_keys.len() >= m));
    let (mut front, mut rear, mut fin) = (n.front, n.rear, n.finite);
    let (mut fmin, mut rmin) = (c.all_ones, c.all_ones);
    let steps = m / 8;
    for j in 0..steps {
        let i = j * 8;
        // SAFETY: i + 8 <= m <= each slice's length.
        let (x, y, z) = unsafe {
            (
                _mm256_loadu_ps(xs.as_ptr().add(i)),
                _mm256_loadu_ps(ys.as_ptr().add(i)),
                _mm256_loadu_ps(zs.as_ptr().add(i)),
            )
        };
        // ((r0·x + r1·y) + r2·z), as classify_point's transform.
        let r = &c.r;
        let vx = _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(r[0], x), _mm256_mul_ps(r[1], y)),
            _mm256_mul_ps(r[2], z),
        );
        let vy = _mm256_add_ps(
            _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(r[3], x), _mm256_mul_ps(r[4], y)),
                _mm256_mul_ps(r[5], z),
            ),
            c.t_y,
        );
        let vz = _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(r[6], x), _mm256_mul_ps(r[7], y)),
            _mm256_mul_ps(r[8], z),
        );
        // Finite in all three ⟺ (vx − vx) + (vy − vy) + (vz − vz) == 0: v − v is +0
        // for finite v and NaN for ±∞ or NaN, and NaN fails the ordered equality.
        let finite = _mm256_cmp_ps::<_CMP_EQ_OQ>(
            _mm256_add_ps(
                _mm256_add_ps(_mm256_sub_ps(vx, vx), _mm256_sub_ps(vy, vy)),
                _mm256_sub_ps(vz, vz),
            ),
            _mm256_setzero_ps(),
        );
        fin = _mm256_sub_epi32(fin, _mm256_castps_si256(finite));
        let z_in = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(vz, c.z_lo),
            _mm256_cmp_ps::<_CMP_LE_OQ>(vz, c.z_hi),
        );
        let ay = _mm256_and_ps(vy, c.abs_mask);
        // Every box and corridor lies within |y| ≤ max_hw and the shared z range: a step
        // with no point there adds no count and only u32::MAX keys.
        let near = _mm256_and_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(ay, c.max_hw), z_in);
        if _mm256_testz_ps(near, near) != 0 {
            if STORE {
                // SAFETY: i + 8 <= m <= both key slices' lengths (asserted above).
                unsafe {
                    _mm256_storeu_si256(front_keys.as_mut_ptr().add(i).cast(), c.all_ones);
                    _mm256_storeu_si256(rear_keys.as_mut_ptr().add(i).cast(), c.all_ones);
                }
            }
            continue;
        }
        let box_yz = _mm256_and_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(ay, c.box_hw), z_in);
        let corr_yz = _mm256_and_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(ay, c.corr_hw), z_in);
        let ahead = _mm256_cmp_ps::<_CMP_GE_OQ>(vx, c.front_x);
        let behind = _mm256_cmp_ps::<_CMP_LE_OQ>(vx, c.rear_x);
        let in_front = _mm256_and_ps(
            _mm256_and_ps(ahead, _mm256_cmp_ps::<_CMP_LE_OQ>(vx, c.front_box_hi_x)),
            box_yz,
        );
        let in_rear = _mm256_and_ps(
            _mm256_and_ps(behind, _mm256_cmp_ps::<_CMP_GE_OQ>(vx, c.rear_box_lo_x)),
            box_yz,
        );
        let fm = _mm256_and_ps(
            _mm256_and_ps(ahead, _mm256_cmp_ps::<_CMP_LE_OQ>(vx, c.front_corr_hi_x)),
            corr_yz,
        );
        let rm = _mm256_and_ps(
            _mm256_and_ps(behind, _mm256_cmp_ps::<_CMP_GE_OQ>(vx, c.rear_corr_lo_x)),
            corr_yz,
        );
        front = _mm256_sub_epi32(front, _mm256_castps_si256(in_front));
        rear = _mm256_sub_epi32(rear, _mm256_castps_si256(in_rear));
        // Key = range bits inside the corridor, u32::MAX outside; `+ 0` makes a −0
        // range +0, as `Kernel::front_range_m` does.
        let zero = _mm256_setzero_ps();
        let fkey = _mm256_blendv_epi8(
            c.all_ones,
            _mm256_castps_si256(_mm256_add_ps(_mm256_sub_ps(vx, c.front_x), zero)),
            _mm256_castps_si256(fm),
        );
        let rkey = _mm256_blendv_epi8(
            c.all_ones,
            _mm256_castps_si256(_mm256_add_ps(_mm256_sub_ps(c.rear_x, vx), zero)),
            _mm256_castps_si256(rm),
        );
        fmin = _mm256_min_epu32(fmin, fkey);
        rmin = _mm256_min_epu32(rmin, rkey);
        if STORE {
            // SAFETY: i + 8 <= m <= both key slices' lengths (asserted above).
            unsafe {
                _mm256_storeu_si256(front_keys.as_mut_ptr().add(i).cast(), fkey);
                _mm256_storeu_si256(rear_keys.as_mut_ptr().add(i).cast(), rkey);
            }
        }
    }
    let done = steps * 8;
    (n.front, n.rear, n.finite) = (front, rear, fin);
    n.stepped += done as u32;
    let (mut front_min, mut rear_min) = (hmin(fmin), hmin(rmin));
    for i in done..m {
        let h = classify_point(k, xs[i], ys[i], zs[i]);
        n.tail.front += h.front;
        n.tail.rear += h.rear;
        n.tail.bad += h.bad;
        front_min = front_min.min(h.front_key);
        rear_min = rear_min.min(h.rear_key);
        if STORE {
            front_keys[i] = h.front_key;
            rear_keys[i] = h.rear_key;
        }
    }
    (front_min, rear_min)
}

/// The cloud scan of [`super::scan_cloud`] on AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn scan_cloud(
    k: &Kernel,
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    limits: (u32, u32),
    blocks: (&mut BlockList, &mut BlockList),
) -> CloudCounts {
    let c = consts(k);
    let mut n = Counts::new();
    // The closure inherits this function's target features. Its counts are zero: they
    // are kept in `n` and summed once below.
    scan_blocks(xs, ys, zs, limits, blocks, |bx, by, bz| {
        let (front_min, rear_min) =
            scan_block::<false>(&c, k, bx, by, bz, &mut n, &mut [], &mut []);
        BlockScan {
            counts: CloudCounts::default(),
            front_min,
            rear_min,
        }
    });
    n.sum()
}

/// The small-cloud scan of [`super::scan_small`] on AVX2 (at most [`super::SUB`] points).
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn scan_small(
    k: &Kernel,
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    keys: &mut SmallKeys,
) -> CloudCounts {
    let c = consts(k);
    let mut n = Counts::new();
    scan_block::<true>(&c, k, xs, ys, zs, &mut n, &mut keys.front, &mut keys.rear);
    n.sum()
}

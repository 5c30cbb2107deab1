//! One affine layer of [`crate::mlp::Mlp`] over a block of samples: `Y = W·X + b` (then ReLU for
//! a hidden layer), W and the samples column-major, as register tiles of up to 16 outputs × 4
//! samples. Each output is its products summed in input order with fused multiply-adds from 0,
//! then the bias: the order of ONNX Runtime's MLAS kernels (the two agree to about 1e-7), and
//! the same bits at every batch size and in every build (x86-64 with AVX and FMA runs `fma`'s
//! intrinsics; elsewhere `f32::mul_add`, which is fused too, in software where the CPU has no
//! FMA).

/// A layer's parameters, laid out for [`affine`].
#[derive(Debug, Clone)]
pub(super) struct PaddedLayer {
    /// Inputs per sample.
    pub in_dim: usize,
    /// Outputs per sample.
    pub out_dim: usize,
    /// `out_dim` rounded up to a multiple of [`ROW_STEP`]: rows of the weight columns and of
    /// each sample's outputs.
    pub rows: usize,
    /// Column-major `[rows, in_dim]`; the rows past `out_dim` are 0.
    pub weight: Vec<f32>,
    /// `[rows]`; 0 past `out_dim`.
    pub bias: Vec<f32>,
}

/// Output rows are padded to a multiple of this (the narrowest tile).
pub(super) const ROW_STEP: usize = 8;
/// Samples of one tile.
const COLS: usize = 4;

#[cfg(target_arch = "x86_64")]
mod fma;

impl PaddedLayer {
    /// From a row-major `[out_dim, in_dim]` weight and its bias (sizes checked by the caller).
    pub fn new(in_dim: usize, out_dim: usize, weight_row_major: &[f32], bias: &[f32]) -> Self {
        let rows = out_dim.div_ceil(ROW_STEP) * ROW_STEP;
        let mut weight = vec![0.0; rows * in_dim];
        for (k, col) in weight.chunks_exact_mut(rows).enumerate() {
            for (i, w) in col[..out_dim].iter_mut().enumerate() {
                *w = weight_row_major[i * in_dim + k];
            }
        }
        let mut padded_bias = vec![0.0; rows];
        padded_bias[..out_dim].copy_from_slice(bias);
        Self {
            in_dim,
            out_dim,
            rows,
            weight,
            bias: padded_bias,
        }
    }
}

/// `y[:, j] = W·x[:, j] + b` for the `cols` samples of `x` (sample `j` is
/// `x[j * ldx..][..in_dim]`), with ReLU (NaN kept) when `relu`; `y` holds `rows` values per
/// sample.
///
/// # Panics
/// If `x` or `y` is shorter than `cols` samples.
pub(super) fn affine(
    l: &PaddedLayer,
    x: &[f32],
    ldx: usize,
    cols: usize,
    y: &mut [f32],
    relu: bool,
) {
    assert!(ldx >= l.in_dim && l.rows.is_multiple_of(ROW_STEP));
    assert!(cols == 0 || (x.len() >= (cols - 1) * ldx + l.in_dim && y.len() >= cols * l.rows));
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: AVX and FMA support were just detected; the sizes were checked above.
            unsafe { tiles::<fma::Fma>(l, x, ldx, cols, y, relu) };
            return;
        }
    }
    // SAFETY: the portable build needs no CPU feature; the sizes were checked above.
    unsafe { tiles::<Portable>(l, x, ldx, cols, y, relu) };
}

/// One build of the register tiles.
trait Tiles {
    /// Output rows `i..i + 8 V` of samples `j..j + C` (`xs[c]` the inputs of sample `j + c`),
    /// kept in registers over the whole input, stored into `y`.
    ///
    /// # Safety
    /// The CPU has the build's features; rows `i..i + 8 V` are within `l.rows`; each `xs[c]`
    /// holds `l.in_dim` inputs; `y` holds samples `j..j + C` of `l.rows` values.
    unsafe fn tile<const C: usize, const V: usize>(
        l: &PaddedLayer,
        xs: &[&[f32]; C],
        i: usize,
        j: usize,
        y: &mut [f32],
        relu: bool,
    );
}

/// Every tile of a layer: the samples by fours (then the rest), the rows by sixteens (then an
/// eight).
///
/// # Safety
/// The CPU has `T`'s features, and the sizes hold that [`affine`] asserts.
unsafe fn tiles<T: Tiles>(
    l: &PaddedLayer,
    x: &[f32],
    ldx: usize,
    cols: usize,
    y: &mut [f32],
    relu: bool,
) {
    let mut j = 0;
    while j < cols {
        // SAFETY: samples j..j + C are among the `cols` the caller's sizes cover.
        unsafe {
            match cols - j {
                1 => columns::<T, 1>(l, x, ldx, j, y, relu),
                2 => columns::<T, 2>(l, x, ldx, j, y, relu),
                3 => columns::<T, 3>(l, x, ldx, j, y, relu),
                _ => columns::<T, COLS>(l, x, ldx, j, y, relu),
            }
        }
        j += COLS.min(cols - j);
    }
}

/// All output rows of samples `j..j + C`.
///
/// # Safety
/// As [`tiles`], with samples `j..j + C` among its `cols`.
unsafe fn columns<T: Tiles, const C: usize>(
    l: &PaddedLayer,
    x: &[f32],
    ldx: usize,
    j: usize,
    y: &mut [f32],
    relu: bool,
) {
    let xs: [&[f32]; C] = std::array::from_fn(|c| &x[(j + c) * ldx..][..l.in_dim]);
    let mut i = 0;
    while i + 2 * ROW_STEP <= l.rows {
        // SAFETY: rows i..i + 16 are within `l.rows`; the rest is the caller's.
        unsafe { T::tile::<C, 2>(l, &xs, i, j, y, relu) };
        i += 2 * ROW_STEP;
    }
    if i < l.rows {
        // SAFETY: `l.rows` is a multiple of 8, so rows i..i + 8 are within it.
        unsafe { T::tile::<C, 1>(l, &xs, i, j, y, relu) };
    }
}

/// The portable build: `f32::mul_add` on 8-lane arrays.
struct Portable;

impl Tiles for Portable {
    unsafe fn tile<const C: usize, const V: usize>(
        l: &PaddedLayer,
        xs: &[&[f32]; C],
        i: usize,
        j: usize,
        y: &mut [f32],
        relu: bool,
    ) {
        let rows = i..i + ROW_STEP * V;
        let mut acc = [[[0.0f32; ROW_STEP]; V]; C];
        for (k, col) in l.weight.chunks_exact(l.rows).enumerate() {
            let w = &col[rows.clone()];
            for (a, xc) in acc.iter_mut().zip(xs) {
                let v = xc[k];
                for (lanes, wl) in a.iter_mut().zip(w.chunks_exact(ROW_STEP)) {
                    for (s, wr) in lanes.iter_mut().zip(wl) {
                        *s = wr.mul_add(v, *s);
                    }
                }
            }
        }
        let bias = &l.bias[rows];
        for (c, a) in acc.iter().enumerate() {
            let out = &mut y[(j + c) * l.rows + i..][..ROW_STEP * V];
            for ((o, s), b) in out.iter_mut().zip(a.iter().flatten()).zip(bias) {
                let s = *s + *b;
                // `s < 0` rather than `max`: a NaN stays NaN (see `Mlp::forward`).
                *o = if relu && s < 0.0 { 0.0 } else { s };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dispatched_build_gives_the_bits_of_the_baseline_build() {
        // 37 inputs, 27 outputs (padded to 32 rows: two 16-row tiles), 11 samples (two
        // 4-sample tiles and a 3-sample one); the 8-row tile is in `Mlp`'s tests (20 → 24 rows).
        let (n_in, n_out, cols) = (37, 27, 11);
        let mut s = 9u32;
        let mut next = || {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        let w: Vec<f32> = (0..n_in * n_out).map(|_| next()).collect();
        let b: Vec<f32> = (0..n_out).map(|_| next()).collect();
        let l = PaddedLayer::new(n_in, n_out, &w, &b);
        assert_eq!(l.rows, 32);
        let ldx = n_in + 2;
        let x: Vec<f32> = (0..cols * ldx).map(|_| 4.0 * next()).collect();
        for relu in [false, true] {
            let (mut fast, mut base) = (vec![0.0; cols * l.rows], vec![1.0; cols * l.rows]);
            affine(&l, &x, ldx, cols, &mut fast, relu);
            // SAFETY: the portable build needs no CPU feature; the sizes are the test's own.
            unsafe { tiles::<Portable>(&l, &x, ldx, cols, &mut base, relu) };
            assert!(fast
                .iter()
                .zip(&base)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            // Row 5 of sample 7 is its plain sum.
            let mut want = 0.0f32;
            for k in 0..n_in {
                want = w[5 * n_in + k].mul_add(x[7 * ldx + k], want);
            }
            let want = want + b[5];
            let want = if relu && want < 0.0 { 0.0 } else { want };
            assert_eq!(base[7 * l.rows + 5].to_bits(), want.to_bits());
            // Padded rows hold the bias 0 plus zero products.
            assert!(base[7 * l.rows + n_out..8 * l.rows]
                .iter()
                .all(|v| *v == 0.0));
        }
    }
}

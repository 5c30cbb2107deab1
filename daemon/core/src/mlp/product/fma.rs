//! The register tile of `product` written with AVX and FMA intrinsics (x86-64): 8 outputs per
//! vector, up to 2 vectors × 4 samples of accumulators kept in registers over the whole input.
//! The same operations in the same order as the portable tile (a fused multiply-add per product
//! from 0, then the bias, ReLU by an ordered `< 0` so NaN stays), so the same bits.

use std::arch::x86_64::*;

use super::{PaddedLayer, Tiles};

/// The AVX + FMA build.
pub(in crate::mlp) struct Fma;

impl Tiles for Fma {
    #[inline]
    #[target_feature(enable = "avx,fma")]
    unsafe fn tile<const C: usize, const V: usize>(
        l: &PaddedLayer,
        xs: &[&[f32]; C],
        i: usize,
        j: usize,
        y: &mut [f32],
        relu: bool,
    ) {
        let rows = l.rows;
        let w = l.weight.as_ptr();
        let mut acc = [[_mm256_setzero_ps(); V]; C];
        for k in 0..l.in_dim {
            // SAFETY: column k of the weights has `rows` values and i + 8 V <= rows; each
            // sample has `in_dim` inputs (the trait's contract).
            unsafe {
                let col = w.add(k * rows + i);
                let wv: [__m256; V] = std::array::from_fn(|v| _mm256_loadu_ps(col.add(8 * v)));
                for (a, xc) in acc.iter_mut().zip(xs) {
                    let xv = _mm256_set1_ps(*xc.get_unchecked(k));
                    for (s, wr) in a.iter_mut().zip(&wv) {
                        *s = _mm256_fmadd_ps(*wr, xv, *s);
                    }
                }
            }
        }
        let zero = _mm256_setzero_ps();
        for (c, a) in acc.iter().enumerate() {
            let out = &mut y[(j + c) * rows + i..][..8 * V];
            for (v, s) in a.iter().enumerate() {
                // SAFETY: the bias has `rows` values and i + 8 V <= rows; `out` has 8 V values.
                unsafe {
                    let b = _mm256_loadu_ps(l.bias.as_ptr().add(i + 8 * v));
                    let mut s = _mm256_add_ps(*s, b);
                    if relu {
                        // Ordered `<`: false for NaN, which stays; -0 stays too, as in the
                        // portable `s < 0.0`.
                        let negative = _mm256_cmp_ps::<_CMP_LT_OQ>(s, zero);
                        s = _mm256_andnot_ps(negative, s);
                    }
                    _mm256_storeu_ps(out.as_mut_ptr().add(8 * v), s);
                }
            }
        }
    }
}

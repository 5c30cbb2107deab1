//! The stage bench's reference for the native pass: the same network as one nalgebra `gemv` per
//! layer and row (the daemon's native pass before it ran a batch as one matrix product per
//! layer), timed beside it so that the batched pass is seen not to lose at batch 1.

use gvf_core::mlp::LayerWeights;
use nalgebra::{DMatrix, DVector};

/// One `gemv` per layer and row, on two scratch vectors allocated up front.
pub struct GemvRows {
    /// `[out, in]` column-major weights and `[out]` biases.
    layers: Vec<(DMatrix<f32>, Vec<f32>)>,
    a: DVector<f32>,
    b: DVector<f32>,
}

impl GemvRows {
    /// The network of `layers` (already checked to chain by `gvf_core::mlp::Mlp::new`).
    pub fn new(layers: &[LayerWeights]) -> Self {
        let width = layers
            .iter()
            .map(|l| l.out_dim.max(l.in_dim))
            .max()
            .unwrap_or(1);
        Self {
            layers: layers
                .iter()
                .map(|l| {
                    let w = DMatrix::from_row_slice(l.out_dim, l.in_dim, &l.weight);
                    (w, l.bias.clone())
                })
                .collect(),
            a: DVector::zeros(width),
            b: DVector::zeros(width),
        }
    }

    /// Forward `rows` rows of `input` (`[rows, F]`) into `out` (`[rows, H]`), row by row.
    pub fn forward(&mut self, input: &[f32], rows: usize, out: &mut [f32]) {
        let f = self.layers[0].0.ncols();
        let h = self.layers[self.layers.len() - 1].0.nrows();
        let last = self.layers.len() - 1;
        let Self { layers, a, b } = self;
        for r in 0..rows {
            a.as_mut_slice()[..f].copy_from_slice(&input[r * f..(r + 1) * f]);
            for (k, (w, bias)) in layers.iter().enumerate() {
                let (n_in, n_out) = (w.ncols(), w.nrows());
                {
                    let x = a.rows(0, n_in);
                    let mut y = b.rows_mut(0, n_out);
                    y.copy_from_slice(bias);
                    y.gemv(1.0, w, &x, 1.0);
                }
                for s in &mut b.as_mut_slice()[..n_out] {
                    *s = if k == last {
                        1.0 / (1.0 + (-*s).exp())
                    } else if *s < 0.0 {
                        0.0
                    } else {
                        *s
                    };
                }
                std::mem::swap(a, b);
            }
            out[r * h..(r + 1) * h].copy_from_slice(&a.as_slice()[..h]);
        }
    }
}

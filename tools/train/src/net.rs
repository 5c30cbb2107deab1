//! The GVF network: a ReLU MLP `F -> hidden... -> H` with a sigmoid head (one output per gamma),
//! seeded initialisation from a `StdRng`, plain-`f32` weight access for export and import.

use candle_core::{DType, Device, Tensor, Var};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::error::{Result, TrainError};

/// Layer sizes of the MLP.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MlpSpec {
    /// Number of input features F.
    pub inputs: usize,
    /// Hidden layer widths (ReLU after each).
    pub hidden: Vec<usize>,
    /// Number of outputs H (one per gamma; sigmoid).
    pub outputs: usize,
}

impl MlpSpec {
    /// `(in, out)` of every affine layer, input to output.
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        let mut dims = Vec::with_capacity(self.hidden.len() + 1);
        let mut prev = self.inputs;
        for &h in self.hidden.iter().chain(std::iter::once(&self.outputs)) {
            dims.push((prev, h));
            prev = h;
        }
        dims
    }

    /// Total number of parameters.
    pub fn num_params(&self) -> usize {
        self.layer_dims().iter().map(|(i, o)| i * o + o).sum()
    }
}

/// One affine layer's parameters as plain numbers (shared with the daemon's forward pass).
pub use gvf_core::mlp::LayerWeights;

/// The trainable network (candle variables on the CPU).
pub struct GvfNet {
    spec: MlpSpec,
    layers: Vec<(Var, Var)>,
}

impl GvfNet {
    /// He-normal weights for the ReLU layers, a narrower normal for the head, zero biases;
    /// all drawn from `StdRng::seed_from_u64(seed)` so that a seed fixes the network.
    pub fn new_seeded(spec: MlpSpec, seed: u64) -> Result<Self> {
        if spec.inputs == 0 || spec.outputs == 0 || spec.hidden.contains(&0) {
            return Err(TrainError::Config(format!("empty layer in {spec:?}")));
        }
        let mut rng = StdRng::seed_from_u64(seed);
        let dims = spec.layer_dims();
        let last = dims.len() - 1;
        let mut weights = Vec::with_capacity(dims.len());
        for (k, &(i, o)) in dims.iter().enumerate() {
            let std = if k == last {
                (1.0 / i as f32).sqrt()
            } else {
                (2.0 / i as f32).sqrt()
            };
            let normal = Normal::new(0.0f32, std)
                .map_err(|e| TrainError::Config(format!("init std {std}: {e}")))?;
            let weight: Vec<f32> = (0..i * o).map(|_| normal.sample(&mut rng)).collect();
            weights.push(LayerWeights {
                in_dim: i,
                out_dim: o,
                weight,
                bias: vec![0.0; o],
            });
        }
        Self::from_weights(&weights)
    }

    /// Build a network from plain weights (e.g. read back from an ONNX file).
    pub fn from_weights(weights: &[LayerWeights]) -> Result<Self> {
        let first = weights
            .first()
            .ok_or_else(|| TrainError::Shape("no layers".into()))?;
        let mut hidden = Vec::new();
        let mut prev = first.in_dim;
        let mut layers = Vec::with_capacity(weights.len());
        for (k, lw) in weights.iter().enumerate() {
            if lw.in_dim != prev
                || lw.weight.len() != lw.in_dim * lw.out_dim
                || lw.bias.len() != lw.out_dim
            {
                return Err(TrainError::Shape(format!(
                    "layer {k}: in {} (expected {prev}), weight {} values for [{}, {}], bias {}",
                    lw.in_dim,
                    lw.weight.len(),
                    lw.out_dim,
                    lw.in_dim,
                    lw.bias.len()
                )));
            }
            if k + 1 < weights.len() {
                hidden.push(lw.out_dim);
            }
            prev = lw.out_dim;
            let w = Var::from_vec(lw.weight.clone(), (lw.out_dim, lw.in_dim), &Device::Cpu)?;
            let b = Var::from_vec(lw.bias.clone(), lw.out_dim, &Device::Cpu)?;
            layers.push((w, b));
        }
        let spec = MlpSpec {
            inputs: first.in_dim,
            hidden,
            outputs: prev,
        };
        Ok(GvfNet { spec, layers })
    }

    /// The layer sizes.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// All trainable variables (for the optimiser).
    pub fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }

    /// The parameters as tensors (a snapshot that shares storage until the variables change).
    pub fn params(&self) -> Vec<(Tensor, Tensor)> {
        self.layers
            .iter()
            .map(|(w, b)| (w.as_tensor().clone(), b.as_tensor().clone()))
            .collect()
    }

    /// Forward pass `[N, F] -> [N, H]` in `[0, 1]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let params: Vec<(&Tensor, &Tensor)> = self
            .layers
            .iter()
            .map(|(w, b)| (w.as_tensor(), b.as_tensor()))
            .collect();
        forward_params(&params, x)
    }

    /// Predictions for `n` rows of `spec().inputs` features each (row-major).
    pub fn predict(&self, rows: &[f32]) -> Result<Vec<f32>> {
        let f = self.spec.inputs;
        if !rows.len().is_multiple_of(f) {
            return Err(TrainError::Shape(format!(
                "{} values are not rows of {f} features",
                rows.len()
            )));
        }
        let x = Tensor::from_slice(rows, (rows.len() / f, f), &Device::Cpu)?;
        Ok(self.forward(&x)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// The parameters as plain numbers.
    pub fn weights(&self) -> Result<Vec<LayerWeights>> {
        self.layers
            .iter()
            .map(|(w, b)| {
                let (out_dim, in_dim) = w.dims2()?;
                Ok(LayerWeights {
                    in_dim,
                    out_dim,
                    weight: w.flatten_all()?.to_vec1::<f32>()?,
                    bias: b.to_vec1::<f32>()?,
                })
            })
            .collect()
    }

    /// Overwrite every parameter with `tau * other + (1 - tau) * self` (Polyak averaging;
    /// `tau = 1` copies).
    pub fn blend_from(&self, other: &GvfNet, tau: f64) -> Result<()> {
        if self.spec != other.spec {
            return Err(TrainError::Shape("blend between different networks".into()));
        }
        for ((w, b), (ow, ob)) in self.layers.iter().zip(other.layers.iter()) {
            for (dst, src) in [(w, ow), (b, ob)] {
                let mixed = if tau >= 1.0 {
                    src.as_tensor().copy()?
                } else {
                    ((src.as_tensor() * tau)? + (dst.as_tensor() * (1.0 - tau))?)?
                };
                dst.set(&mixed.detach())?;
            }
        }
        Ok(())
    }
}

/// Forward pass with explicit parameters: ReLU between layers, sigmoid at the end.
pub fn forward_params(params: &[(&Tensor, &Tensor)], x: &Tensor) -> Result<Tensor> {
    let mut h = x.to_dtype(DType::F32)?;
    let last = params.len().saturating_sub(1);
    for (k, (w, b)) in params.iter().enumerate() {
        h = h.matmul(&w.t()?)?.broadcast_add(b)?;
        h = if k == last {
            candle_nn::ops::sigmoid(&h)?
        } else {
            h.relu()?
        };
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> MlpSpec {
        MlpSpec {
            inputs: 5,
            hidden: vec![8, 8],
            outputs: 3,
        }
    }

    #[test]
    fn seeded_init_is_reproducible_and_seed_dependent() {
        let a = GvfNet::new_seeded(spec(), 7).unwrap().weights().unwrap();
        let b = GvfNet::new_seeded(spec(), 7).unwrap().weights().unwrap();
        let c = GvfNet::new_seeded(spec(), 8).unwrap().weights().unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(spec().num_params(), 5 * 8 + 8 + 8 * 8 + 8 + 8 * 3 + 3);
    }

    #[test]
    fn forward_matches_a_hand_computation_and_stays_in_unit_interval() {
        let net = GvfNet::new_seeded(spec(), 3).unwrap();
        let ws = net.weights().unwrap();
        let x = [0.3f32, -1.2, 2.0, 0.0, 5.0];
        let mut h = x.to_vec();
        for (k, lw) in ws.iter().enumerate() {
            let mut out = lw.bias.clone();
            for (o, v) in out.iter_mut().enumerate() {
                let row = &lw.weight[o * lw.in_dim..(o + 1) * lw.in_dim];
                *v += row.iter().zip(&h).map(|(w, x)| w * x).sum::<f32>();
            }
            h = if k + 1 == ws.len() {
                out.iter().map(|v| 1.0 / (1.0 + (-v).exp())).collect()
            } else {
                out.iter().map(|v| v.max(0.0)).collect()
            };
        }
        let got = net.predict(&x).unwrap();
        assert_eq!(got.len(), 3);
        for (g, e) in got.iter().zip(&h) {
            assert!((g - e).abs() < 1e-6, "{g} vs {e}");
            assert!((0.0..=1.0).contains(g));
        }
    }

    #[test]
    fn from_weights_round_trips_and_rejects_bad_shapes() {
        let net = GvfNet::new_seeded(spec(), 1).unwrap();
        let ws = net.weights().unwrap();
        let back = GvfNet::from_weights(&ws).unwrap();
        assert_eq!(back.spec(), &spec());
        assert_eq!(back.weights().unwrap(), ws);
        let mut bad = ws.clone();
        bad[1].in_dim = 7;
        assert!(GvfNet::from_weights(&bad).is_err());
    }

    #[test]
    fn blend_moves_towards_the_source() {
        let a = GvfNet::new_seeded(spec(), 1).unwrap();
        let b = GvfNet::new_seeded(spec(), 2).unwrap();
        let wa = a.weights().unwrap()[0].weight[0];
        let wb = b.weights().unwrap()[0].weight[0];
        a.blend_from(&b, 0.25).unwrap();
        let got = a.weights().unwrap()[0].weight[0];
        assert!((got - (0.25 * wb + 0.75 * wa)).abs() < 1e-6);
        a.blend_from(&b, 1.0).unwrap();
        assert_eq!(a.weights().unwrap(), b.weights().unwrap());
    }
}

//! The GVF network's forward pass in Rust (nalgebra), and its weights read from the shipped ONNX
//! graph (`Gemm(transB=1)` + `Relu` per hidden layer, `Gemm` + `Sigmoid` head, as
//! `gvf_train`'s exporter writes it).
//!
//! The daemon's `native` inference engine runs this instead of an ONNX Runtime session (after
//! checking at load that both give the same predictions); the benchmarks time it as the floor
//! of a batch-1 inference; the trainer reads its exported files back through
//! [`layers_from_onnx`]. [`Mlp::forward`] uses only buffers allocated in [`Mlp::new`]; each
//! layer is one nalgebra `gemv` (column-major weights, so the products run as vectorised
//! column updates rather than one sequential dot-product chain per output).

use std::collections::HashMap;

use nalgebra::{DMatrix, DVector};

use onnx_protobuf::{Message, ModelProto, TensorProto};

use crate::model_card::{INPUT_NAME, OUTPUT_NAME};

/// One affine layer's parameters as plain numbers: `weight` is row-major `[out, in]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerWeights {
    /// Input width.
    pub in_dim: usize,
    /// Output width.
    pub out_dim: usize,
    /// Row-major `[out_dim, in_dim]` (as `Gemm` with `transB = 1` expects).
    pub weight: Vec<f32>,
    /// `[out_dim]`.
    pub bias: Vec<f32>,
}

/// Weights that are not a GVF network this crate can run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MlpError {
    /// The bytes are not an ONNX model.
    #[error("not an ONNX model: {0}")]
    Decode(String),
    /// The graph is not the exporter's MLP, or its layers do not chain.
    #[error("unsupported graph: {0}")]
    Unsupported(String),
}

fn unsupported(msg: impl Into<String>) -> MlpError {
    MlpError::Unsupported(msg.into())
}

/// One layer as [`Mlp::forward`] runs it.
#[derive(Debug, Clone)]
struct Layer {
    /// `[out, in]` weights as a (column-major) nalgebra matrix.
    weight: DMatrix<f32>,
    /// `[out]`.
    bias: Vec<f32>,
}

/// A ReLU MLP with a sigmoid head, with its two scratch vectors allocated up front.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Layer>,
    a: DVector<f32>,
    b: DVector<f32>,
}

impl Mlp {
    /// Checks that there is at least one layer, that every layer's arrays have its sizes and that
    /// each layer's input is the previous layer's output.
    pub fn new(layers: Vec<LayerWeights>) -> Result<Self, MlpError> {
        if layers.is_empty() {
            return Err(unsupported("no layers"));
        }
        for (k, l) in layers.iter().enumerate() {
            if l.in_dim == 0 || l.out_dim == 0 {
                return Err(unsupported(format!("layer {k} has a zero dimension")));
            }
            if l.in_dim.checked_mul(l.out_dim) != Some(l.weight.len()) || l.bias.len() != l.out_dim
            {
                return Err(unsupported(format!(
                    "layer {k}: {} weights and {} biases for [{}, {}]",
                    l.weight.len(),
                    l.bias.len(),
                    l.out_dim,
                    l.in_dim
                )));
            }
            if k > 0 && layers[k - 1].out_dim != l.in_dim {
                return Err(unsupported(format!(
                    "layer {k} takes {} inputs, layer {} gives {}",
                    l.in_dim,
                    k - 1,
                    layers[k - 1].out_dim
                )));
            }
        }
        let width = layers
            .iter()
            .map(|l| l.out_dim.max(l.in_dim))
            .max()
            .unwrap_or(1);
        let layers = layers
            .into_iter()
            .map(|l| Layer {
                weight: DMatrix::from_row_slice(l.out_dim, l.in_dim, &l.weight),
                bias: l.bias,
            })
            .collect();
        Ok(Self {
            layers,
            a: DVector::zeros(width),
            b: DVector::zeros(width),
        })
    }

    /// Input width F.
    pub fn inputs(&self) -> usize {
        self.layers[0].weight.ncols()
    }

    /// Output width H.
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].weight.nrows()
    }

    /// Forward `rows` rows of `input` (row-major `[rows, F]`) into `out` (`[rows, H]`).
    ///
    /// # Panics
    /// If `input` or `out` is shorter than `rows` rows.
    pub fn forward(&mut self, input: &[f32], rows: usize, out: &mut [f32]) {
        let f = self.inputs();
        let h = self.outputs();
        assert!(input.len() >= rows * f && out.len() >= rows * h);
        let last = self.layers.len() - 1;
        let Self { layers, a, b } = self;
        for r in 0..rows {
            a.as_mut_slice()[..f].copy_from_slice(&input[r * f..(r + 1) * f]);
            for (k, l) in layers.iter().enumerate() {
                let (n_in, n_out) = (l.weight.ncols(), l.weight.nrows());
                {
                    let x = a.rows(0, n_in);
                    let mut y = b.rows_mut(0, n_out);
                    y.copy_from_slice(&l.bias);
                    // y = W·x + bias. With β = 1 a NaN in x or in y reaches y (nalgebra skips
                    // the old y only for β = 0).
                    y.gemv(1.0, &l.weight, &x, 1.0);
                }
                for s in &mut b.as_mut_slice()[..n_out] {
                    // `s < 0` rather than `max`: a NaN input stays NaN through every layer, so
                    // the caller sees a non-finite prediction instead of a made-up one. (The
                    // daemon's features never hold NaN: normalisation maps non-finite values
                    // to 0. Both engines are tested to carry a NaN input to the output.)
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

/// `TensorProto.DataType.FLOAT`.
const ONNX_FLOAT: i32 = 1;

/// An initializer's values: float32 only, from exactly one of `float_data` and `raw_data`, and
/// as many as its dims say.
fn floats(t: &TensorProto) -> Result<Vec<f32>, MlpError> {
    if t.data_type != ONNX_FLOAT {
        return Err(unsupported(format!(
            "initializer {} has data type {}, not float",
            t.name, t.data_type
        )));
    }
    let want = t
        .dims
        .iter()
        .try_fold(1usize, |n, &d| {
            usize::try_from(d).ok().and_then(|d| n.checked_mul(d))
        })
        .ok_or_else(|| unsupported(format!("initializer {} has dims {:?}", t.name, t.dims)))?;
    let values = match (t.float_data.is_empty(), t.raw_data.is_empty()) {
        (false, false) => {
            return Err(unsupported(format!(
                "initializer {} has both float_data and raw_data",
                t.name
            )))
        }
        (false, true) => t.float_data.clone(),
        _ => raw_floats(t)?,
    };
    if values.len() != want {
        return Err(unsupported(format!(
            "initializer {} has {} values for dims {:?}",
            t.name,
            values.len(),
            t.dims
        )));
    }
    Ok(values)
}

fn raw_floats(t: &TensorProto) -> Result<Vec<f32>, MlpError> {
    if !t.raw_data.len().is_multiple_of(4) {
        return Err(unsupported(format!(
            "initializer {} has {} raw bytes",
            t.name,
            t.raw_data.len()
        )));
    }
    Ok(t.raw_data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

/// Parse ONNX bytes into layer weights (input to output). Anything but the exporter's chain
/// `features → (Gemm, Relu)* → Gemm → Sigmoid → predictions` is refused.
pub fn layers_from_onnx(bytes: &[u8]) -> Result<Vec<LayerWeights>, MlpError> {
    let model = ModelProto::parse_from_bytes(bytes).map_err(|e| MlpError::Decode(e.to_string()))?;
    let graph = model
        .graph
        .as_ref()
        .ok_or_else(|| unsupported("no graph"))?;
    let inits: HashMap<&str, &TensorProto> = graph
        .initializer
        .iter()
        .map(|t| (t.name.as_str(), t))
        .collect();
    let mut layers = Vec::new();
    let mut current = INPUT_NAME.to_string();
    let mut nodes = graph.node.iter();
    loop {
        let Some(gemm) = nodes.next() else {
            return Err(unsupported("graph ends before a Sigmoid"));
        };
        if gemm.op_type != "Gemm"
            || gemm.input.len() != 3
            || gemm.output.len() != 1
            || gemm.input[0] != current
        {
            return Err(unsupported(format!(
                "expected Gemm on {current}, found {} on {:?}",
                gemm.op_type, gemm.input
            )));
        }
        let attr = |name: &str| gemm.attribute.iter().find(|a| a.name == name);
        let trans_b = attr("transB").map(|a| a.i);
        let trans_a = attr("transA").map_or(0, |a| a.i);
        let alpha = attr("alpha").map_or(1.0, |a| a.f);
        let beta = attr("beta").map_or(1.0, |a| a.f);
        if trans_b != Some(1) || trans_a != 0 || alpha != 1.0 || beta != 1.0 {
            return Err(unsupported(
                "Gemm must have transB = 1, transA = 0, alpha = beta = 1",
            ));
        }
        let init = |name: &str| {
            inits
                .get(name)
                .copied()
                .ok_or_else(|| unsupported(format!("no initializer {name}")))
        };
        let w = init(&gemm.input[1])?;
        let b = init(&gemm.input[2])?;
        if w.dims.len() != 2 || w.dims.iter().any(|&d| d <= 0) {
            return Err(unsupported(format!("{} has dims {:?}", w.name, w.dims)));
        }
        if b.dims != w.dims[..1] {
            return Err(unsupported(format!(
                "bias {} has dims {:?}, its weight {:?}",
                b.name, b.dims, w.dims
            )));
        }
        layers.push(LayerWeights {
            out_dim: w.dims[0] as usize,
            in_dim: w.dims[1] as usize,
            weight: floats(w)?,
            bias: floats(b)?,
        });
        let act = nodes
            .next()
            .ok_or_else(|| unsupported("Gemm without activation"))?;
        if act.input.len() != 1 || act.output.len() != 1 || act.input[0] != gemm.output[0] {
            return Err(unsupported(format!(
                "{} does not follow its Gemm",
                act.op_type
            )));
        }
        current = act.output[0].clone();
        match act.op_type.as_str() {
            "Relu" => continue,
            "Sigmoid" if current == OUTPUT_NAME => break,
            other => {
                return Err(unsupported(format!(
                    "unexpected {other} producing {current}"
                )))
            }
        }
    }
    if nodes.next().is_some() {
        return Err(unsupported("nodes after the Sigmoid"));
    }
    Ok(layers)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer(in_dim: usize, out_dim: usize, weight: Vec<f32>, bias: Vec<f32>) -> LayerWeights {
        LayerWeights {
            in_dim,
            out_dim,
            weight,
            bias,
        }
    }

    #[test]
    fn forward_is_relu_layers_then_a_sigmoid_head() {
        // h = relu([x0 - x1, x1 - x0 + 1]); y = sigmoid(2 h0 - h1 + 0.5)
        let mut mlp = Mlp::new(vec![
            layer(2, 2, vec![1.0, -1.0, -1.0, 1.0], vec![0.0, 1.0]),
            layer(2, 1, vec![2.0, -1.0], vec![0.5]),
        ])
        .unwrap();
        assert_eq!((mlp.inputs(), mlp.outputs()), (2, 1));
        let x = [3.0, 1.0, 0.0, 2.0];
        let mut y = [0.0; 2];
        mlp.forward(&x, 2, &mut y);
        let sig = |s: f32| 1.0 / (1.0 + (-s).exp());
        // Row 0: h = [2, relu(-1)=0] → 4.5. Row 1: h = [relu(-2)=0, 3] → -2.5.
        assert_eq!(y, [sig(4.5), sig(-2.5)]);
        mlp.forward(&[f32::NAN, 0.0], 1, &mut y);
        assert!(y[0].is_nan(), "a NaN feature must not come out finite");
    }

    #[test]
    fn layers_that_do_not_chain_are_refused() {
        assert!(Mlp::new(vec![]).is_err());
        let bad_len = layer(2, 2, vec![1.0; 3], vec![0.0; 2]);
        assert!(Mlp::new(vec![bad_len]).is_err());
        let a = layer(2, 3, vec![1.0; 6], vec![0.0; 3]);
        let b = layer(2, 1, vec![1.0; 2], vec![0.0]);
        let e = Mlp::new(vec![a, b]).unwrap_err().to_string();
        assert!(e.contains("layer 1 takes 2 inputs, layer 0 gives 3"), "{e}");
    }

    #[test]
    fn garbage_and_empty_models_are_refused() {
        assert!(matches!(
            layers_from_onnx(b"not an onnx file at all"),
            Err(MlpError::Decode(_))
        ));
        let empty = ModelProto::default().write_to_bytes().unwrap();
        assert!(layers_from_onnx(&empty).is_err());
    }
}

//! The GVF network's forward pass in Rust, and its weights read from the shipped ONNX
//! graph (`Gemm(transB=1)` + `Relu` per hidden layer, `Gemm` + `Sigmoid` head, as
//! `gvf_train`'s exporter writes it).
//!
//! The daemon's `native` inference engine runs this instead of an ONNX Runtime session (after
//! checking at load that both give the same predictions); the benchmarks time it as the floor
//! of a batch-1 inference; the trainer reads its exported files back through
//! [`layers_from_onnx`]. [`Mlp::forward`] uses only buffers allocated in [`Mlp::new`]; a batch
//! of rows (the controllers' sweep of candidate actions) runs as one matrix product per layer
//! (`product`), with the same result for a row whatever the batch.

use std::collections::HashMap;

use onnx_protobuf::{Message, ModelProto, TensorProto};

use crate::model_card::{INPUT_NAME, OUTPUT_NAME};

mod product;

use product::PaddedLayer;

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

/// Samples per block of [`Mlp::forward`]: a larger batch runs as several blocks.
pub const BLOCK_ROWS: usize = 64;

/// A ReLU MLP with a sigmoid head, with its two scratch blocks allocated up front.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<PaddedLayer>,
    /// Each `[rows, BLOCK_ROWS]` column-major, rows the widest padded layer output.
    a: Vec<f32>,
    b: Vec<f32>,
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
        let layers: Vec<PaddedLayer> = layers
            .iter()
            .map(|l| PaddedLayer::new(l.in_dim, l.out_dim, &l.weight, &l.bias))
            .collect();
        let rows = layers.iter().map(|l| l.rows).max().unwrap_or(1);
        Ok(Self {
            layers,
            a: vec![0.0; rows * BLOCK_ROWS],
            b: vec![0.0; rows * BLOCK_ROWS],
        })
    }

    /// Input width F.
    pub fn inputs(&self) -> usize {
        self.layers[0].in_dim
    }

    /// Output width H.
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].out_dim
    }

    /// Forward `rows` rows of `input` (row-major `[rows, F]`) into `out` (`[rows, H]`), in blocks
    /// of up to [`BLOCK_ROWS`] rows, one matrix product per layer and block. Each row's outputs
    /// are the same bits whatever the batch size.
    ///
    /// # Panics
    /// If `input` or `out` is shorter than `rows` rows.
    pub fn forward(&mut self, input: &[f32], rows: usize, out: &mut [f32]) {
        let f = self.inputs();
        let h = self.outputs();
        assert!(input.len() >= rows * f && out.len() >= rows * h);
        let Self { layers, a, b } = self;
        let (first, rest) = layers.split_first().expect("at least one layer");
        for r0 in (0..rows).step_by(BLOCK_ROWS) {
            let n = BLOCK_ROWS.min(rows - r0);
            // Row-major `[n, F]` is column-major `[F, n]`: the first layer reads the input
            // in place.
            product::affine(first, &input[r0 * f..], f, n, a, !rest.is_empty());
            let mut ld = first.rows;
            for (k, l) in rest.iter().enumerate() {
                product::affine(l, a, ld, n, b, k + 1 < rest.len());
                std::mem::swap(a, b);
                ld = l.rows;
            }
            for (o, y) in out[r0 * h..(r0 + n) * h]
                .chunks_exact_mut(h)
                .zip(a.chunks_exact(ld))
            {
                for (o, s) in o.iter_mut().zip(y) {
                    // A hidden layer's ReLU is `s < 0` rather than `max`, so a NaN input stays
                    // NaN through every layer and the caller sees a non-finite prediction
                    // instead of a made-up one. (The daemon's features never hold NaN:
                    // normalisation maps non-finite values to 0. Both engines are tested to
                    // carry a NaN input to the output.)
                    *o = 1.0 / (1.0 + (-*s).exp());
                }
            }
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

    /// Each output as a plain sum: the products in input order, fused, from 0, then the bias.
    fn reference(layers: &[LayerWeights], row: &[f32]) -> Vec<f32> {
        let mut x = row.to_vec();
        for (k, l) in layers.iter().enumerate() {
            x = (0..l.out_dim)
                .map(|i| {
                    let mut s = 0.0f32;
                    for (w, v) in l.weight[i * l.in_dim..][..l.in_dim].iter().zip(&x) {
                        s = w.mul_add(*v, s);
                    }
                    let s = s + l.bias[i];
                    if k + 1 == layers.len() {
                        1.0 / (1.0 + (-s).exp())
                    } else if s < 0.0 {
                        0.0
                    } else {
                        s
                    }
                })
                .collect();
        }
        x
    }

    /// Deterministic values in [-scale, scale].
    fn values(n: usize, seed: u32, scale: f32) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                ((s >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0) * scale
            })
            .collect()
    }

    #[test]
    fn every_batch_size_gives_each_row_the_bits_of_the_plain_sum() {
        // Widths off the tiles' multiples (13 in, 20 and 9 hidden, 3 out) and batches past
        // one block, so every tile shape and the row padding are used.
        let dims = [13, 20, 9, 3];
        let layers: Vec<LayerWeights> = dims
            .windows(2)
            .enumerate()
            .map(|(k, d)| {
                let (i, o) = (d[0], d[1]);
                layer(
                    i,
                    o,
                    values(i * o, 7 + k as u32, 0.6),
                    values(o, 70 + k as u32, 0.3),
                )
            })
            .collect();
        let mut mlp = Mlp::new(layers.clone()).unwrap();
        let rows = 2 * BLOCK_ROWS + 5;
        let input = values(rows * 13, 3, 2.0);
        let want: Vec<f32> = input
            .chunks(13)
            .flat_map(|r| reference(&layers, r))
            .collect();
        assert!(
            want.iter().any(|v| (v - want[0]).abs() > 1e-3),
            "outputs vary"
        );
        for n in 1..=rows {
            let mut got = vec![f32::NAN; n * 3];
            mlp.forward(&input, n, &mut got);
            let same = got
                .iter()
                .zip(&want)
                .all(|(g, w)| g.to_bits() == w.to_bits());
            assert!(same, "batch {n}: {got:?} vs {:?}", &want[..n * 3]);
        }
        // A NaN in one row of a batch reaches that row's outputs only.
        let mut x = input[..4 * 13].to_vec();
        x[2 * 13 + 5] = f32::NAN;
        let mut y = [0.0; 12];
        mlp.forward(&x, 4, &mut y);
        for (r, o) in y.chunks(3).enumerate() {
            assert_eq!(o.iter().all(|v| v.is_nan()), r == 2, "row {r}: {o:?}");
        }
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

//! Reads back an ONNX MLP written by [`crate::onnx_export`] (Gemm(transB=1)/Relu/.../Sigmoid)
//! into a candle [`GvfNet`], so that evaluation and tests run exactly the shipped weights. The
//! graph reader itself is `gvf_core::mlp::layers_from_onnx`.

use std::path::Path;

use crate::error::{Result, TrainError};
use crate::net::{GvfNet, LayerWeights};

/// Parse ONNX bytes into layer weights (input to output), with `gvf_core`'s reader (the one the
/// daemon's native engine uses).
pub fn layers_from_bytes(bytes: &[u8]) -> Result<Vec<LayerWeights>> {
    gvf_core::mlp::layers_from_onnx(bytes).map_err(|e| TrainError::UnsupportedModel(e.to_string()))
}

/// Load an ONNX file into a candle network.
pub fn load_onnx(path: &Path) -> Result<GvfNet> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::io(path, e))?;
    GvfNet::from_weights(&layers_from_bytes(&bytes)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::MlpSpec;
    use crate::onnx_export::to_onnx_bytes;
    use onnx_protobuf::{Message, ModelProto};

    #[test]
    fn export_then_import_gives_identical_weights_and_outputs() {
        let spec = MlpSpec {
            inputs: 6,
            hidden: vec![16, 8],
            outputs: 3,
        };
        let net = GvfNet::new_seeded(spec, 11).unwrap();
        let bytes = to_onnx_bytes(&net, &[("cumulant", "front".into())]).unwrap();
        let layers = layers_from_bytes(&bytes).unwrap();
        assert_eq!(layers, net.weights().unwrap());
        let back = GvfNet::from_weights(&layers).unwrap();
        let x: Vec<f32> = (0..12).map(|i| i as f32 * 0.37 - 2.0).collect();
        assert_eq!(back.predict(&x).unwrap(), net.predict(&x).unwrap());
        let model = ModelProto::parse_from_bytes(&bytes).unwrap();
        assert_eq!(model.ir_version, 8);
        assert_eq!(model.opset_import[0].version, 17);
        let graph = model.graph.as_ref().unwrap();
        assert_eq!(graph.input[0].name, "features");
        assert_eq!(graph.output[0].name, "predictions");
        let ops: Vec<&str> = graph.node.iter().map(|n| n.op_type.as_str()).collect();
        assert_eq!(ops, ["Gemm", "Relu", "Gemm", "Relu", "Gemm", "Sigmoid"]);
        // The daemon's native forward pass on the same file agrees with candle.
        let mut mlp = gvf_core::mlp::Mlp::new(layers).unwrap();
        let mut native = [0.0f32; 6];
        mlp.forward(&x, 2, &mut native);
        for (n, c) in native.iter().zip(net.predict(&x).unwrap()) {
            assert!((n - c).abs() < 1e-5, "native {n} vs candle {c}");
        }
    }

    /// The exporter's model of a 2-4-3 network, changed by `edit`, then read back.
    fn read_edited(edit: impl FnOnce(&mut onnx_protobuf::GraphProto)) -> String {
        let spec = MlpSpec {
            inputs: 2,
            hidden: vec![4],
            outputs: 3,
        };
        let net = GvfNet::new_seeded(spec, 3).unwrap();
        let mut model = crate::onnx_export::build_model(&net.weights().unwrap(), &[]).unwrap();
        edit(model.graph.as_mut().unwrap());
        let bytes = model.write_to_bytes().unwrap();
        layers_from_bytes(&bytes).unwrap_err().to_string()
    }

    #[test]
    fn refuses_what_the_exporter_does_not_write() {
        let gemm0 = |g: &mut onnx_protobuf::GraphProto| g.node[0].clone();
        type Edit = Box<dyn FnOnce(&mut onnx_protobuf::GraphProto)>;
        let cases: Vec<(&str, Edit)> = vec![
            (
                "transA",
                Box::new(|g| {
                    let mut a = g.node[0].attribute[0].clone();
                    a.name = "transA".into();
                    g.node[0].attribute.push(a);
                }),
            ),
            (
                "alpha",
                Box::new(|g| {
                    let mut a = g.node[0].attribute[0].clone();
                    a.name = "alpha".into();
                    a.f = 2.0;
                    g.node[0].attribute.push(a);
                }),
            ),
            (
                "no initializer",
                Box::new(|g| drop(g.initializer.remove(1))),
            ),
            (
                "nodes after the Sigmoid",
                Box::new(move |g| {
                    let extra = gemm0(g);
                    g.node.push(extra);
                }),
            ),
            (
                "raw bytes",
                Box::new(|g| {
                    let t = &mut g.initializer[0];
                    t.float_data.clear();
                    t.raw_data = vec![0; 33];
                }),
            ),
            ("data type", Box::new(|g| g.initializer[0].data_type = 6)),
            (
                "both float_data and raw_data",
                Box::new(|g| {
                    let t = &mut g.initializer[0];
                    t.float_data = vec![0.0; 8];
                    t.raw_data = vec![0; 32];
                }),
            ),
            (
                "values for dims",
                Box::new(|g| g.initializer[0].dims = vec![4, 3]),
            ),
            (
                "bias layer0.bias has dims",
                Box::new(|g| g.initializer[1].dims = vec![5]),
            ),
            ("Tanh", Box::new(|g| g.node[1].op_type = "Tanh".into())),
        ];
        for (needle, edit) in cases {
            let e = read_edited(edit);
            assert!(e.contains(needle), "{needle}: {e}");
        }
    }

    #[test]
    fn rejects_garbage() {
        assert!(layers_from_bytes(b"not an onnx file at all").is_err());
        let empty = ModelProto::default().write_to_bytes().unwrap();
        assert!(layers_from_bytes(&empty).is_err());
    }
}

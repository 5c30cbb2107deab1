//! The by-fingerprint registry (`cargo test -p msg_types --test dynamic`): every type's JSON
//! Schema describes exactly what its `write_json` writes, and `decode_json_into` picks the
//! type by fingerprint.

use msg_types::sample::{FloatMode, Sample, SeededSampler};
use msg_types::*;
use serde_json::Value;

fn schema_of(type_name: &str) -> Value {
    let (_, s) = JSON_SCHEMAS
        .iter()
        .find(|(n, _)| *n == type_name)
        .unwrap_or_else(|| panic!("no schema for {type_name}"));
    serde_json::from_str(s).unwrap_or_else(|e| panic!("{type_name}: schema is not JSON: {e}"))
}

/// `value` is of the schema type `ty` (a string or a list of strings).
fn is_of(ty: &Value, value: &Value) -> bool {
    let one = |t: &str| match t {
        "integer" => value.is_i64() || value.is_u64(),
        "number" => value.is_number(),
        "string" => value.is_string(),
        "boolean" => value.is_boolean(),
        "array" => value.is_array(),
        other => panic!("unexpected schema type {other}"),
    };
    match ty {
        Value::String(t) => one(t),
        Value::Array(ts) => ts.iter().any(|t| one(t.as_str().unwrap())),
        other => panic!("bad type {other}"),
    }
}

fn check<M: LcmMessage + Sample>() {
    let schema = schema_of(M::TYPE_NAME);
    assert_eq!(schema["title"], M::TYPE_NAME);
    let props = schema["properties"].as_object().unwrap();
    for seed in 0..20 {
        let floats = if seed % 2 == 0 {
            FloatMode::Finite
        } else {
            FloatMode::AnyBits
        };
        let m = M::sample(&mut SeededSampler::new(seed).with_floats(floats));
        let bytes = m.encode();
        let mut json = String::from("prefix");
        let name = decode_json_into(&bytes, &mut json).expect("ours").unwrap();
        assert_eq!(name, M::TYPE_NAME);
        assert_eq!(json, format!("prefix{}", m.to_json()));
        let v: Value = serde_json::from_str(&m.to_json()).unwrap();
        let obj = v.as_object().unwrap();
        assert_eq!(obj.len(), props.len(), "{}: fields", M::TYPE_NAME);
        for (k, val) in obj {
            let p = &props[k];
            assert!(p["description"].is_string(), "{k} has a description");
            if p["type"] == "array" {
                for x in val.as_array().unwrap() {
                    assert!(is_of(&p["items"]["type"], x), "{k}: {x}");
                }
            } else {
                assert!(is_of(&p["type"], val), "{}.{k}: {val}", M::TYPE_NAME);
            }
        }
    }
}

#[test]
fn every_schema_describes_its_json_and_decoding_picks_the_type() {
    check::<PointCloud>();
    check::<EgoState>();
    check::<AccCommand>();
    check::<SafetyState>();
    check::<RearAlert>();
    check::<MonitorStats>();
    check::<SimTruth>();
    assert_eq!(JSON_SCHEMAS.len(), ALL_TYPES.len());
}

#[test]
fn foreign_and_damaged_bytes_are_told_apart() {
    let mut out = String::new();
    assert!(decode_json_into(b"not an lcm message", &mut out).is_none());
    assert!(decode_json_into(b"short", &mut out).is_none());
    let mut bytes = AccCommand::default().encode();
    bytes.pop();
    assert!(decode_json_into(&bytes, &mut out).unwrap().is_err());
    assert!(out.is_empty());
}

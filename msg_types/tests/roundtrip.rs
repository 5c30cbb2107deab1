//! Property tests of the generated codecs (`cargo test -p msg_types`): round trips of every
//! type with empty and large arrays, capacity-reusing `decode_into`, every truncation and
//! corruption of a valid message failing cleanly with the right error kind.

use msg_types::sample::{ByteSampler, FloatMode, Sample, SeededSampler};
use msg_types::test_types::KitchenSink;
use msg_types::*;
use proptest::prelude::*;

/// Runs `$body` with `$t` bound to every generated type.
macro_rules! for_all_types {
    ($mac:ident) => {
        $mac!(PointCloud, point_cloud);
        $mac!(EgoState, ego_state);
        $mac!(AccCommand, acc_command);
        $mac!(SafetyState, safety_state);
        $mac!(RearAlert, rear_alert);
        $mac!(MonitorStats, monitor_stats);
        $mac!(SimTruth, sim_truth);
        $mac!(GvfQuality, gvf_quality);
        $mac!(KitchenSink, kitchen_sink);
    };
}

fn check_round_trip<M: LcmMessage + Sample>(bytes: &[u8], max_len: usize) {
    // Finite floats: values compare equal.
    let m = M::sample(&mut ByteSampler::new(bytes, max_len, FloatMode::Finite));
    let enc = m.encode();
    assert_eq!(enc.len(), m.encoded_len());
    assert_eq!(&enc[..8], &M::FINGERPRINT.to_be_bytes());
    assert_eq!(M::decode(&enc).unwrap(), m);
    // Any bit patterns (NaN payloads): bytes survive decode + encode.
    let m2 = M::sample(&mut ByteSampler::new(bytes, max_len, FloatMode::AnyBits));
    let enc2 = m2.encode();
    assert_eq!(M::decode(&enc2).unwrap().encode(), enc2);
    // decode_into over a previous, different value.
    let mut reused = m2.clone();
    reused.decode_into(&enc).unwrap();
    assert_eq!(reused, m);
    // encode_into appends.
    let mut out = vec![0xAA];
    m.encode_into(&mut out);
    assert_eq!(&out[1..], &enc[..]);
}

fn check_truncations<M: LcmMessage + Sample>(seed: u64) {
    let m = M::sample(&mut SeededSampler::new(seed).with_max_len(8));
    let enc = m.encode();
    for cut in 0..enc.len() {
        let e = M::decode(&enc[..cut]).expect_err("a truncated message must not decode");
        assert_eq!(e.kind(), DecodeErrorKind::Truncated, "cut at {cut}: {e}");
    }
    // Trailing bytes.
    let mut long = enc.clone();
    long.push(0);
    assert_eq!(
        M::decode(&long).unwrap_err().kind(),
        DecodeErrorKind::Inconsistent
    );
    // Wrong fingerprint.
    let mut bad = enc.clone();
    bad[3] ^= 0x10;
    assert!(
        matches!(M::decode(&bad), Err(DecodeError::BadFingerprint { expected, .. }) if expected == M::FINGERPRINT)
    );
}

fn check_corruption<M: LcmMessage + Sample>(seed: u64, flips: &[(usize, u8)]) {
    let m = M::sample(&mut SeededSampler::new(seed).with_max_len(16));
    let valid = m.encode();
    let mut enc = valid.clone();
    for &(i, x) in flips {
        let n = enc.len();
        enc[i % n] ^= x;
    }
    // Must not panic; an error or some message are both fine.
    let mut target = M::sample(&mut SeededSampler::new(seed ^ 1).with_max_len(16));
    let result = target.decode_into(&enc);
    if result.is_ok() {
        // Whatever decodes re-encodes to bytes that decode to the same thing (not always
        // to `enc` itself: any non-zero byte reads as boolean true and is written as 1).
        let again = target.encode();
        assert!(M::decode(&again).map(|m| m.encode()).as_ref() == Ok(&again));
    }
    let _ = M::decode(&enc[8..]);
    // After an error the target is still a valid message: it takes the next one exactly.
    target.decode_into(&valid).expect("valid message decodes");
    assert_eq!(target.encode(), valid);
}

macro_rules! type_tests {
    ($t:ident, $name:ident) => {
        mod $name {
            use super::*;
            proptest! {
                #![proptest_config(ProptestConfig::with_cases(64))]
                #[test]
                fn round_trip_small(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
                    check_round_trip::<$t>(&bytes, 8);
                }
                #[test]
                fn round_trip_large(bytes in prop::collection::vec(any::<u8>(), 0..40_000)) {
                    check_round_trip::<$t>(&bytes, 5_000);
                }
                #[test]
                fn corrupt_input_never_panics(seed in any::<u64>(), flips in prop::collection::vec((any::<usize>(), 1u8..=255), 1..6)) {
                    check_corruption::<$t>(seed, &flips);
                }
                #[test]
                fn arbitrary_bytes_after_fingerprint_never_panic(body in prop::collection::vec(any::<u8>(), 0..256)) {
                    let mut buf = <$t>::FINGERPRINT.to_be_bytes().to_vec();
                    buf.extend_from_slice(&body);
                    let _ = <$t>::decode(&buf);
                }
            }
            #[test]
            fn every_truncation_is_an_error() {
                for seed in 0..20 {
                    check_truncations::<$t>(seed);
                }
            }
            #[test]
            fn default_round_trips() {
                let m = <$t>::default();
                assert_eq!(<$t>::decode(&m.encode()).unwrap(), m);
            }
        }
    };
}
for_all_types!(type_tests);

#[test]
fn fingerprints_are_lcm_gen_values() {
    // Values printed by lcm-gen 1.5.3's Python classes (`_get_packed_fingerprint()`); the
    // interop tests recheck them against lcm-gen at test time.
    assert_eq!(AccCommand::FINGERPRINT, 0xa2dfc46d5f5b77c5);
    assert_eq!(EgoState::FINGERPRINT, 0xe491fd166bee3d5e);
    assert_eq!(PointCloud::FINGERPRINT, 0xd20182398e514542);
    assert_eq!(SafetyState::FINGERPRINT, 0x9e3a118fe95a0383);
    assert_eq!(ALL_TYPES.len(), 8);
    for (name, fp) in ALL_TYPES {
        assert!(name.starts_with("gvfsafety."));
        assert_eq!(ALL_TYPES.iter().filter(|(_, f)| f == fp).count(), 1);
    }
}

#[test]
fn consts_are_generated() {
    assert_eq!(PointCloud::KIND_LIDAR, 0);
    assert_eq!(PointCloud::KIND_RADAR, 1);
    assert_eq!(AccCommand::MODE_FAIL_SAFE, 3);
    assert_eq!(SafetyState::STATUS_STALE_SENSOR, 1);
    assert_eq!(SafetyState::STATUS_RECOVERING, 64);
    assert_eq!(SafetyState::STATUS_PREDICTIONS_UNRELIABLE, 128);
    assert_eq!(AccCommand::MODE_FALLBACK, 4);
    assert_eq!(AccCommand::MODE_REAR_AWARE, 5);
    assert_eq!(GvfQuality::CUMULANT_SPEED, 2);
    assert_eq!(RearAlert::LEVEL_DANGER, 2);
}

#[test]
fn known_encoding_of_a_point_cloud() {
    let pc = PointCloud {
        utime: 0x0102030405060708,
        sensor_id: "r1".into(),
        sensor_kind: PointCloud::KIND_RADAR,
        num_points: 1,
        x: vec![1.0],
        y: vec![-2.0],
        z: vec![0.5],
        intensity: vec![0.0],
        radial_velocity: vec![3.0],
    };
    let mut want = PointCloud::FINGERPRINT.to_be_bytes().to_vec();
    want.extend_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
    want.extend_from_slice(&[0, 0, 0, 3, b'r', b'1', 0]);
    want.push(1);
    want.extend_from_slice(&1i32.to_be_bytes());
    for v in [1.0f32, -2.0, 0.5, 0.0, 3.0] {
        want.extend_from_slice(&v.to_be_bytes());
    }
    assert_eq!(pc.encode(), want);
    assert_eq!(
        pc.to_json(),
        r#"{"utime":72623859790382856,"sensor_id":"r1","sensor_kind":1,"num_points":1,"x":[1.0],"y":[-2.0],"z":[0.5],"intensity":[0.0],"radial_velocity":[3.0]}"#
    );
}

#[test]
fn inconsistent_lengths_are_encoded_by_the_count() {
    let pc = PointCloud {
        num_points: 2,
        x: vec![1.0, 2.0, 3.0],
        ..Default::default()
    };
    assert!(!pc.lengths_consistent());
    let d = PointCloud::decode(&pc.encode()).unwrap();
    assert_eq!(d.x, vec![1.0, 2.0]);
    assert_eq!(d.y, vec![0.0, 0.0]);
    assert!(d.lengths_consistent());
    let neg = PointCloud {
        num_points: -1,
        ..Default::default()
    };
    assert_eq!(neg.encoded_len(), neg.encode().len());
    assert!(matches!(
        PointCloud::decode(&neg.encode()),
        Err(DecodeError::Inconsistent {
            field: "point_cloud_t.x",
            ..
        })
    ));
}

#[test]
fn bad_strings_are_inconsistent() {
    let pc = PointCloud {
        sensor_id: "ab".into(),
        ..Default::default()
    };
    let enc = pc.encode();
    // sensor_id's bytes start after fingerprint (8) + utime (8) + length (4).
    let mut no_nul = enc.clone();
    no_nul[20 + 2] = b'x';
    assert!(matches!(
        PointCloud::decode(&no_nul),
        Err(DecodeError::Inconsistent {
            reason: "string without NUL terminator",
            ..
        })
    ));
    let mut bad_utf8 = enc.clone();
    bad_utf8[20] = 0xFF;
    assert!(matches!(
        PointCloud::decode(&bad_utf8),
        Err(DecodeError::Inconsistent {
            reason: "string is not valid UTF-8",
            ..
        })
    ));
    let mut zero_len = enc.clone();
    zero_len[16..20].copy_from_slice(&0i32.to_be_bytes());
    assert_eq!(
        PointCloud::decode(&zero_len).unwrap_err().kind(),
        DecodeErrorKind::Inconsistent
    );
}

#[test]
fn huge_count_fails_before_allocating() {
    let pc = PointCloud::default();
    let mut enc = pc.encode();
    // num_points is at 8 + 8 + 5 (empty string) + 1 = 22.
    enc[22..26].copy_from_slice(&i32::MAX.to_be_bytes());
    match PointCloud::decode(&enc) {
        Err(DecodeError::Truncated {
            field: "point_cloud_t.x",
            needed,
            available: 0,
        }) => assert_eq!(needed, i32::MAX as usize * 4),
        other => panic!("{other:?}"),
    }
}

#[test]
fn decode_into_reuses_capacity() {
    let big = PointCloud::sample(&mut SeededSampler::new(7).with_max_len(1000));
    let mut target = PointCloud {
        num_points: 2000,
        x: vec![0.0; 2000],
        ..Default::default()
    };
    let cap = target.x.capacity();
    let ptr = target.x.as_ptr();
    target.decode_into(&big.encode()).unwrap();
    assert_eq!(target, big);
    assert_eq!(target.x.as_ptr(), ptr);
    assert_eq!(target.x.capacity(), cap);
}

#[test]
fn decode_error_kinds_and_messages() {
    let e = AccCommand::decode(&[1, 2, 3]).unwrap_err();
    assert_eq!(
        e,
        DecodeError::Truncated {
            field: "fingerprint",
            needed: 8,
            available: 3
        }
    );
    assert!(e.to_string().contains("fingerprint"));
    let e = AccCommand::decode(&EgoState::default().encode()).unwrap_err();
    assert_eq!(
        e,
        DecodeError::BadFingerprint {
            expected: AccCommand::FINGERPRINT,
            found: EgoState::FINGERPRINT
        }
    );
    assert_eq!(
        peek_fingerprint(&EgoState::default().encode()),
        Some(EgoState::FINGERPRINT)
    );
}

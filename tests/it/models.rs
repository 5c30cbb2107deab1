//! GVF models: the ONNX export passes `onnx.checker` (full check), ONNX Runtime (Rust `ort` and
//! Python onnxruntime) reproduces candle's outputs within 1e-5 at batch 1 and 21, a tiny TD(0)
//! run in the simulator lowers the error against Monte-Carlo returns, the shipped cards'
//! sha256 and schemas match the files in `models/`, the native forward pass agrees with ONNX
//! Runtime within 1e-6 at every batch size 1–64, the daemon's `GvfModel` with either engine
//! (ONNX Runtime, native) equals candle on the shipped models, and the native engine refuses a
//! graph it does not implement.

use std::path::{Path, PathBuf};
use std::process::Command;

use gvf_core::cumulant::{Cumulant, GAMMAS};
use gvf_core::mlp::{layers_from_onnx, Mlp};
use gvf_core::policy_params::{BehaviourPolicyParams, TargetPolicyParams};
use gvf_tests::{venv_python, workspace_bin, workspace_root};
use gvf_train::card::{read_card, verify_card};
use gvf_train::net::{GvfNet, MlpSpec};
use gvf_train::onnx_export::{write_onnx, INPUT_NAME, OUTPUT_NAME};
use gvf_train::onnx_import::load_onnx;
use gvf_train::policies::CorePolicies;
use gvf_train::run::{cards_in, default_config, validation_set};
use gvf_train::sim_env::{training_scenario, SimEnv, TRAIN_STREAM};
use gvf_train::trainer::{train_online, NoProgress};
use ort::session::Session;
use ort::value::TensorRef;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const TOL: f32 = 1e-5;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gvf_it_models_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Random seeded networks of the three shipped shapes, exported to `dir`.
fn random_models(dir: &Path) -> Vec<(PathBuf, GvfNet)> {
    [(11usize, 1u64), (12, 2), (4, 3)]
        .into_iter()
        .map(|(inputs, seed)| {
            let net = GvfNet::new_seeded(
                MlpSpec {
                    inputs,
                    hidden: vec![64, 64],
                    outputs: 3,
                },
                seed,
            )
            .unwrap();
            let p = dir.join(format!("random_{inputs}.onnx"));
            write_onnx(&net, &p, &[]).unwrap();
            (p, net)
        })
        .collect()
}

fn shipped_models() -> Vec<PathBuf> {
    let dir = workspace_root().join("models");
    cards_in(&dir)
        .unwrap_or_default()
        .iter()
        .map(|c| dir.join(read_card(c).unwrap().onnx_file))
        .collect()
}

fn inputs(n: usize, f: usize, seed: u64) -> Vec<f32> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..n * f).map(|_| rng.random_range(-3.0f32..3.0)).collect()
}

#[test]
fn onnx_checker_accepts_exported_and_shipped_models() {
    let dir = temp_dir("checker");
    let mut paths: Vec<PathBuf> = random_models(&dir).into_iter().map(|(p, _)| p).collect();
    paths.extend(shipped_models());
    let script = "import sys, onnx\nfor p in sys.argv[1:]:\n    m = onnx.load(p)\n    onnx.checker.check_model(m, full_check=True)\n    assert m.ir_version == 8, m.ir_version\n    assert [o.version for o in m.opset_import if o.domain in ('', 'ai.onnx')] == [17]\n    assert [i.name for i in m.graph.input] == ['features']\n    assert [o.name for o in m.graph.output] == ['predictions']\n    assert m.graph.input[0].type.tensor_type.shape.dim[0].dim_param == 'N'\n    print('ok', p)\n";
    let out = Command::new(venv_python())
        .arg("-c")
        .arg(script)
        .args(&paths)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "onnx.checker failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ok = String::from_utf8_lossy(&out.stdout).matches("ok ").count();
    assert_eq!(ok, paths.len());
    std::fs::remove_dir_all(&dir).ok();
}

fn ort_env() -> ort::environment::Environment {
    let lib = workspace_root()
        .join(".venv/lib/python3.11/site-packages/onnxruntime/capi/libonnxruntime.so.1.31.1");
    let (env, _) = gvf_safetyd::init_onnxruntime(Some(&lib)).unwrap();
    env
}

fn ort_predict(
    env: &ort::environment::Environment,
    path: &Path,
    x: &[f32],
    n: usize,
    f: usize,
) -> Vec<f32> {
    let mut session = Session::builder(env)
        .and_then(|b| Ok(b.with_intra_threads(1)?))
        .and_then(|mut b| b.commit_from_file(path))
        .unwrap();
    let input = TensorRef::from_array_view(([n, f], x)).unwrap();
    let outputs = session.run(ort::inputs![INPUT_NAME => input]).unwrap();
    let (shape, data) = outputs[OUTPUT_NAME].try_extract_tensor::<f32>().unwrap();
    assert_eq!(
        shape.iter().copied().collect::<Vec<i64>>(),
        vec![n as i64, 3]
    );
    data.to_vec()
}

fn python_predict(path: &Path, x: &[f32], n: usize, f: usize) -> Vec<f32> {
    let script = "import sys, json, numpy as np, onnxruntime as ort\ns = ort.InferenceSession(sys.argv[1], providers=['CPUExecutionProvider'])\nx = np.array(json.loads(sys.stdin.read()), dtype=np.float32).reshape(int(sys.argv[2]), int(sys.argv[3]))\nprint(json.dumps([float(v) for v in s.run(['predictions'], {'features': x})[0].reshape(-1)]))\n";
    use std::io::Write;
    let mut child = Command::new(venv_python())
        .arg("-c")
        .arg(script)
        .arg(path)
        .arg(n.to_string())
        .arg(f.to_string())
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let json = serde_json::to_string(&x.iter().map(|v| *v as f64).collect::<Vec<f64>>()).unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(json.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Vec<f64> = serde_json::from_slice(&out.stdout).unwrap();
    v.into_iter().map(|v| v as f32).collect()
}

fn assert_close(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let worst = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(worst <= TOL, "{what}: max |diff| {worst} > {TOL}");
}

#[test]
fn onnx_runtime_matches_candle_at_batch_1_and_21() {
    let dir = temp_dir("ort");
    let env = ort_env();
    let mut cases: Vec<(PathBuf, GvfNet)> = random_models(&dir);
    for p in shipped_models() {
        let net = load_onnx(&p).unwrap();
        cases.push((p, net));
    }
    for (k, (path, net)) in cases.iter().enumerate() {
        let f = net.spec().inputs;
        for n in [1usize, 21] {
            let x = inputs(n, f, 100 + k as u64 * 7 + n as u64);
            let candle = net.predict(&x).unwrap();
            assert!(candle.iter().all(|v| (0.0..=1.0).contains(v)));
            let rs = ort_predict(&env, path, &x, n, f);
            assert_close(&format!("ort {} batch {n}", path.display()), &candle, &rs);
            let py = python_predict(path, &x, n, f);
            assert_close(
                &format!("python {} batch {n}", path.display()),
                &candle,
                &py,
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The native forward pass (`gvf_core::mlp::Mlp`: the daemon's `native` engine, and the
/// experiments' batched predictor with it) against ONNX Runtime on the same file, at every batch
/// size from 1 to 64 (one matrix product per layer and batch), on the shipped models and random
/// exported ones: within 1e-6.
#[test]
fn native_pass_matches_onnx_runtime_at_every_batch_size_up_to_64() {
    const BATCH_TOL: f32 = 1e-6;
    let dir = temp_dir("native_batches");
    let env = ort_env();
    let mut paths: Vec<PathBuf> = random_models(&dir).into_iter().map(|(p, _)| p).collect();
    paths.extend(shipped_models());
    assert!(paths.len() >= 4, "{paths:?}");
    for (k, path) in paths.iter().enumerate() {
        let bytes = std::fs::read(path).unwrap();
        let mut mlp = Mlp::new(layers_from_onnx(&bytes).unwrap()).unwrap();
        let f = mlp.inputs();
        let mut session = Session::builder(&env)
            .and_then(|b| Ok(b.with_intra_threads(1)?))
            .and_then(|mut b| b.commit_from_memory(&bytes))
            .unwrap();
        let x = inputs(64, f, 500 + k as u64);
        let mut worst = 0.0f32;
        for n in 1..=64 {
            let input = TensorRef::from_array_view(([n, f], &x[..n * f])).unwrap();
            let outputs = session.run(ort::inputs![INPUT_NAME => input]).unwrap();
            let (_, want) = outputs[OUTPUT_NAME].try_extract_tensor::<f32>().unwrap();
            let mut got = vec![f32::NAN; n * 3];
            mlp.forward(&x, n, &mut got);
            assert_eq!(want.len(), got.len());
            for (g, w) in got.iter().zip(want) {
                let d = (g - w).abs();
                assert!(
                    d <= BATCH_TOL,
                    "{} batch {n}: native {g} vs ONNX Runtime {w} (|diff| {d:.2e})",
                    path.display()
                );
                worst = worst.max(d);
            }
        }
        eprintln!(
            "{}: max |native - ORT| over batches 1-64: {worst:.2e}",
            path.display()
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The daemon's `GvfModel` on the shipped models, with either engine: ONNX Runtime (input and
/// output tensors bound once with an `IoBinding`, run through `RunWithBinding`) and `native`
/// (`gvf_core::mlp` on the file's weights): one call after another with different features,
/// each equal to the training framework's forward pass, so the bound input is seen fresh by
/// every run and the bound output is rewritten by it.
#[test]
fn daemon_model_runs_see_each_new_input() {
    use gvf_safetyd::model::{GvfModel, InferenceEngine};
    let env = ort_env();
    let dir = workspace_root().join("models");
    let cards = cards_in(&dir).unwrap();
    assert_eq!(cards.len(), 3, "three shipped cards");
    for (card_path, engine) in cards
        .iter()
        .flat_map(|c| [InferenceEngine::Onnxruntime, InferenceEngine::Native].map(|e| (c, e)))
    {
        let card = read_card(card_path).unwrap();
        let schema = gvf_train::observe::schema_for(card.cumulant);
        let mut model = GvfModel::load(&env, card_path, card.cumulant, schema, engine).unwrap();
        assert_eq!(model.engine(), engine);
        let net = load_onnx(&dir.join(&card.onnx_file)).unwrap();
        let f = schema.len();
        let x = inputs(20, f, 77);
        let want = net.predict(&x).unwrap();
        let mut previous = [f32::NAN; GAMMAS.len()];
        let mut previous_expect: &[f32] = &[];
        let mut changes = 0;
        for (row, expect) in x.chunks(f).zip(want.chunks(GAMMAS.len())) {
            let mut got = [0.0f32; GAMMAS.len()];
            model.predict(row, &mut got).unwrap();
            assert_close(
                &format!("{} GvfModel ({engine:?})", card_path.display()),
                expect,
                &got,
            );
            // Where the forward pass moves (a saturated model gives 1.0 within rounding for many
            // random rows), the bound output must move with it.
            let moved = previous_expect.is_empty()
                || expect
                    .iter()
                    .zip(previous_expect)
                    .any(|(a, b)| (a - b).abs() > 10.0 * TOL);
            if moved {
                assert_ne!(got, previous, "two inputs, one output");
                changes += 1;
            }
            previous = got;
            previous_expect = expect;
        }
        assert!(
            changes >= 10,
            "{}: only {changes} of 20 outputs differ from the one before",
            card_path.display()
        );
    }
}

/// A non-finite input reaches the output with either engine (the native ReLU keeps NaN), and
/// `predict` reports it as `NonFinite`, which the pipeline turns into a model fault and the
/// fail-safe; the next finite input predicts normally again.
#[test]
fn both_engines_report_a_nan_input_as_a_non_finite_prediction() {
    use gvf_safetyd::model::{GvfModel, InferenceEngine, PredictError};
    let env = ort_env();
    let dir = workspace_root().join("models");
    let card_path = dir.join("front_safety.card.json");
    let card = read_card(&card_path).unwrap();
    let schema = gvf_train::observe::schema_for(card.cumulant);
    for engine in [InferenceEngine::Native, InferenceEngine::Onnxruntime] {
        let mut model = GvfModel::load(&env, &card_path, card.cumulant, schema, engine).unwrap();
        let mut row = vec![0.5f32; schema.len()];
        row[0] = f32::NAN;
        let mut got = [0.0f32; GAMMAS.len()];
        match model.predict(&row, &mut got) {
            Err(PredictError::NonFinite) => {}
            other => panic!("{engine:?}: {other:?} for a NaN input, output {got:?}"),
        }
        assert!(got.iter().any(|v| v.is_nan()), "{engine:?}: {got:?}");
        row[0] = 0.5;
        model.predict(&row, &mut got).unwrap();
        assert!(
            got.iter().all(|v| (0.0..=1.0).contains(v)),
            "{engine:?}: {got:?}"
        );
    }
}

/// `engine = native` refuses, at load and naming the file, a graph ONNX Runtime runs but the
/// native forward pass does not implement (here a LeakyRelu hidden activation); the same file
/// loads with the ONNX Runtime engine.
#[test]
fn native_engine_refuses_a_graph_it_cannot_run() {
    use gvf_safetyd::model::{GvfModel, InferenceEngine};
    use onnx_protobuf::{Message, ModelProto};
    let dir = temp_dir("native_refuses");
    let schema = &gvf_core::SPEED_SCHEMA;
    let net = GvfNet::new_seeded(
        MlpSpec {
            inputs: schema.len(),
            hidden: vec![8],
            outputs: 3,
        },
        5,
    )
    .unwrap();
    let inputs = gvf_train::card::CardInputs::hand_set(Cumulant::Speed, "native refusal test");
    let card_path =
        gvf_train::card::export_layers(&dir, "leaky", &net.weights().unwrap(), &inputs).unwrap();
    let onnx = dir.join("leaky.onnx");
    let mut model = ModelProto::parse_from_bytes(&std::fs::read(&onnx).unwrap()).unwrap();
    let graph = model.graph.as_mut().unwrap();
    let relu = graph.node.iter_mut().find(|n| n.op_type == "Relu").unwrap();
    relu.op_type = "LeakyRelu".into();
    let bytes = model.write_to_bytes().unwrap();
    std::fs::write(&onnx, &bytes).unwrap();
    let mut card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&card_path).unwrap()).unwrap();
    card["onnx_sha256"] = gvf_safetyd::model::sha256_hex(&bytes).into();
    std::fs::write(&card_path, card.to_string()).unwrap();
    let env = ort_env();
    GvfModel::load(
        &env,
        &card_path,
        Cumulant::Speed,
        schema,
        InferenceEngine::Onnxruntime,
    )
    .expect("ONNX Runtime runs LeakyRelu");
    let e = GvfModel::load(
        &env,
        &card_path,
        Cumulant::Speed,
        schema,
        InferenceEngine::Native,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("leaky.onnx") && e.contains("native engine") && e.contains("LeakyRelu"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn tiny_td_training_in_the_simulator_lowers_the_monte_carlo_error() {
    gvf_train::single_threaded_candle();
    let cumulant = Cumulant::Front;
    let mut cfg = default_config(cumulant, 3);
    cfg.hidden = vec![32, 32];
    cfg.batch_size = 64;
    cfg.replay_capacity = 5_000;
    cfg.warmup = 300;
    cfg.steps = 750;
    cfg.eval_every = 250;
    cfg.td.learning_rate = 1e-2;
    cfg.td.target_tau = 0.1;
    let target = TargetPolicyParams::default();
    let behaviour = BehaviourPolicyParams::default();
    let val = validation_set(cumulant, 3, 2, target, behaviour).unwrap();
    assert!(val.len() > 100, "validation steps {}", val.len());
    let mut env = SimEnv::new(
        cumulant,
        training_scenario(cumulant).unwrap(),
        None,
        3,
        TRAIN_STREAM,
    );
    let mut pol = CorePolicies::new(behaviour, target, 3);
    let out = train_online(&cfg, &mut env, &mut pol, 0, Some(&val), &mut NoProgress).unwrap();
    assert_eq!(out.updates, 750);
    let first = &out.curve.first().unwrap().mc_rmse;
    let last = &out.curve.last().unwrap().mc_rmse;
    assert_eq!(first.len(), GAMMAS.len());
    for k in 0..GAMMAS.len() {
        assert!(
            last[k] < 0.6 * first[k],
            "gamma {}: Monte-Carlo RMSE {} -> {} did not fall by 40 %",
            GAMMAS[k],
            first[k],
            last[k]
        );
    }
}

#[test]
fn shipped_cards_match_their_files() {
    let dir = workspace_root().join("models");
    let cards = cards_in(&dir).unwrap();
    let mut seen = Vec::new();
    for c in &cards {
        let card = read_card(c).unwrap();
        verify_card(&card, &dir).unwrap_or_else(|e| panic!("{}: {e}", c.display()));
        assert!(card.training.command.starts_with("gvf-tools train"));
        assert!(card.training.steps > 0 && card.training.transitions > 0);
        seen.push(card.cumulant);
    }
    for want in [Cumulant::Front, Cumulant::Rear, Cumulant::Speed] {
        assert!(
            seen.contains(&want),
            "no shipped {} model in {}",
            want.as_str(),
            dir.display()
        );
    }
}

/// Training and evaluation perceive with the daemon's default perception (geometry, boxes,
/// corridor, trackers): ranges and boxes start at the bumpers, so any difference would shift
/// every range feature between training and serving.
#[test]
fn training_perceives_like_the_daemon() {
    assert_eq!(
        gvf_train::observe::training_perception(),
        gvf_safetyd::config::Config::default().perception
    );
}

/// Offline training from an LCM log: a short simulator drive recorded with the behaviour-policy
/// driver trains the front GVF. Perceived with the simulator's rig, and with the shipped daemon
/// config (the same vehicle), the weights are identical; with a config whose car reaches 1 m
/// further forward they differ, so the recording vehicle's config is what perceives the log.
#[test]
fn training_from_a_log_perceives_with_the_recording_vehicle() {
    let root = workspace_root();
    let dir = temp_dir("from_log");
    let log = dir.join("drive.lcmlog");
    let o = Command::new(workspace_bin("gvf-tools"))
        .current_dir(&root)
        .args([
            "sim",
            "--scenario",
            "follow-and-stop",
            "--driver",
            "behaviour",
        ])
        .args(["--seed", "3", "--duration", "20", "--out"])
        .arg(&log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let train = |name: &str, config: Option<&Path>| {
        let out = dir.join(name);
        let mut cmd = Command::new(workspace_bin("gvf-tools"));
        cmd.current_dir(&root)
            .args([
                "train",
                "--cumulant",
                "front",
                "--steps",
                "200",
                "--batch",
                "32",
            ])
            .args([
                "--replay",
                "5000",
                "--validation-episodes",
                "1",
                "--eval-every",
                "100",
            ])
            .arg("--out")
            .arg(&out);
        if let Some(c) = config {
            cmd.arg("--config").arg(c);
        }
        let o = cmd.arg("--from-log").arg(&log).output().unwrap();
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let card = read_card(&gvf_train::card::card_path_for(&out)).unwrap();
        assert!(
            card.training.transitions > 300,
            "{name}: {:?}",
            card.training
        );
        load_onnx(&out).unwrap().predict(&inputs(8, 13, 5)).unwrap()
    };
    let sim_rig = train("sim.onnx", None);
    let shipped = train("shipped.onnx", Some(&root.join("config/gvf-safetyd.toml")));
    assert_eq!(
        sim_rig, shipped,
        "the shipped config is the simulator's vehicle"
    );
    let mut longer = gvf_safetyd::config::Config::default();
    longer.perception.geometry.front_bumper_x_m += 1.0;
    longer.perception.geometry.length_m += 1.0;
    let cfg = dir.join("longer.toml");
    std::fs::write(&cfg, longer.to_toml()).unwrap();
    assert_ne!(train("longer.onnx", Some(&cfg)), sim_rig);
    // --config only makes sense with logs.
    let o = Command::new(workspace_bin("gvf-tools"))
        .args(["train", "--cumulant", "front", "--out"])
        .arg(dir.join("x.onnx"))
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--from-log"));
    std::fs::remove_dir_all(&dir).ok();
}

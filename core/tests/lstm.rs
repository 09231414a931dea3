//! The LSTM correction method: gradients, determinism, streaming, model files, errors, learning.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::PathBuf;

use candle_core::{DType, Device, Tensor};
use millpose_core::Error;
use millpose_core::correct::lstm::features::FEATURES;
use millpose_core::correct::lstm::model::{LstmState, LstmWeights};
use millpose_core::correct::lstm::net::LstmNet;
use millpose_core::correct::lstm::{Lstm, LstmConfig, LstmModel};
use millpose_core::correct::{Corrector, LmOnly, Method, MethodName};
use millpose_core::dataset::{self, Process};
use millpose_core::eval::paper::paper_figures;
use millpose_core::eval::{self, CrossValidationConfig};
use millpose_core::pose::XyzRpy;
use millpose_core::progress::{NoProgress, Progress};
use millpose_core::random::SplitMix64;
use millpose_core::recording::{DATASET_SAMPLE_PERIOD_SECS, Measurement, Recording, Sample};

/// A machining-like recording whose LM error follows the torques with memory: torques change in random
/// steps (every 20 samples) and the error relaxes towards a linear function of them with a time constant of 10 samples,
/// plus a little white noise. A memoryless correction cannot follow the relaxation.
fn recording_with_memory(rows: usize, seed: u64) -> Recording {
    let mut rng = SplitMix64::new(seed);
    let mut level = [0.0f64; 6];
    let mut error = [0.0f64; 3];
    let samples = (0..rows)
        .map(|i| {
            let s = i as f64;
            let truth_row = [
                100.0 * (0.01 * s).sin(),
                50.0 * (0.013 * s).cos(),
                20.0 * (0.007 * s).sin(),
                0.1,
                -0.05,
                0.2,
            ];
            if i % 20 == 0 {
                level = std::array::from_fn(|_| 200.0 * rng.normal());
            }
            let torques: [f64; 6] = std::array::from_fn(|j| {
                [-300.0, -1500.0, -3000.0, 150.0, 50.0, 100.0][j] + level[j] + 2.0 * truth_row[j % 3]
            });
            let target = [0.01 * level[0], -0.008 * level[1], 0.006 * level[2]];
            for k in 0..3 {
                error[k] += 0.1 * (target[k] - error[k]);
            }
            let mut lm_row = truth_row;
            for k in 0..3 {
                lm_row[k] += error[k] + 0.05 * rng.normal();
            }
            for k in 3..6 {
                lm_row[k] += 0.0001 * level[k - 3] + 0.002 * rng.normal();
            }
            Sample {
                camera_lm: XyzRpy::from_dataset_row(&lm_row),
                truth: XyzRpy::from_dataset_row(&truth_row),
                torques_nm: torques,
            }
        })
        .collect();
    Recording { name: "memory".to_string(), sample_period_secs: DATASET_SAMPLE_PERIOD_SECS, samples }
}

fn quick_config(seed: u64) -> LstmConfig {
    LstmConfig { hidden: 8, window: 16, batch: 16, steps: 30, seed, ..LstmConfig::default() }
}

fn measurements(recording: &Recording) -> Vec<Measurement> {
    recording.samples.iter().map(|s| s.measurement()).collect()
}

fn run(corrector: &mut dyn Corrector, stream: &[Measurement]) -> Vec<[f64; 6]> {
    stream.iter().map(|m| corrector.correct(m).to_dataset_row()).collect()
}

fn random_tensor(rng: &mut SplitMix64, shape: (usize, usize, usize)) -> (Vec<f64>, Tensor) {
    let values: Vec<f64> = (0..shape.0 * shape.1 * shape.2).map(|_| rng.normal()).collect();
    let tensor = Tensor::from_slice(&values, shape, &Device::Cpu).unwrap();
    (values, tensor)
}

fn parameter(weights: &mut LstmWeights, which: usize) -> &mut Vec<f64> {
    match which {
        0 => &mut weights.input_weights,
        1 => &mut weights.recurrent_weights,
        2 => &mut weights.gate_bias,
        3 => &mut weights.head_weights,
        4 => &mut weights.head_bias,
        _ => &mut weights.skip_weights,
    }
}

/// The candle graph's gradient of the loss (in f64) against central differences, every parameter.
#[test]
fn gradient_matches_finite_differences() {
    let mut rng = SplitMix64::new(11);
    let (hidden, features, steps, batch) = (3, 5, 4, 3);
    let weights = LstmWeights::initial(hidden, features, &mut rng);
    let (_, x) = random_tensor(&mut rng, (steps, batch, features));
    let (_, y) = random_tensor(&mut rng, (steps, batch, 6));
    let net = LstmNet::new(&weights, DType::F64).unwrap();
    let loss = net.loss(&x, &y).unwrap();
    let grads = loss.backward().unwrap();
    let loss_at = |w: &LstmWeights| -> f64 {
        LstmNet::new(w, DType::F64).unwrap().loss(&x, &y).unwrap().to_scalar::<f64>().unwrap()
    };
    let eps = 1e-6;
    let mut worst = 0.0f64;
    for (which, var) in net.vars().iter().enumerate() {
        let analytic: Vec<f64> = grads.get(var).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let mut perturbed = weights.clone();
        assert_eq!(analytic.len(), parameter(&mut perturbed, which).len());
        for (k, &a) in analytic.iter().enumerate() {
            let original = parameter(&mut perturbed, which)[k];
            parameter(&mut perturbed, which)[k] = original + eps;
            let up = loss_at(&perturbed);
            parameter(&mut perturbed, which)[k] = original - eps;
            let down = loss_at(&perturbed);
            parameter(&mut perturbed, which)[k] = original;
            let numeric = (up - down) / (2.0 * eps);
            let error = (a - numeric).abs();
            assert!(error <= 1e-7 + 1e-5 * numeric.abs(), "parameter {which}[{k}]: {a} vs {numeric}");
            worst = worst.max(error);
        }
    }
    eprintln!("largest gradient difference {worst:.2e}");
}

/// The plain streaming step reproduces the candle forward pass over whole sequences.
#[test]
fn streaming_step_equals_the_batch_forward() {
    let mut rng = SplitMix64::new(5);
    let (hidden, steps, batch) = (16, 60, 3);
    let weights = LstmWeights::initial(hidden, FEATURES, &mut rng);
    let (x_values, x) = random_tensor(&mut rng, (steps, batch, FEATURES));
    let out: Vec<f64> = LstmNet::new(&weights, DType::F64)
        .unwrap()
        .forward(&x)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let mut worst = 0.0f64;
    for b in 0..batch {
        let mut state = LstmState::zeros(hidden);
        let mut gates = vec![0.0; 4 * hidden];
        for t in 0..steps {
            let offset = (t * batch + b) * FEATURES;
            let y = weights.step(&x_values[offset..offset + FEATURES], &mut state, &mut gates);
            for (o, v) in y.iter().enumerate() {
                worst = worst.max((v - out[(t * batch + b) * 6 + o]).abs());
            }
        }
    }
    assert!(worst < 1e-12, "largest difference {worst:e}");
}

/// A trained model's corrector follows the f32 graph the model was trained with, from row 0 on.
#[test]
fn corrector_follows_the_training_graph() {
    let recording = recording_with_memory(400, 3);
    let model = Lstm::new(quick_config(0)).train_model(&recording.samples, &NoProgress).unwrap();
    let stream = measurements(&recording);
    let x: Vec<f64> = model.standardised_inputs(&stream).into_iter().flatten().collect();
    let x = Tensor::from_slice(&x, (stream.len(), 1, FEATURES), &Device::Cpu)
        .unwrap()
        .to_dtype(DType::F32)
        .unwrap();
    let z: Vec<f64> = LstmNet::new(model.weights(), DType::F32)
        .unwrap()
        .forward(&x)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let corrected = run(&mut model.clone().corrector(), &stream);
    for (t, (m, c)) in stream.iter().zip(&corrected).enumerate() {
        let lm = m.camera_lm.to_dataset_row();
        let expected = model.pose(&lm, &std::array::from_fn(|o| z[t * 6 + o])).to_dataset_row();
        for o in 0..6 {
            let tolerance = 1e-4 * model.target_scaling().scale[o] + 1e-9 * lm[o].abs();
            assert!(
                (c[o] - expected[o]).abs() < tolerance,
                "row {t} output {o}: {} vs {}",
                c[o],
                expected[o]
            );
        }
    }
}

#[test]
fn same_seed_gives_identical_models_and_another_seed_does_not() {
    let recording = recording_with_memory(300, 1);
    let train = |seed| Lstm::new(quick_config(seed)).train_model(&recording.samples, &NoProgress).unwrap();
    let (a, b, c) = (train(4), train(4), train(5));
    assert_eq!(a, b);
    assert_ne!(a.weights(), c.weights());
    let stream = measurements(&recording);
    assert_eq!(run(&mut a.corrector(), &stream), run(&mut b.corrector(), &stream));
}

/// A digest of the weights trained by [`thread_count_probe`]'s configurations.
fn probe_digest() -> String {
    let recording = recording_with_memory(300, 2);
    let mut digest = 0xcbf2_9ce4_8422_2325u64;
    // The default sizes, and a hidden size large enough for gemm to split products between threads.
    for hidden in [16, 64] {
        let config = LstmConfig { hidden, steps: 3, ..LstmConfig::default() };
        let model = Lstm::new(config).train_model(&recording.samples, &NoProgress).unwrap();
        let w = model.weights();
        for values in [&w.input_weights, &w.recurrent_weights, &w.gate_bias, &w.head_weights, &w.skip_weights]
        {
            for v in values.iter() {
                digest = (digest ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    format!("{digest:016x}")
}

/// Run by [`training_does_not_depend_on_the_thread_count`] in child processes.
#[test]
#[ignore = "a helper of training_does_not_depend_on_the_thread_count"]
fn thread_count_probe() {
    println!("LSTM-DIGEST={}", probe_digest());
}

#[test]
fn training_does_not_depend_on_the_thread_count() {
    let exe = std::env::current_exe().unwrap();
    let digest = |threads: &str| -> String {
        let output = std::process::Command::new(&exe)
            .args(["--ignored", "--exact", "thread_count_probe", "--nocapture", "--test-threads=1"])
            .env("RAYON_NUM_THREADS", threads)
            .env("CANDLE_NUM_THREADS", threads)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(output.status.success(), "{stdout}{}", String::from_utf8_lossy(&output.stderr));
        // libtest may print the test's name on the same line before the test's own output.
        let after = stdout.split("LSTM-DIGEST=").nth(1).expect("no digest printed");
        after.split_whitespace().next().unwrap_or_default().to_string()
    };
    let one = digest("1");
    assert_eq!(one, digest("4"));
    assert_eq!(one, probe_digest());
}

#[test]
fn save_and_load_round_trip_gives_identical_outputs() {
    let recording = recording_with_memory(300, 4);
    let corrector = Lstm::new(quick_config(1)).train(&recording.samples, &NoProgress).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let paths = corrector.save(dir.path(), "split-30").unwrap();
    let names: Vec<String> =
        paths.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["split-30.lstm.toml", "split-30.safetensors"]);
    let loaded = LstmModel::load(&paths[0]).unwrap();
    assert_eq!(LstmModel::load(&paths[1]).unwrap(), loaded);
    let record = loaded.training().unwrap();
    assert_eq!(record.config, quick_config(1));
    assert_eq!(record.rows, 300);
    let stream = measurements(&recording);
    let original = Lstm::new(quick_config(1)).train_model(&recording.samples, &NoProgress).unwrap();
    assert_eq!(loaded, original);
    assert_eq!(run(&mut loaded.corrector(), &stream), run(&mut original.corrector(), &stream));
}

#[test]
fn damaged_model_files_are_refused_with_a_reason() {
    let recording = recording_with_memory(200, 4);
    let model = Lstm::new(quick_config(2)).train_model(&recording.samples, &NoProgress).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let paths = model.save(dir.path(), "m").unwrap();
    let good = std::fs::read_to_string(&paths[0]).unwrap();
    for (from, to, expect) in [
        ("format = \"millpose-lstm/1\"", "format = \"millpose-lstm/9\"", "format"),
        ("hidden = 8", "hidden = 9", "shape"),
        ("hidden = 8", "hidden = 0", "hidden"),
        ("\"dyaw\"", "\"dz\"", "inputs"),
        ("gate_order = \"i f g o\"", "gate_order = \"i g f o\"", "gate order"),
        ("weights = \"m.safetensors\"", "weights = \"../m.safetensors\"", "not a file name"),
        ("weights = \"m.safetensors\"", "weights = \"other.safetensors\"", "other.safetensors"),
    ] {
        assert!(good.contains(from), "{from}");
        std::fs::write(&paths[0], good.replacen(from, to, 1)).unwrap();
        let err = LstmModel::load(&paths[0]).unwrap_err().to_string();
        assert!(err.contains(expect), "{from} -> {to}: {err}");
    }
    std::fs::write(&paths[0], &good).unwrap();
    std::fs::write(&paths[1], b"not safetensors").unwrap();
    let err = LstmModel::load(&paths[0]).unwrap_err();
    assert!(matches!(err, Error::BadModelFile { .. }) && err.to_string().contains("safetensors"), "{err}");
}

#[test]
fn too_few_rows_bad_settings_and_non_finite_inputs_are_errors() {
    let recording = recording_with_memory(200, 6);
    let method = Lstm::new(quick_config(0));
    assert_eq!(method.name(), MethodName::Lstm);
    assert_eq!(method.min_training_rows(), 32);
    match method.train(&recording.samples[..31], &NoProgress) {
        Err(Error::TooFewRows { required: 32, actual: 31, .. }) => {}
        Err(e) => panic!("expected TooFewRows, got {e}"),
        Ok(_) => panic!("expected TooFewRows"),
    }
    let mut bad = recording.samples.clone();
    bad[5].torques_nm[2] = f64::NAN;
    match method.train(&bad, &NoProgress) {
        Err(Error::NonFinite { row: 6, column: 9, .. }) => {}
        Err(e) => panic!("expected NonFinite, got {e}"),
        Ok(_) => panic!("expected NonFinite"),
    }
    let mut bad = recording.samples.clone();
    bad[7].truth.position_m.x = f64::INFINITY;
    assert!(matches!(method.train(&bad, &NoProgress), Err(Error::NonFinite { row: 8, column: 1, .. })));
    // Every row a jump: no window to train on.
    let mut jumpy = recording.samples.clone();
    for (i, s) in jumpy.iter_mut().enumerate() {
        s.truth.position_m.x += 0.05 * i as f64;
    }
    assert!(matches!(method.train(&jumpy, &NoProgress), Err(Error::TooFewRows { .. })));
    for config in [
        LstmConfig { hidden: 0, ..quick_config(0) },
        LstmConfig { steps: 0, ..quick_config(0) },
        LstmConfig { learning_rate: f64::NAN, ..quick_config(0) },
        LstmConfig { clip: 0.0, ..quick_config(0) },
        LstmConfig { input_noise: -1.0, ..quick_config(0) },
        LstmConfig { window: 257, ..quick_config(0) },
    ] {
        assert!(matches!(
            Lstm::new(config).train(&recording.samples, &NoProgress),
            Err(Error::InvalidConfig { .. })
        ));
    }
}

/// The longest window trains on a test thread's stack (the backward pass recurses over the graph).
#[test]
fn the_longest_window_trains() {
    let recording = recording_with_memory(600, 10);
    let config = LstmConfig { window: 256, batch: 2, steps: 2, ..LstmConfig::default() };
    Lstm::new(config).train_model(&recording.samples, &NoProgress).unwrap();
}

#[test]
fn corrector_passes_bad_samples_through_and_resets() {
    let recording = recording_with_memory(300, 7);
    let model = Lstm::new(quick_config(3)).train_model(&recording.samples, &NoProgress).unwrap();
    let stream = measurements(&recording);
    let mut corrector = model.clone().corrector();
    let reference = run(&mut corrector, &stream[..50]);
    let state = corrector.state().clone();
    let mut bad = stream[50];
    bad.torques_nm[0] = f64::NAN;
    assert_eq!(corrector.correct(&bad), bad.camera_lm);
    assert_eq!(corrector.state(), &state);
    corrector.reset();
    assert!(corrector.state().hidden.iter().chain(&corrector.state().cell).all(|v| *v == 0.0));
    assert_eq!(run(&mut corrector, &stream[..50]), reference);
}

/// Progress reports the steps of training.
#[test]
fn progress_counts_the_steps() {
    use std::sync::Mutex;
    #[derive(Default)]
    struct Counter(Mutex<(String, u64, u64)>);
    impl Progress for Counter {
        fn start(&self, stage: &str, total: u64) {
            let mut c = self.0.lock().unwrap();
            c.0 = stage.to_string();
            c.1 = total;
        }
        fn advance(&self, steps: u64) {
            self.0.lock().unwrap().2 += steps;
        }
    }
    let counter = Counter::default();
    let recording = recording_with_memory(200, 8);
    Lstm::new(quick_config(0)).train_model(&recording.samples, &counter).unwrap();
    assert_eq!(*counter.0.lock().unwrap(), ("lstm training".to_string(), 30, 30));
}

/// The LSTM learns an error that follows the torques with memory: it beats LM clearly, and the same
/// network trained on windows of one row (so that it never learns to use its state) clearly.
#[test]
fn learns_a_torque_dependent_error_with_memory() {
    let recording = recording_with_memory(5000, 9);
    let config = LstmConfig { steps: 600, ..LstmConfig::default() };
    let memoryless = LstmConfig { window: 1, ..config.clone() };
    let cv = CrossValidationConfig { train_fractions: vec![0.7] };
    let et = |method: &dyn Method| eval::evaluate(&recording, method, &cv, &NoProgress).unwrap().metric.et_mm;
    let (lstm, without_memory, lm) = (et(&Lstm::new(config)), et(&Lstm::new(memoryless)), et(&LmOnly));
    eprintln!("E_T: lstm {lstm:.3} mm, trained on single rows {without_memory:.3} mm, lm {lm:.3} mm");
    assert!(lstm < 0.3 * lm && lstm < 0.5 * without_memory);
}

fn dataset_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MILLPOSE_DATASET")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/dataset"));
    if dir.join("Camera_LM_Milling_3.mat").is_file() {
        Some(dir)
    } else {
        eprintln!("skipped: the public dataset is not at {} (set MILLPOSE_DATASET)", dir.display());
        None
    }
}

/// The paper's protocol (30/50/70 %) on hole-milling: the default recipe beats the paper's LSTM row.
#[test]
fn hole_milling_beats_the_papers_lstm() {
    let Some(dir) = dataset_dir() else { return };
    let recording = dataset::load_process(&dir, Process::HoleMilling).unwrap();
    let result =
        eval::evaluate(&recording, &Lstm::default(), &CrossValidationConfig::default(), &NoProgress).unwrap();
    let paper = paper_figures("hole-milling", MethodName::Lstm).unwrap();
    let m = result.metric;
    eprintln!(
        "hole-milling: E_T {:.3} mm (paper {}), E_R {:.4} deg (paper {}), train {:.1} s per split",
        m.et_mm,
        paper.et_mm,
        m.er_deg,
        paper.er_deg,
        result.splits.iter().map(|s| s.train_secs).sum::<f64>() / result.splits.len() as f64
    );
    assert!(m.et_mm < paper.et_mm && m.er_deg < paper.er_deg, "{m:?}");
}

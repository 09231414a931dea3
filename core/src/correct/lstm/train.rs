//! Training: windows of consecutive training rows, batches with input noise, Adam with cosine decay and
//! global gradient-norm clipping on the candle graph of [`net`](super::net).
//!
//! Determinism: every random draw comes from [`TrainingStream`]s of the seed (initialisation, window
//! starts, noise), and the candle CPU kernels used here give the same bits whatever the thread count:
//! elementwise kernels split their output into chunks, reductions run on one thread, and gemm splits the
//! output matrix into blocks between threads while each block accumulates over the inner dimension in the
//! same order. The integration test `training_does_not_depend_on_the_thread_count` runs training in child
//! processes with one and with two threads and compares the weights bit for bit.

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};

use super::LstmConfig;
use super::features::{FEATURES, FeatureStream, NOISELESS_FEATURES, Standardiser, residual};
use super::model::{LstmModel, LstmWeights, TrainingRecord};
use super::net::LstmNet;
use crate::correct::features::{OUTPUTS, paper_inputs};
use crate::pose::MM_PER_M;
use crate::progress::Progress;
use crate::random::TrainingStream;
use crate::recording::Sample;
use crate::{Error, Result};

/// The precision of training.
const DTYPE: DType = DType::F32;

fn numerical(reason: impl std::fmt::Display) -> Error {
    Error::Numerical { what: "LSTM training".to_string(), reason: reason.to_string() }
}

/// The first non-finite value among the training rows' inputs and truths, as an error.
fn check_finite(training: &[Sample]) -> Result<()> {
    for (row, sample) in training.iter().enumerate() {
        let inputs = paper_inputs(&sample.measurement());
        if let Some(column) = inputs.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                path: "LSTM training inputs".into(),
                row: row + 1,
                column: column + 1,
                value: inputs[column],
            });
        }
        let truth = sample.truth.to_dataset_row();
        if let Some(column) = truth.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                path: "LSTM training ground truth".into(),
                row: row + 1,
                column: column + 1,
                value: truth[column],
            });
        }
    }
    Ok(())
}

/// Starts of the windows of `window` consecutive rows that do not cross a ground-truth jump (a position
/// step above `jump_threshold_mm` between consecutive rows).
pub fn window_starts(training: &[Sample], window: usize, jump_threshold_mm: f64) -> Vec<usize> {
    let n = training.len();
    if window == 0 || n < window {
        return Vec::new();
    }
    // jumps_before[r]: jumps between rows 0..=r (a jump at r separates rows r-1 and r).
    let mut jumps_before = vec![0usize; n];
    for r in 1..n {
        let step_mm = (training[r].truth.position_m - training[r - 1].truth.position_m).norm() * MM_PER_M;
        jumps_before[r] = jumps_before[r - 1] + usize::from(step_mm > jump_threshold_mm);
    }
    (0..=n - window).filter(|&s| jumps_before[s + window - 1] == jumps_before[s]).collect()
}

/// Trains a model on `training` (oldest first) with `config` (already validated).
pub fn train(config: &LstmConfig, training: &[Sample], progress: &dyn Progress) -> Result<LstmModel> {
    check_finite(training)?;
    let mut stream = FeatureStream::new();
    let inputs: Vec<[f64; FEATURES]> = training.iter().map(|s| stream.push(&s.measurement())).collect();
    let targets: Vec<[f64; OUTPUTS]> = training.iter().map(|s| residual(&s.truth, &s.camera_lm)).collect();
    let input_scaling = Standardiser::fit(&inputs);
    let target_scaling = Standardiser::fit(&targets);
    let x: Vec<[f64; FEATURES]> = inputs.iter().map(|r| input_scaling.standardise(r)).collect();
    let y: Vec<[f64; OUTPUTS]> = targets.iter().map(|r| target_scaling.standardise(r)).collect();

    let (window, batch) = (config.window, config.batch);
    let starts = window_starts(training, window, config.jump_threshold_mm);
    if starts.is_empty() {
        return Err(Error::TooFewRows {
            what: format!(
                "an LSTM training window of {window} rows without a ground-truth jump above {} mm",
                config.jump_threshold_mm
            ),
            required: window,
            actual: training.len(),
        });
    }

    let initial =
        LstmWeights::initial(config.hidden, FEATURES, &mut TrainingStream::LstmInit.rng(config.seed));
    let net = LstmNet::new(&initial, DTYPE).map_err(numerical)?;
    let vars = net.vars();
    let params =
        ParamsAdamW { lr: config.learning_rate, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 };
    let mut optimiser = AdamW::new(vars.clone(), params).map_err(numerical)?;
    let mut window_rng = TrainingStream::LstmWindows.rng(config.seed);
    let mut noise_rng = TrainingStream::LstmNoise.rng(config.seed);
    let noisy: [bool; FEATURES] = std::array::from_fn(|k| !NOISELESS_FEATURES.contains(&k));

    let mut xb = vec![0.0f32; window * batch * FEATURES];
    let mut yb = vec![0.0f32; window * batch * OUTPUTS];
    let tail = (config.steps / 20).max(1);
    let mut tail_loss = 0.0;
    progress.start("lstm training", config.steps as u64);
    for step in 0..config.steps {
        let progress_fraction = step as f64 / config.steps as f64;
        let lr = config.learning_rate * 0.5 * (1.0 + (std::f64::consts::PI * progress_fraction).cos());
        optimiser.set_learning_rate(lr);

        // Time-major batch: element (t, b, k) at (t * batch + b) * width + k.
        for b in 0..batch {
            let start = starts[window_rng.below(starts.len())];
            for t in 0..window {
                let xo = (t * batch + b) * FEATURES;
                for (k, value) in x[start + t].iter().enumerate() {
                    let noise = if noisy[k] && config.input_noise > 0.0 {
                        config.input_noise * noise_rng.normal()
                    } else {
                        0.0
                    };
                    xb[xo + k] = (value + noise) as f32;
                }
                let yo = (t * batch + b) * OUTPUTS;
                for (k, value) in y[start + t].iter().enumerate() {
                    yb[yo + k] = *value as f32;
                }
            }
        }
        let (loss, squared_norm) = (|| -> candle_core::Result<(f64, f64)> {
            let xt = Tensor::from_slice(&xb, (window, batch, FEATURES), &Device::Cpu)?.to_dtype(DTYPE)?;
            let yt = Tensor::from_slice(&yb, (window, batch, OUTPUTS), &Device::Cpu)?.to_dtype(DTYPE)?;
            let loss = net.loss(&xt, &yt)?;
            let value = loss.to_dtype(DType::F64)?.to_scalar::<f64>()?;
            let mut grads = loss.backward()?;
            let mut squared_norm = 0.0;
            for v in &vars {
                if let Some(g) = grads.get(v) {
                    squared_norm += g.sqr()?.sum_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()?;
                }
            }
            // As torch.nn.utils.clip_grad_norm_: scale by clip / (norm + 1e-6) when that is below 1.
            let coefficient = config.clip / (squared_norm.sqrt() + 1e-6);
            if coefficient < 1.0 {
                for v in &vars {
                    if let Some(g) = grads.remove(v) {
                        grads.insert(v, (g * coefficient)?);
                    }
                }
            }
            if value.is_finite() && squared_norm.is_finite() {
                optimiser.step(&grads)?;
            }
            Ok((value, squared_norm))
        })()
        .map_err(numerical)?;
        if !(loss.is_finite() && squared_norm.is_finite()) {
            return Err(numerical(format!(
                "the loss is {loss} and the squared gradient norm {squared_norm} at step {}",
                step + 1
            )));
        }
        if step + tail >= config.steps {
            tail_loss += loss / tail as f64;
        }
        progress.advance(1);
    }

    let weights = net.weights().map_err(numerical)?;
    if let Err(reason) = weights.check() {
        return Err(numerical(reason));
    }
    let record = TrainingRecord {
        config: config.clone(),
        rows: training.len(),
        windows: starts.len(),
        final_loss: tail_loss,
    };
    LstmModel::new(weights, input_scaling, target_scaling, Some(record))
}

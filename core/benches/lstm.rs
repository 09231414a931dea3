//! LSTM benchmarks on the public dataset (hole-milling, the smallest shared process).
//!
//! Run: `cargo bench -p millpose-core --bench lstm` (dataset from `$MILLPOSE_DATASET`, else
//! `../shared/dataset`).
//!
//! - `train/lstm/hole-milling-70`: the default recipe (1000 Adam steps on batches of 128 windows of 32
//!   rows) trained on the first 70 % of hole-milling. Goal: under 2 minutes on two cores. One training
//!   takes seconds, so the group measures 10 single trainings in a flat sampling mode (about 3 minutes).
//! - `correct/lstm`: one sample through the trained model (features, standardisation, one LSTM step, head
//!   and skip). Goal: under 10 us.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    reason = "tests and benchmarks fail loudly"
)]

mod common;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use millpose_core::correct::Corrector;
use millpose_core::correct::lstm::Lstm;
use millpose_core::dataset::Process;
use millpose_core::progress::NoProgress;

fn benches(c: &mut Criterion) {
    let Some(recording) = common::load(Process::HoleMilling, "LSTM") else {
        return;
    };
    let train_rows = (0.7 * recording.len() as f64).floor() as usize;
    let training = &recording.samples[..train_rows];
    let method = Lstm::default();

    let mut group = c.benchmark_group("train");
    group.sample_size(10).sampling_mode(SamplingMode::Flat).measurement_time(Duration::from_secs(180));
    group.bench_function("lstm/hole-milling-70", |b| {
        b.iter(|| method.train_model(black_box(training), &NoProgress).unwrap())
    });
    group.finish();

    let mut corrector = method.train_model(training, &NoProgress).unwrap().corrector();
    let stream: Vec<_> = recording.samples.iter().map(|s| s.measurement()).collect();
    // Warm the state up on the training rows, as in evaluation.
    for m in &stream[..train_rows] {
        corrector.correct(m);
    }
    let validation = &stream[train_rows..];
    let mut i = 0;
    c.bench_function("correct/lstm", |b| {
        b.iter(|| {
            i = (i + 1) % validation.len();
            corrector.correct(black_box(&validation[i]))
        })
    });
}

criterion_group!(lstm, benches);
criterion_main!(lstm);

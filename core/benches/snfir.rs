//! SNFIR benchmarks on the public dataset (milling-roll, the largest shared process).
//!
//! Run: `cargo bench -p millpose-core --bench snfir` (dataset from `$MILLPOSE_DATASET`, else
//! `../shared/dataset`). The side-by-side comparison with pysindy's STLSQ on the same library matrix is
//! `python3 scripts/compare_pysindy.py` (see docs/correction.md).
//!
//! - `train/paper/milling-roll-70`: the paper's SNFIR trained on the first 70 % of milling-roll (32 160 rows,
//!   325 columns): Gram matrix, 10 thresholding rounds, on every core (`.../1-thread`: on one).
//!   Goal: 1/70 of pysindy's STLSQ on the same rows (`scripts/compare_pysindy.py`).
//! - `correct/paper`: one sample through a trained model (lag update, library terms, sparse sums). Goal: under
//!   2 us (the paper: 330 us).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    reason = "tests and benchmarks fail loudly"
)]

mod common;

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use millpose_core::correct::Corrector;
use millpose_core::correct::snfir::{Snfir, SnfirConfig};
use millpose_core::dataset::Process;

fn benches(c: &mut Criterion) {
    let Some(recording) = common::load(Process::MillingRoll, "SNFIR") else {
        return;
    };
    let train_rows = (0.7 * recording.len() as f64).floor() as usize;
    let training = &recording.samples[..train_rows];
    for (label, config) in [("paper", SnfirConfig::paper()), ("improved", SnfirConfig::improved())] {
        let method = Snfir::new(config);
        let mut group = c.benchmark_group("train");
        group.sample_size(10);
        group.bench_function(format!("{label}/milling-roll-70"), |b| {
            b.iter(|| method.train_model(black_box(training)).unwrap())
        });
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        group.bench_function(format!("{label}/milling-roll-70/1-thread"), |b| {
            b.iter(|| one.install(|| method.train_model(black_box(training)).unwrap()))
        });
        group.finish();
        let mut corrector = method.train_model(training).unwrap().corrector();
        let validation: Vec<_> = recording.samples[train_rows..].iter().map(|s| s.measurement()).collect();
        let mut i = 0;
        c.bench_function(&format!("correct/{label}"), |b| {
            b.iter(|| {
                i = (i + 1) % validation.len();
                corrector.correct(black_box(&validation[i]))
            })
        });
    }
}

criterion_group!(snfir, benches);
criterion_main!(snfir);

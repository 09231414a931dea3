//! The twin's robot cell against the clock: physics (rapier multibody at 1 kHz), controller (inverse
//! kinematics and inverse dynamics every millisecond), cutting forces and tracker.
//!
//! Run: `cargo bench -p millpose-sim --bench machining`. Goal: at least 20 times faster than real time on
//! the 2-core development machine. `machining/milling-1-5s` simulates 5 s of milling-1 (5000 steps); the
//! real-time factor is 5 s over the time per iteration.

#![allow(clippy::unwrap_used, reason = "benchmarks fail loudly")]

use criterion::{Criterion, criterion_group, criterion_main};
use millpose_core::dataset::Process;
use millpose_core::progress::NoProgress;
use millpose_sim::cell::Cell;
use millpose_sim::machining::{MachiningConfig, simulate};
use millpose_sim::process::paths::ProcessSpec;

fn machining(c: &mut Criterion) {
    let cell = Cell::default();
    let mut group = c.benchmark_group("machining");
    group.sample_size(10);
    for process in [Process::Milling1, Process::MillingRoll] {
        let config = MachiningConfig::new(ProcessSpec::of(process), 5.0);
        group.bench_function(format!("{}-5s", process.name()), |b| {
            b.iter(|| simulate(&cell, &config, &NoProgress).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, machining);
criterion_main!(benches);

//! The hostile-input campaign at full size: every input format millpose reads (MAT-files, images, camera,
//! target and scenario TOML, recording.json, detections, SNFIR and LSTM model files, LSTM weights) fed
//! 100 000 mutated and generated inputs each through the commands' own entry points. Any panic, abort
//! (an input past 1 GiB), hang (past 30 s) or broken check of an accepted input fails it; the table of
//! counts is what the README reports.
//!
//! Run: `cargo bench --bench hostile` (about an hour on 2 cores), or a part of it:
//! `cargo bench --bench hostile -- --count 20000 --format mat --format image --seed 7`.
//! Inputs that panic are kept under `target/hostile/` (or `--work DIR`).

#[path = "fuzz/mod.rs"]
mod fuzz;

use std::path::PathBuf;

fn main() {
    let mut count: u64 = 100_000;
    let mut seed: u64 = 1;
    let mut names: Vec<String> = Vec::new();
    let mut work = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/hostile");
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = |what: &str| {
            args.next().unwrap_or_else(|| {
                eprintln!("{arg} needs {what}");
                std::process::exit(2)
            })
        };
        let number = |text: String, flag: &str| -> u64 {
            text.parse().unwrap_or_else(|_| {
                eprintln!("{flag} takes a whole number, not `{text}`");
                std::process::exit(2)
            })
        };
        match arg.as_str() {
            "--count" => count = number(value("a count"), "--count"),
            "--seed" => seed = number(value("a seed"), "--seed"),
            "--format" => {
                let name = value("a format");
                if !fuzz::formats::names().contains(&name.as_str()) {
                    eprintln!("unknown format `{name}`; the formats: {}", fuzz::formats::names().join(", "));
                    std::process::exit(2);
                }
                names.push(name);
            }
            "--work" => work = PathBuf::from(value("a folder")),
            "--bench" => {}
            other => {
                eprintln!(
                    "unknown argument `{other}`; takes --count N, --seed S, --format NAME (repeatable: {}), --work DIR",
                    fuzz::formats::names().join(", ")
                );
                std::process::exit(2);
            }
        }
    }
    if let Err(e) = std::fs::create_dir_all(&work) {
        eprintln!("cannot create {}: {e}", work.display());
        std::process::exit(2);
    }
    eprintln!(
        "hostile inputs: {count} a format, seed {seed}; the input being tried is in {}",
        work.display()
    );
    let formats = fuzz::formats::formats(&work, &names);
    let mut tallies = Vec::new();
    for format in &formats {
        if let Err(e) = fuzz::formats::check_seeds(format) {
            eprintln!("{e}");
            std::process::exit(1);
        }
        let tally = fuzz::campaign(format, count, seed, &work);
        eprintln!(
            "{}: {} inputs, {} accepted, {} refused, {} panics in {:.1} s",
            tally.format,
            tally.inputs,
            tally.accepted,
            tally.refused,
            tally.panics.len(),
            tally.elapsed.as_secs_f64()
        );
        tallies.push(tally);
    }
    println!("{}", fuzz::table(&tallies));
    let panics: Vec<&String> = tallies.iter().flat_map(|t| &t.panics).filter(|m| !m.is_empty()).collect();
    for t in tallies.iter().filter(|t| t.longest_message > 1000) {
        println!("{}: an error of {} characters: {}...", t.format, t.longest_message, t.longest_example);
    }
    for message in &panics {
        println!("panic: {message}");
    }
    if tallies.iter().any(|t| !t.panics.is_empty()) {
        std::process::exit(1);
    }
}

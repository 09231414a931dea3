//! End-to-end timing of a whole scenario: `millpose run scenarios/milling-1.toml` (19 295 samples at 10 Hz,
//! every frame rendered, detected and solved, every correction method trained and validated, the rerun
//! recording written), with the time of each stage from the run's own report.
//!
//! Run: `cargo bench --bench scenario` (about 10 minutes on a 2-core machine). `MILLPOSE_BENCH_DURATION=S`
//! machines only S seconds; `MILLPOSE_BENCH_SCENARIO=FILE` picks another scenario.

use std::process::Command;
use std::time::Instant;

fn main() {
    let root = env!("CARGO_MANIFEST_DIR");
    let scenario = std::env::var("MILLPOSE_BENCH_SCENARIO")
        .unwrap_or_else(|_| format!("{root}/scenarios/milling-1.toml"));
    let out = std::env::temp_dir().join("millpose-bench-scenario");
    let out_s = out.display().to_string();
    let mut args = vec!["run".to_string(), scenario.clone(), "--out".into(), out_s, "--json".into()];
    if let Ok(d) = std::env::var("MILLPOSE_BENCH_DURATION") {
        args.extend(["--duration".to_string(), d]);
    }
    let start = Instant::now();
    let output = match Command::new(env!("CARGO_BIN_EXE_millpose")).args(&args).output() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("cannot start millpose: {e}");
            std::process::exit(1);
        }
    };
    let wall = start.elapsed().as_secs_f64();
    if !output.status.success() {
        eprintln!("millpose run failed:\n{}", String::from_utf8_lossy(&output.stderr));
        std::process::exit(1);
    }
    let doc: serde_json::Value = match serde_json::from_slice(&output.stdout) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("unreadable report: {e}");
            std::process::exit(1);
        }
    };
    let t = &doc["timings_s"];
    let rows = &doc["processes"][0]["rows"];
    println!("scenario {scenario}: {rows} samples, {} frames", doc["detection"]["frames"]);
    println!(
        "wall {wall:.1} s = frames {:.1} s ({:.1} frames/s; the physics, {:.1} s, runs beside them) + evaluate {:.1} s + recording {:.1} s + setup and files",
        t["frames"].as_f64().unwrap_or(f64::NAN),
        t["frames_per_s"].as_f64().unwrap_or(f64::NAN),
        t["simulate"].as_f64().unwrap_or(f64::NAN),
        t["evaluate"].as_f64().unwrap_or(f64::NAN),
        t["recording"].as_f64().unwrap_or(f64::NAN),
    );
    for m in doc["processes"][0]["methods"].as_array().into_iter().flatten() {
        println!(
            "  {:12} E_T {:.3} mm  E_R {:.3} deg",
            m["method"].as_str().unwrap_or("?"),
            m["et_mm"],
            m["er_deg"]
        );
    }
}

//! The shipped scenario files and `--print-config`: each file states only what differs from the paper's
//! cell, and its resolved configuration, saved anywhere, is the same scenario.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::{Path, PathBuf};

use millpose_sim::scenario::Scenario;
use millpose_sim::twin::{MACHINING_SAMPLE_RATE_HZ, last_update_s};

fn shipped() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 7, "{files:?}");
    files
}

#[test]
fn resolved_configurations_are_the_same_scenarios() {
    let elsewhere = tempfile::tempdir().unwrap();
    for path in shipped() {
        let scenario = Scenario::load(&path).unwrap();
        let text = scenario.resolved_toml(None).unwrap();
        let copy = elsewhere.path().join(path.file_name().unwrap());
        std::fs::write(&copy, &text).unwrap();
        let again = Scenario::load(&copy).unwrap();
        // The same cell, camera, target and rig, bit for bit, from another folder.
        assert_eq!(again.resolved_file(), scenario.resolved_file(), "{}", path.display());
        assert_eq!((again.camera, &again.target), (scenario.camera, &scenario.target), "{}", path.display());
        assert_eq!(again.rig_config(), scenario.rig_config());
        let cell = scenario.cell();
        assert_eq!(again.cell(), cell);
        assert_eq!(again.fb_from_camera(&cell).unwrap(), scenario.fb_from_camera(&cell).unwrap());
        // A shorter run keeps the file's duration (which places the camera) and says how to run it.
        let short = scenario.resolved_toml(Some(12.0)).unwrap();
        assert!(short.contains("--duration 12"), "{short}");
        let again = Scenario::parse(&short, &copy).unwrap();
        assert_eq!(again.resolved_file(), scenario.resolved_file());
    }
}

#[test]
fn process_scenarios_state_only_their_process_seed_and_sync_offset() {
    for path in shipped() {
        let text = std::fs::read_to_string(&path).unwrap();
        let fields: Vec<&str> =
            text.lines().map(|l| l.split('#').next().unwrap().trim()).filter(|l| !l.is_empty()).collect();
        if fields.iter().any(|l| l.starts_with("kind")) {
            continue; // the calibration states its motion and the cell it needs
        }
        let keys: Vec<&str> = fields.iter().map(|l| l.split('=').next().unwrap().trim()).collect();
        // The same cell for every process; a recording's sync offset, where the data shows one, is the
        // only other thing a process scenario states.
        let common = ["name", "description", "process", "duration_s", "seed"];
        let with_offset = [&common[..], &["[sensor]", "pipeline_latency_s"]].concat();
        assert!(keys == common || keys == with_offset, "{}: {keys:?}", path.display());
    }
}

#[test]
fn replay_scenarios_share_one_cell_and_state_only_their_path_and_sync_offset() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/replay");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert_eq!(files.len(), 4, "{files:?}");
    let dataset = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/dataset");
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let keys: Vec<&str> = (text.lines().map(|l| l.split('#').next().unwrap().trim()))
            .filter(|l| !l.is_empty())
            .map(|l| l.split('=').next().unwrap().trim())
            .collect();
        let common = [
            "name",
            "description",
            "process",
            "duration_s",
            "seed",
            "[toolpath]",
            "replay",
            "[errors]",
            "seed",
        ];
        let offset = ["[sensor]", "pipeline_latency_s"];
        let logger = ["[logger]", "rate_hz", "held_rate_hz"];
        let held = ["[logger]", "held_rate_hz"];
        let allowed = [
            common.to_vec(),
            [&common[..], &logger].concat(),
            [&common[..], &held].concat(),
            [&common[..], &offset, &logger].concat(),
        ];
        assert!(allowed.contains(&keys), "{}: {keys:?}", path.display());
        assert!(text.contains("[errors]\nseed = 1\n"), "{}: not the shared cell", path.display());
        // A stated latency is the recording's sync offset in the twin's seconds: `offset_s` counts the
        // dataset's rows as 0.1 s (milling-1 -0.090, `tests/fidelity.rs`; milling-2 -0.090, hole-milling
        // -0.015), and the logger's rows were 1/rate_hz s apart, so latency x rate_hz, the latency in rows, is
        // ten times the offset: 0.92, 0.94 and 0.14 stated against 0.9, 0.9 and 0.15, each within one step of
        // the offset's 5-ms grid, 0.05 of a row (the nominal 0.09 s would be 0.64 and 0.71 on milling-1 and
        // milling-2).
        let file: millpose_sim::scenario::ScenarioFile = toml::from_str(&text).unwrap();
        let offset_rows = match file.process.name() {
            "milling-1" | "milling-2" => 0.9,
            "hole-milling" => 0.15,
            _ => 0.0, // milling-roll's offset is +0.005: its pose is not late
        };
        let rows = file.sensor.pipeline_latency_s * file.logger.rate_hz.unwrap_or(10.0);
        assert!((rows - offset_rows).abs() < 0.05, "{}: {rows:.3} rows of latency", path.display());
        if !dataset.join("Ground_Truth_Milling_1.mat").is_file() {
            eprintln!(
                "skipped loading {}: the public dataset is not at {}",
                path.display(),
                dataset.display()
            );
        } else {
            let mut file: millpose_sim::scenario::ScenarioFile = toml::from_str(&text).unwrap();
            file.duration_s = 1.0;
            let short = Scenario::parse(&toml::to_string(&file).unwrap(), &path).unwrap();
            let replay = short.replay.as_ref().unwrap();
            eprintln!("{}: {:.1} s replayed, {} rows", path.display(), replay.duration_secs(), replay.rows);
            let scenario = Scenario::load(&path).unwrap();
            let replay = scenario.replay.as_ref().unwrap();
            // The whole recording is machined, and its logger takes as many rows as the real one did.
            let d = scenario.file.duration_s;
            assert!(
                (replay.duration_secs() - d).abs() < 0.1,
                "{}: {}",
                path.display(),
                replay.duration_secs()
            );
            let rate = scenario.file.logger.rate_hz.unwrap_or(scenario.file.sample_rate_hz);
            let rows = d * rate + 1.0;
            assert!((rows / replay.rows as f64 - 1.0).abs() < 0.002, "{}: {rows} rows", path.display());
        }
    }
}

#[test]
fn shipped_sweeps_plan_jobs_that_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/sweeps");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let sweep = millpose_sim::sweep::Sweep::load(&path).unwrap();
        let jobs = millpose_sim::sweep::plan(&sweep).unwrap();
        assert!(!jobs.is_empty(), "{}", path.display());
        assert!(jobs.iter().all(|j| Path::new(&j.scenario).is_absolute()), "{}", path.display());
        count += 1;
    }
    assert!(count >= 2, "{count} sweep files in {}", dir.display());
}

/// milling-roll's truth and pose jitter against each other by its recording's `timing_sd_s`. Its rows are
/// the nominal 10 Hz and the twin's camera takes its frames with them, so the twin's jitter is the staleness
/// of the tracker's values: held `held_rate_hz` times a second, each taken at the 100 Hz machining sample
/// nearest its update (`SampleFeed::held`: [`last_update_s`], then the nearest sample). That staleness's RMS over the recording's rows is the real
/// figure: 8.59 ms against 8.56. The twin's clocks are exact and its samples 10 ms apart, so the staleness
/// is a jagged function of the rate: 9.38 ms at 33.6 Hz (a period of sqrt(12) x 8.56 ms before the
/// samples' rounding), 7.07-7.48 at 34 and 37-39 Hz, 5.0 at 35, none at 40 and 50 (they divide the rows
/// evenly). Within 33-42 Hz in steps of 0.5 Hz only 36.5 Hz (8.43) passes the 5 % bound too; the twin's
/// replay at 36.9 Hz reads 8.48 ms.
#[test]
fn milling_roll_holds_the_tracker_as_long_as_its_rows_jitter() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dataset = root.join("../../shared/dataset");
    if !dataset.join("Ground_Truth_Milling_Roll.mat").is_file() {
        eprintln!("skipped: the public dataset is not at {}", dataset.display());
        return;
    }
    let real = millpose_core::dataset::load_suffix(&dataset, "Roll", "milling-roll").unwrap();
    let figures = millpose_core::fidelity::stats(&real).unwrap();
    let text = std::fs::read_to_string(root.join("../scenarios/replay/milling-roll.toml")).unwrap();
    let file: millpose_sim::scenario::ScenarioFile = toml::from_str(&text).unwrap();
    assert!(file.logger.rate_hz.is_none(), "milling-roll's rows are the nominal 10 Hz");
    let period = 1.0 / file.logger.held_rate_hz.unwrap();
    let sample = 1.0 / MACHINING_SAMPLE_RATE_HZ;
    let staleness: Vec<f64> = (0..real.len())
        .map(|k| {
            let t = k as f64 * 0.1;
            t - (last_update_s(t, period) / sample).round() * sample
        })
        .collect();
    let mean = staleness.iter().sum::<f64>() / staleness.len() as f64;
    let rms = (staleness.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / staleness.len() as f64).sqrt();
    let want = figures.timing_sd_s;
    assert!((0.008..0.0095).contains(&want), "the real timing_sd_s moved: {want}");
    assert!((rms / want - 1.0).abs() < 0.05, "staleness {rms} s RMS against the real {want} s");
}

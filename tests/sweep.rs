//! Sweeps end to end: the plan, the local runner (resumable, failures recorded), the table in CSV and
//! Parquet, and the same plan on a local Ray instance giving the same table.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use millpose_core::io::sweep::{JobRecord, JobStatus, SweepJob, SweepSummary};

fn millpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_millpose")).args(args).output().unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// `sweep run-one PLAN --index I --out OUT`.
fn run_one(plan: &Path, index: usize, out: &Path) -> Output {
    let index = index.to_string();
    millpose(&["sweep", "run-one", plan.to_str().unwrap(), "--index", &index, "--out", out.to_str().unwrap()])
}

fn scenario() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/milling-1.toml").display().to_string()
}

/// A sweep file in `dir` with `body` after its name and scenario (each body its own file).
fn sweep_file(dir: &Path, body: &str) -> String {
    let n = std::fs::read_dir(dir).unwrap().count();
    let path = dir.join(format!("sweep{n}.toml"));
    std::fs::write(&path, format!("name = \"t\"\nscenario = \"{}\"\n{body}", scenario())).unwrap();
    path.display().to_string()
}

/// Four short jobs: two camera distances, two seeds (a minute each: the EKF settles in the first split).
const FOUR_JOBS: &str = "duration_s = 60.0\nmethods = [\"lm\", \"ekf\"]\nseeds = [1, 2]\n\
    [parameters]\n\"camera.distance_mm\" = [1400.0, 1800.0]\n";

/// The fields of CSV text (RFC 4180: quoted fields may hold commas, quotes and line breaks).
fn csv_rows(text: &str) -> Vec<Vec<String>> {
    let (mut rows, mut row, mut field, mut quoted) = (Vec::new(), Vec::new(), String::new(), false);
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => row.push(std::mem::take(&mut field)),
            ('\n', false) => {
                row.push(std::mem::take(&mut field));
                rows.push(std::mem::take(&mut row));
            }
            (c, _) => field.push(c),
        }
    }
    rows
}

fn csv_without_run_time(path: &Path) -> Vec<Vec<String>> {
    let rows = csv_rows(&std::fs::read_to_string(path).unwrap());
    let skip = rows[0].iter().position(|c| c == "run_time_s").unwrap();
    rows.into_iter()
        .map(|r| r.into_iter().enumerate().filter(|(k, _)| *k != skip).map(|(_, c)| c).collect())
        .collect()
}

/// The Python with Ray and pyarrow: `$MILLPOSE_PYTHON` (`.ci/run` sets it to its venv), else the venv
/// `.ci/run` makes; `None` (the Ray part skipped, saying so) where neither has them.
fn python_with_ray() -> Option<String> {
    let candidates = [
        std::env::var("MILLPOSE_PYTHON").ok(),
        std::env::var("HOME").ok().map(|h| format!("{h}/.cache/millpose/venv/bin/python")),
    ];
    let found = candidates.into_iter().flatten().find(|p| {
        Command::new(p).args(["-c", "import ray, pyarrow"]).output().is_ok_and(|o| o.status.success())
    });
    if found.is_none() {
        eprintln!(
            "skipped the Ray half: no Python with ray and pyarrow (set MILLPOSE_PYTHON, or run .ci/run once)"
        );
    }
    found
}

#[test]
fn plans_are_json_lines_checked_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let file = sweep_file(dir.path(), FOUR_JOBS);
    let out = millpose(&["sweep", "plan", &file]);
    assert!(out.status.success(), "{}", text(&out));
    let jobs: Vec<SweepJob> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(jobs.len(), 4);
    assert_eq!(jobs[3].id, "job-0003");
    assert_eq!(jobs[2].set, ["camera.distance_mm=1800.0", "seed=1"]);
    let count = millpose(&["sweep", "plan", &file, "--count"]);
    assert_eq!(String::from_utf8_lossy(&count.stdout).trim(), "4");

    let bad = sweep_file(dir.path(), "[parameters]\n\"camera.distance_mm\" = [1500.0, -5.0]\n");
    let out = millpose(&["sweep", "plan", &bad]);
    assert!(!out.status.success());
    assert!(text(&out).contains("job-0001") && text(&out).contains("distance_mm"), "{}", text(&out));
    let out = millpose(&["sweep", "run-one", &file, "--index", "4", "--out", "x"]);
    assert!(!out.status.success() && text(&out).contains("has 4 jobs"), "{}", text(&out));
    let out = millpose(&["sweep", "collect", dir.path().to_str().unwrap()]);
    assert!(!out.status.success() && text(&out).contains("holds no sweep"), "{}", text(&out));

    // A Latin hypercube: one point in each sixth of the range.
    let latin = sweep_file(
        dir.path(),
        "sampling = \"latin\"\nsamples = 6\nseeds = \"per-job\"\n[parameters]\n\"camera.distance_mm\" = { uniform = [1200.0, 1800.0] }\n",
    );
    let out = millpose(&["sweep", "plan", &latin]);
    assert!(out.status.success(), "{}", text(&out));
    let jobs: Vec<SweepJob> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let mut strata: Vec<i64> = jobs
        .iter()
        .map(|j| ((j.overrides["camera.distance_mm"].as_f64().unwrap() - 1200.0) / 100.0) as i64)
        .collect();
    strata.sort_unstable();
    assert_eq!(strata, [0, 1, 2, 3, 4, 5]);
    assert_eq!(jobs.iter().map(|j| j.seed).collect::<Vec<_>>(), [1, 2, 3, 4, 5, 6]);

    // A scenario edited after planning is not run as if it were the planned one.
    let copy = dir.path().join("cell.toml");
    std::fs::copy(scenario(), &copy).unwrap();
    let planned = dir.path().join("planned.toml");
    std::fs::write(&planned, format!("name = \"p\"\nscenario = \"{}\"\nduration_s = 5.0\n", copy.display()))
        .unwrap();
    let plan = dir.path().join("plan.jsonl");
    std::fs::write(&plan, millpose(&["sweep", "plan", planned.to_str().unwrap()]).stdout).unwrap();
    let edited = std::fs::read_to_string(&copy)
        .unwrap()
        .replace("seed = 1", "seed = 1\n[errors]\ncamera_to_base_mm = 3.0");
    std::fs::write(&copy, edited).unwrap();
    let out_dir = dir.path().join("edited");
    let out = run_one(&plan, 0, &out_dir);
    assert!(!out.status.success() && text(&out).contains("not what was planned"), "{}", text(&out));
}

#[test]
fn the_local_runner_and_ray_give_the_same_table_and_a_rerun_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let file = sweep_file(dir.path(), FOUR_JOBS);
    let local = dir.path().join("local");
    let local_s = local.display().to_string();
    let out = millpose(&["sweep", "run", &file, "--jobs", "2", "--out", &local_s]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("4 jobs, 4 ran, 0 failed"), "{}", text(&out));
    let summary: SweepSummary =
        serde_json::from_str(&std::fs::read_to_string(local.join("summary.json")).unwrap()).unwrap();
    assert_eq!((summary.ok, summary.failed, summary.methods.len()), (4, 0, 2));
    let lm = summary.methods[0].et_mm.unwrap();
    let ekf = &summary.methods[1];
    assert!(lm.median > 0.5 && lm.median < 20.0, "{lm:?}");
    assert!(ekf.gain_et_pct.unwrap().median > 20.0, "{ekf:?}");
    assert_eq!(summary.parameters[0].groups.len(), 2);
    for plot in ["errors.png", "gains.png", "et_vs_camera.distance_mm.png"] {
        assert!(local.join("plots").join(plot).is_file(), "{plot}");
    }
    let parquet = std::fs::read(local.join("sweep.parquet")).unwrap();
    assert!(parquet.starts_with(b"PAR1") && parquet.ends_with(b"PAR1"));
    let table = csv_without_run_time(&local.join("sweep.csv"));
    assert_eq!(table.len(), 5);
    assert!(
        table[0].iter().any(|c| c == "ekf_gain_et_pct")
            && table[0].contains(&"camera.distance_mm".to_string())
    );

    // Run again: nothing to do, the records stay as they were.
    let before = std::fs::read(local.join("job-0002/job.json")).unwrap();
    let out = millpose(&["sweep", "run", &file, "--out", &local_s]);
    assert!(out.status.success() && text(&out).contains("4 of 4 jobs are done already"), "{}", text(&out));
    assert_eq!(std::fs::read(local.join("job-0002/job.json")).unwrap(), before);
    // Another plan into the same folder is refused.
    let other = sweep_file(dir.path(), &FOUR_JOBS.replace("1800.0", "1900.0"));
    let out = millpose(&["sweep", "run", &other, "--out", &local_s]);
    assert!(!out.status.success() && text(&out).contains("holds another plan"), "{}", text(&out));
    // A folder another runner holds (here: this test, holding the lock) is refused; once it lets go, the
    // lock file left behind stops nobody.
    let held = std::fs::OpenOptions::new().write(true).open(local.join("sweep.lock")).unwrap();
    held.try_lock().unwrap();
    let out = millpose(&["sweep", "run", &file, "--out", &local_s]);
    assert!(!out.status.success() && text(&out).contains("being run by another"), "{}", text(&out));
    drop(held);
    let out = millpose(&["sweep", "run", &file, "--out", &local_s]);
    assert!(out.status.success() && text(&out).contains("4 of 4 jobs are done already"), "{}", text(&out));

    let Some(python) = python_with_ray() else { return };
    // The Parquet file reads back in pyarrow as the CSV does in Python's csv module.
    let check = format!(
        "import csv, math, pyarrow.parquet as pq\n\
         t = pq.read_table('{0}/sweep.parquet').to_pylist()\n\
         rows = list(csv.DictReader(open('{0}/sweep.csv')))\n\
         assert len(t) == len(rows) == 4, (len(t), len(rows))\n\
         for a, b in zip(t, rows):\n\
         \x20   assert list(a) == list(b), (list(a), list(b))\n\
         \x20   for k, v in a.items():\n\
         \x20       w = b[k]\n\
         \x20       assert (v is None and w == '') or str(v) == w or (isinstance(v, float) and math.isclose(v, float(w), rel_tol=0, abs_tol=0)), (k, v, w)\n\
         print('parquet ok')\n",
        local.display()
    );
    let out = Command::new(&python).args(["-c", &check]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));

    let ray = dir.path().join("ray");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts/sweep_ray.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(&file)
        .args(["--num-cpus", "2", "--out"])
        .arg(&ray)
        .args(["--millpose", env!("CARGO_BIN_EXE_millpose")])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("4 jobs, 4 ran, 0 failed"), "{}", text(&out));
    assert_eq!(csv_without_run_time(&ray.join("sweep.csv")), table);
}

#[test]
fn a_failed_job_is_a_row_with_its_error_and_the_sweep_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    // 2 s machine 20 samples: too few for the splits; 20 s are enough.
    let file =
        sweep_file(dir.path(), "methods = [\"lm\", \"ekf\"]\n[parameters]\n\"duration_s\" = [2.0, 20.0]\n");
    let out_dir = dir.path().join("out");
    let out = millpose(&["sweep", "run", &file, "--out", out_dir.to_str().unwrap()]);
    // Both jobs ran; the sweep ends with 2, the status of a sweep with failed jobs.
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("2 jobs, 1 ran, 1 failed"), "{}", text(&out));
    assert!(text(&out).contains("1 of 2 jobs failed"), "{}", text(&out));
    let record: JobRecord =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("job-0000/job.json")).unwrap()).unwrap();
    assert_eq!(record.status, JobStatus::Failed);
    assert!(record.error.as_deref().unwrap().contains("run longer"), "{record:?}");
    let rows = csv_rows(&std::fs::read_to_string(out_dir.join("sweep.csv")).unwrap());
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[1][..3], ["job-0000", "0", "failed"]);
    assert!(rows[1][3].contains("run longer"), "{:?}", rows[1]);
    assert_eq!(rows[2][..4], ["job-0001", "1", "ok", ""]);
    // The swept duration_s has a column of its own beside the seconds machined.
    let column = |name: &str| rows[0].iter().position(|c| c == name).unwrap();
    assert_eq!(rows[0].iter().filter(|c| c.as_str() == "duration_s").count(), 1);
    assert_eq!(
        (rows[2][column("set.duration_s")].as_str(), rows[2][column("duration_s")].as_str()),
        ("20.0", "20.0")
    );

    // run-one reports the failure with its exit status; a job left without a record is "missing".
    let plan = out_dir.join("plan.jsonl");
    let out = run_one(&plan, 0, &out_dir);
    assert!(!out.status.success() && text(&out).contains("job-0000 failed"), "{}", text(&out));
    std::fs::remove_file(out_dir.join("job-0001/job.json")).unwrap();
    let out = millpose(&["sweep", "collect", out_dir.to_str().unwrap(), "--json"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let summary: SweepSummary = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!((summary.ok, summary.failed, summary.missing), (0, 1, 1));
}

//! Sweep files (`SWEEP.toml`): one study of many cells, a base scenario with some of its fields drawn or
//! stepped, and the plan of its jobs ([`plan`]). Running the jobs is the command line's (`millpose sweep`).
//!
//! ```toml
//! name = "m1-calibration"                   # the study (its folder, its table)
//! description = "hand-eye error and camera distance on milling-1"
//! scenario = "../scenarios/milling-1.toml"  # the base scenario, relative to this file
//! duration_s = 120.0                        # seconds machined per job (default: the scenario's)
//! methods = ["lm", "ekf", "snfir-paper"]    # default: the scenario's [evaluation] methods
//! sampling = "latin"                        # grid (default), random or latin (Latin hypercube)
//! samples = 24                              # random, latin: the points drawn
//! plan_seed = 1                             # random, latin: the seed of the draw of the points
//! seeds = "per-job"                         # or [1, 2, 3], or { first = 1, count = 3 } (default: the scenario's)
//!
//! [set]                                     # fields with one value in every job
//! "evaluation.train_fractions" = [0.7]
//!
//! [parameters]                              # dotted paths into the scenario, as `run --set` takes them
//! "errors.camera_to_base_deg" = { uniform = [0.0, 1.0] }
//! "camera.distance_mm" = [1200.0, 1500.0, 2000.0, 2500.0]
//! "errors.camera_to_base_mm" = { from = 0.5, to = 3.0, steps = 6 }
//! "errors.focal_length_rel" = { log_uniform = [0.0005, 0.01] }
//! ```
//!
//! A parameter is a list of values, a range `{ from, to, steps }` (evenly spaced, both ends included;
//! whole numbers where the ends and the step are), or a distribution (`uniform = [a, b]`, `log_uniform =
//! [a, b]`, only for `random` and `latin`). `grid` takes every combination of the parameters' values (in
//! the order of their names, the last varying fastest); `random` draws `samples` points, each parameter
//! independently (a list or a range: one of its values, each as likely); `latin` draws them so that each
//! parameter's range (or list) is cut into `samples` equal strata with one point in each. Every point runs
//! with every seed of `seeds` (the same cells drawn for every point: paired comparisons), or, with
//! `"per-job"`, each job with its own seed (the scenario's seed plus the job's index: independent cells).
//! The jobs are numbered point by point, the seeds innermost.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use millpose_core::correct::MethodName;
use millpose_core::io::sweep::{SweepJob, digest, set_values};
use millpose_core::limits::{check_file_name, shown};
use millpose_core::random::splitmix::SplitMix64;

use crate::scenario::{Scenario, ScenarioKind};

mod parse;

use crate::{Error, Result};
use parse::{check_path, check_paths, parse_seeds, parse_spec};

/// Most jobs a sweep may plan.
pub const MAX_SWEEP_JOBS: usize = 100_000;

millpose_core::named_enum! {
    /// How a sweep chooses its points.
    #[derive(Default)]
    pub enum Sampling ("sampling") {
        /// Every combination of the parameters' values.
        #[default]
        Grid = "grid",
        /// `samples` points, each parameter drawn independently.
        Random = "random",
        /// `samples` points of a Latin hypercube: each parameter's range cut into `samples` strata, one
        /// point in each.
        Latin = "latin",
    }
}

/// A sweep as written in its file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// The study's name.
    pub name: String,
    /// What it studies, one line.
    #[serde(default)]
    pub description: String,
    /// The base scenario, relative to the sweep file.
    pub scenario: PathBuf,
    /// Seconds machined per job (default: the scenario's `duration_s`).
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// The methods (default: the scenario's `[evaluation] methods`).
    #[serde(default)]
    pub methods: Option<Vec<MethodName>>,
    /// How the points are chosen.
    #[serde(default)]
    pub sampling: Sampling,
    /// `random`, `latin`: how many points.
    #[serde(default)]
    pub samples: Option<usize>,
    /// `random`, `latin`: the seed of the points' draw.
    #[serde(default = "default_plan_seed")]
    pub plan_seed: u64,
    /// The seeds of each point (see the module's documentation).
    #[serde(default)]
    pub seeds: Option<toml::Value>,
    /// Fields set to one value in every job (dotted path to value), without editing the base scenario.
    #[serde(default)]
    pub set: toml::Table,
    /// The swept fields.
    #[serde(default)]
    pub parameters: toml::Table,
}

fn default_plan_seed() -> u64 {
    1
}

/// One swept field.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameter {
    /// Dotted path into the scenario.
    pub path: String,
    /// Its values or distribution.
    pub spec: Spec,
}

/// The values a parameter takes.
#[derive(Clone, Debug, PartialEq)]
pub enum Spec {
    /// These values (a list, or a range's steps).
    Values(Vec<toml::Value>),
    /// Uniform in `[a, b]`.
    Uniform(f64, f64),
    /// Log-uniform in `[a, b]` (both positive).
    LogUniform(f64, f64),
}

impl Spec {
    /// The value at `u` in `[0, 1)` of the parameter's range (its CDF's inverse).
    fn at(&self, u: f64) -> toml::Value {
        match self {
            Spec::Values(values) => {
                let k = ((u * values.len() as f64) as usize).min(values.len() - 1);
                values[k].clone()
            }
            Spec::Uniform(a, b) => toml::Value::Float(a + u * (b - a)),
            Spec::LogUniform(a, b) => toml::Value::Float((a.ln() + u * (b.ln() - a.ln())).exp()),
        }
    }
}

/// How the seeds are given.
#[derive(Clone, Debug, PartialEq)]
pub enum Seeds {
    /// Every point with each of these.
    List(Vec<u64>),
    /// Each job its own: the scenario's seed plus the job's index.
    PerJob,
}

/// A sweep file read and checked: its parameters and seeds interpreted, the base scenario found.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The file.
    pub file: SweepFile,
    /// Where it was read from.
    pub path: PathBuf,
    /// The base scenario, absolute.
    pub scenario_path: PathBuf,
    /// The swept fields, in the order of their names.
    pub parameters: Vec<Parameter>,
    /// The seeds.
    pub seeds: Option<Seeds>,
    /// The fields of `[set]` (dotted path, value), in the order of their names.
    pub fixed: Vec<(String, toml::Value)>,
}

impl Sweep {
    /// Reads and checks a sweep file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = millpose_core::limits::read_text_capped(path, millpose_core::limits::MAX_TEXT_FILE_BYTES)?;
        Self::parse(&text, path)
    }

    /// Parses sweep text (`path` names it in errors and anchors the scenario's path).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::config(format!("sweep {}", path.display()), reason);
        let file: SweepFile =
            toml::from_str(text).map_err(|e| bad(millpose_core::limits::toml_error(&e, text)))?;
        check_file_name(&file.name).map_err(|e| bad(format!("name {e}")))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let joined = dir.join(&file.scenario);
        let scenario_path = std::fs::canonicalize(&joined).map_err(|e| {
            bad(format!(
                "scenario = {}: {} ({e})",
                shown(&file.scenario.display().to_string()),
                shown(&joined.display().to_string())
            ))
        })?;
        if let Some(d) = file.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            return Err(bad(format!("duration_s = {d} is not a positive number of seconds")));
        }
        if let Some(methods) = &file.methods {
            if methods.is_empty() {
                return Err(bad("methods is empty".into()));
            }
            if let Some(twice) =
                methods.iter().enumerate().find_map(|(i, m)| methods[..i].contains(m).then_some(m))
            {
                return Err(bad(format!("methods names {twice} twice")));
            }
        }
        let mut parameters = Vec::new();
        for (path, value) in &file.parameters {
            let spec =
                parse_spec(path, value).map_err(|e| bad(format!("[parameters] {}: {e}", shown(path))))?;
            parameters.push(Parameter { path: path.clone(), spec });
        }
        let swept: Vec<&str> = parameters.iter().map(|p| p.path.as_str()).collect();
        check_paths(&swept).map_err(|e| bad(format!("[parameters] {e}")))?;
        for path in file.set.keys() {
            check_path(path).map_err(|e| bad(format!("[set] {}: {e}", shown(path))))?;
        }
        let all: Vec<&str> = swept.iter().copied().chain(file.set.keys().map(String::as_str)).collect();
        check_paths(&all).map_err(|e| bad(format!("[set] and [parameters]: {e}")))?;
        if let Some(path) = file.set.keys().find(|f| swept.contains(&f.as_str())) {
            return Err(bad(format!("{} is both in [set] and in [parameters]", shown(path))));
        }
        let fixed = file.set.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        match (file.sampling, file.samples) {
            (Sampling::Grid, Some(_)) => {
                return Err(bad(
                    "samples is for sampling = \"random\" or \"latin\"; a grid takes every combination"
                        .into(),
                ));
            }
            (Sampling::Random | Sampling::Latin, None) => {
                return Err(bad(format!(
                    "sampling = \"{}\" needs samples = N, the points drawn",
                    file.sampling
                )));
            }
            (Sampling::Random | Sampling::Latin, Some(0)) => {
                return Err(bad("samples must be at least 1".into()));
            }
            (Sampling::Random | Sampling::Latin, Some(_)) if parameters.is_empty() => {
                return Err(bad(format!(
                    "sampling = \"{}\" draws the parameters: [parameters] is empty",
                    file.sampling
                )));
            }
            _ => {}
        }
        if file.sampling == Sampling::Grid
            && let Some(p) = parameters.iter().find(|p| !matches!(p.spec, Spec::Values(_)))
        {
            return Err(bad(format!(
                "[parameters] {}: a distribution needs sampling = \"random\" or \"latin\" (a grid steps through a list or a range {{ from, to, steps }})",
                shown(&p.path)
            )));
        }
        let seeds =
            file.seeds.as_ref().map(parse_seeds).transpose().map_err(|e| bad(format!("seeds: {e}")))?;
        Ok(Self { file, path: path.to_path_buf(), scenario_path, parameters, seeds, fixed })
    }

    /// The points: each a value for every parameter, in the parameters' order.
    pub fn points(&self) -> Result<Vec<Vec<toml::Value>>> {
        let bad = |reason: String| Error::config(format!("sweep {}", self.path.display()), reason);
        match self.file.sampling {
            Sampling::Grid => {
                let lists: Vec<&Vec<toml::Value>> = (self.parameters.iter())
                    .filter_map(|p| match &p.spec {
                        Spec::Values(v) => Some(v),
                        _ => None,
                    })
                    .collect();
                let count = lists
                    .iter()
                    .try_fold(1usize, |n, l| n.checked_mul(l.len()).filter(|n| *n <= MAX_SWEEP_JOBS));
                if count.is_none() {
                    return Err(bad(format!("the grid has more than {MAX_SWEEP_JOBS} points")));
                }
                let mut points = vec![Vec::new()];
                for list in lists {
                    points = (points.iter())
                        .flat_map(|point| {
                            list.iter().map(move |v| {
                                let mut p = point.clone();
                                p.push(v.clone());
                                p
                            })
                        })
                        .collect();
                }
                Ok(points)
            }
            Sampling::Random | Sampling::Latin => {
                let n = self.file.samples.unwrap_or(1);
                if n > MAX_SWEEP_JOBS {
                    return Err(bad(format!("samples = {n} is more than {MAX_SWEEP_JOBS}")));
                }
                let mut rng = SplitMix64::new(self.file.plan_seed);
                let mut columns = Vec::with_capacity(self.parameters.len());
                for p in &self.parameters {
                    let units: Vec<f64> = if self.file.sampling == Sampling::Random {
                        (0..n).map(|_| rng.uniform()).collect()
                    } else {
                        // One point in each of n strata, the strata in a random order.
                        let mut strata: Vec<usize> = (0..n).collect();
                        for i in (1..n).rev() {
                            let j = (rng.uniform() * (i + 1) as f64) as usize;
                            strata.swap(i, j.min(i));
                        }
                        strata.iter().map(|&s| (s as f64 + rng.uniform()) / n as f64).collect()
                    };
                    columns.push(units.iter().map(|&u| p.spec.at(u)).collect::<Vec<_>>());
                }
                Ok((0..n).map(|i| columns.iter().map(|c| c[i].clone()).collect()).collect())
            }
        }
    }
}

/// The plan of a sweep: every job, each checked by loading its scenario as it will run.
pub fn plan(sweep: &Sweep) -> Result<Vec<SweepJob>> {
    let points = sweep.points()?;
    let bad = |reason: String| Error::config(format!("sweep {}", sweep.path.display()), reason);
    let text = millpose_core::limits::read_text_capped(
        &sweep.scenario_path,
        millpose_core::limits::MAX_TEXT_FILE_BYTES,
    )?;
    let base = Scenario::parse(&text, &sweep.scenario_path)?;
    let per_point = match &sweep.seeds {
        Some(Seeds::List(list)) => list.len(),
        _ => 1,
    };
    let total = points.len().checked_mul(per_point).filter(|n| *n <= MAX_SWEEP_JOBS).ok_or_else(|| {
        bad(format!("{} points x {per_point} seeds is more than {MAX_SWEEP_JOBS} jobs", points.len()))
    })?;
    let width = total.saturating_sub(1).to_string().len().max(4);
    let mut jobs = Vec::with_capacity(total);
    for point in &points {
        for k in 0..per_point {
            let index = jobs.len();
            let seed = match &sweep.seeds {
                None => base.file.seed,
                Some(Seeds::List(list)) => list[k],
                Some(Seeds::PerJob) => base.file.seed.checked_add(index as u64).ok_or_else(|| {
                    bad(format!("the scenario's seed {} plus {index} jobs overflows", base.file.seed))
                })?,
            };
            let mut overrides = std::collections::BTreeMap::new();
            let swept = sweep.parameters.iter().map(|p| &p.path).zip(point);
            for (path, value) in swept.chain(sweep.fixed.iter().map(|(k, v)| (k, v))) {
                let json = serde_json::to_value(value)
                    .map_err(|e| bad(format!("[parameters] {}: {e}", shown(path))))?;
                overrides.insert(path.clone(), json);
            }
            let set = set_values(&overrides, seed).map_err(|e| bad(format!("[parameters] {e}")))?;
            let id = format!("job-{index:0width$}");
            let scenario = Scenario::parse_with(&text, &sweep.scenario_path, &set)
                .map_err(|e| bad(format!("{id} (--set {}): {e}", set.join(" --set "))))?;
            if scenario.file.kind != ScenarioKind::Machining {
                return Err(bad(format!(
                    "{id}: a sweep runs machining scenarios; {} is a {} scenario",
                    sweep.scenario_path.display(),
                    scenario.file.kind
                )));
            }
            let digest = digest(&scenario.resolved_toml(None)?);
            if let Some(d) = sweep.file.duration_s
                && d > scenario.file.duration_s
            {
                return Err(bad(format!(
                    "{id}: duration_s = {d} is longer than its scenario's duration_s ({} s)",
                    scenario.file.duration_s
                )));
            }
            jobs.push(SweepJob {
                id,
                index,
                sweep: sweep.file.name.clone(),
                scenario: sweep.scenario_path.display().to_string(),
                overrides,
                seed,
                duration_s: sweep.file.duration_s,
                methods: sweep.file.methods.clone(),
                set,
                digest: Some(digest),
            });
        }
    }
    Ok(jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep(body: &str) -> Result<Sweep> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/sweep.toml");
        Sweep::parse(&format!("name = \"s\"\nscenario = \"milling-1.toml\"\nduration_s = 30.0\n{body}"), &dir)
    }

    fn values(points: &[Vec<toml::Value>], k: usize) -> Vec<f64> {
        points.iter().map(|p| p[k].as_float().or(p[k].as_integer().map(|i| i as f64)).unwrap()).collect()
    }

    #[test]
    fn a_grid_takes_every_combination_with_every_seed() {
        let s = sweep(
            "seeds = [4, 5]\n[parameters]\n\"camera.distance_mm\" = { from = 1000, to = 2000, steps = 3 }\n\"errors.camera_to_base_deg\" = [0.1, 0.5]\n",
        )
        .unwrap();
        let jobs = plan(&s).unwrap();
        assert_eq!(jobs.len(), 12);
        assert_eq!(jobs[0].id, "job-0000");
        assert_eq!(jobs[11].index, 11);
        assert_eq!(jobs[0].set, ["camera.distance_mm=1000", "errors.camera_to_base_deg=0.1", "seed=4"]);
        assert_eq!(jobs[1].seed, 5);
        assert_eq!(jobs[2].set[1], "errors.camera_to_base_deg=0.5");
        assert_eq!(jobs[4].overrides["camera.distance_mm"], serde_json::json!(1500));
        assert!(jobs.iter().all(|j| j.duration_s == Some(30.0) && j.scenario.ends_with("milling-1.toml")));
    }

    #[test]
    fn a_latin_hypercube_puts_one_point_in_each_stratum() {
        let s = sweep(
            "sampling = \"latin\"\nsamples = 10\nplan_seed = 3\nseeds = \"per-job\"\n[parameters]\n\"camera.distance_mm\" = { uniform = [1000.0, 3000.0] }\n\"errors.focal_length_rel\" = { log_uniform = [0.0001, 0.01] }\n",
        )
        .unwrap();
        let points = s.points().unwrap();
        assert_eq!(points.len(), 10);
        let mut strata: Vec<usize> =
            values(&points, 0).iter().map(|d| ((d - 1000.0) / 200.0) as usize).collect();
        strata.sort_unstable();
        assert_eq!(strata, (0..10).collect::<Vec<_>>());
        let mut decades: Vec<usize> =
            values(&points, 1).iter().map(|f| ((f.log10() + 4.0) / 0.2) as usize).collect();
        decades.sort_unstable();
        assert_eq!(decades, (0..10).collect::<Vec<_>>());
        let jobs = plan(&s).unwrap();
        assert_eq!(jobs.iter().map(|j| j.seed).collect::<Vec<_>>(), (1..=10).collect::<Vec<_>>());
        // The same file plans the same jobs; another plan_seed others.
        assert_eq!(plan(&s).unwrap(), jobs);
        let other = sweep(
            "sampling = \"latin\"\nsamples = 10\nplan_seed = 4\n[parameters]\n\"camera.distance_mm\" = { uniform = [1000.0, 3000.0] }\n",
        )
        .unwrap();
        assert_ne!(values(&other.points().unwrap(), 0), values(&points, 0));
    }

    #[test]
    fn random_draws_stay_in_their_ranges_and_lists() {
        let s = sweep(
            "sampling = \"random\"\nsamples = 50\n[parameters]\n\"camera.distance_mm\" = [1200.0, 2400.0]\n\"errors.camera_to_base_mm\" = { uniform = [0.5, 1.5] }\n",
        )
        .unwrap();
        let points = s.points().unwrap();
        let d = values(&points, 0);
        assert!(d.iter().all(|x| *x == 1200.0 || *x == 2400.0) && d.contains(&1200.0) && d.contains(&2400.0));
        assert!(values(&points, 1).iter().all(|x| (0.5..=1.5).contains(x)));
    }

    #[test]
    fn fixed_fields_are_in_every_job() {
        let s = sweep("[set]\n\"evaluation.train_fractions\" = [0.7]\n[parameters]\n\"camera.distance_mm\" = [1400.0, 1800.0]\n")
            .unwrap();
        let jobs = plan(&s).unwrap();
        assert_eq!(jobs.len(), 2);
        assert_eq!(jobs[1].set, ["camera.distance_mm=1800.0", "evaluation.train_fractions=[0.7]", "seed=1"]);
        for (body, expected) in [
            ("[set]\n\"errors.x\" = 1.0\n[parameters]\n\"errors.x\" = [1.0]\n", "both"),
            ("[set]\n\"errors\" = {}\n[parameters]\n\"errors.x\" = [1.0]\n", "lies inside"),
            ("[set]\n\"seed\" = 3\n", "seeds"),
        ] {
            let e = sweep(body).unwrap_err().to_string();
            assert!(e.contains(expected), "{body}: {e}");
        }
    }

    #[test]
    fn bad_sweeps_say_what_is_wrong() {
        let cases = [
            (
                "[parameters]\n\"errors.camera_to_base_mm\" = { uniform = [0, 1] }\n",
                "needs sampling = \"random\"",
            ),
            ("sampling = \"latin\"\n[parameters]\n\"seed\" = [1]\n", "seeds"),
            ("sampling = \"latin\"\n", "needs samples"),
            ("samples = 3\n", "for sampling"),
            ("[parameters]\n\"errors.camera_to_base_mm\" = 2.0\n", "is one value"),
            ("[parameters]\n\"errors.camera_to_base_mm\" = []\n", "empty"),
            ("[parameters]\n\"errors.x\" = { from = 1, to = 2 }\n", "a range"),
            ("[parameters]\n\"errors.x\" = { from = 1, to = 2, steps = 1 }\n", "at least 2"),
            ("[parameters]\n\"errors\" = [1]\n\"errors.x\" = [2]\n", "lies inside"),
            (
                "sampling = \"random\"\nsamples = 2\n[parameters]\n\"a\" = { log_uniform = [0, 1] }\n",
                "above 0",
            ),
            ("seeds = [1, 1]\n", "twice"),
            ("seeds = \"all\"\n", "per-job"),
            ("seeds = { first = 1, count = 0 }\n", "count"),
            ("colour = 3\n", "colour"),
            ("methods = [\"lm\", \"lm\"]\n", "twice"),
            ("methods = [\"kalman\"]\n", "unknown method"),
        ];
        for (body, expected) in cases {
            let e = sweep(body).and_then(|s| plan(&s)).unwrap_err().to_string();
            assert!(e.contains(expected), "{body}: {e}");
        }
    }

    #[test]
    fn jobs_whose_scenario_would_not_load_are_named_at_planning() {
        let s = sweep("[parameters]\n\"errors.camera_to_base_mm\" = [1.0, -1.0]\n").unwrap();
        let e = plan(&s).unwrap_err().to_string();
        assert!(e.contains("job-0001") && e.contains("errors.camera_to_base_mm=-1.0"), "{e}");
        let s = sweep("[parameters]\n\"errors.no_such_field\" = [1.0]\n").unwrap();
        assert!(plan(&s).unwrap_err().to_string().contains("no_such_field"));
        let s = sweep("[parameters]\n\"duration_s\" = [10.0, 20.0]\n").unwrap();
        assert!(plan(&s).unwrap_err().to_string().contains("longer than its scenario"));
        let e = Sweep::parse("name = \"s\"\nscenario = \"nope.toml\"\n", Path::new("/tmp/x/sweep.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope.toml"), "{e}");
    }
}

//! SNFIR: sparse nonlinear finite impulse response regression (paper Section 2.4).
//!
//! The corrected pose at time t is a combination of library terms built from the LM pose and the joint
//! torques at t, t-1, ... ([`library`]), fitted on normal equations built once ([`gram`]).
//!
//! Two modes:
//! - `snfir-paper` ([`SnfirConfig::paper`]): exactly the paper's method: raw inputs in mm, deg and N m,
//!   lags 0 and 1 (325 columns), target the ground-truth pose, sequentially thresholded least squares with
//!   threshold 1e-4 on raw coefficients and 10 rounds ([`stlsq()`]).
//! - `snfir` ([`SnfirConfig::improved`]): standardised inputs, a longer linear memory, quadratic terms of
//!   clipped inputs and differences, the correction `truth - LM` as target, segments at fast moves, and a
//!   group ridge whose quadratic penalty is chosen by cross validation inside the training rows
//!   ([`ridge_cv`]).

pub mod gram;
pub mod history;
pub mod library;
pub mod model;
pub mod ridge_cv;
pub mod solve;
pub mod stlsq;

use crate::correct::features::{INPUTS, OUTPUTS, paper_inputs, paper_outputs};
use crate::correct::{Corrector, Method, MethodName};
use crate::progress::Progress;
use crate::recording::Sample;
use crate::stats::quantile_linear;
use crate::{Error, Result};
use gram::{GramPlan, GramSystem};
use history::{InputHistory, InputScaling};
use library::{Library, VariableKind};
use model::SnfirModel;
use ridge_cv::RidgeCvConfig;
use stlsq::{StlsqConfig, stlsq};

/// Which library to build.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LibraryShape {
    /// The paper's: every input at lags 0..=lags, all their quadratic monomials.
    Paper {
        /// Lags k.
        lags: usize,
    },
    /// The improved one ([`Library::improved`]).
    Improved {
        /// Lags of the LM pose in the linear terms.
        pose_lags: usize,
        /// Lags of the torques in the linear terms.
        torque_lags: usize,
    },
}

/// How the coefficients are fitted.
#[derive(Clone, Debug, PartialEq)]
pub enum Fit {
    /// Sequentially thresholded least squares.
    Stlsq(StlsqConfig),
    /// Cross-validated group ridge.
    RidgeCv(RidgeCvConfig),
}

/// Segments at fast moves: a step of the LM position above `multiple` times the `quantile` of the training
/// steps starts a new segment (lags do not reach back across it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JumpGuard {
    /// Quantile of the training steps (in [0, 1]).
    pub quantile: f64,
    /// Multiple of that quantile.
    pub multiple: f64,
}

/// Settings of SNFIR training.
#[derive(Clone, Debug, PartialEq)]
pub struct SnfirConfig {
    /// Name in reports.
    pub name: MethodName,
    /// The library.
    pub library: LibraryShape,
    /// Standardise each input with the training mean and standard deviation.
    pub standardise: bool,
    /// Regress the correction `truth - LM` instead of the pose itself.
    pub residual: bool,
    /// Segments at fast moves (`None`: one segment).
    pub jump_guard: Option<JumpGuard>,
    /// The fit.
    pub fit: Fit,
}

impl SnfirConfig {
    /// The paper's method, unchanged.
    pub fn paper() -> Self {
        Self {
            name: MethodName::SnfirPaper,
            library: LibraryShape::Paper { lags: 1 },
            standardise: false,
            residual: false,
            jump_guard: None,
            fit: Fit::Stlsq(StlsqConfig::default()),
        }
    }

    /// The improved mode, and why each change is there:
    /// - inputs standardised with training statistics, so that one penalty means the same on every column;
    /// - linear terms of the LM pose at lags 0..=8 and the torques at 0..=1 (the camera error is strongly
    ///   autocorrelated: a longer linear memory of the LM pose helps, of the torques it does not);
    /// - quadratic terms of the inputs and their first differences at t (the same span as the paper's
    ///   products of x(t) and x(t-1), but a ridge treats the slow part and the fast part separately), each
    ///   clipped to its training range so that validation rows outside it cannot blow the products up;
    /// - target `truth - LM`, so that the penalty shrinks towards "no correction" rather than towards 0;
    /// - a fast move (an LM step above five times the 99.9th percentile of the training steps, as between
    ///   the three repeats of milling-roll) starts a new segment: lags do not reach back across it;
    /// - group ridge instead of thresholding (thresholding standardised coefficients removed little and
    ///   cost accuracy): no penalty on the constant, 1e-6 on linear terms, and the quadratic penalty chosen
    ///   per output group from 1e-4 .. 1e6 by rolling-origin cross validation on the training rows only
    ///   ([`ridge_cv`]). 1e6 effectively removes the quadratic terms, which hole-milling ends up choosing.
    pub fn improved() -> Self {
        Self {
            name: MethodName::Snfir,
            library: LibraryShape::Improved { pose_lags: 8, torque_lags: 1 },
            standardise: true,
            residual: true,
            jump_guard: Some(JumpGuard { quantile: 0.999, multiple: 5.0 }),
            fit: Fit::RidgeCv(RidgeCvConfig::default()),
        }
    }

    fn empty_library(&self) -> Result<Library> {
        let too_many = |lags: usize| lags > library::MAX_LAGS;
        match self.library {
            LibraryShape::Paper { lags } if !too_many(lags) => Ok(Library::paper(lags)),
            LibraryShape::Improved { pose_lags, torque_lags }
                if !too_many(pose_lags) && !too_many(torque_lags) =>
            {
                Ok(Library::improved(pose_lags, torque_lags))
            }
            _ => Err(Error::config("SNFIR lags", format!("at most {} are supported", library::MAX_LAGS))),
        }
    }
}

/// The SNFIR method with its settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Snfir {
    /// Settings.
    pub config: SnfirConfig,
}

impl Snfir {
    /// SNFIR with `config`.
    pub fn new(config: SnfirConfig) -> Self {
        Self { config }
    }

    /// Trains a model on `training` (oldest first).
    pub fn train_model(&self, training: &[Sample]) -> Result<SnfirModel> {
        let config = &self.config;
        let mut library = config.empty_library()?;
        if let Fit::Stlsq(s) = &config.fit
            && !(s.threshold >= 0.0 && s.threshold.is_finite())
        {
            return Err(Error::config(
                "SNFIR threshold",
                format!("{} is not finite and non-negative", s.threshold),
            ));
        }
        let required = self.min_training_rows();
        if training.len() < required {
            return Err(Error::TooFewRows {
                what: format!("an SNFIR library of {} columns", library.columns()),
                required,
                actual: training.len(),
            });
        }
        let inputs: Vec<[f64; INPUTS]> = training.iter().map(|s| paper_inputs(&s.measurement())).collect();
        if let Some((row, column)) = first_non_finite(&inputs) {
            return Err(Error::NonFinite {
                path: "training inputs".into(),
                row: row + 1,
                column: column + 1,
                value: inputs[row][column],
            });
        }
        let targets: Vec<[f64; OUTPUTS]> = training
            .iter()
            .map(|s| {
                let truth = paper_outputs(&s.truth);
                let base = if config.residual { paper_outputs(&s.camera_lm) } else { [0.0; OUTPUTS] };
                std::array::from_fn(|o| truth[o] - base[o])
            })
            .collect();
        let scaling =
            if config.standardise { InputScaling::standardise(&inputs) } else { InputScaling::identity() };
        let jump_threshold_mm = config.jump_guard.map_or(f64::INFINITY, |g| jump_threshold(&inputs, g));

        // The variables of every training row, streamed exactly as live correction will.
        let nv = library.variables.len();
        let mut history = InputHistory::new(scaling, jump_threshold_mm, library.max_lag());
        let mut values = vec![0.0; inputs.len() * nv];
        for (x, row) in inputs.iter().zip(values.chunks_exact_mut(nv)) {
            history.push(x);
            history.raw_variables(&library.variables, row);
        }
        fit_variable_statistics(&mut library, &mut values);

        let lag = library.max_lag();
        let design_rows = training.len() - lag;
        let fill = |r: usize, v: &mut [f64], y: &mut [f64]| {
            let t = r + lag;
            v.copy_from_slice(&values[t * nv..(t + 1) * nv]);
            y.copy_from_slice(&targets[t]);
        };
        let coefficients = match &config.fit {
            Fit::Stlsq(stlsq_config) => {
                // Without the jump guard the design rows are consecutive samples: the lag-1 moments follow
                // from the lag-0 ones (the build checks it).
                let plan = if config.jump_guard.is_none() {
                    GramPlan::consecutive(&library, OUTPUTS)
                } else {
                    GramPlan::new(&library, OUTPUTS)
                };
                let ne = GramSystem::build(&plan, design_rows, &fill);
                stlsq(&ne, stlsq_config, None)
            }
            Fit::RidgeCv(cv) => ridge_cv::fit(&library, design_rows, cv, &fill)?.coefficients,
        };
        if coefficients.iter().flatten().any(|c| !c.is_finite()) {
            return Err(Error::Numerical {
                what: "SNFIR fit".to_string(),
                reason: "non-finite coefficients".to_string(),
            });
        }
        Ok(SnfirModel::from_dense(
            config.name.name(),
            library,
            scaling,
            jump_threshold_mm,
            config.residual,
            &coefficients,
        ))
    }
}

/// The first (row, column) of a non-finite input.
fn first_non_finite(inputs: &[[f64; INPUTS]]) -> Option<(usize, usize)> {
    inputs.iter().enumerate().find_map(|(r, x)| x.iter().position(|v| !v.is_finite()).map(|c| (r, c)))
}

/// The jump guard's threshold on the LM position step (mm) from the training rows.
fn jump_threshold(inputs: &[[f64; INPUTS]], guard: JumpGuard) -> f64 {
    let mut steps: Vec<f64> =
        inputs.windows(2).map(|w| (0..3).map(|i| (w[1][i] - w[0][i]).powi(2)).sum::<f64>().sqrt()).collect();
    if steps.is_empty() {
        return f64::INFINITY;
    }
    steps.sort_by(f64::total_cmp);
    let threshold = guard.multiple * quantile_linear(&steps, guard.quantile.clamp(0.0, 1.0));
    // A training series that never moves has no meaningful threshold: no segments.
    if threshold > 0.0 { threshold } else { f64::INFINITY }
}

/// Sets each difference variable's scale (training standard deviation) and each clipped or difference
/// variable's bounds (training range), then applies them to the rows of raw `values`.
fn fit_variable_statistics(library: &mut Library, values: &mut [f64]) {
    let nv = library.variables.len();
    let rows = values.len() / nv.max(1);
    for (v, variable) in library.variables.iter_mut().enumerate() {
        let column = || values.iter().skip(v).step_by(nv).copied();
        if let VariableKind::Difference { .. } = variable.kind {
            let mean = column().sum::<f64>() / rows.max(1) as f64;
            let var = column().map(|x| (x - mean).powi(2)).sum::<f64>() / rows.max(1) as f64;
            variable.scale = if var > 0.0 { var.sqrt() } else { 1.0 };
        }
        if matches!(variable.kind, VariableKind::Clipped { .. } | VariableKind::Difference { .. }) {
            let scaled = column().map(|x| x / variable.scale);
            let (lo, hi) =
                scaled.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)));
            if lo <= hi {
                variable.min = lo;
                variable.max = hi;
            }
        }
        let variable = *variable;
        // Scale 1 and no bounds leave every (finite) value as it is.
        if variable.scale == 1.0 && variable.min == f64::NEG_INFINITY && variable.max == f64::INFINITY {
            continue;
        }
        for x in values.iter_mut().skip(v).step_by(nv) {
            *x = variable.finish(*x);
        }
    }
}

impl Method for Snfir {
    fn name(&self) -> MethodName {
        self.config.name
    }

    /// At least as many equations as library columns (for the cross validation: in its first fold),
    /// plus the rows that only fill the lags.
    fn min_training_rows(&self) -> usize {
        let Ok(library) = self.config.empty_library() else { return usize::MAX };
        let equations = match &self.config.fit {
            Fit::Stlsq(_) => library.columns(),
            Fit::RidgeCv(cv) => (library.columns() * cv.blocks).div_ceil(cv.first_validation_block.max(1)),
        };
        equations + library.max_lag()
    }

    fn train(&self, training: &[Sample], _progress: &dyn Progress) -> Result<Box<dyn Corrector>> {
        Ok(Box::new(self.train_model(training)?.corrector()))
    }

    /// The normal equations are summed over fixed row segments on the pool's threads.
    fn parallel_kernels(&self) -> bool {
        true
    }
}

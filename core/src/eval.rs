//! Evaluation against ground truth with the paper's time-series cross validation.
//!
//! For each training fraction f (default 30 %, 50 %, 70 %) the method is trained on the first
//! `floor(f * rows)` rows and validated on the rest; the reported figures are the averages over the splits
//! (the paper's protocol, Tables 7-12). The corrector runs over the whole recording from its first row, so
//! at the first validation row it has the history a live system would have; only validation rows are scored.

pub mod metric;
pub mod paper;

use std::time::Instant;

use crate::correct::{Corrector, Method, MethodName};
use crate::pose::XyzRpy;
use crate::progress::Progress;
use crate::recording::Recording;
use crate::{Error, Result};

pub use metric::{PaperMetric, PerSampleStats, Summary, paper_metric, per_sample_stats};

/// The paper's training fractions.
pub const PAPER_TRAIN_FRACTIONS: [f64; 3] = [0.3, 0.5, 0.7];

/// The fewest validation rows a split may have: fewer give a mean and a standard deviation that say
/// nothing (one row has a standard deviation of zero).
pub const MIN_VALIDATION_ROWS: usize = 30;

/// Settings of the cross validation.
#[derive(Clone, Debug, PartialEq)]
pub struct CrossValidationConfig {
    /// Fractions of the rows used for training, each in (0, 1); one split per fraction.
    pub train_fractions: Vec<f64>,
}

impl Default for CrossValidationConfig {
    fn default() -> Self {
        Self { train_fractions: PAPER_TRAIN_FRACTIONS.to_vec() }
    }
}

impl CrossValidationConfig {
    /// The number of training rows of each split, checked against `rows` and `min_training_rows`.
    pub fn split_rows(&self, rows: usize, min_training_rows: usize, method: &str) -> Result<Vec<usize>> {
        if self.train_fractions.is_empty() {
            return Err(Error::config("train fractions", "at least one fraction is needed"));
        }
        for (i, a) in self.train_fractions.iter().enumerate() {
            if self.train_fractions[..i].contains(a) {
                return Err(Error::config("train fractions", format!("{a} is given twice")));
            }
        }
        self.train_fractions
            .iter()
            .map(|&fraction| {
                if !(fraction > 0.0 && fraction < 1.0) {
                    return Err(Error::config("train fraction", format!("{fraction} is not inside (0, 1)")));
                }
                let train = (fraction * rows as f64).floor() as usize;
                if train < min_training_rows.max(1) {
                    return Err(Error::TooFewRows {
                        what: format!("training {method} on {:.0} % of the rows", fraction * 100.0),
                        required: (min_training_rows.max(1) as f64 / fraction).ceil() as usize,
                        actual: rows,
                    });
                }
                let validation = rows - train.min(rows);
                if rows <= MIN_VALIDATION_ROWS {
                    return Err(Error::config(
                        format!("train fraction {fraction}"),
                        format!(
                            "the recording has {rows} rows, too few for any split: a split needs at least \
                             {MIN_VALIDATION_ROWS} rows to validate on"
                        ),
                    ));
                }
                if validation < MIN_VALIDATION_ROWS {
                    return Err(Error::config(
                        format!("train fraction {fraction}"),
                        format!(
                            "leaves {validation} of the {rows} rows to validate on; a split needs at least \
                             {MIN_VALIDATION_ROWS} (fractions up to {:.4} on these rows)",
                            1.0 - MIN_VALIDATION_ROWS as f64 / rows as f64
                        ),
                    ));
                }
                Ok(train)
            })
            .collect()
    }
}

/// Result of one split.
#[derive(Clone, Debug, PartialEq)]
pub struct SplitResult {
    /// The training fraction.
    pub train_fraction: f64,
    /// Rows used for training (the first ones).
    pub train_rows: usize,
    /// The paper's metric on the validation rows.
    pub metric: PaperMetric,
    /// Per-sample statistics on the validation rows.
    pub per_sample: PerSampleStats,
    /// Wall time of training, seconds.
    pub train_secs: f64,
    /// Wall time of correcting every row of the recording, seconds.
    pub correct_secs: f64,
    /// The corrected poses of the validation rows (for plots).
    pub estimates: Vec<XyzRpy>,
}

/// Result of one method on one recording.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodResult {
    /// The method.
    pub method: MethodName,
    /// The paper's metric averaged over the splits.
    pub metric: PaperMetric,
    /// Per-sample statistics, each figure averaged over the splits.
    pub per_sample: PerSampleStats,
    /// The splits.
    pub splits: Vec<SplitResult>,
}

/// Trains and validates `method` on `recording` for every split of `config`.
pub fn evaluate(
    recording: &Recording,
    method: &dyn Method,
    config: &CrossValidationConfig,
    progress: &dyn Progress,
) -> Result<MethodResult> {
    evaluate_with(recording, method, config, progress, &mut |_, _| Ok(()))
}

/// [`evaluate`], handing each trained corrector to `on_trained(train_fraction, corrector)` (to save it),
/// split by split in the order of `config.train_fractions`.
///
/// The splits are independent, so they train and validate at the same time, one thread each; every split
/// runs its numerical kernels on a pool of its own ([`kernel_pool`]: one thread, or its share of the cores
/// for a method with [`Method::parallel_kernels`]). On a small machine three trainings side by side finish
/// sooner than three in turn that share the cores, and the results do not depend on the thread count.
pub fn evaluate_with(
    recording: &Recording,
    method: &dyn Method,
    config: &CrossValidationConfig,
    progress: &dyn Progress,
    on_trained: &mut dyn FnMut(f64, &dyn Corrector) -> Result<()>,
) -> Result<MethodResult> {
    let name = method.name();
    let split_rows = config.split_rows(recording.len(), method.min_training_rows(), name.name())?;
    let truths: Vec<XyzRpy> = recording.samples.iter().map(|s| s.truth).collect();
    let run_split = |train_fraction: f64, train_rows: usize| -> Result<(SplitResult, Box<dyn Corrector>)> {
        let started = Instant::now();
        let mut corrector = method.train(&recording.samples[..train_rows], progress)?;
        let train_secs = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let mut estimates = Vec::with_capacity(recording.len() - train_rows);
        for (row, sample) in recording.samples.iter().enumerate() {
            let estimate = corrector.correct(&sample.measurement());
            if !(estimate.position_m.iter().chain(estimate.rpy_rad.iter()).all(|v| v.is_finite())) {
                return Err(Error::Numerical {
                    what: format!("{name} trained on {train_rows} rows"),
                    reason: format!("non-finite corrected pose at row {}", row + 1),
                });
            }
            if row >= train_rows {
                estimates.push(estimate);
            }
        }
        let correct_secs = started.elapsed().as_secs_f64();
        let validation_truth = &truths[train_rows..];
        let split = SplitResult {
            train_fraction,
            train_rows,
            metric: paper_metric(&estimates, validation_truth),
            per_sample: per_sample_stats(&estimates, validation_truth),
            train_secs,
            correct_secs,
            estimates,
        };
        Ok((split, corrector))
    };
    let in_own_pool = |train_fraction: f64, train_rows: usize| {
        kernel_pool(method, split_rows.len())?.install(|| run_split(train_fraction, train_rows))
    };
    let in_own_pool = &in_own_pool;
    let outcomes: Vec<Result<(SplitResult, Box<dyn Corrector>)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (config.train_fractions.iter().zip(&split_rows))
            .map(|(&fraction, &rows)| scope.spawn(move || in_own_pool(fraction, rows)))
            .collect();
        handles
            .into_iter()
            .map(|handle| {
                handle.join().unwrap_or_else(|_| {
                    Err(Error::Numerical {
                        what: name.to_string(),
                        reason: "a split's thread panicked".into(),
                    })
                })
            })
            .collect()
    });
    let mut splits = Vec::with_capacity(outcomes.len());
    for outcome in outcomes {
        let (split, corrector) = outcome?;
        on_trained(split.train_fraction, corrector.as_ref())?;
        splits.push(split);
    }
    Ok(MethodResult {
        method: name,
        metric: mean_metric(&splits),
        per_sample: mean_per_sample(&splits),
        splits,
    })
}

/// The threads a machine gives numerical kernels: `MILLPOSE_THREADS` where set (a positive integer), else
/// every core.
pub fn kernel_threads() -> Result<usize> {
    match std::env::var("MILLPOSE_THREADS") {
        Ok(value) => match value.trim().parse::<usize>() {
            Ok(n) if n > 0 => Ok(n),
            _ => Err(Error::config("MILLPOSE_THREADS", format!("{value:?} is not a positive integer"))),
        },
        Err(_) => Ok(std::thread::available_parallelism().map_or(1, std::num::NonZero::get)),
    }
}

/// A pool for training `method` beside `side_by_side - 1` other trainings: one thread, or for a method
/// with [`Method::parallel_kernels`] its share of [`kernel_threads`] (at least one).
pub fn kernel_pool(method: &dyn Method, side_by_side: usize) -> Result<rayon::ThreadPool> {
    let threads =
        if method.parallel_kernels() { (kernel_threads()? / side_by_side.max(1)).max(1) } else { 1 };
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::config("training threads", format!("cannot start a thread pool: {e}")))
}

fn mean_metric(splits: &[SplitResult]) -> PaperMetric {
    let n = splits.len().max(1) as f64;
    let sum = |f: fn(&PaperMetric) -> f64| splits.iter().map(|s| f(&s.metric)).sum::<f64>() / n;
    PaperMetric {
        et_mm: sum(|m| m.et_mm),
        er_deg: sum(|m| m.er_deg),
        et_std_mm: sum(|m| m.et_std_mm),
        er_std_deg: sum(|m| m.er_std_deg),
    }
}

fn mean_per_sample(splits: &[SplitResult]) -> PerSampleStats {
    let n = splits.len().max(1) as f64;
    let mean = |f: fn(&PerSampleStats) -> &Summary| Summary {
        mean: splits.iter().map(|s| f(&s.per_sample).mean).sum::<f64>() / n,
        median: splits.iter().map(|s| f(&s.per_sample).median).sum::<f64>() / n,
        p95: splits.iter().map(|s| f(&s.per_sample).p95).sum::<f64>() / n,
        max: splits.iter().map(|s| f(&s.per_sample).max).sum::<f64>() / n,
    };
    PerSampleStats { position_mm: mean(|p| &p.position_mm), rotation_deg: mean(|p| &p.rotation_deg) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_rows_floor_the_fraction() {
        let cv = CrossValidationConfig::default();
        assert_eq!(cv.split_rows(19295, 2, "x").unwrap(), vec![5788, 9647, 13506]);
    }

    #[test]
    fn split_rows_refuse_bad_fractions_and_short_recordings() {
        let bad = CrossValidationConfig { train_fractions: vec![0.0] };
        assert!(matches!(bad.split_rows(100, 1, "x"), Err(Error::InvalidConfig { .. })));
        let bad = CrossValidationConfig { train_fractions: vec![1.0] };
        assert!(matches!(bad.split_rows(100, 1, "x"), Err(Error::InvalidConfig { .. })));
        let short = CrossValidationConfig::default();
        match short.split_rows(100, 326, "snfir") {
            Err(Error::TooFewRows { required, actual, .. }) => {
                assert_eq!(actual, 100);
                assert_eq!(required, 1087); // ceil(326 / 0.3)
            }
            other => panic!("expected TooFewRows, got {other:?}"),
        }
        assert!(matches!(
            CrossValidationConfig { train_fractions: vec![] }.split_rows(100, 1, "x"),
            Err(Error::InvalidConfig { .. })
        ));
        let twice = CrossValidationConfig { train_fractions: vec![0.5, 0.5] };
        assert!(matches!(twice.split_rows(1000, 1, "x"), Err(Error::InvalidConfig { .. })));
    }

    #[test]
    fn split_rows_keep_enough_rows_to_validate_on() {
        // 0.99999 of 19295 rows leaves one row: a standard deviation of zero that means nothing.
        let greedy = CrossValidationConfig { train_fractions: vec![0.99999] };
        let message = greedy.split_rows(19295, 1, "x").unwrap_err().to_string();
        assert!(
            message.contains("train fraction 0.99999") && message.contains("leaves 1 of the 19295"),
            "{message}"
        );
        let fine = CrossValidationConfig { train_fractions: vec![0.9] };
        assert_eq!(fine.split_rows(300, 1, "x").unwrap(), vec![270]);
    }
}

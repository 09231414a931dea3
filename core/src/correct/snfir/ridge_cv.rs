//! The improved mode's fit: group ridge on the equilibrated normal equations, with the quadratic terms'
//! penalty chosen by rolling-origin cross validation inside the training rows.
//!
//! The training rows are cut into `blocks` consecutive blocks and the normal equations of each block are
//! built once, in one pass. For fold `j` (from `first_validation_block` to the last block) the model is
//! fitted on blocks `0..j` (a sum of block systems) for every candidate penalty and scored on block `j` by
//! each axis's mean absolute error divided by the uncorrected LM's (the target is `truth - LM`, so that is
//! the mean |target|), averaged over the axes of a group (position x, y, z; orientation roll, pitch, yaw).
//! Per fold the scores are divided by the fold's best; the criterion of a penalty is the median of that
//! ratio over the folds, and the largest penalty within `tolerance` of the best criterion wins (the most
//! regularised model that is as good, in the spirit of the one-standard-error rule). The final model is
//! fitted on all blocks with each group's chosen penalty.

use crate::stats::median_midpoint;
use nalgebra::DMatrix;
use rayon::prelude::*;

use super::gram::{GramPlan, GramSystem};
use super::library::{Library, Term};
use super::solve::SubsetSolver;
use crate::correct::features::OUTPUTS;
use crate::{Error, Result};

/// Settings of the cross-validated group ridge.
#[derive(Clone, Debug, PartialEq)]
pub struct RidgeCvConfig {
    /// Penalty of the linear terms (relative to the equilibrated diagonal; the constant has none).
    pub linear_penalty: f64,
    /// Candidate penalties of the quadratic terms, increasing.
    pub quadratic_penalties: Vec<f64>,
    /// Consecutive blocks the training rows are cut into.
    pub blocks: usize,
    /// First block scored as a validation block (earlier blocks only train).
    pub first_validation_block: usize,
    /// Relative tolerance of the "most regularised within tolerance of the best" rule.
    pub tolerance: f64,
}

impl Default for RidgeCvConfig {
    fn default() -> Self {
        Self {
            linear_penalty: 1e-6,
            quadratic_penalties: vec![1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 1e6],
            blocks: 8,
            first_validation_block: 2,
            tolerance: 0.01,
        }
    }
}

/// Writes the library variables and the targets of a design row: `fill(row, v, y)`.
pub type RowFiller<'a> = dyn Fn(usize, &mut [f64], &mut [f64]) + Sync + 'a;

/// Output groups that share a penalty: position, orientation.
pub const GROUPS: [[usize; 3]; 2] = [[0, 1, 2], [3, 4, 5]];

/// The fitted coefficients and the penalties chosen.
#[derive(Clone, Debug, PartialEq)]
pub struct RidgeCvFit {
    /// Coefficients, `[output][column]`.
    pub coefficients: Vec<Vec<f64>>,
    /// Chosen quadratic penalty per group (position, orientation).
    pub chosen_penalties: [f64; 2],
}

/// Fits `rows` design rows; `fill(row, v, y)` writes the library variables and the targets of a row.
pub fn fit(
    library: &Library,
    rows: usize,
    config: &RidgeCvConfig,
    fill: &RowFiller<'_>,
) -> Result<RidgeCvFit> {
    let candidates = &config.quadratic_penalties;
    if config.blocks < 2
        || config.first_validation_block == 0
        || config.first_validation_block >= config.blocks
    {
        return Err(Error::config("SNFIR cross validation", "needs 0 < first validation block < blocks"));
    }
    if candidates.is_empty()
        || candidates.windows(2).any(|w| w[0] >= w[1])
        || candidates.iter().any(|p| *p < 0.0)
    {
        return Err(Error::config(
            "SNFIR quadratic penalties",
            "must be non-empty, non-negative and increasing",
        ));
    }
    let p = library.columns();
    // The first fold trains on `first_validation_block` blocks: they must hold one row per column.
    let required = (p * config.blocks).div_ceil(config.first_validation_block);
    if rows < required {
        return Err(Error::TooFewRows {
            what: format!(
                "cross validation over {} blocks of an SNFIR library of {p} columns",
                config.blocks
            ),
            required,
            actual: rows,
        });
    }
    let plan = GramPlan::new(library, OUTPUTS);
    let bounds: Vec<usize> =
        (0..=config.blocks).map(|i| ((i * rows) as f64 / config.blocks as f64).round() as usize).collect();
    // The blocks' systems on the threads of the current pool (each sums in a fixed order).
    let block_systems: Vec<GramSystem> = bounds
        .par_windows(2)
        .map(|w| {
            let block_fill = |r: usize, v: &mut [f64], y: &mut [f64]| fill(w[0] + r, v, y);
            GramSystem::build(&plan, w[1] - w[0], &block_fill)
        })
        .collect();
    let penalties: Vec<Vec<f64>> =
        candidates.iter().map(|&q| penalty_vector(library, config.linear_penalty, q)).collect();
    let mut solver = SubsetSolver::default();
    let all_outputs: Vec<usize> = (0..OUTPUTS).collect();

    // scores[candidate][fold][axis]
    let folds = config.first_validation_block..config.blocks;
    let mut scores = vec![vec![[0.0f64; OUTPUTS]; folds.len()]; candidates.len()];
    let mut training = block_systems[0].clone();
    for j in 1..config.blocks {
        if j >= config.first_validation_block {
            let fold = j - config.first_validation_block;
            let active = usable_columns(&training);
            let solutions: Vec<Vec<Vec<f64>>> = penalties
                .iter()
                .map(|pen| solver.solve(&training, &active, &all_outputs, Some(pen)))
                .collect();
            let block_scores = score_block(library, &active, &solutions, bounds[j]..bounds[j + 1], fill);
            for (candidate, axis_scores) in block_scores.into_iter().enumerate() {
                scores[candidate][fold] = axis_scores;
            }
        }
        training = training.combined(&block_systems[j]);
    }

    let mut coefficients = vec![vec![0.0; p]; OUTPUTS];
    let mut chosen_penalties = [0.0; 2];
    let active = usable_columns(&training);
    for (g, group) in GROUPS.iter().enumerate() {
        let choice = choose(&scores, group, config.tolerance);
        chosen_penalties[g] = candidates[choice];
        let solutions = solver.solve(&training, &active, group, Some(&penalties[choice]));
        for (&o, solution) in group.iter().zip(solutions) {
            for (&a, value) in active.iter().zip(solution) {
                coefficients[o][a] = value;
            }
        }
    }
    Ok(RidgeCvFit { coefficients, chosen_penalties })
}

/// Per-column penalties: none on the constant, `linear` on single variables, `quadratic` on products.
fn penalty_vector(library: &Library, linear: f64, quadratic: f64) -> Vec<f64> {
    library
        .terms
        .iter()
        .map(|t| match t {
            Term::Constant => 0.0,
            Term::Linear(_) => linear,
            Term::Quadratic(..) => quadratic,
        })
        .collect()
}

fn usable_columns(system: &GramSystem) -> Vec<usize> {
    let p = system.columns;
    (0..p).filter(|&a| system.gram[a * p + a] > 0.0).collect()
}

/// Per candidate, each axis's mean absolute error on `rows` divided by the mean |target|.
fn score_block(
    library: &Library,
    active: &[usize],
    solutions: &[Vec<Vec<f64>>],
    rows: std::ops::Range<usize>,
    fill: &RowFiller<'_>,
) -> Vec<[f64; OUTPUTS]> {
    let (n, p) = (rows.len(), library.columns());
    let mut phi = DMatrix::<f64>::zeros(n, p);
    let mut targets = DMatrix::<f64>::zeros(n, OUTPUTS);
    let mut row_phi = vec![0.0; p];
    let mut row_v = vec![0.0; library.variables.len()];
    let mut row_y = vec![0.0; OUTPUTS];
    for (r, row) in rows.enumerate() {
        fill(row, &mut row_v, &mut row_y);
        library.fill_row(&row_v, &mut row_phi);
        for (c, &v) in row_phi.iter().enumerate() {
            phi[(r, c)] = v;
        }
        for (o, &v) in row_y.iter().enumerate() {
            targets[(r, o)] = v;
        }
    }
    // All candidates' coefficients side by side: one matrix product scores them all.
    let mut weights = DMatrix::<f64>::zeros(p, solutions.len() * OUTPUTS);
    for (candidate, outputs) in solutions.iter().enumerate() {
        for (o, solution) in outputs.iter().enumerate() {
            for (&a, &value) in active.iter().zip(solution) {
                weights[(a, candidate * OUTPUTS + o)] = value;
            }
        }
    }
    let predictions = &phi * &weights;
    let baseline: [f64; OUTPUTS] =
        std::array::from_fn(|o| targets.column(o).iter().map(|v| v.abs()).sum::<f64>() / n.max(1) as f64);
    (0..solutions.len())
        .map(|candidate| {
            std::array::from_fn(|o| {
                let column = predictions.column(candidate * OUTPUTS + o);
                let mae =
                    column.iter().zip(targets.column(o).iter()).map(|(a, b)| (a - b).abs()).sum::<f64>()
                        / n.max(1) as f64;
                if baseline[o] > 0.0 { mae / baseline[o] } else { mae }
            })
        })
        .collect()
}

/// The index of the most regularised candidate whose criterion is within `tolerance` of the best.
fn choose(scores: &[Vec<[f64; OUTPUTS]>], group: &[usize; 3], tolerance: f64) -> usize {
    let folds = scores.first().map_or(0, Vec::len);
    let group_score = |c: usize, f: usize| group.iter().map(|&o| scores[c][f][o]).sum::<f64>() / 3.0;
    let criteria: Vec<f64> = (0..scores.len())
        .map(|c| {
            let mut ratios: Vec<f64> = (0..folds)
                .map(|f| {
                    let best = (0..scores.len()).map(|k| group_score(k, f)).fold(f64::INFINITY, f64::min);
                    if best > 0.0 { group_score(c, f) / best } else { 1.0 }
                })
                .collect();
            median_midpoint(&mut ratios)
        })
        .collect();
    let best = criteria.iter().copied().fold(f64::INFINITY, f64::min);
    criteria.iter().rposition(|&c| c <= best * (1.0 + tolerance)).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choose_takes_the_most_regularised_candidate_within_tolerance() {
        // Three candidates, one fold; axis scores for the position group 1.00, 1.005, 1.2.
        let scores = vec![vec![[1.0; OUTPUTS]], vec![[1.005; OUTPUTS]], vec![[1.2; OUTPUTS]]];
        assert_eq!(choose(&scores, &GROUPS[0], 0.01), 1);
        assert_eq!(choose(&scores, &GROUPS[0], 0.0), 0);
    }
}

//! Sequentially thresholded least squares (Brunton, Proctor, Kutz 2016; the paper's Eqs. 26-27).
//!
//! Solve all columns; then `iterations` times: zero every coefficient whose magnitude (times its column
//! weight) is below the threshold and re-solve each output on the columns it keeps. The normal equations are
//! built once; each solve works on the active sub-block. An output whose active set did not change is not
//! solved again (the result would be identical), and outputs that share an active set share one
//! factorisation. A round's factorisations are independent and run on the threads of the current rayon
//! pool (each gives the same bits on any of them).

use rayon::prelude::*;

use super::gram::GramSystem;
use super::solve::SubsetSolver;

/// Settings of the thresholding.
#[derive(Clone, Debug, PartialEq)]
pub struct StlsqConfig {
    /// Coefficients with `|c| * weight < threshold` are set to zero (the paper: 1e-4 on raw coefficients).
    pub threshold: f64,
    /// Thresholding rounds (the paper: 10).
    pub iterations: usize,
}

impl Default for StlsqConfig {
    fn default() -> Self {
        Self { threshold: 1e-4, iterations: 10 }
    }
}

/// Runs STLSQ on `ne`; `weights` (one per column, or `None` for all 1) scale the coefficient magnitudes
/// before the threshold test. Returns the coefficients, `[output][column]`.
pub fn stlsq(ne: &GramSystem, config: &StlsqConfig, weights: Option<&[f64]>) -> Vec<Vec<f64>> {
    let p = ne.columns;
    let m = ne.outputs;
    let mut coefficients: Vec<Vec<f64>> = vec![vec![0.0; p]; m];
    // Columns that are identically zero in the training data can never be used.
    let usable: Vec<usize> = (0..p).filter(|&a| ne.gram[a * p + a] > 0.0).collect();
    let mut active: Vec<Vec<usize>> = vec![usable; m];
    let mut stale: Vec<bool> = vec![true; m];
    for round in 0..=config.iterations {
        if round > 0 {
            for o in 0..m {
                let keep: Vec<usize> = active[o]
                    .iter()
                    .copied()
                    .filter(|&a| coefficients[o][a].abs() * weights.map_or(1.0, |w| w[a]) >= config.threshold)
                    .collect();
                stale[o] = keep.len() != active[o].len();
                active[o] = keep;
            }
        }
        // Solve the stale outputs, grouped by identical active sets.
        let mut grouped = vec![false; m];
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for o in 0..m {
            if stale[o] && !grouped[o] {
                let group: Vec<usize> =
                    (o..m).filter(|&q| stale[q] && !grouped[q] && active[q] == active[o]).collect();
                for &q in &group {
                    grouped[q] = true;
                }
                groups.push(group);
            }
        }
        let solved: Vec<Vec<Vec<f64>>> = groups
            .par_iter()
            .map(|group| SubsetSolver::default().solve(ne, &active[group[0]], group, None))
            .collect();
        for (group, solutions) in groups.iter().zip(solved) {
            for (&q, solution) in group.iter().zip(solutions) {
                coefficients[q].fill(0.0);
                for (&a, value) in active[q].iter().zip(solution) {
                    coefficients[q][a] = value;
                }
            }
        }
        if stale.iter().all(|s| !s) {
            break; // a fixed point: further rounds change nothing
        }
        stale.fill(false);
    }
    coefficients
}

#[cfg(test)]
mod tests {
    use super::super::gram::GramPlan;
    use super::super::library::{Library, Term};
    use super::*;

    #[test]
    fn recovers_a_sparse_polynomial() {
        // y0 = 1 + 2 z0 - 0.5 z0 z1, y1 = 3 z1^2; z from a deterministic sequence.
        // Columns: 1, z0, z1, z0^2, z0 z1, z1^2.
        let terms = vec![
            Term::Constant,
            Term::Linear(0),
            Term::Linear(1),
            Term::Quadratic(0, 0),
            Term::Quadratic(0, 1),
            Term::Quadratic(1, 1),
        ];
        let library = Library { variables: Vec::new(), terms };
        let plan = GramPlan::new(&library, 2);
        let z = |r: usize| [((r * 37) % 101) as f64 / 50.0 - 1.0, ((r * 53) % 97) as f64 / 48.0 - 1.0];
        let ne = GramSystem::build(&plan, 500, &|r, v: &mut [f64], y: &mut [f64]| {
            let zr = z(r);
            v.copy_from_slice(&zr);
            y[0] = 1.0 + 2.0 * zr[0] - 0.5 * zr[0] * zr[1];
            y[1] = 3.0 * zr[1] * zr[1];
        });
        let c = stlsq(&ne, &StlsqConfig { threshold: 1e-3, iterations: 10 }, None);
        let expected = [[1.0, 2.0, 0.0, 0.0, -0.5, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 3.0]];
        for (got, want) in c.iter().zip(&expected) {
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-9, "{got:?}");
                assert_eq!(*g == 0.0, *w == 0.0, "{got:?}");
            }
        }
    }
}

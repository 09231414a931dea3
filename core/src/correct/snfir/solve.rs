//! Least-squares solves on sub-blocks of the normal equations.
//!
//! The raw SNFIR columns span about 14 orders of magnitude (1 next to tau^2 ~ 1e7), so the sub-block is
//! first equilibrated, `A = D^-1 G D^-1` with `D = sqrt(diag G)`, which makes its diagonal 1 and its
//! condition number that of the correlation matrix (1e10..1e13 on the public dataset, well inside f64).
//! It is then factored by Cholesky. A column whose pivot falls below [`DEPENDENT_PIVOT`] (it is, to
//! rounding, a combination of earlier columns) is dropped and gets coefficient 0, which gives the basic
//! solution that a rank-revealing QR would give and keeps the solve defined on rank-deficient subsets.

use super::gram::NormalEquations;

/// Relative pivot below which a column counts as linearly dependent on the earlier ones.
const DEPENDENT_PIVOT: f64 = 1e-14;

/// Reusable workspace for solves on subsets of one normal-equation system.
#[derive(Debug, Default)]
pub struct SubsetSolver {
    factor: Vec<f64>,
    scale: Vec<f64>,
    work: Vec<f64>,
    dependent: Vec<bool>,
}

impl SubsetSolver {
    /// Solves `(G[S,S] + ridge * diag(G[S,S])) c = b[S]` for each right-hand side column in `rhs_columns`,
    /// where `S = active` and `G`, `b` are `system`'s Gram matrix and right-hand sides. Returns one
    /// coefficient vector (length `active.len()`) per requested right-hand side.
    ///
    /// `ridge` is relative to the diagonal (a ridge on the equilibrated system), 0 for plain least squares.
    pub fn solve(
        &mut self,
        system: &NormalEquations,
        active: &[usize],
        rhs_columns: &[usize],
        ridge: f64,
    ) -> Vec<Vec<f64>> {
        let (gram, p, rhs, m) = (&system.gram, system.columns, &system.rhs, system.outputs);
        let n = active.len();
        self.factor.clear();
        self.factor.resize(n * n, 0.0);
        self.scale.clear();
        self.scale.extend(active.iter().map(|&a| {
            let d = gram[a * p + a];
            if d > 0.0 { d.sqrt() } else { 0.0 }
        }));
        // Equilibrated lower triangle, row-major.
        for (i, &a) in active.iter().enumerate() {
            for (j, &b) in active[..=i].iter().enumerate() {
                let denominator = self.scale[i] * self.scale[j];
                let value = if denominator > 0.0 { gram[a * p + b] / denominator } else { 0.0 };
                self.factor[i * n + j] = if i == j && denominator > 0.0 { value + ridge } else { value };
            }
        }
        self.factorize(n);
        rhs_columns
            .iter()
            .map(|&o| {
                self.work.clear();
                self.work.extend(
                    active.iter().zip(&self.scale).map(
                        |(&a, &s)| {
                            if s > 0.0 { rhs[a * m + o] / s } else { 0.0 }
                        },
                    ),
                );
                self.substitute(n);
                self.work.iter().zip(&self.scale).map(|(&y, &s)| if s > 0.0 { y / s } else { 0.0 }).collect()
            })
            .collect()
    }

    /// In-place Cholesky of the lower triangle, dropping dependent columns.
    fn factorize(&mut self, n: usize) {
        self.dependent.clear();
        self.dependent.resize(n, false);
        let l = &mut self.factor;
        for j in 0..n {
            let row_j = &l[j * n..j * n + j];
            let pivot = l[j * n + j] - dot(row_j, row_j);
            if pivot.is_nan() || pivot <= DEPENDENT_PIVOT {
                // Column j is (to rounding) a combination of earlier ones: drop it. Its entries below the
                // diagonal still hold the original matrix, which later rows must not read as factor values.
                self.dependent[j] = true;
                l[j * n..=j * n + j].fill(0.0);
                for i in j + 1..n {
                    l[i * n + j] = 0.0;
                }
                continue;
            }
            let diagonal = pivot.sqrt();
            l[j * n + j] = diagonal;
            for i in j + 1..n {
                let (upper, lower) = l.split_at_mut(i * n);
                let row_j = &upper[j * n..j * n + j];
                let row_i = &mut lower[..n];
                row_i[j] = (row_i[j] - dot(&row_i[..j], row_j)) / diagonal;
            }
        }
    }

    /// Forward and back substitution on `work` with the factor (dependent columns give 0).
    fn substitute(&mut self, n: usize) {
        let l = &self.factor;
        let x = &mut self.work;
        for i in 0..n {
            if self.dependent[i] {
                x[i] = 0.0;
                continue;
            }
            let s = x[i] - dot(&l[i * n..i * n + i], &x[..i]);
            x[i] = s / l[i * n + i];
        }
        for i in (0..n).rev() {
            if self.dependent[i] {
                x[i] = 0.0;
                continue;
            }
            let mut s = x[i];
            for k in i + 1..n {
                s -= l[k * n + i] * x[k];
            }
            x[i] = s / l[i * n + i];
        }
    }
}

/// Dot product with four partial sums in a fixed order.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let chunks = a.len() / 4;
    for k in 0..chunks {
        for l in 0..4 {
            acc[l] += a[4 * k + l] * b[4 * k + l];
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for k in chunks * 4..a.len() {
        sum += a[k] * b[k];
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_system_on_a_subset() {
        // G = X^T X for X with columns [1, t, 1000 t^2]; b = X^T y with y = 2 + 3 t.
        let ts = [0.0, 1.0, 2.0, 3.0, 4.0];
        let x: Vec<[f64; 3]> = ts.iter().map(|&t| [1.0, t, 1000.0 * t * t]).collect();
        let y: Vec<f64> = ts.iter().map(|&t| 2.0 + 3.0 * t).collect();
        let mut gram = vec![0.0; 9];
        let mut rhs = vec![0.0; 3];
        for (row, &yv) in x.iter().zip(&y) {
            for a in 0..3 {
                rhs[a] += row[a] * yv;
                for b in 0..3 {
                    gram[a * 3 + b] += row[a] * row[b];
                }
            }
        }
        let system = NormalEquations { columns: 3, outputs: 1, rows: 5, gram, rhs, output_sum_sq: vec![0.0] };
        let mut solver = SubsetSolver::default();
        let full = solver.solve(&system, &[0, 1, 2], &[0], 0.0);
        assert!(
            (full[0][0] - 2.0).abs() < 1e-10 && (full[0][1] - 3.0).abs() < 1e-10 && full[0][2].abs() < 1e-12
        );
        let subset = solver.solve(&system, &[0, 1], &[0], 0.0);
        assert!((subset[0][0] - 2.0).abs() < 1e-10 && (subset[0][1] - 3.0).abs() < 1e-10);
    }

    fn two_by_two(gram: [f64; 4], rhs: [f64; 2]) -> NormalEquations {
        NormalEquations {
            columns: 2,
            outputs: 1,
            rows: 2,
            gram: gram.to_vec(),
            rhs: rhs.to_vec(),
            output_sum_sq: vec![0.0],
        }
    }

    #[test]
    fn dependent_columns_get_zero() {
        // Two identical columns: the second is dropped.
        let system = two_by_two([2.0, 2.0, 2.0, 2.0], [4.0, 4.0]);
        let c = SubsetSolver::default().solve(&system, &[0, 1], &[0], 0.0);
        assert!((c[0][0] - 2.0).abs() < 1e-12 && c[0][1] == 0.0, "{c:?}");
    }

    #[test]
    fn zero_columns_get_zero() {
        let system = two_by_two([0.0, 0.0, 0.0, 4.0], [0.0, 8.0]);
        let c = SubsetSolver::default().solve(&system, &[0, 1], &[0], 0.0);
        assert_eq!(c[0], vec![0.0, 2.0]);
    }
}

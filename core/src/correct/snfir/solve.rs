//! Least-squares solves on sub-blocks of the normal equations.
//!
//! The raw SNFIR columns span about 14 orders of magnitude (1 next to tau^2 ~ 1e7), so the sub-block is
//! first equilibrated, `A = D^-1 G D^-1` with `D = sqrt(diag G)`, which makes its diagonal 1 and its
//! condition number that of the correlation matrix (1e10..1e13 on the public dataset, well inside f64).
//! It is then factored by Cholesky. A column whose pivot falls below `DEPENDENT_PIVOT` (it is, to
//! rounding, a combination of earlier columns) is dropped and gets coefficient 0, which gives the basic
//! solution that a rank-revealing QR would give and keeps the solve defined on rank-deficient subsets.

use super::gram::GramSystem;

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
    /// Solves `(G[S,S] + diag(penalty[S]) * diag(G[S,S])) c = b[S]` for each right-hand side column in
    /// `rhs_columns`, where `S = active` and `G`, `b` are `system`'s Gram matrix and right-hand sides. Returns
    /// one coefficient vector (length `active.len()`) per requested right-hand side.
    ///
    /// `penalty` (one per column, or `None` for plain least squares) is a ridge relative to the diagonal,
    /// that is a ridge on the equilibrated system.
    pub fn solve(
        &mut self,
        system: &GramSystem,
        active: &[usize],
        rhs_columns: &[usize],
        penalty: Option<&[f64]>,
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
                let ridge = penalty.map_or(0.0, |p| p[a]);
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
        cholesky_lower(&mut self.factor, n, &mut self.dependent);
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
            let s = x[i] - dot(&l[i * n..i * n + i], &x[..i], false);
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

/// Cholesky of the row-major lower triangle of the `n x n` matrix `l`, in place, row by row. Entries of
/// a row are computed four at a time: the four dot products over the common prefix share the loads of the
/// row (the kernel is bound by loads otherwise), then the few terms inside the group of four follow in
/// order. A column whose pivot falls below [`DEPENDENT_PIVOT`] is (to rounding) a combination of earlier
/// ones: it is marked in `dependent` and zeroed, and its entries below the diagonal (which still hold the
/// original matrix) are zeroed too so that later rows do not read them. Compiled for AVX2+FMA and AVX-512
/// besides the baseline and chosen at run time.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn cholesky_lower(l: &mut [f64], n: usize, dependent: &mut [bool]) {
    let fma = multiversion::target::target_cfg_f!(target_feature = "fma");
    for i in 0..n {
        let (upper, lower) = l.split_at_mut(i * n);
        let row_i = &mut lower[..n];
        let mut j = 0;
        while j < i {
            let width = (i - j).min(4);
            let prefix: [f64; 4] = if width == 4 {
                let rows: [&[f64]; 4] = std::array::from_fn(|q| &upper[(j + q) * n..(j + q) * n + j]);
                dot4(&row_i[..j], rows, fma)
            } else {
                std::array::from_fn(|q| {
                    if q < width { dot(&row_i[..j], &upper[(j + q) * n..(j + q) * n + j], fma) } else { 0.0 }
                })
            };
            for q in 0..width {
                let jj = j + q;
                if dependent[jj] {
                    row_i[jj] = 0.0;
                    continue;
                }
                let row_jj = &upper[jj * n..jj * n + jj + 1];
                let mut sum = row_i[jj] - prefix[q];
                for r in j..jj {
                    sum -= row_i[r] * row_jj[r];
                }
                row_i[jj] = sum / row_jj[jj];
            }
            j += width;
        }
        let pivot = row_i[i] - dot(&row_i[..i], &row_i[..i], fma);
        if pivot.is_nan() || pivot <= DEPENDENT_PIVOT {
            dependent[i] = true;
            row_i[..=i].fill(0.0);
        } else {
            row_i[i] = pivot.sqrt();
        }
    }
}

/// Four dot products of `a` with each of `rows` (all as long as `a`), eight partial sums each.
#[inline(always)]
fn dot4(a: &[f64], rows: [&[f64]; 4], fma: bool) -> [f64; 4] {
    const LANES: usize = 8;
    let mut acc = [[0.0f64; LANES]; 4];
    let chunks = a
        .chunks_exact(LANES)
        .zip(rows[0].chunks_exact(LANES))
        .zip(rows[1].chunks_exact(LANES))
        .zip(rows[2].chunks_exact(LANES))
        .zip(rows[3].chunks_exact(LANES));
    for ((((ca, b0), b1), b2), b3) in chunks {
        for (q, cb) in [b0, b1, b2, b3].into_iter().enumerate() {
            for l in 0..LANES {
                acc[q][l] = if fma { ca[l].mul_add(cb[l], acc[q][l]) } else { acc[q][l] + ca[l] * cb[l] };
            }
        }
    }
    let full = a.len() / LANES * LANES;
    std::array::from_fn(|q| {
        let s = &acc[q];
        let mut sum = ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]));
        for (x, y) in a[full..].iter().zip(&rows[q][full..]) {
            sum += x * y;
        }
        sum
    })
}

/// Dot product with eight partial sums in a fixed order (inlined into the multiversioned callers).
#[inline(always)]
fn dot(a: &[f64], b: &[f64], fma: bool) -> f64 {
    const LANES: usize = 8;
    let mut acc = [0.0f64; LANES];
    let (a_chunks, b_chunks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (a_tail, b_tail) = (a_chunks.remainder(), b_chunks.remainder());
    for (ca, cb) in a_chunks.zip(b_chunks) {
        for l in 0..LANES {
            acc[l] = if fma { ca[l].mul_add(cb[l], acc[l]) } else { acc[l] + ca[l] * cb[l] };
        }
    }
    let mut sum = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
    for (x, y) in a_tail.iter().zip(b_tail) {
        sum += x * y;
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
        let system = GramSystem { columns: 3, outputs: 1, rows: 5, gram, rhs, output_sum_sq: vec![0.0] };
        let mut solver = SubsetSolver::default();
        let full = solver.solve(&system, &[0, 1, 2], &[0], None);
        assert!(
            (full[0][0] - 2.0).abs() < 1e-10 && (full[0][1] - 3.0).abs() < 1e-10 && full[0][2].abs() < 1e-12
        );
        let subset = solver.solve(&system, &[0, 1], &[0], None);
        assert!((subset[0][0] - 2.0).abs() < 1e-10 && (subset[0][1] - 3.0).abs() < 1e-10);
    }

    fn two_by_two(gram: [f64; 4], rhs: [f64; 2]) -> GramSystem {
        GramSystem {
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
        let c = SubsetSolver::default().solve(&system, &[0, 1], &[0], None);
        assert!((c[0][0] - 2.0).abs() < 1e-12 && c[0][1] == 0.0, "{c:?}");
    }

    #[test]
    fn zero_columns_get_zero() {
        let system = two_by_two([0.0, 0.0, 0.0, 4.0], [0.0, 8.0]);
        let c = SubsetSolver::default().solve(&system, &[0, 1], &[0], None);
        assert_eq!(c[0], vec![0.0, 2.0]);
    }
}

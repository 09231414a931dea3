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

/// Rows and columns of the tiles [`cholesky_lower`] computes at a time.
const TILE_ROWS: usize = 3;
const TILE_COLUMNS: usize = 4;

/// Cholesky of the row-major lower triangle of the `n x n` matrix `l`, in place, three rows at a time.
///
/// Each row block is computed in tiles of 3 x 4 entries: first the 12 dot products over the columns left of
/// the tile ([`prefix_tile`]: each row loaded once for 3 or 4 products, 12 running sums in registers), then
/// the few terms inside the tile in order, column by column (a diagonal entry before the entries below
/// it). A column whose pivot falls below [`DEPENDENT_PIVOT`] is (to rounding) a combination of earlier
/// ones: it is marked in `dependent` and its row zeroed, and its entries below the diagonal (which still
/// hold the original matrix) are set to 0 so that later rows do not read them.
fn cholesky_lower(l: &mut [f64], n: usize, dependent: &mut [bool]) {
    for i0 in (0..n).step_by(TILE_ROWS) {
        let rows = TILE_ROWS.min(n - i0);
        let last = i0 + rows - 1;
        let mut j0 = 0;
        while j0 <= last {
            let columns = TILE_COLUMNS.min(last + 1 - j0);
            // Rows or columns past the tile's edge repeat its first (their products are not used).
            let a_rows: [usize; TILE_ROWS] = std::array::from_fn(|r| if r < rows { i0 + r } else { i0 });
            let b_rows: [usize; TILE_COLUMNS] =
                std::array::from_fn(|c| if c < columns { j0 + c } else { j0 });
            let prefix = prefix_tile(l, n, a_rows, b_rows, j0);
            for (c, &j) in b_rows.iter().enumerate().take(columns) {
                for (r, &i) in a_rows.iter().enumerate().take(rows) {
                    if i < j {
                        continue;
                    }
                    if i > j && dependent[j] {
                        l[i * n + j] = 0.0;
                        continue;
                    }
                    let mut sum = l[i * n + j] - prefix[r][c];
                    for k in j0..j {
                        sum -= l[i * n + k] * l[j * n + k];
                    }
                    if i > j {
                        l[i * n + j] = sum / l[j * n + j];
                    } else if sum.is_nan() || sum <= DEPENDENT_PIVOT {
                        dependent[i] = true;
                        l[i * n..=i * n + i].fill(0.0);
                    } else {
                        l[i * n + i] = sum.sqrt();
                    }
                }
            }
            j0 += columns;
        }
    }
}

/// The dot products of rows `a_rows` with rows `b_rows` of `l` (row length `n`) over their first `len`
/// entries: AVX2 and FMA where the CPU has them, else portable code with the same order of sums.
fn prefix_tile(
    l: &[f64],
    n: usize,
    a_rows: [usize; TILE_ROWS],
    b_rows: [usize; TILE_COLUMNS],
    len: usize,
) -> [[f64; TILE_COLUMNS]; TILE_ROWS] {
    let a = a_rows.map(|i| &l[i * n..i * n + len]);
    let b = b_rows.map(|j| &l[j * n..j * n + len]);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        #[allow(unsafe_code, reason = "calling a function compiled for AVX2 and FMA after detecting them")]
        // SAFETY: the function's only requirement is that the CPU has AVX2 and FMA, checked just above.
        return unsafe { x86::prefix_tile(a, b, len) };
    }
    std::array::from_fn(|r| {
        std::array::from_fn(|c| {
            let (x, y) = (a[r], b[c]);
            let mut s = [0.0f64; 4];
            let full = x.len() / 4 * 4;
            for q in (0..full).step_by(4) {
                for lane in 0..4 {
                    s[lane] += x[q + lane] * y[q + lane];
                }
            }
            let mut sum = (s[0] + s[1]) + (s[2] + s[3]);
            for k in full..x.len() {
                sum += x[k] * y[k];
            }
            sum
        })
    })
}

/// The AVX2 + FMA kernel of [`prefix_tile`].
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::super::gram::x86::{sum, tile_products};
    use super::{TILE_COLUMNS, TILE_ROWS};

    /// 12 dot products of equally long rows, four partial sums each (`(s0 + s1) + (s2 + s3)`), then the
    /// last `len mod 4` terms in order.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn prefix_tile(
        a: [&[f64]; TILE_ROWS],
        b: [&[f64]; TILE_COLUMNS],
        len: usize,
    ) -> [[f64; TILE_COLUMNS]; TILE_ROWS] {
        let quads = len / 4;
        fn groups(row: &[f64], quads: usize) -> &[[f64; 4]] {
            &row.as_chunks::<4>().0[..quads]
        }
        let acc = tile_products(
            [groups(a[0], quads), groups(a[1], quads), groups(a[2], quads)],
            [groups(b[0], quads), groups(b[1], quads), groups(b[2], quads), groups(b[3], quads)],
            quads,
        );
        let mut out = [[0.0; TILE_COLUMNS]; TILE_ROWS];
        for r in 0..TILE_ROWS {
            for c in 0..TILE_COLUMNS {
                let mut total = sum(acc[r][c]);
                for k in quads * 4..len {
                    total += a[r][k] * b[c][k];
                }
                out[r][c] = total;
            }
        }
        out
    }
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

    /// `X^T X` and `X^T y` of a deterministic `rows x n` matrix (column 7, where it exists, is the sum of
    /// columns 2 and 3 when `dependent`).
    fn system(n: usize, rows: usize, dependent: bool) -> (GramSystem, Vec<Vec<f64>>, Vec<f64>) {
        let x: Vec<Vec<f64>> = (0..rows)
            .map(|r| {
                let mut row: Vec<f64> = (0..n)
                    .map(|c| (((r * 7919 + c * 104_729) % 1009) as f64 / 504.5 - 1.0) * (1.0 + c as f64))
                    .collect();
                if dependent && n > 7 {
                    row[7] = row[2] + row[3];
                }
                row
            })
            .collect();
        let y: Vec<f64> = (0..rows).map(|r| ((r * 31) % 17) as f64 - 8.0).collect();
        let mut gram = vec![0.0; n * n];
        let mut rhs = vec![0.0; n];
        for (row, &yv) in x.iter().zip(&y) {
            for a in 0..n {
                rhs[a] += row[a] * yv;
                for b in 0..n {
                    gram[a * n + b] += row[a] * row[b];
                }
            }
        }
        (GramSystem { columns: n, outputs: 1, rows, gram, rhs, output_sum_sq: vec![0.0] }, x, y)
    }

    #[test]
    fn tiled_cholesky_solves_every_size_like_the_textbook() {
        // Sizes around the 3 x 4 tiles and the 4-wide dot products.
        for n in 1..=30 {
            let (system, _, _) = system(n, 3 * n + 5, false);
            let got = SubsetSolver::default().solve(&system, &(0..n).collect::<Vec<_>>(), &[0], None);
            // Textbook Cholesky on the same equilibrated system.
            let d: Vec<f64> = (0..n).map(|a| system.gram[a * n + a].sqrt()).collect();
            let mut l = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..=i {
                    let mut s = system.gram[i * n + j] / (d[i] * d[j]);
                    for k in 0..j {
                        s -= l[i * n + k] * l[j * n + k];
                    }
                    l[i * n + j] = if i == j { s.sqrt() } else { s / l[j * n + j] };
                }
            }
            let mut z: Vec<f64> = (0..n).map(|a| system.rhs[a] / d[a]).collect();
            for i in 0..n {
                z[i] = (z[i] - (0..i).map(|k| l[i * n + k] * z[k]).sum::<f64>()) / l[i * n + i];
            }
            for i in (0..n).rev() {
                z[i] = (z[i] - (i + 1..n).map(|k| l[k * n + i] * z[k]).sum::<f64>()) / l[i * n + i];
            }
            // Both solve the same equilibrated system with sums in other orders, so they agree to rounding
            // amplified by its condition (small for these independent pseudo-random columns); 1e-9 leaves
            // a wide margin for that, while a wrong entry of the tiled factor moves the solution by far more.
            for a in 0..n {
                let want = z[a] / d[a];
                assert!(
                    (got[0][a] - want).abs() <= 1e-9 * want.abs().max(1e-3),
                    "n {n} column {a}: {} vs {want}",
                    got[0][a]
                );
            }
        }
    }

    #[test]
    fn a_dependent_column_inside_a_tile_gets_zero_and_the_rest_still_fit() {
        let n = 20;
        let (system, x, y) = system(n, 200, true);
        let c = SubsetSolver::default().solve(&system, &(0..n).collect::<Vec<_>>(), &[0], None);
        assert_eq!(c[0][7], 0.0, "{:?}", c[0]);
        // The residual is orthogonal to every column: a least-squares solution on the remaining columns. X^T r
        // is zero up to the rounding of forming G and b and of the solve, small beside X^T y (hence relative
        // to it); a wrong solution leaves X^T r of the order of X^T y itself.
        for col in 0..n {
            let g: f64 = x
                .iter()
                .zip(&y)
                .map(|(row, &yv)| row[col] * (yv - row.iter().zip(&c[0]).map(|(a, b)| a * b).sum::<f64>()))
                .sum();
            assert!(g.abs() < 1e-7 * system.rhs[col].abs().max(1.0), "column {col}: {g}");
        }
    }

    #[test]
    fn zero_columns_get_zero() {
        let system = two_by_two([0.0, 0.0, 0.0, 4.0], [0.0, 8.0]);
        let c = SubsetSolver::default().solve(&system, &[0, 1], &[0], None);
        assert_eq!(c[0], vec![0.0, 2.0]);
    }
}

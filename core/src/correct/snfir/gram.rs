//! The normal equations `G = Phi^T Phi`, `B = Phi^T Y` of a polynomial library, built once.
//!
//! Every column of the library is a product of two factors from the extended variables `w = [1, v_0, v_1,
//! ...]` (the constant is `w_0 w_0`, a linear term `w_0 w_i`), so every entry of `G` is a moment
//! `w_i w_j w_k w_l`, and the 52 975 upper-triangle entries of the paper's 325-column library are only
//! 20 475 distinct moments. [`GramPlan`] finds one representative column pair per distinct moment and packs
//! them into tiles of 3 x 4 dot products: for the paper's library the representatives of the moments
//! `(i <= j <= k <= l)` are the pairs `((i, j), (k, l))`, so column `(i, j)` meets every column from
//! `(j, j)` on, and those runs, sorted by where they start, tile as a staircase with 3.7 % padding
//! (`gram/plan.rs`). [`GramSystem::build`] computes the tiles over blocks of rows held column by column (the
//! 12 running sums of a tile stay in registers, each column is loaded once for 3 or 4 dot products), with
//! `Phi^T Y` and `Y^T Y` as further tiles of the same kernel. Where the rows are consecutive samples
//! ([`GramPlan::consecutive`]), the moments of the lag-1 inputs alone are derived from those of the lag-0
//! inputs (one row earlier) instead of summed.
//!
//! Rows are cut into segments of a fixed length; segments are summed independently (on the threads of the
//! current rayon pool) and their sums added in segment order, so results do not depend on the number of
//! threads. Within a segment every sum runs in a fixed order.

mod kernel;
mod plan;

use rayon::prelude::*;

use kernel::{accumulate_tiles, form_columns};
pub use plan::GramPlan;
use plan::Tile;

#[cfg(target_arch = "x86_64")]
pub(super) use kernel::x86;

/// Rows per block: each column of a block is 1 kB, the paper library's 332 columns 340 kB (in L2).
const BLOCK_ROWS: usize = 128;
/// Rows per segment, the unit of parallel work (a multiple of [`BLOCK_ROWS`]).
const SEGMENT_ROWS: usize = 32 * BLOCK_ROWS;
/// Partial sums per dot product (one vector of f64).
const LANES: usize = 4;
/// Dot products per tile: `TILE_A` first columns times `TILE_B` second columns. 3 x 4 running sums plus 3
/// loaded columns and one broadcast fill the 16 AVX2 registers.
const TILE_A: usize = 3;
const TILE_B: usize = 4;

/// The normal equations of a linear least-squares problem with several outputs (its Gram matrix and right-hand
/// sides; the nonlinear solvers' are [`crate::lsq::NormalEquations`]).
#[derive(Clone, Debug, PartialEq)]
pub struct GramSystem {
    /// Columns (unknowns per output).
    pub columns: usize,
    /// Outputs (right-hand sides).
    pub outputs: usize,
    /// Rows that went in.
    pub rows: usize,
    /// `Phi^T Phi`, full symmetric, row-major `columns x columns`.
    pub gram: Vec<f64>,
    /// `Phi^T Y`, row-major `columns x outputs`.
    pub rhs: Vec<f64>,
    /// `Y^T Y` diagonal: the sum of squares of each output.
    pub output_sum_sq: Vec<f64>,
}

impl GramSystem {
    /// Builds the normal equations over `rows` rows; `fill(row, v, y)` writes the library variables of row
    /// `row` (`v` has `plan.variables()` entries; the library's columns are formed from them) and its
    /// targets (`y` has the plan's outputs).
    pub fn build(
        plan: &GramPlan,
        rows: usize,
        fill: &(impl Fn(usize, &mut [f64], &mut [f64]) + Sync),
    ) -> Self {
        let segments: Vec<usize> = (0..rows).step_by(SEGMENT_ROWS).collect();
        let sum_segments = |tiles: &[Tile], sums: &mut [f64]| {
            let partial: Vec<(Vec<f64>, bool)> = segments
                .par_iter()
                .map_init(
                    || Workspace::new(plan),
                    |workspace, &start| {
                        segment_sums(plan, tiles, start, SEGMENT_ROWS.min(rows - start), fill, workspace)
                    },
                )
                .collect();
            for (segment, _) in &partial {
                for (sum, value) in sums.iter_mut().zip(segment) {
                    *sum += value;
                }
            }
            partial.iter().all(|(_, consecutive)| *consecutive)
        };
        let mut sums = vec![0.0; plan.sums_len()];
        let consecutive = sum_segments(&plan.tiles, &mut sums);
        if !plan.shifts.is_empty() && rows > 0 {
            if consecutive {
                let (first, last) = (extended_row(plan, fill, 0), extended_row(plan, fill, rows - 1));
                let product = |w: &[f64], f: [u16; 4]| {
                    (w[usize::from(f[0])] * w[usize::from(f[1])])
                        * (w[usize::from(f[2])] * w[usize::from(f[3])])
                };
                for s in &plan.shifts {
                    sums[s.moment as usize] = sums[s.source as usize] - product(&last, s.source_factors)
                        + product(&first, s.factors);
                }
            } else {
                // A variable is not its predecessor one row earlier somewhere: sum those moments too.
                sum_segments(&plan.shift_tiles, &mut sums);
            }
        }
        let (p, m) = (plan.columns, plan.outputs);
        let mut gram = vec![0.0; p * p];
        let mut entry = plan.moment_of_entry.iter();
        for a in 0..p {
            for b in a..p {
                let value = entry.next().map_or(0.0, |&m| sums[m as usize]);
                gram[a * p + b] = value;
                gram[b * p + a] = value;
            }
        }
        let rhs = sums[plan.moments..plan.moments + p * m].to_vec();
        let output_sum_sq = sums[plan.moments + p * m..plan.moments + p * m + m].to_vec();
        Self { columns: p, outputs: m, rows, gram, rhs, output_sum_sq }
    }

    /// The normal equations of the rows of `self` and `other` together (both from the same library).
    pub fn combined(&self, other: &Self) -> Self {
        let add = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x + y).collect::<Vec<_>>();
        Self {
            columns: self.columns,
            outputs: self.outputs,
            rows: self.rows + other.rows,
            gram: add(&self.gram, &other.gram),
            rhs: add(&self.rhs, &other.rhs),
            output_sum_sq: add(&self.output_sum_sq, &other.output_sum_sq),
        }
    }
}

/// A segment's buffers, reused from one segment to the next on a thread.
struct Workspace {
    /// Column-major: `block[c * BLOCK_ROWS + r]` is column c of row r; columns are the library's, the targets
    /// and one zero column.
    block: Vec<f64>,
    /// The extended variables, column-major likewise.
    w: Vec<f64>,
    /// One row's variables and targets.
    v: Vec<f64>,
    y: Vec<f64>,
}

impl Workspace {
    fn new(plan: &GramPlan) -> Self {
        Self {
            block: vec![0.0; (plan.columns + plan.outputs + 1) * BLOCK_ROWS],
            w: vec![0.0; plan.factors_len * BLOCK_ROWS],
            v: vec![0.0; plan.factors_len - 1],
            y: vec![0.0; plan.outputs],
        }
    }
}

/// The extended variables `[1, v...]` of row `r`.
fn extended_row(
    plan: &GramPlan,
    fill: &(impl Fn(usize, &mut [f64], &mut [f64]) + Sync),
    r: usize,
) -> Vec<f64> {
    let mut w = vec![0.0; plan.factors_len];
    let mut y = vec![0.0; plan.outputs];
    w[0] = 1.0;
    fill(r, &mut w[1..], &mut y);
    w
}

/// The sums of `tiles` over one segment of rows `start..start + count`, and whether every row's variables
/// follow from the row before as the plan's successions say (the segment's first row is compared with the
/// row before it).
fn segment_sums(
    plan: &GramPlan,
    tiles: &[Tile],
    start: usize,
    count: usize,
    fill: &(impl Fn(usize, &mut [f64], &mut [f64]) + Sync),
    workspace: &mut Workspace,
) -> (Vec<f64>, bool) {
    let (p, nw) = (plan.columns, plan.factors_len);
    let mut sums = vec![0.0; plan.sums_len()];
    let Workspace { block, w, v, y } = workspace;
    let mut consecutive = true;
    let mut previous = if start > 0 && !plan.successions.is_empty() {
        let mut before = vec![0.0; nw - 1];
        fill(start - 1, &mut before, y);
        Some(before)
    } else {
        None
    };
    let mut done = 0;
    while done < count {
        let n = BLOCK_ROWS.min(count - done);
        if n < BLOCK_ROWS {
            // Zero rows add nothing to any sum: every variable (the constant too) and target is 0 there.
            w.fill(0.0);
            block[p * BLOCK_ROWS..].fill(0.0);
        }
        for r in 0..n {
            fill(start + done + r, v, y);
            if !plan.successions.is_empty() {
                if let Some(before) = &mut previous {
                    consecutive &= plan.successions.iter().all(|&(var, pred)| {
                        v[usize::from(var)].to_bits() == before[usize::from(pred)].to_bits()
                    });
                    before.copy_from_slice(v);
                } else {
                    previous = Some(v.clone());
                }
            }
            w[r] = 1.0;
            for (i, &value) in v.iter().enumerate() {
                w[(i + 1) * BLOCK_ROWS + r] = value;
            }
            for (o, &value) in y.iter().enumerate() {
                block[(p + o) * BLOCK_ROWS + r] = value;
            }
        }
        form_columns(w, &plan.factors, &mut block[..p * BLOCK_ROWS]);
        accumulate_tiles(block, tiles, &mut sums);
        done += n;
    }
    (sums, consecutive)
}

#[cfg(test)]
mod tests {
    use super::super::library::{Library, Term};
    use super::*;

    #[test]
    fn paper_library_needs_20475_moments() {
        // Moments of degree <= 4 of 24 variables: C(28, 4).
        let plan = GramPlan::new(&Library::paper(1), 6);
        assert_eq!(plan.moments(), 20475);
        // The tiles cover them with little padding (and Phi^T Y, Y^T Y besides).
        let useful = 20475 + 325 * 6 + 6;
        assert!(plan.products_per_row() < useful * 105 / 100, "{}", plan.products_per_row());
        assert_eq!(plan.shifted_moments(), 0);
    }

    #[test]
    fn consecutive_rows_derive_the_lag_one_moments_and_broken_ones_sum_them() {
        let library = Library::paper(1);
        let plan = GramPlan::consecutive(&library, 6);
        // The constant and the 12 inputs at lag 1 alone: C(16, 4) - 1 moments.
        assert_eq!(plan.shifted_moments(), 1819);
        let x = |t: usize| -> Vec<f64> {
            (0..12).map(|i| (((t * 37 + i * 101) % 89) as f64 / 44.0 - 1.0) * (1.0 + i as f64)).collect()
        };
        // Row r holds x(r + 1) at lag 0 and x(r) at lag 1 ...
        let consecutive = |r: usize| -> Vec<f64> { x(r + 1).into_iter().chain(x(r)).collect() };
        // ... or, once every 1000 rows, a lag-1 sample from elsewhere.
        let broken = |r: usize| -> Vec<f64> {
            x(r + 1).into_iter().chain(x(if r % 1000 == 999 { r + 5 } else { r })).collect()
        };
        let y = |r: usize| -> Vec<f64> { (0..6).map(|o| ((r * 13 + o * 7) % 17) as f64 - 8.0).collect() };
        let rows = SEGMENT_ROWS + 300;
        let series: [&(dyn Fn(usize) -> Vec<f64> + Sync); 2] = [&consecutive, &broken];
        for v in series {
            let ne = GramSystem::build(&plan, rows, &|r, vr: &mut [f64], yr: &mut [f64]| {
                vr.copy_from_slice(&v(r));
                yr.copy_from_slice(&y(r));
            });
            let (gram, rhs, sum_sq) = direct(&library, rows, v, &y);
            let (sg, sr, ss) = scales(&gram, &sum_sq);
            assert_close(&ne.gram, &gram, &sg);
            assert_close(&ne.rhs, &rhs, &sr);
            assert_close(&ne.output_sum_sq, &sum_sq, &ss);
        }
    }

    /// The normal equations of `rows` rows of `library`, summed directly in the obvious order.
    fn direct(
        library: &Library,
        rows: usize,
        v: &dyn Fn(usize) -> Vec<f64>,
        y: &dyn Fn(usize) -> Vec<f64>,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let p = library.columns();
        let m = y(0).len();
        let mut gram = vec![0.0; p * p];
        let mut rhs = vec![0.0; p * m];
        let mut sum_sq = vec![0.0; m];
        let mut phi = vec![0.0; p];
        for r in 0..rows {
            library.fill_row(&v(r), &mut phi);
            let yr = y(r);
            for a in 0..p {
                for b in 0..p {
                    gram[a * p + b] += phi[a] * phi[b];
                }
                for o in 0..m {
                    rhs[a * m + o] += phi[a] * yr[o];
                }
            }
            for o in 0..m {
                sum_sq[o] += yr[o] * yr[o];
            }
        }
        (gram, rhs, sum_sq)
    }

    /// Entry `i` of `got` and `want` agree to a few ulps of `scale[i]`, a bound on the sum of |terms| (by
    /// Cauchy-Schwarz, `sqrt(G_aa G_bb)` for a Gram entry): summation orders (and FMA) differ.
    fn assert_close(got: &[f64], want: &[f64], scale: &[f64]) {
        assert_eq!(got.len(), want.len());
        for ((g, w), s) in got.iter().zip(want).zip(scale) {
            assert!((g - w).abs() <= 1e-12 * s.max(1.0), "{g} vs {w} (scale {s})");
        }
    }

    /// The scales of [`assert_close`] for the Gram matrix, `Phi^T Y` and `Y^T Y`.
    fn scales(gram: &[f64], sum_sq: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let p = (gram.len() as f64).sqrt() as usize;
        let g: Vec<f64> =
            (0..p * p).map(|e| (gram[(e / p) * (p + 1)] * gram[(e % p) * (p + 1)]).sqrt()).collect();
        let m = sum_sq.len();
        let r: Vec<f64> = (0..p * m).map(|e| (gram[(e / m) * (p + 1)] * sum_sq[e % m]).sqrt()).collect();
        (g, r, sum_sq.to_vec())
    }

    #[test]
    fn gram_equals_the_direct_product() {
        // A small library: constant, 3 linear, all 6 products of the 3 variables.
        let terms: Vec<Term> = std::iter::once(Term::Constant)
            .chain((0..3).map(Term::Linear))
            .chain((0..3).flat_map(|i| (i..3).map(move |j| Term::Quadratic(i, j))))
            .collect();
        let library = Library { variables: Vec::new(), terms };
        let plan = GramPlan::new(&library, 2);
        let v =
            |r: usize| -> Vec<f64> { (0..3).map(|i| ((r * 31 + i * 17) % 13) as f64 * 0.3 - 1.7).collect() };
        let y = |r: usize| -> Vec<f64> { vec![r as f64 * 0.01, ((r * 7) % 5) as f64] };
        // Not a multiple of the block size; more than one segment.
        for rows in [1, 150, SEGMENT_ROWS + 77] {
            let ne = GramSystem::build(&plan, rows, &|r, vr: &mut [f64], yr: &mut [f64]| {
                vr.copy_from_slice(&v(r));
                yr.copy_from_slice(&y(r));
            });
            let (gram, rhs, sum_sq) = direct(&library, rows, &v, &y);
            let (sg, sr, ss) = scales(&gram, &sum_sq);
            assert_close(&ne.gram, &gram, &sg);
            assert_close(&ne.rhs, &rhs, &sr);
            assert_close(&ne.output_sum_sq, &sum_sq, &ss);
        }
    }

    #[test]
    fn paper_library_gram_equals_the_direct_product_whatever_the_threads() {
        let library = Library::paper(1);
        let plan = GramPlan::new(&library, 6);
        let v = |r: usize| -> Vec<f64> {
            (0..24).map(|i| (((r * 37 + i * 101) % 89) as f64 / 44.0 - 1.0) * (1.0 + i as f64)).collect()
        };
        let y = |r: usize| -> Vec<f64> { (0..6).map(|o| ((r * 13 + o * 7) % 17) as f64 - 8.0).collect() };
        let fill = |r: usize, vr: &mut [f64], yr: &mut [f64]| {
            vr.copy_from_slice(&v(r));
            yr.copy_from_slice(&y(r));
        };
        let rows = 2 * SEGMENT_ROWS + 300;
        let build_with = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a pool");
            pool.install(|| GramSystem::build(&plan, rows, &fill))
        };
        let one = build_with(1);
        let (gram, rhs, sum_sq) = direct(&library, rows, &v, &y);
        let (sg, sr, ss) = scales(&gram, &sum_sq);
        assert_close(&one.gram, &gram, &sg);
        assert_close(&one.rhs, &rhs, &sr);
        assert_close(&one.output_sum_sq, &sum_sq, &ss);
        // Bit for bit the same on any number of threads.
        assert_eq!(build_with(3), one);
    }
}

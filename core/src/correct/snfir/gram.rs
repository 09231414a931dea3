//! The normal equations `G = Phi^T Phi`, `B = Phi^T Y` of a polynomial library, built once.
//!
//! Every entry of `G` is a moment of the lagged variables of degree at most four (`z_i z_j * z_k z_l`), and
//! the 52 975 upper-triangle entries of the paper's 325-column library are only 20 475 distinct moments.
//! [`GramPlan`] finds one representative column pair per distinct moment; [`GramSystem::build`]
//! computes just those dot products, a block of rows at a time (the block's columns stay in L1/L2), and
//! assembles `G` from them. Sums run in a fixed order, so results do not depend on threads or machines.

use std::collections::HashMap;

use super::library::Term;

/// Rows per block: 325 columns x 64 rows of f64 is 166 kB, which stays in L2 while the dots run.
const BLOCK_ROWS: usize = 64;
/// Independent accumulators per dot product (lets the compiler use vector lanes without reassociating).
const LANES: usize = 8;

/// Which dot products to compute for the Gram matrix of a library.
#[derive(Clone, Debug)]
pub struct GramPlan {
    columns: usize,
    /// Number of distinct moments.
    moments: usize,
    /// The dot products to compute, four at a time with a shared first column: `(a, [b; 4], [moment; 4])`.
    /// Each distinct moment appears once; groups are padded with the zero column `columns` and the
    /// discarded moment slot `moments`.
    groups: Vec<Group>,
    /// For each upper-triangle entry `(a, b)`, `a <= b`, row-major: the index of its moment.
    moment_of_entry: Vec<u32>,
}

impl GramPlan {
    /// The plan for a library with these columns.
    pub fn new(terms: &[Term]) -> Self {
        let columns = terms.len();
        let mut index_of: HashMap<[u16; 4], u32> = HashMap::with_capacity(columns * 8);
        let mut representatives = Vec::new();
        let mut moment_of_entry = Vec::with_capacity(columns * (columns + 1) / 2);
        for a in 0..columns {
            let fa = terms[a].factors();
            for b in a..columns {
                let fb = terms[b].factors();
                let mut key = [fa.0, fa.1, fb.0, fb.1];
                key.sort_unstable();
                let next = representatives.len() as u32;
                let moment = *index_of.entry(key).or_insert_with(|| {
                    representatives.push((a as u32, b as u32));
                    next
                });
                moment_of_entry.push(moment);
            }
        }
        let moments = representatives.len();
        let mut groups: Vec<Group> = Vec::with_capacity(moments / 4 + columns);
        let (zero, discard) = (columns as u32, moments as u32);
        for (moment, &(a, b)) in representatives.iter().enumerate() {
            match groups.last_mut() {
                Some(group) if group.a == a && group.filled < 4 => {
                    group.b[group.filled] = b;
                    group.moment[group.filled] = moment as u32;
                    group.filled += 1;
                }
                _ => groups.push(Group {
                    a,
                    b: [b, zero, zero, zero],
                    moment: [moment as u32, discard, discard, discard],
                    filled: 1,
                }),
            }
        }
        Self { columns, moments, groups, moment_of_entry }
    }

    /// Distinct moments (dot products per row block).
    pub fn moments(&self) -> usize {
        self.moments
    }

    /// Columns of the library.
    pub fn columns(&self) -> usize {
        self.columns
    }
}

/// Four dot products sharing their first column.
#[derive(Clone, Copy, Debug)]
struct Group {
    a: u32,
    b: [u32; 4],
    moment: [u32; 4],
    filled: usize,
}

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
    /// Builds the normal equations over `rows` rows; `fill(row, phi, y)` writes the library row and the
    /// targets of row `row` (`phi` has `plan.columns()` entries, `y` has `outputs`).
    pub fn build(
        plan: &GramPlan,
        outputs: usize,
        rows: usize,
        mut fill: impl FnMut(usize, &mut [f64], &mut [f64]),
    ) -> Self {
        let p = plan.columns;
        // One more moment slot for the padding of the groups, one more (zero) column in the block.
        let mut moments = vec![0.0; plan.moments + 1];
        let mut rhs = vec![0.0; p * outputs];
        let mut output_sum_sq = vec![0.0; outputs];
        // Column-major blocks: block[c * BLOCK_ROWS + r] is column c of row r of the block.
        let mut block = vec![0.0; (p + 1) * BLOCK_ROWS];
        let mut targets = vec![0.0; outputs * BLOCK_ROWS];
        let mut phi = vec![0.0; p];
        let mut y = vec![0.0; outputs];
        let mut start = 0;
        while start < rows {
            let count = BLOCK_ROWS.min(rows - start);
            if count < BLOCK_ROWS {
                // Zero rows add nothing to any sum (the zero column stays zero throughout).
                block.fill(0.0);
                targets.fill(0.0);
            }
            for r in 0..count {
                fill(start + r, &mut phi, &mut y);
                for (c, &value) in phi.iter().enumerate() {
                    block[c * BLOCK_ROWS + r] = value;
                }
                for (o, &value) in y.iter().enumerate() {
                    targets[o * BLOCK_ROWS + r] = value;
                }
            }
            accumulate_moments(&block, &plan.groups, &mut moments);
            accumulate_rhs(&block[..p * BLOCK_ROWS], &targets, &mut rhs, &mut output_sum_sq);
            start += count;
        }
        let mut gram = vec![0.0; p * p];
        let mut entry = plan.moment_of_entry.iter();
        for a in 0..p {
            for b in a..p {
                let value = entry.next().map_or(0.0, |&m| moments[m as usize]);
                gram[a * p + b] = value;
                gram[b * p + a] = value;
            }
        }
        Self { columns: p, outputs, rows, gram, rhs, output_sum_sq }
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

fn column(block: &[f64], c: usize) -> &[f64; BLOCK_ROWS] {
    let start = c * BLOCK_ROWS;
    // The slice is exactly BLOCK_ROWS long by construction of the blocks.
    <&[f64; BLOCK_ROWS]>::try_from(&block[start..start + BLOCK_ROWS]).unwrap_or(&[0.0; BLOCK_ROWS])
}

/// Dot product with [`LANES`] independent partial sums, summed in a fixed order; inlined into the
/// multiversioned kernels so that it is compiled for their targets (`fma` as the kernel detected it).
#[inline(always)]
fn dot(a: &[f64; BLOCK_ROWS], b: &[f64; BLOCK_ROWS], fma: bool) -> f64 {
    let mut acc = [0.0f64; LANES];
    for r in (0..BLOCK_ROWS).step_by(LANES) {
        for l in 0..LANES {
            acc[l] = if fma { a[r + l].mul_add(b[r + l], acc[l]) } else { acc[l] + a[r + l] * b[r + l] };
        }
    }
    acc.iter().sum()
}

/// Adds this block's dot product of each group's pairs to their moments.
///
/// Each group computes four dots sharing column `a`, with [`LANES`] partial sums each: 4 x 8 independent
/// chains keep the FMA units busy, and `a` is loaded once per four dots. Compiled for AVX2+FMA and AVX-512
/// besides the baseline and chosen at run time; with FMA each product is rounded once, so the last bits of
/// the sums differ between machines with and without it (results are the same on every run of a machine).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn accumulate_moments(block: &[f64], groups: &[Group], moments: &mut [f64]) {
    let fma = multiversion::target::target_cfg_f!(target_feature = "fma");
    for group in groups {
        let ca = column(block, group.a as usize);
        let cb: [&[f64; BLOCK_ROWS]; 4] = std::array::from_fn(|k| column(block, group.b[k] as usize));
        let mut acc = [[0.0f64; LANES]; 4];
        for r in (0..BLOCK_ROWS).step_by(LANES) {
            for k in 0..4 {
                for l in 0..LANES {
                    acc[k][l] = if fma {
                        ca[r + l].mul_add(cb[k][r + l], acc[k][l])
                    } else {
                        acc[k][l] + ca[r + l] * cb[k][r + l]
                    };
                }
            }
        }
        for k in 0..4 {
            moments[group.moment[k] as usize] += acc[k].iter().sum::<f64>();
        }
    }
}

/// Adds this block's `Phi^T Y` and `Y^T Y` contributions.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn accumulate_rhs(block: &[f64], targets: &[f64], rhs: &mut [f64], output_sum_sq: &mut [f64]) {
    let fma = multiversion::target::target_cfg_f!(target_feature = "fma");
    let outputs = output_sum_sq.len();
    let columns = block.len() / BLOCK_ROWS;
    for a in 0..columns {
        for o in 0..outputs {
            rhs[a * outputs + o] += dot(column(block, a), column(targets, o), fma);
        }
    }
    for (o, sum) in output_sum_sq.iter_mut().enumerate() {
        *sum += dot(column(targets, o), column(targets, o), fma);
    }
}

#[cfg(test)]
mod tests {
    use super::super::library::Library;
    use super::*;

    #[test]
    fn paper_library_needs_20475_moments() {
        // Moments of degree <= 4 of 24 variables: C(28, 4).
        assert_eq!(GramPlan::new(&Library::paper(1).terms).moments(), 20475);
    }

    #[test]
    fn gram_equals_the_direct_product() {
        // A small library: constant, 3 linear, all 6 products of the 3 variables.
        let terms: Vec<Term> = std::iter::once(Term::Constant)
            .chain((0..3).map(Term::Linear))
            .chain((0..3).flat_map(|i| (i..3).map(move |j| Term::Quadratic(i, j))))
            .collect();
        let library = Library { variables: Vec::new(), terms };
        let plan = GramPlan::new(&library.terms);
        let p = library.columns();
        let rows = 150; // not a multiple of the block size
        let v =
            |r: usize| -> Vec<f64> { (0..3).map(|i| ((r * 31 + i * 17) % 13) as f64 * 0.3 - 1.7).collect() };
        let y = |r: usize| -> [f64; 2] { [r as f64 * 0.01, ((r * 7) % 5) as f64] };
        let ne = GramSystem::build(&plan, 2, rows, |r, phi, out| {
            library.fill_row(&v(r), phi);
            out.copy_from_slice(&y(r));
        });
        let mut gram = vec![0.0; p * p];
        let mut rhs = vec![0.0; p * 2];
        let mut phi = vec![0.0; p];
        for r in 0..rows {
            library.fill_row(&v(r), &mut phi);
            for a in 0..p {
                for b in 0..p {
                    gram[a * p + b] += phi[a] * phi[b];
                }
                for o in 0..2 {
                    rhs[a * 2 + o] += phi[a] * y(r)[o];
                }
            }
        }
        for (got, want) in ne.gram.iter().zip(&gram) {
            // Different summation orders (and FMA): a few ulps of the sum of |terms|.
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{got} vs {want}");
        }
        for (got, want) in ne.rhs.iter().zip(&rhs) {
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{got} vs {want}");
        }
    }
}

//! The normal equations `G = Phi^T Phi`, `B = Phi^T Y` of a polynomial library, built once.
//!
//! Every entry of `G` is a moment of the lagged variables of degree at most four (`z_i z_j * z_k z_l`), and
//! the 52 975 upper-triangle entries of the paper's 325-column library are only 20 475 distinct moments.
//! [`GramPlan`] finds one representative column pair per distinct moment; [`NormalEquations::build`]
//! computes just those dot products, a block of rows at a time (the block's columns stay in L1/L2), and
//! assembles `G` from them. Sums run in a fixed order, so results do not depend on threads or machines.

use std::collections::HashMap;

use super::library::{Library, Term};

/// Rows per block: 325 columns x 64 rows of f64 is 166 kB, which stays in L2 while the dots run.
const BLOCK_ROWS: usize = 64;
/// Independent accumulators per dot product (lets the compiler use vector lanes without reassociating).
const LANES: usize = 8;

/// Which dot products to compute for the Gram matrix of a library.
#[derive(Clone, Debug)]
pub struct GramPlan {
    columns: usize,
    /// For each distinct moment, a pair of columns `(a, b)` whose product is that moment.
    representatives: Vec<(u32, u32)>,
    /// For each upper-triangle entry `(a, b)`, `a <= b`, row-major: the index of its moment.
    moment_of_entry: Vec<u32>,
}

impl GramPlan {
    /// The plan for `library`.
    pub fn new(library: &Library) -> Self {
        let terms = library.terms();
        let columns = terms.len();
        let factors = |t: Term| -> [u16; 2] {
            // Variable i is encoded as i + 1 so that 0 means "no factor".
            match t {
                Term::Constant => [0, 0],
                Term::Linear(i) => [0, i + 1],
                Term::Quadratic(i, j) => [i + 1, j + 1],
            }
        };
        let mut index_of: HashMap<[u16; 4], u32> = HashMap::with_capacity(columns * 8);
        let mut representatives = Vec::new();
        let mut moment_of_entry = Vec::with_capacity(columns * (columns + 1) / 2);
        for a in 0..columns {
            let fa = factors(terms[a]);
            for b in a..columns {
                let fb = factors(terms[b]);
                let mut key = [fa[0], fa[1], fb[0], fb[1]];
                key.sort_unstable();
                let next = representatives.len() as u32;
                let moment = *index_of.entry(key).or_insert_with(|| {
                    representatives.push((a as u32, b as u32));
                    next
                });
                moment_of_entry.push(moment);
            }
        }
        Self { columns, representatives, moment_of_entry }
    }

    /// Distinct moments (dot products per row block).
    pub fn moments(&self) -> usize {
        self.representatives.len()
    }

    /// Columns of the library.
    pub fn columns(&self) -> usize {
        self.columns
    }
}

/// Normal equations of a least-squares problem with several outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct NormalEquations {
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

impl NormalEquations {
    /// Builds the normal equations over `rows` rows; `fill(row, phi, y)` writes the library row and the
    /// targets of row `row` (`phi` has `plan.columns()` entries, `y` has `outputs`).
    pub fn build(
        plan: &GramPlan,
        outputs: usize,
        rows: usize,
        mut fill: impl FnMut(usize, &mut [f64], &mut [f64]),
    ) -> Self {
        let p = plan.columns;
        let mut moments = vec![0.0; plan.moments()];
        let mut rhs = vec![0.0; p * outputs];
        let mut output_sum_sq = vec![0.0; outputs];
        // Column-major blocks: block[c * BLOCK_ROWS + r] is column c of row r of the block.
        let mut block = vec![0.0; p * BLOCK_ROWS];
        let mut targets = vec![0.0; outputs * BLOCK_ROWS];
        let mut phi = vec![0.0; p];
        let mut y = vec![0.0; outputs];
        let mut start = 0;
        while start < rows {
            let count = BLOCK_ROWS.min(rows - start);
            if count < BLOCK_ROWS {
                // Zero rows add nothing to any sum.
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
            for (moment, &(a, b)) in moments.iter_mut().zip(&plan.representatives) {
                *moment += dot(column(&block, a as usize), column(&block, b as usize));
            }
            for a in 0..p {
                for o in 0..outputs {
                    rhs[a * outputs + o] += dot(column(&block, a), column(&targets, o));
                }
            }
            for (o, sum) in output_sum_sq.iter_mut().enumerate() {
                *sum += dot(column(&targets, o), column(&targets, o));
            }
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

/// Dot product with [`LANES`] independent partial sums, summed in a fixed order.
fn dot(a: &[f64; BLOCK_ROWS], b: &[f64; BLOCK_ROWS]) -> f64 {
    let mut acc = [0.0f64; LANES];
    for (ca, cb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] += ca[l] * cb[l];
        }
    }
    acc.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_library_needs_20475_moments() {
        // Moments of degree <= 4 of 24 variables: C(28, 4).
        assert_eq!(GramPlan::new(&Library::new(12, 1)).moments(), 20475);
    }

    #[test]
    fn gram_equals_the_direct_product() {
        let library = Library::new(3, 1);
        let plan = GramPlan::new(&library);
        let p = library.columns();
        let rows = 150; // not a multiple of the block size
        let z =
            |r: usize| -> Vec<f64> { (0..6).map(|i| ((r * 31 + i * 17) % 13) as f64 * 0.3 - 1.7).collect() };
        let y = |r: usize| -> [f64; 2] { [r as f64 * 0.01, ((r * 7) % 5) as f64] };
        let ne = NormalEquations::build(&plan, 2, rows, |r, phi, out| {
            library.fill_row(&z(r), phi);
            out.copy_from_slice(&y(r));
        });
        let mut gram = vec![0.0; p * p];
        let mut rhs = vec![0.0; p * 2];
        let mut phi = vec![0.0; p];
        for r in 0..rows {
            library.fill_row(&z(r), &mut phi);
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
            // Different summation orders: relative rounding of a few ulps of the sum of |terms|.
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{got} vs {want}");
        }
        for (got, want) in ne.rhs.iter().zip(&rhs) {
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{got} vs {want}");
        }
    }
}

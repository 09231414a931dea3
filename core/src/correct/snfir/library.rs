//! The SNFIR candidate library (paper Eqs. 21-27): the constant, the lagged inputs, and every quadratic
//! monomial of the lagged inputs with cross terms.
//!
//! Column order: `1`, then the lagged variables `z = [x(t), x(t-1), ..., x(t-k)]` (inputs in the order of
//! [`INPUT_NAMES`](crate::correct::features::INPUT_NAMES) within each lag), then `z_i * z_j` for `i <= j` in
//! row-major order of the upper triangle. With 12 inputs and k = 1 that is 1 + 24 + 300 = 325 columns.

use crate::correct::features::INPUT_NAMES;

/// Largest supported lag count: variable indices must fit the term encoding.
pub const MAX_LAGS: usize = 8;

/// One column of the library.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Term {
    /// The constant 1.
    Constant,
    /// A lagged variable `z_i`.
    Linear(u16),
    /// A product `z_i * z_j`, `i <= j`.
    Quadratic(u16, u16),
}

/// The shape of a library: how many inputs per time step and how many lags.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Library {
    inputs: usize,
    lags: usize,
}

impl Library {
    /// A library over `inputs` inputs per step with `lags` lags (`x(t)` .. `x(t-lags)`).
    pub fn new(inputs: usize, lags: usize) -> Self {
        Self { inputs, lags: lags.min(MAX_LAGS) }
    }

    /// Inputs per time step.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Lags.
    pub fn lags(&self) -> usize {
        self.lags
    }

    /// Lagged variables: `inputs * (lags + 1)`.
    pub fn variables(&self) -> usize {
        self.inputs * (self.lags + 1)
    }

    /// Columns: `1 + v + v (v + 1) / 2`.
    pub fn columns(&self) -> usize {
        let v = self.variables();
        1 + v + v * (v + 1) / 2
    }

    /// The terms in column order.
    pub fn terms(&self) -> Vec<Term> {
        let v = self.variables() as u16;
        let mut terms = Vec::with_capacity(self.columns());
        terms.push(Term::Constant);
        terms.extend((0..v).map(Term::Linear));
        for i in 0..v {
            terms.extend((i..v).map(|j| Term::Quadratic(i, j)));
        }
        terms
    }

    /// Fills `row` (length [`columns`](Self::columns)) with the library evaluated at lagged variables `z`.
    pub fn fill_row(&self, z: &[f64], row: &mut [f64]) {
        let v = self.variables();
        row[0] = 1.0;
        row[1..=v].copy_from_slice(&z[..v]);
        let mut at = 1 + v;
        for i in 0..v {
            let zi = z[i];
            for (out, &zj) in row[at..at + v - i].iter_mut().zip(&z[i..v]) {
                *out = zi * zj;
            }
            at += v - i;
        }
    }

    /// The name of variable `z_i`, like `tau3(t-1)`.
    pub fn variable_name(&self, index: u16) -> String {
        let index = usize::from(index);
        let lag = index / self.inputs;
        let input = index % self.inputs;
        let name = INPUT_NAMES.get(input).copied().unwrap_or("x");
        if lag == 0 { format!("{name}(t)") } else { format!("{name}(t-{lag})") }
    }

    /// The readable name of a term, like `1`, `Tx(t)` or `Tx(t-1)*tau3(t)`.
    pub fn term_name(&self, term: Term) -> String {
        match term {
            Term::Constant => "1".to_string(),
            Term::Linear(i) => self.variable_name(i),
            Term::Quadratic(i, j) => format!("{}*{}", self.variable_name(i), self.variable_name(j)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_library_has_325_columns() {
        let library = Library::new(12, 1);
        assert_eq!(library.variables(), 24);
        assert_eq!(library.columns(), 325);
        assert_eq!(library.terms().len(), 325);
    }

    #[test]
    fn fill_row_matches_terms() {
        let library = Library::new(3, 1);
        let z = [1.5, -2.0, 3.0, 0.5, 7.0, -1.0];
        let mut row = vec![0.0; library.columns()];
        library.fill_row(&z, &mut row);
        for (value, term) in row.iter().zip(library.terms()) {
            let expected = match term {
                Term::Constant => 1.0,
                Term::Linear(i) => z[usize::from(i)],
                Term::Quadratic(i, j) => z[usize::from(i)] * z[usize::from(j)],
            };
            assert_eq!(*value, expected, "{term:?}");
        }
    }

    #[test]
    fn names_read_like_the_paper() {
        let library = Library::new(12, 1);
        let terms = library.terms();
        assert_eq!(library.term_name(terms[0]), "1");
        assert_eq!(library.term_name(terms[1]), "Tx(t)");
        assert_eq!(library.term_name(terms[13]), "Tx(t-1)");
        assert_eq!(library.term_name(Term::Quadratic(8, 12)), "tau3(t)*Tx(t-1)");
    }
}

//! The SNFIR candidate library: variables computed from the input history, and terms (the constant,
//! single variables, products of two variables) that are the columns of the regression.
//!
//! The paper's library (Eqs. 21-27, [`Library::paper`]) has the lagged inputs
//! `z = [x(t), x(t-1), ..., x(t-k)]` as variables (inputs in the order of
//! [`INPUT_NAMES`] within each lag) and the columns `1`, every `z_i`, and `z_i * z_j` for `i <= j` in row-major
//! order of the upper triangle: 1 + 24 + 300 = 325 columns for 12 inputs and k = 1.
//!
//! The improved library ([`Library::improved`]) adds two kinds of variables: an input at time t clipped to
//! its training range, and an input's first difference scaled by its training standard deviation and
//! clipped; see [`SnfirConfig::improved`](super::SnfirConfig::improved) for its columns.

use crate::correct::features::{INPUT_NAMES, INPUTS};

/// Largest supported lag.
pub const MAX_LAGS: usize = 16;

/// How a variable is computed from the (standardised) input history `u`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VariableKind {
    /// `u_i(t - lag)`.
    Lagged {
        /// Input index.
        input: u8,
        /// Lag in samples.
        lag: u8,
    },
    /// `clip(u_i(t))` to the training range.
    Clipped {
        /// Input index.
        input: u8,
    },
    /// `clip((u_i(t) - u_i(t-1)) / scale)` with the training standard deviation as scale.
    Difference {
        /// Input index.
        input: u8,
    },
}

/// A variable with the statistics that define it (identity for the plain lagged inputs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variable {
    /// What it is.
    pub kind: VariableKind,
    /// Divisor (differences only; 1 otherwise).
    pub scale: f64,
    /// Lower clip bound (-inf: none).
    pub min: f64,
    /// Upper clip bound (+inf: none).
    pub max: f64,
}

impl Variable {
    /// An unclipped, unscaled variable.
    pub fn plain(kind: VariableKind) -> Self {
        Self { kind, scale: 1.0, min: f64::NEG_INFINITY, max: f64::INFINITY }
    }

    /// Lag of history this variable needs.
    pub fn lag_needed(&self) -> usize {
        match self.kind {
            VariableKind::Lagged { lag, .. } => usize::from(lag),
            VariableKind::Clipped { .. } => 0,
            VariableKind::Difference { .. } => 1,
        }
    }

    /// The raw value (before scale and clip) from history `past(lag)`.
    pub fn raw<'a>(&self, past: impl Fn(usize) -> &'a [f64; INPUTS]) -> f64 {
        match self.kind {
            VariableKind::Lagged { input, lag } => past(usize::from(lag))[usize::from(input)],
            VariableKind::Clipped { input } => past(0)[usize::from(input)],
            VariableKind::Difference { input } => past(0)[usize::from(input)] - past(1)[usize::from(input)],
        }
    }

    /// The value from a raw value: scaled, then clipped.
    pub fn finish(&self, raw: f64) -> f64 {
        (raw / self.scale).clamp(self.min, self.max)
    }

    /// Readable name: `tau3(t-1)`, `[Tx(t)]` (clipped), `[dTx(t)]` (scaled, clipped difference).
    pub fn name(&self) -> String {
        let input_name = |i: u8| INPUT_NAMES.get(usize::from(i)).copied().unwrap_or("x");
        match self.kind {
            VariableKind::Lagged { input, lag: 0 } => format!("{}(t)", input_name(input)),
            VariableKind::Lagged { input, lag } => format!("{}(t-{lag})", input_name(input)),
            VariableKind::Clipped { input } => format!("[{}(t)]", input_name(input)),
            VariableKind::Difference { input } => format!("[d{}(t)]", input_name(input)),
        }
    }
}

/// One column of the library.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Term {
    /// The constant 1.
    Constant,
    /// Variable `v`.
    Linear(u16),
    /// The product of variables `v <= w`.
    Quadratic(u16, u16),
}

impl Term {
    /// Factor variable indices plus one (0: no factor): `Constant = (0, 0)`, `Linear(v) = (0, v + 1)`.
    pub fn factors(self) -> (u16, u16) {
        match self {
            Term::Constant => (0, 0),
            Term::Linear(v) => (0, v + 1),
            Term::Quadratic(v, w) => (v + 1, w + 1),
        }
    }
}

/// Variables and the terms built from them.
#[derive(Clone, Debug, PartialEq)]
pub struct Library {
    /// The variables, in order.
    pub variables: Vec<Variable>,
    /// The columns, in order.
    pub terms: Vec<Term>,
}

impl Library {
    /// The paper's library over `INPUTS` inputs with `lags` lags.
    pub fn paper(lags: usize) -> Self {
        let variables: Vec<Variable> = (0..=lags.min(MAX_LAGS))
            .flat_map(|lag| {
                (0..INPUTS).map(move |input| {
                    Variable::plain(VariableKind::Lagged { input: input as u8, lag: lag as u8 })
                })
            })
            .collect();
        let all: Vec<u16> = (0..variables.len() as u16).collect();
        let terms = terms(&all, &all);
        Self { variables, terms }
    }

    /// The improved library's variables (statistics still identity) and terms: the LM pose at lags
    /// `0..=pose_lags` and the torques at `0..=torque_lags` as linear terms, and every quadratic monomial of
    /// the clipped inputs and clipped differences at t.
    pub fn improved(pose_lags: usize, torque_lags: usize) -> Self {
        let lagged = |inputs: std::ops::Range<usize>, lags: usize| {
            (0..=lags.min(MAX_LAGS)).flat_map(move |lag| {
                inputs.clone().map(move |input| {
                    Variable::plain(VariableKind::Lagged { input: input as u8, lag: lag as u8 })
                })
            })
        };
        let mut variables: Vec<Variable> =
            lagged(0..6, pose_lags).chain(lagged(6..INPUTS, torque_lags)).collect();
        let linear: Vec<u16> = (0..variables.len() as u16).collect();
        let first_quadratic = variables.len() as u16;
        variables.extend((0..INPUTS).map(|i| Variable::plain(VariableKind::Clipped { input: i as u8 })));
        variables.extend((0..INPUTS).map(|i| Variable::plain(VariableKind::Difference { input: i as u8 })));
        let quadratic: Vec<u16> = (first_quadratic..variables.len() as u16).collect();
        Self { terms: terms(&linear, &quadratic), variables }
    }

    /// Columns.
    pub fn columns(&self) -> usize {
        self.terms.len()
    }

    /// The longest lag any variable needs.
    pub fn max_lag(&self) -> usize {
        max_lag(&self.variables)
    }

    /// Fills `row` (one entry per term) from the variable values `v`.
    pub fn fill_row(&self, v: &[f64], row: &mut [f64]) {
        for (out, term) in row.iter_mut().zip(&self.terms) {
            *out = match *term {
                Term::Constant => 1.0,
                Term::Linear(a) => v[usize::from(a)],
                Term::Quadratic(a, b) => v[usize::from(a)] * v[usize::from(b)],
            };
        }
    }

    /// The readable name of a term, like `1`, `Tx(t)` or `Tx(t-1)*tau3(t)`.
    pub fn term_name(&self, term: Term) -> String {
        term_name(&self.variables, term)
    }
}

/// The readable name of a term over `variables`.
pub fn term_name(variables: &[Variable], term: Term) -> String {
    let name = |v: u16| variables.get(usize::from(v)).map_or_else(|| format!("v{v}"), Variable::name);
    match term {
        Term::Constant => "1".to_string(),
        Term::Linear(v) => name(v),
        Term::Quadratic(v, w) => format!("{}*{}", name(v), name(w)),
    }
}

/// The longest lag any of `variables` needs.
pub fn max_lag(variables: &[Variable]) -> usize {
    variables.iter().map(Variable::lag_needed).max().unwrap_or(0)
}

/// The constant, `linear` variables alone, and products `v * w` (`v <= w`) of `quadratic` variables.
fn terms(linear: &[u16], quadratic: &[u16]) -> Vec<Term> {
    let mut terms = vec![Term::Constant];
    terms.extend(linear.iter().map(|&v| Term::Linear(v)));
    for (i, &v) in quadratic.iter().enumerate() {
        terms.extend(quadratic[i..].iter().map(|&w| Term::Quadratic(v, w)));
    }
    terms
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_library_has_325_columns() {
        let library = Library::paper(1);
        assert_eq!(library.variables.len(), 24);
        assert_eq!(library.columns(), 325);
        assert_eq!(library.max_lag(), 1);
    }

    #[test]
    fn improved_library_has_367_columns() {
        // 1 + 6 x 9 + 6 x 2 + 24 x 25 / 2.
        let library = Library::improved(8, 1);
        assert_eq!(library.columns(), 367);
        assert_eq!(library.max_lag(), 8);
    }

    #[test]
    fn fill_row_matches_terms() {
        let library = Library::paper(1);
        let v: Vec<f64> = (0..24).map(|i| i as f64 * 0.5 - 3.0).collect();
        let mut row = vec![0.0; library.columns()];
        library.fill_row(&v, &mut row);
        for (value, term) in row.iter().zip(&library.terms) {
            let expected = match *term {
                Term::Constant => 1.0,
                Term::Linear(i) => v[usize::from(i)],
                Term::Quadratic(i, j) => v[usize::from(i)] * v[usize::from(j)],
            };
            assert_eq!(*value, expected, "{term:?}");
        }
    }

    #[test]
    fn names_read_like_the_paper() {
        let library = Library::paper(1);
        assert_eq!(library.term_name(library.terms[0]), "1");
        assert_eq!(library.term_name(library.terms[1]), "Tx(t)");
        assert_eq!(library.term_name(library.terms[13]), "Tx(t-1)");
        assert_eq!(library.term_name(Term::Quadratic(8, 12)), "tau3(t)*Tx(t-1)");
        let improved = Library::improved(8, 1);
        let names: Vec<String> = improved.variables.iter().map(Variable::name).collect();
        assert!(names.contains(&"[Tx(t)]".to_string()) && names.contains(&"[dtau6(t)]".to_string()));
    }

    #[test]
    fn variables_scale_then_clip() {
        let mut v = Variable::plain(VariableKind::Difference { input: 0 });
        v.scale = 2.0;
        v.min = -1.0;
        v.max = 1.0;
        let history = [[3.0; INPUTS], [0.5; INPUTS]];
        let raw = v.raw(|lag| &history[lag]);
        assert_eq!(raw, 2.5);
        assert_eq!(v.finish(raw), 1.0); // 1.25 clipped
        assert_eq!(v.finish(-1.0), -0.5);
    }
}

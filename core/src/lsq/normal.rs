//! The normal equations of a problem at one state, accumulated residual row by residual row.

use nalgebra::{SMatrix, SVector};

use super::kernel::RobustKernel;

/// One scalar residual and its Jacobian row.
pub type Row<const N: usize> = ([f64; N], f64);

/// Cost, `H` and `g` of a problem at one state (see the [module conventions](super)), and how many scalar
/// residuals went in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalEquations<const N: usize> {
    cost: f64,
    /// The upper triangle of `H` (`upper[m][n]`, `n >= m`).
    upper: [[f64; N]; N],
    gradient: [f64; N],
    residuals: usize,
}

impl<const N: usize> Default for NormalEquations<N> {
    fn default() -> Self {
        Self { cost: 0.0, upper: [[0.0; N]; N], gradient: [0.0; N], residuals: 0 }
    }
}

impl<const N: usize> NormalEquations<N> {
    /// Nothing accumulated yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The equations of a state where the residuals are not defined: an infinite cost, which the solver
    /// never accepts.
    pub fn undefined() -> Self {
        Self { cost: f64::INFINITY, ..Self::default() }
    }

    /// Adds one residual block of one or more scalar `rows`, weighed by `scale` and by `kernel` at the
    /// block's squared length.
    #[inline(always)]
    pub fn add(&mut self, rows: &[Row<N>], scale: f64, kernel: &impl RobustKernel) {
        let squared: f64 = rows.iter().map(|(_, e)| e * e).sum();
        self.cost += scale * kernel.rho(squared);
        let weight = scale * kernel.weight(squared);
        for (j, e) in rows {
            for m in 0..N {
                let weighted = weight * j[m];
                self.gradient[m] += weighted * e;
                let row = &mut self.upper[m];
                for n in m..N {
                    row[n] += weighted * j[n];
                }
            }
        }
        self.residuals += rows.len();
    }

    /// Adds a Gaussian prior `sum_a weights[a] x[a]^2` that pulls the parameters towards zero.
    pub fn add_prior(&mut self, weights: &SVector<f64, N>, x: &SVector<f64, N>) {
        self.cost += x.component_mul(x).dot(weights);
        for a in 0..N {
            self.upper[a][a] += weights[a];
            self.gradient[a] += weights[a] * x[a];
        }
    }

    /// The cost.
    pub fn cost(&self) -> f64 {
        self.cost
    }

    /// `H`, the information matrix at this state.
    pub fn hessian(&self) -> SMatrix<f64, N, N> {
        SMatrix::from_fn(|m, n| if n >= m { self.upper[m][n] } else { self.upper[n][m] })
    }

    /// `g`.
    pub fn gradient(&self) -> SVector<f64, N> {
        SVector::from(self.gradient)
    }

    /// Scalar residuals added (the prior's not counted).
    pub fn residuals(&self) -> usize {
        self.residuals
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lsq::{Huber, Quadratic};
    use nalgebra::{Matrix2x3, Vector2, Vector3};

    #[test]
    fn rows_give_the_weighted_normal_equations() {
        let j = Matrix2x3::new(1.0, -2.0, 0.5, 0.3, 0.7, -1.1);
        let r = Vector2::new(0.4, -0.9);
        let rows = [([j[(0, 0)], j[(0, 1)], j[(0, 2)]], r.x), ([j[(1, 0)], j[(1, 1)], j[(1, 2)]], r.y)];
        let mut plain = NormalEquations::<3>::new();
        plain.add(&rows, 2.0, &Quadratic);
        assert!((plain.hessian() - 2.0 * j.transpose() * j).norm() < 1e-12);
        assert!((plain.gradient() - 2.0 * j.transpose() * r).norm() < 1e-12);
        assert!((plain.cost() - 2.0 * r.norm_squared()).abs() < 1e-12);
        assert_eq!(plain.residuals(), 2);
        // Beyond Huber's threshold the block weighs threshold / |r|.
        let huber = Huber { threshold: 0.5 };
        let mut robust = NormalEquations::<3>::new();
        robust.add(&rows, 1.0, &huber);
        let w = 0.5 / r.norm();
        assert!((robust.hessian() - w * j.transpose() * j).norm() < 1e-12);
        // A prior adds its weights to the diagonal and its pull to the gradient.
        let mut prior = NormalEquations::<3>::new();
        let (weights, x) = (Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, -0.2, 0.3));
        prior.add_prior(&weights, &x);
        assert!((prior.gradient() - Vector3::new(0.1, -0.4, 0.9)).norm() < 1e-15);
        assert_eq!(prior.hessian().diagonal(), weights);
        assert!((prior.cost() - (0.01 + 0.08 + 0.27)).abs() < 1e-12);
        assert!(NormalEquations::<3>::undefined().cost().is_infinite());
    }
}

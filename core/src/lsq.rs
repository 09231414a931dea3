//! One least-squares engine for every solver of the core: Levenberg-Marquardt over a [`Problem`] of
//! residuals and Jacobians, robust kernels as types ([`kernel`]), a Gaussian prior on the parameters, and the
//! covariance of the solution. The pose of a target ([`crate::pnp`]) and the refinement of its corners
//! ([`crate::refine_target`]) are problems of it; each residual is a small file beside its problem, the
//! solver is shared.
//!
//! Conventions (those of Ceres and sophus-rs's `nlls`): a problem's cost is `sum_i s_i rho(|r_i|^2)` over
//! its residual blocks, `s_i` a block's scale (a weight) and `rho` its kernel, plus `x^T P x` for a diagonal
//! prior. Its normal equations are `H = sum_i s_i rho'_i J_i^T J_i + P` and `g = sum_i s_i rho'_i J_i^T r_i +
//! P x` (half the Gauss-Newton Hessian and half the cost's gradient, with the robust kernels as iteratively
//! reweighted least squares), so that a step solves `(H + lambda D) dx = -g`. Steps live in the tangent
//! space of the problem's state and are applied by its [`Problem::retract`] (a left perturbation of a pose,
//! plain addition for a vector).

pub mod kernel;
pub mod lm;
pub mod normal;

use nalgebra::SVector;

pub use kernel::{Huber, Quadratic, RobustKernel};
pub use lm::{LmConfig, Solution, solve};
pub use normal::NormalEquations;

/// A least-squares problem over `N` parameters: it linearises its residuals at a state and applies a step.
pub trait Problem<const N: usize> {
    /// What is solved for (a pose, a vector of parameters).
    type State: Clone;

    /// The cost and normal equations at `state` ([`NormalEquations::undefined`] where the residuals are
    /// not defined there, such as a point behind the camera).
    fn linearise(&self, state: &Self::State) -> NormalEquations<N>;

    /// `state` moved by `step` (tangent coordinates).
    fn retract(&self, state: &Self::State, step: &SVector<f64, N>) -> Self::State;
}

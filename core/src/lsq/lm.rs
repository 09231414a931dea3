//! Levenberg-Marquardt with one damping policy: Marquardt's scaling of the diagonal, `H + lambda
//! diag(H)`, lambda raised tenfold after a step that does not lower the cost (or a damped system that is not
//! positive definite) and lowered tenfold after one that does.
//!
//! Each trial state is linearised in the same pass that computes its cost, so an accepted step's
//! linearisation is reused for the next; a step whose predicted effect on the residuals, `sqrt(dx^T H dx)`,
//! is below [`LmConfig::step_tolerance`] is applied without another pass and ends the solve.

use nalgebra::SMatrix;

use super::Problem;

/// Settings of the solver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmConfig {
    /// Iterations at most.
    pub max_iterations: usize,
    /// Converged when a step changes the residual vector by less than this (its norm predicted by the
    /// linearisation, in the residuals' units: pixels for reprojection errors).
    pub step_tolerance: f64,
    /// Initial damping relative to the normal equations' diagonal.
    pub initial_damping: f64,
}

impl Default for LmConfig {
    /// For reprojection errors: 1e-3 px is two orders below the noise of the best corners.
    fn default() -> Self {
        Self { max_iterations: 50, step_tolerance: 1e-3, initial_damping: 1e-8 }
    }
}

/// Damping after a rejected step: times this.
const RAISE: f64 = 10.0;
/// Damping after an accepted step: times this, ...
const LOWER: f64 = 0.1;
/// ... down to this.
const MIN_DAMPING: f64 = 1e-12;
/// The diagonal that the damping scales is at least this (a parameter the residuals do not see still gets
/// damped).
const DIAGONAL_FLOOR: f64 = 1e-12;
/// Damped steps tried per iteration before the solve counts as stuck at a minimum.
const TRIES: usize = 10;
/// A step that lowers the cost by less than this fraction has converged (to rounding).
const STALL: f64 = 1e-15;

/// The outcome of a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solution<S, const N: usize> {
    /// The state reached.
    pub state: S,
    /// Its cost.
    pub cost: f64,
    /// Iterations done.
    pub iterations: usize,
    /// Whether the step tolerance was reached (or no step lowers the cost any more).
    pub converged: bool,
    /// `H` of the last linearisation (the state's, or the one before a final step below the tolerance).
    pub information: SMatrix<f64, N, N>,
}

impl<S, const N: usize> Solution<S, N> {
    /// The covariance of the parameters, `variance H^-1` (`variance` of one residual, e.g. the cost over
    /// the degrees of freedom); `None` when `H` is singular.
    pub fn covariance(&self, variance: f64) -> Option<SMatrix<f64, N, N>> {
        self.information.try_inverse().map(|inverse| inverse * variance)
    }
}

/// Minimises `problem`'s cost from `initial`.
pub fn solve<P: Problem<N>, const N: usize>(
    problem: &P,
    initial: &P::State,
    config: &LmConfig,
) -> Solution<P::State, N> {
    let mut state = initial.clone();
    let mut current = problem.linearise(&state);
    let mut damping = config.initial_damping;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < config.max_iterations && current.cost().is_finite() {
        iterations += 1;
        let mut improved = false;
        let (hessian, gradient) = (current.hessian(), current.gradient());
        for _ in 0..TRIES {
            let mut damped = hessian;
            for k in 0..N {
                damped[(k, k)] += damping * hessian[(k, k)].max(DIAGONAL_FLOOR);
            }
            let Some(step) = damped.cholesky().map(|ch| -ch.solve(&gradient)) else {
                damping *= RAISE;
                continue;
            };
            let predicted = (step.transpose() * hessian * step)[(0, 0)].max(0.0).sqrt();
            if predicted < config.step_tolerance {
                state = problem.retract(&state, &step);
                converged = true;
                improved = true;
                break;
            }
            let candidate = problem.retract(&state, &step);
            let linearised = problem.linearise(&candidate);
            if linearised.cost() <= current.cost() {
                let relative_drop =
                    (current.cost() - linearised.cost()) / current.cost().max(f64::MIN_POSITIVE);
                (state, current) = (candidate, linearised);
                damping = (damping * LOWER).max(MIN_DAMPING);
                improved = true;
                converged = relative_drop < STALL;
                break;
            }
            damping *= RAISE;
        }
        if !improved {
            // No step lowers the cost: a minimum to rounding.
            converged = true;
        }
        if converged {
            break;
        }
    }
    Solution { state, cost: current.cost(), iterations, converged, information: current.hessian() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lsq::{NormalEquations, Quadratic};
    use nalgebra::SVector;

    /// Rosenbrock's valley as least squares: r = (10 (y - x^2), 1 - x), minimum at (1, 1).
    struct Rosenbrock;

    impl Problem<2> for Rosenbrock {
        type State = SVector<f64, 2>;

        fn linearise(&self, x: &Self::State) -> NormalEquations<2> {
            let mut equations = NormalEquations::new();
            let rows = [([-20.0 * x[0], 10.0], 10.0 * (x[1] - x[0] * x[0])), ([-1.0, 0.0], 1.0 - x[0])];
            equations.add(&rows, 1.0, &Quadratic);
            equations
        }

        fn retract(&self, x: &Self::State, step: &SVector<f64, 2>) -> Self::State {
            x + step
        }
    }

    #[test]
    #[allow(clippy::unwrap_used, reason = "tests fail loudly")]
    fn finds_the_bottom_of_a_curved_valley_and_its_covariance() {
        let config = LmConfig { step_tolerance: 1e-12, ..LmConfig::default() };
        let solution = solve(&Rosenbrock, &SVector::<f64, 2>::new(-1.2, 1.0), &config);
        assert!(solution.converged, "{solution:?}");
        assert!((solution.state - SVector::<f64, 2>::new(1.0, 1.0)).norm() < 1e-9, "{solution:?}");
        assert!(solution.cost < 1e-18);
        // At the minimum H = J^T J with J = [[-20, 10], [-1, 0]].
        let j = SMatrix::<f64, 2, 2>::new(-20.0, 10.0, -1.0, 0.0);
        let expected = (j.transpose() * j).try_inverse().unwrap() * 0.5;
        assert!((solution.covariance(0.5).unwrap() - expected).norm() < 1e-6 * expected.norm());
    }

    /// A problem undefined away from a small region: the solver must not step out of it.
    struct Bounded;

    impl Problem<1> for Bounded {
        type State = f64;

        fn linearise(&self, x: &f64) -> NormalEquations<1> {
            if x.abs() > 2.0 {
                return NormalEquations::undefined();
            }
            let mut equations = NormalEquations::new();
            equations.add(&[([1.0], x - 1.9)], 1.0, &Quadratic);
            equations
        }

        fn retract(&self, x: &f64, step: &SVector<f64, 1>) -> f64 {
            // A step overshoots by half, so the undamped one from 0 leaves the region.
            x + 1.5 * step[0]
        }
    }

    #[test]
    fn rejects_steps_into_undefined_states() {
        let solution = solve(&Bounded, &0.0, &LmConfig::default());
        assert!(solution.cost.is_finite() && solution.state.abs() <= 2.0, "{solution:?}");
        assert!(solution.cost < 1e-2, "{solution:?}");
    }
}

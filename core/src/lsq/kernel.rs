//! Robust kernels: how a residual block's squared length `s = |r|^2` counts in the cost (`rho(s)`) and in
//! the normal equations (its weight `rho'(s)`), in Ceres' convention (`rho(s) = s` near zero).

/// A kernel of the squared residual length.
pub trait RobustKernel {
    /// The cost of a block whose squared length is `s`.
    fn rho(&self, s: f64) -> f64;

    /// The weight of the block in the normal equations, `d rho / d s` at `s`.
    fn weight(&self, s: f64) -> f64;
}

/// Plain least squares: `rho(s) = s`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Quadratic;

impl RobustKernel for Quadratic {
    #[inline]
    fn rho(&self, s: f64) -> f64 {
        s
    }

    #[inline]
    fn weight(&self, _s: f64) -> f64 {
        1.0
    }
}

/// Huber's kernel with threshold `k` (in the residual's units): quadratic up to `|r| = k`, linear beyond,
/// so a few wrong residuals pull the solution by their count, not by their size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Huber {
    /// Where the cost turns linear, in the residual's units.
    pub threshold: f64,
}

impl RobustKernel for Huber {
    #[inline]
    fn rho(&self, s: f64) -> f64 {
        let k = self.threshold;
        if s <= k * k { s } else { 2.0 * k * s.sqrt() - k * k }
    }

    #[inline]
    fn weight(&self, s: f64) -> f64 {
        let k = self.threshold;
        if s <= k * k { 1.0 } else { k / s.sqrt() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_weight_is_the_derivative_of_its_cost_and_continuous_at_the_threshold() {
        let huber = Huber { threshold: 2.0 };
        for s in [0.1, 1.0, 3.9, 4.0, 4.1, 9.0, 100.0] {
            let h = 1e-6 * s;
            let numeric = (huber.rho(s + h) - huber.rho(s - h)) / (2.0 * h);
            // Central differences of a C^1 function: O(h^2), far below 1e-6 here (at the kink itself the
            // two one-sided slopes agree, both 1).
            assert!((numeric - huber.weight(s)).abs() < 1e-6, "s = {s}: {numeric} vs {}", huber.weight(s));
        }
        assert_eq!(huber.rho(4.0), 4.0);
        assert!((huber.rho(9.0) - (2.0 * 2.0 * 3.0 - 4.0)).abs() < 1e-12);
        assert_eq!((Quadratic.rho(2.5), Quadratic.weight(2.5)), (2.5, 1.0));
    }
}

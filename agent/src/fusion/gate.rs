//! Checks on what the filter is given: a covariance must be finite, symmetric and positive
//! semi-definite, an innovation must pass the chi-square gate of its dimension; each refusal
//! has a reason and a counter.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// Why the filter refused an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Rejection {
    /// A value or covariance entry is NaN or infinite.
    #[error("a value or covariance entry is not finite")]
    NonFinite,
    /// The covariance is not symmetric.
    #[error("the covariance is not symmetric")]
    NotSymmetric,
    /// A variance or an eigenvalue of the covariance is negative.
    #[error("the covariance is not positive semi-definite")]
    NegativeCovariance,
    /// The Mahalanobis distance exceeds the gate.
    #[error("the innovation fails the chi-square gate")]
    Gated,
    /// Older than the history the filter keeps.
    #[error("older than the filter's history")]
    TooOld,
    /// The filter has no initial pose yet.
    #[error("the filter is not initialised")]
    Uninitialised,
    /// Out of time order where order is required (wheel steps).
    #[error("out of time order")]
    OutOfOrder,
}

/// Counters of refused inputs, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Rejections {
    /// Non-finite values.
    pub non_finite: u64,
    /// Non-symmetric covariances.
    pub not_symmetric: u64,
    /// Negative covariances.
    pub negative_covariance: u64,
    /// Failed the chi-square gate.
    pub gated: u64,
    /// Older than the history.
    pub too_old: u64,
    /// Before initialisation.
    pub uninitialised: u64,
    /// Out of order.
    pub out_of_order: u64,
}

impl Rejections {
    /// Counts one refusal.
    pub fn count(&mut self, reason: Rejection) {
        let counter = match reason {
            Rejection::NonFinite => &mut self.non_finite,
            Rejection::NotSymmetric => &mut self.not_symmetric,
            Rejection::NegativeCovariance => &mut self.negative_covariance,
            Rejection::Gated => &mut self.gated,
            Rejection::TooOld => &mut self.too_old,
            Rejection::Uninitialised => &mut self.uninitialised,
            Rejection::OutOfOrder => &mut self.out_of_order,
        };
        *counter += 1;
    }

    /// All refusals.
    pub fn total(&self) -> u64 {
        self.non_finite
            + self.not_symmetric
            + self.negative_covariance
            + self.gated
            + self.too_old
            + self.uninitialised
            + self.out_of_order
    }
}

/// Validates a pose or twist measurement: finite values, and a finite, symmetric, positive semi-definite
/// covariance (relative asymmetry up to 1e-9 is rounding, and is symmetrised away).
pub fn check_measurement(value: &Vector3<f64>, covariance: &Matrix3<f64>) -> Result<Matrix3<f64>, Rejection> {
    if value.iter().chain(covariance.iter()).any(|v| !v.is_finite()) {
        return Err(Rejection::NonFinite);
    }
    let scale = covariance.abs().max().max(f64::MIN_POSITIVE);
    if (covariance - covariance.transpose()).abs().max() > 1e-9 * scale {
        return Err(Rejection::NotSymmetric);
    }
    let symmetric = (covariance + covariance.transpose()) * 0.5;
    if (0..3).any(|i| symmetric[(i, i)] < 0.0) {
        return Err(Rejection::NegativeCovariance);
    }
    let eigen = symmetric.symmetric_eigenvalues();
    if eigen.iter().any(|&l| l < -1e-12 * scale) {
        return Err(Rejection::NegativeCovariance);
    }
    Ok(symmetric)
}

/// The chi-square quantile for `dof` degrees of freedom (1 to 6) at probability `p` (0.95,
/// 0.99 or 0.999; other values round up to the next of these).
pub fn chi_square_quantile(dof: usize, p: f64) -> f64 {
    const P95: [f64; 6] = [3.841, 5.991, 7.815, 9.488, 11.070, 12.592];
    const P99: [f64; 6] = [6.635, 9.210, 11.345, 13.277, 15.086, 16.812];
    const P999: [f64; 6] = [10.828, 13.816, 16.266, 18.467, 20.515, 22.458];
    let table = if p <= 0.95 {
        &P95
    } else if p <= 0.99 {
        &P99
    } else {
        &P999
    };
    table[dof.clamp(1, 6) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_covariances_are_refused_by_reason() {
        let v = Vector3::new(1.0, 2.0, 0.1);
        let good = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-3));
        assert!(check_measurement(&v, &good).is_ok());
        assert_eq!(check_measurement(&Vector3::new(f64::NAN, 0.0, 0.0), &good), Err(Rejection::NonFinite));
        let mut inf = good;
        inf[(1, 1)] = f64::INFINITY;
        assert_eq!(check_measurement(&v, &inf), Err(Rejection::NonFinite));
        let mut skew = good;
        skew[(0, 1)] = 1e-5;
        assert_eq!(check_measurement(&v, &skew), Err(Rejection::NotSymmetric));
        let mut negative = good;
        negative[(2, 2)] = -1e-3;
        assert_eq!(check_measurement(&v, &negative), Err(Rejection::NegativeCovariance));
        // Positive diagonal, but indefinite.
        let indefinite = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert_eq!(check_measurement(&v, &indefinite), Err(Rejection::NegativeCovariance));
    }

    #[test]
    fn quantiles_match_the_tables() {
        assert_eq!(chi_square_quantile(3, 0.99), 11.345);
        assert_eq!(chi_square_quantile(2, 0.999), 13.816);
        assert_eq!(chi_square_quantile(1, 0.95), 3.841);
    }

    #[test]
    fn counters_count_by_reason() {
        let mut r = Rejections::default();
        r.count(Rejection::Gated);
        r.count(Rejection::Gated);
        r.count(Rejection::NonFinite);
        assert_eq!((r.gated, r.non_finite, r.total()), (2, 1, 3));
    }
}

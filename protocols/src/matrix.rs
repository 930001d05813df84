//! The one place where the wire's covariances meet nalgebra's matrices (feature `nalgebra`):
//! `From` a validated covariance to a matrix, `TryFrom` a filter's matrix to a covariance
//! (symmetrised, then validated).

use nalgebra::SMatrix;

use crate::error::DecodeError;
use crate::types::Covariance;

impl<const N: usize> From<&Covariance<N>> for SMatrix<f64, N, N> {
    fn from(covariance: &Covariance<N>) -> Self {
        SMatrix::from_fn(|i, j| covariance.0[i][j])
    }
}

impl<const N: usize> From<Covariance<N>> for SMatrix<f64, N, N> {
    fn from(covariance: Covariance<N>) -> Self {
        (&covariance).into()
    }
}

impl<const N: usize> TryFrom<&SMatrix<f64, N, N>> for Covariance<N> {
    type Error = DecodeError;

    /// `(m + mᵀ) / 2`, validated (finite, positive semi-definite).
    fn try_from(m: &SMatrix<f64, N, N>) -> Result<Self, DecodeError> {
        Covariance::symmetrized(std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])))
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Matrix3;

    use crate::types::Covariance3;

    #[test]
    fn a_covariance_goes_to_a_matrix_and_back() {
        let m = Matrix3::new(4e-4, 1e-5, 0.0, 1e-5, 3e-4, -2e-6, 0.0, -2e-6, 1.5e-3);
        let covariance = Covariance3::try_from(&m).expect("valid");
        assert_eq!(Matrix3::from(&covariance), m);
        let mut asymmetric = m;
        asymmetric[(0, 1)] += 2e-6;
        let symmetrized = Covariance3::try_from(&asymmetric).expect("valid");
        assert_eq!(symmetrized.get(0, 1), symmetrized.get(1, 0));
        assert!(Covariance3::try_from(&Matrix3::from_diagonal_element(-1.0)).is_err());
        assert!(Covariance3::try_from(&Matrix3::from_diagonal_element(f64::NAN)).is_err());
    }
}

//! The value types every message is made of: robot ids, stamps, planar poses and covariances.

use std::fmt;

use serde_json::Value;

use crate::error::DecodeError;
use crate::wire::{wire_struct, wrong_type, FieldPath, Validate, Wire};

/// A robot's number in the swarm, as in its keys (`swarm/lab/robot/3/probe`) and its marker map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RobotId(pub u32);

impl fmt::Display for RobotId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl Wire for RobotId {
    fn write(&self, path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        self.0.write(path)
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        u32::read(value, path).map(RobotId)
    }
}

/// A point in time: nanoseconds since the UNIX epoch, on the swarm's synchronised clock (or the
/// simulator's clock in sim mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Stamp(pub u64);

impl Stamp {
    /// The stamp `nanos` nanoseconds after the epoch.
    pub const fn from_nanos(nanos: u64) -> Self {
        Stamp(nanos)
    }

    /// Nanoseconds since the epoch.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// The stamp `millis` milliseconds after the epoch (saturating).
    pub const fn from_millis(millis: u64) -> Self {
        Stamp(millis.saturating_mul(1_000_000))
    }

    /// The stamp `millis` milliseconds later (saturating).
    pub const fn after_millis(self, millis: u64) -> Self {
        Stamp(self.0.saturating_add(millis.saturating_mul(1_000_000)))
    }

    /// Whole milliseconds from `earlier` to `self`; zero when `earlier` is later.
    pub const fn millis_since(self, earlier: Stamp) -> u64 {
        self.0.saturating_sub(earlier.0) / 1_000_000
    }

    /// Seconds since the epoch, as a float (loses sub-microsecond precision for today's dates).
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// Signed seconds from `earlier` to `self`.
    pub fn seconds_since(self, earlier: Stamp) -> f64 {
        if self.0 >= earlier.0 {
            (self.0 - earlier.0) as f64 * 1e-9
        } else {
            -((earlier.0 - self.0) as f64 * 1e-9)
        }
    }

    /// The wall clock now. For runtimes only: sans-IO cores take time as an argument.
    pub fn now_wall_clock() -> Self {
        let since_epoch = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        Stamp(u64::try_from(since_epoch.as_nanos()).unwrap_or(u64::MAX))
    }
}

impl Wire for Stamp {
    fn write(&self, path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        self.0.write(path)
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        u64::read(value, path).map(Stamp)
    }
}

/// `angle` wrapped to (−π, π].
#[inline]
pub fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::TAU;
    // `rem_euclid` computes `angle % TAU` (a software fmod) and adds TAU to a negative remainder.
    // Within (−TAU, 2·TAU) the remainder is known without it, to the bit: `angle` itself below
    // TAU, and `angle − TAU` above, a subtraction that is exact there (Sterbenz). Angles almost
    // always lie there: the same answers, several times faster.
    let wrapped = if (0.0..TAU).contains(&angle) {
        angle
    } else if (TAU..2.0 * TAU).contains(&angle) {
        angle - TAU
    } else if angle < 0.0 && angle > -TAU {
        angle + TAU
    } else {
        angle.rem_euclid(TAU)
    };
    if wrapped > std::f64::consts::PI {
        wrapped - std::f64::consts::TAU
    } else {
        wrapped
    }
}

wire_struct! {
    /// A planar pose: position in metres, heading in radians, counter-clockwise from x (REP-103).
    #[derive(Copy, Default)]
    pub struct Pose2 {
        /// x in metres.
        pub x: f64,
        /// y in metres.
        pub y: f64,
        /// Heading in radians.
        pub theta: f64,
    }
}

impl Validate for Pose2 {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

impl Pose2 {
    /// The pose (x, y, theta).
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose2 { x, y, theta }
    }
}

wire_struct! {
    /// A planar point in metres.
    #[derive(Copy, Default)]
    pub struct Point2 {
        /// x in metres.
        pub x: f64,
        /// y in metres.
        pub y: f64,
    }
}

impl Validate for Point2 {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

impl Point2 {
    /// The point (x, y).
    pub const fn new(x: f64, y: f64) -> Self {
        Point2 { x, y }
    }
}

/// A symmetric, positive semi-definite N×N covariance, stored row-major and sent as nested
/// arrays. Symmetry is exact: producers symmetrise (`(P + Pᵀ) / 2` is exactly symmetric in
/// floating point).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance<const N: usize>(pub(crate) [[f64; N]; N]);

/// Covariance of (x, y, theta): m², m·rad, rad².
pub type Covariance3 = Covariance<3>;
/// Covariance of (x, y): m².
pub type Covariance2 = Covariance<2>;

/// Principal minors may dip this far below zero, relative to the product of their diagonal,
/// before the matrix counts as indefinite: round-off in a valid filter stays well inside it.
const PSD_RELATIVE_TOLERANCE: f64 = 1e-9;

impl<const N: usize> Covariance<N> {
    /// The zero covariance: a value known exactly.
    pub const ZERO: Self = Covariance([[0.0; N]; N]);

    /// A validated covariance, or the rule `rows` breaks.
    pub fn new(rows: [[f64; N]; N]) -> Result<Self, DecodeError> {
        let out = Covariance(rows);
        out.check(&FieldPath::ROOT.field("covariance"))?;
        Ok(out)
    }

    /// A diagonal covariance from variances (each must be finite and non-negative).
    pub fn from_diagonal(variances: [f64; N]) -> Result<Self, DecodeError> {
        let mut rows = [[0.0; N]; N];
        for (i, variance) in variances.iter().enumerate() {
            rows[i][i] = *variance;
        }
        Self::new(rows)
    }

    /// `(m + mᵀ) / 2`, validated: the way to send a filter's covariance that round-off made
    /// slightly asymmetric.
    pub fn symmetrized(m: [[f64; N]; N]) -> Result<Self, DecodeError> {
        let mut rows = m;
        for i in 0..N {
            for j in (i + 1)..N {
                let mean = 0.5 * (m[i][j] + m[j][i]);
                rows[i][j] = mean;
                rows[j][i] = mean;
            }
        }
        Self::new(rows)
    }

    /// The entry at row `i`, column `j`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.0[i][j]
    }

    /// The rows.
    pub fn rows(&self) -> &[[f64; N]; N] {
        &self.0
    }

    /// The variances on the diagonal.
    pub fn diagonal(&self) -> [f64; N] {
        let mut out = [0.0; N];
        for (i, value) in out.iter_mut().enumerate() {
            *value = self.0[i][i];
        }
        out
    }

    fn check(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        for (i, row) in self.0.iter().enumerate() {
            let row_path = path.index(i);
            for (j, value) in row.iter().enumerate() {
                crate::wire::check_finite(*value, &row_path.index(j))?;
            }
        }
        for i in 0..N {
            let variance = self.0[i][i];
            if variance < 0.0 {
                return Err(DecodeError::NegativeVariance { field: path.index(i).index(i).render(), value: variance });
            }
        }
        for i in 0..N {
            for j in (i + 1)..N {
                if self.0[i][j] != self.0[j][i] {
                    return Err(DecodeError::NotSymmetric {
                        field: path.render(),
                        row: i,
                        col: j,
                        upper: self.0[i][j],
                        lower: self.0[j][i],
                    });
                }
            }
        }
        // Sylvester's criterion for semi-definiteness: every principal minor (not only the
        // leading ones) must be non-negative.
        for subset in 1u32..(1u32 << N) {
            if subset.count_ones() < 2 {
                continue;
            }
            let (minor, scale) = self.principal_minor(subset);
            if minor < -PSD_RELATIVE_TOLERANCE * scale.max(f64::MIN_POSITIVE) {
                return Err(DecodeError::NotPositiveSemiDefinite { field: path.render(), minor });
            }
        }
        Ok(())
    }

    /// The determinant of the principal submatrix on the rows and columns in `subset` (a bit
    /// mask), and the product of its diagonal. Gaussian elimination with partial pivoting on a
    /// copy on the stack: this runs for every covariance decoded.
    fn principal_minor(&self, subset: u32) -> (f64, f64) {
        let mut indices = [0usize; N];
        let mut k = 0;
        for (i, slot) in (0..N).filter(|i| subset & (1 << i) != 0).zip(indices.iter_mut()) {
            *slot = i;
            k += 1;
        }
        let mut a = [[0.0; N]; N];
        let mut scale = 1.0;
        for r in 0..k {
            for c in 0..k {
                a[r][c] = self.0[indices[r]][indices[c]];
            }
            scale *= a[r][r];
        }
        let mut det = 1.0;
        for col in 0..k {
            let pivot = (col..k).max_by(|&r, &s| a[r][col].abs().total_cmp(&a[s][col].abs())).unwrap_or(col);
            if a[pivot][col] == 0.0 {
                return (0.0, scale);
            }
            if pivot != col {
                a.swap(pivot, col);
                det = -det;
            }
            det *= a[col][col];
            let pivot_row = a[col];
            for row in a.iter_mut().take(k).skip(col + 1) {
                let factor = row[col] / pivot_row[col];
                for (cell, above) in row.iter_mut().zip(&pivot_row).take(k).skip(col) {
                    *cell -= factor * above;
                }
            }
        }
        (det, scale)
    }
}

impl<const N: usize> Wire for Covariance<N> {
    fn write(&self, path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        self.check(path)?;
        let mut rows = Vec::with_capacity(N);
        for (i, row) in self.0.iter().enumerate() {
            let row_path = path.index(i);
            let mut values = Vec::with_capacity(N);
            for (j, value) in row.iter().enumerate() {
                values.push(value.write(&row_path.index(j))?);
            }
            rows.push(Value::Array(values));
        }
        Ok(Value::Array(rows))
    }

    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        let rows = value.as_array().ok_or_else(|| wrong_type(path, "a square array of arrays of numbers"))?;
        if rows.len() != N {
            return Err(DecodeError::OutOfRange {
                field: path.render(),
                value: format!("{} rows", rows.len()),
                expected: if N == 3 { "exactly 3 rows" } else { "exactly 2 rows" },
            });
        }
        let mut out = [[0.0; N]; N];
        for (i, row) in rows.iter().enumerate() {
            let row_path = path.index(i);
            let values = row.as_array().ok_or_else(|| wrong_type(&row_path, "an array of numbers"))?;
            if values.len() != N {
                return Err(DecodeError::OutOfRange {
                    field: row_path.render(),
                    value: format!("{} columns", values.len()),
                    expected: if N == 3 { "exactly 3 columns" } else { "exactly 2 columns" },
                });
            }
            for (j, value) in values.iter().enumerate() {
                out[i][j] = f64::read(value, &row_path.index(j))?;
            }
        }
        let out = Covariance(out);
        out.check(path)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference: `rem_euclid` throughout.
    fn wrap_by_rem_euclid(angle: f64) -> f64 {
        let wrapped = angle.rem_euclid(std::f64::consts::TAU);
        if wrapped > std::f64::consts::PI {
            wrapped - std::f64::consts::TAU
        } else {
            wrapped
        }
    }

    #[test]
    fn wrap_angle_gives_rem_euclids_answer_to_the_bit() {
        use std::f64::consts::{PI, TAU};
        let mut angles = vec![0.0, -0.0, PI, -PI, TAU, -TAU, 2.0 * TAU, -2.0 * TAU, 3.0 * TAU, 1e-300, -1e-300];
        for edge in [0.0, PI, -PI, TAU, -TAU, 2.0 * TAU, -2.0 * TAU] {
            let (below, above) = (f64::from_bits(edge.to_bits().wrapping_sub(1)), f64::from_bits(edge.to_bits() + 1));
            angles.extend([below, above]);
        }
        // A deterministic spread over ±40 rad.
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            angles.push((x >> 11) as f64 / (1u64 << 53) as f64 * 80.0 - 40.0);
        }
        for a in angles {
            assert_eq!(wrap_angle(a).to_bits(), wrap_by_rem_euclid(a).to_bits(), "{a:e}");
        }
        assert!(wrap_angle(f64::NAN).is_nan() && wrap_angle(f64::INFINITY).is_nan());
    }

    #[test]
    fn diagonal_covariance_is_accepted() {
        let c = Covariance3::from_diagonal([0.01, 0.02, 0.001]).expect("valid");
        assert_eq!(c.diagonal(), [0.01, 0.02, 0.001]);
    }

    #[test]
    fn indefinite_matrix_with_positive_diagonal_is_refused() {
        // Correlation above one between x and y: positive diagonal, negative 2x2 minor.
        let err = Covariance3::new([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).unwrap_err();
        assert_eq!(err.kind(), crate::DecodeErrorKind::NotPositiveSemiDefinite);
    }

    #[test]
    fn non_leading_minor_is_checked_too() {
        // Leading minors are fine (1, 1·0−0, 0) but the (x, theta) minor is negative.
        let err = Covariance3::new([[1.0, 0.0, 2.0], [0.0, 0.0, 0.0], [2.0, 0.0, 1.0]]).unwrap_err();
        assert_eq!(err.kind(), crate::DecodeErrorKind::NotPositiveSemiDefinite);
    }

    #[test]
    fn symmetrized_fixes_round_off() {
        let c = Covariance3::symmetrized([[1.0, 0.1 + 1e-17, 0.0], [0.1, 1.0, 0.0], [0.0, 0.0, 1.0]]).expect("valid");
        assert_eq!(c.get(0, 1), c.get(1, 0));
    }

    #[test]
    fn stamp_difference_is_signed() {
        assert_eq!(Stamp(2_000_000_000).seconds_since(Stamp(1_000_000_000)), 1.0);
        assert_eq!(Stamp(1_000_000_000).seconds_since(Stamp(2_000_000_000)), -1.0);
    }
}

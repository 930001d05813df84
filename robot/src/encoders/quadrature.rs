//! A quadrature encoder read through a hardware counter of a few bits that wraps around: the
//! accumulated count and angle, as long as the wheel turns less than half the counter's range
//! between two reads.

/// What a counter read can get wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QuadratureError {
    /// The counter width must be 2 to 64 bits.
    #[error("counter width of {bits} bits is outside 2..=64")]
    BadWidth {
        /// The width given.
        bits: u32,
    },
    /// The raw value does not fit the counter.
    #[error("raw count {raw} does not fit a {bits}-bit counter")]
    OutOfRange {
        /// The value read.
        raw: u64,
        /// The counter width.
        bits: u32,
    },
    /// The step since the last read is so large the direction is ambiguous: read faster.
    #[error("count moved {delta} since the last read, at least half the {bits}-bit range: direction is ambiguous")]
    Ambiguous {
        /// The step seen.
        delta: i128,
        /// The counter width.
        bits: u32,
    },
}

/// Unwraps a `bits`-wide hardware counter into a 64-bit signed total.
#[derive(Debug, Clone)]
pub struct QuadratureCounter {
    bits: u32,
    counts_per_rev: f64,
    last_raw: Option<u64>,
    total: i64,
}

impl QuadratureCounter {
    /// A counter `bits` wide with `counts_per_rev` counts per wheel revolution (after the ×4 of
    /// quadrature decoding and any gearbox).
    pub fn new(bits: u32, counts_per_rev: f64) -> Result<Self, QuadratureError> {
        if !(2..=64).contains(&bits) {
            return Err(QuadratureError::BadWidth { bits });
        }
        Ok(Self { bits, counts_per_rev, last_raw: None, total: 0 })
    }

    fn modulus(&self) -> i128 {
        1i128 << self.bits
    }

    /// Takes one raw reading and returns the accumulated count since the first reading.
    pub fn update(&mut self, raw: u64) -> Result<i64, QuadratureError> {
        if i128::from(raw) >= self.modulus() {
            return Err(QuadratureError::OutOfRange { raw, bits: self.bits });
        }
        if let Some(last) = self.last_raw {
            let modulus = self.modulus();
            let mut delta = (i128::from(raw) - i128::from(last)).rem_euclid(modulus);
            if delta >= modulus / 2 {
                delta -= modulus;
            }
            if delta.abs() * 2 >= modulus - 2 {
                return Err(QuadratureError::Ambiguous { delta, bits: self.bits });
            }
            // |delta| < 2^63 here, so the conversion cannot fail.
            self.total = self.total.wrapping_add(i64::try_from(delta).unwrap_or(0));
        }
        self.last_raw = Some(raw);
        Ok(self.total)
    }

    /// The accumulated wheel angle in radians.
    pub fn angle_rad(&self) -> f64 {
        self.total as f64 / self.counts_per_rev * std::f64::consts::TAU
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_bit_counter_unwraps_forwards_and_backwards() {
        let mut counter = QuadratureCounter::new(16, 4096.0).expect("valid");
        let mut truth: i64 = 65_000;
        counter.update(truth as u64 % 65_536).expect("first");
        let start = truth;
        for step in [3000i64, 3000, 3000, -9000, -9000, 20_000, -32_000, 31_000] {
            truth += step;
            let total = counter.update(truth.rem_euclid(65_536) as u64).expect("fits");
            assert_eq!(total, truth - start);
        }
    }

    #[test]
    fn a_step_of_half_the_range_is_ambiguous() {
        let mut counter = QuadratureCounter::new(8, 100.0).expect("valid");
        counter.update(0).expect("first");
        assert!(matches!(counter.update(128), Err(QuadratureError::Ambiguous { .. })));
    }

    #[test]
    fn a_value_too_wide_for_the_counter_is_refused() {
        let mut counter = QuadratureCounter::new(12, 100.0).expect("valid");
        assert!(matches!(counter.update(4096), Err(QuadratureError::OutOfRange { .. })));
        assert!(QuadratureCounter::new(1, 1.0).is_err());
    }

    #[test]
    fn angle_follows_counts_per_revolution() {
        let mut counter = QuadratureCounter::new(32, 2000.0).expect("valid");
        counter.update(0).expect("first");
        counter.update(500).expect("second");
        assert!((counter.angle_rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}

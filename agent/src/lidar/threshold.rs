//! The adaptive correspondence threshold of KISS-ICP (Vizzo et al. 2023): the spread of the
//! motion prediction's error, learnt from the scans registered so far, bounds how far apart a
//! correspondence may be.

use swarm_protocols::Pose2;

use swarm_robot::se2;

/// Running estimate of the prediction's error.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveThreshold {
    initial_m: f64,
    min_motion_m: f64,
    max_range_m: f64,
    sum_squares: f64,
    samples: u64,
}

impl AdaptiveThreshold {
    /// `initial_m` until a prediction error has been seen; errors of motions shorter than
    /// `min_motion_m` are not learnt from (at rest they say nothing); `max_range_m` turns a
    /// heading error into the displacement it causes at the far end of a scan.
    pub fn new(initial_m: f64, min_motion_m: f64, max_range_m: f64) -> Self {
        Self { initial_m, min_motion_m, max_range_m, sum_squares: 0.0, samples: 0 }
    }

    /// Learns from one scan: `predicted` and `registered` are the same scan's pose before and
    /// after registration, `moved_m` how far the robot went since the previous scan, `range_m`
    /// the farthest return the scan holds (a heading error displaces points by as much as it
    /// turns at that range; capped at the configured maximum range).
    pub fn update(&mut self, predicted: &Pose2, registered: &Pose2, moved_m: f64, range_m: f64) {
        let error = self.apart_m(predicted, registered, range_m);
        if moved_m > self.min_motion_m && error.is_finite() {
            self.sum_squares += error * error;
            self.samples += 1;
        }
    }

    /// How far apart two poses are as this threshold measures a prediction's error: the
    /// translation plus the chord the turn sweeps at `range_m` (capped at the largest range).
    pub fn apart_m(&self, a: &Pose2, b: &Pose2, range_m: f64) -> f64 {
        let deviation = se2::compose(&se2::inverse(a), b);
        let range = range_m.min(self.max_range_m);
        2.0 * range * (deviation.theta.abs() / 2.0).sin() + deviation.x.hypot(deviation.y)
    }

    /// The prediction error's standard deviation, metres.
    pub fn sigma_m(&self) -> f64 {
        if self.samples == 0 {
            self.initial_m
        } else {
            (self.sum_squares / self.samples as f64).sqrt()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_at_the_initial_value_and_learns_only_from_motion() {
        let mut t = AdaptiveThreshold::new(0.5, 0.01, 10.0);
        assert_eq!(t.sigma_m(), 0.5);
        t.update(&Pose2::default(), &Pose2::new(0.003, 0.004, 0.0), 0.001, 10.0);
        assert_eq!(t.sigma_m(), 0.5, "a scan at rest teaches nothing");
        t.update(&Pose2::default(), &Pose2::new(0.003, 0.004, 0.0), 0.1, 10.0);
        assert!((t.sigma_m() - 0.005).abs() < 1e-12);
        // A heading error counts at the far end of the range: 2·10·sin(0.0005) ≈ 0.01.
        t.update(&Pose2::default(), &Pose2::new(0.0, 0.0, 0.001), 0.1, 30.0);
        let expected = ((0.005f64.powi(2) + (20.0 * 0.0005f64.sin()).powi(2)) / 2.0).sqrt();
        assert!((t.sigma_m() - expected).abs() < 1e-9);
    }
}

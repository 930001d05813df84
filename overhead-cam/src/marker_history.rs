//! What a robot's recent fixes tell its next one: its corner noise pooled over its recent fits
//! (one fit's two residual degrees of freedom say little; sixty fits say it within a tenth),
//! how that noise leans across the corners' bisectors (which is what turns a square), learnt
//! while it stands still, and its marker's velocity from its last fix (what a rolling
//! shutter's shear is undone with).

use nalgebra::{Matrix3, Vector2, Vector3};
use swarm_protocols::{Pose2, Stamp};

use crate::planar::{wrap_angle, CornerNoise};

/// How many recent fits the corner noise is pooled over (about two seconds at 30 frames/s).
pub const POOL_FITS: f64 = 60.0;

/// The weight, in fits, of the configured corner noise before a robot's own fits are pooled.
pub const PRIOR_FITS: f64 = 1.0;

/// A fit whose corners' own variance exceeds the pool's by this factor is claimed at its own
/// (an occluded or misplaced corner): the 99.9th percentile of χ²(2)/2 is 6.9.
pub const OUTLIER_RATIO: f64 = 7.0;

/// How fast a robot of this kind changes its velocity: the error of a velocity differenced
/// over `gap` is this times half the gap (m/s², rad/s²). A small omni-wheel robot reaches
/// 0.3 m/s in about a third of a second.
pub const ACCELERATION_M_S2: f64 = 1.0;
/// The turning counterpart of [`ACCELERATION_M_S2`].
pub const ANGULAR_ACCELERATION_RAD_S2: f64 = 3.0;

/// A marker's velocity in `map` and how well it is known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerVelocity {
    /// The marker centre's velocity, m/s.
    pub velocity_m_s: Vector2<f64>,
    /// Its turn rate, rad/s.
    pub omega_rad_s: f64,
    /// Covariance of (vx, vy, ω).
    pub covariance: Matrix3<f64>,
}

/// The covariance of a velocity differenced from two fixes `gap_s` apart, each with the
/// corner-noise covariance `fix_covariance` (the set-up's errors are common to both and cancel),
/// while the robot accelerates as [`ACCELERATION_M_S2`] allows.
pub fn differenced_velocity_covariance(gap_s: f64, fix_covariance: &Matrix3<f64>) -> Matrix3<f64> {
    let noise = fix_covariance * (2.0 / (gap_s * gap_s));
    let drift = Vector3::new(
        ACCELERATION_M_S2 * gap_s / 2.0,
        ACCELERATION_M_S2 * gap_s / 2.0,
        ANGULAR_ACCELERATION_RAD_S2 * gap_s / 2.0,
    );
    noise + Matrix3::from_diagonal(&drift.component_mul(&drift))
}

/// Still fits pooled before their lean is trusted.
pub const MIN_STILL_FITS: f64 = 8.0;

/// A marker moving slower than this (m/s, rad/s) is still for learning its noise's lean: at
/// 0.03 m/s a 25 ms exposure blurs it by 0.75 mm, a third of a floor pixel.
pub const STILL_SPEED_M_S: f64 = 0.03;
/// The turning counterpart of [`STILL_SPEED_M_S`].
pub const STILL_TURN_RAD_S: f64 = 0.1;

/// How a marker's corner noise leans, pooled over its still fits: split along and across each
/// corner's bisector (a detector that refines each corner on its own can place it well along
/// the bisector and poorly across it, and only the across part turns the square).
#[derive(Debug, Clone, Default)]
pub struct DetectorLean {
    /// Pooled similarity residuals along and across the bisectors, pixels² over the corners.
    split: [f64; 2],
    /// Pooled affine-residual variance (what a robot's fits are compared with), pixels².
    level: f64,
    weight: f64,
}

impl DetectorLean {
    /// Takes a still fit: its bisector split and its affine-residual variance.
    pub fn observe(&mut self, split_px2: [f64; 2], shape_var_px2: f64) {
        if !(split_px2.iter().all(|v| v.is_finite() && *v >= 0.0) && shape_var_px2.is_finite()) {
            return;
        }
        self.weight = (self.weight + 1.0).min(POOL_FITS * 4.0);
        for (pooled, v) in self.split.iter_mut().zip(split_px2) {
            *pooled += (v - *pooled) / self.weight;
        }
        self.level += (shape_var_px2.max(0.0) - self.level) / self.weight;
    }

    /// The noise across the bisectors over its affine-residual level (1 for independent, even
    /// corner noise), once enough still fits have been pooled.
    pub fn across_ratio(&self) -> Option<f64> {
        if self.weight < MIN_STILL_FITS || self.level <= 0.0 {
            return None;
        }
        let [along, across] = self.split;
        let across_var = ((3.0 * across - along) / 4.0).max(0.0);
        Some(across_var / self.level)
    }

    /// The still fits' affine-residual level, pixels².
    pub fn level_px2(&self) -> f64 {
        self.level
    }
}

/// One robot's recent fixes.
#[derive(Debug, Clone)]
pub struct MarkerHistory {
    /// Pooled corner variance per image coordinate, pixels².
    var_px2: f64,
    /// How many fits it stands for.
    weight: f64,
    /// The last accepted fix: its stamp, the marker's pose and its corner-noise covariance.
    last: Option<(Stamp, Pose2, Matrix3<f64>)>,
    /// How its noise leans, from its still fits.
    lean: DetectorLean,
}

impl MarkerHistory {
    /// A history that knows only the configured corner noise.
    pub fn new(prior_sigma_px: f64) -> Self {
        MarkerHistory {
            var_px2: prior_sigma_px * prior_sigma_px,
            weight: PRIOR_FITS,
            last: None,
            lean: DetectorLean::default(),
        }
    }

    /// The corner noise to claim for a fit whose corners show `shape_var_px2` of their own,
    /// never below `floor_px`: the pool's, or the fit's own when its variance is beyond the
    /// outlier ratio. Once the lean is known, the part of the level its still fits showed
    /// leans as theirs did (never less across than even) and what the marker shows beyond it
    /// (its motion's blur) is taken as even.
    pub fn claim(&self, shape_var_px2: f64, floor_px: f64) -> CornerNoise {
        let floor = floor_px * floor_px;
        let level = if self.is_outlier(shape_var_px2) { shape_var_px2 } else { self.var_px2 };
        // A lean below even is not trusted: corners placed by fitting lines to the edges
        // (AprilTag's) are correlated in ways the independent-corner split reads as one.
        let across = match self.lean.across_ratio().map(|ratio| (ratio.max(1.0), self.lean.level_px2())) {
            Some((ratio, still)) if level <= still => level * ratio,
            Some((ratio, still)) => still * ratio + (level - still),
            None => level,
        };
        CornerNoise { position_var_px2: level.max(floor), across_var_px2: across.max(floor) }
    }

    /// Takes an accepted fit into the pool (its variance clipped at the outlier ratio, so one
    /// broken fit moves the pool little while a lasting change is followed) and, when the
    /// marker is `still` and the fit no outlier, into the lean (`split_px2`: its similarity
    /// residual along and across the bisectors).
    pub fn learn(&mut self, shape_var_px2: f64, split_px2: [f64; 2], still: bool) {
        if !(shape_var_px2.is_finite() && shape_var_px2 >= 0.0) {
            return;
        }
        if still && !self.is_outlier(shape_var_px2) {
            self.lean.observe(split_px2, shape_var_px2);
        }
        let pooled = self.var_px2;
        self.weight = (self.weight + 1.0).min(POOL_FITS);
        self.var_px2 += (shape_var_px2.min(OUTLIER_RATIO * pooled) - self.var_px2) / self.weight;
    }

    /// Whether a fit's corners disagree beyond what the pool allows.
    fn is_outlier(&self, shape_var_px2: f64) -> bool {
        shape_var_px2.is_finite() && shape_var_px2 > OUTLIER_RATIO * self.var_px2
    }

    /// The marker's velocity from its last fix to a fix `pose` at `stamp`, when the last is
    /// at most `max_gap_s` old and the motion no faster than `max_speed_m_s` nor turning
    /// faster than `max_turn_rad_s`. (`pose` is the uncorrected fit: the shear turns it by a
    /// few milliradians, which over a frame's gap moves the correction by micrometres.)
    pub fn velocity(
        &self,
        stamp: Stamp,
        pose: &Pose2,
        max_gap_s: f64,
        max_speed_m_s: f64,
        max_turn_rad_s: f64,
    ) -> Option<MarkerVelocity> {
        let (last_stamp, last_pose, last_covariance) = self.last?;
        let gap = stamp.seconds_since(last_stamp);
        if !(gap > 1e-4 && gap <= max_gap_s) {
            return None;
        }
        let velocity = Vector2::new(pose.x - last_pose.x, pose.y - last_pose.y) / gap;
        if velocity.norm().partial_cmp(&max_speed_m_s).is_none_or(|o| o.is_gt()) {
            return None;
        }
        let omega = wrap_angle(pose.theta - last_pose.theta) / gap;
        if omega.abs().partial_cmp(&max_turn_rad_s).is_none_or(|o| o.is_gt()) {
            return None;
        }
        Some(MarkerVelocity {
            velocity_m_s: velocity,
            omega_rad_s: omega,
            covariance: differenced_velocity_covariance(gap, &last_covariance),
        })
    }

    /// How its noise leans, from its still fits so far.
    pub fn lean(&self) -> &DetectorLean {
        &self.lean
    }

    /// Remembers an accepted fix (the marker's pose and its corner-noise covariance).
    pub fn accept(&mut self, stamp: Stamp, pose: Pose2, covariance: Matrix3<f64>) {
        self.last = Some((stamp, pose, covariance));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::effects::SplitMix;

    /// Claims for a fit, then takes it in, as the pipeline does with an accepted fit.
    fn step(history: &mut MarkerHistory, shape: f64, split: [f64; 2], still: bool, floor: f64) -> CornerNoise {
        let claim = history.claim(shape, floor);
        history.learn(shape, split, still);
        claim
    }

    #[test]
    fn the_pool_finds_the_corners_noise_from_two_degrees_of_freedom_a_fit() {
        // Each fit's shape variance is σ²·χ²(2)/2; the pool starts from a prior of 0.15 px.
        let mut rng = SplitMix::new(3);
        let mut history = MarkerHistory::new(0.15);
        let sigma = 0.05;
        let mut claims = Vec::new();
        for _ in 0..400 {
            let shape: f64 = (0..2).map(|_| (rng.normal() * sigma).powi(2)).sum::<f64>() / 2.0;
            claims.push(step(&mut history, shape, [0.0; 2], false, 0.01).position_var_px2.sqrt());
        }
        assert!(claims[0] > 0.12, "the first fits lean on the prior: {}", claims[0]);
        let late = &claims[200..];
        let mean = late.iter().sum::<f64>() / late.len() as f64;
        assert!((mean / sigma - 1.0).abs() < 0.1, "pooled {mean} against {sigma}");
        let worst = late.iter().fold(0.0f64, |a, b| a.max((b / sigma - 1.0).abs()));
        assert!(worst < 0.2, "one fit's claim strays {worst} of σ");
    }

    #[test]
    fn a_broken_fit_is_claimed_at_its_own_residual_and_barely_moves_the_pool() {
        let mut history = MarkerHistory::new(0.05);
        for _ in 0..60 {
            step(&mut history, 0.0025, [0.0; 2], false, 0.01);
        }
        assert!(
            (step(&mut history, 4.0, [0.0; 2], false, 0.01).position_var_px2 - 4.0).abs() < 1e-9,
            "a fit beyond the ratio claims its own"
        );
        assert!((step(&mut history, 0.0025, [0.0; 2], false, 0.01).position_var_px2.sqrt() - 0.05).abs() < 0.05 * 0.1);
        // The floor holds when the corners agree exactly.
        let mut exact = MarkerHistory::new(0.05);
        for _ in 0..100 {
            step(&mut exact, 0.0, [0.0; 2], false, 0.02);
        }
        let floored = step(&mut exact, 0.0, [0.0; 2], false, 0.02);
        assert!(
            (floored.position_var_px2.sqrt() - 0.02).abs() < 1e-12
                && floored.across_var_px2 == floored.position_var_px2
        );
        assert!(step(&mut exact, f64::NAN, [0.0; 2], false, 0.02).position_var_px2 >= 0.0004);
    }

    #[test]
    fn the_velocity_comes_from_the_last_fix_when_it_is_recent_and_plausible() {
        let mut history = MarkerHistory::new(0.05);
        let at = |ms: u64| Stamp::from_millis(ms);
        assert!(history.velocity(at(0), &Pose2::default(), 0.2, 1.0, 6.0).is_none(), "no fix yet");
        let covariance = Matrix3::from_diagonal(&Vector3::new(1e-8, 1e-8, 1e-6));
        history.accept(at(1000), Pose2::new(0.0, 0.0, 0.0), covariance);
        let v = history.velocity(at(1050), &Pose2::new(0.015, -0.005, 0.05), 0.2, 1.0, 6.0).expect("recent");
        assert!((v.velocity_m_s - Vector2::new(0.3, -0.1)).norm() < 1e-9 && (v.omega_rad_s - 1.0).abs() < 1e-9);
        // σ of the speed: the fixes' noise over the gap and the acceleration over half of it.
        let expected = (2.0 * 1e-8 / 0.0025 + (ACCELERATION_M_S2 * 0.025f64).powi(2)).sqrt();
        assert!((v.covariance[(0, 0)].sqrt() - expected).abs() < 1e-9);
        assert!(history.velocity(at(1300), &Pose2::default(), 0.2, 1.0, 6.0).is_none(), "too old");
        assert!(history.velocity(at(1050), &Pose2::new(0.1, 0.0, 0.0), 0.2, 1.0, 6.0).is_none(), "2 m/s: a jump");
        assert!(history.velocity(at(1050), &Pose2::new(0.0, 0.0, 0.5), 0.2, 1.0, 6.0).is_none(), "10 rad/s: a jump");
        assert!(history.velocity(at(900), &Pose2::default(), 0.2, 1.0, 6.0).is_none(), "from the past");
    }

    #[test]
    fn a_still_markers_lean_moves_the_heading_claim_and_its_blur_adds_evenly() {
        // Corners with σ 0.02 px along the bisector and 0.13 px across: the similarity residual
        // splits 1.5·0.0004 + 0.5·0.0169 along, 0.5·0.0004 + 1.5·0.0169 across, and the affine
        // residual shows the mean, 0.00865.
        let split = [1.5 * 0.0004 + 0.5 * 0.0169, 0.5 * 0.0004 + 1.5 * 0.0169];
        let mut history = MarkerHistory::new(0.093);
        let moving = step(&mut history, 0.00865, split, false, 0.01);
        assert!((moving.across_var_px2 - moving.position_var_px2).abs() < 1e-12, "no lean learnt while moving");
        for _ in 0..8 {
            step(&mut history, 0.00865, split, true, 0.01);
        }
        let claim = step(&mut history, 0.00865, split, true, 0.01);
        assert!((claim.across_var_px2 - 0.0169).abs() < 2e-5 && (claim.position_var_px2 - 0.00865).abs() < 2e-5);
        // Blurred, the marker's extra 0.02 px² is even: across grows by it, not by the ratio.
        for _ in 0..600 {
            step(&mut history, 0.00865 + 0.02, [0.0; 2], false, 0.01);
        }
        let claim = step(&mut history, 0.00865 + 0.02, [0.0; 2], false, 0.01);
        assert!((claim.across_var_px2 - (0.0169 + 0.02)).abs() < 2e-4, "{claim:?}");
        // A split that reads less across than along claims even, not less.
        let mut even = MarkerHistory::new(0.093);
        for _ in 0..20 {
            step(&mut even, 0.00865, [split[1], split[0]], true, 0.01);
        }
        let claim = step(&mut even, 0.00865, [split[1], split[0]], true, 0.01);
        assert!((claim.across_var_px2 - claim.position_var_px2).abs() < 1e-12, "{claim:?}");
        // A still fit with a broken corner claims its own residual and leaves the lean be.
        let before = history.lean().across_ratio();
        let broken = step(&mut history, 0.5, [3.0, 0.1], true, 0.01);
        assert!((broken.position_var_px2 - 0.5).abs() < 1e-12);
        assert_eq!(history.lean().across_ratio(), before);
        // Nor do non-finite fits enter it.
        let mut lean = DetectorLean::default();
        for _ in 0..10 {
            lean.observe(split, 0.00865);
        }
        let ratio = lean.across_ratio().expect("ten still fits");
        lean.observe([f64::NAN, 0.0], 0.1);
        assert!((lean.across_ratio().expect("still") - ratio).abs() < 1e-12);
    }
}

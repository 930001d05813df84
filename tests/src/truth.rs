//! A robot's recorded true poses, (seconds, pose) in time order, and the pose between them.

use swarm_protocols::Pose2;

/// The true pose at `t`, linearly between the samples around it (the heading of the earlier
/// one); `None` outside the samples.
pub fn truth_at(history: &[(f64, Pose2)], t: f64) -> Option<Pose2> {
    let after = history.partition_point(|(s, _)| *s < t);
    let (t1, p1) = *history.get(after)?;
    if after == 0 {
        return (t1 - t <= 1e-6).then_some(p1);
    }
    let (t0, p0) = history[after - 1];
    let a = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    Some(Pose2::new(p0.x + a * (p1.x - p0.x), p0.y + a * (p1.y - p0.y), p0.theta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn between_samples_the_pose_is_interpolated_and_outside_there_is_none() {
        let h = [(1.0, Pose2::new(0.0, 0.0, 0.1)), (2.0, Pose2::new(1.0, -2.0, 0.3))];
        let mid = truth_at(&h, 1.25).expect("inside");
        assert!((mid.x - 0.25).abs() < 1e-12 && (mid.y + 0.5).abs() < 1e-12 && mid.theta == 0.1);
        assert_eq!(truth_at(&h, 1.0), Some(h[0].1));
        assert!(truth_at(&h, 0.5).is_none() && truth_at(&h, 2.5).is_none());
    }
}

//! The estimator measured against the simulator and against real laser logs: replays of
//! recorded runs through the agent's localizer ([`replay`]), the LiDAR odometry over CARMEN logs
//! ([`carmen`]) and the helpers the `swarm-eval` binary, the LiDAR benches and the examples share.
//!
//! It may import the simulator and the agent; nothing imports it.
#![warn(missing_docs)]

pub mod banded;
pub mod carmen;
pub mod replay;

use swarm_agent::lidar::odometry::MotionPrior;
use swarm_protocols::{Pose2, Scan};
use swarm_robot::kinematics::BodyTwist;
use swarm_robot::se2::{compose, inverse};

/// The median of some values (`None` when there are none).
pub fn median(values: &[f64]) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let mid = sorted.len() / 2;
    Some(if sorted.len() % 2 == 0 { 0.5 * (sorted[mid - 1] + sorted[mid]) } else { sorted[mid] })
}

/// The prior perfect wheels would give scan `k` of `swarm_sim::script::scans_with_truth`'s
/// output: the true motion since scan `k − 1` (none for the first) and the true mean twist over
/// scan `k`'s revolution, up to the next scan (none for the last). `None` when there is no scan `k`.
pub fn true_motion_prior(scans: &[(Scan, Pose2)], k: usize) -> Option<MotionPrior> {
    let (scan, pose) = scans.get(k)?;
    let twist = scans.get(k + 1).map(|(next, next_pose)| {
        let dt_s = next.stamp.seconds_since(scan.stamp);
        BodyTwist::covering(&compose(&inverse(pose), next_pose), dt_s)
    });
    let motion = k.checked_sub(1).and_then(|j| scans.get(j)).map(|(_, before)| compose(&inverse(before), pose));
    Some(MotionPrior { motion, twist })
}

//! One registration: robust point-to-line ICP of a deskewed scan against the voxel map,
//! Gauss–Newton on SE(2) with a Geman–McClure kernel, updates held back along directions the
//! geometry does not constrain, and the pose covariance from the final normal equations.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use swarm_protocols::Pose2;

use crate::lidar::voxel::{MapPoint, VoxelMap};
use swarm_robot::se2::wrap_angle;

/// Iteration limits of ICP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpConfig {
    /// At most this many Gauss–Newton steps.
    pub max_iterations: usize,
    /// Stop once a step moves less than this (metres, and radians times one metre).
    pub convergence: f64,
    /// Fewer correspondences than this and the scan is refused.
    pub min_correspondences: usize,
    /// Directions whose information is below this fraction of the strongest one are left at
    /// the initial guess (a corridor's length, a round room's heading).
    pub degenerate_ratio: f64,
    /// Pair a point whose nearest map point has no normal (a corner, clutter) point to point.
    /// Off by default: measured in both simulated worlds, those pairs slow the convergence
    /// (their tangential pull fights the lines') and cost heading accuracy.
    pub point_to_point: bool,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            convergence: 3e-4,
            min_correspondences: 12,
            degenerate_ratio: 1e-3,
            point_to_point: false,
        }
    }
}

/// Why a registration failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IcpError {
    /// Too few scan points found a map point near them.
    #[error("{found} correspondences, at least {needed} needed")]
    TooFewCorrespondences {
        /// Found at the last step.
        found: usize,
        /// The configured minimum.
        needed: usize,
    },
}

/// The result of one registration.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// `lidar_odom_from_base` at the scan's stamp.
    pub pose: Pose2,
    /// Covariance of (x, y, θ) in the odometry frame, the heading perturbed about the robot.
    pub covariance: Matrix3<f64>,
    /// Correspondences at the final step.
    pub correspondences: usize,
    /// Steps taken.
    pub iterations: usize,
    /// Whether the last step was below the convergence bound.
    pub converged: bool,
    /// Robust RMS of the residuals, metres.
    pub residual_rms_m: f64,
    /// Number of directions the geometry left unconstrained (0 in a room with corners).
    pub degenerate_directions: usize,
}

/// Normal equations accumulated over one pass.
struct Normal {
    h: Matrix3<f64>,
    g: Vector3<f64>,
    weighted_r2: f64,
    weights: f64,
    count: usize,
}

/// A source point (base frame) and the map point it was paired with.
#[derive(Debug, Clone, Copy)]
struct Pair {
    source: [f64; 2],
    map: MapPoint,
}

/// Every source point at `pose` paired with its nearest map point within `max_distance_m`,
/// unless that point has no normal and point-to-point pairs are off.
fn pair(
    source: &[[f64; 2]],
    map: &VoxelMap,
    pose: &Pose2,
    max_distance_m: f64,
    config: &IcpConfig,
    out: &mut Vec<Pair>,
) {
    let (s, c) = pose.theta.sin_cos();
    out.clear();
    for p in source {
        let w = [pose.x + c * p[0] - s * p[1], pose.y + s * p[0] + c * p[1]];
        if let Some((q, _)) = map.nearest(w, max_distance_m) {
            if q.normal.is_some() || config.point_to_point {
                out.push(Pair { source: *p, map: q });
            }
        }
    }
}

/// The normal equations of the pairs at `pose`: point to line where the map point has a normal,
/// point to point where it has none.
fn accumulate(pairs: &[Pair], pose: &Pose2, kernel_m: f64) -> Normal {
    let (s, c) = pose.theta.sin_cos();
    let k2 = kernel_m * kernel_m;
    let mut out =
        Normal { h: Matrix3::zeros(), g: Vector3::zeros(), weighted_r2: 0.0, weights: 0.0, count: pairs.len() };
    for Pair { source: p, map: q } in pairs {
        // Lever arm from the robot, and the point in the odometry frame.
        let arm = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
        let d = [pose.x + arm[0] - q.xy[0], pose.y + arm[1] - q.xy[1]];
        match q.normal {
            Some(n) => {
                let r = n[0] * d[0] + n[1] * d[1];
                let j = Vector3::new(n[0], n[1], n[1] * arm[0] - n[0] * arm[1]);
                let weight = kernel(r * r, k2);
                out.h += weight * j * j.transpose();
                out.g += weight * r * j;
                out.weighted_r2 += weight * r * r;
                out.weights += weight;
            }
            None => {
                let r2 = d[0] * d[0] + d[1] * d[1];
                let weight = kernel(r2, k2);
                let jx = Vector3::new(1.0, 0.0, -arm[1]);
                let jy = Vector3::new(0.0, 1.0, arm[0]);
                out.h += weight * (jx * jx.transpose() + jy * jy.transpose());
                out.g += weight * (d[0] * jx + d[1] * jy);
                // Two residual rows: counted as two measurements.
                out.weighted_r2 += weight * r2;
                out.weights += 2.0 * weight;
            }
        }
    }
    out
}

/// Geman–McClure weight, 1 at zero residual.
fn kernel(r2: f64, k2: f64) -> f64 {
    let denominator = k2 + r2;
    k2 * k2 / (denominator * denominator)
}

/// Gauss–Newton steps on one set of pairs, at most.
const INNER_STEPS: usize = 3;

/// Registers `source` (points of the base frame at the scan's stamp) to `map`, starting from
/// `guess` (`lidar_odom_from_base`). Correspondences farther than `max_distance_m` are ignored;
/// residuals are weighed by a Geman–McClure kernel of scale `kernel_m`.
pub fn register(
    source: &[[f64; 2]],
    map: &VoxelMap,
    guess: &Pose2,
    max_distance_m: f64,
    kernel_m: f64,
    config: &IcpConfig,
) -> Result<Registration, IcpError> {
    let mut pose = *guess;
    let mut iterations = 0;
    let mut converged = false;
    let mut degenerate = 0;
    let mut pairs = Vec::with_capacity(source.len());
    let too_few = |found: usize| IcpError::TooFewCorrespondences { found, needed: config.min_correspondences };
    // Outer steps pair the points (the costly part); inner Gauss–Newton steps solve those pairs,
    // whose cost is all but quadratic, in a step or two. Converged once fresh pairs move the
    // pose by less than the bound.
    while iterations < config.max_iterations {
        pair(source, map, &pose, max_distance_m, config, &mut pairs);
        if pairs.len() < config.min_correspondences {
            return Err(too_few(pairs.len()));
        }
        iterations += 1;
        let mut first_step = f64::INFINITY;
        for inner in 0..INNER_STEPS {
            let normal = accumulate(&pairs, &pose, kernel_m);
            let (step, dropped) = solve(&normal.h, &normal.g, config.degenerate_ratio);
            degenerate = dropped;
            // Rotation about the robot's own position, then translation.
            pose = Pose2::new(pose.x + step[0], pose.y + step[1], wrap_angle(pose.theta + step[2]));
            if inner == 0 {
                first_step = step.norm();
            }
            if step.norm() < 0.1 * config.convergence {
                break;
            }
        }
        if first_step < config.convergence {
            converged = true;
            break;
        }
    }
    // Converged, the last pairs were made within the convergence bound of the final pose and
    // stand for it; otherwise pair once more at the pose reached.
    if !converged {
        pair(source, map, &pose, max_distance_m, config, &mut pairs);
        if pairs.len() < config.min_correspondences {
            return Err(too_few(pairs.len()));
        }
    }
    let normal = accumulate(&pairs, &pose, kernel_m);
    let dof = (normal.weights - 3.0).max(1.0);
    let sigma2 = normal.weighted_r2 / dof;
    let covariance = sigma2 * pseudo_inverse(&normal.h, config.degenerate_ratio);
    Ok(Registration {
        pose,
        covariance: (covariance + covariance.transpose()) * 0.5,
        correspondences: normal.count,
        iterations,
        converged,
        residual_rms_m: sigma2.sqrt(),
        degenerate_directions: degenerate,
    })
}

/// The Gauss–Newton step `−H⁻¹g` restricted to the directions `H` constrains, and how many it
/// left out.
fn solve(h: &Matrix3<f64>, g: &Vector3<f64>, ratio: f64) -> (Vector3<f64>, usize) {
    let eigen = SymmetricEigen::new(*h);
    let largest = eigen.eigenvalues.max();
    let mut step = Vector3::zeros();
    let mut dropped = 0;
    for i in 0..3 {
        let lambda = eigen.eigenvalues[i];
        let v = eigen.eigenvectors.column(i);
        if largest > 0.0 && lambda > ratio * largest {
            step -= v * (v.dot(g) / lambda);
        } else {
            dropped += 1;
        }
    }
    (step, dropped)
}

/// `H⁻¹` with the eigenvalues floored at a fraction of the largest: an unconstrained direction
/// gets a large variance instead of an infinite one.
fn pseudo_inverse(h: &Matrix3<f64>, ratio: f64) -> Matrix3<f64> {
    let eigen = SymmetricEigen::new(*h);
    let largest = eigen.eigenvalues.max().max(f64::MIN_POSITIVE);
    let floor = largest * ratio * 1e-3;
    let mut out = Matrix3::zeros();
    for i in 0..3 {
        let lambda = eigen.eigenvalues[i].max(floor);
        let v = eigen.eigenvectors.column(i);
        out += v * v.transpose() / lambda;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::normals::{normal_at, NormalConfig};
    use crate::lidar::voxel::MapPoint;

    /// Points every `step` metres along the segment a → b.
    fn segment(a: [f64; 2], b: [f64; 2], step: f64) -> Vec<[f64; 2]> {
        let length = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (length / step).round() as usize;
        (0..=n).map(|i| i as f64 / n as f64).map(|f| [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]).collect()
    }

    fn map_of(polylines: &[Vec<[f64; 2]>]) -> VoxelMap {
        let mut map = VoxelMap::new(0.05, 20);
        for line in polylines {
            map.add(
                (0..line.len()).map(|i| MapPoint { xy: line[i], normal: normal_at(line, i, &NormalConfig::default()) }),
            );
        }
        map
    }

    /// The world points seen from `lidar_odom_from_base`, in the base frame.
    fn seen_from(points: &[[f64; 2]], lidar_odom_from_base: &Pose2) -> Vec<[f64; 2]> {
        let base_from_lidar_odom = swarm_robot::se2::inverse(lidar_odom_from_base);
        points.iter().map(|p| crate::lidar::cloud::transform(&base_from_lidar_odom, *p)).collect()
    }

    fn room() -> Vec<Vec<[f64; 2]>> {
        vec![
            segment([-1.0, -0.7], [1.0, -0.7], 0.01),
            segment([1.0, -0.7], [1.0, 0.7], 0.01),
            segment([1.0, 0.7], [-1.0, 0.7], 0.01),
            segment([-1.0, 0.7], [-1.0, -0.7], 0.01),
        ]
    }

    #[test]
    fn a_room_registers_exactly_from_a_wrong_guess() {
        let walls = room();
        let map = map_of(&walls);
        let truth = Pose2::new(0.12, -0.05, 0.08);
        let all: Vec<[f64; 2]> = walls.concat();
        let source = seen_from(&all, &truth);
        let result = register(&source, &map, &Pose2::default(), 0.3, 0.1, &IcpConfig::default()).expect("registers");
        assert!((result.pose.x - truth.x).abs() < 1e-4, "{:?}", result.pose);
        assert!((result.pose.y - truth.y).abs() < 1e-4, "{:?}", result.pose);
        assert!((result.pose.theta - truth.theta).abs() < 1e-4, "{:?}", result.pose);
        assert_eq!(result.degenerate_directions, 0);
    }

    #[test]
    fn a_corridor_leaves_its_length_unconstrained_and_the_covariance_says_so() {
        // Two long parallel walls along x; the guess is 5 cm off along and across.
        let walls = vec![segment([-5.0, -0.5], [5.0, -0.5], 0.01), segment([-5.0, 0.5], [5.0, 0.5], 0.01)];
        let map = map_of(&walls);
        let truth = Pose2::new(0.0, 0.0, 0.0);
        let mut seen = seen_from(&walls.concat(), &truth);
        // A little noise across the walls so that the residuals are not zero.
        for (i, p) in seen.iter_mut().enumerate() {
            p[1] += if i % 2 == 0 { 0.002 } else { -0.002 };
        }
        let guess = Pose2::new(0.05, 0.03, 0.0);
        let result = register(&seen, &map, &guess, 0.3, 0.1, &IcpConfig::default()).expect("registers");
        assert!((result.pose.y - truth.y).abs() < 1e-3, "across is constrained: {:?}", result.pose);
        assert!((result.pose.x - guess.x).abs() < 1e-6, "along stays at the guess: {:?}", result.pose);
        assert_eq!(result.degenerate_directions, 1);
        let (along, across) = (result.covariance[(0, 0)], result.covariance[(1, 1)]);
        assert!(along > 1e4 * across, "along {along} across {across}");
    }

    #[test]
    fn a_round_room_leaves_the_heading_unconstrained() {
        let circle: Vec<[f64; 2]> = (0..628)
            .map(|i| {
                let a = i as f64 * 0.01;
                [a.cos(), a.sin()]
            })
            .collect();
        let mut map = VoxelMap::new(0.05, 20);
        let normals: Vec<MapPoint> = circle.iter().map(|p| MapPoint { xy: *p, normal: Some(*p) }).collect();
        map.add(normals);
        let mut seen = seen_from(&circle, &Pose2::new(0.02, 0.0, 0.0));
        for (i, p) in seen.iter_mut().enumerate() {
            let scale = 1.0 + if i % 2 == 0 { 0.002 } else { -0.002 };
            p[0] *= scale;
            p[1] *= scale;
        }
        let result = register(&seen, &map, &Pose2::default(), 0.3, 0.1, &IcpConfig::default()).expect("registers");
        assert!((result.pose.x - 0.02).abs() < 1e-3, "{:?}", result.pose);
        let heading = result.covariance[(2, 2)];
        let position = result.covariance[(0, 0)];
        assert!(heading > 1e4 * position, "heading {heading} position {position}");
    }

    #[test]
    fn too_few_correspondences_is_an_error() {
        let map = map_of(&room());
        let far = vec![[10.0, 10.0]; 50];
        assert!(matches!(
            register(&far, &map, &Pose2::default(), 0.3, 0.1, &IcpConfig::default()),
            Err(IcpError::TooFewCorrespondences { .. })
        ));
    }
}

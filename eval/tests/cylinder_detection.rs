//! The agent's LiDAR cylinder detector on the simulator's RPLidar S3 scans (σ 1 cm, dropouts):
//! the target cylinder found within 1 cm of its centre from 0.3 m to 2 m away, from every side,
//! from half a second of scans (five, fused), and the peer robots in view told from it by their
//! shared poses.

use swarm_agent::lidar::cloud::Cloud;
use swarm_agent::lidar::cylinders::{classify, detect, fit_circle, fuse, CylinderConfig, Identity};
use swarm_protocols::{Point2, Pose2, RobotId, Stamp};
use swarm_sim::geometry::Circle;
use swarm_sim::lidar::{Lidar, LidarConfig, ScanHeader};
use swarm_sim::rng::SimRng;
use swarm_sim::world::World;

const TARGET_RADIUS_M: f64 = 0.055;

/// A 5 m × 4 m room with the target at its centre.
fn room() -> World {
    World::from_toml(
        r#"
name = "cylinder test room"
[arena]
width_m = 5.0
height_m = 4.0
[[cylinders]]
name = "target"
center = [0.0, 0.0]
radius_m = 0.055
target = true
"#,
        "test",
    )
    .expect("valid world")
}

#[test]
fn the_target_is_found_within_a_centimetre_from_0_3_to_2_m() {
    let world = room();
    let scene = world.scene();
    let mut lidar = Lidar::new(LidarConfig::default(), SimRng::new(11));
    let config = CylinderConfig::default();
    let mut worst = 0.0f64;
    let mut worst_single = 0.0f64;
    let mut cases = 0;
    for (i, distance) in [0.3, 0.5, 0.8, 1.1, 1.4, 1.7, 2.0].into_iter().enumerate() {
        for k in 0..8 {
            let bearing = k as f64 * std::f64::consts::FRAC_PI_4 + 0.1 * i as f64;
            let pose = Pose2::new(distance * bearing.cos(), distance * bearing.sin(), 0.7 * k as f64 - 2.0);
            // Two peers (robots of radius 0.1 m) off to the sides, in view.
            let side = bearing + std::f64::consts::FRAC_PI_2;
            let peers = [
                (2u32, [pose.x + 0.6 * side.cos(), pose.y + 0.6 * side.sin()]),
                (3u32, [pose.x - 0.7 * side.cos(), pose.y - 0.7 * side.sin()]),
            ];
            let others: Vec<Circle> =
                peers.iter().map(|(_, p)| Circle { center: Point2 { x: p[0], y: p[1] }, radius_m: 0.1 }).collect();
            let (s, c) = pose.theta.sin_cos();
            let to_world = |p: [f64; 2]| [pose.x + c * p[0] - s * p[1], pose.y + s * p[0] + c * p[1]];
            let rotate = |m: [[f64; 2]; 2]| {
                // R m Rᵀ for the robot's heading.
                let r = [[c, -s], [s, c]];
                let mut out = [[0.0; 2]; 2];
                for i in 0..2 {
                    for j in 0..2 {
                        out[i][j] = (0..2).map(|a| (0..2).map(|b| r[i][a] * m[a][b] * r[j][b]).sum::<f64>()).sum();
                    }
                }
                out
            };
            let mut sightings = Vec::new();
            for scan_index in 0..5 {
                let header = ScanHeader {
                    robot_id: RobotId(1),
                    incarnation: 1,
                    message_id: cases * 5 + scan_index,
                    stamp: Stamp(scan_index * 100_000_000),
                };
                let scan = lidar.scan(header, &scene, &others, |_| pose);
                let points: Vec<[f64; 2]> = Cloud::from_scan(&scan, 0.05, 12.0).points.iter().map(|p| p.xy).collect();
                let mut targets = Vec::new();
                let mut peers_seen = Vec::new();
                for circle in detect(&points, &config) {
                    match classify(to_world(circle.centre), &circle, TARGET_RADIUS_M, 0.02, &peers, 0.05) {
                        Identity::Target => targets.push(circle),
                        Identity::Peer(id) => peers_seen.push(id),
                        Identity::Unknown => {}
                    }
                }
                assert_eq!(targets.len(), 1, "at {distance} m, bearing {bearing:.2}: {} targets", targets.len());
                assert!(!peers_seen.is_empty(), "at {distance} m: no peer told apart");
                // Refit with the known radius: the free radius is the noisier estimate.
                let found = targets[0];
                let run: Vec<[f64; 2]> = points
                    .iter()
                    .filter(|p| (p[0] - found.centre[0]).hypot(p[1] - found.centre[1]) < found.radius_m + 0.05)
                    .copied()
                    .collect();
                let refined = fit_circle(&run, Some(TARGET_RADIUS_M), config.range_sigma_m).expect("refits");
                let single = to_world(refined.centre);
                worst_single = worst_single.max(single[0].hypot(single[1]));
                sightings.push((single, rotate(refined.centre_covariance)));
            }
            let (centre, covariance) = fuse(&sightings).expect("fuses");
            let error = centre[0].hypot(centre[1]);
            let sigma = (covariance[0][0] + covariance[1][1]).sqrt();
            assert!(error < 0.01, "at {distance} m, bearing {bearing:.2}: {error} m off");
            assert!(error < 4.0 * sigma.max(1e-3), "at {distance} m: error {error} against σ {sigma}");
            worst = worst.max(error);
            cases += 1;
        }
    }
    eprintln!(
        "{cases} views from 0.3 to 2 m: worst centre error {:.2} mm fused over 5 scans, {:.2} mm from one scan",
        worst * 1e3,
        worst_single * 1e3
    );
}

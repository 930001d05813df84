//! One frame's work: detect markers (in the whole frame or in search windows), keep the robots'
//! markers, fit each one's planar pose at its height (its rolling-shutter shear undone with the
//! marker's velocity from its last fix), claim the corner noise its recent fits show, and gate
//! the result. Frame and time in, robot poses and counters out; no I/O.

use std::collections::HashMap;

use nalgebra::{Isometry3, Matrix3};
use serde::{Deserialize, Serialize};
use swarm_protocols::{Pose2, Stamp};

use crate::camera::CameraModel;
use crate::detect::{DetectError, Detection, MarkerDetector};
use crate::gate::{Gate, GateConfig, Verdict};
use crate::image::{GrayImage, Window};
use crate::marker_history::{DetectorLean, MarkerHistory, MarkerVelocity, STILL_SPEED_M_S, STILL_TURN_RAD_S};
use crate::planar::{fit_marker, marker_pose_from_rays, robot_pose, wrap_angle, MarkerGeometry, PlanarFit, RowMotion};
use crate::shutter::Shutter;

/// Which marker a robot carries and where (the `[[robots]]` tables of the config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotMarker {
    /// The robot's id.
    pub robot_id: u32,
    /// Its marker's id.
    pub marker_id: u32,
    /// Side of the marker's black square, metres.
    pub size_m: f64,
    /// Height of the marker above the floor, metres.
    pub height_m: f64,
    /// The marker's pose on the robot `[x_m, y_m, theta_rad]` (θ: where the printed marker's up
    /// points in the robot frame).
    #[serde(default)]
    pub robot_from_marker: [f64; 3],
}

/// A robot's pose measured in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// The robot.
    pub robot_id: u32,
    /// Its marker.
    pub marker_id: u32,
    /// Its pose in the `map` frame.
    pub pose: Pose2,
    /// When the rows that saw its marker were exposed (the middle of their exposure).
    pub stamp: Stamp,
    /// Covariance of (x, y, θ).
    pub covariance: Matrix3<f64>,
    /// The marker's fit.
    pub fit: PlanarFit,
    /// The marker's corners in the image, canonical order.
    pub corners_px: [nalgebra::Vector2<f64>; 4],
}

/// What the pipeline dropped, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct DropCounters {
    /// Markers whose id belongs to no robot.
    pub unknown_id: u64,
    /// Second and later sightings of one marker in one frame.
    pub duplicate: u64,
    /// Markers whose fit failed (a ray missing the plane, a degenerate quad).
    pub bad_fit: u64,
    /// Poses the gate refused as impossible jumps.
    pub gated: u64,
}

/// Pipeline parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineConfig {
    /// Corner noise per image coordinate assumed until a robot's own fits have measured it,
    /// pixels.
    pub corner_sigma_px: f64,
    /// The least corner noise a fix claims however well its corners agree, pixels.
    pub corner_sigma_floor_px: f64,
    /// The oldest last fix a marker's velocity is differenced from, seconds.
    pub velocity_max_gap_s: f64,
    /// How far the calibrated lens model may put a marker, pixels (σ per axis, common to its
    /// corners): the calibration's reprojection RMS is its measure.
    pub calibration_sigma_px: f64,
    /// The gate's limits.
    pub gate: GateConfig,
    /// Fit every marker on the floor plane (z = 0) instead of at its height: only to show what
    /// the parallax correction buys.
    pub ignore_height: bool,
    /// The camera's exposure and rolling-shutter readout: a frame's stamp is the start of its
    /// first row's exposure, and each marker is stamped at the middle of its rows' exposure.
    pub shutter: Shutter,
    /// How well the markers' heights were measured, σ in metres: a height off by δ moves a fix
    /// away from the camera's axis by δ times its distance from it over the camera's height.
    pub height_sigma_m: f64,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            corner_sigma_px: 0.15,
            corner_sigma_floor_px: 0.02,
            velocity_max_gap_s: 0.2,
            calibration_sigma_px: 0.0,
            gate: GateConfig::default(),
            ignore_height: false,
            shutter: Shutter::INSTANT,
            height_sigma_m: 0.0,
        }
    }
}

/// The per-frame pipeline of one camera.
#[derive(Debug)]
pub struct FramePipeline {
    detector: MarkerDetector,
    camera: CameraModel,
    map_from_camera: Isometry3<f64>,
    robots: HashMap<u32, RobotMarker>,
    gates: HashMap<u32, Gate>,
    /// Per robot: its pooled corner noise and its marker's last fix.
    histories: HashMap<u32, MarkerHistory>,
    config: PipelineConfig,
    drops: DropCounters,
    /// Markers that belong to the arena (anchors): seen, expected, not reported.
    ignored: Vec<u32>,
    /// Camera poses the registration could as well have found (see
    /// [`registration_spread`](crate::registration::registration_spread)).
    registration_spread: Vec<Isometry3<f64>>,
}

impl FramePipeline {
    /// A pipeline for a calibrated, registered camera and the swarm's markers.
    pub fn new(
        detector: MarkerDetector,
        camera: CameraModel,
        map_from_camera: Isometry3<f64>,
        robots: &[RobotMarker],
        config: PipelineConfig,
    ) -> Self {
        FramePipeline {
            detector,
            camera,
            map_from_camera,
            robots: robots.iter().map(|r| (r.marker_id, *r)).collect(),
            gates: robots.iter().map(|r| (r.robot_id, Gate::new(config.gate))).collect(),
            histories: robots.iter().map(|r| (r.robot_id, MarkerHistory::new(config.corner_sigma_px))).collect(),
            config,
            drops: DropCounters::default(),
            ignored: Vec::new(),
            registration_spread: Vec::new(),
        }
    }

    /// The registration's spread: each fix's covariance takes how far the fix moves when
    /// re-fitted under these camera poses.
    pub fn with_registration_spread(mut self, spread: Vec<Isometry3<f64>>) -> Self {
        self.registration_spread = spread;
        self
    }

    /// What the set-up's errors add to the covariance of a robot's pose `pose` fitted from
    /// the corner rays `rays` (camera frame): the registration's spread and the marker
    /// height's σ, each as the fix moves under it.
    fn set_up_covariance(
        &self,
        rays: &[nalgebra::Vector3<f64>; 4],
        geometry: &MarkerGeometry,
        marker_from_robot: &Pose2,
        pose: &Pose2,
    ) -> Matrix3<f64> {
        let mut covariance = Matrix3::zeros();
        let robot_at = |map_from_camera: &Isometry3<f64>, geometry: &MarkerGeometry| {
            let origin = nalgebra::Point3::from(map_from_camera.translation.vector);
            let in_map = rays.map(|r| map_from_camera.rotation * r);
            marker_pose_from_rays(&origin, &in_map, geometry)
                .ok()
                .map(|marker| swarm_robot::se2::compose(&marker, marker_from_robot))
        };
        // Against the same rays re-fitted under the nominal camera (no motion correction), so
        // the differences are the set-up's alone.
        let nominal = robot_at(&self.map_from_camera, geometry).unwrap_or(*pose);
        let difference = |other: &Pose2| {
            nalgebra::Vector3::new(other.x - nominal.x, other.y - nominal.y, wrap_angle(other.theta - nominal.theta))
        };
        let samples: Vec<nalgebra::Vector3<f64>> =
            self.registration_spread.iter().filter_map(|m| robot_at(m, geometry)).map(|p| difference(&p)).collect();
        if !samples.is_empty() {
            covariance += samples.iter().map(|d| d * d.transpose()).sum::<Matrix3<f64>>() / samples.len() as f64;
        }
        let sigma = self.config.height_sigma_m;
        if sigma > 0.0 && !self.config.ignore_height {
            let at = |dh: f64| {
                robot_at(&self.map_from_camera, &MarkerGeometry { height_m: geometry.height_m + dh, ..*geometry })
            };
            if let (Some(up), Some(down)) = (at(sigma), at(-sigma)) {
                let d = (difference(&up) - difference(&down)) / 2.0;
                covariance += d * d.transpose();
            }
        }
        covariance
    }

    /// Markers to pass over without counting them unknown (the anchors).
    pub fn with_ignored_ids(mut self, ids: impl IntoIterator<Item = u32>) -> Self {
        self.ignored = ids.into_iter().collect();
        self
    }

    /// How robot `robot_id`'s corner noise leans, as its still fits have shown it so far.
    pub fn corner_lean(&self, robot_id: u32) -> Option<&DetectorLean> {
        self.histories.get(&robot_id).map(|h| h.lean())
    }

    /// What was dropped so far.
    pub fn drops(&self) -> DropCounters {
        self.drops
    }

    /// The detector.
    pub fn detector_mut(&mut self) -> &mut MarkerDetector {
        &mut self.detector
    }

    /// The camera.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The camera's world pose.
    pub fn map_from_camera(&self) -> &Isometry3<f64> {
        &self.map_from_camera
    }

    /// The robots' markers.
    pub fn robots(&self) -> impl Iterator<Item = &RobotMarker> {
        self.robots.values()
    }

    /// Detects in the whole frame (`windows` empty) or only inside `windows`, and turns the
    /// robots' markers into gated poses.
    pub fn process(
        &mut self,
        image: &GrayImage,
        stamp: Stamp,
        windows: &[Window],
    ) -> Result<Vec<Observation>, DetectError> {
        let detections = if windows.is_empty() {
            self.detector.detect(image)?
        } else {
            let mut all = Vec::new();
            for window in windows {
                all.extend(self.detector.detect_in(image, window)?);
            }
            all
        };
        Ok(self.observe(&detections, stamp))
    }

    /// Turns detections into gated robot poses, each marker's velocity from its last fix.
    pub fn observe(&mut self, detections: &[Detection], stamp: Stamp) -> Vec<Observation> {
        self.observe_with_velocities(detections, stamp, &HashMap::new())
    }

    /// [`observe`](Self::observe), with the markers' velocities known from elsewhere for the
    /// robots in `velocities` (robot id → its marker's velocity), in place of their last fixes'.
    pub fn observe_with_velocities(
        &mut self,
        detections: &[Detection],
        stamp: Stamp,
        velocities: &HashMap<u32, MarkerVelocity>,
    ) -> Vec<Observation> {
        let mut out: Vec<Observation> = Vec::new();
        let rows = self.camera.height as usize;
        for detection in detections {
            let Some(robot) = self.robots.get(&detection.id).copied() else {
                if !self.ignored.contains(&detection.id) {
                    self.drops.unknown_id += 1;
                }
                continue;
            };
            if out.iter().any(|o| o.marker_id == detection.id) {
                self.drops.duplicate += 1;
                continue;
            }
            let corners = self.detector.canonical_corners(detection);
            let geometry = MarkerGeometry {
                size_m: robot.size_m,
                height_m: if self.config.ignore_height { 0.0 } else { robot.height_m },
            };
            let row = corners.iter().map(|c| c.y).sum::<f64>() / 4.0;
            let offset_s = self.config.shutter.row_mid_s(row.max(0.0), rows);
            let marker_stamp = Stamp(stamp.0.saturating_add((offset_s * 1e9).round() as u64));
            let history =
                self.histories.entry(robot.robot_id).or_insert_with(|| MarkerHistory::new(self.config.corner_sigma_px));
            let prior = self.config.corner_sigma_px;
            let Ok(mut fit) =
                fit_marker(&self.camera, &self.map_from_camera, &corners, &geometry, prior, &RowMotion::NONE)
            else {
                self.drops.bad_fit += 1;
                continue;
            };
            // A rolling shutter read each corner at its own row's time: undo the marker's
            // motion over those offsets.
            let shutter = self.config.shutter;
            let velocity = velocities.get(&robot.robot_id).copied().or_else(|| {
                history.velocity(
                    marker_stamp,
                    &fit.map_from_marker,
                    self.config.velocity_max_gap_s,
                    self.config.gate.max_speed_m_s,
                    self.config.gate.max_turn_rad_s,
                )
            });
            let still = velocity
                .is_some_and(|v| v.velocity_m_s.norm() < STILL_SPEED_M_S && v.omega_rad_s.abs() < STILL_TURN_RAD_S);
            if shutter.readout_s > 0.0 {
                if let Some(velocity) = velocity {
                    let mid = shutter.row_start_s(row.max(0.0), rows);
                    let motion = RowMotion {
                        velocity_m_s: velocity.velocity_m_s,
                        omega_rad_s: velocity.omega_rad_s,
                        covariance: velocity.covariance,
                        corner_dt_s: corners.map(|c| shutter.row_start_s(c.y.max(0.0), rows) - mid),
                    };
                    match fit_marker(&self.camera, &self.map_from_camera, &corners, &geometry, prior, &motion) {
                        Ok(moved) => fit = moved,
                        Err(_) => {
                            self.drops.bad_fit += 1;
                            continue;
                        }
                    }
                }
            }
            let noise = history.claim(fit.shape_var_px2, self.config.corner_sigma_floor_px);
            fit.claim_corner_noise(&noise, geometry.size_m);
            let [x, y, theta] = robot.robot_from_marker;
            let robot_from_marker = Pose2::new(x, y, theta);
            let (pose, covariance) = robot_pose(&fit, &robot_from_marker);
            let marker_from_robot = swarm_robot::se2::inverse(&robot_from_marker);
            let calibration = (self.config.calibration_sigma_px * fit.metres_per_px).powi(2);
            let covariance = covariance
                + self.set_up_covariance(&fit.rays_in_camera, &geometry, &marker_from_robot, &pose)
                + Matrix3::from_diagonal(&nalgebra::Vector3::new(calibration, calibration, 0.0));
            let verdict = self.gates.get_mut(&robot.robot_id).map_or(Verdict::Accept, |g| g.check(marker_stamp, &pose));
            if verdict == Verdict::Jump {
                self.drops.gated += 1;
                continue;
            }
            // Only an accepted fix teaches the history: a jump (a misread, a carry) does not.
            if let Some(history) = self.histories.get_mut(&robot.robot_id) {
                history.learn(fit.shape_var_px2, fit.bisector_split_px2, still);
                history.accept(marker_stamp, fit.map_from_marker, fit.covariance - fit.motion_covariance);
            }
            out.push(Observation {
                robot_id: robot.robot_id,
                marker_id: detection.id,
                pose,
                stamp: marker_stamp,
                covariance,
                fit,
                corners_px: corners,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{DetectorConfig, FamilySpec};
    use nalgebra::{Point3, Translation3, UnitQuaternion, Vector2, Vector3};

    fn pipeline(config: PipelineConfig) -> FramePipeline {
        let camera = CameraModel::pinhole(1280, 720, 1000.0, 1000.0, 640.0, 360.0);
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let map_from_camera = Isometry3::from_parts(Translation3::new(0.0, 0.0, 2.5), rotation);
        let detector =
            MarkerDetector::new(&"tag36h11".parse::<FamilySpec>().expect("family"), &DetectorConfig::default())
                .expect("detector");
        FramePipeline::new(detector, camera, map_from_camera, &[], config)
    }

    /// The corners of an 8 cm marker 10 cm up at (x, y), heading 0, as the pipeline's camera sees them.
    fn corners(p: &FramePipeline, x: f64, y: f64) -> [Vector2<f64>; 4] {
        crate::planar::canonical_corners(0.08).map(|m| {
            let point = Point3::new(x + m.x, y + m.y, 0.1);
            p.camera.project(&p.map_from_camera.inverse_transform_point(&point)).expect("in view")
        })
    }

    #[test]
    fn the_set_up_adds_the_registration_spread_and_the_parallax_of_the_height() {
        let geometry = MarkerGeometry { size_m: 0.08, height_m: 0.1 };
        let at = |p: &FramePipeline, x: f64| {
            let pose = Pose2::new(x, 0.0, 0.0);
            let rays = corners(p, x, 0.0).map(|c| p.camera.ray_in_camera(c).expect("in view"));
            p.set_up_covariance(&rays, &geometry, &Pose2::default(), &pose)
        };
        let none = pipeline(PipelineConfig::default());
        assert_eq!(at(&none, 0.8), Matrix3::zeros());
        // A height off by 2 mm moves a fix 0.8 m off the axis by 2 mm × 0.8 / 2.4 along x.
        let height = pipeline(PipelineConfig { height_sigma_m: 0.002, ..PipelineConfig::default() });
        let off_axis = at(&height, 0.8);
        assert!((off_axis[(0, 0)].sqrt() - 0.002 * 0.8 / 2.4).abs() < 5e-5, "{off_axis}");
        assert!(off_axis[(1, 1)] < 1e-12 && at(&height, 0.0)[(0, 0)] < 1e-12);
        // Camera poses 1 mm to either side along y: the fix follows them by 1 mm.
        let shifted = |dy: f64| Isometry3::from_parts(Translation3::new(0.0, dy, 2.5), height.map_from_camera.rotation);
        let spread =
            pipeline(PipelineConfig::default()).with_registration_spread(vec![shifted(0.001), shifted(-0.001)]);
        let covariance = at(&spread, 0.3);
        assert!((covariance[(1, 1)].sqrt() - 0.001).abs() < 1e-6 && covariance[(0, 0)] < 1e-12, "{covariance}");
    }

    #[test]
    fn a_marker_is_stamped_at_its_rows_mid_exposure() {
        let shutter = Shutter { exposure_s: 0.02, readout_s: 0.03 };
        let robot = RobotMarker { robot_id: 3, marker_id: 3, size_m: 0.08, height_m: 0.1, robot_from_marker: [0.0; 3] };
        let gate = GateConfig { max_speed_m_s: f64::INFINITY, max_turn_rad_s: f64::INFINITY, ..GateConfig::default() };
        let mut p = pipeline(PipelineConfig { shutter, gate, ..PipelineConfig::default() });
        p.robots.insert(3, robot);
        p.gates.insert(3, Gate::new(p.config.gate));
        let seen = |p: &mut FramePipeline, y: f64| {
            // libapriltag's order: counter-clockwise from the bottom-left (the reverse of canonical).
            let c = corners(p, 0.0, y);
            let detection = Detection {
                family: "tag36h11".into(),
                id: 3,
                corners: [c[3], c[2], c[1], c[0]].map(|v| [v.x, v.y]),
                quality: None,
            };
            let found = p.observe(&[detection], Stamp::from_millis(1000));
            assert_eq!(found.len(), 1);
            let row = c.iter().map(|v| v.y).sum::<f64>() / 4.0;
            (found[0].stamp.seconds_since(Stamp::from_millis(1000)), row)
        };
        // The camera looks down with image rows along −y: a marker at y = 0.5 sits high in the
        // image, one at −0.5 low; each is stamped 10 ms plus its row's share of 30 ms late.
        for y in [0.5, 0.0, -0.5] {
            let (late, row) = seen(&mut p, y);
            let expected = 0.010 + 0.030 * row / 719.0;
            assert!((late - expected).abs() < 1e-6, "y {y}: {late} s against {expected}");
        }
        assert!(seen(&mut p, -0.5).0 > seen(&mut p, 0.5).0 + 0.01);
    }

    #[test]
    fn a_jump_the_gate_refuses_teaches_the_history_nothing() {
        let robot = RobotMarker { robot_id: 3, marker_id: 3, size_m: 0.08, height_m: 0.1, robot_from_marker: [0.0; 3] };
        let mut p = pipeline(PipelineConfig::default());
        p.robots.insert(3, robot);
        p.gates.insert(3, Gate::new(p.config.gate));
        p.histories.insert(3, MarkerHistory::new(p.config.corner_sigma_px));
        let detection = |c: [Vector2<f64>; 4]| Detection {
            family: "tag36h11".into(),
            id: 3,
            corners: [c[3], c[2], c[1], c[0]].map(|v| [v.x, v.y]),
            quality: None,
        };
        let pooled = |p: &FramePipeline| p.histories[&3].claim(0.0, 0.0).position_var_px2;
        assert_eq!(p.observe(&[detection(corners(&p, 0.0, 0.0))], Stamp::from_millis(1000)).len(), 1);
        let after_first = pooled(&p);
        assert!(after_first < 0.15 * 0.15, "an exact fit lowers the pool: {after_first}");
        // 0.5 m away 33 ms later, with a corner 2 px off: refused, and the pool keeps its value.
        let mut far = corners(&p, 0.5, 0.0);
        far[0].x += 2.0;
        assert!(p.observe(&[detection(far)], Stamp::from_millis(1033)).is_empty());
        assert_eq!(p.drops().gated, 1);
        assert_eq!(pooled(&p), after_first);
    }
}

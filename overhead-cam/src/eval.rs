//! The whole pipeline measured on rendered frames: calibrate the simulated camera from rendered
//! ChArUco views, register it from rendered floor anchors (the steps a user runs, never the
//! renderer's own numbers), then detect and fit robots at random poses and compare with truth.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;
use swarm_protocols::{Pose2, Stamp};

use crate::baselines::{pnp_marker_pose, LinearMap};
use crate::calibration::{calibrate_charuco, CalibrationError, CharucoBoard};
use crate::detect::{DetectError, DetectorConfig, FamilySpec, MarkerDetector};
use crate::effects::{Effects, SplitMix};
use crate::gate::GateConfig;
use crate::image::GrayImage;
use crate::pipeline::{FramePipeline, PipelineConfig, RobotMarker};
use crate::planar::wrap_angle;
use crate::registration::{register, RegistrationError};
use crate::render::{Renderer, Scene};
use crate::rig::{board_in_view, ArenaSpec, MarkerPrinter, RigSpec};

/// How marker corners become poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvalMethod {
    /// Ours: undistorted rays met with the plane at the marker's height, a rigid 2D fit.
    Plane,
    /// A 6-DoF PnP per marker (IPPE for squares), then the registration.
    Pnp,
    /// The seed team's: an affine pixel-to-floor map fitted to the anchors' centres.
    Linear,
}

impl std::str::FromStr for EvalMethod {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "plane" => Ok(EvalMethod::Plane),
            "pnp" => Ok(EvalMethod::Pnp),
            "linear" => Ok(EvalMethod::Linear),
            other => Err(format!("{other}: expected plane, pnp or linear")),
        }
    }
}

/// What to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// How poses are computed (ours, or a baseline to compare with).
    pub method: EvalMethod,
    /// The robots' (and anchors') marker family.
    pub family: FamilySpec,
    /// Frames of robots at random poses.
    pub frames: usize,
    /// Robots per frame.
    pub robots: usize,
    /// Seeds poses, views and noise.
    pub seed: u64,
    /// Fit markers on the floor plane instead of at their height.
    pub ignore_height: bool,
    /// Detector parameters.
    pub detector: DetectorConfig,
    /// The simulated camera.
    pub rig: RigSpec,
    /// Blur, noise and light.
    pub effects: Effects,
    /// Side of the robots' black squares, metres.
    pub marker_size_m: f64,
    /// Height of the robots' markers, metres.
    pub marker_height_m: f64,
    /// ChArUco views rendered for calibration.
    pub calibration_views: usize,
}

impl EvalConfig {
    /// The reference set-up for `family`: 1280×720 at 2.5 m, tilted 3°, 8 cm markers 10 cm above the
    /// floor, blur σ 1 px, noise σ 3, uneven light, four robots per frame.
    pub fn standard(family: FamilySpec, frames: usize) -> Self {
        EvalConfig {
            method: EvalMethod::Plane,
            family,
            frames,
            robots: 4,
            seed: 1,
            ignore_height: false,
            detector: DetectorConfig::default(),
            rig: RigSpec::OVERHEAD,
            effects: Effects::OVERHEAD,
            marker_size_m: 0.08,
            marker_height_m: 0.10,
            calibration_views: 24,
        }
    }
}

/// The evaluation's result (the JSON line of `overhead-cam eval`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The family evaluated.
    pub family: String,
    /// The method (plane: ours).
    pub method: String,
    /// Frames rendered.
    pub frames: usize,
    /// Median position error, millimetres.
    pub position_err_mm_median: f64,
    /// 99th percentile of the position error, millimetres.
    pub position_err_mm_p99: f64,
    /// Largest position error, millimetres.
    pub position_err_mm_max: f64,
    /// Median heading error, degrees.
    pub heading_err_deg_median: f64,
    /// 99th percentile of the heading error, degrees.
    pub heading_err_deg_p99: f64,
    /// Median time of detection and pose per frame, milliseconds (single thread unless the
    /// detector's threads say otherwise).
    pub ms_per_frame_median: f64,
    /// Robot markers found and fitted.
    pub detected: usize,
    /// Robot markers in the frames.
    pub expected: usize,
    /// Detections whose id is no robot's and no anchor's (misreads).
    pub misread: u64,
    /// Position errors divided by the reported σ: their RMS should be near 1 (null for the
    /// baselines, which report no covariance).
    pub position_nees_rms: f64,
    /// Calibration's RMS reprojection error, pixels.
    pub calibration_rms_px: f64,
    /// Calibrated focal length error, relative.
    pub calibration_focal_err: f64,
    /// Registration's RMS reprojection error on the anchors, pixels.
    pub registration_rms_px: f64,
    /// Registered camera position error, millimetres.
    pub registration_position_err_mm: f64,
    /// Milliseconds to render one frame (median, for the record).
    pub ms_per_render_median: f64,
}

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Detection failed.
    #[error(transparent)]
    Detect(#[from] DetectError),
    /// Calibration failed.
    #[error("calibration: {0}")]
    Calibration(#[from] CalibrationError),
    /// Registration failed.
    #[error("registration: {0}")]
    Registration(#[from] RegistrationError),
}

/// The board used for calibration views: 9 × 6 squares of 6 cm, 4.5 cm DICT_5X5_100 markers.
pub fn calibration_board() -> CharucoBoard {
    CharucoBoard {
        squares_x: 9,
        squares_y: 6,
        square_m: 0.06,
        marker_m: 0.045,
        dictionary: FamilySpec::ArucoPredefined("DICT_5X5_100".into()),
    }
}

/// First anchor id: anchors and robots share the family, so anchors sit above the robots' ids.
pub const FIRST_ANCHOR_ID: u32 = 40;

/// Renders `scene` and applies the camera's effects.
fn frame(renderer: &Renderer, scene: &Scene, effects: &Effects, seed: u64) -> GrayImage {
    let mut image = renderer.render(scene);
    effects.apply(&mut image, seed);
    image
}

/// Renders the calibration views: the board at distances of 0.7–1.4 m across the image, tilted
/// up to ±35°.
pub fn calibration_views(
    renderer: &Renderer,
    board: &CharucoBoard,
    count: usize,
    effects: &Effects,
    rng: &mut SplitMix,
) -> Result<Vec<GrayImage>, EvalError> {
    let texture = Arc::new(board.texture(140)?);
    let (w, h) = (f64::from(board.squares_x) * board.square_m, f64::from(board.squares_y) * board.square_m);
    let camera = renderer.camera();
    let (half_x, half_y) = (camera.cx / camera.fx * 0.7, camera.cy / camera.fy * 0.7);
    let mut views = Vec::with_capacity(count);
    for i in 0..count {
        // Cycle through a 3 × 3 grid of places in the image, then jitter.
        let (gx, gy) = ((i % 3) as f64 - 1.0, ((i / 3) % 3) as f64 - 1.0);
        let nx = gx * half_x + rng.range(-0.05, 0.05);
        let ny = gy * half_y + rng.range(-0.05, 0.05);
        let plane = board_in_view(
            renderer.map_from_camera(),
            texture.clone(),
            w,
            h,
            nx,
            ny,
            rng.range(0.7, 1.4),
            rng.range(-0.6, 0.6),
            rng.range(-0.6, 0.6),
            rng.range(-0.4, 0.4),
        );
        let scene = Scene { planes: vec![plane], ..Scene::default() };
        views.push(frame(renderer, &scene, effects, rng.next_u64()));
    }
    Ok(views)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

/// The simulated camera as a user would set it up: calibrated from rendered ChArUco views,
/// registered from three rendered frames of the empty arena's anchors.
struct SetUp {
    renderer: Renderer,
    calibration: crate::calibration::Calibration,
    registration: crate::registration::Registration,
    /// Anchor observations the registration used.
    observations: Vec<(crate::registration::Anchor, [nalgebra::Vector2<f64>; 4])>,
    detector: MarkerDetector,
    arena: ArenaSpec,
    printer: MarkerPrinter,
    robots: Vec<RobotMarker>,
}

fn set_up(config: &EvalConfig, rng: &mut SplitMix) -> Result<SetUp, EvalError> {
    let renderer = Renderer::new(config.rig.camera(), config.rig.map_from_camera());
    let board = calibration_board();
    let views = calibration_views(&renderer, &board, config.calibration_views, &config.effects, rng)?;
    let calibration = calibrate_charuco(&views, &board)?;
    let mut detector = MarkerDetector::new(&config.family, &config.detector)?;
    let arena = ArenaSpec::default_arena(FIRST_ANCHOR_ID);
    let mut printer = MarkerPrinter::default();
    let empty = arena.scene(&detector, &mut printer, &[])?;
    let mut observations = Vec::new();
    for _ in 0..3 {
        let image = frame(&renderer, &empty, &config.effects, rng.next_u64());
        for detection in detector.detect(&image)? {
            if let Some(anchor) = arena.anchors.iter().find(|a| a.id == detection.id) {
                observations.push((*anchor, detector.canonical_corners(&detection)));
            }
        }
    }
    let registration = register(&calibration.camera, &observations)?;
    let robots = (1..=config.robots as u32)
        .map(|id| RobotMarker {
            robot_id: id,
            marker_id: id,
            size_m: config.marker_size_m,
            height_m: config.marker_height_m,
            robot_from_marker: [0.0; 3],
        })
        .collect();
    Ok(SetUp { renderer, calibration, registration, observations, detector, arena, printer, robots })
}

/// Runs the evaluation.
pub fn evaluate(config: &EvalConfig) -> Result<EvalReport, EvalError> {
    evaluate_with_progress(config, &mut |_, _| {})
}

/// [`evaluate`], telling `progress` the frames evaluated so far and their number.
pub fn evaluate_with_progress(
    config: &EvalConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, EvalError> {
    let mut rng = SplitMix::new(config.seed);
    let true_camera = config.rig.camera();
    let SetUp { renderer, calibration, registration, observations, detector, arena, mut printer, robots } =
        set_up(config, &mut rng)?;
    let camera = calibration.camera;
    // The seed team's map, fitted to the anchors' centres (pixel → floor).
    let linear = {
        let centres: Vec<nalgebra::Vector2<f64>> =
            observations.iter().map(|(_, c)| c.iter().sum::<nalgebra::Vector2<f64>>() / 4.0).collect();
        let world: Vec<nalgebra::Vector2<f64>> =
            observations.iter().map(|(a, _)| nalgebra::Vector2::new(a.pose[0], a.pose[1])).collect();
        LinearMap::fit(&centres, &world)
    };
    let true_position = config.rig.map_from_camera().translation.vector;
    let registration_position_err_mm = (registration.map_from_camera.translation.vector - true_position).norm() * 1e3;

    // Robots at random poses, the whole pipeline per frame.
    let pipeline_config = PipelineConfig {
        ignore_height: config.ignore_height,
        // Every frame is a new random placement: no gate.
        gate: GateConfig { max_speed_m_s: f64::INFINITY, max_turn_rad_s: f64::INFINITY, ..GateConfig::default() },
        ..PipelineConfig::default()
    };
    let eval_detector = MarkerDetector::new(&config.family, &config.detector)?;
    let mut pipeline =
        FramePipeline::new(eval_detector, camera, registration.map_from_camera, &robots, pipeline_config);
    let (mut position_errors, mut heading_errors, mut times, mut render_times, mut nees) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut expected = 0;
    let mut misread = 0;
    let known: Vec<u32> = robots.iter().map(|r| r.marker_id).chain(arena.anchors.iter().map(|a| a.id)).collect();
    for index in 0..config.frames {
        progress(index, config.frames);
        let poses = arena.random_poses(config.robots, &mut rng);
        let placed: Vec<(RobotMarker, Pose2)> = robots.iter().copied().zip(poses.iter().copied()).collect();
        expected += placed.len();
        let scene = arena.scene(&detector, &mut printer, &placed)?;
        let started = Instant::now();
        let image = frame(&renderer, &scene, &config.effects, rng.next_u64());
        render_times.push(started.elapsed().as_secs_f64() * 1e3);
        let started = Instant::now();
        let detections = pipeline.detector_mut().detect(&image)?;
        let found: Vec<(u32, Pose2, Option<f64>)> = match config.method {
            EvalMethod::Plane => pipeline
                .observe(&detections, Stamp::from_millis(index as u64 * 33))
                .iter()
                .map(|o| (o.robot_id, o.pose, Some(((o.covariance[(0, 0)] + o.covariance[(1, 1)]) / 2.0).sqrt())))
                .collect(),
            EvalMethod::Pnp | EvalMethod::Linear => detections
                .iter()
                .filter(|d| robots.iter().any(|r| r.marker_id == d.id))
                .filter_map(|d| {
                    let corners = detector.canonical_corners(d);
                    let pose = match config.method {
                        EvalMethod::Linear => linear.as_ref().map(|map| map.marker_pose(&corners)),
                        _ => {
                            pnp_marker_pose(&camera, &registration.map_from_camera, &corners, config.marker_size_m).ok()
                        }
                    };
                    pose.map(|p| (d.id, p, None))
                })
                .collect(),
        };
        times.push(started.elapsed().as_secs_f64() * 1e3);
        misread += detections.iter().filter(|d| !known.contains(&d.id)).count() as u64;
        for (robot_id, pose, sigma) in &found {
            let Some((_, truth)) = placed.iter().find(|(r, _)| r.robot_id == *robot_id) else { continue };
            let error = (pose.x - truth.x).hypot(pose.y - truth.y);
            position_errors.push(error * 1e3);
            heading_errors.push(wrap_angle(pose.theta - truth.theta).abs().to_degrees());
            if let Some(sigma) = sigma {
                nees.push((error / sigma).powi(2) / 2.0);
            }
        }
    }
    for v in [&mut position_errors, &mut heading_errors, &mut times, &mut render_times] {
        v.sort_by(f64::total_cmp);
    }
    // Baselines report no covariance: no NEES (null in the JSON).
    let nees_rms = if nees.is_empty() { f64::NAN } else { (nees.iter().sum::<f64>() / nees.len() as f64).sqrt() };
    Ok(EvalReport {
        family: config.family.to_string(),
        method: format!("{:?}", config.method).to_lowercase(),
        frames: config.frames,
        position_err_mm_median: percentile(&position_errors, 0.5),
        position_err_mm_p99: percentile(&position_errors, 0.99),
        position_err_mm_max: position_errors.last().copied().unwrap_or(f64::NAN),
        heading_err_deg_median: percentile(&heading_errors, 0.5),
        heading_err_deg_p99: percentile(&heading_errors, 0.99),
        ms_per_frame_median: percentile(&times, 0.5),
        detected: position_errors.len(),
        expected,
        misread,
        position_nees_rms: nees_rms,
        calibration_rms_px: calibration.rms_px,
        calibration_focal_err: (camera.fx - true_camera.fx) / true_camera.fx,
        registration_rms_px: registration.rms_px,
        registration_position_err_mm,
        ms_per_render_median: percentile(&render_times, 0.5),
    })
}

/// The tracking run's result (`overhead-cam eval --tracking`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingReport {
    /// The family.
    pub family: String,
    /// Frames processed.
    pub frames: usize,
    /// Full searches (sweeps of tiles over consecutive frames) started.
    pub full_searches: u64,
    /// Frames that searched a tile of a sweep.
    pub sweep_tiles: u64,
    /// Median processing time per frame (search, detection, pose), milliseconds.
    pub ms_per_frame_median: f64,
    /// 99th percentile, milliseconds.
    pub ms_per_frame_p99: f64,
    /// Mean, milliseconds.
    pub ms_per_frame_mean: f64,
    /// Frames per second the service sustains: frames over total processing time.
    pub sustained_fps: f64,
    /// Robot poses published.
    pub detected: usize,
    /// Robot markers in the frames.
    pub expected: usize,
    /// Median position error, millimetres.
    pub position_err_mm_median: f64,
    /// 99th percentile of the position error, millimetres.
    pub position_err_mm_p99: f64,
}

/// The robots' smooth drive for the tracking run: robot `i` circles its own quarter of the arena
/// at `speed` m/s, turning as it goes.
pub fn circling_pose(i: usize, t: f64, speed: f64) -> Pose2 {
    let centres = [(-0.5, -0.3), (0.5, -0.3), (0.5, 0.3), (-0.5, 0.3)];
    let (cx, cy) = centres[i % 4];
    let radius = 0.18;
    let phase = speed / radius * t + i as f64;
    Pose2::new(cx + radius * phase.cos(), cy + radius * phase.sin(), wrap_angle(phase + std::f64::consts::FRAC_PI_2))
}

/// Runs the service core on a 30 frames/s sequence of robots driving smoothly, timing only the
/// service's own work (frames are rendered before the clock starts).
pub fn evaluate_tracking(
    config: &EvalConfig,
    tracking: crate::tracker::TrackerConfig,
    speed_m_s: f64,
) -> Result<TrackingReport, EvalError> {
    use crate::service::GroundTruthService;
    use swarm_protocols::Stamp;

    let mut rng = SplitMix::new(config.seed);
    let SetUp { renderer, calibration, registration, detector, arena, mut printer, robots, .. } =
        set_up(config, &mut rng)?;
    let camera = calibration.camera;
    let pipeline = FramePipeline::new(
        MarkerDetector::new(&config.family, &config.detector)?,
        camera,
        registration.map_from_camera,
        &robots,
        PipelineConfig { ignore_height: config.ignore_height, ..PipelineConfig::default() },
    )
    .with_ignored_ids(arena.anchors.iter().map(|a| a.id));
    let mut service = GroundTruthService::new(pipeline, tracking, 0, 1);
    let (mut times, mut errors) = (Vec::new(), Vec::new());
    let mut expected = 0;
    for index in 0..config.frames {
        let t = index as f64 / 30.0;
        let placed: Vec<(RobotMarker, Pose2)> =
            robots.iter().enumerate().map(|(i, r)| (*r, circling_pose(i, t, speed_m_s))).collect();
        expected += placed.len();
        let scene = arena.scene(&detector, &mut printer, &placed)?;
        let image = frame(&renderer, &scene, &config.effects, rng.next_u64());
        let started = Instant::now();
        let messages = service.on_frame(&image, Stamp((t * 1e9) as u64))?;
        times.push(started.elapsed().as_secs_f64() * 1e3);
        for m in &messages {
            if let Some((_, truth)) = placed.iter().find(|(r, _)| r.robot_id == m.robot_id.0) {
                errors.push((m.pose.x - truth.x).hypot(m.pose.y - truth.y) * 1e3);
            }
        }
    }
    let total: f64 = times.iter().sum();
    let mean = total / times.len().max(1) as f64;
    times.sort_by(f64::total_cmp);
    errors.sort_by(f64::total_cmp);
    Ok(TrackingReport {
        family: config.family.to_string(),
        frames: config.frames,
        full_searches: service.stats().full_searches,
        sweep_tiles: service.stats().sweep_tiles,
        ms_per_frame_median: percentile(&times, 0.5),
        ms_per_frame_p99: percentile(&times, 0.99),
        ms_per_frame_mean: mean,
        sustained_fps: 1e3 / mean,
        detected: errors.len(),
        expected,
        position_err_mm_median: percentile(&errors, 0.5),
        position_err_mm_p99: percentile(&errors, 0.99),
    })
}

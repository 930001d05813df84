//! The whole pipeline measured on rendered frames: calibrate the simulated camera from rendered
//! ChArUco views, register it from rendered floor anchors (the steps a user runs, never the
//! renderer's own numbers), then detect and fit robots at random poses, still or moving during
//! the exposure, and compare with the truth at the moment each fix is stamped. Every frame is
//! made under a camera profile: its lens, shutter, light, noise, compression and survey errors.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;
use swarm_protocols::{Pose2, Stamp};

use crate::baselines::{pnp_marker_pose, LinearMap};
use crate::calibration::{calibrate_charuco, CalibrationError, CharucoBoard};
use crate::cv::{decode_jpeg, encode_jpeg, CvError};
use crate::detect::{DetectError, DetectorConfig, FamilySpec, MarkerDetector};
use crate::effects::SplitMix;
use crate::gate::GateConfig;
use crate::image::{GrayImage, Window};
use crate::lens::TrueLens;
use crate::marker_history::{differenced_velocity_covariance, MarkerVelocity};
use crate::pipeline::{FramePipeline, PipelineConfig, RobotMarker};
use crate::planar::wrap_angle;
use crate::profile::CameraProfile;
use crate::registration::{register, RegistrationError};
use crate::render::{Renderer, Scene};
use crate::rig::{board_in_view, ArenaSpec, MarkerPrinter, RigSpec};
use crate::shutter::expose_window;
use crate::sim_camera::SurveyErrors;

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
    /// The camera's lens, shutter, light, noise, compression and the survey's errors.
    pub profile: CameraProfile,
    /// The robots' speed during the exposure, m/s (each in its own direction; each also turns
    /// at up to `speed / 0.3 m` rad/s either way, 1 rad/s at 0.3 m/s).
    pub speed_m_s: f64,
    /// The shutter the service is told it has (`None`: the profile's, as a user configures
    /// it); an instant one shows what stamping each fix at its rows' time buys.
    pub service_shutter: Option<crate::shutter::Shutter>,
    /// Whether the pipeline is told each marker's velocity (as a track would tell it) to undo
    /// the rolling shutter's shear; false shows what that buys.
    pub velocity_known: bool,
    /// Side of the robots' black squares, metres.
    pub marker_size_m: f64,
    /// Height of the robots' markers, metres.
    pub marker_height_m: f64,
    /// ChArUco views rendered for calibration.
    pub calibration_views: usize,
}

impl EvalConfig {
    /// The reference set-up for `family` under `profile`: 1280×720 at 2.5 m, tilted 3°, 8 cm
    /// markers 10 cm above the floor, four robots per frame, standing still.
    pub fn standard(family: FamilySpec, frames: usize, profile: CameraProfile) -> Self {
        EvalConfig {
            method: EvalMethod::Plane,
            family,
            frames,
            robots: 4,
            seed: 1,
            ignore_height: false,
            detector: DetectorConfig::default(),
            rig: RigSpec::OVERHEAD,
            profile,
            speed_m_s: 0.0,
            service_shutter: None,
            velocity_known: true,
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
    /// The camera profile.
    pub profile: String,
    /// The robots' speed, m/s.
    pub speed_m_s: f64,
    /// Frames rendered.
    pub frames: usize,
    /// Frames that arrived truncated (the profile's corrupt fraction).
    pub frames_corrupt: usize,
    /// Frames the decoder refused (nothing detected in them).
    pub frames_undecodable: usize,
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
    /// detector's threads say otherwise; decoding not included).
    pub ms_per_frame_median: f64,
    /// Robot markers found and fitted.
    pub detected: usize,
    /// Robot markers in the frames that reached the service decoded.
    pub expected: usize,
    /// Of `detected`, those in frames that arrived whole.
    pub detected_intact: usize,
    /// Of `expected`, those in frames that arrived whole.
    pub expected_intact: usize,
    /// Detections whose id is no robot's and no anchor's (misreads).
    pub misread: u64,
    /// Position errors divided by the reported σ: their RMS should be near 1 (null for the
    /// baselines, which report no covariance).
    pub position_nees_rms: f64,
    /// Mean NEES of the fixes' (x, y, θ) against their covariance: 3 when honest (null for the
    /// baselines).
    pub nees_mean: f64,
    /// Its two-sided 95 % bounds for this many fixes.
    pub nees_bounds: [f64; 2],
    /// The heading's share (1 when honest).
    pub nees_heading_mean: f64,
    /// The heading error's RMS, degrees (against the claims below).
    pub heading_err_deg_rms: f64,
    /// The part of it each robot keeps from frame to frame: RMS over the robots of their mean
    /// heading error, degrees (a marker's own bias, which no single fit can see).
    pub heading_bias_deg_rms: f64,
    /// What the fixes claim of their heading, RMS of σ in degrees: from the corners' noise,
    /// from the velocity's uncertainty through the rolling shutter's correction, and from the
    /// set-up (registration and marker heights). Null for the baselines.
    pub heading_claim_deg_rms: HeadingClaim,
    /// How the robots' corner noise leans as their still fits showed it: its variance across
    /// the corners' bisectors over its even level (1: independent and even), mean over the
    /// robots that learnt it (null: none did, as when they move).
    pub corner_across_ratio: Option<f64>,
    /// The corner noise across the bisectors the fixes claimed (what their heading's claim is
    /// built from): RMS, pixels.
    pub corner_sigma_claimed_px_rms: f64,
    /// The detected corners' offset from where the true lens projects the marker's true
    /// corners at the fix's stamp, common to a marker's four corners, about the offset every
    /// sighting shares: RMS per axis, pixels.
    pub corner_common_px_rms: f64,
    /// What each corner has of its own beyond that common offset: RMS per axis, pixels.
    pub corner_own_px_rms: f64,
    /// That own part split by how it moves the square (each mode's RMS in pixels per corner
    /// coordinate: independent corner noise would give every mode the same).
    pub corner_modes_px_rms: CornerModes,
    /// Calibration's RMS reprojection error, pixels.
    pub calibration_rms_px: f64,
    /// Calibrated focal length error, relative.
    pub calibration_focal_err: f64,
    /// How far the calibrated model puts the rays of the true lens: RMS over a 32 × 18 grid of
    /// the image of the distance between a pixel and where the model projects the true lens's
    /// ray through it, pixels (estimation error and what the model cannot fit).
    pub calibration_model_err_px: f64,
    /// Registration's RMS reprojection error on the anchors, pixels.
    pub registration_rms_px: f64,
    /// Registered camera position error, millimetres.
    pub registration_position_err_mm: f64,
    /// Milliseconds to render one frame (median, for the record).
    pub ms_per_render_median: f64,
}

/// The corners' own errors by the way they move the marker's square.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CornerModes {
    /// Turning it: what moves the heading.
    pub rotation: f64,
    /// Growing or shrinking it.
    pub scale: f64,
    /// Stretching or shearing it (the two symmetric, traceless linear maps).
    pub stretch: f64,
    /// What no linear map does (the affine fit's residual): what the service measures.
    pub projective: f64,
}

/// Splits four corners' offsets (image pixels, canonical order) from the true corners `truth`
/// into squared norms per mode: rotation, scale, stretch (two modes), projective (two).
fn corner_modes(offsets: &[nalgebra::Vector2<f64>], truth: &[nalgebra::Vector2<f64>; 4]) -> [f64; 4] {
    let centre = truth.iter().sum::<nalgebra::Vector2<f64>>() / 4.0;
    let m: Vec<nalgebra::Vector2<f64>> = truth.iter().map(|t| t - centre).collect();
    let common = offsets.iter().sum::<nalgebra::Vector2<f64>>() / 4.0;
    let own: Vec<nalgebra::Vector2<f64>> = offsets.iter().map(|o| o - common).collect();
    let norm = m.iter().map(|v| v.norm_squared()).sum::<f64>().sqrt();
    let project = |basis: &dyn Fn(&nalgebra::Vector2<f64>) -> nalgebra::Vector2<f64>| {
        own.iter().zip(&m).map(|(o, v)| o.dot(&basis(v))).sum::<f64>() / norm
    };
    let rotation = project(&|v| nalgebra::Vector2::new(-v.y, v.x)).powi(2);
    let scale = project(&|v| *v).powi(2);
    // The own part's whole linear share, less rotation and scale, is the stretch.
    let spread: nalgebra::Matrix2<f64> = m.iter().map(|v| v * v.transpose()).sum();
    let moment: nalgebra::Matrix2<f64> = own.iter().zip(&m).map(|(o, v)| o * v.transpose()).sum();
    let linear = spread.try_inverse().map_or(0.0, |inv| (moment * inv * moment.transpose()).trace());
    let total: f64 = own.iter().map(|o| o.norm_squared()).sum();
    let stretch = (linear - rotation - scale).max(0.0);
    [rotation, scale, stretch / 2.0, (total - linear).max(0.0) / 2.0]
}

/// A heading claim's parts, RMS of σ in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HeadingClaim {
    /// From the corners' noise.
    pub corners: f64,
    /// From the velocity's uncertainty.
    pub motion: f64,
    /// From the set-up.
    pub set_up: f64,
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
    /// Compressing a frame failed.
    #[error("compression: {0}")]
    Compression(#[from] CvError),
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

/// The evaluated frames' spacing, seconds (30 frames/s).
const FRAME_PERIOD_S: f64 = 0.033;

/// The frame the sensor makes of `scene_at(t)` (`t` seconds after the first row started
/// exposing) under the profile: exposed through its shutter (only the boxes around the robots,
/// whose poses in `scene_at` change, are exposed over time), with its light and noise.
pub fn sensor_frame(
    renderer: &Renderer,
    scene_at: &dyn Fn(f64) -> Scene,
    profile: &CameraProfile,
    seed: u64,
) -> GrayImage {
    let camera = renderer.camera();
    let (w, h) = (camera.width as usize, camera.height as usize);
    let shutter = profile.shutter;
    let start = scene_at(0.0);
    let mut values = renderer.render_window(&start, &Window { x: 0, y: 0, width: w, height: h });
    quantize(&mut values);
    let span = shutter.readout_s + shutter.exposure_s;
    if span > 0.0 {
        let end = scene_at(span);
        let window =
            |r: &crate::render::RobotBody| renderer.cylinder_window(r.pose.x, r.pose.y, r.radius_m, r.height_m, 2.0);
        for (a, b) in start.robots.iter().zip(&end.robots) {
            if a.pose == b.pose {
                continue;
            }
            let Some(window) = union(window(a), window(b)) else { continue };
            let mut patch = expose_window(renderer, scene_at, &window, &shutter);
            quantize(&mut patch);
            for (row, chunk) in patch.chunks(window.width.max(1)).enumerate() {
                let at = (window.y + row) * w + window.x;
                values[at..at + chunk.len()].copy_from_slice(chunk);
            }
        }
    }
    profile.effects.expose(values, w, h, &shutter, seed)
}

/// A frame on its way to the service.
#[derive(Debug, Clone)]
pub enum Transmitted {
    /// Uncompressed (the `ideal` profile).
    Raw(GrayImage),
    /// A JPEG, as an MJPEG stream carries it; `corrupt` when it was cut short.
    Jpeg {
        /// The bytes.
        bytes: Vec<u8>,
        /// Whether the profile's corruption cut it short.
        corrupt: bool,
    },
}

impl Transmitted {
    /// The sensor's frame as the camera sends it: compressed at the profile's quality, and cut
    /// short with the profile's corrupt fraction.
    pub fn send(image: GrayImage, profile: &CameraProfile, seed: u64) -> Result<Self, EvalError> {
        if profile.jpeg_quality == 0 {
            return Ok(Transmitted::Raw(image));
        }
        let mut bytes = encode_jpeg(&image, profile.jpeg_quality)?;
        let mut rng = SplitMix::new(seed ^ 0xC0FF_EE00_1234_5678);
        let corrupt = rng.uniform() < profile.corrupt_frame_fraction;
        if corrupt {
            // Cut short anywhere past the headers, as a lost run of USB packets ends a frame.
            let keep = (bytes.len() as f64 * rng.range(0.2, 0.95)) as usize;
            bytes.truncate(keep.max(4));
        }
        Ok(Transmitted::Jpeg { bytes, corrupt })
    }

    /// The frame as the service decodes it; `None` when the decoder refuses it.
    pub fn receive(&self) -> Option<GrayImage> {
        match self {
            Transmitted::Raw(image) => Some(image.clone()),
            Transmitted::Jpeg { bytes, .. } => decode_jpeg(bytes).ok(),
        }
    }

    /// Whether it was cut short.
    pub fn corrupt(&self) -> bool {
        matches!(self, Transmitted::Jpeg { corrupt: true, .. })
    }
}

/// A frame as the service receives it ([`sensor_frame`], sent and received): `None` when it
/// arrived too damaged to decode; `Some((image, corrupt))`.
pub fn camera_frame(
    renderer: &Renderer,
    scene_at: &dyn Fn(f64) -> Scene,
    profile: &CameraProfile,
    seed: u64,
) -> Result<Option<(GrayImage, bool)>, EvalError> {
    let sent = Transmitted::send(sensor_frame(renderer, scene_at, profile, seed), profile, seed)?;
    Ok(sent.receive().map(|image| (image, sent.corrupt())))
}

/// The scene's grey levels as the renderer's 8-bit frames hold them (what light and noise were
/// applied to in the first measurements, kept so the `ideal` profile's frames stay theirs).
pub(crate) fn quantize(values: &mut [f32]) {
    values.iter_mut().for_each(|v| *v = v.round().clamp(0.0, 255.0));
}

/// The smallest window holding both (clipped windows of one image).
pub(crate) fn union(a: Option<Window>, b: Option<Window>) -> Option<Window> {
    match (a, b) {
        (Some(a), Some(b)) => {
            let (x0, y0) = (a.x.min(b.x), a.y.min(b.y));
            let (x1, y1) = ((a.x + a.width).max(b.x + b.width), (a.y + a.height).max(b.y + b.height));
            Some(Window { x: x0, y: y0, width: x1 - x0, height: y1 - y0 })
        }
        (a, b) => a.or(b),
    }
}

/// A still frame of `scene` (calibration boards, the empty arena); `None` when it arrived
/// undecodable.
fn still_frame(
    renderer: &Renderer,
    scene: &Scene,
    profile: &CameraProfile,
    seed: u64,
) -> Result<Option<GrayImage>, EvalError> {
    Ok(camera_frame(renderer, &|_| scene.clone(), profile, seed)?.map(|(image, _)| image))
}

/// Renders the calibration views: the board at distances of 0.7–1.4 m across the image, tilted
/// up to ±35°, each a still frame under `profile` (a view that arrives undecodable is dropped,
/// as a user would take another).
pub fn calibration_views(
    renderer: &Renderer,
    board: &CharucoBoard,
    count: usize,
    profile: &CameraProfile,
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
        if let Some(view) = still_frame(renderer, &scene, profile, rng.next_u64())? {
            views.push(view);
        }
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

/// Two-sided 95 % bounds of the mean of `n` chi-square(`dof`) draws (Wilson–Hilferty).
pub fn chi_square_mean_bounds(dof: f64, n: usize) -> [f64; 2] {
    if n == 0 {
        return [f64::NAN; 2];
    }
    let k = dof * n as f64;
    let at = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3) / n as f64;
    [at(-1.959_964), at(1.959_964)]
}

/// The simulated camera as a user would set it up: calibrated from rendered ChArUco views,
/// registered from three rendered frames of the arena's anchors as they were surveyed (the
/// renderer puts them where they truly are).
struct SetUp {
    renderer: Renderer,
    calibration: crate::calibration::Calibration,
    registration: crate::registration::Registration,
    /// Anchor observations the registration used.
    observations: Vec<(crate::registration::Anchor, [nalgebra::Vector2<f64>; 4])>,
    detector: MarkerDetector,
    /// The arena as surveyed (what the service is told).
    arena: ArenaSpec,
    /// The arena as it is (what the renderer draws).
    true_arena: ArenaSpec,
    printer: MarkerPrinter,
    /// The robots' markers as configured.
    robots: Vec<RobotMarker>,
    /// As they are: heights within the survey's tolerance.
    true_robots: Vec<RobotMarker>,
    /// Each print's slope (dz/dx, dz/dy).
    slopes: Vec<[f64; 2]>,
}

impl SetUp {
    /// Where the true lens of the truly placed camera shows robot `i`'s marker corners with
    /// the robot at `pose` (canonical order); `None` behind the camera.
    fn true_corners_px(&self, i: usize, pose: &Pose2, config: &EvalConfig) -> Option<[nalgebra::Vector2<f64>; 4]> {
        let marker = self.true_robots.get(i)?;
        let [x, y, theta] = marker.robot_from_marker;
        let map_from_marker = swarm_robot::se2::compose(pose, &Pose2::new(x, y, theta));
        let camera_from_map = config.rig.map_from_camera().inverse();
        let slope = self.slopes.get(i).copied().unwrap_or_default();
        let mut out = [nalgebra::Vector2::zeros(); 4];
        for (o, m) in out.iter_mut().zip(crate::planar::canonical_corners(marker.size_m)) {
            let p = swarm_robot::se2::compose(&map_from_marker, &Pose2::new(m.x, m.y, 0.0));
            // On the tilted top plate, as the renderer draws it.
            let z = marker.height_m + slope[0] * (p.x - pose.x) + slope[1] * (p.y - pose.y);
            *o = self.renderer.lens().project(&(camera_from_map * nalgebra::Point3::new(p.x, p.y, z)))?;
        }
        Some(out)
    }
}

/// RMS over a 32 × 18 grid of pixels of how far `model` projects the ray `lens` has through
/// each pixel.
fn model_error_px(lens: &TrueLens, model: &crate::camera::CameraModel) -> f64 {
    let (w, h) = (f64::from(lens.camera.width), f64::from(lens.camera.height));
    let mut sum = 0.0;
    let mut n = 0;
    for i in 0..32 {
        for j in 0..18 {
            let pixel = nalgebra::Vector2::new((i as f64 + 0.5) * w / 32.0, (j as f64 + 0.5) * h / 18.0);
            let Ok(ray) = lens.normalized_from_pixel(pixel) else { continue };
            sum += (model.pixel_from_normalized(ray) - pixel).norm_squared();
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

/// The σ of an error drawn uniformly within ±`tolerance`: what a user who knows how well they
/// measured tells the service.
fn uniform_sigma(tolerance: f64) -> f64 {
    tolerance / 3f64.sqrt()
}

impl SetUp {
    /// The registration's spread under the survey's tolerance and the anchors' corner noise
    /// (an exact survey leaves the latter).
    fn registration_spread(&self, config: &EvalConfig) -> Result<Vec<nalgebra::Isometry3<f64>>, EvalError> {
        let sigma = uniform_sigma(config.profile.survey.anchor_tolerance_m);
        let corner_sigma = PipelineConfig::default().corner_sigma_px;
        Ok(crate::registration::registration_spread(
            &self.calibration.camera,
            &self.observations,
            sigma,
            corner_sigma,
            crate::registration::SPREAD_SAMPLES,
            config.seed ^ 0x5E1F_5A3D_0000_0003,
        )?)
    }

    /// The arena as it is with the robots at `poses` (in robot order): their markers at their
    /// true heights, their prints at their true tilts.
    fn scene(&mut self, poses: &[Pose2]) -> Result<Scene, EvalError> {
        let placed: Vec<(RobotMarker, Pose2)> = self.true_robots.iter().copied().zip(poses.iter().copied()).collect();
        let mut scene = self.true_arena.scene(&self.detector, &mut self.printer, &placed)?;
        for (robot, slope) in scene.robots.iter_mut().zip(&self.slopes) {
            robot.top_slope = *slope;
        }
        Ok(scene)
    }
}

fn set_up(config: &EvalConfig, rng: &mut SplitMix) -> Result<SetUp, EvalError> {
    let profile = &config.profile;
    let lens = TrueLens { camera: config.rig.camera(), extra: profile.lens };
    let renderer = Renderer::with_lens(lens, config.rig.map_from_camera());
    let board = calibration_board();
    let views = calibration_views(&renderer, &board, config.calibration_views, profile, rng)?;
    let calibration = calibrate_charuco(&views, &board)?;
    let mut detector = MarkerDetector::new(&config.family, &config.detector)?;
    let arena = ArenaSpec::default_arena(FIRST_ANCHOR_ID);
    let robots: Vec<RobotMarker> = (1..=config.robots as u32)
        .map(|id| RobotMarker {
            robot_id: id,
            marker_id: id,
            size_m: config.marker_size_m,
            height_m: config.marker_height_m,
            robot_from_marker: [0.0; 3],
        })
        .collect();
    // The survey's errors from their own stream: the views, poses and noise stay those of
    // the same seed under every profile.
    let survey = SurveyErrors::draw(Some(profile), &arena.anchors, &robots, config.seed ^ 0x5EED_0F5E_2BE1_0001);
    let true_arena = ArenaSpec { anchors: survey.anchors, ..arena.clone() };
    let (true_robots, slopes) = (survey.robots, survey.slopes);
    let mut printer = MarkerPrinter::default();
    let empty = true_arena.scene(&detector, &mut printer, &[])?;
    let mut observations = Vec::new();
    for _ in 0..3 {
        let Some(image) = still_frame(&renderer, &empty, profile, rng.next_u64())? else { continue };
        for detection in detector.detect(&image)? {
            if let Some(anchor) = arena.anchors.iter().find(|a| a.id == detection.id) {
                observations.push((*anchor, detector.canonical_corners(&detection)));
            }
        }
    }
    let registration = register(&calibration.camera, &observations)?;
    Ok(SetUp {
        renderer,
        calibration,
        registration,
        observations,
        detector,
        arena,
        true_arena,
        printer,
        robots,
        true_robots,
        slopes,
    })
}

/// A robot's motion over a frame: its pose at the first row's start and its velocity.
#[derive(Debug, Clone, Copy)]
struct Motion {
    start: Pose2,
    vx: f64,
    vy: f64,
    omega: f64,
}

impl Motion {
    fn at(&self, t: f64) -> Pose2 {
        Pose2::new(
            self.start.x + self.vx * t,
            self.start.y + self.vy * t,
            wrap_angle(self.start.theta + self.omega * t),
        )
    }
}

/// The scene of `base` (built at the motions' start) with each robot moved to its pose at `t`.
fn scene_at(base: &Scene, motions: &[Motion], t: f64) -> Scene {
    let mut scene = base.clone();
    for (robot, motion) in scene.robots.iter_mut().zip(motions) {
        robot.pose = motion.at(t);
    }
    scene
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
    let mut setup = set_up(config, &mut rng)?;
    let (calibration, registration) = (setup.calibration.clone(), setup.registration.clone());
    let (arena, robots) = (setup.arena.clone(), setup.robots.clone());
    let camera = calibration.camera;
    let profile = &config.profile;
    // The seed team's map, fitted to the anchors' centres (pixel → floor).
    let linear = {
        let centres: Vec<nalgebra::Vector2<f64>> =
            setup.observations.iter().map(|(_, c)| c.iter().sum::<nalgebra::Vector2<f64>>() / 4.0).collect();
        let world: Vec<nalgebra::Vector2<f64>> =
            setup.observations.iter().map(|(a, _)| nalgebra::Vector2::new(a.pose[0], a.pose[1])).collect();
        LinearMap::fit(&centres, &world)
    };
    let true_position = config.rig.map_from_camera().translation.vector;
    let registration_position_err_mm = (registration.map_from_camera.translation.vector - true_position).norm() * 1e3;

    // Robots at random poses, the whole pipeline per frame.
    let pipeline_config = PipelineConfig {
        ignore_height: config.ignore_height,
        // Every frame is a new random placement: no gate.
        gate: GateConfig { max_speed_m_s: f64::INFINITY, max_turn_rad_s: f64::INFINITY, ..GateConfig::default() },
        shutter: config.service_shutter.unwrap_or(profile.shutter),
        height_sigma_m: uniform_sigma(profile.survey.marker_height_tolerance_m),
        // Nor a track to difference a velocity from: it is told below, or not at all.
        velocity_max_gap_s: 0.0,
        calibration_sigma_px: calibration.rms_px,
        ..PipelineConfig::default()
    };
    let eval_detector = MarkerDetector::new(&config.family, &config.detector)?;
    let mut pipeline =
        FramePipeline::new(eval_detector, camera, registration.map_from_camera, &robots, pipeline_config)
            .with_registration_spread(setup.registration_spread(config)?);
    let (mut position_errors, mut heading_errors, mut times, mut render_times, mut nees) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut nees3, mut nees_heading) = (Vec::new(), Vec::new());
    let (mut heading_sq, mut claimed): (Vec<f64>, Vec<[f64; 4]>) = (Vec::new(), Vec::new());
    let mut heading_by_robot: HashMap<u32, Vec<f64>> = HashMap::new();
    let mut modes: Vec<[f64; 4]> = Vec::new();
    // Per sighting: the corners' common offset from the truth's projection, and what each
    // corner has of its own (variances per axis, px²).
    let (mut corner_common, mut corner_own) = (Vec::new(), Vec::new());
    let (mut expected, mut corrupt_frames, mut undecodable) = (0, 0, 0);
    let (mut expected_intact, mut detected_intact) = (0, 0);
    let mut misread = 0;
    let known: Vec<u32> = robots.iter().map(|r| r.marker_id).chain(arena.anchors.iter().map(|a| a.id)).collect();
    let rows = camera.height as usize;
    // The motions from their own stream, so still and moving runs place the robots alike.
    let mut rng_motion = SplitMix::new(config.seed ^ 0x0A7E_5EED_0000_0002);
    let mut rng_velocity = SplitMix::new(config.seed ^ 0x0A7E_5EED_0000_0004);
    for index in 0..config.frames {
        progress(index, config.frames);
        let poses = arena.random_poses(config.robots, &mut rng);
        let motions: Vec<Motion> = poses
            .iter()
            .map(|&start| {
                let direction = rng_motion.range(-std::f64::consts::PI, std::f64::consts::PI);
                let omega = rng_motion.range(-1.0, 1.0) * config.speed_m_s / 0.3;
                Motion { start, vx: config.speed_m_s * direction.cos(), vy: config.speed_m_s * direction.sin(), omega }
            })
            .collect();
        let base = setup.scene(&poses)?;
        let started = Instant::now();
        let frame = camera_frame(&setup.renderer, &|t| scene_at(&base, &motions, t), profile, rng.next_u64())?;
        render_times.push(started.elapsed().as_secs_f64() * 1e3);
        let Some((image, corrupt)) = frame else {
            undecodable += 1;
            continue;
        };
        corrupt_frames += usize::from(corrupt);
        expected += poses.len();
        if !corrupt {
            expected_intact += poses.len();
        }
        let frame_stamp = Stamp::from_millis(index as u64 * (FRAME_PERIOD_S * 1e3).round() as u64);
        let started = Instant::now();
        let detections = pipeline.detector_mut().detect(&image)?;
        // (robot, pose, seconds after the frame's start it is stamped at, covariance, corners)
        type Found = (u32, Pose2, f64, Option<nalgebra::Matrix3<f64>>, [nalgebra::Vector2<f64>; 4]);
        // Per fix of ours: the corner σ it claimed (px) and its heading variance's parts.
        let mut claims: HashMap<u32, [f64; 4]> = HashMap::new();
        // Each marker's velocity as a track differencing fixes a frame apart knows it: the
        // truth's, off by an error drawn from the covariance such a track claims (the robot's
        // acceleration over half a frame; the fixes' own noise is far smaller).
        let velocity_covariance = differenced_velocity_covariance(FRAME_PERIOD_S, &nalgebra::Matrix3::zeros());
        let velocities: HashMap<u32, MarkerVelocity> = robots
            .iter()
            .filter(|_| config.velocity_known)
            .zip(&motions)
            .map(|(robot, motion)| {
                let [x, y, _] = robot.robot_from_marker;
                let (s, c) = motion.start.theta.sin_cos();
                let lever = nalgebra::Vector2::new(c * x - s * y, s * x + c * y);
                let velocity = nalgebra::Vector2::new(motion.vx, motion.vy)
                    + nalgebra::Vector2::new(-lever.y, lever.x) * motion.omega;
                let error = nalgebra::Vector3::new(
                    rng_velocity.normal() * velocity_covariance[(0, 0)].sqrt(),
                    rng_velocity.normal() * velocity_covariance[(1, 1)].sqrt(),
                    rng_velocity.normal() * velocity_covariance[(2, 2)].sqrt(),
                );
                let told = MarkerVelocity {
                    velocity_m_s: velocity + error.xy(),
                    omega_rad_s: motion.omega + error.z,
                    covariance: velocity_covariance,
                };
                (robot.robot_id, told)
            })
            .collect();
        let found: Vec<Found> = match config.method {
            EvalMethod::Plane => pipeline
                .observe_with_velocities(&detections, frame_stamp, &velocities)
                .iter()
                .map(|o| {
                    let corners = o.fit.covariance - o.fit.motion_covariance;
                    let spread: f64 =
                        crate::planar::canonical_corners(config.marker_size_m).iter().map(|m| m.norm_squared()).sum();
                    claims.insert(
                        o.robot_id,
                        [
                            (corners[(2, 2)] * spread).sqrt() / o.fit.metres_per_px,
                            corners[(2, 2)],
                            o.fit.motion_covariance[(2, 2)],
                            o.covariance[(2, 2)] - o.fit.covariance[(2, 2)],
                        ],
                    );
                    (o.robot_id, o.pose, o.stamp.seconds_since(frame_stamp), Some(o.covariance), o.corners_px)
                })
                .collect(),
            EvalMethod::Pnp | EvalMethod::Linear => detections
                .iter()
                .filter(|d| robots.iter().any(|r| r.marker_id == d.id))
                .filter_map(|d| {
                    let corners = setup.detector.canonical_corners(d);
                    let pose = match config.method {
                        EvalMethod::Linear => linear.as_ref().map(|map| map.marker_pose(&corners)),
                        _ => {
                            pnp_marker_pose(&camera, &registration.map_from_camera, &corners, config.marker_size_m).ok()
                        }
                    };
                    let row = corners.iter().map(|c| c.y).sum::<f64>() / 4.0;
                    let shutter = config.service_shutter.unwrap_or(profile.shutter);
                    pose.map(|p| (d.id, p, shutter.row_mid_s(row.max(0.0), rows), None, corners))
                })
                .collect(),
        };
        times.push(started.elapsed().as_secs_f64() * 1e3);
        misread += detections.iter().filter(|d| !known.contains(&d.id)).count() as u64;
        for (robot_id, pose, at_s, covariance, corners) in &found {
            let Some(i) = robots.iter().position(|r| r.robot_id == *robot_id) else { continue };
            let truth = motions[i].at(*at_s);
            if let Some(true_corners) = setup.true_corners_px(i, &truth, config) {
                let offsets: Vec<nalgebra::Vector2<f64>> =
                    corners.iter().zip(&true_corners).map(|(d, t)| d - t).collect();
                let common = offsets.iter().sum::<nalgebra::Vector2<f64>>() / 4.0;
                corner_common.push(common);
                corner_own.push(offsets.iter().map(|o| (o - common).norm_squared()).sum::<f64>() / 6.0);
                modes.push(corner_modes(&offsets, &true_corners));
            }
            let error =
                nalgebra::Vector3::new(pose.x - truth.x, pose.y - truth.y, wrap_angle(pose.theta - truth.theta));
            position_errors.push(error.xy().norm() * 1e3);
            detected_intact += usize::from(!corrupt);
            heading_errors.push(error.z.abs().to_degrees());
            heading_sq.push(error.z * error.z);
            heading_by_robot.entry(*robot_id).or_default().push(error.z);
            if let Some(claim) = claims.get(robot_id) {
                claimed.push(*claim);
            }
            if let Some(covariance) = covariance {
                let sigma = ((covariance[(0, 0)] + covariance[(1, 1)]) / 2.0).sqrt();
                nees.push((error.xy().norm() / sigma).powi(2) / 2.0);
                if let Some(inverse) = covariance.try_inverse() {
                    nees3.push((error.transpose() * inverse * error)[(0, 0)]);
                    nees_heading.push(error.z * error.z / covariance[(2, 2)]);
                }
            }
        }
    }
    for v in [&mut position_errors, &mut heading_errors, &mut times, &mut render_times] {
        v.sort_by(f64::total_cmp);
    }
    let mean = |v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
    // Baselines report no covariance: no NEES (null in the JSON).
    let nees_rms = mean(&nees).sqrt();
    Ok(EvalReport {
        family: config.family.to_string(),
        method: format!("{:?}", config.method).to_lowercase(),
        profile: profile.name.clone(),
        speed_m_s: config.speed_m_s,
        frames: config.frames,
        frames_corrupt: corrupt_frames,
        frames_undecodable: undecodable,
        position_err_mm_median: percentile(&position_errors, 0.5),
        position_err_mm_p99: percentile(&position_errors, 0.99),
        position_err_mm_max: position_errors.last().copied().unwrap_or(f64::NAN),
        heading_err_deg_median: percentile(&heading_errors, 0.5),
        heading_err_deg_p99: percentile(&heading_errors, 0.99),
        ms_per_frame_median: percentile(&times, 0.5),
        detected: position_errors.len(),
        expected,
        detected_intact,
        expected_intact,
        misread,
        position_nees_rms: nees_rms,
        nees_mean: mean(&nees3),
        nees_bounds: chi_square_mean_bounds(3.0, nees3.len()),
        nees_heading_mean: mean(&nees_heading),
        heading_err_deg_rms: mean(&heading_sq).sqrt().to_degrees(),
        heading_bias_deg_rms: mean(&heading_by_robot.values().map(|e| mean(e).powi(2)).collect::<Vec<_>>())
            .sqrt()
            .to_degrees(),
        heading_claim_deg_rms: {
            let part = |k: usize| mean(&claimed.iter().map(|c| c[k]).collect::<Vec<_>>()).sqrt().to_degrees();
            HeadingClaim { corners: part(1), motion: part(2), set_up: part(3) }
        },
        corner_across_ratio: {
            let ratios: Vec<f64> =
                robots.iter().filter_map(|r| pipeline.corner_lean(r.robot_id).and_then(|l| l.across_ratio())).collect();
            (!ratios.is_empty()).then(|| mean(&ratios))
        },
        corner_sigma_claimed_px_rms: mean(&claimed.iter().map(|c| c[0] * c[0]).collect::<Vec<_>>()).sqrt(),
        corner_common_px_rms: {
            // About the offset all sightings share (a detector's pixel convention, which the
            // registration on the same detector's anchors absorbs).
            if corner_common.is_empty() {
                f64::NAN
            } else {
                let n = corner_common.len() as f64;
                let shared = corner_common.iter().sum::<nalgebra::Vector2<f64>>() / n;
                (corner_common.iter().map(|c| (c - shared).norm_squared()).sum::<f64>() / (2.0 * n)).sqrt()
            }
        },
        corner_own_px_rms: mean(&corner_own).sqrt(),
        corner_modes_px_rms: {
            let part = |k: usize| mean(&modes.iter().map(|m| m[k]).collect::<Vec<_>>()).sqrt();
            CornerModes { rotation: part(0), scale: part(1), stretch: part(2), projective: part(3) }
        },
        calibration_rms_px: calibration.rms_px,
        calibration_focal_err: (camera.fx - true_camera.fx) / true_camera.fx,
        calibration_model_err_px: model_error_px(setup.renderer.lens(), &camera),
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
    /// Robot markers in the frames that reached the service decoded.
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
/// service's own work: decoding the frame as the camera sent it, then detection and poses
/// (frames are rendered and compressed before the clock starts).
pub fn evaluate_tracking(
    config: &EvalConfig,
    tracking: crate::tracker::TrackerConfig,
    speed_m_s: f64,
) -> Result<TrackingReport, EvalError> {
    use crate::service::GroundTruthService;
    use swarm_protocols::Stamp;

    let mut rng = SplitMix::new(config.seed);
    let mut setup = set_up(config, &mut rng)?;
    let (calibration, registration, arena, robots) =
        (setup.calibration.clone(), setup.registration.clone(), setup.arena.clone(), setup.robots.clone());
    let camera = calibration.camera;
    let profile = &config.profile;
    let pipeline = FramePipeline::new(
        MarkerDetector::new(&config.family, &config.detector)?,
        camera,
        registration.map_from_camera,
        &robots,
        PipelineConfig {
            ignore_height: config.ignore_height,
            shutter: config.service_shutter.unwrap_or(profile.shutter),
            height_sigma_m: uniform_sigma(profile.survey.marker_height_tolerance_m),
            calibration_sigma_px: calibration.rms_px,
            ..PipelineConfig::default()
        },
    )
    .with_ignored_ids(arena.anchors.iter().map(|a| a.id))
    .with_registration_spread(setup.registration_spread(config)?);
    let mut service = GroundTruthService::new(pipeline, tracking, 0, 1);
    let (mut times, mut errors) = (Vec::new(), Vec::new());
    let mut expected = 0;
    for index in 0..config.frames {
        let t = index as f64 / 30.0;
        let poses: Vec<Pose2> = (0..robots.len()).map(|i| circling_pose(i, t, speed_m_s)).collect();
        let base = setup.scene(&poses)?;
        let scene_at = |tau: f64| {
            let mut scene = base.clone();
            for (i, robot) in scene.robots.iter_mut().enumerate() {
                robot.pose = circling_pose(i, t + tau, speed_m_s);
            }
            scene
        };
        let seed = rng.next_u64();
        let sent = Transmitted::send(sensor_frame(&setup.renderer, &scene_at, profile, seed), profile, seed)?;
        let started = Instant::now();
        let Some(image) = sent.receive() else {
            times.push(started.elapsed().as_secs_f64() * 1e3);
            continue;
        };
        expected += poses.len();
        let messages = service.on_frame(&image, Stamp((t * 1e9) as u64))?;
        times.push(started.elapsed().as_secs_f64() * 1e3);
        for m in &messages {
            if let Some(i) = robots.iter().position(|r| r.robot_id == m.robot_id.0) {
                let truth = circling_pose(i, m.stamp.as_secs_f64(), speed_m_s);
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn corner_modes_split_a_turn_a_growth_and_independent_noise() {
        let truth =
            [Vector2::new(10.0, 10.0), Vector2::new(30.0, 12.0), Vector2::new(28.0, 32.0), Vector2::new(8.0, 30.0)];
        let centre = truth.iter().sum::<Vector2<f64>>() / 4.0;
        let turned: Vec<Vector2<f64>> =
            truth.iter().map(|t| Vector2::new(-(t - centre).y, (t - centre).x) * 0.01).collect();
        let [rotation, scale, stretch, projective] = corner_modes(&turned, &truth);
        assert!(rotation > 0.0 && scale < 1e-12 && stretch < 1e-12 && projective < 1e-12);
        let grown: Vec<Vector2<f64>> = truth.iter().map(|t| (t - centre) * 0.01 + Vector2::new(0.3, -0.2)).collect();
        let [rotation, scale, stretch, projective] = corner_modes(&grown, &truth);
        assert!(scale > 0.0 && rotation < 1e-12 && stretch < 1e-12 && projective < 1e-12);
        // Independent noise of σ 0.1 px: every mode near 0.1 px.
        let mut rng = SplitMix::new(5);
        let mut sums = [0.0; 4];
        let draws = 4000;
        for _ in 0..draws {
            let noise: Vec<Vector2<f64>> = (0..4).map(|_| Vector2::new(rng.normal(), rng.normal()) * 0.1).collect();
            for (s, m) in sums.iter_mut().zip(corner_modes(&noise, &truth)) {
                *s += m / draws as f64;
            }
        }
        for s in sums {
            assert!((s.sqrt() - 0.1).abs() < 0.005, "{sums:?}");
        }
    }
}

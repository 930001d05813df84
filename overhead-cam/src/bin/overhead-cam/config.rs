//! The service's TOML configuration (config/overhead-cam.example.toml documents every key).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use overhead_cam::detect::DetectorConfig;
use overhead_cam::effects::Effects;
use overhead_cam::gate::GateConfig;
use overhead_cam::pipeline::{PipelineConfig, RobotMarker};
use overhead_cam::registration::Anchor;
use overhead_cam::rig::RigSpec;
use overhead_cam::tracker::TrackerConfig;
use serde::Deserialize;

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceFile {
    /// Swarm name in every key.
    #[serde(default = "default_swarm")]
    pub swarm: String,
    /// This camera's id in the messages.
    #[serde(default)]
    pub camera_id: u32,
    /// The markers' family (tag36h11, aruco:DICT_6X6_250, aruco:FILE.yml).
    #[serde(default = "default_family")]
    pub family: String,
    /// OpenCV YAML calibration, relative to this file.
    pub calibration: PathBuf,
    /// Frames per second of folder and sim sources (cameras and videos set their own).
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// Corner noise the covariance assumes until each robot's own fits have measured it,
    /// pixels (the registration's spread assumes it too).
    #[serde(default = "default_corner_sigma")]
    pub corner_sigma_px: f64,
    /// The least corner noise a fix claims however well its corners agree, pixels.
    #[serde(default = "default_corner_sigma_floor")]
    pub corner_sigma_floor_px: f64,
    /// How far the calibrated lens model may put a marker, pixels (σ per axis): the
    /// calibration's reprojection RMS (`avg_reprojection_error` in its file).
    #[serde(default = "default_calibration_sigma")]
    pub calibration_sigma_px: f64,
    /// The camera's exposure and rolling-shutter readout (`[shutter]`: each marker's fix is
    /// stamped at its rows' mid-exposure); missing: a global shutter exposing for an instant.
    #[serde(default)]
    pub shutter: overhead_cam::shutter::Shutter,
    /// When the source stamps a frame (`[timing]`): the service takes its first row's start of
    /// exposure to be the stamp less `stamp_delay_s`.
    #[serde(default)]
    pub timing: overhead_cam::service::StampTiming,
    /// How well the anchors' positions were surveyed, σ per axis in metres (the fixes'
    /// covariance takes the registration error it allows).
    #[serde(default = "default_anchor_sigma")]
    pub anchor_sigma_m: f64,
    /// How well the robots' marker heights were measured, σ in metres.
    #[serde(default = "default_height_sigma")]
    pub height_sigma_m: f64,
    /// Frames with anchors used for registration at start.
    #[serde(default = "default_registration_frames")]
    pub registration_frames: usize,
    /// Detector parameters.
    #[serde(default)]
    pub detector: DetectorConfig,
    /// Search windows and full-frame searches.
    #[serde(default)]
    pub tracking: TrackerConfig,
    /// Per-robot plausibility gate.
    #[serde(default)]
    pub gate: GateFile,
    /// Anchors on the floor at surveyed places.
    #[serde(default)]
    pub anchors: Vec<Anchor>,
    /// The robots' markers.
    #[serde(default)]
    pub robots: Vec<RobotMarker>,
    /// The simulated camera of `--source sim`.
    #[serde(default)]
    pub sim: SimFile,
}

/// `[gate]`.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateFile {
    /// Top speed of any robot, m/s.
    pub max_speed_m_s: f64,
    /// Top turn rate, rad/s.
    pub max_turn_rad_s: f64,
    /// Noise slack, metres.
    pub slack_m: f64,
    /// Noise slack, radians.
    pub slack_rad: f64,
    /// A refused place that holds this long is accepted (a robot carried elsewhere), seconds.
    pub reacquire_after_s: f64,
}

impl Default for GateFile {
    fn default() -> Self {
        let d = GateConfig::default();
        GateFile {
            max_speed_m_s: d.max_speed_m_s,
            max_turn_rad_s: d.max_turn_rad_s,
            slack_m: d.slack_m,
            slack_rad: d.slack_rad,
            reacquire_after_s: d.reacquire_after_s,
        }
    }
}

/// `[sim]`: the simulated camera (its true lens and pose; the service still uses the
/// calibration file and registers from the anchors like with a real camera).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimFile {
    /// `[sim.camera]`: resolution, lens, height, tilt.
    pub camera: RigSpec,
    /// `[sim.effects]`: blur, noise, uneven light.
    pub effects: Effects,
    /// Robot body radius, metres.
    pub robot_radius_m: f64,
    /// Arena floor (min x, min y, max x, max y), metres.
    pub arena: [f64; 4],
    /// Noise seed.
    pub seed: u64,
    /// A camera profile (ideal, datasheet, harsh or a file): the true lens beyond the rig's
    /// model, the shutter, light, noise, compression, the driver's stamps and arrival, and the
    /// survey's errors in the rendered arena replace `[sim.effects]`. Missing: an ideal camera
    /// with `[sim.effects]`, each frame stamped with the poses it shows.
    pub profile: Option<String>,
}

impl Default for SimFile {
    fn default() -> Self {
        SimFile {
            camera: RigSpec::OVERHEAD,
            effects: Effects::OVERHEAD,
            robot_radius_m: 0.1,
            arena: [-1.05, -0.7, 1.05, 0.7],
            seed: 1,
            profile: None,
        }
    }
}

fn default_swarm() -> String {
    "swarm".into()
}
fn default_family() -> String {
    "tag36h11".into()
}
fn default_rate() -> f64 {
    30.0
}
fn default_corner_sigma() -> f64 {
    0.15
}
/// A ChArUco calibration's usual reprojection RMS.
fn default_calibration_sigma() -> f64 {
    0.1
}
fn default_corner_sigma_floor() -> f64 {
    PipelineConfig::default().corner_sigma_floor_px
}
/// A tape-measured survey of ±2 mm, as a uniform error's σ.
fn default_anchor_sigma() -> f64 {
    0.0012
}
/// A height measured with a ruler to ±3 mm, as a uniform error's σ.
fn default_height_sigma() -> f64 {
    0.0017
}
fn default_registration_frames() -> usize {
    3
}

impl ServiceFile {
    /// Reads and checks a file; the calibration path becomes relative to the file's folder.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut file: ServiceFile = toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        if file.calibration.is_relative() {
            file.calibration = path.parent().unwrap_or(Path::new(".")).join(&file.calibration);
        }
        // A profile file named relative to this file, like the calibration (built-in names stay).
        if let Some(profile) = &file.sim.profile {
            let beside = path.parent().unwrap_or(Path::new(".")).join(profile);
            if Path::new(profile).is_relative() && beside.is_file() {
                file.sim.profile = Some(beside.display().to_string());
            }
        }
        file.check().with_context(|| format!("checking {}", path.display()))?;
        Ok(file)
    }

    fn check(&self) -> Result<()> {
        for (key, value) in [("anchor_sigma_m", self.anchor_sigma_m), ("height_sigma_m", self.height_sigma_m)] {
            if !(value.is_finite() && (0.0..=0.1).contains(&value)) {
                bail!("{key} = {value}: expected 0 to 0.1 m");
            }
        }
        if !self.timing.is_valid() {
            bail!("[timing] stamp_delay_s must be in [0, 1] s and stamp_sigma_s in [0, 0.1] s, got {:?}", self.timing);
        }
        if let Some(profile) = &self.sim.profile {
            overhead_cam::profile::CameraProfile::load(profile)
                .with_context(|| format!("[sim] profile {profile:?}"))?;
        }
        if !self.shutter.is_valid() {
            bail!("[shutter] exposure_s and readout_s must be finite and not negative, got {:?}", self.shutter);
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 240.0) {
            bail!("rate_hz must be in (0, 240], got {}", self.rate_hz);
        }
        if !(self.corner_sigma_px.is_finite() && self.corner_sigma_px > 0.0) {
            bail!("corner_sigma_px must be positive, got {}", self.corner_sigma_px);
        }
        if !(self.calibration_sigma_px.is_finite() && self.calibration_sigma_px >= 0.0) {
            bail!("calibration_sigma_px must be finite and not negative, got {}", self.calibration_sigma_px);
        }
        if !(self.corner_sigma_floor_px.is_finite() && self.corner_sigma_floor_px > 0.0) {
            bail!("corner_sigma_floor_px must be positive, got {}", self.corner_sigma_floor_px);
        }
        if self.robots.is_empty() {
            bail!("no [[robots]]: the service has nobody to report");
        }
        for r in &self.robots {
            let values = [r.size_m, r.height_m, r.robot_from_marker[0], r.robot_from_marker[1], r.robot_from_marker[2]];
            if values.iter().any(|v| !v.is_finite()) || r.size_m <= 0.0 || r.height_m < 0.0 {
                bail!("robot {}: size_m must be positive, height_m ≥ 0 and every value finite", r.robot_id);
            }
            if self.robots.iter().filter(|o| o.marker_id == r.marker_id || o.robot_id == r.robot_id).count() > 1 {
                bail!("robot {} / marker {} appears twice in [[robots]]", r.robot_id, r.marker_id);
            }
            if self.anchors.iter().any(|a| a.id == r.marker_id) {
                bail!("marker {} is both a robot's and an anchor's", r.marker_id);
            }
        }
        for a in &self.anchors {
            if a.pose.iter().chain([a.size_m, a.height_m].iter()).any(|v| !v.is_finite()) || a.size_m <= 0.0 {
                bail!("anchor {}: pose and size must be finite, size positive", a.id);
            }
        }
        if self.anchors.len() < 2 {
            bail!(
                "{} [[anchors]]: registration needs at least 2 (4 spread over the arena are better)",
                self.anchors.len()
            );
        }
        let g = &self.gate;
        if [g.max_speed_m_s, g.max_turn_rad_s, g.slack_m, g.slack_rad, g.reacquire_after_s]
            .iter()
            .any(|v| !(v.is_finite() && *v >= 0.0))
        {
            bail!("[gate] values must be finite and non-negative");
        }
        if self.tracking.full_search_every == 0 || self.tracking.lost_search_every == 0 {
            bail!("[tracking] full_search_every and lost_search_every must be at least 1");
        }
        Ok(())
    }

    pub fn gate(&self) -> GateConfig {
        let g = &self.gate;
        GateConfig {
            max_speed_m_s: g.max_speed_m_s,
            max_turn_rad_s: g.max_turn_rad_s,
            slack_m: g.slack_m,
            slack_rad: g.slack_rad,
            reacquire_after_s: g.reacquire_after_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_and_the_deployment_configs_load() {
        for file in ["../config/overhead-cam.example.toml", "../deploy/camera.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
            let config = ServiceFile::load(&path).unwrap_or_else(|e| panic!("{file}: {e:#}"));
            assert!(config.anchors.len() >= 2 && !config.robots.is_empty(), "{file}");
        }
    }
}

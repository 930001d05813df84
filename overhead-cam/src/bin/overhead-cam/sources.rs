//! Frame sources: a V4L2 camera, a video file, a folder of images, and the simulator (frames
//! rendered from the true poses `swarm-sim serve` publishes). Each runs on its own thread and
//! hands frames with their capture stamp to the processing thread through a one-frame slot:
//! a frame that arrives while the previous one is still being processed replaces nothing and
//! is counted as dropped, so the service always works on the newest frame.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use opencv::prelude::*;
use opencv::videoio;
use overhead_cam::image::GrayImage;
use swarm_protocols::{Stamp, TruePoses};

/// Where frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceSpec {
    /// A V4L2 device (`camera:/dev/video0` or `camera:0`).
    Camera(String),
    /// A video file, replayed in real time (`video:FILE`).
    Video(PathBuf),
    /// A folder of images in name order at the configured rate (`folder:DIR`).
    Folder(PathBuf),
    /// Frames rendered from the simulator's true poses (`sim`).
    Sim,
}

impl FromStr for SourceSpec {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text.split_once(':') {
            _ if text == "sim" => Ok(SourceSpec::Sim),
            Some(("camera", device)) if !device.is_empty() => Ok(SourceSpec::Camera(device.to_owned())),
            Some(("video", file)) if !file.is_empty() => Ok(SourceSpec::Video(file.into())),
            Some(("folder", dir)) if !dir.is_empty() => Ok(SourceSpec::Folder(dir.into())),
            _ => Err(format!("{text}: expected sim, camera:/dev/videoN, video:FILE or folder:DIR")),
        }
    }
}

/// A frame and when it was captured.
pub struct Frame {
    pub image: GrayImage,
    pub stamp: Stamp,
}

/// Counters every source shares with the service.
#[derive(Default)]
pub struct SourceCounters {
    /// Frames the source produced.
    pub produced: AtomicU64,
    /// Frames dropped because the previous one was still being processed.
    pub dropped_busy: AtomicU64,
}

/// The producing end of the one-frame slot.
pub struct FrameSink {
    tx: SyncSender<Frame>,
    counters: Arc<SourceCounters>,
}

impl FrameSink {
    /// A slot: the sink for a source, the receiver for the processing thread.
    pub fn slot(counters: Arc<SourceCounters>) -> (FrameSink, Receiver<Frame>) {
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        (FrameSink { tx, counters }, rx)
    }

    /// Offers a frame; `false` once the processing side has gone.
    pub fn offer(&self, frame: Frame) -> bool {
        self.counters.produced.fetch_add(1, Ordering::Relaxed);
        match self.tx.try_send(frame) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                self.counters.dropped_busy.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(TrySendError::Disconnected(_)) => false,
        }
    }
}

fn gray(mat: &opencv::core::Mat) -> Result<GrayImage> {
    let mut grey = opencv::core::Mat::default();
    let source = if mat.channels() == 1 {
        mat.clone()
    } else {
        opencv::imgproc::cvt_color_def(mat, &mut grey, opencv::imgproc::COLOR_BGR2GRAY)?;
        grey
    };
    Ok(overhead_cam::cv::gray_from_mat(&source)?)
}

fn monotonic_ns() -> i128 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
}

/// Opens a camera and streams it until `stop`. The capture stamp is the driver's buffer time
/// (V4L2 stamps buffers on the monotonic clock) moved to the wall clock.
pub fn camera(device: &str, sink: FrameSink, stop: Arc<AtomicBool>) -> Result<()> {
    let mut capture = match device.parse::<i32>() {
        Ok(index) => videoio::VideoCapture::new(index, videoio::CAP_V4L2)?,
        Err(_) => videoio::VideoCapture::from_file(device, videoio::CAP_V4L2)?,
    };
    if !capture.is_opened()? {
        bail!("cannot open camera {device} (V4L2)");
    }
    // One buffer: the frame we read is the newest, not one that waited in the driver's queue.
    capture.set(videoio::CAP_PROP_BUFFERSIZE, 1.0)?;
    tracing::info!(
        "camera {device}: {}×{} at {} frames/s",
        capture.get(videoio::CAP_PROP_FRAME_WIDTH)?,
        capture.get(videoio::CAP_PROP_FRAME_HEIGHT)?,
        capture.get(videoio::CAP_PROP_FPS)?
    );
    let mut mat = opencv::core::Mat::default();
    while !stop.load(Ordering::Relaxed) {
        if !capture.read(&mut mat)? || mat.empty() {
            bail!("camera {device} stopped delivering frames");
        }
        let wall = Stamp::now_wall_clock();
        let driver_ms = capture.get(videoio::CAP_PROP_POS_MSEC)?;
        let age_ns = monotonic_ns() - (driver_ms * 1e6) as i128;
        // A driver stamp more than a second off is not a monotonic buffer time: use arrival.
        let stamp =
            if (0..1_000_000_000).contains(&age_ns) { Stamp(wall.0.saturating_sub(age_ns as u64)) } else { wall };
        if !sink.offer(Frame { image: gray(&mat)?, stamp }) {
            break;
        }
    }
    Ok(())
}

/// Replays a video file in real time; stamps are the wall clock at start plus the frame's time.
pub fn video(path: &Path, sink: FrameSink, stop: Arc<AtomicBool>) -> Result<()> {
    let mut capture = videoio::VideoCapture::from_file(path.as_os_str(), videoio::CAP_ANY)?;
    if !capture.is_opened()? {
        bail!("cannot open video {}", path.display());
    }
    let started = Instant::now();
    let start_stamp = Stamp::now_wall_clock();
    let mut mat = opencv::core::Mat::default();
    while !stop.load(Ordering::Relaxed) {
        if !capture.read(&mut mat)? || mat.empty() {
            tracing::info!("video {}: end of file", path.display());
            break;
        }
        let at = Duration::from_secs_f64((capture.get(videoio::CAP_PROP_POS_MSEC)? / 1e3).max(0.0));
        if let Some(wait) = at.checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
        let frame = Frame { image: gray(&mat)?, stamp: Stamp(start_stamp.0 + at.as_nanos() as u64) };
        if !sink.offer(frame) {
            break;
        }
    }
    Ok(())
}

/// Plays a folder of images at `rate_hz`; stamps are the wall clock when each is played.
pub fn folder(dir: &Path, rate_hz: f64, sink: FrameSink, stop: Arc<AtomicBool>) -> Result<()> {
    let files = crate::calibrate::images_in(dir)?;
    if files.is_empty() {
        bail!("no images in {}", dir.display());
    }
    // Decode everything first so that playback runs at the rate asked for.
    let images = files
        .iter()
        .map(|f| overhead_cam::cv::read_gray(f).with_context(|| f.display().to_string()))
        .collect::<Result<Vec<_>>>()?;
    tracing::info!("folder {}: {} images at {rate_hz} frames/s", dir.display(), images.len());
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let started = Instant::now();
    for (i, image) in images.into_iter().enumerate() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if let Some(wait) = (period * i as u32).checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
        if !sink.offer(Frame { image, stamp: Stamp::now_wall_clock() }) {
            break;
        }
    }
    tracing::info!("folder {}: all images played", dir.display());
    Ok(())
}

/// Renders frames from the simulator's true poses at `rate_hz` of sim time; each frame carries
/// the stamp of the poses it shows.
pub fn sim(
    truths: Receiver<TruePoses>,
    rate_hz: f64,
    mut camera: overhead_cam::sim_camera::SimCamera,
    mut scene_of: impl FnMut(&TruePoses) -> overhead_cam::render::Scene,
    sink: FrameSink,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let period_ns = (1e9 / rate_hz) as u64;
    let mut next_ns = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let Ok(mut truth) = truths.recv_timeout(Duration::from_millis(200)) else { continue };
        // Catch up: the newest poses waiting.
        while let Ok(newer) = truths.try_recv() {
            truth = newer;
        }
        if truth.stamp.0.saturating_add(period_ns * 30) < next_ns {
            tracing::warn!("sim time went back to {:.3} s: a new simulator", truth.stamp.as_secs_f64());
            next_ns = 0;
        }
        if truth.stamp.0 < next_ns {
            continue;
        }
        next_ns = (truth.stamp.0 / period_ns + 1) * period_ns;
        let image = camera.frame(&scene_of(&truth));
        if !sink.offer(Frame { image, stamp: truth.stamp }) {
            break;
        }
    }
    Ok(())
}

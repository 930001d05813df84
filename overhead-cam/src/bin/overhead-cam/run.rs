//! `overhead-cam run`: the ground-truth service. A source thread delivers frames, the
//! processing thread registers the camera from the anchors and then turns every frame into
//! `GroundTruth`, and the async side publishes them on Zenoh and, for the sim source, feeds the
//! simulator's true poses to the renderer.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use overhead_cam::calibration::read_calibration;
use overhead_cam::detect::{FamilySpec, MarkerDetector};
use overhead_cam::lens::TrueLens;
use overhead_cam::pipeline::{FramePipeline, PipelineConfig};
use overhead_cam::profile::CameraProfile;
use overhead_cam::registration::register;
use overhead_cam::render::Scene;
use overhead_cam::rig::{ArenaSpec, MarkerPrinter};
use overhead_cam::service::GroundTruthService;
use overhead_cam::sim_camera::{SimCamera, SurveyErrors};
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::bus::zenoh_args::ZenohArgs;
use swarm_protocols::{
    decode_on_key, incarnation_at, Bus, GroundTruth, Received, SimMessage, Stamp, Subscriber, SwarmMessage, SwarmName,
    Topic,
};
use swarm_protocols::{Pose2, RobotId};
use tokio::sync::mpsc;

use crate::config::ServiceFile;
use crate::sources::{Frame, FrameSink, SourceCounters, SourceSpec};

/// Options of `run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// TOML configuration (see config/overhead-cam.example.toml).
    #[arg(long)]
    config: PathBuf,
    /// sim, camera:/dev/videoN, video:FILE or folder:DIR.
    #[arg(long, default_value = "sim")]
    source: SourceSpec,
    /// Swarm name (overrides the file's).
    #[arg(long)]
    swarm: Option<String>,
    /// Stop after this many seconds of wall time (default: until SIGINT or SIGTERM, or the end
    /// of a video or folder).
    #[arg(long)]
    duration_s: Option<f64>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// What the processing thread reports at the end.
#[derive(Debug, Default, serde::Serialize)]
struct Outcome {
    frames: u64,
    full_searches: u64,
    published: u64,
    unknown_id: u64,
    duplicate: u64,
    bad_fit: u64,
    gated: u64,
    processing_ms_mean: f64,
    registration_rms_px: f64,
    registration_anchors: usize,
}

pub fn run(args: RunArgs) -> Result<()> {
    let mut file = ServiceFile::load(&args.config)?;
    if let Some(swarm) = &args.swarm {
        file.swarm = swarm.clone();
    }
    if let Some(d) = args.duration_s {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration-s must be positive, got {d}");
        }
    }
    let swarm = SwarmName::new(&file.swarm).with_context(|| format!("swarm name {:?}", file.swarm))?;
    let family: FamilySpec = file.family.parse()?;
    let mut camera = read_calibration(&file.calibration)?;
    if args.source == SourceSpec::Sim && (camera.width, camera.height) == (0, 0) {
        camera.width = file.sim.camera.width;
        camera.height = file.sim.camera.height;
    }
    // Check the detector and the markers now, not on the processing thread.
    MarkerDetector::new(&family, &file.detector)?;
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    runtime.block_on(serve(args, file, swarm, family, camera))
}

async fn serve(
    args: RunArgs,
    file: ServiceFile,
    swarm: SwarmName,
    family: FamilySpec,
    camera: overhead_cam::camera::CameraModel,
) -> Result<()> {
    let bus = Arc::new(ZenohBus::open(&args.zenoh.to_config()).await.context("opening the Zenoh session")?);
    let stop = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(SourceCounters::default());
    let (sink, frames) = FrameSink::slot(counters.clone());

    // The source.
    let source_thread = {
        let stop = stop.clone();
        match args.source.clone() {
            SourceSpec::Camera(device) => std::thread::spawn(move || crate::sources::camera(&device, sink, stop)),
            SourceSpec::Video(path) => std::thread::spawn(move || crate::sources::video(&path, sink, stop)),
            SourceSpec::Folder(dir) => {
                let rate = file.rate_hz;
                std::thread::spawn(move || crate::sources::folder(&dir, rate, sink, stop))
            }
            SourceSpec::Sim => {
                let (truth_tx, truth_rx) = std::sync::mpsc::channel();
                let mut subscriber = bus.subscribe(&Topic::SimTruth.key(&swarm)).await?;
                let truth_swarm = swarm.clone();
                tokio::spawn(async move {
                    let mut malformed = 0u64;
                    while let Some(sample) = subscriber.recv().await {
                        match decode_on_key(&truth_swarm, &sample.key, &sample.payload) {
                            Ok((_, Received::Sim(SimMessage::TruePoses(t)))) => {
                                if truth_tx.send(t).is_err() {
                                    break;
                                }
                            }
                            Ok(_) => {}
                            Err(e) => {
                                malformed += 1;
                                tracing::warn!("dropped a malformed true-poses message ({malformed} so far): {e}");
                            }
                        }
                    }
                });
                let sim = file.sim.clone();
                let robots = file.robots.clone();
                let anchors = file.anchors.clone();
                let family = family.clone();
                let detector_config = file.detector.clone();
                let rate = file.rate_hz;
                std::thread::spawn(move || -> Result<()> {
                    let rig = sim.camera;
                    let profile = sim.profile.as_deref().map(CameraProfile::load).transpose()?;
                    let printer_detector = MarkerDetector::new(&family, &detector_config)?;
                    // The arena as it is: under a profile, anchors, marker heights and prints
                    // off the config's survey by its tolerances (the service never sees these).
                    let survey =
                        SurveyErrors::draw(profile.as_ref(), &anchors, &robots, sim.seed ^ 0x5EED_0F5E_2BE1_0002);
                    let arena =
                        ArenaSpec { bounds: sim.arena, anchors: survey.anchors, robot_radius_m: sim.robot_radius_m };
                    let true_robots = survey.robots;
                    let slopes = survey.slopes;
                    let mut printer = MarkerPrinter::default();
                    let static_scene = arena.scene(&printer_detector, &mut printer, &[])?;
                    let camera = match &profile {
                        Some(p) => SimCamera::with_profile(
                            TrueLens { camera: rig.camera(), extra: p.lens },
                            rig.map_from_camera(),
                            &static_scene,
                            p,
                            sim.seed,
                        ),
                        None => {
                            SimCamera::new(rig.camera(), rig.map_from_camera(), &static_scene, sim.effects, sim.seed)
                        }
                    };
                    tracing::info!(
                        "sim camera ready: {}×{} at {} m, {rate} frames/s of sim time, profile {}",
                        rig.width,
                        rig.height,
                        rig.height_m,
                        profile.as_ref().map_or("none (ideal, [sim.effects])", |p| p.name.as_str())
                    );
                    if profile.is_some() {
                        tracing::info!("the profile's light, blur and noise replace [sim.effects]");
                    }
                    let scene_of = move |truth: &swarm_protocols::TruePoses| -> (Scene, Vec<RobotId>) {
                        let placed: Vec<_> = truth
                            .robots
                            .iter()
                            .filter_map(|r| {
                                true_robots
                                    .iter()
                                    .position(|m| m.robot_id == r.robot_id.0)
                                    .map(|i| (i, (true_robots[i], Pose2::new(r.pose.x, r.pose.y, r.pose.theta))))
                            })
                            .collect();
                        let ids = placed.iter().map(|(i, _)| RobotId(true_robots[*i].robot_id)).collect();
                        let markers: Vec<_> = placed.iter().map(|(_, m)| *m).collect();
                        let mut scene = arena
                            .scene(&printer_detector, &mut printer, &markers)
                            .unwrap_or_else(|_| static_scene.clone());
                        for (robot, (i, _)) in scene.robots.iter_mut().zip(&placed) {
                            robot.top_slope = slopes[*i];
                        }
                        (scene, ids)
                    };
                    let webcam = profile.map(|profile| crate::sources::SimWebcam { profile, seed: sim.seed });
                    crate::sources::sim(truth_rx, rate, camera, scene_of, webcam, sink, stop)
                })
            }
        }
    };

    // The processing thread (the detectors are not Send: they live and die on it).
    let (out_tx, mut out_rx) = mpsc::channel::<GroundTruth>(256);
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel::<(f64, usize)>();
    let processing = {
        let file = file.clone();
        let stop = stop.clone();
        std::thread::spawn(move || process(frames, file, family, camera, out_tx, ready_tx, stop))
    };

    // Ready once registered.
    let started = Instant::now();
    let deadline = args.duration_s.map(|d| tokio::time::Instant::now() + Duration::from_secs_f64(d));
    let mut sigint = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())
        .context("installing the SIGINT handler")?;
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    let sleep_until = |d: Option<tokio::time::Instant>| async move {
        match d {
            Some(d) => tokio::time::sleep_until(d).await,
            None => std::future::pending().await,
        }
    };
    let mut ready_rx = Some(ready_rx);
    let mut published = 0u64;
    let mut publish_failures = 0u64;
    let mut report_at = tokio::time::Instant::now() + Duration::from_secs(5);
    let reason = loop {
        tokio::select! {
            registered = async { ready_rx.as_mut().expect("polled only while waiting").await }, if ready_rx.is_some() => {
                ready_rx = None;
                match registered {
                    Ok((rms, anchors)) => println!(
                        "{}",
                        serde_json::json!({"event": "ready", "camera_id": file.camera_id, "registration_rms_px": rms, "anchors": anchors, "zenoh_id": bus.id()})
                    ),
                    Err(_) => break "processing ended before registration",
                }
            }
            message = out_rx.recv() => {
                let Some(message) = message else { break "the source ended" };
                let key = Topic::GroundTruth(message.robot_id).key(&swarm);
                match SwarmMessage::from(message).encode() {
                    Ok(payload) => match bus.publish(&key, payload).await {
                        Ok(()) => published += 1,
                        Err(e) => {
                            publish_failures += 1;
                            tracing::warn!("publishing on {key}: {e}");
                        }
                    },
                    Err(e) => tracing::warn!("refused to publish an invalid ground truth: {e}"),
                }
            }
            _ = tokio::time::sleep_until(report_at) => {
                report_at += Duration::from_secs(5);
                tracing::info!(
                    "{published} ground truths published; frames produced {}, dropped while busy {}",
                    counters.produced.load(Ordering::Relaxed),
                    counters.dropped_busy.load(Ordering::Relaxed)
                );
            }
            _ = sigint.recv() => break "SIGINT",
            _ = sigterm.recv() => break "SIGTERM",
            _ = sleep_until(deadline) => break "duration",
        }
    };
    stop.store(true, Ordering::Relaxed);
    // Publish what is already computed: the processing thread ends soon after the source, and
    // its channel closes then.
    while let Some(message) = out_rx.recv().await {
        let key = Topic::GroundTruth(message.robot_id).key(&swarm);
        if let Ok(payload) = SwarmMessage::from(message).encode() {
            match bus.publish(&key, payload).await {
                Ok(()) => published += 1,
                Err(_) => publish_failures += 1,
            }
        }
    }
    let outcome = match processing.join() {
        Ok(Ok(outcome)) => outcome,
        Ok(Err(e)) => return Err(e.context("processing")),
        Err(_) => bail!("the processing thread panicked"),
    };
    match source_thread.join() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::error!("source: {e:#}"),
        Err(_) => tracing::error!("the source thread panicked"),
    }
    let elapsed = started.elapsed().as_secs_f64();
    let produced = counters.produced.load(Ordering::Relaxed);
    let summary = serde_json::json!({
        "event": "stopped",
        "reason": reason,
        "elapsed_s": elapsed,
        "frames_produced": produced,
        "frames_dropped_busy": counters.dropped_busy.load(Ordering::Relaxed),
        "published": published,
        "publish_failures": publish_failures,
        "processed_fps": outcome.frames as f64 / elapsed.max(1e-9),
        "stats": outcome,
    });
    println!("{summary}");
    tracing::info!("stopped ({reason})");
    let _ = bus.close().await;
    Ok(())
}

/// Registers from the first frames showing anchors, then runs the service on every frame.
fn process(
    frames: std::sync::mpsc::Receiver<Frame>,
    file: ServiceFile,
    family: FamilySpec,
    camera: overhead_cam::camera::CameraModel,
    out: mpsc::Sender<GroundTruth>,
    ready: tokio::sync::oneshot::Sender<(f64, usize)>,
    stop: Arc<AtomicBool>,
) -> Result<Outcome> {
    let mut detector = MarkerDetector::new(&family, &file.detector)?;
    let mut observations = Vec::new();
    let mut frames_with_anchors = 0;
    let mut size_checked = false;
    let mut last_warning = Instant::now();
    let registration = loop {
        let frame = match frames.recv_timeout(Duration::from_millis(200)) {
            Ok(frame) => frame,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if !stop.load(Ordering::Relaxed) => {
                if last_warning.elapsed() > Duration::from_secs(5) {
                    tracing::warn!("waiting for frames to register the camera");
                    last_warning = Instant::now();
                }
                continue;
            }
            Err(_) => bail!("the source ended before the camera could be registered"),
        };
        if !size_checked {
            let (w, h) = (frame.image.width() as u32, frame.image.height() as u32);
            if (camera.width, camera.height) != (w, h) && camera.width != 0 {
                bail!("frames are {w}×{h} but the calibration is for {}×{}", camera.width, camera.height);
            }
            size_checked = true;
        }
        let found: Vec<_> = detector
            .detect(&frame.image)?
            .into_iter()
            .filter_map(|d| file.anchors.iter().find(|a| a.id == d.id).map(|a| (*a, detector.canonical_corners(&d))))
            .collect();
        if found.len() >= 2 {
            frames_with_anchors += 1;
            observations.extend(found);
        } else if last_warning.elapsed() > Duration::from_secs(5) {
            tracing::warn!("{} anchors in view: registration needs at least 2", found.len());
            last_warning = Instant::now();
        }
        if frames_with_anchors >= file.registration_frames.max(1) {
            break register(&camera, &observations)?;
        }
    };
    let p = registration.map_from_camera.translation.vector;
    tracing::info!(
        "registered from {} anchors ({} corners): camera at ({:.3}, {:.3}, {:.3}) m, {:.2} px RMS",
        registration.anchors,
        registration.corners,
        p.x,
        p.y,
        p.z,
        registration.rms_px
    );
    let _ = ready.send((registration.rms_px, registration.anchors));
    let config = PipelineConfig {
        corner_sigma_px: file.corner_sigma_px,
        corner_sigma_floor_px: file.corner_sigma_floor_px,
        calibration_sigma_px: file.calibration_sigma_px,
        gate: file.gate(),
        ignore_height: false,
        shutter: file.shutter,
        height_sigma_m: file.height_sigma_m,
        ..PipelineConfig::default()
    };
    // Even an exact survey (a simulated arena) leaves the anchors' corner noise in the pose.
    let spread = overhead_cam::registration::registration_spread(
        &camera,
        &observations,
        file.anchor_sigma_m,
        file.corner_sigma_px,
        overhead_cam::registration::SPREAD_SAMPLES,
        1,
    )?;
    let pipeline = FramePipeline::new(detector, camera, registration.map_from_camera, &file.robots, config)
        .with_ignored_ids(file.anchors.iter().map(|a| a.id))
        .with_registration_spread(spread);
    let incarnation = incarnation_at(Stamp::now_wall_clock());
    let mut service =
        GroundTruthService::new(pipeline, file.tracking, file.camera_id, incarnation).with_timing(file.timing);
    let mut busy = 0.0;
    while let Ok(frame) = frames.recv() {
        let started = Instant::now();
        let messages = service.on_frame(&frame.image, frame.stamp)?;
        busy += started.elapsed().as_secs_f64();
        for m in messages {
            if out.blocking_send(m).is_err() {
                break;
            }
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
    }
    let stats = service.stats();
    Ok(Outcome {
        frames: stats.frames,
        full_searches: stats.full_searches,
        published: stats.published,
        unknown_id: stats.drops.unknown_id,
        duplicate: stats.drops.duplicate,
        bad_fit: stats.drops.bad_fit,
        gated: stats.drops.gated,
        processing_ms_mean: busy * 1e3 / stats.frames.max(1) as f64,
        registration_rms_px: registration.rms_px,
        registration_anchors: registration.anchors,
    })
}

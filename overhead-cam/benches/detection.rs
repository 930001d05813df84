//! Detection + pose per 1280×720 frame, single thread, for AprilTag and ArUco, next to the bare
//! library detection call on the same frames (the frame already in the library's image type).
//!
//! `cargo bench -p overhead-cam --bench detection`. Frames: the reference overhead camera (2.5 m,
//! tilted 3°, distortion, blur σ 1 px, noise σ 3, uneven light), four robots with 8 cm markers
//! at random poses, six floor anchors. Timing only: the pipeline uses the rig's own camera
//! numbers here; accuracy is `overhead-cam eval`'s job.

use criterion::{criterion_group, criterion_main, Criterion};
use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;
use overhead_cam::detect::{DetectorConfig, FamilySpec, MarkerDetector};
use overhead_cam::effects::{Effects, SplitMix};
use overhead_cam::eval::FIRST_ANCHOR_ID;
use overhead_cam::image::GrayImage;
use overhead_cam::pipeline::{FramePipeline, PipelineConfig, RobotMarker};
use overhead_cam::render::Renderer;
use overhead_cam::rig::{ArenaSpec, MarkerPrinter, RigSpec};
use swarm_protocols::{Pose2, Stamp};

const FRAMES: usize = 8;

fn robots() -> Vec<RobotMarker> {
    (1..=4)
        .map(|id| RobotMarker { robot_id: id, marker_id: id, size_m: 0.08, height_m: 0.1, robot_from_marker: [0.0; 3] })
        .collect()
}

fn frames(family: &FamilySpec) -> Vec<GrayImage> {
    let rig = RigSpec::OVERHEAD;
    let renderer = Renderer::new(rig.camera(), rig.map_from_camera());
    let detector = MarkerDetector::new(family, &DetectorConfig::default()).expect("detector");
    let arena = ArenaSpec::default_arena(FIRST_ANCHOR_ID);
    let mut printer = MarkerPrinter::default();
    let mut rng = SplitMix::new(7);
    (0..FRAMES)
        .map(|_| {
            let placed: Vec<(RobotMarker, Pose2)> = robots().into_iter().zip(arena.random_poses(4, &mut rng)).collect();
            let scene = arena.scene(&detector, &mut printer, &placed).expect("scene");
            let mut image = renderer.render(&scene);
            Effects::OVERHEAD.apply(&mut image, rng.next_u64());
            image
        })
        .collect()
}

fn pipeline(family: &FamilySpec) -> FramePipeline {
    let rig = RigSpec::OVERHEAD;
    let gate = overhead_cam::gate::GateConfig {
        max_speed_m_s: f64::INFINITY,
        max_turn_rad_s: f64::INFINITY,
        ..Default::default()
    };
    FramePipeline::new(
        MarkerDetector::new(family, &DetectorConfig::default()).expect("detector"),
        rig.camera(),
        rig.map_from_camera(),
        &robots(),
        PipelineConfig { gate, ..PipelineConfig::default() },
    )
    .with_ignored_ids(FIRST_ANCHOR_ID..FIRST_ANCHOR_ID + 6)
}

/// Our whole per-frame pipeline (full-frame search) over the frames.
fn bench_pipeline(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    family: &FamilySpec,
    images: &[GrayImage],
) {
    let mut pipeline = pipeline(family);
    let mut j = 0;
    group.bench_function("detect_and_pose", |b| {
        b.iter(|| {
            j = (j + 1) % FRAMES;
            let poses = pipeline.process(&images[j], Stamp(j as u64), &[]).expect("detects");
            assert_eq!(poses.len(), 4);
            poses.len()
        })
    });
}

fn apriltag(c: &mut Criterion) {
    let family: FamilySpec = "tag36h11".parse().expect("family");
    let images = frames(&family);
    let mut group = c.benchmark_group("apriltag_1280x720");
    // The bare call: libapriltag's detect on frames already in its image type.
    let config = DetectorConfig::default();
    let mut detector =
        apriltag::Detector::builder().add_family_bits(apriltag::Family::tag_36h11(), 2).build().expect("detector");
    detector.set_decimation(config.decimation);
    detector.set_thread_number(1);
    detector.set_refine_edges(config.refine);
    let library_images: Vec<apriltag::Image> = images
        .iter()
        .map(|img| {
            let mut buffer = apriltag::Image::zeros_with_alignment(
                img.width(),
                img.height(),
                apriltag::image_buf::DEFAULT_ALIGNMENT_U8,
            )
            .expect("image");
            let stride = buffer.stride();
            for (row, source) in img.pixels().chunks_exact(img.width()).enumerate() {
                buffer.as_slice_mut()[row * stride..row * stride + img.width()].copy_from_slice(source);
            }
            buffer
        })
        .collect();
    let mut i = 0;
    group.bench_function("library_detect", |b| {
        b.iter(|| {
            i = (i + 1) % FRAMES;
            let found = detector.detect(&library_images[i]);
            assert!(found.len() >= 4);
            found.len()
        })
    });
    bench_pipeline(&mut group, &family, &images);
    group.finish();
}

fn aruco(c: &mut Criterion) {
    let family: FamilySpec = "aruco:DICT_6X6_250".parse().expect("family");
    let images = frames(&family);
    opencv::core::set_num_threads(1).expect("threads");
    let mut group = c.benchmark_group("aruco_1280x720");
    let config = DetectorConfig::default();
    let dictionary = opencv::aruco::get_predefined_dictionary_i32(10).expect("DICT_6X6_250");
    let mut parameters = opencv::aruco::DetectorParameters::create().expect("parameters");
    parameters.set_corner_refinement_method(opencv::aruco::CORNER_REFINE_SUBPIX);
    parameters.set_corner_refinement_win_size(config.refine_window_px);
    parameters.set_corner_refinement_max_iterations(50);
    parameters.set_corner_refinement_min_accuracy(0.01);
    let mats: Vec<Mat> = images
        .iter()
        .map(|img| {
            Mat::new_rows_cols_with_data::<u8>(img.height() as i32, img.width() as i32, img.pixels())
                .expect("mat")
                .try_clone()
                .expect("copy")
        })
        .collect();
    let mut i = 0;
    group.bench_function("library_detect", |b| {
        b.iter(|| {
            i = (i + 1) % FRAMES;
            let mut corners: Vector<Vector<Point2f>> = Vector::new();
            let mut ids: Vector<i32> = Vector::new();
            let mut rejected: Vector<Vector<Point2f>> = Vector::new();
            opencv::aruco::detect_markers(&mats[i], &dictionary, &mut corners, &mut ids, &parameters, &mut rejected)
                .expect("detects");
            assert!(ids.len() >= 4);
            ids.len()
        })
    });
    bench_pipeline(&mut group, &family, &images);
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(8));
    targets = apriltag, aruco
}
criterion_main!(benches);

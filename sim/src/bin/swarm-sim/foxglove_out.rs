//! The demo's Foxglove output: an MCAP recording (and, with `--live`, a Foxglove WebSocket
//! server) of what the demo sees on the bus. Topics, all stamped with sim time; frames per
//! REP-105 with the robot's prefix, one tf tree rooted at `map` (the swarm's shared frame):
//! - `/arena` (SceneUpdate): walls, obstacles and cylinders, in frame `map`;
//! - `/tf` (FrameTransforms): `map` → `robot_{id}/base_link` (the estimate, from the probes),
//!   `map` → `robot_{id}/base_link_truth` (the simulator's truth), `map` →
//!   `robot_{id}/base_link_camera` (the overhead camera's fixes) and `robot_{id}/base_link` →
//!   `robot_{id}/laser` (the LiDAR's mounting, at the centre in the simulator);
//! - `/robot_{id}/scan` (LaserScan) in frame `robot_{id}/laser`: the scans land on the walls
//!   when the estimate is right;
//! - `/robot_{id}/estimate` and `/robot_{id}/truth` (PoseInFrame) in `map`;
//! - `/events` (Log): the consensus timeline.

use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result};
use foxglove::messages::{
    line_primitive, log, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, LaserScan,
    LinePrimitive, Log, Point3, Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
};
use foxglove::{Channel, McapCompression, McapWriteOptions, McapWriter, McapWriterHandle, WebSocketServerHandle};
use swarm_protocols::{Pose2, Scan, Stamp};
use swarm_sim::world::World;

/// The swarm's shared frame (REP-105 `map`): the camera's floor frame.
const MAP: &str = "map";

/// Wall thickness and height drawn in the scene, metres.
const WALL_M: f64 = 0.02;
const WALL_HEIGHT_M: f64 = 0.15;

fn timestamp(stamp: Stamp) -> Timestamp {
    let ns = stamp.as_nanos();
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn yaw(theta: f64) -> Quaternion {
    let (s, c) = (theta / 2.0).sin_cos();
    Quaternion { x: 0.0, y: 0.0, z: s, w: c }
}

fn pose3(x: f64, y: f64, z: f64, theta: f64) -> Pose {
    Pose { position: Some(Vector3 { x, y, z }), orientation: Some(yaw(theta)) }
}

fn grey(v: f64) -> Color {
    Color { r: v, g: v, b: v, a: 1.0 }
}

/// The world as a scene: walls, obstacles (outlined), cylinders (the target in orange).
fn arena_scene(world: &World, stamp: Stamp) -> SceneUpdate {
    let (w, h) = (world.width_m, world.height_m);
    let wall = |x: f64, y: f64, sx: f64, sy: f64| CubePrimitive {
        pose: Some(pose3(x, y, WALL_HEIGHT_M / 2.0, 0.0)),
        size: Some(Vector3 { x: sx, y: sy, z: WALL_HEIGHT_M }),
        color: Some(grey(0.35)),
    };
    let cubes = vec![
        wall(0.0, h / 2.0 + WALL_M / 2.0, w + 2.0 * WALL_M, WALL_M),
        wall(0.0, -h / 2.0 - WALL_M / 2.0, w + 2.0 * WALL_M, WALL_M),
        wall(w / 2.0 + WALL_M / 2.0, 0.0, WALL_M, h),
        wall(-w / 2.0 - WALL_M / 2.0, 0.0, WALL_M, h),
    ];
    let mut cylinders = Vec::new();
    let lines: Vec<LinePrimitive> = world
        .obstacles
        .iter()
        .map(|obstacle| LinePrimitive {
            r#type: line_primitive::Type::LineLoop as i32,
            pose: Some(pose3(0.0, 0.0, 0.0, 0.0)),
            thickness: 0.02,
            points: obstacle.polygon.iter().map(|p| Point3 { x: p.x, y: p.y, z: 0.05 }).collect(),
            color: Some(grey(0.55)),
            ..LinePrimitive::default()
        })
        .collect();
    for cylinder in &world.cylinders {
        let c = cylinder.circle;
        let color = if cylinder.target {
            Color { r: 1.0, g: 0.5, b: 0.05, a: 1.0 }
        } else {
            Color { r: 0.3, g: 0.5, b: 0.8, a: 1.0 }
        };
        cylinders.push(CylinderPrimitive {
            pose: Some(pose3(c.center.x, c.center.y, 0.1, 0.0)),
            size: Some(Vector3 { x: 2.0 * c.radius_m, y: 2.0 * c.radius_m, z: 0.2 }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(color),
        });
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(stamp)),
            frame_id: MAP.to_owned(),
            id: "arena".to_owned(),
            cubes,
            cylinders,
            lines,
            ..SceneEntity::default()
        }],
    }
}

/// A scan as a LaserScan: the points binned by bearing onto an even grid over the turn (the
/// device's own spacing), no return (range 0) as NaN, which viewers skip.
fn laser_scan(scan: &Scan, frame_id: &str) -> LaserScan {
    let points = &scan.points.0;
    let n = points.len().max(1);
    let start = points.first().map_or(0.0, |p| f64::from(p.angle_rad));
    let step = TAU / n as f64;
    let mut ranges = vec![f64::NAN; n];
    let mut intensities = vec![0.0; n];
    for p in points {
        let k = ((f64::from(p.angle_rad) - start).rem_euclid(TAU) / step).round() as usize % n;
        if p.range_m > 0.0 {
            ranges[k] = f64::from(p.range_m);
            intensities[k] = f64::from(p.intensity);
        }
    }
    LaserScan {
        timestamp: Some(timestamp(scan.stamp)),
        frame_id: frame_id.to_owned(),
        pose: Some(pose3(0.0, 0.0, 0.0, 0.0)),
        start_angle: start,
        end_angle: start + step * (n - 1) as f64,
        ranges,
        intensities,
    }
}

/// A channel `/robot_{id}/{suffix}` per robot.
fn per_robot<T: foxglove::Encode>(ids: &[u32], suffix: &str) -> BTreeMap<u32, Channel<T>> {
    ids.iter().map(|&id| (id, Channel::new(format!("/robot_{id}/{suffix}")))).collect()
}

/// The recorder: the MCAP file, the live server if any, and a channel per topic.
pub struct FoxgloveOut {
    mcap: Option<McapWriterHandle<BufWriter<File>>>,
    live: Option<WebSocketServerHandle>,
    arena: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    events: Channel<Log>,
    scans: BTreeMap<u32, Channel<LaserScan>>,
    estimates: BTreeMap<u32, Channel<PoseInFrame>>,
    truths: BTreeMap<u32, Channel<PoseInFrame>>,
    world: World,
    /// When the arena was last logged (again every few seconds, for live viewers that join).
    arena_logged: Option<Stamp>,
}

impl FoxgloveOut {
    /// Records to `path` (which must not exist), for robots `ids` of `world`; with `live`, also
    /// serves the Foxglove WebSocket on 127.0.0.1:`port`.
    pub async fn open(path: &Path, world: &World, ids: &[u32], live: Option<u16>) -> Result<Self> {
        let options = McapWriteOptions::new().compression(Some(McapCompression::Lz4));
        let mcap = McapWriter::with_options(options)
            .create_new_buffered_file(path)
            .with_context(|| format!("creating the MCAP recording {}", path.display()))?;
        let live = match live {
            Some(port) => Some(
                foxglove::WebSocketServer::new()
                    .name("swarm-sim demo")
                    .bind("127.0.0.1", port)
                    .start()
                    .await
                    .with_context(|| format!("starting the Foxglove WebSocket on 127.0.0.1:{port}"))?,
            ),
            None => None,
        };

        Ok(FoxgloveOut {
            mcap: Some(mcap),
            live,
            arena: Channel::new("/arena"),
            tf: Channel::new("/tf"),
            events: Channel::new("/events"),
            scans: per_robot(ids, "scan"),
            estimates: per_robot(ids, "estimate"),
            truths: per_robot(ids, "truth"),
            world: world.clone(),
            arena_logged: None,
        })
    }

    fn arena_if_due(&mut self, stamp: Stamp) {
        if self.arena_logged.is_none_or(|last| stamp.as_nanos() >= last.as_nanos() + 2_000_000_000) {
            self.arena.log_with_time(&arena_scene(&self.world, stamp), stamp.as_nanos());
            self.arena_logged = Some(stamp);
        }
    }

    fn transform(&self, parent: &str, child: String, pose: &Pose2, stamp: Stamp) {
        let transform = FrameTransform {
            timestamp: Some(timestamp(stamp)),
            parent_frame_id: parent.to_owned(),
            child_frame_id: child,
            translation: Some(Vector3 { x: pose.x, y: pose.y, z: 0.0 }),
            rotation: Some(yaw(pose.theta)),
        };
        self.tf.log_with_time(&FrameTransforms { transforms: vec![transform] }, stamp.as_nanos());
    }

    fn pose(channel: Option<&Channel<PoseInFrame>>, pose: &Pose2, stamp: Stamp) {
        if let Some(channel) = channel {
            let message = PoseInFrame {
                timestamp: Some(timestamp(stamp)),
                frame_id: MAP.to_owned(),
                pose: Some(pose3(pose.x, pose.y, 0.0, pose.theta)),
            };
            channel.log_with_time(&message, stamp.as_nanos());
        }
    }

    /// The simulator's true pose of robot `id`.
    pub fn truth(&mut self, id: u32, pose: &Pose2, stamp: Stamp) {
        self.arena_if_due(stamp);
        self.transform(MAP, format!("robot_{id}/base_link_truth"), pose, stamp);
        Self::pose(self.truths.get(&id), pose, stamp);
    }

    /// Robot `id`'s own estimate (its probe).
    pub fn estimate(&mut self, id: u32, pose: &Pose2, stamp: Stamp) {
        self.transform(MAP, format!("robot_{id}/base_link"), pose, stamp);
        Self::pose(self.estimates.get(&id), pose, stamp);
    }

    /// The overhead camera's fix of robot `id`.
    pub fn camera_fix(&mut self, id: u32, pose: &Pose2, stamp: Stamp) {
        self.transform(MAP, format!("robot_{id}/base_link_camera"), pose, stamp);
    }

    /// A scan of robot `id`'s LiDAR (mounted at the robot's centre), with the mounting's
    /// transform at the scan's time.
    pub fn scan(&mut self, scan: &Scan) {
        let id = scan.robot_id.0;
        if let Some(channel) = self.scans.get(&id) {
            let (base, laser) = (format!("robot_{id}/base_link"), format!("robot_{id}/laser"));
            self.transform(&base, laser.clone(), &Pose2::default(), scan.stamp);
            channel.log_with_time(&laser_scan(scan, &laser), scan.stamp.as_nanos());
        }
    }

    /// An event of the consensus timeline.
    pub fn event(&mut self, text: &str, stamp: Stamp) {
        let log = Log {
            timestamp: Some(timestamp(stamp)),
            level: log::Level::Info as i32,
            message: text.to_owned(),
            name: "consensus".to_owned(),
            ..Log::default()
        };
        self.events.log_with_time(&log, stamp.as_nanos());
    }

    /// Stops the live server and finishes the MCAP file (its summary and index).
    pub fn close(mut self) -> Result<()> {
        if let Some(live) = self.live.take() {
            drop(live.stop());
        }
        if let Some(mcap) = self.mcap.take() {
            mcap.close().context("finishing the MCAP recording")?;
        }
        Ok(())
    }
}

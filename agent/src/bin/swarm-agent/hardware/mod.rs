//! The real robot's devices behind the agent's event loop: their settings, the handle with the
//! channels between the device threads and the loop, and the wheel guard process that stops the
//! wheels when the agent dies however it dies. The threads themselves are `servo_thread` and
//! `lidar_thread`.

mod lidar_thread;
mod servo_thread;

use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc as std_mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use swarm_agent::dynamixel::bus::{BusConfig, BusStats};
use swarm_agent::dynamixel::wheels::{WheelServosConfig, WheelStats};
use swarm_agent::rplidar::turns::{TurnConfig, TurnStats};
use swarm_protocols::{RobotId, Scan, WheelReadings};
use swarm_robot::rplidar::StreamStats;
use tokio::sync::mpsc;

pub use lidar_thread::start_lidar;
pub use servo_thread::{open_servos, setup_servos};

/// The servos' settings.
#[derive(Debug, Clone)]
pub struct ServoSettings {
    /// Serial device.
    pub port: String,
    /// Baud rate.
    pub baud: u32,
    /// Ids, directions, watchdog.
    pub wheels: WheelServosConfig,
    /// Sweeps per second.
    pub sample_rate_hz: f64,
    /// Timeouts and retries.
    pub bus: BusConfig,
}

/// The LiDAR's settings.
#[derive(Debug, Clone)]
pub struct LidarSettings {
    /// Serial device.
    pub port: String,
    /// Baud rate.
    pub baud: u32,
    /// Motor speed, rpm.
    pub motor_rpm: u16,
    /// Express scan mode; `None`: the device's typical one.
    pub scan_mode: Option<u16>,
    /// Turn assembly.
    pub turns: TurnConfig,
    /// Valid ranges, metres.
    pub range_min_m: f64,
    /// Valid ranges, metres.
    pub range_max_m: f64,
}

/// Both devices.
#[derive(Debug, Clone)]
pub struct HardwareConfig {
    /// The wheel servos.
    pub servos: ServoSettings,
    /// The LiDAR.
    pub lidar: LidarSettings,
}

/// What the devices send the event loop.
#[derive(Debug)]
pub enum Event {
    /// A LiDAR revolution.
    Scan(Scan),
    /// A sweep over the servos.
    Wheels(WheelReadings),
    /// A device failed for good; the agent must stop.
    Fault(String),
}

/// What the event loop asks of the servos.
#[derive(Debug)]
enum Request {
    Command(Vec<u16>),
    Estop(bool),
}

/// Counts from the device threads, for the agent's report.
#[derive(Debug, Default, Clone, Serialize)]
pub struct DeviceStats {
    /// Servo sweeps per second over the last report period.
    pub sweep_hz: f64,
    /// The wheel servos' counts.
    pub wheels: WheelStats,
    /// The servo bus's counts.
    pub bus: BusStats,
    /// Turns per second over the last report period.
    pub scan_hz: f64,
    /// The capsule decoder's counts.
    #[serde(serialize_with = "stream_counts")]
    pub stream: StreamStats,
    /// The turn assembler's counts.
    pub turns: TurnStats,
    /// Times the LiDAR's scan was restarted after the stream stopped.
    pub lidar_restarts: u64,
    /// Events the event loop had no room for (counted, never silently lost).
    pub events_dropped: u64,
}

/// The capsule decoder's counts as a map (the decoder stays free of serde: the fuzz targets
/// compile its file on its own).
fn stream_counts<S: serde::Serializer>(s: &StreamStats, out: S) -> Result<S::Ok, S::Error> {
    serde_json::json!({"capsules": s.capsules, "skipped_bytes": s.skipped_bytes, "orphaned": s.orphaned}).serialize(out)
}

/// The running devices.
pub struct Hardware {
    /// Scans, wheel readings and faults, in arrival order.
    pub events: mpsc::Receiver<Event>,
    requests: std_mpsc::Sender<Request>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    guard: Option<Child>,
    stats: Arc<Mutex<DeviceStats>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Rates over a window: events counted, per second at each report.
struct Rate {
    since: Instant,
    count: u64,
}

impl Rate {
    fn new() -> Self {
        Self { since: Instant::now(), count: 0 }
    }

    /// Counts one; every second returns the rate.
    fn tick(&mut self) -> Option<f64> {
        self.count += 1;
        let elapsed = self.since.elapsed().as_secs_f64();
        (elapsed >= 1.0).then(|| {
            let rate = self.count as f64 / elapsed;
            *self = Self::new();
            rate
        })
    }
}

/// What both device threads share: whose messages they make, where they send them, when to
/// stop, and where they count.
#[derive(Clone)]
struct ThreadContext {
    robot: RobotId,
    incarnation: u64,
    events: mpsc::Sender<Event>,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<DeviceStats>>,
}

impl ThreadContext {
    /// Whether the agent asked the threads to end.
    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Hands a scan or wheel readings to the event loop; a full channel counts a drop.
    fn deliver(&self, event: Event) {
        if self.events.try_send(event).is_err() {
            lock(&self.stats).events_dropped += 1;
        }
    }

    /// Reports a failure the agent must stop on.
    fn fault(&self, why: String) {
        let _ = self.events.blocking_send(Event::Fault(why));
    }
}

impl Hardware {
    /// Arms the wheel guard, opens and sets up both devices and starts their threads.
    pub fn start(config: &HardwareConfig, robot: RobotId, incarnation: u64) -> Result<Self> {
        let guard = spawn_guard(&config.servos)?;
        let wheels = open_servos(&config.servos)?;
        let (scanner, _) = start_lidar(&config.lidar)?;
        let (events_tx, events) = mpsc::channel(256);
        let (requests, requests_rx) = std_mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(DeviceStats::default()));
        let context = ThreadContext { robot, incarnation, events: events_tx, stop: stop.clone(), stats: stats.clone() };
        let servo_thread = {
            let (context, s) = (context.clone(), config.servos.clone());
            std::thread::Builder::new()
                .name("servos".into())
                .spawn(move || servo_thread::servo_loop(wheels, &s, requests_rx, &context))?
        };
        let l = config.lidar.clone();
        let lidar_thread = std::thread::Builder::new()
            .name("lidar".into())
            .spawn(move || lidar_thread::lidar_loop(scanner, &l, &context))?;
        Ok(Self { events, requests, stop, threads: vec![servo_thread, lidar_thread], guard: Some(guard), stats })
    }

    /// Moving-speed words for the wheels (robot convention).
    pub fn command(&self, words: Vec<u16>) {
        let _ = self.requests.send(Request::Command(words));
    }

    /// The emergency stop, engaged or released.
    pub fn estop(&self, engaged: bool) {
        let _ = self.requests.send(Request::Estop(engaged));
    }

    /// The devices' counts.
    pub fn stats(&self) -> DeviceStats {
        lock(&self.stats).clone()
    }

    /// Whether the wheel guard still runs (it must, or a crash leaves the wheels turning).
    pub fn guard_alive(&mut self) -> bool {
        self.guard.as_mut().is_some_and(|g| matches!(g.try_wait(), Ok(None)))
    }

    /// Stops the wheels and the LiDAR, joins the threads, then lets the guard go.
    pub fn shutdown(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        if let Some(mut guard) = self.guard.take() {
            drop(guard.stdin.take());
            let deadline = Instant::now() + Duration::from_secs(2);
            while Instant::now() < deadline && matches!(guard.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = guard.kill();
            let _ = guard.wait();
        }
    }
}

/// Starts `swarm-agent wheel-guard` with a pipe from us on its stdin: when the pipe closes
/// (this process ended, however) it stops the wheels.
fn spawn_guard(s: &ServoSettings) -> Result<Child> {
    let exe = std::env::current_exe().context("finding swarm-agent's own path for the wheel guard")?;
    let child = Command::new(exe)
        .args(["wheel-guard", "--port", &s.port, "--baud", &s.baud.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the wheel guard")?;
    tracing::info!(pid = child.id(), "wheel guard armed");
    Ok(child)
}

//! The real robot's devices behind the agent's event loop: the servo and LiDAR threads, the
//! channels between them and the loop, and the wheel guard process that stops the wheels when
//! the agent dies however it dies.

use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc as std_mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use serde::Serialize;
use swarm_agent::dynamixel::bus::{Bus, BusConfig, BusStats};
use swarm_agent::dynamixel::wheels::{WheelServos, WheelServosConfig, WheelStats};
use swarm_agent::rplidar::driver::{Lidar, LidarError, Scanner};
use swarm_agent::rplidar::protocol::StreamStats;
use swarm_agent::rplidar::turns::{Turn, TurnConfig, TurnStats};
use swarm_agent::serial;
use swarm_protocols::{MessageCounter, RobotId, Scan, ScanPoints, Stamp, WheelReadings};
use tokio::sync::mpsc;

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

/// Opens the servo bus and sets every servo up.
pub fn open_servos(s: &ServoSettings) -> Result<WheelServos<serialport::TTYPort>> {
    // A wheel guard of an agent that just ended may still hold the port for a few milliseconds.
    let deadline = Instant::now() + Duration::from_secs(1);
    let port = loop {
        match serial::open(&s.port, s.baud) {
            Ok(p) => break p,
            Err(e) if e.source.kind() == serialport::ErrorKind::NoDevice && Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => return Err(e.into()),
        }
    };
    let mut wheels = WheelServos::new(Bus::new(port, s.bus), s.wheels.clone()).context("hardware.servos")?;
    match wheels.setup() {
        Ok(models) => {
            tracing::info!(port = %s.port, ids = ?s.wheels.ids, ?models, "servos in wheel mode, return delay 0")
        }
        Err((id, e)) => bail!("servo {id} on {} could not be set up: {e}", s.port),
    }
    Ok(wheels)
}

/// Opens the LiDAR, checks it and starts its dense scan.
pub fn start_lidar(l: &LidarSettings) -> Result<(Scanner<serialport::TTYPort>, serde_json::Value)> {
    let port = serial::open(&l.port, l.baud)?;
    let mut lidar = Lidar::new(port, Duration::from_millis(500));
    lidar.stop().context("stopping the LiDAR")?;
    let info = lidar.info().with_context(|| format!("no RPLidar answers on {}", l.port))?;
    let health = lidar.health()?;
    let mode = match l.scan_mode {
        Some(m) => m,
        None => lidar
            .typical_scan_mode()
            .context("asking the LiDAR for its typical scan mode (set hardware.lidar.scan_mode)")?,
    };
    // The modes as the device describes them; firmware without the entries still scans.
    let modes = match lidar.scan_modes() {
        Ok(modes) => modes,
        Err(e) => {
            tracing::warn!("the LiDAR does not describe its scan modes ({e}); trying mode {mode}");
            Vec::new()
        }
    };
    let dense = swarm_agent::rplidar::protocol::answer::DENSE_CAPSULED;
    if let Some(m) = modes.iter().find(|m| m.id == mode && m.answer_type != dense) {
        let choices: Vec<String> =
            modes.iter().filter(|m| m.answer_type == dense).map(|m| format!("{} ({})", m.id, m.name)).collect();
        bail!(
            "LiDAR scan mode {} ({}) streams answer type 0x{:02X}; this driver reads dense capsules (0x85): set hardware.lidar.scan_mode to one of {choices:?}",
            m.id,
            m.name,
            m.answer_type
        );
    }
    lidar.set_motor_rpm(l.motor_rpm)?;
    lidar.start_dense_scan(mode)?;
    let about = serde_json::json!({
        "port": l.port, "model": info.model, "firmware": format!("{}.{:02}", info.firmware.0, info.firmware.1),
        "hardware": info.hardware, "serial": info.serial, "health": health.status, "scan_mode": mode,
    "scan_modes": modes.iter().map(|m| serde_json::json!({"id": m.id, "name": m.name, "us_per_sample": m.us_per_sample,
            "max_distance_m": m.max_distance_m, "answer_type": m.answer_type})).collect::<Vec<_>>(),
    });
    tracing::info!("LiDAR scanning: {about}");
    Ok((lidar.into_scanner(l.turns, Duration::from_secs(1)), about))
}

/// A turn as a scan message; returns outside the valid ranges become "no return".
pub fn turn_scan(turn: Turn, robot: RobotId, counter: &mut MessageCounter, l: &LidarSettings) -> Scan {
    let mut points = turn.points;
    for p in &mut points {
        let r = f64::from(p.range_m);
        if !(r >= l.range_min_m && r <= l.range_max_m) {
            p.range_m = 0.0;
        }
    }
    Scan {
        robot_id: robot,
        incarnation: counter.incarnation(),
        message_id: counter.next_id(),
        stamp_ns: turn.stamp,
        range_min_m: l.range_min_m,
        range_max_m: l.range_max_m,
        points: ScanPoints(points),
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
        let servo_thread = {
            let (events_tx, stop, stats, s) = (events_tx.clone(), stop.clone(), stats.clone(), config.servos.clone());
            std::thread::Builder::new()
                .name("servos".into())
                .spawn(move || servo_loop(wheels, &s, robot, incarnation, requests_rx, events_tx, stop, stats))?
        };
        let lidar_thread = {
            let (stop, stats, l) = (stop.clone(), stats.clone(), config.lidar.clone());
            std::thread::Builder::new()
                .name("lidar".into())
                .spawn(move || lidar_loop(scanner, &l, robot, incarnation, events_tx, stop, stats))?
        };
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

#[allow(clippy::too_many_arguments)]
fn servo_loop(
    mut wheels: WheelServos<serialport::TTYPort>,
    s: &ServoSettings,
    robot: RobotId,
    incarnation: u64,
    requests: std_mpsc::Receiver<Request>,
    events: mpsc::Sender<Event>,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<DeviceStats>>,
) {
    let period = Duration::from_secs_f64(1.0 / s.sample_rate_hz);
    let mut counter = MessageCounter::new(incarnation);
    let mut next = Instant::now();
    let mut rate = Rate::new();
    let mut failing_since: Option<Instant> = None;
    let fault = |why: String| {
        let _ = events.blocking_send(Event::Fault(why));
    };
    while !stop.load(Ordering::Relaxed) {
        // Commands as they come until the next sweep is due.
        let wait = next.saturating_duration_since(Instant::now());
        let result = match requests.recv_timeout(wait) {
            Ok(Request::Command(words)) => wheels.command(&words, Instant::now()),
            Ok(Request::Estop(engaged)) => wheels.set_estop(engaged),
            Err(std_mpsc::RecvTimeoutError::Timeout) => Ok(()),
            Err(std_mpsc::RecvTimeoutError::Disconnected) => break,
        };
        if let Err(e) = result.and_then(|_| wheels.check_watchdog(Instant::now()).map(|_| ())) {
            fault(format!("the servo bus failed: {e}"));
            break;
        }
        if Instant::now() < next {
            continue;
        }
        next += period;
        if next < Instant::now() {
            next = Instant::now() + period;
        }
        let stamp = Stamp::now_wall_clock();
        let (readings, errors) = wheels.sweep(Stamp::now_wall_clock);
        for (id, e) in &errors {
            tracing::warn!("servo {id}: {e}");
        }
        if let Some(all) = readings.into_iter().collect::<Option<Vec<_>>>() {
            failing_since = None;
            let message = WheelReadings {
                robot_id: robot,
                incarnation,
                message_id: counter.next_id(),
                stamp_ns: stamp,
                wheels: all,
            };
            if events.try_send(Event::Wheels(message)).is_err() {
                lock(&stats).events_dropped += 1;
            }
        } else if failing_since.get_or_insert_with(Instant::now).elapsed() > Duration::from_secs(1) {
            let _ = wheels.stop();
            fault(format!("servos have not all answered for 1 s (last: {errors:?})"));
            break;
        }
        let sweep_hz = rate.tick();
        let mut st = lock(&stats);
        if let Some(hz) = sweep_hz {
            st.sweep_hz = hz;
        }
        st.wheels = wheels.stats();
        st.bus = wheels.bus().stats();
    }
    if let Err(e) = wheels.stop() {
        tracing::error!("could not stop the wheels: {e}");
    } else {
        tracing::info!("wheels stopped");
    }
}

fn lidar_loop(
    mut scanner: Scanner<serialport::TTYPort>,
    l: &LidarSettings,
    robot: RobotId,
    incarnation: u64,
    events: mpsc::Sender<Event>,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<DeviceStats>>,
) {
    let mut counter = MessageCounter::new(incarnation);
    let mut quiet = Instant::now();
    let mut rate = Rate::new();
    while !stop.load(Ordering::Relaxed) {
        let turns = match scanner.poll(Duration::from_millis(20), || Stamp::now_wall_clock().as_nanos(), &mut quiet) {
            Ok(t) => t,
            Err(LidarError::StreamSilent(ms)) if lock(&stats).lidar_restarts < 3 => {
                tracing::warn!("the LiDAR sent nothing for {ms} ms: restarting its scan");
                lock(&stats).lidar_restarts += 1;
                let restarted = scanner.stop().map_err(anyhow::Error::from).and_then(|lidar| {
                    drop(lidar);
                    start_lidar(l).map(|(s, _)| s)
                });
                match restarted {
                    Ok(s) => {
                        scanner = s;
                        quiet = Instant::now();
                        continue;
                    }
                    Err(e) => {
                        let _ = events.blocking_send(Event::Fault(format!("the LiDAR could not restart: {e:#}")));
                        return;
                    }
                }
            }
            Err(e) => {
                let _ = events.blocking_send(Event::Fault(format!("the LiDAR failed: {e}")));
                return;
            }
        };
        for turn in turns {
            let scan = turn_scan(turn, robot, &mut counter, l);
            if events.try_send(Event::Scan(scan)).is_err() {
                lock(&stats).events_dropped += 1;
            }
            let scan_hz = rate.tick();
            let mut st = lock(&stats);
            if let Some(hz) = scan_hz {
                st.scan_hz = hz;
            }
        }
        let mut st = lock(&stats);
        st.stream = scanner.stream_stats();
        st.turns = scanner.turn_stats();
    }
    match scanner.stop() {
        Ok(_) => tracing::info!("LiDAR stopped"),
        Err(e) => tracing::error!("could not stop the LiDAR: {e}"),
    }
}

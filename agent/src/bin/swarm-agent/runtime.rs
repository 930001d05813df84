//! The agent's event loop over Zenoh: decode, check the sender, hand to the localizer, publish
//! probes on the robot's clock, count everything dropped.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use swarm_agent::control::{TwistDrive, WheelSpeedConfig};
use swarm_agent::lidar::cloud::{transformer, Cloud};
use swarm_agent::localizer::{LocalizeError, Localizer, LocalizerConfig};
use swarm_agent::task_loop::{TaskLoop, TaskLoopConfig};
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::{
    decode_on_key, incarnation_at, Bus, Covariance3, Liveliness, LivelinessWatcher, MessageCounter, Pattern, Pose2,
    PoseSource, Probe, Received, RobotId, Sample, SimMessage, Stamp, Subscriber, SwarmMessage, SwarmName, Topic,
};

use crate::hardware::{Event, Hardware, HardwareConfig};
use crate::Args;

const REPORT_EVERY: Duration = Duration::from_secs(5);

/// Handling one input longer than this, milliseconds, is logged: the loop held everything else.
const SLOW_INPUT_MS: f64 = 100.0;

/// What the agent saw and did; printed in its periodic log and final summary.
#[derive(Debug, Default, Serialize)]
struct Counters {
    scans: u64,
    scans_refused: u64,
    scans_not_fused: u64,
    wheel_readings: u64,
    wheel_readings_refused: u64,
    wheel_readings_not_fused: u64,
    ground_truth: u64,
    ground_truth_not_fused: u64,
    /// Payloads that do not decode (syntax, size, schema, NaN, covariance, wrong kind for the
    /// key): by reason in `dropped`.
    malformed: u64,
    /// Messages whose sender id lies: a payload id that is not its key's, or this robot's own id
    /// on a message it did not send.
    spoofed: u64,
    /// Task messages and probes from a robot outside the configured swarm.
    unknown_robot: u64,
    /// Every message refused by the decoder, by reason.
    dropped: std::collections::BTreeMap<&'static str, u64>,
    wrong_robot: u64,
    out_of_sequence: u64,
    probes: u64,
    probes_skipped_uninitialised: u64,
    peer_probes: u64,
    task_messages_in: u64,
    task_messages_out: u64,
    wheel_commands: u64,
    estops: u64,
    estop_releases: u64,
}

/// The swarm task, when the config has one.
struct TaskPart {
    task: TaskLoop,
    /// The configured swarm.
    members: Vec<u32>,
    base_from_laser: Pose2,
    range_max_m: f64,
}

struct Agent {
    id: RobotId,
    swarm: SwarmName,
    localizer: Localizer,
    counters: Counters,
    sequences: swarm_protocols::SequenceTracker<Topic>,
    probe_counter: MessageCounter,
    /// The id of the last probe this process published.
    last_probe_id: Option<u64>,
    /// This process's incarnation (in every message it sends).
    incarnation: u64,
    probe_period_ns: u64,
    next_probe: Stamp,
    clock: Option<Stamp>,
    task: Option<TaskPart>,
    /// The emergency stop is engaged.
    estopped: bool,
    /// Messages to publish: key and payload.
    outgoing: Vec<(String, Vec<u8>)>,
    /// Wheel commands for the simulator or the servos.
    wheel_out: Vec<swarm_protocols::WheelCommands>,
    /// The emergency stop changed to this (for the servos).
    estop_changed: Option<bool>,
}

impl Agent {
    /// Whether a message is this robot's and fresh; counts it when not. Each topic is its own
    /// sequence (the sim's streams share an incarnation but count apart).
    fn admit(&mut self, topic: Topic, robot: RobotId, incarnation: u64, message_id: u64) -> bool {
        if robot != self.id {
            self.counters.wrong_robot += 1;
            return false;
        }
        if !self.sequences.observe(topic, incarnation, message_id).is_fresh() {
            self.counters.out_of_sequence += 1;
            return false;
        }
        true
    }

    fn on_sample(&mut self, sample: &Sample) {
        let (topic, received) = match decode_on_key(&self.swarm, &sample.key, &sample.payload) {
            Ok(decoded) => decoded,
            Err(err) => {
                let kind = err.kind();
                *self.counters.dropped.entry(kind.as_str()).or_default() += 1;
                if kind == swarm_protocols::DecodeErrorKind::KeyIdMismatch {
                    self.counters.spoofed += 1;
                    tracing::warn!(key = %sample.key, "dropped a spoofed message: {err}");
                } else {
                    self.counters.malformed += 1;
                    tracing::warn!(key = %sample.key, "dropped a malformed message: {err}");
                }
                return;
            }
        };
        self.on_message(topic, received, &sample.key);
    }

    /// A decoded message, from Zenoh or from this robot's own devices (`key` names its origin
    /// in the logs).
    fn on_message(&mut self, topic: Topic, received: Received, key: &str) {
        let started = Instant::now();
        self.handle(topic, received, key);
        let ms = started.elapsed().as_secs_f64() * 1e3;
        if ms > SLOW_INPUT_MS {
            // Everything queues behind one input: readings older than the filter's history
            // are then refused, and the swarm's leases may run out.
            tracing::warn!(key, ms = ms.round(), "one input held the agent's loop");
        }
    }

    /// What one decoded message does.
    fn handle(&mut self, topic: Topic, received: Received, key: &str) {
        match received {
            Received::Sim(SimMessage::Scan(scan)) => {
                if !self.admit(topic, scan.robot_id, scan.incarnation, scan.message_id) {
                    return;
                }
                self.counters.scans += 1;
                match refusal("scan", self.localizer.on_scan(&scan)) {
                    Some(Refused::ByFilter) => self.counters.scans_not_fused += 1,
                    Some(Refused::ByOdometry) => self.counters.scans_refused += 1,
                    None => {}
                }
                if let (Some(part), Some(estimate)) = (self.task.as_mut(), self.localizer.estimate_at(scan.stamp_ns)) {
                    let base_from_laser = transformer(&part.base_from_laser);
                    let points: Vec<[f64; 2]> = Cloud::from_scan(&scan, 0.05, part.range_max_m)
                        .points
                        .iter()
                        .map(|p| base_from_laser(p.xy))
                        .collect();
                    part.task.on_scan(&points, &estimate.pose, scan.stamp_ns.as_nanos() / 1_000_000);
                }
            }
            Received::Sim(SimMessage::WheelReadings(readings)) => {
                if !self.admit(topic, readings.robot_id, readings.incarnation, readings.message_id) {
                    return;
                }
                self.counters.wheel_readings += 1;
                match refusal("wheel readings", self.localizer.on_wheels(&readings)) {
                    Some(Refused::ByFilter) => self.counters.wheel_readings_not_fused += 1,
                    Some(Refused::ByOdometry) => self.counters.wheel_readings_refused += 1,
                    None => {}
                }
                self.step_task(&readings);
            }
            Received::Sim(SimMessage::SimClock(clock)) => {
                self.clock = Some(self.clock.map_or(clock.stamp_ns, |c| c.max(clock.stamp_ns)));
            }
            Received::Swarm(SwarmMessage::GroundTruth(truth)) => {
                if !self.admit(topic, truth.robot_id, truth.incarnation, truth.message_id) {
                    return;
                }
                self.counters.ground_truth += 1;
                let refounded = self.localizer.fusion().accepted().refounded;
                if refusal("ground truth", self.localizer.on_ground_truth(&truth)).is_some() {
                    self.counters.ground_truth_not_fused += 1;
                }
                if self.localizer.fusion().accepted().refounded > refounded {
                    let p = truth.pose;
                    tracing::warn!(
                        x = p.x,
                        y = p.y,
                        theta = p.theta,
                        "the estimate disagreed with the camera for too many fixes in a row: started again from the camera"
                    );
                }
            }
            Received::Swarm(SwarmMessage::Estop(estop)) => {
                if !self.sequences.observe(topic, estop.incarnation, estop.message_id).is_fresh() {
                    return;
                }
                if estop.engaged {
                    self.counters.estops += 1;
                } else {
                    self.counters.estop_releases += 1;
                }
                if estop.engaged != self.estopped {
                    if estop.engaged {
                        tracing::warn!(sender = estop.robot_id.0, "EMERGENCY STOP: wheels to zero, task paused");
                    } else {
                        tracing::warn!(sender = estop.robot_id.0, "emergency stop released: task resumes");
                    }
                }
                self.estopped = estop.engaged;
                self.estop_changed = Some(estop.engaged);
                let stamp = self.clock.unwrap_or(Stamp(0));
                if let Some(command) = self.task.as_mut().and_then(|p| p.task.on_estop(estop.engaged, stamp)) {
                    self.queue_wheel_command(command);
                }
            }
            Received::Swarm(SwarmMessage::Probe(probe)) if probe.robot_id == self.id => {
                // Our own probes come back; one we did not send claims our id.
                let ours = probe.incarnation == self.incarnation
                    && self.last_probe_id.is_some_and(|last| probe.message_id <= last);
                if !ours {
                    self.counters.spoofed += 1;
                    tracing::warn!(key = %key, "dropped a probe that claims this robot's id");
                }
            }
            Received::Swarm(ref message) if self.is_outsiders(message) => {
                self.counters.unknown_robot += 1;
                tracing::warn!(key = %key, robot = message.robot_id().0, "dropped a message from outside the swarm");
            }
            Received::Swarm(SwarmMessage::Probe(probe)) if self.task.is_some() => {
                if !self.sequences.observe(topic, probe.incarnation, probe.message_id).is_fresh() {
                    self.counters.out_of_sequence += 1;
                    return;
                }
                self.counters.peer_probes += 1;
                let now_ms = self.clock.map_or(0, |c| c.as_nanos() / 1_000_000);
                if let Some(part) = self.task.as_mut() {
                    part.task.on_probe(&probe, now_ms);
                }
            }
            Received::Swarm(message) if self.task.is_some() && matches!(topic, Topic::Task(_)) => {
                if message.robot_id() == self.id {
                    // Our own messages come back; one of another process claims our id.
                    if message.sequence().0 != self.incarnation {
                        self.counters.spoofed += 1;
                        tracing::warn!(key = %key, "dropped a task message that claims this robot's id");
                    }
                    return;
                }
                let (incarnation, message_id) = message.sequence();
                if !self.sequences.observe(topic, incarnation, message_id).is_fresh() {
                    self.counters.out_of_sequence += 1;
                    return;
                }
                self.counters.task_messages_in += 1;
                let now_ms = self.clock.map_or(0, |c| c.as_nanos() / 1_000_000);
                if let Some(part) = self.task.as_mut() {
                    part.task.on_task_message(&message, now_ms);
                }
            }
            other => {
                self.counters.malformed += 1;
                tracing::warn!(key = %key, "unexpected message: {other:?}");
            }
        }
    }

    /// Whether a task message or probe comes from a robot outside the configured swarm (only
    /// with a task: without one the agent listens to no peers).
    fn is_outsiders(&self, message: &SwarmMessage) -> bool {
        let peer_message = matches!(message, SwarmMessage::Probe(_)) || message.term().is_some();
        peer_message && self.task.as_ref().is_some_and(|p| !p.members.contains(&message.robot_id().0))
    }

    /// A liveliness change of a peer.
    fn on_liveliness(&mut self, change: &Liveliness) {
        let (key, alive) = match change {
            Liveliness::Alive(k) => (k, true),
            Liveliness::Gone(k) => (k, false),
        };
        let Ok(Topic::Alive(id)) = Topic::parse(&self.swarm, key) else { return };
        let now_ms = self.clock.map_or(0, |c| c.as_nanos() / 1_000_000);
        if let Some(part) = self.task.as_mut() {
            part.task.on_liveliness(id, alive, now_ms);
        }
    }

    /// At each wheel reading (the robot's control rate): the task loop's step, its messages, and
    /// the wheel command for its twist.
    fn step_task(&mut self, readings: &swarm_protocols::WheelReadings) {
        let Some(part) = self.task.as_mut() else { return };
        let estimate = self.localizer.estimate_at(readings.stamp_ns).map(|e| {
            let covariance: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| e.covariance[(i, j)]));
            (e.pose, covariance)
        });
        let command = part.task.on_wheels(readings, estimate);
        let key = Topic::Task(self.id).key(&self.swarm);
        for message in part.task.take_outgoing() {
            match message.encode() {
                Ok(payload) => {
                    self.outgoing.push((key.clone(), payload));
                    self.counters.task_messages_out += 1;
                }
                Err(e) => tracing::error!("refused to publish a task message: {e}"),
            }
        }
        if let Some(command) = command {
            self.queue_wheel_command(command);
        }
    }

    fn queue_wheel_command(&mut self, command: swarm_protocols::WheelCommands) {
        self.counters.wheel_commands += 1;
        self.wheel_out.push(command);
    }

    /// The probe due at the current clock, if one is due.
    fn due_probe(&mut self) -> Option<Probe> {
        let now = self.clock?;
        if now < self.next_probe {
            return None;
        }
        let period = self.probe_period_ns;
        self.next_probe = Stamp((now.as_nanos() / period + 1) * period);
        let Some(estimate) = self.localizer.estimate_at(now) else {
            self.counters.probes_skipped_uninitialised += 1;
            return None;
        };
        let rows: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| estimate.covariance[(i, j)]));
        let Ok(covariance) = Covariance3::symmetrized(rows) else {
            tracing::error!("the filter's covariance is not valid: {rows:?}");
            return None;
        };
        Some(Probe {
            robot_id: self.id,
            incarnation: self.probe_counter.incarnation(),
            message_id: self.probe_counter.next_id(),
            stamp_ns: now,
            pose: estimate.pose,
            covariance,
            source: PoseSource::Fused,
        })
    }

    fn report(&self) -> serde_json::Value {
        let fusion = self.localizer.fusion();
        serde_json::json!({
            "robot": self.id.0,
            "clock_s": self.clock.map(|c| c.as_secs_f64()),
            "counters": self.counters,
            "fusion_accepted": fusion.accepted(),
            "fusion_rejections": fusion.rejections(),
            "estimate": self.localizer.estimate().map(|e| [e.pose.x, e.pose.y, e.pose.theta]),
            "estopped": self.estopped,
            "task": self.task.as_ref().map(|p| serde_json::json!({
                "state": format!("{:?}", p.task.state()),
                "term": p.task.node().term(),
                "master": p.task.node().master(),
                "done": p.task.node().done(),
                "object": p.task.node().persistent().object,
                "follow": p.task.status().map(|s| format!("{s:?}")),
                "plan_failures": p.task.plan_failures(),
            })),
        })
    }
}

/// Who refused an input.
enum Refused {
    /// The filter (gate, age, covariance): the odometry took it.
    ByFilter,
    /// Wheel or LiDAR odometry.
    ByOdometry,
}

/// Who refused `result`'s input, if anyone, after logging it.
fn refusal<T>(what: &str, result: Result<T, LocalizeError>) -> Option<Refused> {
    match result.err()? {
        LocalizeError::Fusion(reason) => {
            tracing::info!("{what} not fused: {reason}");
            Some(Refused::ByFilter)
        }
        other => {
            tracing::warn!("{what} refused: {other}");
            Some(Refused::ByOdometry)
        }
    }
}

/// The next sample of an optional subscription (pending forever without one).
async fn recv_optional<S: Subscriber>(subscriber: &mut Option<S>) -> Option<Sample> {
    match subscriber {
        Some(s) => s.recv().await,
        None => std::future::pending().await,
    }
}

/// The next change of an optional liveliness watch (pending forever without one).
async fn watch_optional<W: LivelinessWatcher>(watcher: &mut Option<W>) -> Option<Liveliness> {
    match watcher {
        Some(w) => w.recv().await,
        None => std::future::pending().await,
    }
}

/// What the agent runs with.
pub struct Setup {
    /// The localizer.
    pub localizer: LocalizerConfig,
    /// Probes per second.
    pub probe_rate_hz: f64,
    /// The swarm's task, if any.
    pub task: Option<TaskLoopConfig>,
    /// Whether the task drives the wheels (the simulator's, or the servos with real hardware).
    pub drive: bool,
    /// The real robot's devices (`--hardware real`); `None`: the simulator over Zenoh.
    pub hardware: Option<HardwareConfig>,
}

/// Where sensor data comes from.
enum Source<S: Subscriber> {
    /// `swarm-sim serve`: scans, wheel readings and the clock over Zenoh.
    Sim { scans: S, wheels: S, clock: S },
    /// This robot's serial devices; the clock is the wall clock.
    Real(Hardware),
}

/// What woke the loop.
enum Input {
    Sample(Option<Sample>),
    Device(Option<Event>),
}

impl<S: Subscriber> Source<S> {
    async fn next(&mut self) -> Input {
        match self {
            Source::Sim { scans, wheels, clock } => Input::Sample(tokio::select! {
                s = scans.recv() => s,
                s = wheels.recv() => s,
                s = clock.recv() => s,
            }),
            Source::Real(hardware) => Input::Device(hardware.events.recv().await),
        }
    }
}

/// Runs the agent until a signal or `--duration-s`.
pub async fn run(args: Args, setup: Setup) -> Result<()> {
    let Setup { localizer: config, probe_rate_hz, task, drive, hardware } = setup;
    let swarm = SwarmName::new(&args.swarm).context("--swarm")?;
    let id = RobotId(args.id.unwrap_or_default());
    let incarnation = incarnation_at(Stamp::now_wall_clock());
    // The devices first: a robot whose servos or LiDAR do not answer must not join the swarm.
    let hardware = match hardware {
        Some(h) => Some(
            tokio::task::spawn_blocking(move || Hardware::start(&h, id, incarnation))
                .await
                .context("starting the devices")??,
        ),
        None => None,
    };
    let bus = ZenohBus::open(&args.zenoh.to_config()).await.context("opening the Zenoh session")?;
    let mut source = match hardware {
        Some(h) => Source::Real(h),
        None => Source::Sim {
            scans: bus.subscribe(&Topic::SimScan(id).key(&swarm)).await?,
            wheels: bus.subscribe(&Topic::SimWheels(id).key(&swarm)).await?,
            clock: bus.subscribe(&Topic::SimClock.key(&swarm)).await?,
        },
    };
    let mut truth = bus.subscribe(&Topic::GroundTruth(id).key(&swarm)).await?;
    let mut estop = bus.subscribe(&Topic::Estop.key(&swarm)).await?;
    let token = bus.declare_liveliness(&Topic::Alive(id).key(&swarm)).await?;
    let with_task = task.is_some();
    let mut peer_probes =
        if with_task { Some(bus.subscribe(&Pattern::AllProbes.key_expr(&swarm)).await?) } else { None };
    let mut tasks = if with_task { Some(bus.subscribe(&Pattern::AllTasks.key_expr(&swarm)).await?) } else { None };
    let mut alive =
        if with_task { Some(bus.watch_liveliness(&Pattern::AllAlive.key_expr(&swarm)).await?) } else { None };
    let task_config_members = task.as_ref().map(|t| t.swarm.clone()).unwrap_or_default();
    let task = task.map(|task_config| {
        let task = TaskLoop::new(id, task_config, Default::default(), incarnation, 0);
        let task = if drive {
            task.with_drive(TwistDrive::new(id, config.drive.clone(), incarnation, &WheelSpeedConfig::default()))
        } else {
            task
        };
        TaskPart {
            task,
            members: task_config_members.clone(),
            base_from_laser: config.lidar.base_from_laser,
            range_max_m: config.lidar.range_max_m,
        }
    });
    let probe_key = Topic::Probe(id).key(&swarm);
    let command_key = Topic::SimCommand(id).key(&swarm);
    let mut agent = Agent {
        id,
        swarm,
        localizer: Localizer::new(config),
        counters: Counters::default(),
        sequences: swarm_protocols::SequenceTracker::new(),
        probe_counter: MessageCounter::new(incarnation),
        last_probe_id: None,
        incarnation,
        probe_period_ns: (1e9 / probe_rate_hz).round().max(1.0) as u64,
        next_probe: Stamp(0),
        clock: None,
        task,
        estopped: false,
        outgoing: Vec::new(),
        wheel_out: Vec::new(),
        estop_changed: None,
    };
    let hardware_mode = if matches!(source, Source::Real(_)) { "real" } else { "sim" };
    println!(
        "{}",
        serde_json::json!({"event": "ready", "robot": id.0, "hardware": hardware_mode, "probe_key": probe_key, "probe_rate_hz": probe_rate_hz, "zenoh_id": bus.id()})
    );
    tracing::info!(robot = id.0, probe_rate_hz, hardware = hardware_mode, "agent running");
    let mut sigint = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())
        .context("installing the SIGINT handler")?;
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    let end = args.duration_s.map(|s| Stamp((s * 1e9) as u64));
    let started = Stamp::now_wall_clock();
    let mut last_report = Instant::now();
    let mut fault: Option<String> = None;
    let reason = loop {
        let mut from_device = false;
        let sample = tokio::select! {
            input = source.next() => match input {
                Input::Sample(s) => s,
                Input::Device(Some(Event::Fault(why))) => {
                    fault = Some(why);
                    break "a device failed";
                }
                Input::Device(Some(event)) => {
                    // The robot's own devices: the wall clock is its clock.
                    let now = Stamp::now_wall_clock();
                    agent.clock = Some(agent.clock.map_or(now, |c| c.max(now)));
                    let (topic, received) = match event {
                        Event::Scan(scan) => (Topic::SimScan(id), Received::Sim(SimMessage::Scan(scan))),
                        Event::Wheels(w) => (Topic::SimWheels(id), Received::Sim(SimMessage::WheelReadings(w))),
                        Event::Fault(_) => unreachable!("handled above"),
                    };
                    agent.on_message(topic, received, "device");
                    from_device = true;
                    None
                }
                Input::Device(None) => break "the devices stopped",
            },
            s = truth.recv() => s,
            s = estop.recv() => s,
            s = recv_optional(&mut peer_probes) => s,
            s = recv_optional(&mut tasks) => s,
            change = watch_optional(&mut alive) => {
                match change {
                    Some(change) => agent.on_liveliness(&change),
                    None => break "the Zenoh session closed",
                }
                continue;
            }
            _ = sigint.recv() => break "SIGINT",
            _ = sigterm.recv() => break "SIGTERM",
        };
        match sample {
            Some(sample) => agent.on_sample(&sample),
            None if from_device => {}
            None => break "the Zenoh session closed",
        }
        for (key, payload) in std::mem::take(&mut agent.outgoing) {
            bus.publish(&key, payload).await?;
        }
        if let Source::Real(hardware) = &source {
            if let Some(engaged) = agent.estop_changed.take() {
                hardware.estop(engaged);
            }
            for command in std::mem::take(&mut agent.wheel_out) {
                hardware.command(command.moving_speed_raw);
            }
        } else {
            agent.estop_changed = None;
            for command in std::mem::take(&mut agent.wheel_out) {
                match SimMessage::WheelCommands(command).encode() {
                    Ok(payload) => bus.publish(&command_key, payload).await?,
                    Err(e) => tracing::error!("refused to publish a wheel command: {e}"),
                }
            }
        }
        if let Some(probe) = agent.due_probe() {
            let probe_id = probe.message_id;
            let payload = SwarmMessage::Probe(probe).encode().context("encoding a probe")?;
            bus.publish(&probe_key, payload).await?;
            agent.counters.probes += 1;
            agent.last_probe_id = Some(probe_id);
        }
        if last_report.elapsed() >= REPORT_EVERY {
            last_report = Instant::now();
            let mut report = agent.report();
            if let Source::Real(hardware) = &mut source {
                report["devices"] = serde_json::to_value(hardware.stats()).unwrap_or_default();
                if !hardware.guard_alive() {
                    tracing::error!("the wheel guard is gone: a crash of this agent would leave the wheels turning");
                }
            }
            tracing::info!("{report}");
        }
        // The duration counts from the start on the wall clock, from zero on the sim clock.
        let elapsed = match &source {
            Source::Real(_) => agent.clock.map(|c| Stamp(c.0.saturating_sub(started.0))),
            Source::Sim { .. } => agent.clock,
        };
        if end.zip(elapsed).is_some_and(|(end, now)| now >= end) {
            break "duration reached";
        }
    };
    drop(token);
    let mut summary = agent.report();
    if let Source::Real(hardware) = source {
        summary["devices"] = serde_json::to_value(hardware.stats()).unwrap_or_default();
        tokio::task::spawn_blocking(move || hardware.shutdown()).await.context("stopping the devices")?;
    }
    summary["event"] = "stopped".into();
    summary["reason"] = reason.into();
    if let Some(why) = &fault {
        summary["fault"] = why.clone().into();
    }
    tracing::info!("stopped ({reason})");
    println!("{summary}");
    bus.close().await?;
    match fault {
        Some(why) => anyhow::bail!("{why}"),
        None => Ok(()),
    }
}

//! The agent's event loop over Zenoh: decode, check the sender, hand to the localizer, publish
//! probes on the robot's clock, count everything dropped.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use swarm_agent::localizer::{LocalizeError, Localizer, LocalizerConfig};
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::{
    decode_on_key, incarnation_at, Bus, Covariance3, MessageCounter, PoseSource, Probe, Received, RobotId, Sample,
    SimMessage, Stamp, Subscriber, SwarmMessage, SwarmName, Topic,
};

use crate::Args;

const REPORT_EVERY: Duration = Duration::from_secs(5);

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
    malformed: u64,
    wrong_robot: u64,
    out_of_sequence: u64,
    probes: u64,
    probes_skipped_uninitialised: u64,
}

struct Agent {
    id: RobotId,
    swarm: SwarmName,
    localizer: Localizer,
    counters: Counters,
    sequences: swarm_protocols::SequenceTracker<Topic>,
    probe_counter: MessageCounter,
    probe_period_ns: u64,
    next_probe: Stamp,
    clock: Option<Stamp>,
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
                self.counters.malformed += 1;
                tracing::warn!(key = %sample.key, "dropped a malformed message: {err}");
                return;
            }
        };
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
            }
            Received::Sim(SimMessage::SimClock(clock)) => {
                self.clock = Some(self.clock.map_or(clock.stamp_ns, |c| c.max(clock.stamp_ns)));
            }
            Received::Swarm(SwarmMessage::GroundTruth(truth)) => {
                if !self.admit(topic, truth.robot_id, truth.incarnation, truth.message_id) {
                    return;
                }
                self.counters.ground_truth += 1;
                if refusal("ground truth", self.localizer.on_ground_truth(&truth)).is_some() {
                    self.counters.ground_truth_not_fused += 1;
                }
            }
            other => {
                self.counters.malformed += 1;
                tracing::warn!(key = %sample.key, "unexpected message: {other:?}");
            }
        }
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

/// Runs the agent until a signal or `--duration-s`.
pub async fn run(args: Args, config: LocalizerConfig, probe_rate_hz: f64) -> Result<()> {
    let swarm = SwarmName::new(&args.swarm).context("--swarm")?;
    let id = RobotId(args.id);
    let bus = ZenohBus::open(&args.zenoh.to_config()).await.context("opening the Zenoh session")?;
    let mut scans = bus.subscribe(&Topic::SimScan(id).key(&swarm)).await?;
    let mut wheels = bus.subscribe(&Topic::SimWheels(id).key(&swarm)).await?;
    let mut clock = bus.subscribe(&Topic::SimClock.key(&swarm)).await?;
    let mut truth = bus.subscribe(&Topic::GroundTruth(id).key(&swarm)).await?;
    let token = bus.declare_liveliness(&Topic::Alive(id).key(&swarm)).await?;
    let probe_key = Topic::Probe(id).key(&swarm);
    let mut agent = Agent {
        id,
        swarm,
        localizer: Localizer::new(config),
        counters: Counters::default(),
        sequences: swarm_protocols::SequenceTracker::new(),
        probe_counter: MessageCounter::new(incarnation_at(Stamp::now_wall_clock())),
        probe_period_ns: (1e9 / probe_rate_hz).round().max(1.0) as u64,
        next_probe: Stamp(0),
        clock: None,
    };
    println!(
        "{}",
        serde_json::json!({"event": "ready", "robot": id.0, "probe_key": probe_key, "probe_rate_hz": probe_rate_hz, "zenoh_id": bus.id()})
    );
    tracing::info!(robot = id.0, probe_rate_hz, "agent running");
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    let end = args.duration_s.map(|s| Stamp((s * 1e9) as u64));
    let mut last_report = Instant::now();
    let reason = loop {
        let sample = tokio::select! {
            s = scans.recv() => s,
            s = wheels.recv() => s,
            s = clock.recv() => s,
            s = truth.recv() => s,
            _ = tokio::signal::ctrl_c() => break "SIGINT",
            _ = sigterm.recv() => break "SIGTERM",
        };
        let Some(sample) = sample else { break "the Zenoh session closed" };
        agent.on_sample(&sample);
        if let Some(probe) = agent.due_probe() {
            let payload = SwarmMessage::Probe(probe).encode().context("encoding a probe")?;
            bus.publish(&probe_key, payload).await?;
            agent.counters.probes += 1;
        }
        if last_report.elapsed() >= REPORT_EVERY {
            last_report = Instant::now();
            tracing::info!("{}", agent.report());
        }
        if end.zip(agent.clock).is_some_and(|(end, now)| now >= end) {
            break "duration reached";
        }
    };
    drop(token);
    let mut summary = agent.report();
    summary["event"] = "stopped".into();
    summary["reason"] = reason.into();
    tracing::info!("stopped ({reason})");
    println!("{summary}");
    bus.close().await?;
    Ok(())
}

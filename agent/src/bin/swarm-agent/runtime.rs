//! The agent's event loop over Zenoh: feeds the bus's samples and the devices' readings to the
//! decision core (`swarm_agent::node::AgentNode`), and carries out what it asks: publish, drive
//! the wheels, log.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use swarm_agent::localizer::LocalizerConfig;
use swarm_agent::node::{AgentNode, Input as NodeInput, Level, NodeConfig, Output};
use swarm_agent::task_loop::TaskLoopConfig;
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::{
    incarnation_at, Bus, Liveliness, Pattern, RobotId, Sample, SimMessage, Stamp, Subscriber, SwarmMessage, SwarmName,
    Topic,
};

use crate::durable::Durable;
use crate::hardware::{Event, Hardware, HardwareConfig};
use crate::sources::{recv_optional, watch_optional, Input, Source};
use crate::Args;

const REPORT_EVERY: Duration = Duration::from_secs(5);

/// Handling one input longer than this, milliseconds, is logged: the loop held everything else.
const SLOW_INPUT_MS: f64 = 100.0;

/// Feeds one input to the node, timing it: everything queues behind one input (readings older
/// than the filter's history are then refused, and the swarm's leases may run out).
fn timed(origin: &str, handle: impl FnOnce()) {
    let started = Instant::now();
    handle();
    let ms = started.elapsed().as_secs_f64() * 1e3;
    if ms > SLOW_INPUT_MS {
        tracing::warn!(origin, ms = ms.round(), "one input held the agent's loop");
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
    /// Where the task's election state is kept (with a task).
    pub state_dir: Option<PathBuf>,
}

/// Runs the agent until a signal or `--duration-s`.
pub async fn run(args: Args, setup: Setup) -> Result<()> {
    let Setup { localizer: config, probe_rate_hz, task, drive, hardware, state_dir } = setup;
    let swarm = SwarmName::new(&args.swarm).context("--swarm")?;
    let id = RobotId(args.id.unwrap_or_default());
    // The state file before anything else: the task does not start on a guess.
    let wait_ms = task.as_ref().map_or(0, |t| t.task.amnesia_wait_ms());
    let (mut durable, task_state) = match (&task, state_dir) {
        (Some(_), Some(dir)) => {
            let (durable, state) = Durable::open(dir, id, &swarm, wait_ms, args.abort_after_vote_write)?;
            (Some(durable), state)
        }
        _ => (None, None),
    };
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
    let mut estop = bus.subscribe(&Pattern::AllEstops.key_expr(&swarm)).await?;
    let token = bus.declare_liveliness(&Topic::Alive(id).key(&swarm)).await?;
    let with_task = task.is_some();
    let mut peer_probes =
        if with_task { Some(bus.subscribe(&Pattern::AllProbes.key_expr(&swarm)).await?) } else { None };
    let mut tasks = if with_task { Some(bus.subscribe(&Pattern::AllTasks.key_expr(&swarm)).await?) } else { None };
    let mut alive =
        if with_task { Some(bus.watch_liveliness(&Pattern::AllAlive.key_expr(&swarm)).await?) } else { None };
    let probe_key = Topic::Probe(id).key(&swarm);
    let task_key = Topic::Task(id).key(&swarm);
    let command_key = Topic::SimCommand(id).key(&swarm);
    let mut amnesia_wait = durable.is_some() && task_state.is_none();
    let mut node = AgentNode::new(NodeConfig {
        id,
        swarm,
        incarnation,
        localizer: config,
        probe_rate_hz,
        task,
        drive,
        task_state,
    });
    let hardware_mode = if matches!(source, Source::Real(_)) { "real" } else { "sim" };
    println!(
        "{}",
        serde_json::json!({"event": "ready", "robot": id.0, "hardware": hardware_mode, "probe_key": probe_key, "probe_rate_hz": probe_rate_hz, "zenoh_id": bus.id()})
    );
    if let Some(durable) = durable.as_ref().filter(|_| amnesia_wait) {
        println!("{}", serde_json::json!({"event": "amnesia_wait", "path": durable.path(), "wait_ms": wait_ms}));
    }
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
        // A bus sample, or nothing when the input was handled already.
        let sample: Option<Option<Sample>> = tokio::select! {
            input = source.next() => match input {
                Input::Sample(sample) => Some(sample),
                Input::Device(Some(event)) => {
                    // The robot's own devices: the wall clock is its clock.
                    node.handle(NodeInput::Tick(Stamp::now_wall_clock()));
                    let input = match event {
                        Event::Scan(scan) => NodeInput::Scan(scan),
                        Event::Wheels(readings) => NodeInput::Wheels(readings),
                        Event::Fault(why) => NodeInput::DeviceFault(why),
                    };
                    timed("device", || node.handle(input));
                    None
                }
                Input::Device(None) => break "the devices stopped",
            },
            sample = truth.recv() => Some(sample),
            sample = estop.recv() => Some(sample),
            sample = recv_optional(&mut peer_probes) => Some(sample),
            sample = recv_optional(&mut tasks) => Some(sample),
            change = watch_optional(&mut alive) => {
                let (key, alive) = match change {
                    Some(Liveliness::Alive(key)) => (key, true),
                    Some(Liveliness::Gone(key)) => (key, false),
                    None => break "the Zenoh session closed",
                };
                node.handle(NodeInput::Liveliness { key, alive });
                None
            }
            _ = sigint.recv() => break "SIGINT",
            _ = sigterm.recv() => break "SIGTERM",
        };
        match sample {
            Some(Some(sample)) => timed(&sample.key, || node.on_sample(&sample.key, &sample.payload)),
            Some(None) => break "the Zenoh session closed",
            None => {}
        }
        // What the task's messages depend on is on disk before they leave.
        let stored = match (durable.as_mut(), node.task()) {
            (Some(durable), Some(task)) => task.node().durable_state().is_none_or(|state| durable.sync(state)),
            _ => true,
        };
        if let Some(task) = node.task().filter(|t| amnesia_wait && !t.node().in_amnesia_wait()) {
            amnesia_wait = false;
            tracing::info!(
                term = task.node().term(),
                "amnesia wait over: this robot votes again, in terms after this one"
            );
        }
        for output in node.drain() {
            match output {
                Output::Task(_) if !stored => {}
                Output::Probe(probe) => {
                    let payload = SwarmMessage::Probe(probe).encode().context("encoding a probe")?;
                    bus.publish(&probe_key, payload).await?;
                }
                Output::Task(message) => match message.encode() {
                    Ok(payload) => bus.publish(&task_key, payload).await?,
                    Err(e) => tracing::error!("refused to publish a task message: {e}"),
                },
                Output::WheelCommand(command) => match &source {
                    Source::Real(hardware) => hardware.command(command.moving_speed_raw),
                    Source::Sim { .. } => match SimMessage::WheelCommands(command).encode() {
                        Ok(payload) => bus.publish(&command_key, payload).await?,
                        Err(e) => tracing::error!("refused to publish a wheel command: {e}"),
                    },
                },
                Output::Estop(engaged) => {
                    if let Source::Real(hardware) = &source {
                        hardware.estop(engaged);
                    }
                }
                Output::Event(event) => match event.level() {
                    Level::Info => tracing::info!("{event}"),
                    Level::Warn => tracing::warn!("{event}"),
                    Level::Error => tracing::error!("{event}"),
                },
                Output::Shutdown(why) => fault = Some(why),
            }
        }
        if fault.is_some() {
            break "a device failed";
        }
        if last_report.elapsed() >= REPORT_EVERY {
            last_report = Instant::now();
            let mut report = node.report();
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
            Source::Real(_) => node.clock().map(|c| Stamp(c.0.saturating_sub(started.0))),
            Source::Sim { .. } => node.clock(),
        };
        if end.zip(elapsed).is_some_and(|(end, now)| now >= end) {
            break "duration reached";
        }
    };
    drop(token);
    let mut summary = node.report();
    if let Source::Real(hardware) = source {
        summary["devices"] = serde_json::to_value(hardware.stats()).unwrap_or_default();
        tokio::task::spawn_blocking(move || hardware.shutdown()).await.context("stopping the devices")?;
    }
    summary["event"] = "stopped".into();
    summary["reason"] = reason.into();
    tracing::info!("stopped ({reason})");
    println!("{summary}");
    bus.close().await?;
    match fault {
        Some(why) => anyhow::bail!("{why}"),
        None => Ok(()),
    }
}

//! The LiDAR thread: the device opened, checked (info, health, a scan mode that streams
//! capsules, dense or express) and started, then the capsule stream read into `Scan` messages, a silent stream
//! restarted, and the motor stopped when the thread ends.

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use swarm_agent::rplidar::driver::{Lidar, LidarError, Scanner};
use swarm_agent::serial;
use swarm_protocols::{MessageCounter, Stamp};
use swarm_robot::rplidar::CapsuleKind;

use super::{lock, Event, LidarSettings, Rate, ThreadContext};

/// Opens the LiDAR, checks it and starts its express scan (dense or legacy capsules).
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
    let capsules = |t: u8| CapsuleKind::of_answer(t).is_some();
    if let Some(m) = modes.iter().find(|m| m.id == mode && !capsules(m.answer_type)) {
        let choices: Vec<String> =
            modes.iter().filter(|m| capsules(m.answer_type)).map(|m| format!("{} ({})", m.id, m.name)).collect();
        bail!(
            "LiDAR scan mode {} ({}) streams answer type 0x{:02X}; this driver reads the express scan's capsules (0x85 dense, 0x82 express): set hardware.lidar.scan_mode to one of {choices:?}",
            m.id,
            m.name,
            m.answer_type
        );
    }
    lidar.set_motor_rpm(l.motor_rpm)?;
    let kind = lidar.start_express_scan(mode)?;
    let about = serde_json::json!({
        "port": l.port, "model": info.model, "firmware": format!("{}.{:02}", info.firmware.0, info.firmware.1),
        "capsules": format!("{kind:?}"), "hardware": info.hardware, "serial": info.serial, "health": health.status, "scan_mode": mode,
    "scan_modes": modes.iter().map(|m| serde_json::json!({"id": m.id, "name": m.name, "us_per_sample": m.us_per_sample,
            "max_distance_m": m.max_distance_m, "answer_type": m.answer_type})).collect::<Vec<_>>(),
    });
    tracing::info!("LiDAR scanning: {about}");
    Ok((lidar.into_scanner(kind, l.turns, Duration::from_secs(1)), about))
}

pub(super) fn lidar_loop(mut scanner: Scanner<serialport::TTYPort>, l: &LidarSettings, context: &ThreadContext) {
    let mut counter = MessageCounter::new(context.incarnation);
    let mut quiet = Instant::now();
    let mut rate = Rate::new();
    while !context.stopping() {
        let turns = match scanner.poll(Duration::from_millis(20), || Stamp::now_wall_clock().as_nanos(), &mut quiet) {
            Ok(t) => t,
            Err(LidarError::StreamSilent(ms)) if lock(&context.stats).lidar_restarts < 3 => {
                tracing::warn!("the LiDAR sent nothing for {ms} ms: restarting its scan");
                lock(&context.stats).lidar_restarts += 1;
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
                        context.fault(format!("the LiDAR could not restart: {e:#}"));
                        return;
                    }
                }
            }
            Err(e) => {
                context.fault(format!("the LiDAR failed: {e}"));
                return;
            }
        };
        for turn in turns {
            let scan = turn.into_scan(context.robot, &mut counter, l.range_min_m, l.range_max_m);
            context.deliver(Event::Scan(scan));
            let scan_hz = rate.tick();
            let mut st = lock(&context.stats);
            if let Some(hz) = scan_hz {
                st.scan_hz = hz;
            }
        }
        let mut st = lock(&context.stats);
        st.stream = scanner.stream_stats();
        st.turns = scanner.turn_stats();
    }
    match scanner.stop() {
        Ok(_) => tracing::info!("LiDAR stopped"),
        Err(e) => tracing::error!("could not stop the LiDAR: {e}"),
    }
}

//! The servo thread: the bus opened and every servo set up, then sweeps at the configured rate,
//! wheel commands and the emergency stop as they come, the watchdog, and the wheels stopped
//! when the thread ends.

use std::sync::mpsc as std_mpsc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use swarm_agent::dynamixel::bus::Bus;
use swarm_agent::dynamixel::wheels::WheelServos;
use swarm_agent::serial;
use swarm_protocols::{MessageCounter, Stamp, WheelReadings};

use super::{lock, Event, Rate, Request, ServoSettings, ThreadContext};

/// Opens the servo bus and sets every servo up.
pub fn open_servos(s: &ServoSettings) -> Result<WheelServos<serialport::TTYPort>> {
    // A wheel guard of an agent that just ended may still hold the port for a few milliseconds.
    let port = serial::open_waiting(&s.port, s.baud, Duration::from_secs(1))?;
    setup_servos(Bus::new(port, s.bus), s)
}

/// Sets every servo of `bus` up for the wheels.
pub fn setup_servos(bus: Bus<serialport::TTYPort>, s: &ServoSettings) -> Result<WheelServos<serialport::TTYPort>> {
    let mut wheels = WheelServos::new(bus, s.wheels.clone()).context("hardware.servos")?;
    match wheels.setup() {
        Ok(models) => {
            tracing::info!(port = %s.port, ids = ?s.wheels.ids, ?models, "servos in wheel mode, return delay 0")
        }
        Err((id, e)) => bail!("servo {id} on {} could not be set up: {e}", s.port),
    }
    Ok(wheels)
}

pub(super) fn servo_loop(
    mut wheels: WheelServos<serialport::TTYPort>,
    s: &ServoSettings,
    requests: std_mpsc::Receiver<Request>,
    context: &ThreadContext,
) {
    let period = Duration::from_secs_f64(1.0 / s.sample_rate_hz);
    let mut counter = MessageCounter::new(context.incarnation);
    let mut next = Instant::now();
    let mut rate = Rate::new();
    let mut failing_since: Option<Instant> = None;
    while !context.stopping() {
        // Commands as they come until the next sweep is due.
        let wait = next.saturating_duration_since(Instant::now());
        let result = match requests.recv_timeout(wait) {
            Ok(Request::Command(words)) => wheels.command(&words, Instant::now()),
            Ok(Request::Estop(engaged)) => wheels.set_estop(engaged),
            Err(std_mpsc::RecvTimeoutError::Timeout) => Ok(()),
            Err(std_mpsc::RecvTimeoutError::Disconnected) => break,
        };
        if let Err(e) = result.and_then(|_| wheels.check_watchdog(Instant::now()).map(|_| ())) {
            context.fault(format!("the servo bus failed: {e}"));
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
                robot_id: context.robot,
                incarnation: context.incarnation,
                message_id: counter.next_id(),
                stamp,
                wheels: all,
            };
            context.deliver(Event::Wheels(message));
        } else if failing_since.get_or_insert_with(Instant::now).elapsed() > Duration::from_secs(1) {
            let _ = wheels.stop();
            context.fault(format!("servos have not all answered for 1 s (last: {errors:?})"));
            break;
        }
        let sweep_hz = rate.tick();
        let mut st = lock(&context.stats);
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

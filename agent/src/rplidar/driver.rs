//! The RPLidar on a port: stop, probe (info, health, the scan modes), motor speed, the dense
//! scan started and stopped, and the capsule stream read into turns.

use std::io;
use std::time::{Duration, Instant};

use super::turns::{Turn, TurnAssembler, TurnConfig, TurnStats};
use crate::serial::{read_some, Port};
use swarm_robot::rplidar::{
    answer, conf, conf_data, conf_name, conf_payload, conf_u32, request, CapsuleKind, CapsuleStream, Command,
    Descriptor, DeviceInfo, Health, ProtocolError, ScanMode, StreamStats, DESCRIPTOR_LEN,
};

/// Why the device was refused.
#[derive(Debug, thiserror::Error)]
pub enum LidarError {
    /// The port failed.
    #[error("serial port: {0}")]
    Io(#[from] io::Error),
    /// The device's bytes do not follow the protocol.
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// No answer in time.
    #[error("the LiDAR did not answer {what} within {timeout_ms} ms")]
    Silent {
        /// The request.
        what: &'static str,
        /// How long we waited.
        timeout_ms: u64,
    },
    /// An answer of another type than the request's.
    #[error("the LiDAR answered {what} with type 0x{got:02X} (expected 0x{expected:02X})")]
    WrongAnswer {
        /// The request.
        what: &'static str,
        /// The type expected.
        expected: u8,
        /// The type received.
        got: u8,
    },
    /// The device reports an error state.
    #[error("the LiDAR reports an error (health status {status}, code 0x{code:04X}): power-cycle it")]
    Unhealthy {
        /// Its status.
        status: u8,
        /// Its error code.
        code: u16,
    },
    /// The scan stream stopped.
    #[error("the LiDAR sent nothing for {0} ms while scanning")]
    StreamSilent(u64),
}

/// A LiDAR on `port`.
pub struct Lidar<P: Port> {
    port: P,
    timeout: Duration,
    buffer: Vec<u8>,
}

impl<P: Port> Lidar<P> {
    /// The device on an open port; `timeout` bounds each answer.
    pub fn new(port: P, timeout: Duration) -> Self {
        Self { port, timeout, buffer: vec![0; 4096] }
    }

    fn send(&mut self, command: Command, payload: &[u8]) -> Result<(), LidarError> {
        self.port.write_all(&request(command, payload)?)?;
        self.port.flush()?;
        Ok(())
    }

    /// Leaves any scan, and drops whatever the device had sent.
    pub fn stop(&mut self) -> Result<(), LidarError> {
        self.send(Command::Stop, &[])?;
        // The protocol asks for at least 1 ms before the next request; let the stream drain.
        std::thread::sleep(Duration::from_millis(20));
        self.port.discard_input()?;
        Ok(())
    }

    /// Reads exactly `n` bytes within the timeout.
    fn read_exact(&mut self, n: usize, what: &'static str) -> Result<Vec<u8>, LidarError> {
        let deadline = Instant::now() + self.timeout;
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(LidarError::Silent { what, timeout_ms: self.timeout.as_millis() as u64 });
            }
            self.port.set_read_timeout(left.max(Duration::from_millis(1)))?;
            let want = (n - out.len()).min(self.buffer.len());
            let got = read_some(&mut self.port, &mut self.buffer[..want])?;
            out.extend_from_slice(&self.buffer[..got]);
        }
        Ok(out)
    }

    /// A request and its single answer of type `expected`.
    fn ask(
        &mut self,
        command: Command,
        payload: &[u8],
        expected: u8,
        what: &'static str,
    ) -> Result<Vec<u8>, LidarError> {
        self.send(command, payload)?;
        let descriptor = Descriptor::decode(&self.read_exact(DESCRIPTOR_LEN, what)?)?;
        if descriptor.data_type != expected {
            return Err(LidarError::WrongAnswer { what, expected, got: descriptor.data_type });
        }
        self.read_exact(descriptor.length as usize, what)
    }

    /// Model, firmware, hardware and serial number.
    pub fn info(&mut self) -> Result<DeviceInfo, LidarError> {
        Ok(DeviceInfo::decode(&self.ask(Command::GetInfo, &[], answer::DEVICE_INFO, "GET_INFO")?)?)
    }

    /// The health; an error state is refused.
    pub fn health(&mut self) -> Result<Health, LidarError> {
        let health = Health::decode(&self.ask(Command::GetHealth, &[], answer::DEVICE_HEALTH, "GET_HEALTH")?)?;
        if health.status >= 2 {
            return Err(LidarError::Unhealthy { status: health.status, code: health.error_code });
        }
        Ok(health)
    }

    /// One configuration entry's data (`mode` for the per-mode entries).
    fn conf(&mut self, entry: u32, mode: Option<u16>, what: &'static str) -> Result<Vec<u8>, LidarError> {
        let answer = self.ask(Command::GetLidarConf, &conf_payload(entry, mode), answer::LIDAR_CONF, what)?;
        Ok(conf_data(entry, &answer)?.to_vec())
    }

    /// The id of the device's typical (recommended) scan mode.
    pub fn typical_scan_mode(&mut self) -> Result<u16, LidarError> {
        let what = "the typical scan mode";
        Ok(conf_u32(&self.conf(conf::SCAN_MODE_TYPICAL, None, what)?, what)? as u16)
    }

    /// Every scan mode the device offers.
    pub fn scan_modes(&mut self) -> Result<Vec<ScanMode>, LidarError> {
        let count = conf_u32(&self.conf(conf::SCAN_MODE_COUNT, None, "the scan mode count")?, "the scan mode count")?;
        (0..count.min(32) as u16)
            .map(|id| {
                let value = |l: &mut Self, entry, what| -> Result<u32, LidarError> {
                    Ok(conf_u32(&l.conf(entry, Some(id), what)?, what)?)
                };
                Ok(ScanMode {
                    id,
                    name: conf_name(&self.conf(conf::SCAN_MODE_NAME, Some(id), "a scan mode's name")?),
                    us_per_sample: f64::from(value(self, conf::SCAN_MODE_US_PER_SAMPLE, "a mode's sample time")?)
                        / 256.0,
                    max_distance_m: f64::from(value(self, conf::SCAN_MODE_MAX_DISTANCE, "a mode's range")?) / 256.0,
                    answer_type: value(self, conf::SCAN_MODE_ANS_TYPE, "a mode's answer type")? as u8,
                })
            })
            .collect()
    }

    /// Sets the motor's speed (S-series: in rpm; 0 stops it).
    pub fn set_motor_rpm(&mut self, rpm: u16) -> Result<(), LidarError> {
        self.send(Command::MotorSpeed, &rpm.to_le_bytes())
    }

    /// Starts the express scan in `mode`; returns the capsules the device streams (dense or
    /// legacy express), refusing any other answer.
    pub fn start_express_scan(&mut self, mode: u16) -> Result<CapsuleKind, LidarError> {
        let mode = u8::try_from(mode).unwrap_or(u8::MAX);
        self.send(Command::ExpressScan, &[mode, 0, 0, 0, 0])?;
        let descriptor = Descriptor::decode(&self.read_exact(DESCRIPTOR_LEN, "EXPRESS_SCAN")?)?;
        CapsuleKind::of_answer(descriptor.data_type).ok_or(LidarError::WrongAnswer {
            what: "EXPRESS_SCAN",
            expected: answer::DENSE_CAPSULED,
            got: descriptor.data_type,
        })
    }

    /// The scanning device, streaming capsules of `kind`, as a stream of turns.
    pub fn into_scanner(self, kind: CapsuleKind, config: TurnConfig, silence: Duration) -> Scanner<P> {
        let config = TurnConfig { capsule_samples: kind.samples(), ..config };
        Scanner { lidar: self, stream: CapsuleStream::of(kind), turns: TurnAssembler::new(config), silence }
    }
}

/// A scanning device: bytes in, turns out.
pub struct Scanner<P: Port> {
    lidar: Lidar<P>,
    stream: CapsuleStream,
    turns: TurnAssembler,
    silence: Duration,
}

impl<P: Port> Scanner<P> {
    /// Reads what arrived (waiting at most `wait`) and returns the turns it completed;
    /// `now_ns()` stamps the arrival. Fails when nothing arrived for the silence time.
    pub fn poll(
        &mut self,
        wait: Duration,
        mut now_ns: impl FnMut() -> u64,
        quiet_since: &mut Instant,
    ) -> Result<Vec<Turn>, LidarError> {
        self.lidar.port.set_read_timeout(wait.max(Duration::from_millis(1)))?;
        let n = read_some(&mut self.lidar.port, &mut self.lidar.buffer)?;
        if n == 0 {
            if quiet_since.elapsed() > self.silence {
                return Err(LidarError::StreamSilent(self.silence.as_millis() as u64));
            }
            return Ok(Vec::new());
        }
        *quiet_since = Instant::now();
        let arrival = now_ns();
        let measurements = self.stream.push(&self.lidar.buffer[..n]);
        Ok(self.turns.push(&measurements, arrival))
    }

    /// What the capsule decoder skipped and lost.
    pub fn stream_stats(&self) -> StreamStats {
        self.stream.stats()
    }

    /// What the turn assembler threw away.
    pub fn turn_stats(&self) -> TurnStats {
        self.turns.stats()
    }

    /// The turn period measured, nanoseconds.
    pub fn period_ns(&self) -> f64 {
        self.turns.period_ns()
    }

    /// Stops the scan and the motor; gives the device back.
    pub fn stop(mut self) -> Result<Lidar<P>, LidarError> {
        self.lidar.stop()?;
        self.lidar.set_motor_rpm(0)?;
        Ok(self.lidar)
    }
}

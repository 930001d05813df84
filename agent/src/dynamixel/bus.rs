//! The Dynamixel bus over a port: one instruction, its status within a timeout, retries when
//! the answer is missing or corrupt, and counts of everything that went wrong.

use std::io;
use std::time::{Duration, Instant};

use crate::serial::{read_some, Port};
use swarm_robot::ax12w::address;
use swarm_robot::dynamixel::ax12::{self, AnswerError, Present};
use swarm_robot::dynamixel::packet::{
    instruction, EncodeError, ErrorBits, Instruction, Status, StatusDecoder, BROADCAST_ID,
};

/// Timeouts and retries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BusConfig {
    /// How long to wait for a status packet.
    pub timeout: Duration,
    /// Further attempts after a missing, corrupt or refused (checksum, instruction) answer.
    pub retries: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self { timeout: Duration::from_millis(5), retries: 2 }
    }
}

/// What the bus has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct BusStats {
    /// Instructions sent (each attempt).
    pub sent: u64,
    /// Status packets accepted.
    pub answered: u64,
    /// Attempts that got no status in time.
    pub timeouts: u64,
    /// Attempts repeated.
    pub retries: u64,
    /// Status packets with a hardware alarm bit (voltage, angle, heat, range, overload).
    pub alarms: u64,
    /// Status packets from another id than the one asked, or of another size than the request
    /// gets (a late answer to an earlier one).
    pub strays: u64,
    /// Our own instructions read back (an adapter with TX and RX tied together echoes them).
    pub echoes: u64,
}

/// Why an exchange failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The port failed.
    #[error("serial port: {0}")]
    Io(#[from] io::Error),
    /// The instruction could not be encoded.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// No valid answer after every attempt.
    #[error("servo {id} did not answer ({attempts} attempts of {timeout_ms} ms)")]
    Silent {
        /// The servo.
        id: u8,
        /// Attempts made.
        attempts: u32,
        /// The timeout of each, milliseconds.
        timeout_ms: u64,
    },
    /// The answer was refused.
    #[error(transparent)]
    Answer(#[from] AnswerError),
}

/// Error bits that mean the instruction did not arrive intact: worth sending again.
const RETRYABLE: u8 = ErrorBits::CHECKSUM | ErrorBits::INSTRUCTION;

/// Whether `status` is `packet` read back: same id, its instruction where the error byte sits,
/// same parameters.
fn is_echo(status: &Status, packet: &[u8]) -> bool {
    packet.len() >= 6
        && status.id == packet[2]
        && status.error.0 == packet[4]
        && status.params == packet[5..packet.len() - 1]
}

/// A Dynamixel protocol 1.0 bus on `port`.
pub struct Bus<P: Port> {
    port: P,
    config: BusConfig,
    decoder: StatusDecoder,
    stats: BusStats,
    buffer: Vec<u8>,
}

impl<P: Port> Bus<P> {
    /// A bus on an open port.
    pub fn new(port: P, config: BusConfig) -> Self {
        Self { port, config, decoder: StatusDecoder::new(), stats: BusStats::default(), buffer: vec![0; 256] }
    }

    /// The port back.
    pub fn into_port(self) -> P {
        self.port
    }

    /// What the bus has seen so far.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// Bytes the status decoder skipped or refused (noise, bad checksums).
    pub fn corrupt_bytes(&self) -> u64 {
        let s = self.decoder.stats();
        s.skipped_bytes + s.bad_checksums + s.bad_lengths
    }

    /// Sends `packet` to servo `id` and returns its status with `params` parameters (hardware
    /// alarm bits included: the caller decides what they mean), retrying on silence, corruption
    /// and refused packets. A status of the wrong size is a late answer to an earlier request,
    /// not this one's: it is skipped (counted as a stray), unless it is an error status, which
    /// carries none.
    pub fn exchange(&mut self, id: u8, packet: &[u8], params: usize) -> Result<Status, BusError> {
        let attempts = self.config.retries + 1;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.stats.retries += 1;
            }
            self.port.discard_input()?;
            self.decoder.clear();
            self.port.write_all(packet)?;
            self.port.flush()?;
            self.stats.sent += 1;
            match self.await_status(id, packet, params)? {
                Some(status) if status.error.0 & RETRYABLE != 0 => continue,
                Some(status) => {
                    self.stats.answered += 1;
                    if !status.error.is_ok() {
                        self.stats.alarms += 1;
                    }
                    return Ok(status);
                }
                None => self.stats.timeouts += 1,
            }
        }
        Err(BusError::Silent { id, attempts, timeout_ms: self.config.timeout.as_millis() as u64 })
    }

    /// The first valid status of servo `id` within the timeout, skipping the echo of `packet`.
    fn await_status(&mut self, id: u8, packet: &[u8], params: usize) -> Result<Option<Status>, BusError> {
        let mut echo_pending = true;
        let deadline = Instant::now() + self.config.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.port.set_read_timeout(left.max(Duration::from_millis(1)))?;
            let n = read_some(&mut self.port, &mut self.buffer)?;
            if n == 0 {
                continue;
            }
            for status in self.decoder.push(&self.buffer[..n]) {
                if echo_pending && is_echo(&status, packet) {
                    echo_pending = false;
                    self.stats.echoes += 1;
                    continue;
                }
                let fits = status.params.len() == params || (!status.error.is_ok() && status.params.is_empty());
                if status.id == id && fits {
                    return Ok(Some(status));
                }
                self.stats.strays += 1;
            }
        }
    }

    /// Sends a broadcast instruction (no servo answers one).
    pub fn broadcast(&mut self, packet: &[u8]) -> Result<(), BusError> {
        self.port.write_all(packet)?;
        self.port.flush()?;
        self.stats.sent += 1;
        Ok(())
    }

    /// Whether servo `id` answers.
    pub fn ping(&mut self, id: u8) -> Result<(), BusError> {
        let status = self.exchange(id, &ax12::ping(id)?, 0)?;
        Ok(ax12::check_answer(&status, id, 0)?)
    }

    /// `count` bytes of servo `id`'s control table from `at`.
    pub fn read(&mut self, id: u8, at: u8, count: u8) -> Result<Vec<u8>, BusError> {
        let status = self.exchange(id, &ax12::read(id, at, count)?, usize::from(count))?;
        ax12::check_answer(&status, id, usize::from(count))?;
        Ok(status.params)
    }

    /// Writes `data` at `at` of servo `id`.
    pub fn write(&mut self, id: u8, at: u8, data: &[u8]) -> Result<(), BusError> {
        let status = self.exchange(id, &ax12::write(id, at, data)?, 0)?;
        Ok(ax12::check_answer(&status, id, 0)?)
    }

    /// Sets servo `id` up for the wheels: return delay 0, wheel mode (both angle limits 0),
    /// speed 0. The first two live in EEPROM, which wears: each is written only when it differs.
    /// Returns the model number.
    pub fn setup_wheel(&mut self, id: u8) -> Result<u16, BusError> {
        let model = self.read(id, address::MODEL_NUMBER, 2)?;
        if self.read(id, address::RETURN_DELAY_TIME, 1)? != [0] {
            self.write(id, address::RETURN_DELAY_TIME, &[0])?;
        }
        if self.read(id, address::CW_ANGLE_LIMIT, 4)? != [0, 0, 0, 0] {
            self.write(id, address::CW_ANGLE_LIMIT, &[0, 0, 0, 0])?;
        }
        self.write(id, address::MOVING_SPEED, &[0, 0])?;
        Ok(u16::from_le_bytes([model[0], model[1]]))
    }

    /// Present position, speed and load of servo `id`, with the alarm bits it reported.
    pub fn read_present(&mut self, id: u8) -> Result<(Present, ErrorBits), BusError> {
        let status = self.exchange(id, &ax12::read_present(id)?, 6)?;
        let alarms = status.error;
        let clean = Status { error: ErrorBits(0), ..status };
        Ok((ax12::decode_present(&clean, id)?, alarms))
    }

    /// Every servo's moving speed in one SYNC WRITE (no answer).
    pub fn sync_moving_speed(&mut self, words: &[(u8, u16)]) -> Result<(), BusError> {
        let mut params = vec![address::MOVING_SPEED, 2];
        for (id, word) in words {
            params.push(*id);
            params.extend_from_slice(&word.to_le_bytes());
        }
        self.broadcast(&instruction(BROADCAST_ID, Instruction::SyncWrite, &params)?)
    }

    /// Moving speed 0 for every servo on the bus (one broadcast WRITE, no answer).
    pub fn stop_all(&mut self) -> Result<(), BusError> {
        self.broadcast(&ax12::write(BROADCAST_ID, address::MOVING_SPEED, &[0, 0])?)
    }
}

//! A robot's wheel servos on one bus: set-up in wheel mode, the sampling sweep, speed
//! commands with each servo's mounting direction, and the watchdog that stops the wheels when
//! commands stop or the emergency stop is engaged.

use std::time::{Duration, Instant};

use swarm_protocols::{Stamp, WheelReading};

use super::bus::{Bus, BusError};
use crate::serial::Port;
use swarm_robot::ax12w::{signed_word, word_value};
use swarm_robot::dynamixel::ax12::Present;

/// Which servos turn which wheels.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelServosConfig {
    /// Servo ids in the robot's wheel order.
    pub ids: Vec<u8>,
    /// +1, or -1 for a servo mounted reversed, per wheel.
    pub directions: Vec<i8>,
    /// The wheels stop when no command came for this long.
    pub watchdog: Duration,
}

/// Why the configuration was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// Ids and directions differ in number, or there are none.
    #[error("{ids} servo ids and {directions} directions: give one direction per servo (at least one)")]
    Count {
        /// Ids given.
        ids: usize,
        /// Directions given.
        directions: usize,
    },
    /// A direction other than ±1.
    #[error("servo directions are 1 or -1, got {0}")]
    Direction(i8),
    /// The same id twice, or one outside 0..=253.
    #[error("servo ids must be distinct and at most 253, got {0:?}")]
    Ids(Vec<u8>),
}

impl WheelServosConfig {
    /// Checks the configuration.
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.ids.is_empty() || self.ids.len() != self.directions.len() {
            return Err(ConfigError::Count { ids: self.ids.len(), directions: self.directions.len() });
        }
        if let Some(d) = self.directions.iter().find(|d| d.abs() != 1) {
            return Err(ConfigError::Direction(*d));
        }
        let mut sorted = self.ids.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != self.ids.len() || sorted.iter().any(|&id| id > swarm_robot::dynamixel::packet::MAX_ID) {
            return Err(ConfigError::Ids(self.ids.clone()));
        }
        Ok(())
    }
}

/// A sign-magnitude word as the servo mounted with `direction` must get (or gives) it.
pub fn mounted_word(word: u16, direction: i8) -> u16 {
    if direction < 0 {
        signed_word(-word_value(word))
    } else {
        word
    }
}

/// A servo's reading in the robot's convention: a reversed servo's position runs backwards
/// (1023 − p keeps the blind zone where it was and shifts the angle by a constant, which
/// odometry never sees), its speed and load change sign.
pub fn mounted_reading(present: Present, direction: i8, stamp: Stamp) -> WheelReading {
    let position_raw =
        if direction < 0 { 1023u16.saturating_sub(present.position_raw.min(1023)) } else { present.position_raw };
    WheelReading {
        stamp,
        position_raw,
        speed_raw: mounted_word(present.speed_word & 0x07FF, direction),
        load_raw: mounted_word(present.load_word & 0x07FF, direction),
    }
}

/// What the servos did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct WheelStats {
    /// Sweeps in which every servo answered.
    pub sweeps: u64,
    /// Sweeps missing at least one servo.
    pub incomplete_sweeps: u64,
    /// Speed commands taken.
    pub commands: u64,
    /// Commands refused or zeroed because the emergency stop is engaged.
    pub estopped_commands: u64,
    /// Times the watchdog stopped the wheels.
    pub watchdog_stops: u64,
}

/// The wheel servos.
pub struct WheelServos<P: Port> {
    bus: Bus<P>,
    config: WheelServosConfig,
    /// The words the servos were last given, robot convention.
    words: Vec<u16>,
    commanded_at: Option<Instant>,
    estopped: bool,
    stats: WheelStats,
}

impl<P: Port> WheelServos<P> {
    /// The servos on `bus` (checked configuration; nothing sent yet).
    pub fn new(bus: Bus<P>, config: WheelServosConfig) -> Result<Self, ConfigError> {
        config.check()?;
        let words = vec![0; config.ids.len()];
        Ok(Self { bus, config, words, commanded_at: None, estopped: false, stats: WheelStats::default() })
    }

    /// The bus (its statistics).
    pub fn bus(&self) -> &Bus<P> {
        &self.bus
    }

    /// What the servos did so far.
    pub fn stats(&self) -> WheelStats {
        self.stats
    }

    /// The words the wheels were last given, robot convention.
    pub fn words(&self) -> &[u16] {
        &self.words
    }

    /// Sets every servo up (wheel mode, return delay 0, stopped); returns each one's model
    /// number, or the first servo that failed.
    pub fn setup(&mut self) -> Result<Vec<u16>, (u8, BusError)> {
        let ids = self.config.ids.clone();
        ids.iter().map(|&id| self.bus.setup_wheel(id).map_err(|e| (id, e))).collect()
    }

    /// Takes a command (robot convention, one word per wheel) at `now`. Under the emergency
    /// stop every word becomes 0.
    pub fn command(&mut self, words: &[u16], now: Instant) -> Result<(), BusError> {
        self.stats.commands += 1;
        self.commanded_at = Some(now);
        let mut words: Vec<u16> =
            self.config.ids.iter().enumerate().map(|(i, _)| words.get(i).copied().unwrap_or(0)).collect();
        if self.estopped && words.iter().any(|w| w & 0x03FF != 0) {
            self.stats.estopped_commands += 1;
            words.iter_mut().for_each(|w| *w = 0);
        }
        self.send(words)
    }

    /// Engages or releases the emergency stop; engaging stops the wheels at once.
    pub fn set_estop(&mut self, engaged: bool) -> Result<(), BusError> {
        self.estopped = engaged;
        if engaged {
            self.stop()?;
        }
        Ok(())
    }

    /// The watchdog: stops the wheels when the last command is older than the watchdog time
    /// and they are turning. Returns whether it stopped them.
    pub fn check_watchdog(&mut self, now: Instant) -> Result<bool, BusError> {
        let stale = self.commanded_at.is_none_or(|at| now.saturating_duration_since(at) > self.config.watchdog);
        if stale && self.words.iter().any(|w| w & 0x03FF != 0) {
            self.stats.watchdog_stops += 1;
            self.stop()?;
            return Ok(true);
        }
        Ok(false)
    }

    /// Every wheel to 0 (a broadcast: servos the sweep lost stop too).
    pub fn stop(&mut self) -> Result<(), BusError> {
        self.words.iter_mut().for_each(|w| *w = 0);
        self.bus.stop_all()
    }

    fn send(&mut self, words: Vec<u16>) -> Result<(), BusError> {
        let device: Vec<(u8, u16)> = self
            .config
            .ids
            .iter()
            .zip(&self.config.directions)
            .zip(&words)
            .map(|((&id, &d), &w)| (id, mounted_word(w, d)))
            .collect();
        self.words = words;
        self.bus.sync_moving_speed(&device)
    }

    /// Reads every servo once, stamping each answer with `clock()`; `None` in place of a
    /// servo that did not answer (its error is returned beside).
    pub fn sweep(&mut self, mut clock: impl FnMut() -> Stamp) -> (Vec<Option<WheelReading>>, Vec<(u8, BusError)>) {
        let mut readings = Vec::with_capacity(self.config.ids.len());
        let mut errors = Vec::new();
        for i in 0..self.config.ids.len() {
            let (id, direction) = (self.config.ids[i], self.config.directions[i]);
            match self.bus.read_present(id) {
                Ok((present, _alarms)) => readings.push(Some(mounted_reading(present, direction, clock()))),
                Err(e) => {
                    readings.push(None);
                    errors.push((id, e));
                }
            }
        }
        if errors.is_empty() {
            self.stats.sweeps += 1;
        } else {
            self.stats.incomplete_sweeps += 1;
        }
        (readings, errors)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reversed_servo_turns_the_other_way_and_reads_backwards() {
        assert_eq!(mounted_word(300, 1), 300);
        assert_eq!(mounted_word(300, -1), 0x0400 | 300);
        assert_eq!(mounted_word(0x0400 | 300, -1), 300);
        assert_eq!(mounted_word(0, -1), 0, "zero has no direction");
        let present = Present { position_raw: 100, speed_word: 0x0400 | 20, load_word: 5 };
        let r = mounted_reading(present, -1, Stamp(7));
        assert_eq!((r.position_raw, r.speed_raw, r.load_raw), (923, 20, 0x0400 | 5));
        assert_eq!(mounted_reading(present, 1, Stamp(7)).position_raw, 100);
    }

    #[test]
    fn bad_configurations_are_refused() {
        let ok = WheelServosConfig { ids: vec![1, 2], directions: vec![1, -1], watchdog: Duration::from_millis(200) };
        assert!(ok.check().is_ok());
        let count = WheelServosConfig { directions: vec![1], ..ok.clone() };
        assert!(matches!(count.check(), Err(ConfigError::Count { .. })));
        let direction = WheelServosConfig { directions: vec![1, 2], ..ok.clone() };
        assert_eq!(direction.check(), Err(ConfigError::Direction(2)));
        let twice = WheelServosConfig { ids: vec![3, 3], ..ok };
        assert!(matches!(twice.check(), Err(ConfigError::Ids(_))));
    }
}

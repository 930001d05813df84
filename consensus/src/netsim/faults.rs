//! The fault model of the network simulation: which faults are on, how each is drawn, the
//! robots' clocks, and the seeded random numbers behind them.

use std::fmt;
use std::str::FromStr;

/// Which faults a run has; [`Faults::all`] is the bench's default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Faults {
    /// 5 % of deliveries arrive twice.
    pub duplicates: bool,
    /// Delays of 1–40 ms instead of a fixed 5 ms, so messages overtake each other.
    pub jitter: bool,
    /// 5 % of deliveries take a Pareto-tailed delay (40 ms scale, shape 1.5) up to 1 s, well past
    /// the 50 ms the lease margins allow for.
    pub heavy_tail: bool,
    /// Each robot's clock runs fast or slow by up to `skew_ppm` and starts at its own offset
    /// (up to 10 s); its 10 ms tick follows its own clock.
    pub skew: bool,
    /// Rate error of the clocks at most this, parts per million (200: a crystal; 20,000: stress).
    pub skew_ppm: f64,
    /// Up to three times a run, a robot's process freezes for 0.2 s to `stall_max_ms` and then
    /// handles what queued meanwhile; its wheels stop after the wheel watchdog's time.
    pub stalls: bool,
    /// Longest stall, milliseconds.
    pub stall_max_ms: u64,
    /// Once or twice a run the swarm splits in two for 0.3–2.3 s.
    pub partitions: bool,
    /// Up to twice a run one robot stops hearing another for 0.3–2.3 s (the other still hears
    /// it).
    pub asymmetric: bool,
    /// What is sent across a cut link is delivered after the link heals (by its own delay),
    /// not dropped.
    pub late_delivery: bool,
    /// Up to twice a run a robot's process dies and restarts 0.2–2.2 s later with its state
    /// file.
    pub crashes: bool,
    /// Half the runs, the first robot to grant a vote in a term two robots stand for crashes
    /// right after it has sent it and restarts 50–200 ms later: the moment a lost or unwritten
    /// vote would be cast again.
    pub crash_after_vote: bool,
    /// A third of the crashes lose the state file as well.
    pub amnesia: bool,
}

impl Faults {
    /// No faults: a fixed 5 ms delay, one clock, nothing stalls, breaks or dies.
    pub fn none() -> Self {
        Faults {
            duplicates: false,
            jitter: false,
            heavy_tail: false,
            skew: false,
            skew_ppm: 200.0,
            stalls: false,
            stall_max_ms: 3_000,
            partitions: false,
            asymmetric: false,
            late_delivery: false,
            crashes: false,
            crash_after_vote: false,
            amnesia: false,
        }
    }

    /// Every fault, clocks at ±200 ppm, stalls up to 3 s.
    pub fn all() -> Self {
        Faults {
            duplicates: true,
            jitter: true,
            heavy_tail: true,
            skew: true,
            stalls: true,
            partitions: true,
            asymmetric: true,
            late_delivery: true,
            crashes: true,
            crash_after_vote: true,
            amnesia: true,
            ..Faults::none()
        }
    }

    /// The faults of the first slice's bench: duplicates, jitter, symmetric partitions that
    /// drop what crosses them, crashes with the disk; one clock, no stalls, no late messages.
    pub fn first_slice() -> Self {
        Faults { duplicates: true, jitter: true, partitions: true, crashes: true, ..Faults::none() }
    }

    /// Whether any fault is on.
    pub fn any(&self) -> bool {
        FAULT_NAMES.iter().any(|name| self.get(name))
    }

    fn flag(&mut self, name: &str) -> Option<&mut bool> {
        Some(match name {
            "duplicates" => &mut self.duplicates,
            "jitter" => &mut self.jitter,
            "heavy-tail" => &mut self.heavy_tail,
            "skew" => &mut self.skew,
            "stalls" => &mut self.stalls,
            "partitions" => &mut self.partitions,
            "asymmetric" => &mut self.asymmetric,
            "late-delivery" => &mut self.late_delivery,
            "crashes" => &mut self.crashes,
            "crash-after-vote" => &mut self.crash_after_vote,
            "amnesia" => &mut self.amnesia,
            _ => return None,
        })
    }

    fn get(&self, name: &str) -> bool {
        let mut copy = *self;
        copy.flag(name).is_some_and(|f| *f)
    }
}

/// The fault flags' names, as `--faults` takes them.
pub const FAULT_NAMES: [&str; 11] = [
    "duplicates",
    "jitter",
    "heavy-tail",
    "skew",
    "stalls",
    "partitions",
    "asymmetric",
    "late-delivery",
    "crashes",
    "crash-after-vote",
    "amnesia",
];

impl FromStr for Faults {
    type Err = String;

    /// `all`, `none`, or a comma-separated list of fault names.
    fn from_str(text: &str) -> Result<Self, String> {
        match text.trim() {
            "all" => return Ok(Faults::all()),
            "none" => return Ok(Faults::none()),
            _ => {}
        }
        let mut faults = Faults::none();
        for name in text.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let flag = faults.flag(name).ok_or_else(|| {
                format!("unknown fault {name:?}: expected all, none or some of {}", FAULT_NAMES.join(","))
            })?;
            *flag = true;
        }
        Ok(faults)
    }
}

impl fmt::Display for Faults {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let on: Vec<&str> = FAULT_NAMES.iter().copied().filter(|name| self.get(name)).collect();
        if on.is_empty() {
            f.write_str("none")
        } else {
            f.write_str(&on.join(","))
        }
    }
}

/// A robot's clock: global time (microseconds of the simulation) to the robot's stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clock {
    /// Local seconds per global second.
    pub rate: f64,
    /// The local stamp at global time 0, nanoseconds.
    pub offset_ns: u64,
}

impl Clock {
    /// A perfect clock.
    pub const TRUE: Clock = Clock { rate: 1.0, offset_ns: 0 };

    /// The local stamp at global time `t_us`, nanoseconds.
    pub fn local_ns(&self, t_us: u64) -> u64 {
        self.offset_ns + (t_us as f64 * 1_000.0 * self.rate).round() as u64
    }

    /// How long `local_ms` of this clock lasts in global time, microseconds.
    pub fn global_us(&self, local_ms: u64) -> u64 {
        ((local_ms as f64 * 1_000.0) / self.rate).round().max(1.0) as u64
    }
}

/// Seeded random numbers (splitmix64).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in 0..n (0 for n = 0).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }
}

/// Probability that a delivery takes the heavy tail.
pub const HEAVY_TAIL_SHARE: f64 = 0.05;
/// The heavy tail's scale (its shortest delay), milliseconds.
pub const HEAVY_TAIL_SCALE_MS: f64 = 40.0;
/// The heavy tail's Pareto shape.
pub const HEAVY_TAIL_SHAPE: f64 = 1.5;
/// The longest delay, milliseconds.
pub const MAX_DELAY_MS: f64 = 1_000.0;

/// One delivery's delay, microseconds.
pub fn delay_us(rng: &mut Rng, faults: &Faults, base_delay_ms: u64) -> u64 {
    if faults.heavy_tail && rng.chance(HEAVY_TAIL_SHARE) {
        // Inverse transform of the Pareto distribution.
        let u = 1.0 - rng.uniform();
        let ms = (HEAVY_TAIL_SCALE_MS / u.powf(1.0 / HEAVY_TAIL_SHAPE)).min(MAX_DELAY_MS);
        return (ms * 1_000.0) as u64;
    }
    if faults.jitter {
        1_000 + rng.below(39_000)
    } else {
        base_delay_ms * 1_000
    }
}

/// Each robot's clock for a run.
pub fn clocks(rng: &mut Rng, faults: &Faults, robots: usize) -> Vec<Clock> {
    (0..robots)
        .map(|_| {
            if faults.skew {
                let error = (2.0 * rng.uniform() - 1.0) * faults.skew_ppm * 1e-6;
                Clock { rate: 1.0 + error, offset_ns: rng.below(10_000_000_000) }
            } else {
                Clock::TRUE
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_lists_parse_and_print_back() {
        assert_eq!("all".parse::<Faults>(), Ok(Faults::all()));
        assert_eq!("none".parse::<Faults>(), Ok(Faults::none()));
        let some: Faults = "stalls, skew".parse().expect("two names");
        assert!(some.stalls && some.skew && !some.crashes);
        assert_eq!(some.to_string(), "skew,stalls");
        assert_eq!(Faults::all().to_string(), FAULT_NAMES.join(","));
        assert!("stall".parse::<Faults>().unwrap_err().contains("unknown fault \"stall\""));
        assert!(!Faults::none().any() && Faults::first_slice().any());
    }

    #[test]
    fn the_heavy_tail_reaches_past_the_lease_and_stops_at_a_second() {
        let mut rng = Rng::new(1);
        let faults = Faults { heavy_tail: true, jitter: true, ..Faults::none() };
        let delays: Vec<u64> = (0..200_000).map(|_| delay_us(&mut rng, &faults, 5)).collect();
        let past_lease = delays.iter().filter(|&&d| d > 300_000).count() as f64 / delays.len() as f64;
        // 5 % take the tail; of those (40/300)^1.5 = 4.9 % exceed 300 ms.
        assert!((0.0018..0.0032).contains(&past_lease), "{past_lease}");
        assert_eq!(delays.iter().max(), Some(&1_000_000));
        assert!(delays.iter().all(|&d| d >= 1_000));
    }

    #[test]
    fn a_skewed_clock_ticks_its_own_milliseconds() {
        let fast = Clock { rate: 1.02, offset_ns: 5 };
        assert_eq!(fast.local_ns(1_000_000), 5 + 1_020_000_000);
        assert_eq!(fast.global_us(10), 9_804);
        let mut rng = Rng::new(3);
        let faults = Faults { skew: true, skew_ppm: 200.0, ..Faults::none() };
        for clock in clocks(&mut rng, &faults, 100) {
            assert!((clock.rate - 1.0).abs() <= 200e-6 && clock.offset_ns < 10_000_000_000);
        }
    }
}

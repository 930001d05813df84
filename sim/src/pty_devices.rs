//! The fake devices behind pseudo-terminals: a thread per device reads what the driver under
//! test writes to the pty, answers as the fake says (after the servo's return delay), and, for
//! the LiDAR, streams queued capsules when they fall due, corrupting bytes when asked.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

use crate::dynamixel_wire::PacketSplitter;
use crate::fake_ax12::FakeAx12;
use crate::fake_rplidar::FakeRplidar;
use crate::rng::SimRng;

/// A pseudo-terminal with a fake device on its master side.
pub struct PtyDevice {
    /// The path a driver opens (the slave side).
    pub path: String,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PtyDevice {
    fn spawn(name: &str, body: impl FnOnce(TTYPort, Arc<AtomicBool>) + Send + 'static) -> std::io::Result<Self> {
        // The slave side is closed again at once: the driver under test opens it by name, and
        // exclusively (the master reads EIO while no one holds it, which the loops wait out).
        let (master, slave) = TTYPort::pair().map_err(std::io::Error::from)?;
        let path = slave.name().ok_or_else(|| std::io::Error::other("the pty has no name"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new().name(name.to_string()).spawn(move || body(master, flag))?;
        drop(slave);
        Ok(Self { path, stop, thread: Some(thread) })
    }
}

impl Drop for PtyDevice {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Locks, whatever a panicking holder left.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn read_quietly(port: &mut TTYPort, buffer: &mut [u8]) -> usize {
    match port.read(buffer) {
        Ok(n) => n,
        Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
        // EIO while no driver holds the slave open: wait for one.
        Err(_) => {
            std::thread::sleep(Duration::from_millis(5));
            0
        }
    }
}

/// Servos on one bus behind a pty; every answer waits the servo's return delay. With `echo`
/// the line sends every instruction back first, as a half-duplex adapter with TX and RX tied
/// together does.
pub fn spawn_servos(servos: Arc<Mutex<Vec<FakeAx12>>>, echo: bool) -> std::io::Result<PtyDevice> {
    PtyDevice::spawn("fake-servos", move |mut port, stop| {
        let _ = port.set_timeout(Duration::from_millis(5));
        let mut decoder = PacketSplitter::new();
        let mut buffer = [0u8; 512];
        while !stop.load(Ordering::Relaxed) {
            let n = read_quietly(&mut port, &mut buffer);
            if n == 0 {
                continue;
            }
            if echo {
                let _ = port.write_all(&buffer[..n]);
            }
            for frame in decoder.push(&buffer[..n]) {
                let answers: Vec<(Duration, Vec<u8>)> = lock(&servos)
                    .iter_mut()
                    .filter_map(|s| s.answer(&frame).map(|a| (s.return_delay() + s.late_by, a)))
                    .collect();
                for (delay, answer) in answers {
                    if !delay.is_zero() {
                        spin_for(delay);
                    }
                    let _ = port.write_all(&answer);
                }
            }
        }
    })
}

/// Sleeps short delays exactly (a thread sleep rounds up to tens of microseconds or more).
fn spin_for(d: Duration) {
    let end = Instant::now() + d;
    while Instant::now() < end {
        std::hint::spin_loop();
    }
}

/// The fake LiDAR's state shared with whoever feeds it turns.
#[derive(Debug, Default)]
pub struct LidarFeed {
    /// The device.
    pub fake: FakeRplidar,
    /// Capsules to send, each when its instant has come (only while the device scans).
    pub queue: VecDeque<(Instant, Vec<u8>)>,
    /// Corrupt one byte in every this many capsules sent (0: never).
    pub corrupt_every: u64,
    /// Capsules sent.
    pub capsules_sent: u64,
    /// Capsules corrupted on the way.
    pub corrupted: u64,
}

impl LidarFeed {
    /// Queues the capsules of `bytes` (whole capsules) spread evenly from `first` by `step`.
    pub fn queue_capsules(&mut self, bytes: &[u8], first: Instant, step: Duration) {
        for (k, capsule) in bytes.chunks_exact(swarm_robot::rplidar::CAPSULE_LEN).enumerate() {
            self.queue.push_back((first + step * k as u32, capsule.to_vec()));
        }
    }
}

/// The LiDAR behind a pty.
pub fn spawn_lidar(feed: Arc<Mutex<LidarFeed>>, seed: u64) -> std::io::Result<PtyDevice> {
    PtyDevice::spawn("fake-rplidar", move |mut port, stop| {
        let _ = port.set_timeout(Duration::from_millis(1));
        let mut rng = SimRng::new(seed);
        let mut buffer = [0u8; 512];
        while !stop.load(Ordering::Relaxed) {
            let n = read_quietly(&mut port, &mut buffer);
            let mut out = Vec::new();
            {
                let mut f = lock(&feed);
                if n > 0 {
                    out = f.fake.on_bytes(&buffer[..n]);
                }
                let now = Instant::now();
                while f.queue.front().is_some_and(|(due, _)| *due <= now) {
                    let Some((_, mut capsule)) = f.queue.pop_front() else { break };
                    if !f.fake.scanning() {
                        continue;
                    }
                    f.capsules_sent += 1;
                    if f.corrupt_every > 0 && f.capsules_sent % f.corrupt_every == 0 {
                        let at = (rng.next_u64() % capsule.len() as u64) as usize;
                        capsule[at] ^= 0x5A;
                        f.corrupted += 1;
                    }
                    out.extend_from_slice(&capsule);
                }
            }
            if !out.is_empty() {
                let _ = port.write_all(&out);
            }
        }
    })
}

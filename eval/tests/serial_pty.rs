//! The real serial code (serialport, the Dynamixel bus and wheel servos, the RPLidar driver)
//! against the fake devices on pseudo-terminals: answers as the manuals say, error bits,
//! silence, corrupted capsules, the watchdog and the emergency stop.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use swarm_agent::dynamixel::bus::{Bus, BusConfig, BusError};
use swarm_agent::dynamixel::wheels::{WheelServos, WheelServosConfig};
use swarm_agent::rplidar::driver::Lidar;
use swarm_agent::rplidar::turns::TurnConfig;
use swarm_agent::serial;
use swarm_protocols::Stamp;
use swarm_robot::ax12w::address;
use swarm_robot::dynamixel::ax12::AnswerError;
use swarm_robot::dynamixel::packet::ErrorBits;
use swarm_robot::rplidar::{CapsuleKind, DENSE_CABINS};
use swarm_sim::fake_ax12::FakeAx12;
use swarm_sim::pty_devices::{lock, spawn_lidar, spawn_servos, LidarFeed};

const BAUD: u32 = 1_000_000;

fn servos(ids: &[u8]) -> (Arc<Mutex<Vec<FakeAx12>>>, swarm_sim::pty_devices::PtyDevice) {
    servos_on_line(ids, false)
}

fn servos_on_line(ids: &[u8], echo: bool) -> (Arc<Mutex<Vec<FakeAx12>>>, swarm_sim::pty_devices::PtyDevice) {
    let fakes = Arc::new(Mutex::new(ids.iter().map(|&id| FakeAx12::new(id)).collect::<Vec<_>>()));
    let device = spawn_servos(fakes.clone(), echo).expect("a pty");
    (fakes, device)
}

fn bus(path: &str, retries: u32) -> Bus<serialport::TTYPort> {
    let port = serial::open(path, BAUD).expect("the pty opens at 1 Mbaud");
    Bus::new(port, BusConfig { timeout: Duration::from_millis(20), retries })
}

#[test]
fn the_bus_sets_up_samples_and_reports_error_bits_and_silence() {
    let (fakes, device) = servos(&[1, 2, 3, 4]);
    let mut bus = bus(&device.path, 2);
    bus.ping(3).expect("servo 3 answers");
    assert_eq!(bus.setup_wheel(2).expect("set-up"), 0x012C, "the AX-12W's model number");
    {
        let f = lock(&fakes);
        assert!(f[1].wheel_mode(), "both angle limits 0");
        assert_eq!(f[1].return_delay(), Duration::ZERO);
        assert!(!f[0].wheel_mode(), "only servo 2 was set up");
    }
    lock(&fakes)[1].set_present(612, 0x0400 | 77, 30);
    let writes = lock(&fakes)[1].answered;
    bus.setup_wheel(2).expect("set-up again");
    assert_eq!(lock(&fakes)[1].answered - writes, 4, "model, delay, limits read; only the speed written");
    let (present, alarms) = bus.read_present(2).expect("a sample");
    assert_eq!((present.position_raw, present.speed(), present.load(), alarms), (612, -77, 30, ErrorBits(0)));

    // A hardware alarm comes back with the data; a refused read is an error.
    lock(&fakes)[1].forced_error = ErrorBits::OVERLOAD;
    let (_, alarms) = bus.read_present(2).expect("still a sample");
    assert_eq!(alarms, ErrorBits(ErrorBits::OVERLOAD));
    assert!(matches!(bus.read(2, address::MODEL_NUMBER, 2), Err(BusError::Answer(AnswerError::Servo { .. }))));
    lock(&fakes)[1].forced_error = 0;

    // Silence: every attempt times out, then a clear error.
    let before = bus.stats();
    lock(&fakes)[3].silent = true;
    let started = Instant::now();
    match bus.ping(4) {
        Err(BusError::Silent { id: 4, attempts: 3, .. }) => {}
        other => panic!("expected silence, got {other:?}"),
    }
    assert!(started.elapsed() >= Duration::from_millis(55), "three attempts of 20 ms");
    let after = bus.stats();
    assert_eq!((after.timeouts - before.timeouts, after.retries - before.retries), (3, 2));
    // An unknown id is as silent as a dead servo.
    assert!(matches!(bus.ping(9), Err(BusError::Silent { id: 9, .. })));
    drop(device);
}

#[test]
fn a_late_answer_is_not_taken_for_the_next_request() {
    let (fakes, device) = servos(&[1]);
    let mut bus = bus(&device.path, 0);
    // The model number's answer (2 bytes) comes 150 ms late: the 20 ms wait gives up on it, and
    // it arrives while the next request (1 byte) waits for its own answer (the margin leaves
    // room for a loaded machine between the two requests).
    lock(&fakes)[0].late_by = Duration::from_millis(150);
    assert!(matches!(bus.read(1, address::MODEL_NUMBER, 2), Err(BusError::Silent { .. })));
    lock(&fakes)[0].late_by = Duration::ZERO;
    let mut patient = Bus::new(bus.into_port(), BusConfig { timeout: Duration::from_millis(500), retries: 0 });
    assert_eq!(patient.read(1, address::RETURN_DELAY_TIME, 1).expect("its own answer"), vec![250]);
    assert_eq!(patient.stats().strays, 1, "the late answer was skipped");
    drop(device);
}

#[test]
fn an_echoing_adapter_is_read_past() {
    let (fakes, device) = servos_on_line(&[1], true);
    let mut bus = bus(&device.path, 0);
    lock(&fakes)[0].set_present(300, 12, 0);
    let (present, _) = bus.read_present(1).expect("the answer after the echo");
    assert_eq!(present.position_raw, 300);
    bus.ping(1).expect("ping");
    assert_eq!(bus.stats().echoes, 2);
    assert_eq!(bus.stats().retries, 0);
    drop(device);
}

/// A sweep as a barrier: the fake answers frames in the order they come, so once every servo has
/// answered, the broadcasts sent before have been applied.
fn barrier(wheels: &mut WheelServos<serialport::TTYPort>) {
    let (_, errors) = wheels.sweep(|| Stamp(0));
    assert!(errors.iter().all(|(id, _)| *id == 3), "{errors:?}");
}

#[test]
fn the_wheels_take_commands_with_directions_and_stop_on_the_watchdog_and_the_estop() {
    let (fakes, device) = servos(&[1, 2, 3, 4]);
    let config = WheelServosConfig {
        ids: vec![1, 2, 3, 4],
        directions: vec![1, -1, 1, -1],
        watchdog: Duration::from_millis(200),
    };
    let mut wheels = WheelServos::new(bus(&device.path, 2), config).expect("valid");
    assert_eq!(wheels.setup().expect("all four answer"), vec![0x012C; 4]);
    assert!(lock(&fakes).iter().all(|f| f.wheel_mode() && f.return_delay().is_zero()));

    let speed = |fakes: &Arc<Mutex<Vec<FakeAx12>>>| -> Vec<u16> {
        lock(fakes).iter().map(|f| f.word(address::MOVING_SPEED)).collect()
    };
    // One SYNC WRITE; the reversed servos get the other direction bit. No answer comes to a
    // broadcast, so give the fake a moment.
    let t0 = Instant::now();
    wheels.command(&[300, 300, 0x0400 | 100, 0], t0).expect("sent");
    barrier(&mut wheels);
    assert_eq!(speed(&fakes), vec![300, 0x0400 | 300, 0x0400 | 100, 0]);

    // Readings come back in the robot's convention.
    lock(&fakes)[1].set_present(100, 0x0400 | 50, 0);
    let (readings, errors) = wheels.sweep(|| Stamp(5));
    assert!(errors.is_empty());
    let r = readings[1].expect("servo 2 answered");
    assert_eq!((r.position_raw, r.speed_raw), (923, 50));

    // The watchdog holds within its time and stops the wheels after it.
    assert!(!wheels.check_watchdog(t0 + Duration::from_millis(150)).expect("bus"));
    assert!(wheels.check_watchdog(t0 + Duration::from_millis(201)).expect("bus"));
    barrier(&mut wheels);
    assert_eq!(speed(&fakes), vec![0; 4]);
    assert_eq!(wheels.stats().watchdog_stops, 1);

    // The emergency stop zeroes at once and holds against later commands until released.
    wheels.command(&[200; 4], Instant::now()).expect("sent");
    barrier(&mut wheels);
    assert_eq!(speed(&fakes)[0], 200);
    wheels.set_estop(true).expect("sent");
    barrier(&mut wheels);
    assert_eq!(speed(&fakes), vec![0; 4]);
    wheels.command(&[200; 4], Instant::now()).expect("sent");
    barrier(&mut wheels);
    assert_eq!(speed(&fakes), vec![0; 4], "no motion under the emergency stop");
    assert_eq!(wheels.stats().estopped_commands, 1);
    wheels.set_estop(false).expect("sent");
    wheels.command(&[200; 4], Instant::now()).expect("sent");
    barrier(&mut wheels);
    assert_eq!(speed(&fakes)[0], 200);

    // A silent servo makes the sweep incomplete, not wrong.
    lock(&fakes)[2].silent = true;
    let (readings, errors) = wheels.sweep(|| Stamp(6));
    assert!(readings[2].is_none() && readings[0].is_some() && readings[3].is_some());
    assert_eq!(errors.len(), 1);
    assert_eq!(errors[0].0, 3);
    assert_eq!(wheels.stats().incomplete_sweeps, 1);
    drop(device);
}

/// A turn of 3,200 distances: a wall at 1 m, points at their index in millimetres on top.
fn distances() -> Vec<u16> {
    (0..3200).map(|i| 1000 + (i % 400) as u16).collect()
}

#[test]
fn the_lidar_streams_turns_in_rep103_through_corrupted_bytes() {
    let feed = Arc::new(Mutex::new(LidarFeed { corrupt_every: 37, ..LidarFeed::default() }));
    let device = spawn_lidar(feed.clone(), 7).expect("a pty");
    let port = serial::open(&device.path, BAUD).expect("the pty opens");
    let mut lidar = Lidar::new(port, Duration::from_millis(200));
    lidar.stop().expect("stop");
    let info = lidar.info().expect("GET_INFO");
    assert_eq!(info.model, 0x61);
    assert_eq!(info.serial.len(), 32);
    assert_eq!(lidar.health().expect("healthy").status, 0);
    let mode = lidar.typical_scan_mode().expect("the typical mode");
    assert_eq!(mode, 1);
    let modes = lidar.scan_modes().expect("the scan modes");
    assert_eq!(modes.len(), 2);
    assert_eq!((modes[1].id, modes[1].name.as_str(), modes[1].answer_type), (1, "DenseBoost", 0x85));
    assert!((modes[1].us_per_sample - 31.25).abs() < 1e-9 && (modes[1].max_distance_m - 40.0).abs() < 1e-9);
    lidar.set_motor_rpm(600).expect("motor");
    assert_eq!(lidar.start_express_scan(mode).expect("capsules"), CapsuleKind::Dense);
    {
        let mut f = lock(&feed);
        assert_eq!((f.fake.motor_rpm, f.fake.scan_mode, f.fake.scanning()), (600, Some(1), true));
        // Six turns at 10 Hz, each capsule when the device would send it.
        let turn = f.fake.turn(0.0, &distances());
        let now = Instant::now();
        for k in 0..6u32 {
            f.queue_capsules(&turn, now + Duration::from_millis(100) * k, Duration::from_micros(1250));
        }
    }
    let config =
        TurnConfig { latency_ns: 1_000_000, nominal_period_ns: 100_000_000, min_points: 1000, ..Default::default() };
    let mut scanner = lidar.into_scanner(CapsuleKind::Dense, config, Duration::from_millis(500));
    let mut turns = Vec::new();
    let mut quiet = Instant::now();
    let started = Instant::now();
    while turns.len() < 5 && started.elapsed() < Duration::from_secs(5) {
        let clock = || Stamp::now_wall_clock().as_nanos();
        turns.extend(scanner.poll(Duration::from_millis(10), clock, &mut quiet).expect("the stream flows"));
    }
    assert_eq!(turns.len(), 5, "every turn but the last (its end is the next start)");
    let (sent, corrupted) = {
        let f = lock(&feed);
        (f.capsules_sent, f.corrupted)
    };
    assert!(corrupted >= 10, "{corrupted} of {sent} capsules corrupted");
    let stats = scanner.stream_stats();
    assert!(stats.skipped_bytes > 0, "the decoder resynchronised: {stats:?}");
    let expected = distances();
    let mut checked = 0;
    for turn in &turns {
        // A corrupted capsule loses its 40 points and its predecessor's.
        assert!(turn.points.len() >= 3200 - 40 * 2 * 8 && turn.points.len() <= 3200, "{}", turn.points.len());
        assert!(turn.period_ns > 90_000_000 && turn.period_ns < 110_000_000, "{}", turn.period_ns);
        for pair in turn.points.windows(2) {
            assert!(pair[1].offset_ns >= pair[0].offset_ns);
        }
        for p in &turn.points {
            // Back to the device's clockwise degrees: the index of the distance it carries.
            let device_deg = (-f64::from(p.angle_rad).to_degrees()).rem_euclid(360.0);
            let i = ((device_deg * 3200.0 / 360.0).round() as usize) % 3200;
            assert!((f64::from(p.range_m) - f64::from(expected[i]) / 1000.0).abs() < 1e-6, "{i}: {p:?}");
            checked += 1;
        }
        assert!(turn.points.len() % DENSE_CABINS == 0);
    }
    assert!(checked > 5 * 3000);
    let lidar = scanner.stop().expect("stopped");
    let until = Instant::now() + Duration::from_secs(2);
    while (lock(&feed).fake.scanning() || lock(&feed).fake.motor_rpm != 0) && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(5));
    }
    {
        let f = lock(&feed);
        assert!(!f.fake.scanning());
        assert_eq!(f.fake.motor_rpm, 0, "the motor stops with the scan");
    }
    drop(lidar);
    drop(device);
}

#[test]
fn a_legacy_express_lidar_streams_turns_too() {
    let feed = Arc::new(Mutex::new(LidarFeed::default()));
    lock(&feed).fake.legacy_express = true;
    let device = spawn_lidar(feed.clone(), 3).expect("a pty");
    let mut lidar = Lidar::new(serial::open(&device.path, BAUD).expect("opens"), Duration::from_millis(200));
    assert_eq!(lidar.start_express_scan(0).expect("capsules"), CapsuleKind::Express);
    {
        let mut f = lock(&feed);
        let turn = f.fake.turn(0.0, &distances());
        let now = Instant::now();
        for k in 0..4u32 {
            // 100 capsules of 32 a turn.
            f.queue_capsules(&turn, now + Duration::from_millis(100) * k, Duration::from_millis(1));
        }
    }
    let mut scanner = lidar.into_scanner(CapsuleKind::Express, TurnConfig::default(), Duration::from_millis(500));
    let (mut turns, mut quiet, started) = (Vec::new(), Instant::now(), Instant::now());
    while turns.len() < 3 && started.elapsed() < Duration::from_secs(5) {
        turns.extend(
            scanner.poll(Duration::from_millis(10), || Stamp::now_wall_clock().as_nanos(), &mut quiet).expect("flows"),
        );
    }
    assert_eq!(turns.len(), 3);
    let expected = distances();
    for turn in &turns {
        assert_eq!(turn.points.len(), 3200);
        for (i, p) in turn.points.iter().enumerate() {
            let device_deg = (-f64::from(p.angle_rad).to_degrees()).rem_euclid(360.0);
            assert!((device_deg - 360.0 * i as f64 / 3200.0).abs() < 0.02, "{i}: {device_deg}");
            assert!((f64::from(p.range_m) - f64::from(expected[i]) / 1000.0).abs() < 1e-6);
        }
    }
    drop(device);
}

#[test]
fn an_unhealthy_or_silent_lidar_is_a_clear_error() {
    let feed = Arc::new(Mutex::new(LidarFeed::default()));
    lock(&feed).fake.health = (2, 0x8001);
    let device = spawn_lidar(feed.clone(), 1).expect("a pty");
    let mut lidar = Lidar::new(serial::open(&device.path, BAUD).expect("opens"), Duration::from_millis(100));
    let err = lidar.health().expect_err("an error state");
    assert!(err.to_string().contains("0x8001"), "{err}");
    // Scanning, but nothing is queued: the stream is silent.
    let kind = lidar.start_express_scan(1).expect("the descriptor comes");
    let mut scanner = lidar.into_scanner(kind, TurnConfig::default(), Duration::from_millis(150));
    let mut quiet = Instant::now();
    let started = Instant::now();
    let err = loop {
        match scanner.poll(Duration::from_millis(20), || 0, &mut quiet) {
            Ok(turns) => assert!(turns.is_empty()),
            Err(e) => break e,
        }
        assert!(started.elapsed() < Duration::from_secs(2), "the silence must be reported");
    };
    assert!(err.to_string().contains("sent nothing"), "{err}");
    drop(device);
}

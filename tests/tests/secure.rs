//! A secure swarm of real processes on loopback: certificates made by `swarm-ctl keys`, every
//! link mutual TLS, every process enforcing the access-control policy. A process without a
//! certificate, or with one of another CA, joins nothing: it sees no robot and nothing it sends
//! arrives anywhere. Robot 2's own certificate (robot 2 away, its certificate stolen) cannot
//! speak for robot 1, put ground truth, drive the swarm or release an emergency stop; it can
//! engage one (the control: its messages do flow where the policy allows). A revoked robot is shut out once the peers run the new policy.
//! `swarm-sim demo --secure` completes its task.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::{
    incarnation_at, Bus, Estop, EstopAction, MessageCounter, Pattern, RobotId, Stamp, SwarmMessage, SwarmName, Topic,
};
use swarm_tests::swarm::Swarm;
use swarm_tests::witness::Witness;

const FORGER: &str = env!("CARGO_BIN_EXE_forger");
/// The incarnation every forged message carries.
const FORGED: u64 = 4_242_424_242;
/// The tests that run a swarm of processes take turns: the demo's accuracy bound is its own
/// (measured alone), and beside another swarm on two cores its agents' inputs came late
/// enough to miss it (robot 1's ATE 2.6 and 3.2 mm, errors of 5-15 mm on all three robots).
static ONE_SWARM: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Runs the forger as robot `victim`'s impersonator with `flags`, connected to `endpoints` and
/// waiting for the tokens of `robots`, off the async runtime; returns its last line.
async fn forge(swarm: &Swarm, robots: &str, victim: u32, endpoints: &[String], flags: &[&str]) -> Value {
    let mut command = Command::new(FORGER);
    command.args(["--swarm", swarm.name(), "--robots", robots, "--victim", &victim.to_string(), "--wait-s", "12"]);
    command.args(["--peers", &endpoints.len().to_string()]);
    command.args(["--incarnation", &FORGED.to_string()]).args(flags);
    for endpoint in endpoints {
        command.args(["--connect", endpoint]);
    }
    let mut command = tokio::process::Command::from(command);
    command.kill_on_drop(true);
    let output = tokio::time::timeout(Duration::from_secs(60), command.output())
        .await
        .expect("the forger ends within a minute")
        .expect("the forger runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "forger {flags:?}: {stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    let last = stdout.lines().last().expect("a line");
    eprintln!("forger {flags:?}: {last}");
    serde_json::from_str(last).expect("JSON")
}

async fn release(bus: &ZenohBus, swarm: &SwarmName) {
    let mut counter = MessageCounter::new(incarnation_at(Stamp::now_wall_clock()));
    let estop = Estop {
        robot_id: RobotId(0),
        incarnation: counter.incarnation(),
        message_id: counter.next_id(),
        stamp: Stamp::now_wall_clock(),
        engaged: false,
    };
    let key = Topic::Estop(EstopAction::Release).key(swarm);
    bus.publish(&key, SwarmMessage::from(estop).encode().expect("encodes")).await.expect("sent");
}

/// Robots 1 and 2's keys in a fresh key store under the temp directory (removed on drop).
struct TwoRobots {
    store: swarm_protocols::credentials::KeyStore,
    dir: PathBuf,
}

impl TwoRobots {
    fn new(name: &str) -> Self {
        use swarm_protocols::credentials::{Holder, KeyStore};
        let dir = std::env::temp_dir().join(format!("swarm-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut store = KeyStore::init(&dir, SwarmName::new(name).expect("valid")).expect("a CA");
        for id in [1, 2] {
            store.issue(Holder::Robot(RobotId(id)), 30).expect("issued");
        }
        TwoRobots { store, dir }
    }

    /// Robot `id`'s secure session on loopback, listening on `listen`, connected to `connect`.
    async fn open(&self, listen: String, connect: Vec<String>, id: u32) -> Result<ZenohBus, swarm_protocols::BusError> {
        let keys = self.store.holder_dir(&swarm_protocols::credentials::Holder::Robot(RobotId(id)));
        let config = swarm_protocols::bus::zenoh::ZenohConfig {
            keys: Some(keys),
            ..swarm_protocols::bus::zenoh::ZenohConfig::loopback(&[listen], &connect)
        };
        ZenohBus::open(&config).await
    }
}

impl Drop for TwoRobots {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A secure session opens on `quic/` endpoints only: `tcp/` would be plain, and Zenoh's `tls/`
/// link races its reader against its writer on one rustls connection (a crash now and then).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_secure_session_takes_quic_endpoints_and_refuses_tls_and_plain_ones() {
    let robots = TwoRobots::new("endpoints");
    let port = swarm_protocols::loopback::free_loopback_quic_endpoint().expect("a port");
    for refused in [port.replacen("quic/", "tls/", 1), port.replacen("quic/", "tcp/", 1)] {
        let error = robots.open(refused.clone(), vec![], 1).await.err().expect("refused").to_string();
        assert!(error.contains("must be quic/"), "{refused}: {error}");
        if refused.starts_with("tls/") {
            assert!(error.contains("eclipse-zenoh/zenoh#2557"), "the reason is given: {error}");
        }
    }
    // The same holders on quic/ endpoints link up and see each other's tokens.
    let listener = robots.open(port.clone(), vec![], 1).await.expect("robot 1 listens on quic/");
    let other = swarm_protocols::loopback::free_loopback_quic_endpoint().expect("a port");
    let connector = robots.open(other, vec![port], 2).await.expect("robot 2 connects over quic/");
    let swarm = SwarmName::new("endpoints").expect("valid");
    let _token = listener.declare_liveliness(&Topic::Alive(RobotId(1)).key(&swarm)).await.expect("token");
    let mut watch = connector.watch_liveliness(&Pattern::AllAlive.key_expr(&swarm)).await.expect("watch");
    let seen = tokio::time::timeout(Duration::from_secs(10), swarm_protocols::LivelinessWatcher::recv(&mut watch))
        .await
        .expect("robot 1's token within 10 s");
    assert_eq!(seen, Some(swarm_protocols::Liveliness::Alive(Topic::Alive(RobotId(1)).key(&swarm))));
    assert_eq!(connector.peer_count().await, 1);
}

/// A secure session whose peer has just left closes cleanly. Zenoh reconnects to the peer at
/// once, a QUIC connect to a closed port waits out the open timeout, and the close waits for it:
/// at Zenoh's 10 s open timeout the close hit its own 10 s limit and failed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_secure_session_closes_cleanly_right_after_its_peer_left() {
    let robots = TwoRobots::new("close");
    let first = swarm_protocols::loopback::free_loopback_quic_endpoint().expect("a port");
    let leaver = robots.open(first.clone(), vec![], 1).await.expect("robot 1 listens");
    let second = swarm_protocols::loopback::free_loopback_quic_endpoint().expect("a port");
    let stayer = robots.open(second, vec![first], 2).await.expect("robot 2 connects");
    assert_eq!(stayer.peer_count().await, 1, "linked");
    leaver.close().await.expect("robot 1 closes");
    // Robot 2 sees the link go and starts reconnecting; it stops while that attempt runs.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let asked = std::time::Instant::now();
    let closed = stayer.close().await;
    let took = asked.elapsed();
    eprintln!("robot 2 closed in {:.2} s: {closed:?}", took.as_secs_f64());
    assert!(closed.is_ok(), "robot 2's close failed after {took:?}: {closed:?}");
    // The close waits for the reconnection, which the open timeout ends: measured 4.7 s with
    // 5 s, 9.7 s or a failure with Zenoh's 10 s. The bound: Zenoh's close limit less 3 s.
    let bound = Duration::from_secs(7);
    assert!(took <= bound, "robot 2's close took {took:?}, more than {bound:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_swarms_certificates_get_in_and_each_puts_only_its_own_keys() {
    let _one = ONE_SWARM.lock().await;
    let name = format!("secure{}", std::process::id());
    let mut swarm = Swarm::beside_secure(FORGER, &name).expect("the binaries are built and the keys made");
    let key_swarm = SwarmName::new(&name).expect("valid");
    let bus = swarm.session().await.expect("the operator's session");
    let witness = Witness::start(
        bus.subscribe(&Pattern::AllSwarm.key_expr(&key_swarm)).await.expect("subscribed"),
        key_swarm.clone(),
        FORGED,
    );
    // Robot 2 is away: its certificate is in the forger's hands.
    let running = [1, 3];
    for id in running {
        swarm.start_agent(id, false).expect("agent starts");
    }
    swarm.start_serve(120.0, &[]).expect("serve starts");
    let endpoints = swarm.endpoints();

    // (a) No certificate, and a certificate of another CA for "robot 1": neither joins.
    let scratch = std::env::temp_dir().join(format!("swarm-secure-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).expect("scratch");
    let no_certificate = swarm.no_certificate_config().expect("written");
    let other = scratch.join("other-ca");
    let _ = std::fs::remove_dir_all(&other);
    let other_text = other.display().to_string();
    swarm.swarm_ctl(&["keys", "init", "--dir", &other_text, "--swarm", &name]).expect("another CA");
    swarm.swarm_ctl(&["keys", "issue", "robot", "1", "--dir", &other_text]).expect("its robot 1");
    // It trusts the swarm's CA, so it accepts the swarm's listeners: what keeps it out is that
    // the swarm does not accept its certificate.
    let impostor = scratch.join("impostor");
    std::fs::create_dir_all(&impostor).expect("dir");
    let text = std::fs::read_to_string(other.join("robot-1/zenoh.json5")).expect("its config");
    let json: String = text.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join("\n");
    let mut config: Value = serde_json::from_str(&json).expect("JSON");
    let swarm_ca =
        std::fs::read_to_string(swarm.holder_keys("operator-test").expect("secure").join("../ca.pem")).expect("CA");
    use base64::Engine as _;
    config["transport"]["link"]["tls"]["root_ca_certificate_base64"] =
        Value::from(base64::engine::general_purpose::STANDARD.encode(swarm_ca.as_bytes()));
    std::fs::write(impostor.join("zenoh.json5"), config.to_string()).expect("written");
    let outsiders = [
        ("no certificate", vec!["--zenoh-config".to_owned(), no_certificate.display().to_string()]),
        ("another CA's certificate", vec!["--keys".to_owned(), impostor.display().to_string()]),
    ];
    for (who, flags) in &outsiders {
        let flags: Vec<&str> = flags.iter().map(String::as_str).chain(["--engage"]).collect();
        let done = forge(&swarm, "1,3", 1, &endpoints, &flags).await;
        assert_eq!(done["saw"], serde_json::json!([]), "{who}: it saw robots: {done}");
        assert_eq!(done["peers"], 0, "{who}: it has links: {done}");
        assert_eq!(done["published"]["estop_engage"], 3, "{who}: {done}");
    }
    let from_outsiders = witness.forgeries(1.0).await;
    assert!(from_outsiders.is_empty(), "outsiders' messages arrived: {from_outsiders:?}");

    // (b) Robot 2's real certificate, lying: nothing but the engage arrives.
    let robot2 = swarm.holder_keys("robot-2").expect("secure").display().to_string();
    let done = forge(&swarm, "1,3", 1, &endpoints, &["--keys", &robot2, "--engage"]).await;
    assert_eq!(done["saw"], serde_json::json!(["1", "3"]), "robot 2's certificate joins: {done}");
    assert_eq!(done["peers"], endpoints.len(), "robot 2's certificate links to every member: {done}");
    let seen = witness.forgeries(1.5).await;
    let engage_key = Topic::Estop(EstopAction::Engage).key(&key_swarm);
    assert_eq!(seen, BTreeMap::from([(format!("estop on {engage_key}"), 3)]), "what arrived of robot 2's forgeries");
    // The operator releases the stop; the swarm hears it.
    release(&bus, &key_swarm).await;
    tokio::time::sleep(Duration::from_secs(1)).await;

    for id in running {
        let summary = swarm.stop(&format!("agent {id}")).expect("the agent stops cleanly");
        let counters = &summary["counters"];
        eprintln!("robot {id}: {counters}");
        // Every peer refused the forgeries (none was even decoded: zero spoofs, zero fixes).
        assert_eq!(counters["spoofed"], 0, "robot {id}: {summary}");
        assert_eq!(counters["ground_truth"], 0, "robot {id}: {summary}");
        assert_eq!(counters["malformed"], 0, "robot {id}: {summary}");
        // The control: robot 2's three engages and the operator's one release arrived, and
        // neither the outsiders' engages nor robot 2's forged releases did.
        assert_eq!(counters["estops"], 3, "robot {id}: {summary}");
        assert_eq!(counters["estop_releases"], 1, "robot {id}: {summary}");
        assert_eq!(summary["estopped"], false, "robot {id}: {summary}");
        let term = summary["task"]["term"].as_u64().unwrap_or(0);
        assert!(term < 1_000, "robot {id} took the forged term: {summary}");
    }
    swarm.stop("serve").expect("serve stops cleanly");
    let _ = std::fs::remove_dir_all(&scratch);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_robot_is_shut_out_once_the_peers_run_the_new_policy() {
    let _one = ONE_SWARM.lock().await;
    let name = format!("revoke{}", std::process::id());
    let mut swarm = Swarm::beside_secure(FORGER, &name).expect("the binaries are built and the keys made");
    let key_swarm = SwarmName::new(&name).expect("valid");
    // Robot 3's machine keeps its configuration: the attacker has it.
    let scratch = std::env::temp_dir().join(format!("swarm-revoke-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).expect("scratch");
    let stolen = scratch.join("robot-3");
    std::fs::create_dir_all(&stolen).expect("dir");
    let issued = swarm.holder_keys("robot-3").expect("secure");
    std::fs::copy(issued.join("zenoh.json5"), stolen.join("zenoh.json5")).expect("copied");
    let stolen_flags = ["--keys", &stolen.display().to_string(), "--engage"].map(str::to_owned);
    let stolen_flags: Vec<&str> = stolen_flags.iter().map(String::as_str).collect();

    let mut estops = Vec::new();
    for phase in ["before", "after"] {
        let bus = swarm.session().await.expect("the operator's session");
        let witness = Witness::start(
            bus.subscribe(&Pattern::AllEstops.key_expr(&key_swarm)).await.expect("subscribed"),
            key_swarm.clone(),
            FORGED,
        );
        for id in [1, 2] {
            swarm.start_agent(id, false).expect("agent starts");
        }
        let endpoints = swarm.endpoints();
        let done = forge(&swarm, "1,2", 3, &endpoints, &stolen_flags).await;
        let seen = witness.forgeries(1.0).await;
        eprintln!("{phase} revocation: robot 3 saw {} and delivered {seen:?}", done["saw"]);
        if phase == "before" {
            assert_eq!(done["saw"], serde_json::json!(["1", "2"]), "{done}");
            assert_eq!(done["peers"], endpoints.len(), "{done}");
            assert_eq!(seen.values().sum::<u32>(), 3, "{seen:?}");
            release(&bus, &key_swarm).await;
            tokio::time::sleep(Duration::from_millis(500)).await;
        } else {
            assert_eq!(done["saw"], serde_json::json!([]), "the revoked robot still sees the swarm: {done}");
            assert_eq!(done["peers"], endpoints.len(), "its TLS links stand (no revocation list in Zenoh): {done}");
            assert!(seen.is_empty(), "the revoked robot's messages arrived: {seen:?}");
        }
        for id in [1, 2] {
            let summary = swarm.stop(&format!("agent {id}")).expect("the agent stops cleanly");
            estops.push(summary["counters"]["estops"].as_u64());
        }
        drop(witness);
        // A loaded machine may take longer than Zenoh's close timeout; the next session listens
        // elsewhere anyway.
        if let Err(e) = bus.close().await {
            eprintln!("closing the {phase} session: {e}");
        }
        swarm.renew_own_endpoint().expect("an endpoint");
        if phase == "before" {
            let revoked = swarm.keys_ctl(&["revoke", "robot", "3"]).expect("revoked");
            eprintln!("{revoked}");
            assert_eq!(revoked["common_names"].as_array().map(Vec::len), Some(1), "{revoked}");
        }
    }
    // Both agents heard robot 3's three engages before, none after.
    assert_eq!(estops, [Some(3), Some(3), Some(0), Some(0)]);
    let _ = std::fs::remove_dir_all(&scratch);
}

#[test]
fn the_secure_demo_completes_its_task() {
    let _one = ONE_SWARM.blocking_lock();
    let swarm_sim = PathBuf::from(FORGER).with_file_name("swarm-sim");
    let out = std::env::temp_dir().join(format!("swarm-secure-demo-{}", std::process::id()));
    let swarm = format!("securedemo{}", std::process::id());
    let output = Command::new(&swarm_sim)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(["demo", "--secure", "--swarm", &swarm, "--timeout-s", "80", "--out"])
        .arg(&out)
        .output()
        .expect("swarm-sim demo runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "demo failed: {stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("secure"), "{stdout}");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).expect("JSON");
    assert_eq!(summary["consensus"]["completed"], true, "{summary}");
    for robot in summary["robots"].as_array().expect("robots") {
        eprintln!("robot {}: ATE {} m", robot["id"], robot["ate_rmse_m"]);
        // Measured 0.40–0.75 mm over five runs (docs/ACCURACY.md).
        assert!(robot["ate_rmse_m"].as_f64().expect("an ATE") <= 0.002, "{robot}");
    }
    // Every link was TLS (no process listened on TCP), and no log holds a secret: the keys'
    // PEM armour, or the base64 of any holder's key as the Zenoh files embed it.
    let secrets: Vec<String> = std::fs::read_dir(out.join("keys"))
        .expect("keys")
        .filter_map(|entry| std::fs::read_to_string(entry.ok()?.path().join("key.pem")).ok())
        .flat_map(|pem| {
            // The key's own text (its first line of base64, past the shared header), and a
            // stretch of the base64 of the whole PEM as the Zenoh files embed it, past the
            // part that only encodes the header.
            use base64::Engine as _;
            let body = pem.lines().nth(1).unwrap_or_default().to_owned();
            let embedded = base64::engine::general_purpose::STANDARD.encode(pem.as_bytes())[60..120].to_owned();
            [body, embedded]
        })
        .collect();
    assert_eq!(secrets.len(), 12, "three robots, the camera, the simulator, the operator");
    assert!(secrets.iter().all(|s| s.len() >= 40), "{secrets:?}");
    for log in ["serve.log", "overhead-cam.log", "agent-1.log", "agent-2.log", "agent-3.log"] {
        let text = std::fs::read_to_string(out.join(log)).expect("a log");
        assert!(!text.contains("tcp/127.0.0.1"), "{log} mentions a TCP endpoint");
        assert!(!text.contains("PRIVATE KEY"), "{log} holds a private key");
        for secret in &secrets {
            assert!(!text.contains(secret.as_str()), "{log} holds a key's base64");
        }
    }
    assert!(!stdout.contains("PRIVATE KEY"), "{stdout}");
    // The run's keys are private.
    use std::os::unix::fs::PermissionsExt as _;
    let mode = std::fs::metadata(out.join("keys/robot-1/key.pem")).expect("key").permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    let _ = std::fs::remove_dir_all(&out);
}

//! The Zenoh `Bus` between two sessions on loopback (one process; the multi-process tests are
//! in the tests crate): pattern subscriptions, and liveliness that reports existing, new and
//! undeclared tokens.

use std::time::Duration;

use swarm_protocols::bus::zenoh::{ZenohBus, ZenohConfig};
use swarm_protocols::{Bus, Liveliness, LivelinessWatcher, Pattern, RobotId, Subscriber, SwarmName, Topic};

fn free_endpoint() -> String {
    swarm_protocols::loopback::free_loopback_endpoint().expect("a free loopback port")
}

async fn pair() -> (ZenohBus, ZenohBus) {
    let endpoint = free_endpoint();
    let a = ZenohBus::open(&ZenohConfig::loopback(std::slice::from_ref(&endpoint), &[])).await.expect("listener opens");
    let b = ZenohBus::open(&ZenohConfig::loopback(&[], &[endpoint])).await.expect("connector opens");
    (a, b)
}

async fn next<W: LivelinessWatcher>(watch: &mut W) -> Liveliness {
    tokio::time::timeout(Duration::from_secs(10), watch.recv()).await.expect("in time").expect("open")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pattern_subscription_gets_only_matching_keys() {
    let swarm = SwarmName::new("zbus").expect("valid");
    let (a, b) = pair().await;
    let mut probes = a.subscribe(&Pattern::AllProbes.key_expr(&swarm)).await.expect("subscribe");
    let _token = a.declare_liveliness(&Topic::Alive(RobotId(1)).key(&swarm)).await.expect("token");
    let mut watch = b.watch_liveliness(&Pattern::AllAlive.key_expr(&swarm)).await.expect("watch");
    assert_eq!(next(&mut watch).await, Liveliness::Alive(Topic::Alive(RobotId(1)).key(&swarm)));
    // The subscription was declared before the token, on the same link: it is known now.
    b.publish(&Topic::Task(RobotId(2)).key(&swarm), b"not a probe key".to_vec()).await.expect("publish");
    b.publish(&Topic::Probe(RobotId(2)).key(&swarm), b"first".to_vec()).await.expect("publish");
    b.publish(&Topic::Probe(RobotId(3)).key(&swarm), b"second".to_vec()).await.expect("publish");
    let first = tokio::time::timeout(Duration::from_secs(10), probes.recv()).await.expect("in time").expect("sample");
    assert_eq!((first.key.as_str(), first.payload.as_slice()), ("swarm/zbus/robot/2/probe", &b"first"[..]));
    let second = tokio::time::timeout(Duration::from_secs(10), probes.recv()).await.expect("in time").expect("sample");
    assert_eq!(second.key, "swarm/zbus/robot/3/probe");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropped_token_is_reported_gone() {
    let swarm = SwarmName::new("zlive").expect("valid");
    let (a, b) = pair().await;
    let mut watch = b.watch_liveliness(&Pattern::AllAlive.key_expr(&swarm)).await.expect("watch");
    let key = Topic::Alive(RobotId(5)).key(&swarm);
    let token = a.declare_liveliness(&key).await.expect("token");
    assert_eq!(next(&mut watch).await, Liveliness::Alive(key.clone()));
    drop(token);
    assert_eq!(next(&mut watch).await, Liveliness::Gone(key));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_zenoh_config_file_is_a_clear_error() {
    let config = ZenohConfig { config_file: Some("/nonexistent/zenoh.json5".into()), ..ZenohConfig::default() };
    let err = ZenohBus::open(&config).await.err().expect("refused");
    assert!(err.to_string().contains("/nonexistent/zenoh.json5"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_malformed_endpoint_is_a_clear_error() {
    let config = ZenohConfig::loopback(&["carrier-pigeon/127.0.0.1:1".to_owned()], &[]);
    assert!(ZenohBus::open(&config).await.is_err());
}

//! The swarm's task with real processes on loopback Zenoh: `swarm-sim serve` (robots obeying
//! wheel commands) and three `swarm-agent`s with the task configured. Each agent localizes,
//! runs its cylinder detector, takes part in the election over the task keys, and drives its
//! robot through its wheel loop; the master plans the formation from the probes. In the end every
//! robot stands in formation around the target (on the ring within 2 cm, facing it), under one
//! master, with the task done.

use std::time::Duration;

use serde_json::Value;
use swarm_protocols::bus::zenoh::{ZenohBus, ZenohConfig};
use swarm_protocols::loopback::free_loopback_endpoint;
use swarm_protocols::{decode_on_key, Bus, Received, RobotId, SimMessage, Subscriber, SwarmName, Topic};
use swarm_sim::world::World;

mod support;

const SWARM_SIM: &str = env!("CARGO_BIN_EXE_swarm-sim");
const DURATION_S: f64 = 30.0;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_agents_elect_a_master_and_form_up_around_the_target() {
    let swarm_name = "tasktest";
    let swarm = SwarmName::new(swarm_name).expect("valid");
    let world = World::default_arena().expect("valid");
    let target = world.cylinders.iter().find(|c| c.target).expect("a target").circle;
    let sim_endpoint = free_loopback_endpoint().expect("port");
    let (mut agents, _endpoints) = support::spawn_task_agents(SWARM_SIM, &world, swarm_name, &sim_endpoint);
    let bus = ZenohBus::open(&ZenohConfig::loopback(&[], std::slice::from_ref(&sim_endpoint))).await.expect("bus");
    let mut truth = bus.subscribe(&Topic::SimTruth.key(&swarm)).await.expect("truth");
    let sim = support::spawn_serve(SWARM_SIM, swarm_name, DURATION_S, &sim_endpoint);
    let mut last;
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(DURATION_S * 3.0 + 30.0);
    loop {
        let sample = tokio::select! {
            s = truth.recv() => s.expect("the session stays open"),
            _ = tokio::time::sleep_until(deadline) => panic!("the run did not finish in time"),
        };
        if let Ok((_, Received::Sim(SimMessage::TruePoses(t)))) = decode_on_key(&swarm, &sample.key, &sample.payload) {
            let done = t.stamp.as_secs_f64() >= DURATION_S - 0.2;
            last = Some(t);
            if done {
                break;
            }
        }
    }
    let stopped = sim.wait_line(Duration::from_secs(30), |l| l.contains("\"stopped\"")).expect("serve stops");
    let stopped: Value =
        serde_json::from_str(stopped.split_once('{').map(|(_, r)| format!("{{{r}")).as_deref().unwrap_or("{}"))
            .unwrap_or(Value::Null);
    let mut masters = Vec::new();
    for agent in agents.iter_mut() {
        agent.signal(libc::SIGTERM).expect("signal");
        let summary = agent.wait_line(Duration::from_secs(20), |l| l.contains("\"stopped\"")).expect("summary");
        let summary: Value = serde_json::from_str(&summary).expect("JSON");
        let task = &summary["task"];
        assert_eq!(task["done"], true, "{summary}");
        masters.push(task["master"].clone());
        assert_eq!(summary["counters"]["malformed"], 0, "{summary}");
        assert!(agent.wait_exit(Duration::from_secs(10)).expect("exits").success());
    }
    assert!(masters.iter().all(|m| *m == masters[0] && !m.is_null()), "one master: {masters:?}");
    let truth = last.expect("true poses");
    let ring = target.radius_m + 0.05 + 0.1;
    swarm_tests::swarm::assert_in_formation(&truth, [target.center.x, target.center.y], ring, &[]);
    assert_eq!(stopped["contacts"], 0, "{stopped}");
    let _ = RobotId(0);
}

//! SIGKILL of the task master mid-task, with real processes on loopback Zenoh: `swarm-sim serve`
//! and three `swarm-agent`s with the task. Once the master has commanded the formation and the
//! robots are driving, the master's process is killed without warning. The other two see its
//! liveliness token vanish, elect a new master in a higher term, which plans the formation again
//! without the dead robot (around it, as an obstacle), and the task completes: both robots stand
//! on the ring around the target, facing it, and both report the task done under the new master.

use std::time::Duration;

use swarm_protocols::{decode_on_key, Bus, Pattern, Received, SimMessage, Subscriber, SwarmMessage, SwarmName, Topic};
use swarm_tests::swarm::{assert_in_formation, Swarm};

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");
/// Sim seconds the run may take in all.
const DURATION_S: f64 = 60.0;
/// The default arena's target cylinder: centre and radius (sim/worlds/default.toml), and the
/// ring of the formation around it (robot radius 0.1 m, standoff 0.05 m).
const TARGET: [f64; 2] = [0.45, 0.2];
const RING_M: f64 = 0.055 + 0.05 + 0.1;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn when_the_master_is_killed_mid_task_the_others_reassign_and_complete() {
    let name = format!("failover{}", std::process::id());
    let mut swarm = Swarm::beside(BUS_PEER, &name).expect("the binaries are built");
    let key_swarm = SwarmName::new(&name).expect("valid");
    let bus = swarm.session().await.expect("bus");
    let mut tasks = bus.subscribe(&Pattern::AllTasks.key_expr(&key_swarm)).await.expect("tasks");
    let mut truth = bus.subscribe(&Topic::SimTruth.key(&key_swarm)).await.expect("truth");
    for id in swarm.robots() {
        swarm.start_agent(id, false).expect("agent starts");
    }
    swarm.start_serve(DURATION_S, &[]).expect("serve starts");

    let mut sim_t = 0.0;
    // (master, term, sim time) of the first formation command; the robot killed.
    let mut first_command: Option<(u32, u64, f64)> = None;
    let mut killed: Option<u32> = None;
    let done_by: Option<(u32, u64)>;
    let mut last_truth = None;
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(DURATION_S * 2.0 + 30.0);
    loop {
        let sample = tokio::select! {
            s = tasks.recv() => s.expect("the session stays open"),
            s = truth.recv() => s.expect("the session stays open"),
            _ = tokio::time::sleep_until(deadline) => panic!("no new master completed the task in time (killed {killed:?})"),
        };
        let Ok((_, received)) = decode_on_key(&key_swarm, &sample.key, &sample.payload) else { continue };
        match received {
            Received::Sim(SimMessage::TruePoses(t)) => {
                sim_t = t.stamp.as_secs_f64();
                assert!(sim_t < DURATION_S - 0.5, "the task did not complete after the master died");
                last_truth = Some(t);
            }
            Received::Swarm(SwarmMessage::PathFollowing(m)) if first_command.is_none() => {
                first_command = Some((m.robot_id.0, m.term, sim_t));
                eprintln!("robot {} commands the formation in term {} at {sim_t:.2} s", m.robot_id.0, m.term);
            }
            Received::Swarm(SwarmMessage::TaskDone(m)) => {
                if killed.is_none() {
                    panic!("the task completed before the master was killed: the robots drove too fast for this test");
                }
                if Some(m.robot_id.0) != killed {
                    done_by = Some((m.robot_id.0, m.term));
                    break;
                }
            }
            _ => {}
        }
        // Mid-task: a second after the first command, the robots are on their way.
        if let (Some((master, _, at)), None) = (first_command, killed) {
            if sim_t >= at + 1.0 {
                eprintln!("killing the master, robot {master}, at {sim_t:.2} s");
                swarm.kill(&format!("agent {master}")).expect("kill");
                killed = Some(master);
            }
        }
    }
    let (first_master, first_term, _) = first_command.expect("a command");
    let killed = killed.expect("the master was killed");
    let (new_master, new_term) = done_by.expect("done");
    eprintln!("robot {new_master} completed the task in term {new_term} at {sim_t:.2} s");
    assert_eq!(killed, first_master);
    assert_ne!(new_master, killed);
    assert!(new_term > first_term, "a new term: {new_term} after {first_term}");
    // Let the last steps land, then look at where the living robots stand.
    let settle_until = sim_t + 1.0;
    while sim_t < settle_until {
        let sample = tokio::time::timeout(Duration::from_secs(10), truth.recv()).await.expect("truth").expect("open");
        if let Ok((_, Received::Sim(SimMessage::TruePoses(t)))) =
            decode_on_key(&key_swarm, &sample.key, &sample.payload)
        {
            sim_t = t.stamp.as_secs_f64();
            last_truth = Some(t);
        }
    }
    let truth = last_truth.expect("true poses");
    assert_in_formation(&truth, TARGET, RING_M, &[killed]);
    for id in swarm.robots().into_iter().filter(|&id| id != killed) {
        let summary = swarm.stop(&format!("agent {id}")).expect("stops cleanly");
        assert_eq!(summary["task"]["done"], true, "{summary}");
        assert_eq!(summary["task"]["master"], new_master, "{summary}");
    }
    let _ = bus.close().await;
}

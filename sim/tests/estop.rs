//! The emergency stop with real processes on loopback Zenoh: `swarm-sim serve` and three agents
//! driving into formation; `swarm-agent estop` stops every robot within 200 ms of sim time (and
//! they stay stopped), `swarm-agent estop --release` lets them go on, and the task completes.

use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use swarm_protocols::bus::zenoh::{ZenohBus, ZenohConfig};
use swarm_protocols::loopback::free_loopback_endpoint;
use swarm_protocols::{
    decode_on_key, Bus, Pattern, Pose2, Received, SimMessage, Subscriber, SwarmMessage, SwarmName, Topic,
};
use swarm_sim::world::World;

mod support;

const SWARM_SIM: &str = env!("CARGO_BIN_EXE_swarm-sim");
const DURATION_S: f64 = 30.0;

fn run_tool(args: &[&str], connect: &[String]) {
    let mut command = Command::new(support::swarm_agent(SWARM_SIM));
    command.args(["estop"]).args(args);
    for ep in connect {
        command.args(["--connect", ep]);
    }
    let status = command.status().expect("swarm-agent estop runs");
    assert!(status.success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_robot_stops_within_200_ms_and_the_task_resumes_after_release() {
    let swarm_name = "estoptest";
    let swarm = SwarmName::new(swarm_name).expect("valid");
    let world = World::default_arena().expect("valid");
    let sim_endpoint = free_loopback_endpoint().expect("port");
    let (mut agents, endpoints) = support::spawn_task_agents(SWARM_SIM, &world, swarm_name, &sim_endpoint);
    let mut connect = vec![sim_endpoint.clone()];
    connect.extend(endpoints.iter().cloned());
    let bus = ZenohBus::open(&ZenohConfig::loopback(&[], &connect)).await.expect("bus");
    let mut truth = bus.subscribe(&Topic::SimTruth.key(&swarm)).await.expect("truth");
    let mut estops = bus.subscribe(&Pattern::AllEstops.key_expr(&swarm)).await.expect("estop");
    let sim = support::spawn_serve(SWARM_SIM, swarm_name, DURATION_S, &sim_endpoint);

    let swarm_arg = ["--swarm", swarm_name];
    let mut last: Option<(f64, Vec<Pose2>)> = None;
    let mut speeds: Vec<(f64, f64)> = Vec::new(); // (sim time, fastest robot's speed)
    let mut engaged_at: Option<f64> = None;
    let mut released = false;
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(DURATION_S * 3.0 + 30.0);
    let mut tool: Option<tokio::task::JoinHandle<()>> = None;
    loop {
        let sample = tokio::select! {
            s = truth.recv() => s.expect("open"),
            s = estops.recv() => s.expect("open"),
            _ = tokio::time::sleep_until(deadline) => panic!("the run did not finish in time"),
        };
        let Ok((_, received)) = decode_on_key(&swarm, &sample.key, &sample.payload) else { continue };
        match received {
            Received::Sim(SimMessage::TruePoses(t)) => {
                let now = t.stamp.as_secs_f64();
                let poses: Vec<Pose2> = t.robots.iter().map(|r| r.pose).collect();
                if let Some((then, before)) = &last {
                    let dt = now - then;
                    if dt > 0.0 {
                        let fastest = poses
                            .iter()
                            .zip(before)
                            .map(|(a, b)| (a.x - b.x).hypot(a.y - b.y) / dt)
                            .fold(0.0, f64::max);
                        speeds.push((now, fastest));
                        // Engage once the robots are on their way.
                        if tool.is_none() && now > 2.0 && fastest > 0.05 {
                            let connect = connect.clone();
                            tool = Some(tokio::task::spawn_blocking(move || run_tool(&swarm_arg, &connect)));
                        }
                    }
                }
                last = Some((now, poses));
                // Two seconds stopped, then release.
                if let Some(at) = engaged_at {
                    if !released && now > at + 2.0 {
                        released = true;
                        let connect = connect.clone();
                        tokio::task::spawn_blocking(move || run_tool(&["--release", "--swarm", "estoptest"], &connect));
                    }
                }
                if now >= DURATION_S - 0.2 {
                    break;
                }
            }
            Received::Swarm(SwarmMessage::Estop(e)) if e.engaged && engaged_at.is_none() => {
                engaged_at = last.as_ref().map(|(t, _)| *t);
            }
            _ => {}
        }
    }
    let at = engaged_at.expect("the stop was engaged");
    // Stopped within 200 ms of sim time, and still stopped until the release.
    let stopped = speeds.iter().find(|(t, v)| *t >= at && *v < 0.005).map(|(t, _)| *t).expect("the robots stopped");
    eprintln!("engaged at {at:.3} s (sim), every robot below 5 mm/s at {stopped:.3} s: {:.0} ms", (stopped - at) * 1e3);
    assert!(stopped - at <= 0.2, "robots stopped {:.0} ms after the emergency stop", (stopped - at) * 1e3);
    let moving_while_stopped = speeds.iter().filter(|(t, v)| *t > stopped && *t < at + 1.9 && *v > 0.005).count();
    assert_eq!(moving_while_stopped, 0, "a robot moved while stopped");
    for agent in agents.iter_mut() {
        agent.signal(libc::SIGTERM).expect("signal");
        let summary = agent.wait_line(Duration::from_secs(20), |l| l.contains("\"stopped\"")).expect("summary");
        let summary: Value = serde_json::from_str(&summary).expect("JSON");
        assert!(summary["counters"]["estops"].as_u64().expect("count") >= 1, "{summary}");
        assert!(summary["counters"]["estop_releases"].as_u64().expect("count") >= 1, "{summary}");
        assert_eq!(summary["estopped"], false, "{summary}");
        assert_eq!(summary["task"]["done"], true, "the task completed after the release: {summary}");
        assert!(agent.wait_exit(Duration::from_secs(10)).expect("exits").success());
    }
    drop(sim);
}

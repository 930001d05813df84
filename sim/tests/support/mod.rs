//! What the multi-process swarm tests share: starting one task agent per robot of a world,
//! meshed with each other and connected to the simulator, and the simulator itself.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use swarm_protocols::loopback::free_loopback_endpoint;
use swarm_sim::world::World;
use swarm_tests::process::TestChild;

/// The swarm-agent binary next to swarm-sim.
pub fn swarm_agent(swarm_sim: &str) -> PathBuf {
    let path = PathBuf::from(swarm_sim).with_file_name("swarm-agent");
    assert!(path.exists(), "{} is missing: build the workspace first (scripts/test.sh does)", path.display());
    path
}

/// One agent per robot of `world` with the task config, at the world's start poses, each
/// listening on its own endpoint and connected to the simulator and to the agents before it.
/// Returns them (ready) and their endpoints.
pub fn spawn_task_agents(
    swarm_sim: &str,
    world: &World,
    swarm_name: &str,
    sim_endpoint: &str,
) -> (Vec<TestChild>, Vec<String>) {
    let config = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/agent-task.example.toml");
    let endpoints: Vec<String> = world.robots.iter().map(|_| free_loopback_endpoint().expect("port")).collect();
    let mut agents = Vec::new();
    for (i, robot) in world.robots.iter().enumerate() {
        let mut command = Command::new(swarm_agent(swarm_sim));
        command
            .args(["--id", &robot.id.0.to_string(), "--hardware", "sim", "--swarm", swarm_name, "--config"])
            .arg(&config)
            .arg(format!("--start-pose={},{},{}", robot.start.x, robot.start.y, robot.start.theta))
            .args(["--listen", &endpoints[i], "--connect", sim_endpoint]);
        // A fresh state directory: each test's swarm starts a new task.
        let state_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{swarm_name}-robot-{}", robot.id.0));
        let _ = std::fs::remove_dir_all(&state_dir);
        let provisioned = Command::new(swarm_agent(swarm_sim))
            .args(["init-state", "--id", &robot.id.0.to_string(), "--swarm", swarm_name, "--state-dir"])
            .arg(&state_dir)
            .status()
            .expect("swarm-agent init-state runs");
        assert!(provisioned.success(), "swarm-agent init-state");
        command.arg("--state-dir").arg(&state_dir);
        for other in &endpoints[..i] {
            command.args(["--connect", other]);
        }
        let agent = TestChild::spawn(&format!("swarm-agent {}", robot.id.0), command).expect("starts");
        agent.wait_line(Duration::from_secs(30), |l| l.contains("\"ready\"")).expect("ready");
        agents.push(agent);
    }
    (agents, endpoints)
}

/// `swarm-sim serve` on the default arena at real time for `duration_s` sim seconds, listening
/// on `listen`; returned once it is ready.
pub fn spawn_serve(swarm_sim: &str, swarm_name: &str, duration_s: f64, listen: &str) -> TestChild {
    let mut command = Command::new(swarm_sim);
    command.args(["serve", "--swarm", swarm_name, "--rate", "1", "--duration-s", &duration_s.to_string()]);
    command.args(["--listen", listen]);
    let sim = TestChild::spawn("swarm-sim serve", command).expect("starts");
    sim.wait_line(Duration::from_secs(30), |l| l.contains("\"ready\"")).expect("serve ready");
    sim
}

//! A swarm of real processes for the multi-process tests: `swarm-sim serve`, `swarm-agent`s with
//! the task (from the default arena's start poses or from the overhead camera) and
//! `overhead-cam`, started in any order and meshed on loopback Zenoh (each newcomer connects
//! to every process running and to the test's own session), stopped or killed one by one, and
//! every process reaped when the swarm drops.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde_json::Value;

use crate::process::TestChild;
use swarm_protocols::loopback::{free_loopback_endpoint, free_loopback_quic_endpoint};

/// One process of the swarm.
struct Member {
    child: TestChild,
    endpoint: String,
}

/// The processes of one test's swarm.
pub struct Swarm {
    name: String,
    bin_dir: PathBuf,
    root: PathBuf,
    own_endpoint: String,
    members: BTreeMap<String, Member>,
    starts: BTreeMap<u32, [f64; 3]>,
    /// The agents' state directories live here, one per robot; removed with the swarm.
    state_root: PathBuf,
    /// Robots whose state directory was provisioned (`swarm-agent init-state`).
    provisioned: std::collections::BTreeSet<u32>,
    /// A secure swarm's key store (in `state_root`): every member then runs with `--keys`.
    keys: Option<PathBuf>,
}

impl Drop for Swarm {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.state_root);
    }
}

/// The default arena's robots and their start poses, from sim/worlds/default.toml.
fn default_starts(root: &Path) -> Result<BTreeMap<u32, [f64; 3]>, String> {
    let path = root.join("sim/worlds/default.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let world: toml::Value = text.parse().map_err(|e| format!("{}: {e}", path.display()))?;
    let robots = world.get("robots").and_then(toml::Value::as_array).ok_or("the world has no robots")?;
    robots
        .iter()
        .map(|robot| {
            let id = robot.get("id").and_then(toml::Value::as_integer).ok_or("a robot without an id")?;
            let start = robot.get("start").and_then(toml::Value::as_array).ok_or("a robot without a start")?;
            let pose: Vec<f64> =
                start.iter().filter_map(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64))).collect();
            let pose: [f64; 3] = pose.try_into().map_err(|_| format!("robot {id}: start is not x, y, theta"))?;
            Ok((u32::try_from(id).map_err(|_| format!("robot id {id}"))?, pose))
        })
        .collect()
}

impl Swarm {
    /// A swarm named `name` whose binaries sit next to `exe` (a test's `CARGO_BIN_EXE_*`), with
    /// the test's own session to listen on [`own_endpoint`](Self::own_endpoint).
    pub fn beside(exe: &str, name: &str) -> Result<Self, String> {
        let bin_dir = Path::new(exe).parent().ok_or_else(|| format!("{exe} has no folder"))?;
        Self::new(bin_dir, name)
    }

    /// A swarm named `name` whose binaries sit in `bin_dir`.
    pub fn new(bin_dir: &Path, name: &str) -> Result<Self, String> {
        let root = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
        for binary in ["swarm-sim", "swarm-agent", "overhead-cam"] {
            if !bin_dir.join(binary).exists() {
                return Err(format!("{} is missing: build the workspace first", bin_dir.join(binary).display()));
            }
        }
        Ok(Swarm {
            name: name.to_owned(),
            bin_dir: bin_dir.to_owned(),
            starts: default_starts(&root)?,
            root,
            own_endpoint: free_loopback_endpoint().map_err(|e| e.to_string())?,
            members: BTreeMap::new(),
            state_root: std::env::temp_dir().join(format!("swarm-test-state-{name}-{}", std::process::id())),
            provisioned: std::collections::BTreeSet::new(),
            keys: None,
        })
    }

    /// [`beside`](Self::beside), secure: a key store made for the test by `swarm-ctl keys`
    /// with a certificate for each robot, the camera, the simulator and the test's own session
    /// (`operator test`); every endpoint is TLS and every member runs with its `--keys`.
    pub fn beside_secure(exe: &str, name: &str) -> Result<Self, String> {
        let mut swarm = Self::beside(exe, name)?;
        let dir = swarm.state_root.join("keys");
        swarm.swarm_ctl(&["keys", "init", "--dir", &dir.display().to_string(), "--swarm", name])?;
        swarm.keys = Some(dir);
        for id in swarm.robots() {
            swarm.keys_ctl(&["issue", "robot", &id.to_string()])?;
        }
        for holder in [&["camera"][..], &["sim"], &["operator", "test"]] {
            swarm.keys_ctl(&[&["issue"][..], holder].concat())?;
        }
        swarm.own_endpoint = swarm.endpoint()?;
        Ok(swarm)
    }

    /// Runs `swarm-ctl ARGS`; returns its JSON line.
    pub fn swarm_ctl(&self, args: &[&str]) -> Result<Value, String> {
        let output =
            Command::new(self.bin_dir.join("swarm-ctl")).args(args).output().map_err(|e| format!("swarm-ctl: {e}"))?;
        if !output.status.success() {
            return Err(format!("swarm-ctl {}: {}", args.join(" "), String::from_utf8_lossy(&output.stderr)));
        }
        serde_json::from_slice(&output.stdout).map_err(|e| format!("swarm-ctl {}: not JSON: {e}", args.join(" ")))
    }

    /// Runs `swarm-ctl keys ARGS --dir <this swarm's key store>`.
    pub fn keys_ctl(&self, args: &[&str]) -> Result<Value, String> {
        let dir = self.keys.as_ref().ok_or("not a secure swarm")?.display().to_string();
        self.swarm_ctl(&[&["keys"][..], args, &["--dir", &dir]].concat())
    }

    /// A holder's folder (`robot-3`, `camera-0`, `sim`, `operator-test`) in the key store.
    pub fn holder_keys(&self, holder: &str) -> Option<PathBuf> {
        self.keys.as_ref().map(|dir| dir.join(holder))
    }

    /// An outsider's Zenoh config (removed with the swarm): it speaks TLS and trusts this
    /// secure swarm's CA, but has no certificate of its own.
    pub fn no_certificate_config(&self) -> Result<PathBuf, String> {
        let ca = self.keys.as_ref().ok_or("not a secure swarm")?.join("ca.pem");
        let dir = self.state_root.join("outsider");
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let path = dir.join("no-certificate.json5");
        let config = serde_json::json!({"mode": "peer", "transport": {"link": {"tls": {
            "root_ca_certificate": ca, "enable_mtls": false, "verify_name_on_connect": false}}}});
        std::fs::write(&path, config.to_string()).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(path)
    }

    /// A fresh loopback endpoint: `quic/…` in a secure swarm, `tcp/…` otherwise.
    pub fn endpoint(&self) -> Result<String, String> {
        let endpoint = if self.keys.is_some() { free_loopback_quic_endpoint() } else { free_loopback_endpoint() };
        endpoint.map_err(|e| e.to_string())
    }

    /// Provisions robot `id`'s state directory once, as an install would (`swarm-agent
    /// init-state`): its first start then needs no amnesia wait. Later calls do nothing, so a
    /// restarted agent finds what it wrote, and a test that erases the directory sees the wait.
    pub fn provision(&mut self, id: u32) -> Result<(), String> {
        if !self.provisioned.insert(id) {
            return Ok(());
        }
        let output = Command::new(self.bin_dir.join("swarm-agent"))
            .args(["init-state", "--id", &id.to_string(), "--swarm", &self.name, "--state-dir"])
            .arg(self.state_dir(id))
            .output()
            .map_err(|e| format!("swarm-agent init-state: {e}"))?;
        if !output.status.success() {
            return Err(format!("swarm-agent init-state: {}", String::from_utf8_lossy(&output.stderr)));
        }
        Ok(())
    }

    /// Robot `id`'s state directory (its task's election state survives a restart there).
    pub fn state_dir(&self, id: u32) -> PathBuf {
        self.state_root.join(format!("robot-{id}"))
    }

    /// The test's own Zenoh session, listening on [`own_endpoint`](Self::own_endpoint) (in a
    /// secure swarm with the `operator test` certificate).
    pub async fn session(&self) -> Result<swarm_protocols::bus::zenoh::ZenohBus, String> {
        let config = swarm_protocols::bus::zenoh::ZenohConfig {
            keys: self.holder_keys("operator-test"),
            ..swarm_protocols::bus::zenoh::ZenohConfig::loopback(std::slice::from_ref(&self.own_endpoint), &[])
        };
        swarm_protocols::bus::zenoh::ZenohBus::open(&config).await.map_err(|e| e.to_string())
    }

    /// Moves the test's own session to a fresh endpoint (members started from now on connect
    /// there), for a test that closes its session and opens another while the old one's port
    /// may not be free yet.
    pub fn renew_own_endpoint(&mut self) -> Result<(), String> {
        self.own_endpoint = self.endpoint()?;
        Ok(())
    }

    /// The endpoint the test's own Zenoh session listens on: every process connects to it.
    pub fn own_endpoint(&self) -> &str {
        &self.own_endpoint
    }

    /// Every endpoint of the swarm: the test's own and each running member's.
    pub fn endpoints(&self) -> Vec<String> {
        std::iter::once(self.own_endpoint.clone()).chain(self.members.values().map(|m| m.endpoint.clone())).collect()
    }

    /// The swarm's name (in every key).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// A binary of the workspace.
    pub fn binary(&self, name: &str) -> PathBuf {
        self.bin_dir.join(name)
    }

    /// The robots of the default arena.
    pub fn robots(&self) -> Vec<u32> {
        self.starts.keys().copied().collect()
    }

    /// A file of the repository.
    pub fn repo_file(&self, relative: &str) -> PathBuf {
        self.root.join(relative)
    }

    /// Starts `command` (a binary that takes `--listen` and `--connect`) as member `name`,
    /// listening on a fresh endpoint and connected to the test and to every member running. In
    /// a secure swarm, `agent N` runs with robot N's keys, `serve` with the simulator's and
    /// `camera` with the camera's; any other member brings its own.
    pub fn start(&mut self, name: &str, mut command: Command) -> Result<(), String> {
        if self.members.contains_key(name) {
            return Err(format!("{name} is already running"));
        }
        let holder = match name {
            "serve" => Some("sim".to_owned()),
            "camera" => Some("camera-0".to_owned()),
            _ => name.strip_prefix("agent ").map(|id| format!("robot-{id}")),
        };
        if let Some(dir) = holder.and_then(|h| self.holder_keys(&h)) {
            command.arg("--keys").arg(dir);
        }
        let endpoint = self.endpoint()?;
        command.args(["--listen", &endpoint, "--connect", &self.own_endpoint]);
        for member in self.members.values() {
            command.args(["--connect", &member.endpoint]);
        }
        let child = TestChild::spawn(name, command).map_err(|e| format!("{name}: {e}"))?;
        self.members.insert(name.to_owned(), Member { child, endpoint });
        Ok(())
    }

    /// Starts `command` as member `name` with the endpoints it was given and none of the
    /// swarm's (a process that is not to join it: it neither listens nor gets `--keys`).
    pub fn start_unlisted(&mut self, name: &str, command: Command) -> Result<(), String> {
        if self.members.contains_key(name) {
            return Err(format!("{name} is already running"));
        }
        let child = TestChild::spawn(name, command).map_err(|e| format!("{name}: {e}"))?;
        // Nobody connects to it: its endpoint is the test's own, for the member table.
        self.members.insert(name.to_owned(), Member { child, endpoint: self.own_endpoint.clone() });
        Ok(())
    }

    /// `swarm-sim serve` on the default arena at real time for `duration_s` sim seconds, with
    /// `extra` flags; waits for it to be ready.
    pub fn start_serve(&mut self, duration_s: f64, extra: &[&str]) -> Result<(), String> {
        self.start_serve_at(1.0, duration_s, extra)
    }

    /// [`Self::start_serve`] with the sim clock at `rate` times real time (below 1 gives every
    /// process more wall time per sim second on a loaded machine).
    pub fn start_serve_at(&mut self, rate: f64, duration_s: f64, extra: &[&str]) -> Result<(), String> {
        let mut command = Command::new(self.bin_dir.join("swarm-sim"));
        let (rate, duration) = (rate.to_string(), duration_s.to_string());
        command.args(["serve", "--swarm", &self.name, "--rate", &rate, "--duration-s", &duration]);
        command.args(extra);
        self.start("serve", command)?;
        self.wait_line("serve", Duration::from_secs(30), |l| l.contains("\"ready\"")).map(|_| ())
    }

    /// `swarm-agent` for robot `id` with the task config of the default arena, starting from its
    /// start pose or (`from_camera`) from the overhead camera's first ground truth; waits for it
    /// to be ready.
    pub fn start_agent(&mut self, id: u32, from_camera: bool) -> Result<(), String> {
        let config = self.root.join("config/agent-task.example.toml");
        self.start_agent_with(id, from_camera, &config)
    }

    /// [`start_agent`](Self::start_agent) with another config file.
    pub fn start_agent_with(&mut self, id: u32, from_camera: bool, config: &Path) -> Result<(), String> {
        self.start_agent_args(id, from_camera, config, &[])
    }

    /// [`start_agent_with`](Self::start_agent_with) with `extra` flags.
    pub fn start_agent_args(
        &mut self,
        id: u32,
        from_camera: bool,
        config: &Path,
        extra: &[&str],
    ) -> Result<(), String> {
        let start = *self.starts.get(&id).ok_or(format!("robot {id} is not in the default arena"))?;
        self.provision(id)?;
        let mut command = Command::new(self.bin_dir.join("swarm-agent"));
        command.args(["--id", &id.to_string(), "--hardware", "sim", "--swarm", &self.name, "--config"]).arg(config);
        command.arg("--state-dir").arg(self.state_dir(id));
        if !from_camera {
            command.arg(format!("--start-pose={},{},{}", start[0], start[1], start[2]));
        }
        command.args(extra);
        let name = format!("agent {id}");
        self.start(&name, command)?;
        self.wait_line(&name, Duration::from_secs(30), |l| l.contains("\"ready\"")).map(|_| ())
    }

    /// `overhead-cam run --source sim` with the example config. It is ready (prints so) once it
    /// has registered on the simulator's frames: wait for that with [`wait_line`](Self::wait_line)
    /// if the test needs it.
    pub fn start_camera(&mut self) -> Result<(), String> {
        let mut command = Command::new(self.bin_dir.join("overhead-cam"));
        command
            .args(["run", "--config"])
            .arg(self.root.join("config/overhead-cam.example.toml"))
            .args(["--source", "sim", "--swarm", &self.name]);
        self.start("camera", command)
    }

    /// The next stdout line of member `name` that satisfies `wanted`.
    pub fn wait_line(&self, name: &str, timeout: Duration, wanted: impl Fn(&str) -> bool) -> Result<String, String> {
        self.members.get(name).ok_or(format!("no member {name}"))?.child.wait_line(timeout, wanted)
    }

    /// Sends `signal` to member `name`.
    pub fn signal(&self, name: &str, signal: i32) -> Result<(), String> {
        self.members.get(name).ok_or(format!("no member {name}"))?.child.signal(signal)
    }

    /// SIGKILLs member `name` and forgets it (later members do not connect to it).
    pub fn kill(&mut self, name: &str) -> Result<(), String> {
        let mut member = self.members.remove(name).ok_or(format!("no member {name}"))?;
        member.child.kill();
        Ok(())
    }

    /// SIGTERMs member `name`, waits for its final JSON line (`"stopped"`) and its exit, and
    /// returns that line parsed. A member that does not stop cleanly is an error.
    pub fn stop(&mut self, name: &str) -> Result<Value, String> {
        let mut member = self.members.remove(name).ok_or(format!("no member {name}"))?;
        member.child.signal(libc::SIGTERM)?;
        let line = member.child.wait_line(Duration::from_secs(30), |l| l.contains("\"stopped\""))?;
        let status = member.child.wait_exit(Duration::from_secs(15))?;
        if !status.success() {
            return Err(format!("{name} exited with {status}"));
        }
        let json = line.find('{').map_or("", |at| &line[at..]);
        serde_json::from_str(json).map_err(|e| format!("{name}: its summary is not JSON ({e}): {line}"))
    }

    /// Waits for member `name` to exit on its own and forgets it; kills it after `timeout`.
    pub fn wait_exit(&mut self, name: &str, timeout: Duration) -> Result<std::process::ExitStatus, String> {
        let mut member = self.members.remove(name).ok_or(format!("no member {name}"))?;
        member.child.wait_exit(timeout)
    }

    /// Whether member `name` is still running.
    pub fn running(&mut self, name: &str) -> bool {
        self.members.get_mut(name).is_some_and(|m| m.child.try_status().is_none())
    }
}

/// Checks that every robot of `truth` but those in `except` stands on the formation's ring of
/// radius `ring_m` around `target` (within 2 cm) facing it (within 4°); panics naming the robot
/// otherwise.
pub fn assert_in_formation(truth: &swarm_protocols::TruePoses, target: [f64; 2], ring_m: f64, except: &[u32]) {
    for robot in truth.robots.iter().filter(|r| !except.contains(&r.robot_id.0)) {
        let (dx, dy) = (target[0] - robot.pose.x, target[1] - robot.pose.y);
        let off_ring = (dx.hypot(dy) - ring_m).abs();
        let facing = swarm_protocols::wrap_angle(dy.atan2(dx) - robot.pose.theta).to_degrees();
        eprintln!(
            "robot {}: {:.1} mm off the ring, {facing:.2}° from facing the target",
            robot.robot_id.0,
            off_ring * 1e3
        );
        assert!(off_ring <= 0.02, "robot {}: {off_ring} m off the ring", robot.robot_id.0);
        assert!(facing.abs() <= 4.0, "robot {}: {facing}° from facing the target", robot.robot_id.0);
    }
}

/// The test's view of a running swarm over its own Zenoh session: true poses and task messages.
pub struct Watch<S: swarm_protocols::Subscriber> {
    swarm: swarm_protocols::SwarmName,
    truth: S,
    tasks: S,
    /// The latest sim time seen, seconds.
    pub sim_s: f64,
    /// The latest true poses.
    pub last_truth: Option<swarm_protocols::TruePoses>,
}

/// What a watch saw next.
pub enum Seen {
    /// True poses (also kept in [`Watch::last_truth`]).
    Truth,
    /// A message on a task key.
    Task(swarm_protocols::SwarmMessage),
}

impl<S: swarm_protocols::Subscriber> Watch<S> {
    /// Subscribes `bus` to swarm `name`'s true poses and task keys.
    pub async fn open<B: swarm_protocols::Bus<Subscriber = S>>(bus: &B, name: &str) -> Result<Self, String> {
        use swarm_protocols::{Pattern, Topic};
        let swarm = swarm_protocols::SwarmName::new(name).map_err(|e| e.to_string())?;
        let truth = bus.subscribe(&Topic::SimTruth.key(&swarm)).await.map_err(|e| e.to_string())?;
        let tasks = bus.subscribe(&Pattern::AllTasks.key_expr(&swarm)).await.map_err(|e| e.to_string())?;
        Ok(Watch { swarm, truth, tasks, sim_s: 0.0, last_truth: None })
    }

    /// The next true poses or task message, within `timeout` of wall time.
    pub async fn next(&mut self, timeout: Duration) -> Result<Seen, String> {
        use swarm_protocols::{decode_on_key, Received, SimMessage};
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let sample = tokio::select! {
                s = self.truth.recv() => s,
                s = self.tasks.recv() => s,
                _ = tokio::time::sleep_until(deadline) => return Err(format!("nothing within {timeout:?}")),
            };
            let sample = sample.ok_or("the session closed")?;
            match decode_on_key(&self.swarm, &sample.key, &sample.payload) {
                Ok((_, Received::Sim(SimMessage::TruePoses(t)))) => {
                    self.sim_s = t.stamp.as_secs_f64();
                    self.last_truth = Some(t);
                    return Ok(Seen::Truth);
                }
                Ok((_, Received::Swarm(message))) => return Ok(Seen::Task(message)),
                _ => continue,
            }
        }
    }

    /// Waits (at most `wall_timeout`) for the first `task_done`; returns its sender and term.
    pub async fn until_done(&mut self, wall_timeout: Duration) -> Result<(u32, u64), String> {
        let deadline = tokio::time::Instant::now() + wall_timeout;
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            if let Seen::Task(swarm_protocols::SwarmMessage::TaskDone(m)) =
                self.next(left).await.map_err(|e| format!("no task_done: {e}"))?
            {
                return Ok((m.robot_id.0, m.term));
            }
        }
    }

    /// Lets `seconds` of sim time pass; returns the true poses then.
    pub async fn settle(&mut self, seconds: f64) -> Result<swarm_protocols::TruePoses, String> {
        let until = self.sim_s + seconds;
        while self.sim_s < until || self.last_truth.is_none() {
            self.next(Duration::from_secs(10)).await?;
        }
        self.last_truth.clone().ok_or_else(|| "no true poses".to_owned())
    }
}

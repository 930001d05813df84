//! What the eval tests share: a recorded run, on `datasheet` unless a test says otherwise.
// Each test binary uses a part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use swarm_protocols::SwarmName;
use swarm_sim::profile::Profile;
use swarm_sim::record::{record, Format, RecordOptions};
use swarm_sim::script::{ScriptConfig, Trajectory};
use swarm_sim::world::World;

/// Records `seconds` of `trajectory` in the lab world on `datasheet` with `seed`, at up to
/// 0.3 m/s, into the test's temporary directory under `name` (emptied first).
pub fn record_lab(name: &str, seconds: f64, trajectory: Trajectory, seed: u64) -> PathBuf {
    let world_path = Path::new("../sim/worlds/lab.toml");
    let world = World::load(world_path).expect("the lab world loads");
    record_in(name, world, &world_path.display().to_string(), seconds, trajectory, seed)
}

/// Records `seconds` of `trajectory` in `world` (loaded from `source`) on `datasheet` with
/// `seed`, at up to 0.3 m/s, into the test's temporary directory under `name` (emptied first).
pub fn record_in(name: &str, world: World, source: &str, seconds: f64, trajectory: Trajectory, seed: u64) -> PathBuf {
    record_on("datasheet", name, world, source, seconds, trajectory, seed)
}

/// [`record_in`] on the sensor profile `profile`.
pub fn record_on(
    profile: &str,
    name: &str,
    world: World,
    source: &str,
    seconds: f64,
    trajectory: Trajectory,
    seed: u64,
) -> PathBuf {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&out);
    let options = RecordOptions {
        world,
        world_source: source.to_owned(),
        seconds,
        trajectory,
        out: out.clone(),
        sim: Profile::load(profile).expect("built in").sim_config(seed),
        robot: None,
        relation_gap_s: 10.0,
        script: ScriptConfig { max_speed_m_s: 0.3, ..ScriptConfig::default() },
        format: Format::Mcap,
        swarm: SwarmName::new("swarm").expect("valid"),
    };
    record(&options).expect("recording works");
    out
}

//! The scripted drives on the default arena and the cluttered world: the robots follow their
//! trajectories through the wheel speed loop without touching anything, and stand still when
//! told to.

use std::path::Path;

use swarm_protocols::{Pose2, Stamp};
use swarm_sim::engine::{Output, Sim, SimConfig};
use swarm_sim::script::{ScriptConfig, ScriptedDriver, Trajectory};
use swarm_sim::world::World;

struct Run {
    /// Per robot: its path length and its largest step from the start, metres.
    travelled: Vec<(f64, f64)>,
    contacts: u64,
    final_poses: Vec<Pose2>,
}

fn drive(world: World, trajectory: Trajectory, seconds: f64, seed: u64) -> Run {
    let config = SimConfig { seed, ..SimConfig::default() };
    let mut driver = ScriptedDriver::new(&world, trajectory, ScriptConfig::default(), &config).expect("valid world");
    let starts: Vec<Pose2> = world.robots.iter().map(|r| r.start).collect();
    let mut sim = Sim::new(world, config).expect("valid config");
    let mut out = Vec::new();
    driver.run(&mut sim, Stamp((seconds * 1e9) as u64), &mut out).expect("commands apply");
    let mut travelled = vec![(0.0, 0.0); starts.len()];
    let mut previous = starts.clone();
    for output in &out {
        if let Output::Truth(truth) = output {
            for (i, robot) in truth.robots.iter().enumerate() {
                let p = robot.pose;
                travelled[i].0 += (p.x - previous[i].x).hypot(p.y - previous[i].y);
                travelled[i].1 = f64::max(travelled[i].1, (p.x - starts[i].x).hypot(p.y - starts[i].y));
                previous[i] = p;
            }
        }
    }
    Run { travelled, contacts: sim.robots().map(|r| r.contacts()).sum(), final_poses: previous }
}

#[test]
fn figure_eights_move_every_robot_of_the_default_arena_without_contact() {
    let run = drive(World::default_arena().expect("valid"), Trajectory::FigureEight, 20.0, 3);
    assert_eq!(run.contacts, 0);
    for (i, &(length, excursion)) in run.travelled.iter().enumerate() {
        assert!(length > 1.0, "robot {i} drove only {length:.2} m");
        assert!(excursion > 0.05 && excursion < 0.6, "robot {i} went {excursion:.2} m from its start");
    }
}

#[test]
fn random_walks_in_the_cluttered_world_keep_clear() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/cluttered.toml");
    let run = drive(World::load(&path).expect("valid"), Trajectory::RandomWalk, 20.0, 5);
    assert_eq!(run.contacts, 0);
    assert!(run.travelled.iter().all(|&(length, _)| length > 0.5), "{:?}", run.travelled);
}

#[test]
fn stationary_robots_do_not_move_at_all() {
    let world = World::default_arena().expect("valid");
    let starts: Vec<Pose2> = world.robots.iter().map(|r| r.start).collect();
    let run = drive(world, Trajectory::Stationary, 5.0, 9);
    assert_eq!(run.final_poses, starts);
}

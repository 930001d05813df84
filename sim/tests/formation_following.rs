//! Path following in the simulator: the three robots of the default arena, planned into
//! formation around the target cylinder (swarm-consensus), each driven by its path follower
//! through the agent's wheel loop (inverse kinematics, AX-12W speed loops, motors with lag and
//! slip), end within 2 cm and 2° of their slots without touching anything.
//!
//! The followers steer on the simulator's true pose here: the controller and the drive are
//! under test, not the localizer (the agent's own estimate is within a centimetre, see
//! docs/ACCURACY.md).

use swarm_consensus::follow::{FollowStatus, FollowerConfig, PathFollower};
use swarm_consensus::formation::{plan, FormationConfig};
use swarm_consensus::paths::{ArenaMap, PlannerConfig};
use swarm_protocols::Stamp;
use swarm_robot::control::{TwistDrive, WheelSpeedConfig};
use swarm_robot::kinematics::BodyTwist;
use swarm_sim::engine::{Output, Sim, SimConfig};
use swarm_sim::world::World;

#[test]
fn every_robot_reaches_its_slot_within_2_cm_and_2_degrees() {
    let world = World::default_arena().expect("valid");
    let target = world.cylinders.iter().find(|c| c.target).expect("a target").circle;
    let half = (world.width_m / 2.0, world.height_m / 2.0);
    let map = ArenaMap { bounds: [-half.0, -half.1, half.0, half.1], obstacles: vec![] };
    let starts: Vec<[f64; 2]> = world.robots.iter().map(|r| [r.start.x, r.start.y]).collect();
    let formation = plan(
        &map,
        [target.center.x, target.center.y],
        target.radius_m,
        &starts,
        &FormationConfig::default(),
        &PlannerConfig::default(),
    )
    .expect("a formation");
    let config = SimConfig::default();
    let ids: Vec<_> = world.robots.iter().map(|r| r.id).collect();
    let mut drives: Vec<TwistDrive> = ids
        .iter()
        .map(|&id| {
            TwistDrive::new(id, config.robot.drive().expect("drive"), config.incarnation, &WheelSpeedConfig::default())
        })
        .collect();
    let mut followers: Vec<PathFollower> = formation
        .paths
        .iter()
        .zip(&formation.slot_of)
        .map(|(path, &slot)| {
            PathFollower::new(
                FollowerConfig::default(),
                path.waypoints.clone(),
                formation.slots[slot].theta,
                path.depart_s,
            )
        })
        .collect();
    let sure = [[1e-6, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1e-6]];
    let mut sim = Sim::new(world, config).expect("sim");
    let mut status = vec![FollowStatus::Waiting; ids.len()];
    let mut last_t = vec![0.0; ids.len()];
    let mut arrived_at = None;
    let mut out = Vec::new();
    let step_ns = sim.config().physics_step_ns;
    while sim.now().as_secs_f64() < 90.0 {
        out.clear();
        sim.advance(Stamp(sim.now().0 + step_ns), &mut out);
        for output in &out {
            let Output::Wheels(readings) = output else { continue };
            let i = ids.iter().position(|&id| id == readings.robot_id).expect("a robot");
            let pose = sim.robot(readings.robot_id).expect("robot").map_from_base();
            let t = readings.stamp.as_secs_f64();
            let (twist, s) = followers[i].step([pose.x, pose.y, pose.theta], &sure, t, t - last_t[i]);
            last_t[i] = t;
            status[i] = s;
            let body = BodyTwist { vx_m_s: twist.vx_m_s, vy_m_s: twist.vy_m_s, omega_rad_s: twist.omega_rad_s };
            let (command, _) = drives[i].command(readings, &body);
            sim.command(&command).expect("applies");
        }
        if arrived_at.is_none() && status.iter().all(|s| *s == FollowStatus::Arrived) {
            arrived_at = Some(sim.now().as_secs_f64());
        }
        // One more second after everyone arrived: they must stay put.
        if arrived_at.is_some_and(|t| sim.now().as_secs_f64() > t + 1.0) {
            break;
        }
    }
    let arrived_at = arrived_at.unwrap_or_else(|| panic!("not everyone arrived: {status:?}"));
    for (i, id) in ids.iter().enumerate() {
        let pose = sim.robot(*id).expect("robot").map_from_base();
        let slot = formation.slots[formation.slot_of[i]];
        let error = (pose.x - slot.x).hypot(pose.y - slot.y);
        let heading = swarm_protocols::wrap_angle(pose.theta - slot.theta);
        eprintln!(
            "robot {}: {:.1} mm, {:.2}° from its slot (all arrived at {arrived_at:.1} s)",
            id.0,
            error * 1e3,
            heading.to_degrees()
        );
        assert!(error <= 0.02, "robot {}: {error} m from its slot", id.0);
        assert!(heading.abs().to_degrees() <= 2.0, "robot {}: {}° off", id.0, heading.to_degrees());
    }
    let contacts: u64 = sim.robots().map(|r| r.contacts()).sum();
    assert_eq!(contacts, 0, "a robot touched something");
}

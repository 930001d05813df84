//! Formation for three robots in seed 003's default arena (2.1 × 1.4 m, the target cylinder
//! of 5.5 cm at (0.45, 0.2)): from the world's start poses and from 100 random ones, the slots
//! form an equilateral triangle around the target, the assignment is the brute-force optimum of
//! the same travel matrix, and every robot disc swept along its timed path touches neither a
//! wall, nor the target, nor another robot.

use swarm_consensus::formation::{assign_brute_force, plan, total_cost, FormationConfig};
use swarm_consensus::paths::{check_paths, ArenaMap, Obstacle, PlannerConfig};

const TARGET: [f64; 2] = [0.45, 0.2];
const TARGET_RADIUS_M: f64 = 0.055;
const ROBOT_RADIUS_M: f64 = 0.1;

fn arena() -> ArenaMap {
    ArenaMap { bounds: [-1.05, -0.7, 1.05, 0.7], obstacles: vec![] }
}

fn check(starts: &[[f64; 2]]) {
    let config = FormationConfig::default();
    let planner = PlannerConfig::default();
    let formation = plan(&arena(), TARGET, TARGET_RADIUS_M, starts, &config, &planner)
        .unwrap_or_else(|e| panic!("from {starts:?}: {e}"));
    // An equilateral triangle around the target.
    let s = &formation.slots;
    let side = |a: usize, b: usize| (s[a].x - s[b].x).hypot(s[a].y - s[b].y);
    let ring = TARGET_RADIUS_M + config.standoff_m + ROBOT_RADIUS_M;
    for (a, b) in [(0, 1), (1, 2), (2, 0)] {
        assert!((side(a, b) - ring * 3f64.sqrt()).abs() < 1e-9);
    }
    // Optimal against brute force on the same travel matrix.
    let best = assign_brute_force(&formation.travel_m);
    assert!(
        (total_cost(&formation.travel_m, &formation.slot_of) - total_cost(&formation.travel_m, &best)).abs() < 1e-9,
        "from {starts:?}: {:?} vs brute force {best:?}",
        formation.slot_of
    );
    // Swept discs: walls and target, and each other in time.
    let mut with_target = arena();
    with_target.obstacles.push(Obstacle::Circle { centre: TARGET, radius_m: TARGET_RADIUS_M });
    check_paths(&with_target, ROBOT_RADIUS_M, &formation.paths, 0.005)
        .unwrap_or_else(|c| panic!("from {starts:?}: {c:?}"));
    for (i, path) in formation.paths.iter().enumerate() {
        let end = path.waypoints.last().expect("a goal");
        let slot = s[formation.slot_of[i]];
        assert!((end[0] - slot.x).hypot(end[1] - slot.y) < 1e-9, "robot {i} ends at its slot");
        assert_eq!(path.waypoints[0], starts[i]);
    }
}

#[test]
fn from_the_worlds_start_poses() {
    check(&[[-0.75, -0.45], [-0.75, 0.45], [0.1, -0.5]]);
}

#[test]
fn from_random_start_poses() {
    let mut state = 99u64;
    let mut uniform = |lo: f64, hi: f64| {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
    };
    let mut planned = 0;
    while planned < 100 {
        let mut starts: Vec<[f64; 2]> = Vec::new();
        while starts.len() < 3 {
            let p = [uniform(-0.93, 0.93), uniform(-0.58, 0.58)];
            let clear_of_target = (p[0] - TARGET[0]).hypot(p[1] - TARGET[1]) > TARGET_RADIUS_M + ROBOT_RADIUS_M + 0.05;
            let clear_of_robots = starts.iter().all(|q| (p[0] - q[0]).hypot(p[1] - q[1]) > 2.0 * ROBOT_RADIUS_M + 0.05);
            if clear_of_target && clear_of_robots {
                starts.push(p);
            }
        }
        check(&starts);
        planned += 1;
    }
}

use super::*;

#[test]
fn without_faults_the_first_election_takes_three_rounds_and_the_task_completes() {
    for robots in 3..=9 {
        let report = run(&RunConfig::new(robots, 0.0, Faults::none(), robots as u64), &TaskConfig::default());
        assert!(report.violations.is_empty(), "{:?}", report.violations);
        assert!(report.completed, "{robots} robots: {report:?}");
        assert_eq!(report.election_rounds, Some(3), "{robots} robots: {report:?}");
        assert_eq!(report.term, 1);
    }
}

#[test]
fn when_the_master_dies_for_good_the_others_elect_another_and_complete_without_it() {
    for seed in 0..300 {
        let robots = 3 + (seed % 7) as usize;
        let (loss, faults) = if seed % 2 == 0 { (0.0, Faults::none()) } else { (0.3, Faults::all()) };
        let mut config = RunConfig::new(robots, loss, faults, seed);
        // Mid-task: the robots still driving (travel takes 2 s).
        config.kill_master_after_command_ms = Some(500 + seed % 1_000);
        let report = run(&config, &TaskConfig::default());
        assert!(report.violations.is_empty(), "seed {seed}: {:?}", report.violations);
        let killed = report.killed.expect("a master to kill");
        assert!(report.completed, "seed {seed}, {robots} robots, master {killed} killed: {report:?}");
        assert_ne!(report.master, Some(killed), "seed {seed}");
        assert!(report.term >= 2, "seed {seed}: a new term");
    }
}

/// After the last fault, every run completes within this (the worst of 10,000 seeds with every
/// fault on was 15.1 s), milliseconds.
const CONVERGENCE_BOUND_MS: u64 = 20_000;

#[test]
fn with_loss_and_every_fault_every_run_ends_safely_and_complete() {
    let (mut late, mut stalls, mut amnesia) = (0, 0, 0);
    for seed in 0..300 {
        let robots = 3 + (seed % 7) as usize;
        let report = run(&RunConfig::new(robots, 0.3, Faults::all(), seed), &TaskConfig::default());
        assert!(report.violations.is_empty(), "seed {seed}: {:?}", report.violations);
        assert!(report.completed, "seed {seed}, {robots} robots: {report:?}");
        assert!(report.convergence_ms.is_some_and(|c| c <= CONVERGENCE_BOUND_MS), "seed {seed}: {report:?}");
        late += report.late_deliveries;
        stalls += report.stalls;
        amnesia += report.restarts.1;
    }
    // The faults happened: messages held at cut links and delivered late, stalls, lost disks.
    // Measured: 33,035 late deliveries, 412 stalls, 112 restarts without the file.
    assert!(late > 15_000 && stalls > 200 && amnesia > 50, "late {late}, stalls {stalls}, amnesia {amnesia}");
}

#[test]
fn clocks_two_percent_apart_and_three_second_stalls_stay_safe() {
    let faults = Faults { skew_ppm: 20_000.0, stall_max_ms: 3_000, ..Faults::all() };
    for seed in 0..300 {
        let report = run(&RunConfig::new(3 + (seed % 7) as usize, 0.3, faults, seed), &TaskConfig::default());
        assert!(report.violations.is_empty(), "seed {seed}: {:?}", report.violations);
        assert!(report.completed, "seed {seed}: {report:?}");
        assert!(report.convergence_ms.is_some_and(|c| c <= CONVERGENCE_BOUND_MS), "seed {seed}: {report:?}");
    }
}

/// Runs seeds from 0 with `mutation` until the observer reports a violation; returns the seed
/// and the report, or `None` after `limit` seeds. Each mutant's limit is about three times the
/// seeds it took when measured (docs/ACCURACY.md), and at least 300.
fn first_caught(mutation: Mutation, faults: Faults, limit: u64) -> Option<(u64, RunReport)> {
    (0..limit).find_map(|seed| {
        let mut config = RunConfig::new(3 + (seed % 7) as usize, 0.3, faults, seed);
        config.mutation = mutation;
        config.trace = true;
        let report = run(&config, &TaskConfig::default());
        (report.violation_total() > 0).then_some((seed, report))
    })
}

fn assert_caught(mutation: Mutation, limit: u64) {
    let Some((seed, report)) = first_caught(mutation, Faults::all(), limit) else {
        panic!("mutant {} survived {limit} seeds: the checker has gone blind to it", mutation.name());
    };
    println!("mutant {} caught at seed {seed} ({} seeds run): {}", mutation.name(), seed + 1, report.violations[0]);
    println!("the steps before it:");
    for line in &report.trace {
        println!("  {line}");
    }
}

#[test]
fn the_checker_catches_no_persistence() {
    assert_caught(Mutation::NoPersistence, 4_400);
}

#[test]
fn the_checker_catches_no_amnesia_wait() {
    assert_caught(Mutation::NoAmnesiaWait, 4_600);
}

#[test]
fn the_checker_catches_no_takeover_wait() {
    assert_caught(Mutation::NoTakeoverWait, 300);
}

#[test]
fn the_checker_catches_no_lease_check() {
    assert_caught(Mutation::NoLeaseCheck, 300);
}

#[test]
fn the_checker_catches_vote_twice() {
    assert_caught(Mutation::VoteTwice, 1_600);
}

#[test]
fn the_checker_catches_local_clock_leases() {
    assert_caught(Mutation::LocalClockLease, 300);
}

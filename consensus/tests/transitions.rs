//! Walks the transition table of consensus/README.md: over seeded runs of the protocol, with and
//! without faults, the robots take every transition of the table and none outside it.

use std::collections::BTreeSet;

use swarm_consensus::netsim::{run, Faults, RunConfig};
use swarm_consensus::task::{State, TaskConfig};

fn state(name: &str) -> State {
    match name {
        "idle" => State::Idle,
        "consensus" => State::Consensus,
        "path_finding" => State::PathFinding,
        "path_following" => State::PathFollowing,
        "task" => State::Task,
        "reassign" => State::Reassign,
        other => panic!("unknown state {other:?} in the README's table"),
    }
}

fn table() -> BTreeSet<(State, State)> {
    let readme = include_str!("../README.md");
    let start = readme.find("<!-- transitions -->").expect("the table's start marker");
    let end = readme.find("<!-- /transitions -->").expect("the table's end marker");
    readme[start..end]
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| from") && !l.starts_with("|---"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (state(cells[1]), state(cells[2]))
        })
        .collect()
}

#[test]
fn every_transition_of_the_table_is_taken_and_no_other() {
    let table = table();
    assert_eq!(table.len(), 15, "the table has 15 rows");
    let mut seen = BTreeSet::new();
    for seed in 0..2500 {
        for (faults, loss) in [(Faults::none(), 0.0), (Faults::all(), 0.3)] {
            let report = run(&RunConfig::new(3 + (seed % 7) as usize, loss, faults, seed), &TaskConfig::default());
            assert!(report.violations.is_empty(), "seed {seed}: {:?}", report.violations);
            for t in &report.transitions {
                assert!(table.contains(t), "seed {seed}: {t:?} is not in the README's table");
            }
            seen.extend(report.transitions);
        }
    }
    let missing: Vec<_> = table.difference(&seen).collect();
    assert!(missing.is_empty(), "never taken: {missing:?}");
}

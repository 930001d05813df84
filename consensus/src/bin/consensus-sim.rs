//! `consensus-sim`: the swarm's task protocol over a seeded faulty network, for many seeds.
//! Prints one JSON line: seeds, the fault model, safety violations by kind, completed runs,
//! convergence and election latencies.

use std::collections::BTreeMap;

use anyhow::{bail, Result};
use clap::Parser;
use swarm_consensus::netsim::{run, Faults, Mutation, RunConfig};
use swarm_consensus::task::TaskConfig;

/// Options.
#[derive(Debug, Parser)]
#[command(
    name = "consensus-sim",
    version,
    about = "The swarm's election and task protocol over a seeded faulty network",
    after_help = "Faults (--faults): all, none, or a comma-separated list of: duplicates, jitter, heavy-tail, \
                  skew, stalls, partitions, asymmetric, late-delivery, crashes, crash-after-vote, amnesia."
)]
struct Args {
    /// Runs: this many seeds.
    #[arg(long, default_value_t = 1000)]
    seeds: u64,
    /// The first seed (to replay one: `--first-seed S --seeds 1 --robots N-N --trace`).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Swarm sizes, A-B (each seed draws one).
    #[arg(long, default_value = "3-9", value_parser = parse_range)]
    robots: (usize, usize),
    /// Probability that a delivery is lost.
    #[arg(long, default_value_t = 0.3)]
    loss: f64,
    /// The faults on (see below).
    #[arg(long, default_value = "all")]
    faults: Faults,
    /// No faults at all (loss still applies); the same as --faults none.
    #[arg(long, conflicts_with = "faults")]
    no_faults: bool,
    /// Largest clock rate error with the skew fault, parts per million.
    #[arg(long, default_value_t = 200.0)]
    skew_ppm: f64,
    /// Longest process stall with the stalls fault, milliseconds.
    #[arg(long, default_value_t = 3_000)]
    stall_max_ms: u64,
    /// Break the protocol on purpose (no-persistence, no-amnesia-wait, no-takeover-wait,
    /// no-lease-check, vote-twice, local-clock-lease) to see the checker catch it.
    #[arg(long, value_parser = parse_mutation)]
    mutant: Option<Mutation>,
    /// Print the steps before the first violation (to stderr).
    #[arg(long)]
    trace: bool,
    /// Print the JSON line only.
    #[arg(long)]
    json: bool,
}

fn parse_range(text: &str) -> Result<(usize, usize), String> {
    let (a, b) = text.split_once('-').ok_or_else(|| format!("{text}: expected A-B"))?;
    let (a, b): (usize, usize) =
        (a.trim().parse().map_err(|e| format!("{a}: {e}"))?, b.trim().parse().map_err(|e| format!("{b}: {e}"))?);
    if a == 0 || a > b || b > 64 {
        return Err(format!("{text}: need 1 ≤ A ≤ B ≤ 64"));
    }
    Ok((a, b))
}

fn parse_mutation(text: &str) -> Result<Mutation, String> {
    Mutation::ALL.into_iter().find(|m| m.name() == text).ok_or_else(|| {
        let names: Vec<&str> = Mutation::ALL.iter().map(|m| m.name()).collect();
        format!("unknown mutant {text:?}: expected one of {}", names.join(", "))
    })
}

fn percentile(sorted: &[u64], q: f64) -> Option<u64> {
    (!sorted.is_empty()).then(|| sorted[((q * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)])
}

fn main() -> Result<()> {
    let args = Args::parse();
    if !(0.0..1.0).contains(&args.loss) {
        bail!("--loss must be in [0, 1), got {}", args.loss);
    }
    if !(0.0..100_000.0).contains(&args.skew_ppm) {
        bail!("--skew-ppm must be in [0, 100000), got {}", args.skew_ppm);
    }
    if args.stall_max_ms < 200 {
        bail!("--stall-max-ms must be at least 200 (stalls last 200 ms or more), got {}", args.stall_max_ms);
    }
    let base = if args.no_faults { Faults::none() } else { args.faults };
    let faults = Faults { skew_ppm: args.skew_ppm, stall_max_ms: args.stall_max_ms, ..base };
    let task = TaskConfig::default();
    let (mut violations, mut completed, mut unsafe_runs) = (0u64, 0u64, 0u64);
    let mut by_kind: BTreeMap<&str, u64> = BTreeMap::new();
    let mut first_unsafe_seed = None;
    let (mut convergence, mut election) = (Vec::new(), Vec::new());
    let mut max_rounds = 0u32;
    let (mut messages, mut late, mut stalls, mut restarts, mut amnesia) = (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut after_vote = 0u64;
    let mut examples = Vec::new();
    let span = (args.robots.1 - args.robots.0 + 1) as u64;
    for seed in args.first_seed..args.first_seed.saturating_add(args.seeds) {
        let robots = args.robots.0 + (seed.wrapping_mul(0x9E37_79B9) % span) as usize;
        let mut config = RunConfig::new(robots, args.loss, faults, seed);
        config.mutation = args.mutant.unwrap_or_default();
        config.trace = args.trace && first_unsafe_seed.is_none();
        let report = run(&config, &task);
        let total = report.violation_total();
        violations += total;
        for (kind, count) in &report.violation_counts {
            *by_kind.entry(kind.name()).or_default() += count;
        }
        if total > 0 {
            unsafe_runs += 1;
            if first_unsafe_seed.is_none() {
                first_unsafe_seed = Some(seed);
                if args.trace {
                    eprintln!("seed {seed} ({robots} robots): {}", report.violations[0]);
                    for line in &report.trace {
                        eprintln!("  {line}");
                    }
                }
            }
            if examples.len() < 5 {
                examples.push(format!("seed {seed}: {}", report.violations[0]));
            }
        }
        if report.completed {
            completed += 1;
        } else if examples.len() < 5 {
            examples.push(format!("seed {seed} ({robots} robots) did not complete"));
        }
        convergence.extend(report.convergence_ms);
        election.extend(report.election_ms);
        max_rounds = max_rounds.max(report.election_rounds.unwrap_or(0));
        messages += report.messages;
        late += report.late_deliveries;
        stalls += u64::from(report.stalls);
        after_vote += u64::from(report.crashes_after_vote);
        restarts += u64::from(report.restarts.0);
        amnesia += u64::from(report.restarts.1);
    }
    convergence.sort_unstable();
    election.sort_unstable();
    let line = serde_json::json!({
        "seeds": args.seeds,
        "robots": format!("{}-{}", args.robots.0, args.robots.1),
        "loss": args.loss,
        "faults": faults.to_string(),
        "skew_ppm": faults.skew.then_some(faults.skew_ppm),
        "stall_max_ms": faults.stalls.then_some(faults.stall_max_ms),
        "mutant": args.mutant.map(Mutation::name),
        "safety_violations": violations,
        "unsafe_runs": unsafe_runs,
        "violations_by_kind": by_kind,
        "first_unsafe_seed": first_unsafe_seed,
        "completed": completed,
        "p50_convergence_ms": percentile(&convergence, 0.5),
        "p99_convergence_ms": percentile(&convergence, 0.99),
        "max_convergence_ms": convergence.last(),
        "p50_election_ms": percentile(&election, 0.5),
        "p99_election_ms": percentile(&election, 0.99),
        "max_election_rounds": max_rounds,
        "messages_per_run": messages as f64 / args.seeds.max(1) as f64,
        "late_deliveries": late,
        "stalls": stalls,
        "restarts": restarts,
        "restarts_without_state": amnesia,
        "crashes_after_vote": after_vote,
        "examples": examples,
    });
    if !args.json {
        eprintln!(
            "{} seeds, faults {}: {violations} safety violations in {unsafe_runs} runs, {completed} completed; \
             convergence p50 {:?} ms, p99 {:?} ms, max {:?} ms",
            args.seeds,
            faults,
            percentile(&convergence, 0.5),
            percentile(&convergence, 0.99),
            convergence.last()
        );
    }
    println!("{line}");
    Ok(())
}

//! `consensus-sim`: the swarm's task protocol over a seeded faulty network, for many seeds.
//! Prints one JSON line: seeds, safety violations, completed runs, convergence and election
//! latencies.

use anyhow::{bail, Result};
use clap::Parser;
use swarm_consensus::netsim::{run, RunConfig};
use swarm_consensus::task::TaskConfig;

/// Options.
#[derive(Debug, Parser)]
#[command(
    name = "consensus-sim",
    version,
    about = "The swarm's election and task protocol over a seeded faulty network"
)]
struct Args {
    /// Runs, seeds 0..N.
    #[arg(long, default_value_t = 1000)]
    seeds: u64,
    /// Swarm sizes, A-B (each seed draws one).
    #[arg(long, default_value = "3-9", value_parser = parse_range)]
    robots: (usize, usize),
    /// Probability that a delivery is lost.
    #[arg(long, default_value_t = 0.3)]
    loss: f64,
    /// No duplicates, delays, reordering, partitions or crashes (loss still applies).
    #[arg(long)]
    no_faults: bool,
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

fn percentile(sorted: &[u64], q: f64) -> Option<u64> {
    (!sorted.is_empty()).then(|| sorted[((q * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)])
}

fn main() -> Result<()> {
    let args = Args::parse();
    if !(0.0..1.0).contains(&args.loss) {
        bail!("--loss must be in [0, 1), got {}", args.loss);
    }
    let task = TaskConfig::default();
    let (mut violations, mut completed) = (0u64, 0u64);
    let (mut convergence, mut election) = (Vec::new(), Vec::new());
    let mut max_rounds = 0u32;
    let mut messages = 0u64;
    let mut examples = Vec::new();
    let span = (args.robots.1 - args.robots.0 + 1) as u64;
    for seed in 0..args.seeds {
        let robots = args.robots.0 + (seed.wrapping_mul(0x9E37_79B9) % span) as usize;
        let report = run(&RunConfig::new(robots, args.loss, !args.no_faults, seed), &task);
        violations += report.violations.len() as u64;
        if !report.violations.is_empty() && examples.len() < 5 {
            examples.push(format!("seed {seed}: {}", report.violations[0]));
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
    }
    convergence.sort_unstable();
    election.sort_unstable();
    let line = serde_json::json!({
        "seeds": args.seeds,
        "robots": format!("{}-{}", args.robots.0, args.robots.1),
        "loss": args.loss,
        "faults": !args.no_faults,
        "safety_violations": violations,
        "completed": completed,
        "p50_convergence_ms": percentile(&convergence, 0.5),
        "max_convergence_ms": convergence.last(),
        "p50_election_ms": percentile(&election, 0.5),
        "p99_election_ms": percentile(&election, 0.99),
        "max_election_rounds": max_rounds,
        "messages_per_run": messages as f64 / args.seeds.max(1) as f64,
        "examples": examples,
    });
    if !args.json {
        eprintln!(
            "{} seeds: {violations} safety violations, {completed} completed; convergence p50 {:?} ms, max {:?} ms",
            args.seeds,
            percentile(&convergence, 0.5),
            convergence.last()
        );
    }
    println!("{line}");
    Ok(())
}

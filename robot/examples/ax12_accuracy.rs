//! Accuracy of the AX-12W unwrapper on synthetic reading streams, over many seeds: per sample
//! rate and wheel speed, the worst accumulated error per revolution, the worst error at a
//! reading taken and the worst error while bridging the blind zone. Prints a Markdown table.
//!
//! `cargo run --release -p swarm-robot --example ax12_accuracy -- [--seeds N] [--revolutions R]`

// (Its blind-zone bound constant is for the tests.)
#[allow(dead_code)]
#[path = "../tests/support/ax12_stream.rs"]
mod ax12_stream;

use ax12_stream::run;

fn arg(name: &str, default: f64) -> Result<f64, String> {
    let args: Vec<String> = std::env::args().collect();
    match args.iter().position(|a| a == name) {
        None => Ok(default),
        Some(i) => {
            let value = args.get(i + 1).ok_or_else(|| format!("{name} needs a value"))?;
            value.parse().map_err(|_| format!("{name}: not a number: {value:?}"))
        }
    }
}

fn main() -> Result<(), String> {
    let seeds = arg("--seeds", 20.0)? as u64;
    let revolutions = arg("--revolutions", 20.0)?;
    println!("{seeds} streams per case, at least {revolutions} revolutions or 10 s each\n");
    println!("| rate | speed | worst °/rev | worst error at readings taken | worst while bridging |");
    println!("|---|---|---|---|---|");
    let mut overall_50 = (0.0f64, 0.0f64);
    for rate_hz in [20.0, 50.0, 100.0, 200.0] {
        for rev_s in [0.1, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, -0.5, -2.0, -3.0] {
            let (mut per_rev, mut taken, mut bridged) = (0.0f64, 0.0f64, 0.0f64);
            for seed in 0..seeds {
                // Seeds apart from the tests' own.
                let r = run(rev_s, rate_hz, revolutions, 0x5eed_0000 + seed * 7919 + (rate_hz as u64) * 31);
                per_rev = per_rev.max(r.final_error_deg / r.revolutions.max(1.0));
                taken = taken.max(r.max_error_deg);
                bridged = bridged.max(r.max_bridged_error_deg);
            }
            if rate_hz == 50.0 && rev_s.abs() <= 2.0 {
                overall_50 = (overall_50.0.max(per_rev), overall_50.1.max(taken));
            }
            println!("| {rate_hz} Hz | {rev_s} rev/s | {per_rev:.3}° | {taken:.2}° | {bridged:.1}° |");
        }
    }
    println!(
        "\nAt 50 Hz and ≤ 2 rev/s: worst {:.3}° per revolution, worst {:.2}° at a reading taken",
        overall_50.0, overall_50.1
    );
    Ok(())
}

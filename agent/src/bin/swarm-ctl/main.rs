//! `swarm-ctl`: the operator's tool for a swarm's keys. `keys init` makes a swarm's CA,
//! `keys issue` a certificate and the Zenoh configuration of one robot, camera, operator or
//! the simulator, `keys revoke` takes one back, `keys list` shows the roster. Nothing secret is
//! printed: private keys stay in their 0600 files.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use serde_json::json;
use swarm_protocols::credentials::{Holder, KeyStore};
use swarm_protocols::SwarmName;

/// Options.
#[derive(Debug, Parser)]
#[command(name = "swarm-ctl", version, about = "Operate a swarm: its keys and certificates")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// A secure swarm's keys: a CA, one certificate per robot, camera, operator and simulator,
    /// and each one's Zenoh configuration (mutual TLS and the access-control policy).
    #[command(subcommand)]
    Keys(Keys),
}

#[derive(Debug, Subcommand)]
enum Keys {
    /// Make a new key store with a fresh CA for a swarm.
    Init {
        /// The key store's folder (made 0700; must not hold a store yet).
        #[arg(long)]
        dir: PathBuf,
        /// The swarm's name (the second segment of every key the policy names).
        #[arg(long)]
        swarm: String,
    },
    /// Issue a certificate for a holder: `robot ID`, `camera [ID]`, `operator NAME` or `sim`.
    /// Writes DIR/<holder>/{cert.pem,key.pem,zenoh.json5} and rewrites every holder's
    /// zenoh.json5 (its policy now admits the new certificate): copy each to its machine.
    Issue {
        /// The key store's folder.
        #[arg(long)]
        dir: PathBuf,
        /// robot, camera, operator or sim.
        kind: String,
        /// The robot's or camera's id, or the operator's name.
        name: Option<String>,
        /// Days the certificate is valid.
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
    /// Revoke a holder's certificates (or only the one with --serial) and rewrite every other
    /// holder's zenoh.json5 without them: once those reach their machines and the processes
    /// restart, every peer refuses the revoked certificate's messages.
    Revoke {
        /// The key store's folder.
        #[arg(long)]
        dir: PathBuf,
        /// robot, camera, operator or sim.
        kind: String,
        /// The robot's or camera's id, or the operator's name.
        name: Option<String>,
        /// Only this certificate (a rotation's old one).
        #[arg(long)]
        serial: Option<u64>,
    },
    /// Print the roster: every certificate, its holder, serial, end date and state.
    List {
        /// The key store's folder.
        #[arg(long)]
        dir: PathBuf,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let Command::Keys(keys) = cli.command;
    match keys {
        Keys::Init { dir, swarm } => {
            let swarm = SwarmName::new(&swarm).context("--swarm")?;
            let store = KeyStore::init(&dir, swarm.clone())?;
            println!("{}", json!({"event": "initialised", "swarm": swarm.as_str(), "ca": store.ca_path()}));
        }
        Keys::Issue { dir, kind, name, days } => {
            let holder = Holder::from_words(&kind, name.as_deref())?;
            let mut store = KeyStore::open(&dir)?;
            let issued = store.issue(holder.clone(), days)?;
            let rewritten = store.configs();
            println!(
                "{}",
                json!({"event": "issued", "holder": holder.label(), "common_name": issued.common_name(),
                       "serial": issued.serial, "not_after": issued.not_after,
                       "zenoh_config": store.holder_dir(&holder).join("zenoh.json5"), "rewritten": rewritten})
            );
        }
        Keys::Revoke { dir, kind, name, serial } => {
            let holder = Holder::from_words(&kind, name.as_deref())?;
            let mut store = KeyStore::open(&dir)?;
            let revoked = store.revoke(&holder, serial)?;
            let rewritten = store.configs();
            let names: Vec<String> = revoked.iter().map(|i| i.common_name()).collect();
            println!(
                "{}",
                json!({"event": "revoked", "holder": holder.label(), "common_names": names, "rewritten": rewritten})
            );
            eprintln!(
                "{} revoked. Install each rewritten zenoh.json5 on its machine and restart its process: a peer refuses the revoked certificate once it runs the new policy.",
                names.join(", ")
            );
        }
        Keys::List { dir } => {
            let store = KeyStore::open(&dir)?;
            println!("{}", serde_json::to_string_pretty(&store.roster().to_json())?);
        }
    }
    Ok(())
}

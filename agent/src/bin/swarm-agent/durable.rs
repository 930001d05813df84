//! The agent's side of the task's state file: restored at start (with the amnesia wait logged
//! when there is none), written before any task message that depends on it is published.

use std::path::PathBuf;

use anyhow::{Context, Result};
use swarm_agent::state_file::StateFile;
use swarm_consensus::task::Persistent;
use swarm_protocols::{RobotId, SwarmName};

/// The task's state file and what was last written to it.
pub struct Durable {
    file: StateFile,
    stored: Option<Persistent>,
    /// Abort right after a write that records a new vote (`--abort-after-vote-write`).
    abort_after_vote: bool,
}

impl Durable {
    /// Opens the state file and reads what it holds; a file that cannot be read or is not this
    /// robot's is an error (the task does not start on a guess).
    pub fn open(
        dir: PathBuf,
        id: RobotId,
        swarm: &SwarmName,
        wait_ms: u64,
        abort_after_vote: bool,
    ) -> Result<(Self, Option<Persistent>)> {
        let file = StateFile::new(dir, id.0, swarm.as_str());
        let loaded = file.load()?;
        match &loaded {
            Some(state) => tracing::info!(
                path = %file.path().display(),
                term = state.term,
                voted_for = ?state.voted_for,
                object = ?state.object,
                "task state restored"
            ),
            None => tracing::warn!(
                path = %file.path().display(),
                wait_ms,
                "no task state file: a first start and a lost disk look alike, so this robot neither votes, nor \
                 answers a master, nor stands until an election timeout and the longest lease have passed \
                 (it may have voted before it lost its state)"
            ),
        }
        Ok((Durable { file, stored: loaded.clone(), abort_after_vote }, loaded))
    }

    /// The state file's path.
    pub fn path(&self) -> std::path::PathBuf {
        self.file.path()
    }

    /// Writes the node's state if it changed. `false`: it could not be written, and nothing that
    /// depends on it may be sent.
    pub fn sync(&mut self, current: &Persistent) -> bool {
        if self.stored.as_ref() == Some(current) {
            return true;
        }
        if let Err(e) = self.file.store(current) {
            tracing::error!("{e}: this step's task messages are held back until the state is on disk");
            return false;
        }
        let new_vote = current.voted_for.is_some()
            && self.stored.as_ref().map(|s| (s.term, s.voted_for)) != Some((current.term, current.voted_for));
        self.stored = Some(current.clone());
        if new_vote && self.abort_after_vote {
            println!(
                "{}",
                serde_json::json!({"event": "aborting_after_vote_write", "term": current.term, "voted_for": current.voted_for})
            );
            std::process::abort();
        }
        true
    }
}

/// `swarm-agent init-state`.
#[derive(Debug, clap::Args)]
pub struct InitStateArgs {
    /// The robot's state directory (systemd's StateDirectory, /var/lib/swarm, on a robot).
    #[arg(long, value_name = "DIR")]
    pub state_dir: PathBuf,
    /// This robot's id.
    #[arg(long)]
    pub id: u32,
    /// Swarm name used in every key.
    #[arg(long, default_value = "swarm")]
    pub swarm: String,
}

/// Writes the initial state file; prints where.
pub fn init_state(args: &InitStateArgs) -> Result<()> {
    let swarm = SwarmName::new(&args.swarm).context("--swarm")?;
    let file = StateFile::new(&args.state_dir, args.id, swarm.as_str());
    file.provision()?;
    println!(
        "{}",
        serde_json::json!({"event": "provisioned", "path": file.path(), "robot": args.id, "swarm": swarm.as_str()})
    );
    Ok(())
}

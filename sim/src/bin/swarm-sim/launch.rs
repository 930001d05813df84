//! Starting and stopping the processes of a multi-process run (the demo, the scale run): log
//! files, free loopback endpoints, the workspace's binaries, and a stop that always reaps.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

/// The processes a launcher started: stopped (SIGTERM, then SIGKILL) whatever happens.
#[derive(Default)]
pub struct Processes {
    children: Vec<(String, Child)>,
}

impl Processes {
    /// Starts `command` as `name`, its stdout and stderr to the file `log`.
    pub fn spawn(&mut self, name: &str, mut command: Command, log: &Path) -> Result<()> {
        let file = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let err = file.try_clone()?;
        command.stdout(Stdio::from(file)).stderr(Stdio::from(err)).stdin(Stdio::null());
        let child = command.spawn().with_context(|| format!("starting {name}"))?;
        self.children.push((name.to_owned(), child));
        Ok(())
    }

    /// The process id of `name`.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.children.iter().find(|(n, _)| n == name).map(|(_, c)| c.id())
    }

    /// The first process that has exited, with its status.
    pub fn exited(&mut self) -> Option<(String, std::process::ExitStatus)> {
        self.children.iter_mut().find_map(|(name, child)| child.try_wait().ok().flatten().map(|s| (name.clone(), s)))
    }

    /// SIGTERM to every process, SIGKILL to those still running 10 s later; all reaped.
    pub fn stop(&mut self) {
        for (_, child) in &self.children {
            // SAFETY: kill(2) with a pid we own and a signal number; no memory is touched.
            unsafe {
                libc::kill(child.id() as i32, libc::SIGTERM);
            }
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        for (name, child) in &mut self.children {
            loop {
                match child.try_wait() {
                    Ok(Some(_)) => break,
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(50)),
                    _ => {
                        tracing::warn!("{name} did not stop on SIGTERM: killing it");
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                }
            }
        }
        self.children.clear();
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        self.stop();
    }
}

/// A loopback endpoint on a port that was free a moment ago (below the ephemeral range, so no
/// outgoing connection takes it before the process it is for binds it).
pub fn free_endpoint() -> Result<String> {
    swarm_protocols::loopback::free_loopback_endpoint().context("finding a free loopback port")
}

/// A free loopback UDP port as a `quic/` endpoint: a secure swarm's links.
pub fn free_quic_endpoint() -> Result<String> {
    swarm_protocols::loopback::free_loopback_quic_endpoint().context("finding a free loopback port")
}

/// Makes a fresh key store for `swarm` in `dir` with `swarm-ctl keys` and issues a certificate
/// to each of `holders` (`robot 3`, `camera`, `sim`, `operator demo`). Returns `dir`.
pub fn make_keys(dir: &Path, swarm: &str, holders: &[Vec<String>]) -> Result<PathBuf> {
    match std::fs::remove_dir_all(dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(e).with_context(|| format!("cannot clear {}", dir.display()));
        }
        _ => {}
    }
    let ctl = sibling("swarm-ctl")?;
    let run = |args: Vec<String>| -> Result<()> {
        let output = Command::new(&ctl).args(&args).output().context("running swarm-ctl")?;
        if !output.status.success() {
            bail!("swarm-ctl {}: {}", args.join(" "), String::from_utf8_lossy(&output.stderr).trim());
        }
        Ok(())
    };
    let dir_text = dir.display().to_string();
    run(["keys", "init", "--dir", &dir_text, "--swarm", swarm].map(str::to_owned).to_vec())?;
    for holder in holders {
        let mut args: Vec<String> = ["keys", "issue", "--dir", &dir_text].map(str::to_owned).to_vec();
        args.extend(holder.iter().cloned());
        run(args)?;
    }
    Ok(dir.to_owned())
}

/// A binary of the workspace next to swarm-sim.
pub fn sibling(name: &str) -> Result<PathBuf> {
    let me = std::env::current_exe().context("locating swarm-sim")?;
    let path = me.with_file_name(name);
    if !path.exists() {
        bail!("{} is missing: build the workspace (cargo build --workspace)", path.display());
    }
    Ok(path)
}

/// A file of the repository, from the current folder or from the source tree.
pub fn repo_file(relative: &str) -> Result<PathBuf> {
    let candidates = [PathBuf::from(relative), PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(relative)];
    candidates
        .into_iter()
        .find(|p| p.exists())
        .with_context(|| format!("{relative} not found (run from the repository)"))
}

//! Child processes for multi-process tests: stdout read line by line with a timeout, and the
//! process killed and reaped when the handle drops, whatever happened in the test.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A running child whose stdout lines arrive on a channel.
pub struct TestChild {
    name: String,
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl TestChild {
    /// Starts `command` with stdout piped (stderr inherited, so its logs show in test output).
    pub fn spawn(name: &str, mut command: Command) -> std::io::Result<Self> {
        command.stdout(Stdio::piped()).stderr(Stdio::inherit()).stdin(Stdio::null());
        let mut child = command.spawn()?;
        let stdout =
            child.stdout.take().ok_or_else(|| std::io::Error::other(format!("{name}: stdout was not captured")))?;
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok(Self { name: name.to_owned(), child, lines })
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The next stdout line that satisfies `wanted`, skipping others, within `timeout`.
    pub fn wait_line(&self, timeout: Duration, wanted: impl Fn(&str) -> bool) -> Result<String, String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) if wanted(&line) => return Ok(line),
                Ok(_) => continue,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    return Err(format!("{}: no matching line within {timeout:?}", self.name))
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(format!("{}: stdout closed before a matching line", self.name))
                }
            }
        }
    }

    /// Forgets the lines printed so far (so that the next wait sees only what comes after);
    /// returns the last of them.
    pub fn drain_lines(&self) -> Option<String> {
        self.drain_last(|_| true)
    }

    /// Forgets the lines printed so far; returns the last of them that satisfies `wanted`.
    pub fn drain_last(&self, wanted: impl Fn(&str) -> bool) -> Option<String> {
        self.lines.try_iter().filter(|l| wanted(l)).last()
    }

    /// Waits for the process to exit within `timeout`; kills it if it does not.
    pub fn wait_exit(&mut self, timeout: Duration) -> Result<ExitStatus, String> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return Ok(status),
                Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
                Ok(None) => {
                    self.kill();
                    return Err(format!("{}: still running after {timeout:?}; killed", self.name));
                }
                Err(err) => return Err(format!("{}: wait failed: {err}", self.name)),
            }
        }
    }

    /// The exit status if the process has exited.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Sends `signal` (a libc signal number) to the process.
    pub fn signal(&self, signal: i32) -> Result<(), String> {
        let pid = i32::try_from(self.child.id()).map_err(|_| format!("{}: pid out of range", self.name))?;
        // SAFETY: kill(2) has no memory-safety preconditions; the pid is our own child's, which
        // stays reserved for us until we reap it.
        let rc = unsafe { libc::kill(pid, signal) };
        if rc == 0 {
            Ok(())
        } else {
            Err(format!("{}: kill({pid}, {signal}) failed: {}", self.name, std::io::Error::last_os_error()))
        }
    }

    /// Kills (SIGKILL works on a stopped process too) and reaps the process.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for TestChild {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.kill();
        }
    }
}

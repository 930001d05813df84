//! Waiting, with a deadline, for a liveliness token to appear or to vanish.

use std::time::Duration;

use swarm_protocols::{Liveliness, LivelinessWatcher};

/// Why the wait ended without the change.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// The watch closed first.
    #[error("liveliness watch closed while waiting for {key}")]
    Closed {
        /// The key waited on.
        key: String,
    },
    /// The deadline passed first.
    #[error("{key} not {state} within {timeout:?}")]
    Timeout {
        /// The key waited on.
        key: String,
        /// "alive" or "gone".
        state: &'static str,
        /// How long was waited.
        timeout: Duration,
    },
}

/// Waits until `key` is reported alive (`alive`) or gone (`!alive`) on `watch`.
pub async fn wait_for<W: LivelinessWatcher>(
    watch: &mut W,
    key: &str,
    alive: bool,
    timeout: Duration,
) -> Result<(), WaitError> {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        match tokio::time::timeout_at(deadline, watch.recv()).await {
            Ok(Some(Liveliness::Alive(k))) if alive && k == key => return Ok(()),
            Ok(Some(Liveliness::Gone(k))) if !alive && k == key => return Ok(()),
            Ok(Some(_)) => continue,
            Ok(None) => return Err(WaitError::Closed { key: key.to_owned() }),
            Err(_) => {
                return Err(WaitError::Timeout {
                    key: key.to_owned(),
                    state: if alive { "alive" } else { "gone" },
                    timeout,
                })
            }
        }
    }
}

//! A test's witness of forgeries: a subscription drained all the time in a task (a full queue
//! would stall every Zenoh session of the test's process) that keeps what arrived under one
//! incarnation, the forger's, by kind and key.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use swarm_protocols::bus::zenoh::ZenohSubscriber;
use swarm_protocols::{decode_on_key, Received, Subscriber, SwarmName};

/// Counts of the forger's messages that arrived, as `"kind on key"` → count.
pub type Seen = BTreeMap<String, u32>;

/// A drained subscription that counts the messages of one incarnation.
pub struct Witness {
    seen: Arc<Mutex<Seen>>,
    task: tokio::task::JoinHandle<()>,
}

impl Witness {
    /// Drains `subscriber` in a task of the current runtime, counting the swarm messages whose
    /// incarnation is `forged`.
    pub fn start(mut subscriber: ZenohSubscriber, swarm: SwarmName, forged: u64) -> Self {
        let seen = Arc::new(Mutex::new(BTreeMap::new()));
        let keep = seen.clone();
        let task = tokio::spawn(async move {
            while let Some(sample) = subscriber.recv().await {
                if let Ok((_, Received::Swarm(message))) = decode_on_key(&swarm, &sample.key, &sample.payload) {
                    if message.sequence().0 == forged {
                        let mut seen = keep.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                        *seen.entry(format!("{} on {}", message.kind(), sample.key)).or_default() += 1;
                    }
                }
            }
        });
        Witness { seen, task }
    }

    /// What arrived of the forgeries since the last call, after `settle_s` more seconds.
    pub async fn forgeries(&self, settle_s: f64) -> Seen {
        tokio::time::sleep(Duration::from_secs_f64(settle_s)).await;
        std::mem::take(&mut *self.seen.lock().unwrap_or_else(|poisoned| poisoned.into_inner()))
    }
}

impl Drop for Witness {
    fn drop(&mut self) {
        self.task.abort();
    }
}

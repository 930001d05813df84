//! An in-memory `Bus` for unit tests of a single crate: every clone of a [`MemoryBus`] is a
//! participant of the same little network. Never used between processes.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};

use tokio::sync::mpsc;

use super::keymatch::matches;
use super::{Bus, BusError, Liveliness, LivelinessWatcher, Sample, Subscriber};

#[derive(Default)]
struct Network {
    subscribers: Vec<(String, mpsc::UnboundedSender<Sample>)>,
    watchers: Vec<(String, mpsc::UnboundedSender<Liveliness>)>,
    tokens: HashMap<u64, String>,
    next_token: u64,
}

impl Network {
    fn notify(&mut self, event: &Liveliness) {
        let key = match event {
            Liveliness::Alive(key) | Liveliness::Gone(key) => key.clone(),
        };
        self.watchers.retain(|(expr, tx)| !matches(expr, &key) || tx.send(event.clone()).is_ok());
    }
}

/// An in-memory bus. Delivery is unbounded and lossless, in publish order.
#[derive(Clone, Default)]
pub struct MemoryBus {
    network: Arc<Mutex<Network>>,
}

impl MemoryBus {
    /// A new, empty network.
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> MutexGuard<'_, Network> {
        // A panic while holding the lock leaves plain data behind; carry on with it.
        self.network.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// A subscription on a [`MemoryBus`].
pub struct MemorySubscriber(mpsc::UnboundedReceiver<Sample>);

impl Subscriber for MemorySubscriber {
    async fn recv(&mut self) -> Option<Sample> {
        self.0.recv().await
    }
}

/// A liveliness watch on a [`MemoryBus`].
pub struct MemoryWatcher(mpsc::UnboundedReceiver<Liveliness>);

impl LivelinessWatcher for MemoryWatcher {
    async fn recv(&mut self) -> Option<Liveliness> {
        self.0.recv().await
    }
}

/// A liveliness token on a [`MemoryBus`]; dropping it announces the key gone.
pub struct MemoryToken {
    bus: MemoryBus,
    id: u64,
}

impl Drop for MemoryToken {
    fn drop(&mut self) {
        let mut network = self.bus.lock();
        if let Some(key) = network.tokens.remove(&self.id) {
            network.notify(&Liveliness::Gone(key));
        }
    }
}

impl Bus for MemoryBus {
    type Subscriber = MemorySubscriber;
    type Token = MemoryToken;
    type Watcher = MemoryWatcher;

    async fn publish(&self, key: &str, payload: Vec<u8>) -> Result<(), BusError> {
        let mut network = self.lock();
        network.subscribers.retain(|(expr, tx)| {
            !matches(expr, key) || tx.send(Sample { key: key.to_owned(), payload: payload.clone() }).is_ok()
        });
        Ok(())
    }

    async fn subscribe(&self, key_expr: &str) -> Result<MemorySubscriber, BusError> {
        let (tx, rx) = mpsc::unbounded_channel();
        self.lock().subscribers.push((key_expr.to_owned(), tx));
        Ok(MemorySubscriber(rx))
    }

    async fn declare_liveliness(&self, key: &str) -> Result<MemoryToken, BusError> {
        let mut network = self.lock();
        let id = network.next_token;
        network.next_token += 1;
        network.tokens.insert(id, key.to_owned());
        network.notify(&Liveliness::Alive(key.to_owned()));
        Ok(MemoryToken { bus: self.clone(), id })
    }

    async fn watch_liveliness(&self, key_expr: &str) -> Result<MemoryWatcher, BusError> {
        let (tx, rx) = mpsc::unbounded_channel();
        let mut network = self.lock();
        let mut alive: Vec<&String> = network.tokens.values().filter(|key| matches(key_expr, key)).collect();
        alive.sort();
        for key in alive {
            // The receiver is alive in this scope, so the send cannot fail.
            let _ = tx.send(Liveliness::Alive(key.clone()));
        }
        network.watchers.push((key_expr.to_owned(), tx));
        Ok(MemoryWatcher(rx))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn subscribers_get_matching_samples_in_order() {
        let bus = MemoryBus::new();
        let mut probes = bus.subscribe("swarm/lab/robot/*/probe").await.expect("subscribe");
        for i in 0..3u8 {
            bus.publish("swarm/lab/robot/1/probe", vec![i]).await.expect("publish");
            bus.publish("swarm/lab/robot/1/task", vec![100 + i]).await.expect("publish");
        }
        for i in 0..3u8 {
            assert_eq!(probes.recv().await.expect("sample").payload, vec![i]);
        }
    }

    #[tokio::test]
    async fn liveliness_reports_existing_new_and_dropped_tokens() {
        let bus = MemoryBus::new();
        let peer = bus.clone();
        let early = peer.declare_liveliness("swarm/lab/alive/1").await.expect("token");
        let mut watch = bus.watch_liveliness("swarm/lab/alive/*").await.expect("watch");
        assert_eq!(watch.recv().await, Some(Liveliness::Alive("swarm/lab/alive/1".into())));
        let late = peer.declare_liveliness("swarm/lab/alive/2").await.expect("token");
        assert_eq!(watch.recv().await, Some(Liveliness::Alive("swarm/lab/alive/2".into())));
        drop(early);
        assert_eq!(watch.recv().await, Some(Liveliness::Gone("swarm/lab/alive/1".into())));
        drop(late);
        assert_eq!(watch.recv().await, Some(Liveliness::Gone("swarm/lab/alive/2".into())));
    }
}

//! The `Bus`: publish, subscribe to a key pattern, declare and watch liveliness. A Zenoh
//! implementation for real processes and an in-memory one for single-crate unit tests.

use std::future::Future;

pub mod keymatch;
pub mod memory;
#[cfg(feature = "zenoh")]
pub mod zenoh;
#[cfg(feature = "cli")]
pub mod zenoh_args;

/// One message as it arrived.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sample {
    /// The concrete key it was published on.
    pub key: String,
    /// Its payload.
    pub payload: Vec<u8>,
}

/// A change of a liveliness token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Liveliness {
    /// A token with this key appeared (or existed when the watch started).
    Alive(String),
    /// The token with this key vanished: undeclared, its process died, or its lease ran out.
    Gone(String),
}

/// What can go wrong on a bus.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The transport refused or failed an operation.
    #[error("{operation} on {key:?} failed: {detail}")]
    Transport {
        /// What was attempted (`publish`, `subscribe`…).
        operation: &'static str,
        /// The key or key expression.
        key: String,
        /// What the transport said.
        detail: String,
    },
    /// The configuration could not be applied.
    #[error("bus configuration: {0}")]
    Config(String),
}

/// A publish/subscribe bus with liveliness. Publishing is reliable and blocks under congestion
/// rather than drop: the swarm's messages are small and none may vanish silently.
pub trait Bus: Send + Sync {
    /// A stream of samples matching a key expression.
    type Subscriber: Subscriber;
    /// A liveliness token: alive while held, gone when dropped.
    type Token: Send + Sync;
    /// A stream of liveliness changes.
    type Watcher: LivelinessWatcher;

    /// Publishes `payload` on the concrete key `key`.
    fn publish(&self, key: &str, payload: Vec<u8>) -> impl Future<Output = Result<(), BusError>> + Send;
    /// Subscribes to every key matching `key_expr` (`*` one segment, `**` any number).
    fn subscribe(&self, key_expr: &str) -> impl Future<Output = Result<Self::Subscriber, BusError>> + Send;
    /// Declares a liveliness token on `key`.
    fn declare_liveliness(&self, key: &str) -> impl Future<Output = Result<Self::Token, BusError>> + Send;
    /// Watches tokens matching `key_expr`, starting with those alive now.
    fn watch_liveliness(&self, key_expr: &str) -> impl Future<Output = Result<Self::Watcher, BusError>> + Send;
}

/// The receiving end of a subscription.
pub trait Subscriber: Send {
    /// The next sample, or `None` once the bus is closed.
    fn recv(&mut self) -> impl Future<Output = Option<Sample>> + Send;
}

/// The receiving end of a liveliness watch.
pub trait LivelinessWatcher: Send {
    /// The next change, or `None` once the bus is closed.
    fn recv(&mut self) -> impl Future<Output = Option<Liveliness>> + Send;
}

//! Where the agent's inputs come from: the simulator's streams over Zenoh or this robot's own
//! devices, and the subscriptions a robot without a task does not have.

use swarm_protocols::{Liveliness, LivelinessWatcher, Sample, Subscriber};

use crate::hardware::{Event, Hardware};

/// The next sample of an optional subscription (pending forever without one).
pub async fn recv_optional<S: Subscriber>(subscriber: &mut Option<S>) -> Option<Sample> {
    match subscriber {
        Some(s) => s.recv().await,
        None => std::future::pending().await,
    }
}

/// The next change of an optional liveliness watch (pending forever without one).
pub async fn watch_optional<W: LivelinessWatcher>(watcher: &mut Option<W>) -> Option<Liveliness> {
    match watcher {
        Some(w) => w.recv().await,
        None => std::future::pending().await,
    }
}

/// Where sensor data comes from.
pub enum Source<S: Subscriber> {
    /// `swarm-sim serve`: scans, wheel readings and the clock over Zenoh.
    Sim { scans: S, wheels: S, clock: S },
    /// This robot's serial devices; the clock is the wall clock.
    Real(Hardware),
}

/// What woke the loop.
pub enum Input {
    /// A sample of the simulator's streams (`None`: the session closed).
    Sample(Option<Sample>),
    /// A device's event (`None`: the devices stopped).
    Device(Option<Event>),
}

impl<S: Subscriber> Source<S> {
    pub async fn next(&mut self) -> Input {
        match self {
            Source::Sim { scans, wheels, clock } => Input::Sample(tokio::select! {
                s = scans.recv() => s,
                s = wheels.recv() => s,
                s = clock.recv() => s,
            }),
            Source::Real(hardware) => Input::Device(hardware.events.recv().await),
        }
    }
}

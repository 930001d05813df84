//! The peer table: each peer's latest probe and its age. A peer is gone when its liveliness
//! token vanishes or its probes stop for longer than the configured time; it is back with its
//! next probe or token.

use std::collections::BTreeMap;

use swarm_protocols::{Probe, RobotId, Stamp};

/// Peer table parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeerConfig {
    /// A peer whose probes stop for this long is gone, milliseconds.
    pub silent_after_ms: u64,
}

impl Default for PeerConfig {
    fn default() -> Self {
        PeerConfig { silent_after_ms: 1_000 }
    }
}

/// Why a peer is gone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoneReason {
    /// Its liveliness token vanished.
    Liveliness,
    /// Its probes stopped.
    Silent,
}

/// A change in the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerEvent {
    /// A peer appeared or came back.
    Joined(RobotId),
    /// A peer is gone.
    Gone(RobotId, GoneReason),
}

/// One peer's entry.
#[derive(Debug, Clone, PartialEq)]
pub struct Peer {
    /// Its latest probe (by its stamp), if any.
    pub probe: Option<Probe>,
    /// When that probe arrived, milliseconds of our clock.
    pub received: Stamp,
    /// Its liveliness token is up.
    pub token: bool,
    /// Counted as present.
    pub present: bool,
}

/// The peers of one robot.
#[derive(Debug, Clone, Default)]
pub struct PeerTable {
    config: PeerConfig,
    me: Option<RobotId>,
    peers: BTreeMap<RobotId, Peer>,
    events: Vec<PeerEvent>,
}

impl PeerTable {
    /// An empty table for robot `me` (its own probes are ignored).
    pub fn new(me: RobotId, config: PeerConfig) -> Self {
        PeerTable { config, me: Some(me), peers: BTreeMap::new(), events: Vec::new() }
    }

    fn entry(&mut self, id: RobotId) -> &mut Peer {
        self.peers.entry(id).or_insert(Peer { probe: None, received: Stamp(0), token: false, present: false })
    }

    fn mark_present(&mut self, id: RobotId) {
        let peer = self.entry(id);
        if !peer.present {
            peer.present = true;
            self.events.push(PeerEvent::Joined(id));
        }
    }

    /// A probe arrived. An older one than the latest (by stamp) is kept out.
    pub fn on_probe(&mut self, probe: &Probe, now: Stamp) {
        if Some(probe.robot_id) == self.me {
            return;
        }
        let peer = self.entry(probe.robot_id);
        let newer = peer.probe.as_ref().is_none_or(|p| probe.stamp >= p.stamp || probe.incarnation > p.incarnation);
        if newer {
            peer.probe = Some(probe.clone());
            peer.received = now;
        }
        self.mark_present(probe.robot_id);
    }

    /// A peer's liveliness token appeared or vanished.
    pub fn on_liveliness(&mut self, id: RobotId, alive: bool, now: Stamp) {
        if Some(id) == self.me {
            return;
        }
        let peer = self.entry(id);
        peer.token = alive;
        if alive {
            peer.received = peer.received.max(now);
            self.mark_present(id);
        } else if peer.present {
            peer.present = false;
            self.events.push(PeerEvent::Gone(id, GoneReason::Liveliness));
        }
    }

    /// Time passes: peers silent too long are gone.
    pub fn on_tick(&mut self, now: Stamp) {
        let limit = self.config.silent_after_ms;
        for (id, peer) in self.peers.iter_mut() {
            if peer.present && now.millis_since(peer.received) > limit {
                peer.present = false;
                self.events.push(PeerEvent::Gone(*id, GoneReason::Silent));
            }
        }
    }

    /// Changes since the last call.
    pub fn take_events(&mut self) -> Vec<PeerEvent> {
        std::mem::take(&mut self.events)
    }

    /// The peers present now, with the age of their latest probe (milliseconds; `None` for a
    /// peer known only by its token).
    pub fn present(&self, now: Stamp) -> Vec<(RobotId, Option<u64>)> {
        self.peers
            .iter()
            .filter(|(_, p)| p.present)
            .map(|(id, p)| (*id, p.probe.as_ref().map(|_| now.millis_since(p.received))))
            .collect()
    }

    /// A peer's entry.
    pub fn get(&self, id: RobotId) -> Option<&Peer> {
        self.peers.get(&id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_protocols::{Covariance3, Pose2, PoseSource};

    fn probe(id: u32, stamp_ms: u64) -> Probe {
        Probe {
            robot_id: RobotId(id),
            incarnation: 1,
            message_id: stamp_ms,
            stamp: Stamp::from_millis(stamp_ms),
            pose: Pose2::new(0.1 * f64::from(id), 0.0, 0.0),
            covariance: Covariance3::from_diagonal([1e-4, 1e-4, 1e-4]).expect("valid"),
            source: PoseSource::Fused,
        }
    }

    #[test]
    fn peers_join_age_and_go_silent() {
        let mut table = PeerTable::new(RobotId(1), PeerConfig { silent_after_ms: 500 });
        table.on_probe(&probe(1, 0), Stamp::from_millis(0));
        table.on_probe(&probe(2, 0), Stamp::from_millis(0));
        assert_eq!(table.take_events(), vec![PeerEvent::Joined(RobotId(2))], "its own probe is not a peer");
        table.on_tick(Stamp::from_millis(300));
        assert_eq!(table.present(Stamp::from_millis(300)), vec![(RobotId(2), Some(300))]);
        table.on_tick(Stamp::from_millis(600));
        assert_eq!(table.take_events(), vec![PeerEvent::Gone(RobotId(2), GoneReason::Silent)]);
        table.on_probe(&probe(2, 650), Stamp::from_millis(650));
        assert_eq!(table.take_events(), vec![PeerEvent::Joined(RobotId(2))]);
    }

    #[test]
    fn a_vanished_token_is_gone_at_once_and_old_probes_do_not_replace_new_ones() {
        let mut table = PeerTable::new(RobotId(1), PeerConfig::default());
        table.on_probe(&probe(3, 100), Stamp::from_millis(100));
        table.on_probe(&probe(3, 50), Stamp::from_millis(120));
        assert_eq!(table.get(RobotId(3)).and_then(|p| p.probe.as_ref()).map(|p| p.stamp), Some(Stamp(100_000_000)));
        table.take_events();
        table.on_liveliness(RobotId(3), false, Stamp::from_millis(130));
        assert_eq!(table.take_events(), vec![PeerEvent::Gone(RobotId(3), GoneReason::Liveliness)]);
        assert!(table.present(Stamp::from_millis(130)).is_empty());
    }
}

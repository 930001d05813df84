//! Tells a sender that restarted from two processes speaking as one: an older incarnation that
//! keeps speaking after a newer one appeared. A restarted process is dead; only its last
//! messages, already on their way, may arrive after its successor's first, and a replayed old
//! message is one message, refused as stale. Several past the grace are a second process.
//! Sans-IO: times are the node's clock.

use std::collections::BTreeMap;

use swarm_protocols::Stamp;

/// How long an older incarnation may still be heard after a newer one, and how long a sender
/// stays contested after the last sign of two at once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SourceWatchConfig {
    /// A restart's grace: messages of the old incarnation this soon after the new one's first
    /// are its last ones in flight, milliseconds.
    pub grace_ms: u64,
    /// How long a sender stays contested after an older incarnation spoke past the grace,
    /// milliseconds; also the window in which `interleaved` such messages make a contest.
    pub hold_ms: u64,
    /// Messages of an older incarnation past the grace, within `hold_ms`, that make a contest.
    pub interleaved: usize,
}

impl Default for SourceWatchConfig {
    fn default() -> Self {
        // A message on loopback or a lab's Wi-Fi is in flight for milliseconds; 300 ms covers a
        // stalled receiver. Ten seconds outlasts a pause of either process.
        // Three: one replayed message, or two, is not a process.
        SourceWatchConfig { grace_ms: 300, hold_ms: 10_000, interleaved: 3 }
    }
}

/// What the watch makes of one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// One incarnation speaks (or a restart's old one finishes).
    Single,
    /// Two incarnations speak at once: a second process claims to be this sender.
    Contested {
        /// The newest incarnation heard and the older one still speaking.
        incarnations: (u64, u64),
        /// Whether this message started the contest (raise the alarm once per contest).
        started: bool,
    },
}

#[derive(Debug, Clone)]
struct Speakers {
    newest: u64,
    /// When the newest incarnation was first heard, and last.
    newest_since: Stamp,
    newest_last: Stamp,
    /// The last other incarnation heard, and when.
    older: Option<(u64, Stamp)>,
    /// When an older incarnation spoke past the grace, latest last, within the hold.
    older_heard: std::collections::VecDeque<Stamp>,
    contested_until: Option<Stamp>,
}

/// The most senders a watch remembers; the one heard least recently makes room.
const MAX_SENDERS: usize = 256;

/// The incarnations heard per sender.
#[derive(Debug, Clone)]
pub struct SourceWatch<K> {
    config: SourceWatchConfig,
    senders: BTreeMap<K, Speakers>,
}

impl<K: Ord + Clone> SourceWatch<K> {
    /// A watch with `config`.
    pub fn new(config: SourceWatchConfig) -> Self {
        SourceWatch { config, senders: BTreeMap::new() }
    }

    fn hold_ns(&self) -> u64 {
        self.config.hold_ms.saturating_mul(1_000_000)
    }

    /// One message from `sender`'s `incarnation`, arriving at `now`.
    pub fn observe(&mut self, sender: &K, incarnation: u64, now: Stamp) -> Verdict {
        let hold_ns = self.hold_ns();
        if !self.senders.contains_key(sender) {
            if self.senders.len() >= MAX_SENDERS {
                let stalest = self.senders.iter().min_by_key(|(_, s)| s.newest_last).map(|(k, _)| k.clone());
                if let Some(stalest) = stalest {
                    self.senders.remove(&stalest);
                }
            }
            let fresh = Speakers {
                newest: incarnation,
                newest_since: now,
                newest_last: now,
                older: None,
                older_heard: std::collections::VecDeque::new(),
                contested_until: None,
            };
            self.senders.insert(sender.clone(), fresh);
            return Verdict::Single;
        }
        let Some(speakers) = self.senders.get_mut(sender) else { return Verdict::Single };
        if incarnation < speakers.newest && now.as_nanos().saturating_sub(speakers.newest_last.as_nanos()) > hold_ns {
            // The newest has been silent for a whole hold while an older one speaks: it is gone
            // (a forger that stopped, or a process that died); the older one is the sender again.
            *speakers = Speakers {
                newest: incarnation,
                newest_since: now,
                newest_last: now,
                older: Some((speakers.newest, speakers.newest_last)),
                older_heard: std::collections::VecDeque::new(),
                contested_until: None,
            };
            return Verdict::Single;
        }
        if incarnation > speakers.newest {
            speakers.older = Some((speakers.newest, speakers.newest_last));
            speakers.newest = incarnation;
            speakers.newest_since = now;
        }
        if incarnation == speakers.newest {
            speakers.newest_last = now;
            return Self::verdict(speakers, now, false);
        }
        speakers.older = Some((incarnation, now));
        Self::heard_out_of_turn(speakers, now, self.config, hold_ns)
    }

    /// A message of `sender` that its sequence refused (an id already passed, or an older
    /// incarnation): past a restart's grace, repeated ones are a second process too, such as
    /// one that copies the sender's incarnation with higher ids.
    pub fn refused(&mut self, sender: &K, now: Stamp) -> Verdict {
        let (config, hold_ns) = (self.config, self.hold_ns());
        match self.senders.get_mut(sender) {
            Some(speakers) => Self::heard_out_of_turn(speakers, now, config, hold_ns),
            None => Verdict::Single,
        }
    }

    fn heard_out_of_turn(speakers: &mut Speakers, now: Stamp, config: SourceWatchConfig, hold_ns: u64) -> Verdict {
        let past_grace =
            now.as_nanos().saturating_sub(speakers.newest_since.as_nanos()) > config.grace_ms.saturating_mul(1_000_000);
        let mut started = false;
        if past_grace {
            let heard = &mut speakers.older_heard;
            heard.push_back(now);
            while heard.front().is_some_and(|t| now.as_nanos().saturating_sub(t.as_nanos()) > hold_ns) {
                heard.pop_front();
            }
            while heard.len() > config.interleaved {
                heard.pop_front();
            }
            if heard.len() >= config.interleaved {
                started = speakers.contested_until.is_none_or(|until| now > until);
                speakers.contested_until = Some(Stamp(now.as_nanos().saturating_add(hold_ns)));
            }
        }
        Self::verdict(speakers, now, started)
    }

    fn verdict(speakers: &Speakers, now: Stamp, started: bool) -> Verdict {
        match speakers.contested_until {
            Some(until) if now <= until => {
                let older = speakers.older.map_or(speakers.newest, |(older, _)| older);
                Verdict::Contested { incarnations: (speakers.newest, older), started }
            }
            _ => Verdict::Single,
        }
    }

    /// Whether `sender` is contested at `now`.
    pub fn contested(&self, sender: &K, now: Stamp) -> bool {
        self.senders.get(sender).and_then(|s| s.contested_until).is_some_and(|until| now <= until)
    }

    /// Whether an incarnation of `sender` other than `incarnation` was heard within the hold
    /// before `now`: a restart, or a second process, too recent to trust one source alone.
    pub fn other_heard_lately(&self, sender: &K, incarnation: u64, now: Stamp) -> bool {
        let Some(speakers) = self.senders.get(sender) else { return false };
        let lately = |at: Stamp| now.as_nanos().saturating_sub(at.as_nanos()) <= self.hold_ns();
        if incarnation == speakers.newest {
            speakers.older.is_some_and(|(other, at)| other != incarnation && lately(at))
        } else {
            lately(speakers.newest_last)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t: u64) -> Stamp {
        Stamp::from_millis(t)
    }

    #[test]
    fn a_restart_is_not_a_second_source() {
        let mut watch = SourceWatch::new(SourceWatchConfig::default());
        for t in (0..1_000).step_by(33) {
            assert_eq!(watch.observe(&0u32, 7, ms(t)), Verdict::Single);
        }
        // The new process's first message, then the old one's last, in flight.
        assert_eq!(watch.observe(&0, 9, ms(1_000)), Verdict::Single);
        assert_eq!(watch.observe(&0, 7, ms(1_010)), Verdict::Single);
        for t in (1_033..3_000).step_by(33) {
            assert_eq!(watch.observe(&0, 9, ms(t)), Verdict::Single);
        }
        assert!(!watch.contested(&0, ms(3_000)));
    }

    #[test]
    fn an_older_incarnation_that_keeps_speaking_contests_the_sender_once_per_contest() {
        let mut watch = SourceWatch::new(SourceWatchConfig::default());
        let (real, forger) = (7, 9);
        assert_eq!(watch.observe(&0u32, real, ms(0)), Verdict::Single);
        assert_eq!(watch.observe(&0, forger, ms(100)), Verdict::Single);
        assert_eq!(watch.observe(&0, real, ms(133)), Verdict::Single, "within the grace");
        let contested = |started| Verdict::Contested { incarnations: (forger, real), started };
        assert_eq!(watch.observe(&0, real, ms(450)), Verdict::Single, "one message past the grace is not a process");
        assert_eq!(watch.observe(&0, real, ms(480)), Verdict::Single);
        assert_eq!(watch.observe(&0, real, ms(500)), contested(true));
        assert_eq!(watch.observe(&0, forger, ms(520)), contested(false), "both are contested");
        assert_eq!(watch.observe(&0, real, ms(540)), contested(false));
        // Another sender is not.
        assert_eq!(watch.observe(&1, real, ms(540)), Verdict::Single);
        // The hold runs out when the older one falls silent; a new contest alarms again.
        assert_eq!(watch.observe(&0, forger, ms(10_600)), Verdict::Single);
        assert_eq!(watch.observe(&0, real, ms(10_700)), Verdict::Single, "a new contest takes three again");
        assert_eq!(watch.observe(&0, real, ms(10_730)), Verdict::Single);
        assert_eq!(watch.observe(&0, real, ms(10_760)), contested(true));
    }

    #[test]
    fn a_forger_with_an_older_incarnation_contests_too() {
        let mut watch = SourceWatch::new(SourceWatchConfig::default());
        assert_eq!(watch.observe(&3u32, 50, ms(0)), Verdict::Single);
        assert_eq!(watch.observe(&3, 49, ms(1_000)), Verdict::Single);
        assert_eq!(watch.observe(&3, 49, ms(1_030)), Verdict::Single);
        assert_eq!(watch.observe(&3, 49, ms(1_060)), Verdict::Contested { incarnations: (50, 49), started: true });
    }

    #[test]
    fn the_contest_ends_when_the_newer_one_falls_silent() {
        let mut watch = SourceWatch::new(SourceWatchConfig::default());
        let (real, forger) = (7, 9);
        watch.observe(&0u32, real, ms(0));
        watch.observe(&0, forger, ms(100));
        for t in [500, 530, 560] {
            watch.observe(&0, real, ms(t));
        }
        assert!(watch.contested(&0, ms(600)));
        // The forger spoke last at 100 ms; the real one keeps speaking.
        let mut t = 600;
        while t < 10_050 {
            assert!(matches!(watch.observe(&0, real, ms(t)), Verdict::Contested { .. }), "at {t} ms");
            t += 33;
        }
        assert_eq!(watch.observe(&0, real, ms(10_200)), Verdict::Single, "silent for a whole hold: gone");
        assert!(!watch.contested(&0, ms(10_200)));
        assert_eq!(watch.observe(&0, real, ms(10_233)), Verdict::Single);
        assert!(!watch.other_heard_lately(&0, real, ms(10_233)), "the forger spoke over 10 s ago");
    }

    #[test]
    fn a_copy_of_the_incarnation_with_higher_ids_is_caught_by_the_refusals() {
        let mut watch = SourceWatch::new(SourceWatchConfig::default());
        watch.observe(&0u32, 7, ms(0));
        watch.observe(&0, 7, ms(400));
        assert_eq!(watch.refused(&0, ms(500)), Verdict::Single);
        assert_eq!(watch.refused(&0, ms(533)), Verdict::Single);
        // Nothing older was heard: the contest names the one incarnation twice.
        assert_eq!(watch.refused(&0, ms(566)), Verdict::Contested { incarnations: (7, 7), started: true });
        assert!(watch.contested(&0, ms(566)));
    }

    #[test]
    fn stamps_near_the_end_of_time_do_not_overflow() {
        let mut watch = SourceWatch::new(SourceWatchConfig::default());
        watch.observe(&0u32, 7, Stamp(u64::MAX - 10));
        watch.observe(&0, 9, Stamp(u64::MAX - 5));
        for _ in 0..3 {
            watch.observe(&0, 7, Stamp(u64::MAX));
        }
    }

    #[test]
    fn replays_spread_out_are_not_a_process() {
        let mut watch = SourceWatch::new(SourceWatchConfig::default());
        assert_eq!(watch.observe(&3u32, 50, ms(0)), Verdict::Single);
        for t in [1_000, 6_000, 11_500, 17_000, 22_500] {
            assert_eq!(watch.observe(&3, 49, ms(t)), Verdict::Single, "at {t} ms");
        }
    }
}

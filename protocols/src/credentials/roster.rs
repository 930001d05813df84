//! The roster: every certificate a swarm's CA issued, to whom, until when, and whether it was
//! revoked. The access-control policy is built from it.

use std::fmt;
use std::str::FromStr;

use serde_json::{json, Value};

use super::CredentialError;
use crate::keys::SwarmName;
use crate::types::RobotId;

/// Who holds a certificate, and so what the policy lets it put.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Holder {
    /// A robot's agent: its own keys only.
    Robot(RobotId),
    /// An overhead camera service: ground truth.
    Camera(u32),
    /// A person's tool: may release an emergency stop.
    Operator(String),
    /// The simulator (`swarm-sim serve`): the `sim/…` keys a real robot's hardware would feed.
    Sim,
}

impl Holder {
    /// Parses the command line's words: `robot 3`, `camera`, `camera 1`, `operator alice`, `sim`.
    pub fn from_words(kind: &str, name: Option<&str>) -> Result<Holder, CredentialError> {
        let bad = || CredentialError::BadHolder(format!("{kind} {}", name.unwrap_or("")).trim().to_owned());
        let number = |text: &str| -> Result<u32, CredentialError> {
            let canonical =
                !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit()) && (text == "0" || !text.starts_with('0'));
            if canonical {
                text.parse().map_err(|_| bad())
            } else {
                Err(bad())
            }
        };
        match (kind, name) {
            ("robot", Some(id)) => Ok(Holder::Robot(RobotId(number(id)?))),
            ("camera", None) => Ok(Holder::Camera(0)),
            ("camera", Some(id)) => Ok(Holder::Camera(number(id)?)),
            ("operator", Some(name)) if valid_operator(name) => Ok(Holder::Operator(name.to_owned())),
            ("sim", None) => Ok(Holder::Sim),
            _ => Err(bad()),
        }
    }

    /// The holder's folder in a key store and the first part of its certificates' names.
    pub fn label(&self) -> String {
        self.to_string()
    }

    /// The common name of this holder's certificate with `serial`.
    pub fn common_name(&self, serial: u64) -> String {
        format!("{self}#{serial}")
    }
}

/// Operator names: 1–32 of `a-z 0-9 _ -`, so that a label is also a safe folder name.
fn valid_operator(name: &str) -> bool {
    (1..=32).contains(&name.len())
        && name.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

impl fmt::Display for Holder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Holder::Robot(id) => write!(f, "robot-{id}"),
            Holder::Camera(id) => write!(f, "camera-{id}"),
            Holder::Operator(name) => write!(f, "operator-{name}"),
            Holder::Sim => write!(f, "sim"),
        }
    }
}

impl FromStr for Holder {
    type Err = CredentialError;

    /// Parses a label (`robot-3`, `camera-0`, `operator-alice`, `sim`).
    fn from_str(label: &str) -> Result<Self, Self::Err> {
        if label == "sim" {
            return Ok(Holder::Sim);
        }
        match label.split_once('-') {
            Some((kind @ ("robot" | "camera" | "operator"), rest)) => Holder::from_words(kind, Some(rest)),
            _ => Err(CredentialError::BadHolder(label.to_owned())),
        }
    }
}

/// One certificate the CA signed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Issued {
    /// Its holder.
    pub holder: Holder,
    /// Its serial, unique in the store (also the certificate's X.509 serial number).
    pub serial: u64,
    /// Its last valid day, `YYYY-MM-DD` (UTC).
    pub not_after: String,
    /// Whether it was revoked: the policy then names it nowhere.
    pub revoked: bool,
}

impl Issued {
    /// The certificate's common name, which the access-control policy matches.
    pub fn common_name(&self) -> String {
        self.holder.common_name(self.serial)
    }
}

/// Every certificate of one swarm's CA.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Roster {
    /// The swarm the certificates are for (its keys are the policy's).
    pub swarm: SwarmName,
    /// The serial the next certificate gets.
    pub next_serial: u64,
    /// Every certificate issued, revoked ones included, oldest first.
    pub issued: Vec<Issued>,
}

impl Roster {
    /// An empty roster for `swarm`; serial 1 is the CA's own.
    pub fn new(swarm: SwarmName) -> Self {
        Roster { swarm, next_serial: 2, issued: Vec::new() }
    }

    /// The certificates still valid in the policy's eyes (not revoked), of every holder.
    pub fn current(&self) -> impl Iterator<Item = &Issued> {
        self.issued.iter().filter(|issued| !issued.revoked)
    }

    /// The holders with at least one current certificate, each once, sorted.
    pub fn holders(&self) -> Vec<Holder> {
        let mut holders: Vec<Holder> = self.current().map(|issued| issued.holder.clone()).collect();
        holders.sort();
        holders.dedup();
        holders
    }

    /// The common names of `holder`'s current certificates.
    pub fn common_names_of(&self, holder: &Holder) -> Vec<String> {
        self.current().filter(|issued| &issued.holder == holder).map(Issued::common_name).collect()
    }

    /// The roster as the key store writes it.
    pub fn to_json(&self) -> Value {
        let issued: Vec<Value> = self
            .issued
            .iter()
            .map(|i| {
                json!({"holder": i.holder.label(), "serial": i.serial, "common_name": i.common_name(),
                       "not_after": i.not_after, "revoked": i.revoked})
            })
            .collect();
        json!({"swarm": self.swarm.as_str(), "next_serial": self.next_serial, "issued": issued})
    }

    /// Reads a roster back; `Err` names what is missing or wrong.
    pub fn from_json(value: &Value) -> Result<Self, String> {
        let field = |v: &Value, name: &str| v.get(name).cloned().ok_or_else(|| format!("no `{name}`"));
        let swarm = field(value, "swarm")?;
        let swarm = SwarmName::new(swarm.as_str().ok_or("`swarm` is not a string")?).map_err(|e| e.to_string())?;
        let next_serial = field(value, "next_serial")?.as_u64().ok_or("`next_serial` is not a count")?;
        let mut issued = Vec::new();
        for (i, entry) in field(value, "issued")?.as_array().ok_or("`issued` is not a list")?.iter().enumerate() {
            let text = |name: &str| -> Result<String, String> {
                field(entry, name)?
                    .as_str()
                    .map(str::to_owned)
                    .ok_or_else(|| format!("issued[{i}].{name} is not a string"))
            };
            let holder: Holder = text("holder")?.parse().map_err(|e: CredentialError| format!("issued[{i}]: {e}"))?;
            let serial =
                field(entry, "serial")?.as_u64().ok_or_else(|| format!("issued[{i}].serial is not a count"))?;
            if serial >= next_serial {
                return Err(format!("issued[{i}].serial {serial} is not below next_serial {next_serial}"));
            }
            let revoked =
                field(entry, "revoked")?.as_bool().ok_or_else(|| format!("issued[{i}].revoked is not a bool"))?;
            issued.push(Issued { holder, serial, not_after: text("not_after")?, revoked });
        }
        Ok(Roster { swarm, next_serial, issued })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holders_parse_from_words_and_labels_alike() {
        let cases = [
            (("robot", Some("3")), Holder::Robot(RobotId(3)), "robot-3"),
            (("camera", None), Holder::Camera(0), "camera-0"),
            (("camera", Some("2")), Holder::Camera(2), "camera-2"),
            (("operator", Some("alice")), Holder::Operator("alice".into()), "operator-alice"),
            (("sim", None), Holder::Sim, "sim"),
        ];
        for ((kind, name), holder, label) in cases {
            assert_eq!(Holder::from_words(kind, name).expect("valid"), holder);
            assert_eq!(holder.label(), label);
            assert_eq!(label.parse::<Holder>().expect("label"), holder);
        }
        assert_eq!(Holder::Robot(RobotId(3)).common_name(7), "robot-3#7");
    }

    #[test]
    fn bad_holders_are_refused() {
        for (kind, name) in [
            ("robot", None),
            ("robot", Some("03")),
            ("robot", Some("-1")),
            ("operator", Some("Alice")),
            ("operator", Some("a/b")),
            ("operator", None),
            ("sim", Some("1")),
            ("router", None),
        ] {
            assert!(Holder::from_words(kind, name).is_err(), "{kind} {name:?}");
        }
        for label in ["robot", "robot-", "camera-x", "sims", "operator-"] {
            assert!(label.parse::<Holder>().is_err(), "{label}");
        }
    }

    #[test]
    fn a_roster_reads_back_what_it_wrote_and_refuses_a_broken_one() {
        let mut roster = Roster::new(SwarmName::new("lab").expect("valid"));
        for holder in [Holder::Robot(RobotId(1)), Holder::Camera(0), Holder::Robot(RobotId(1))] {
            roster.issued.push(Issued {
                holder,
                serial: roster.next_serial,
                not_after: "2027-12-21".into(),
                revoked: false,
            });
            roster.next_serial += 1;
        }
        roster.issued[0].revoked = true;
        let back = Roster::from_json(&roster.to_json()).expect("reads back");
        assert_eq!(back, roster);
        assert_eq!(back.common_names_of(&Holder::Robot(RobotId(1))), vec!["robot-1#4".to_owned()]);
        assert_eq!(back.holders(), vec![Holder::Robot(RobotId(1)), Holder::Camera(0)]);

        let mut broken = roster.to_json();
        broken["issued"][1]["serial"] = json!(99);
        assert!(Roster::from_json(&broken).unwrap_err().contains("next_serial"));
        let mut broken = roster.to_json();
        broken["issued"][0]["holder"] = json!("router-1");
        assert!(Roster::from_json(&broken).is_err());
    }
}

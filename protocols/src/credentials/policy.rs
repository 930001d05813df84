//! The access-control policy every peer of a secure swarm enforces, built from the roster, and
//! a holder's whole Zenoh configuration: mutual TLS with its certificate, and that policy.
//!
//! Zenoh applies the policy to each link by the common name of the certificate the other end
//! proved it holds: on *ingress*, what a peer may put into this session; on *egress*, what this
//! session may hand to it. Anything not allowed is refused (`default_permission: deny`), so a
//! certificate the roster does not name (revoked, or of no holder) can do nothing at all.

use serde_json::{json, Value};

use super::roster::{Holder, Roster};

/// The `access_control` section for the roster's swarm.
///
/// - Every holder may subscribe to and receive the swarm's and the simulator's keys, and engage
///   the emergency stop.
/// - Robot N may put only under `swarm/{swarm}/robot/N/**` and its simulated wheel commands,
///   and declare only its own liveliness token `swarm/{swarm}/alive/N`.
/// - Cameras may put ground truth; operators may release the emergency stop; the simulator may
///   put the keys a robot's hardware would feed (scans, wheel readings, its clock and truth).
pub fn access_control(roster: &Roster) -> Value {
    let swarm = roster.swarm.as_str();
    let everything = [format!("swarm/{swarm}/**"), format!("sim/{swarm}/**")];
    let mut rules = vec![
        rule(
            "listen",
            &["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            &["ingress", "egress"],
            &everything,
        ),
        rule("deliver", &["put", "liveliness_token"], &["egress"], &everything),
        rule("estop-engage", &["put"], &["ingress"], &[format!("swarm/{swarm}/estop/engage")]),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let members: Vec<String> = roster.current().map(|issued| issued.common_name()).collect();
    if !members.is_empty() {
        subjects.push(json!({"id": "members", "cert_common_names": members}));
        policies
            .push(json!({"id": "members", "rules": ["listen", "deliver", "estop-engage"], "subjects": ["members"]}));
    }
    let mut grant = |subject: String, names: Vec<String>, granted: Vec<Value>| {
        if names.is_empty() {
            return;
        }
        let ids: Vec<Value> = granted.iter().map(|r| r["id"].clone()).collect();
        rules.extend(granted);
        subjects.push(json!({"id": subject, "cert_common_names": names}));
        policies.push(json!({"id": subject, "rules": ids, "subjects": [subject]}));
    };
    let names = |kind: fn(&Holder) -> bool| -> Vec<String> {
        roster.current().filter(|issued| kind(&issued.holder)).map(|issued| issued.common_name()).collect()
    };
    let cameras = names(|h| matches!(h, Holder::Camera(_)));
    let operators = names(|h| matches!(h, Holder::Operator(_)));
    grant(
        "cameras".into(),
        cameras,
        vec![rule("ground-truth", &["put"], &["ingress"], &[format!("swarm/{swarm}/groundtruth/*")])],
    );
    grant(
        "operators".into(),
        operators,
        vec![rule("estop-release", &["put"], &["ingress"], &[format!("swarm/{swarm}/estop/release")])],
    );
    let sim_keys = ["clock", "truth", "robot/*/scan", "robot/*/wheels"].map(|k| format!("sim/{swarm}/{k}"));
    grant("sim".into(), roster.common_names_of(&Holder::Sim), vec![rule("sim", &["put"], &["ingress"], &sim_keys)]);
    for holder in roster.holders() {
        if let Holder::Robot(id) = holder {
            let label = holder.label();
            let own = [format!("swarm/{swarm}/robot/{id}/**"), format!("sim/{swarm}/robot/{id}/cmd")];
            let granted = vec![
                rule(&format!("{label}-put"), &["put"], &["ingress"], &own),
                rule(
                    &format!("{label}-alive"),
                    &["liveliness_token"],
                    &["ingress"],
                    &[format!("swarm/{swarm}/alive/{id}")],
                ),
            ];
            grant(label, roster.common_names_of(&holder), granted);
        }
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

fn rule(id: &str, messages: &[&str], flows: &[&str], key_exprs: &[String]) -> Value {
    json!({"id": id, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": key_exprs})
}

/// A holder's Zenoh configuration: peer mode; every link TLS 1.3 with both ends proving a
/// certificate of the swarm's CA (the same certificate to listen and to connect); links closed
/// when a certificate expires; and the roster's policy. PEM texts are embedded (base64), so the
/// file is the one thing to install on the holder's machine; it holds the private key.
pub fn zenoh_config(roster: &Roster, ca_pem: &str, certificate_pem: &str, key_pem: &str) -> Value {
    use base64::Engine as _;
    let b64 = |text: &str| base64::engine::general_purpose::STANDARD.encode(text.as_bytes());
    json!({
        "mode": "peer",
        "transport": {"link": {"tls": {
            "root_ca_certificate_base64": b64(ca_pem),
            "listen_certificate_base64": b64(certificate_pem),
            "listen_private_key_base64": b64(key_pem),
            "connect_certificate_base64": b64(certificate_pem),
            "connect_private_key_base64": b64(key_pem),
            "enable_mtls": true,
            // Peers are found by address (gossip, DHCP); who they are is their certificate's
            // name, which the policy checks on every message.
            "verify_name_on_connect": false,
            "close_link_on_expiration": true,
        }}},
        "access_control": access_control(roster),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::credentials::roster::Issued;
    use crate::keys::SwarmName;
    use crate::types::RobotId;

    fn roster(holders: &[Holder]) -> Roster {
        let mut roster = Roster::new(SwarmName::new("lab").expect("valid"));
        for holder in holders {
            let serial = roster.next_serial;
            roster.issued.push(Issued {
                holder: holder.clone(),
                serial,
                not_after: "2027-12-21".into(),
                revoked: false,
            });
            roster.next_serial += 1;
        }
        roster
    }

    fn granted<'a>(policy: &'a Value, subject: &str) -> Vec<&'a Value> {
        let rule_ids: Vec<&Value> = policy["policies"]
            .as_array()
            .expect("policies")
            .iter()
            .filter(|p| p["subjects"].as_array().expect("subjects").iter().any(|s| s == subject))
            .flat_map(|p| p["rules"].as_array().expect("rules"))
            .collect();
        policy["rules"].as_array().expect("rules").iter().filter(|r| rule_ids.contains(&&r["id"])).collect()
    }

    fn ingress_puts(policy: &Value, subject: &str) -> Vec<String> {
        granted(policy, subject)
            .into_iter()
            .filter(|r| r["messages"].as_array().expect("messages").iter().any(|m| m == "put"))
            .filter(|r| r["flows"].as_array().expect("flows").iter().any(|f| f == "ingress"))
            .flat_map(|r| r["key_exprs"].as_array().expect("keys").iter().map(|k| k.as_str().expect("text").to_owned()))
            .collect()
    }

    #[test]
    fn each_holder_may_put_only_its_own_keys() {
        let holders = [
            Holder::Robot(RobotId(1)),
            Holder::Robot(RobotId(2)),
            Holder::Camera(0),
            Holder::Operator("alice".into()),
            Holder::Sim,
        ];
        let policy = access_control(&roster(&holders));
        assert_eq!(policy["default_permission"], "deny");
        assert_eq!(ingress_puts(&policy, "robot-2"), ["swarm/lab/robot/2/**", "sim/lab/robot/2/cmd"]);
        assert_eq!(ingress_puts(&policy, "cameras"), ["swarm/lab/groundtruth/*"]);
        assert_eq!(ingress_puts(&policy, "operators"), ["swarm/lab/estop/release"]);
        assert_eq!(ingress_puts(&policy, "members"), ["swarm/lab/estop/engage"]);
        let sim = ingress_puts(&policy, "sim");
        assert!(sim.iter().all(|k| k.starts_with("sim/lab/") && !k.ends_with("/cmd")), "{sim:?}");
        // Robot 2's own liveliness token, and only it.
        let alive: Vec<&Value> = granted(&policy, "robot-2")
            .into_iter()
            .filter(|r| r["messages"].as_array().expect("messages").iter().any(|m| m == "liveliness_token"))
            .collect();
        assert_eq!(alive.len(), 1);
        assert_eq!(alive[0]["key_exprs"], json!(["swarm/lab/alive/2"]));
        // The subjects name certificates exactly: nothing is a wildcard.
        for subject in policy["subjects"].as_array().expect("subjects") {
            assert!(!subject["cert_common_names"].as_array().expect("names").is_empty(), "{subject}");
        }
    }

    #[test]
    fn a_revoked_certificate_is_named_nowhere() {
        let mut roster = roster(&[Holder::Robot(RobotId(3)), Holder::Robot(RobotId(3)), Holder::Camera(0)]);
        roster.issued[0].revoked = true;
        let text = access_control(&roster).to_string();
        assert!(!text.contains("robot-3#2"), "{text}");
        assert!(text.contains("robot-3#3"), "{text}");
        roster.issued[1].revoked = true;
        let policy = access_control(&roster);
        assert!(granted(&policy, "robot-3").is_empty());
        assert!(!policy.to_string().contains("robot-3#"), "{policy}");
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn zenoh_accepts_the_configuration() {
        let roster =
            roster(&[Holder::Robot(RobotId(1)), Holder::Camera(0), Holder::Operator("bob".into()), Holder::Sim]);
        let text = zenoh_config(&roster, "CA", "CERT", "KEY").to_string();
        let config = zenoh::Config::from_json5(&text).expect("zenoh reads it");
        assert_eq!(config.get_json("access_control/enabled").expect("set"), "true");
        assert_eq!(config.get_json("transport/link/tls/enable_mtls").expect("set"), "true");
        // An empty roster still gives a policy Zenoh reads (that refuses everyone).
        let empty = Roster::new(SwarmName::new("lab").expect("valid"));
        zenoh::Config::from_json5(&zenoh_config(&empty, "CA", "CERT", "KEY").to_string()).expect("zenoh reads it");
    }
}

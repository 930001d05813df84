//! The Zenoh implementation of `Bus`: peer mode by default, endpoints, multicast scouting and
//! the transport lease configurable, or a whole Zenoh JSON5 file passed through for router or
//! client deployments.

use std::path::PathBuf;

use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber as ZSubscriber;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

use super::{Bus, BusError, Liveliness, LivelinessWatcher, Sample, Subscriber};

/// Zenoh's own default link lease, in milliseconds.
pub const ZENOH_DEFAULT_LEASE_MS: u64 = 10_000;

/// How long a secure session gives one attempt to open a link, in milliseconds (Zenoh's
/// default is 10 s). A QUIC connect to a peer that has gone gets no refusal (UDP has no reset),
/// so Zenoh's reconnection to it runs the whole open timeout, and closing the session waits for
/// that attempt; Zenoh also gives up a close after 10 s, so a process stopping right after a
/// peer left failed its close. Five seconds keeps a close within half of Zenoh's limit and still
/// covers a mutual TLS handshake whose first packets are lost (QUIC retransmits after about
/// 1 s, then 2 s); a failed attempt is retried.
pub const SECURE_OPEN_TIMEOUT_MS: u64 = 5_000;

/// How to open a Zenoh session.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ZenohConfig {
    /// A Zenoh JSON5 configuration file to start from (router or client deployments, TLS…).
    /// The fields below, where set, override it.
    pub config_file: Option<PathBuf>,
    /// `peer`, `client` or `router`; peer when neither this nor the file says otherwise.
    pub mode: Option<String>,
    /// Endpoints to listen on, such as `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Multicast scouting on or off; left as the file (or Zenoh) says when `None`.
    pub multicast_scouting: Option<bool>,
    /// The link lease in milliseconds: how long a silent peer (frozen, or off the network
    /// without closing its sockets) stays "alive". Zenoh's default is 10 s.
    pub lease_ms: Option<u64>,
    /// A holder's folder from `swarm-ctl keys issue`: the session then starts from its
    /// `zenoh.json5` and is refused unless every link is mutual TLS under an access-control
    /// policy that denies by default, and every endpoint is `quic/` (see [`SECURE_PREFIX`]).
    /// A link's open then times out after [`SECURE_OPEN_TIMEOUT_MS`].
    pub keys: Option<PathBuf>,
}

impl ZenohConfig {
    /// A peer on loopback that listens on `listen` and connects to `connect`, with multicast
    /// scouting off: the set-up of the multi-process tests.
    pub fn loopback(listen: &[String], connect: &[String]) -> Self {
        ZenohConfig {
            listen: listen.to_vec(),
            connect: connect.to_vec(),
            multicast_scouting: Some(false),
            ..Self::default()
        }
    }

    fn to_zenoh(&self) -> Result<zenoh::Config, BusError> {
        let file = match (&self.config_file, &self.keys) {
            (Some(_), Some(_)) => {
                return Err(BusError::Config("--keys and --zenoh-config both give a Zenoh config: pass one".into()))
            }
            (Some(path), None) => Some(path.clone()),
            (None, Some(keys)) => Some(keys.join("zenoh.json5")),
            (None, None) => None,
        };
        let mut config = match &file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|err| BusError::Config(format!("cannot load Zenoh config {}: {err}", path.display())))?,
            None => {
                let mut config = zenoh::Config::default();
                insert(&mut config, "mode", &quote("peer"))?;
                config
            }
        };
        if let Some(mode) = &self.mode {
            insert(&mut config, "mode", &quote(mode))?;
        }
        if !self.listen.is_empty() {
            insert(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            insert(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        if let Some(enabled) = self.multicast_scouting {
            insert(&mut config, "scouting/multicast/enabled", if enabled { "true" } else { "false" })?;
        }
        if let Some(lease_ms) = self.lease_ms {
            insert(&mut config, "transport/link/tx/lease", &lease_ms.to_string())?;
        }
        if let Some(keys) = &self.keys {
            // Zenoh's peers listen on tcp/[::]:0 unless told otherwise, and their peers would
            // find that plain listener by gossip: a secure session without TLS listeners of its
            // own listens on nothing.
            if self.listen.is_empty()
                && !endpoints_in(config.get_json("listen/endpoints").ok()).iter().all(|e| e.starts_with(SECURE_PREFIX))
            {
                insert(&mut config, "listen/endpoints", "[]")?;
            }
            insert(&mut config, "transport/unicast/open_timeout", &SECURE_OPEN_TIMEOUT_MS.to_string())?;
            self.check_secure(&config, keys)?;
        }
        Ok(config)
    }

    /// Refuses a secure session that would not be one: a plain endpoint, TLS without client
    /// certificates, or no policy that denies what it does not allow.
    fn check_secure(&self, config: &zenoh::Config, keys: &std::path::Path) -> Result<(), BusError> {
        let configured = ["listen/endpoints", "connect/endpoints"].map(|key| endpoints_in(config.get_json(key).ok()));
        let endpoints = || configured.iter().flatten();
        let tls: Vec<&String> = endpoints().filter(|e| e.starts_with("tls/")).collect();
        if !tls.is_empty() {
            return Err(BusError::Config(format!(
                "with --keys every endpoint must be quic/…, not tls/… ({tls:?}): Zenoh 1.10's TLS link reads and writes one rustls connection from two tasks at once, which crashes a process now and then (eclipse-zenoh/zenoh#2557); QUIC carries the same mutual TLS 1.3 and certificates"
            )));
        }
        let plain: Vec<&String> = endpoints().filter(|e| !e.starts_with(SECURE_PREFIX)).collect();
        if !plain.is_empty() {
            return Err(BusError::Config(format!(
                "with --keys every endpoint must be quic/…; these are not: {plain:?}"
            )));
        }
        let file = keys.join("zenoh.json5");
        let expect = |key: &str, want: &str| -> Result<(), BusError> {
            match config.get_json(key) {
                Ok(value) if value == want => Ok(()),
                found => Err(BusError::Config(format!(
                    "{}: {key} must be {want} for a secure session (found {}); re-issue it with swarm-ctl keys",
                    file.display(),
                    found.map_or("nothing".into(), |v| v)
                ))),
            }
        };
        expect("transport/link/tls/enable_mtls", "true")?;
        expect("access_control/enabled", "true")?;
        expect("access_control/default_permission", "\"deny\"")
    }
}

/// The endpoint prefix of a secure session's links. QUIC: mutual TLS 1.3 with the swarm's
/// certificates, its sending and receiving streams separate objects. Zenoh 1.10's `tls/` link
/// shares one rustls connection between its reading and writing tasks without a lock, a data
/// race that kills a process now and then (eclipse-zenoh/zenoh#2557, seen here as SIGILL in
/// Zenoh's `tx-0` thread); it is refused until Zenoh fixes it.
pub const SECURE_PREFIX: &str = "quic/";

/// Every endpoint string in a Zenoh `listen/endpoints` or `connect/endpoints` value (a list, or
/// one list per mode).
fn endpoints_in(json: Option<String>) -> Vec<String> {
    fn walk(value: &serde_json::Value, out: &mut Vec<String>) {
        match value {
            serde_json::Value::String(text) => out.push(text.clone()),
            serde_json::Value::Array(items) => items.iter().for_each(|v| walk(v, out)),
            serde_json::Value::Object(map) => map.values().for_each(|v| walk(v, out)),
            _ => {}
        }
    }
    let mut out = Vec::new();
    if let Some(value) = json.and_then(|text| serde_json::from_str(&text).ok()) {
        walk(&value, &mut out);
    }
    out
}

fn quote(text: &str) -> String {
    serde_json::Value::from(text).to_string()
}

fn json_list(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), BusError> {
    config.insert_json5(key, value).map_err(|err| BusError::Config(format!("cannot set {key} = {value}: {err}")))
}

fn transport(operation: &'static str, key: &str, err: impl std::fmt::Display) -> BusError {
    BusError::Transport { operation, key: key.to_owned(), detail: err.to_string() }
}

/// A bus over one Zenoh session.
#[derive(Clone)]
pub struct ZenohBus {
    session: zenoh::Session,
}

impl ZenohBus {
    /// Opens a session.
    pub async fn open(config: &ZenohConfig) -> Result<Self, BusError> {
        let zenoh_config = config.to_zenoh()?;
        let session = zenoh::open(zenoh_config).await.map_err(|err| BusError::Transport {
            operation: "open session",
            key: format!("listen {:?} connect {:?}", config.listen, config.connect),
            detail: err.to_string(),
        })?;
        // Zenoh waits a moment at open for the peers it is told to connect to and warns when they
        // are not up yet; that is normal when processes start in any order (the logging set-up
        // hides the warning), so say it plainly instead. Zenoh keeps trying in the background.
        if !config.connect.is_empty() && session.info().peers_zid().await.next().is_none() {
            tracing::info!(connect = ?config.connect, "no peer reachable yet; Zenoh keeps connecting in the background");
        }
        Ok(Self { session })
    }

    /// The session's Zenoh id, for logs.
    pub fn id(&self) -> String {
        self.session.zid().to_string()
    }

    /// How many peers this session has a link to right now.
    pub async fn peer_count(&self) -> usize {
        self.session.info().peers_zid().await.count()
    }

    /// Closes the session, flushing what it can.
    pub async fn close(&self) -> Result<(), BusError> {
        self.session.close().await.map_err(|err| transport("close", "session", err))
    }
}

/// A Zenoh subscription. Its bounded queue blocks Zenoh's receiver when full, so a slow
/// consumer slows the publisher (congestion control Block) instead of losing samples.
pub struct ZenohSubscriber(ZSubscriber<FifoChannelHandler<zenoh::sample::Sample>>);

impl Subscriber for ZenohSubscriber {
    async fn recv(&mut self) -> Option<Sample> {
        let sample = self.0.recv_async().await.ok()?;
        Some(Sample { key: sample.key_expr().as_str().to_owned(), payload: sample.payload().to_bytes().into_owned() })
    }
}

/// A Zenoh liveliness watch.
pub struct ZenohWatcher(ZSubscriber<FifoChannelHandler<zenoh::sample::Sample>>);

impl LivelinessWatcher for ZenohWatcher {
    async fn recv(&mut self) -> Option<Liveliness> {
        let sample = self.0.recv_async().await.ok()?;
        let key = sample.key_expr().as_str().to_owned();
        Some(match sample.kind() {
            SampleKind::Put => Liveliness::Alive(key),
            SampleKind::Delete => Liveliness::Gone(key),
        })
    }
}

impl Bus for ZenohBus {
    type Subscriber = ZenohSubscriber;
    type Token = LivelinessToken;
    type Watcher = ZenohWatcher;

    async fn publish(&self, key: &str, payload: Vec<u8>) -> Result<(), BusError> {
        self.session
            .put(key, payload)
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(|err| transport("publish", key, err))
    }

    async fn subscribe(&self, key_expr: &str) -> Result<ZenohSubscriber, BusError> {
        let subscriber = self
            .session
            .declare_subscriber(key_expr.to_owned())
            .await
            .map_err(|err| transport("subscribe", key_expr, err))?;
        Ok(ZenohSubscriber(subscriber))
    }

    async fn declare_liveliness(&self, key: &str) -> Result<LivelinessToken, BusError> {
        self.session
            .liveliness()
            .declare_token(key.to_owned())
            .await
            .map_err(|err| transport("declare liveliness token", key, err))
    }

    async fn watch_liveliness(&self, key_expr: &str) -> Result<ZenohWatcher, BusError> {
        let subscriber = self
            .session
            .liveliness()
            .declare_subscriber(key_expr.to_owned())
            .history(true)
            .await
            .map_err(|err| transport("watch liveliness", key_expr, err))?;
        Ok(ZenohWatcher(subscriber))
    }
}

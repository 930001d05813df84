//! A secure swarm's credentials (feature `credentials`): who holds which certificate (the
//! roster), the certificates themselves, signed by the swarm's own CA, and each holder's Zenoh
//! configuration (mutual TLS and the access-control policy every peer enforces).
//!
//! A holder is a robot, a camera, an operator or the simulator. Each certificate's common name
//! is the holder's label and the certificate's serial (`robot-3#2`), so a policy can admit the
//! current certificate of a robot and refuse a revoked one of the same robot.

mod authority;
mod policy;
mod roster;

pub use authority::{KeyStore, CA_DAYS};
pub use policy::{access_control, zenoh_config};
pub use roster::{Holder, Issued, Roster};

/// What can go wrong with a swarm's credentials.
#[derive(Debug, thiserror::Error)]
pub enum CredentialError {
    /// A holder named on the command line or in a roster is not one.
    #[error("{0:?} is not a holder: expected robot ID, camera [ID], operator NAME or sim")]
    BadHolder(String),
    /// Reading or writing a key store's file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// A key store's roster is not what this version writes.
    #[error("{path}: {detail}")]
    BadRoster {
        /// The roster file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        detail: String,
    },
    /// The folder has no key store (`swarm-ctl keys init` makes one).
    #[error("{0} holds no key store (no roster.json): run `swarm-ctl keys init` first")]
    NoStore(std::path::PathBuf),
    /// `init` on a folder that already holds a key store.
    #[error("{0} already holds a key store: its CA would be lost")]
    StoreExists(std::path::PathBuf),
    /// A certificate's validity must be at least a day and at most the CA's.
    #[error("--days {0}: a certificate is valid 1 to {max} days (the CA's)", max = CA_DAYS)]
    BadDays(u32),
    /// Making or signing a certificate failed.
    #[error("certificate: {0}")]
    Certificate(String),
    /// Nothing matched what was to be revoked.
    #[error("no certificate of {holder} to revoke{}", serial.map(|s| format!(" with serial {s}")).unwrap_or_default())]
    NothingToRevoke {
        /// The holder.
        holder: String,
        /// The serial asked for, if one was.
        serial: Option<u64>,
    },
}

impl From<rcgen::Error> for CredentialError {
    fn from(err: rcgen::Error) -> Self {
        CredentialError::Certificate(err.to_string())
    }
}

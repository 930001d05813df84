//! A swarm's key store on disk: its CA, the roster, and one folder per holder with its
//! certificate, its private key and its Zenoh configuration. Private files are 0600, the store
//! and the holders' folders 0700; every file is written whole (temporary file, then rename).
//!
//! ```text
//! KEYS/ca.pem  ca.key  roster.json
//! KEYS/robot-3/cert.pem  key.pem  zenoh.json5
//! ```

use std::fs;
use std::io::Write as _;
use std::os::unix::fs::{OpenOptionsExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
    SerialNumber,
};

use super::policy::zenoh_config;
use super::roster::{Holder, Issued, Roster};
use super::CredentialError;
use crate::keys::SwarmName;

/// How long the CA is valid, in days.
pub const CA_DAYS: u32 = 3650;

/// One swarm's key store.
#[derive(Debug)]
pub struct KeyStore {
    dir: PathBuf,
    roster: Roster,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CredentialError + '_ {
    move |source| CredentialError::Io { path: path.to_owned(), source }
}

/// Writes `bytes` to `path` whole, readable by its owner only when `private`.
fn write_file(path: &Path, bytes: &[u8], private: bool) -> Result<(), CredentialError> {
    let temporary = path.with_extension("partial");
    let mode = if private { 0o600 } else { 0o644 };
    let mut file = fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(mode)
        .open(&temporary)
        .map_err(io(&temporary))?;
    // The mode above applies only to a new file; a stale temporary keeps its own.
    file.set_permissions(fs::Permissions::from_mode(mode)).map_err(io(&temporary))?;
    file.write_all(bytes).and_then(|()| file.sync_all()).map_err(io(&temporary))?;
    fs::rename(&temporary, path).map_err(io(path))
}

fn make_private_dir(dir: &Path) -> Result<(), CredentialError> {
    fs::create_dir_all(dir).map_err(io(dir))?;
    fs::set_permissions(dir, fs::Permissions::from_mode(0o700)).map_err(io(dir))
}

fn read_text(path: &Path) -> Result<String, CredentialError> {
    fs::read_to_string(path).map_err(io(path))
}

/// A certificate's validity: from an hour ago (robots' clocks differ a little) for `days`, at
/// least one and at most the CA's.
fn validity(params: &mut CertificateParams, days: u32) -> Result<String, CredentialError> {
    if !(1..=CA_DAYS).contains(&days) {
        return Err(CredentialError::BadDays(days));
    }
    let now = time::OffsetDateTime::now_utc();
    params.not_before = now - time::Duration::hours(1);
    params.not_after = now.checked_add(time::Duration::days(i64::from(days))).ok_or(CredentialError::BadDays(days))?;
    let end = params.not_after.date();
    Ok(format!("{:04}-{:02}-{:02}", end.year(), u8::from(end.month()), end.day()))
}

fn to_text(value: &serde_json::Value) -> Result<String, CredentialError> {
    serde_json::to_string_pretty(value).map(|text| text + "\n").map_err(|e| CredentialError::Certificate(e.to_string()))
}

/// An X.509 serial number in minimal big-endian form.
fn serial_number(serial: u64) -> SerialNumber {
    let bytes = serial.to_be_bytes();
    let first = bytes.iter().position(|&b| b != 0).unwrap_or(bytes.len() - 1);
    SerialNumber::from_slice(&bytes[first..])
}

impl KeyStore {
    /// Makes a new store in `dir` (which must not hold one) with a fresh CA for `swarm`.
    pub fn init(dir: &Path, swarm: SwarmName) -> Result<Self, CredentialError> {
        if dir.join("roster.json").exists() || dir.join("ca.key").exists() {
            return Err(CredentialError::StoreExists(dir.to_owned()));
        }
        make_private_dir(dir)?;
        let key = KeyPair::generate()?;
        let mut params = CertificateParams::new(Vec::<String>::new())?;
        params.distinguished_name.push(DnType::CommonName, format!("swarm {swarm} CA"));
        params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        params.key_usages =
            vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
        params.serial_number = Some(serial_number(1));
        validity(&mut params, CA_DAYS)?;
        let certificate = params.self_signed(&key)?;
        write_file(&dir.join("ca.key"), key.serialize_pem().as_bytes(), true)?;
        write_file(&dir.join("ca.pem"), certificate.pem().as_bytes(), false)?;
        let store = KeyStore { dir: dir.to_owned(), roster: Roster::new(swarm) };
        store.save_roster()?;
        Ok(store)
    }

    /// Opens the store in `dir`.
    pub fn open(dir: &Path) -> Result<Self, CredentialError> {
        let path = dir.join("roster.json");
        if !path.exists() {
            return Err(CredentialError::NoStore(dir.to_owned()));
        }
        let text = read_text(&path)?;
        let bad = |detail: String| CredentialError::BadRoster { path: path.clone(), detail };
        let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let roster = Roster::from_json(&value).map_err(bad)?;
        Ok(KeyStore { dir: dir.to_owned(), roster })
    }

    /// Every certificate issued, and to whom.
    pub fn roster(&self) -> &Roster {
        &self.roster
    }

    /// The folder of `holder`'s newest certificate, key and Zenoh configuration.
    pub fn holder_dir(&self, holder: &Holder) -> PathBuf {
        self.dir.join(holder.label())
    }

    /// The CA's certificate (public).
    pub fn ca_path(&self) -> PathBuf {
        self.dir.join("ca.pem")
    }

    fn save_roster(&self) -> Result<(), CredentialError> {
        write_file(&self.dir.join("roster.json"), to_text(&self.roster.to_json())?.as_bytes(), false)
    }

    /// Issues a certificate for `holder` valid `days` days, writes its folder, and rewrites every
    /// holder's Zenoh configuration (their policy now admits the new certificate). A holder's
    /// earlier certificates stay valid until revoked: that is how a key is rotated.
    pub fn issue(&mut self, holder: Holder, days: u32) -> Result<Issued, CredentialError> {
        let ca_pem = read_text(&self.ca_path())?;
        let ca_key = KeyPair::from_pem(&read_text(&self.dir.join("ca.key"))?)?;
        let issuer = Issuer::from_ca_cert_pem(&ca_pem, ca_key)?;
        let serial = self.roster.next_serial;
        let key = KeyPair::generate()?;
        let mut params = CertificateParams::new(vec![holder.label()])?;
        params.distinguished_name.push(DnType::CommonName, holder.common_name(serial));
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // Each holder both listens (server) and connects (client).
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        params.serial_number = Some(serial_number(serial));
        let not_after = validity(&mut params, days)?;
        let certificate = params.signed_by(&key, &issuer)?;
        // The serial is spent in the roster before any file is written: a crash in between
        // leaves a name nobody holds, never two certificates with one serial.
        let issued = Issued { holder: holder.clone(), serial, not_after, revoked: false };
        self.roster.issued.push(issued.clone());
        self.roster.next_serial += 1;
        self.save_roster()?;

        let folder = self.holder_dir(&holder);
        make_private_dir(&folder)?;
        write_file(&folder.join("key.pem"), key.serialize_pem().as_bytes(), true)?;
        write_file(&folder.join("cert.pem"), certificate.pem().as_bytes(), false)?;
        self.refresh()?;
        Ok(issued)
    }

    /// Revokes `holder`'s certificates (only the one with `serial`, if given) and rewrites every
    /// holder's Zenoh configuration without them. A holder whose newest certificate is revoked
    /// loses its folder. Returns what was revoked.
    pub fn revoke(&mut self, holder: &Holder, serial: Option<u64>) -> Result<Vec<Issued>, CredentialError> {
        let mut revoked = Vec::new();
        for issued in &mut self.roster.issued {
            if &issued.holder == holder && !issued.revoked && serial.is_none_or(|s| s == issued.serial) {
                issued.revoked = true;
                revoked.push(issued.clone());
            }
        }
        if revoked.is_empty() {
            return Err(CredentialError::NothingToRevoke { holder: holder.label(), serial });
        }
        self.save_roster()?;
        if self.newest(holder).is_none_or(|newest| newest.revoked) {
            let folder = self.holder_dir(holder);
            if folder.exists() {
                fs::remove_dir_all(&folder).map_err(io(&folder))?;
            }
        }
        self.refresh()?;
        Ok(revoked)
    }

    fn newest(&self, holder: &Holder) -> Option<&Issued> {
        self.roster.issued.iter().filter(|issued| &issued.holder == holder).max_by_key(|issued| issued.serial)
    }

    /// The Zenoh configuration files of the holders whose newest certificate is current.
    pub fn configs(&self) -> Vec<PathBuf> {
        let current = |holder: &Holder| self.newest(holder).is_some_and(|newest| !newest.revoked);
        self.roster.holders().iter().filter(|h| current(h)).map(|h| self.holder_dir(h).join("zenoh.json5")).collect()
    }

    /// Rewrites the Zenoh configuration of every holder whose newest certificate is current,
    /// with the roster's policy. Returns the files written: each must reach its holder's machine.
    pub fn refresh(&self) -> Result<Vec<PathBuf>, CredentialError> {
        let ca_pem = read_text(&self.ca_path())?;
        let mut written = Vec::new();
        for holder in self.roster.holders() {
            if self.newest(&holder).is_none_or(|newest| newest.revoked) {
                continue;
            }
            let folder = self.holder_dir(&holder);
            let certificate = read_text(&folder.join("cert.pem"))?;
            let key = read_text(&folder.join("key.pem"))?;
            let config = zenoh_config(&self.roster, &ca_pem, &certificate, &key);
            let header = format!(
                "// Zenoh configuration of {holder} in swarm {}, written by `swarm-ctl keys`.\n// It holds {holder}'s private key: keep it 0600, on that machine only.\n",
                self.roster.swarm
            );
            let text = header + &to_text(&config)?;
            let path = folder.join("zenoh.json5");
            write_file(&path, text.as_bytes(), true)?;
            written.push(path);
        }
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::RobotId;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("swarm-keys-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    fn mode(path: &Path) -> u32 {
        fs::metadata(path).expect("exists").permissions().mode() & 0o777
    }

    #[test]
    fn a_store_issues_revokes_and_keeps_secrets_private() {
        let dir = scratch("store");
        let mut store = KeyStore::init(&dir, SwarmName::new("lab").expect("valid")).expect("init");
        assert!(matches!(
            KeyStore::init(&dir, SwarmName::new("lab").expect("valid")),
            Err(CredentialError::StoreExists(_))
        ));
        let robot = Holder::Robot(RobotId(3));
        let first = store.issue(robot.clone(), 30).expect("issue");
        let camera = store.issue(Holder::Camera(0), 30).expect("issue");
        assert_eq!((first.serial, camera.serial), (2, 3));
        assert_eq!(mode(&dir), 0o700);
        assert_eq!(mode(&dir.join("ca.key")), 0o600);
        for file in ["key.pem", "zenoh.json5"] {
            assert_eq!(mode(&store.holder_dir(&robot).join(file)), 0o600, "{file}");
        }
        // The camera's configuration admits the robot's certificate; once a second one is
        // issued and the first revoked, only the second.
        let camera_config = store.holder_dir(&Holder::Camera(0)).join("zenoh.json5");
        assert!(read_text(&camera_config).expect("written").contains("robot-3#2"));
        let second = store.issue(robot.clone(), 30).expect("rotate");
        store.revoke(&robot, Some(first.serial)).expect("revoke");
        let text = read_text(&camera_config).expect("rewritten");
        assert!(!text.contains("robot-3#2") && text.contains(&second.common_name()), "{text}");
        assert!(store.holder_dir(&robot).exists(), "its newest certificate is current");
        // Reopened, the store knows all of it; revoking the rest removes the folder.
        let mut store = KeyStore::open(&dir).expect("open");
        assert_eq!(store.roster().issued.len(), 3);
        store.revoke(&robot, None).expect("revoke");
        assert!(!store.holder_dir(&robot).exists());
        assert!(!read_text(&camera_config).expect("rewritten").contains("robot-3#"));
        assert!(matches!(store.revoke(&robot, None), Err(CredentialError::NothingToRevoke { .. })));
        fs::remove_dir_all(&dir).expect("clean");
    }

    #[test]
    fn a_validity_outside_the_cas_is_refused_and_changes_nothing() {
        let dir = scratch("days");
        let mut store = KeyStore::init(&dir, SwarmName::new("lab").expect("valid")).expect("init");
        for days in [0, CA_DAYS + 1, u32::MAX] {
            assert!(matches!(store.issue(Holder::Sim, days), Err(CredentialError::BadDays(d)) if d == days));
        }
        assert!(store.roster().issued.is_empty());
        assert!(!store.holder_dir(&Holder::Sim).exists());
        fs::remove_dir_all(&dir).expect("clean");
    }

    #[test]
    fn a_missing_or_broken_store_is_named() {
        let dir = scratch("missing");
        assert!(matches!(KeyStore::open(&dir), Err(CredentialError::NoStore(_))));
        make_private_dir(&dir).expect("dir");
        fs::write(dir.join("roster.json"), b"{\"swarm\":\"lab\"}").expect("write");
        let err = KeyStore::open(&dir).unwrap_err();
        assert!(err.to_string().contains("next_serial"), "{err}");
        fs::remove_dir_all(&dir).expect("clean");
    }
}

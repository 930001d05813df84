//! The task's state file: what the election needs to survive a restart (term, vote, object),
//! written atomically (a temporary file, fsync, rename, fsync of the directory) and read back
//! with a clear error for anything that is not exactly what this robot wrote.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use serde_json::{json, Map, Value};
use swarm_consensus::task::Persistent;

/// The file's name in the state directory.
pub const STATE_FILE: &str = "task-state.json";
/// The temporary file a write goes through.
const TEMPORARY: &str = "task-state.json.tmp";
/// The format's version.
const FORMAT: u64 = 1;
/// A state file is a few hundred bytes; anything larger is not one.
const MAX_BYTES: u64 = 4_096;

/// What went wrong with the state file.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// Reading, writing, syncing or renaming failed.
    #[error("{path}: {action}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// The error.
        source: io::Error,
    },
    /// Provisioning found a state file already there.
    #[error("{path} already exists: it may record a vote this robot cast, so it is not replaced (remove it by hand only on a robot whose disk is new)")]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// The file is not a state file of this robot and swarm.
    #[error("{path}: {detail}; the task does not start on a guess: restore the file, or remove it to start with the amnesia wait")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
}

/// The state file of one robot of one swarm.
#[derive(Debug, Clone)]
pub struct StateFile {
    dir: PathBuf,
    robot: u32,
    swarm: String,
}

impl StateFile {
    /// The state file of robot `robot` of `swarm` in `dir`.
    pub fn new(dir: impl Into<PathBuf>, robot: u32, swarm: &str) -> Self {
        StateFile { dir: dir.into(), robot, swarm: swarm.to_owned() }
    }

    /// Its path.
    pub fn path(&self) -> PathBuf {
        self.dir.join(STATE_FILE)
    }

    fn io<'a>(path: &'a Path, action: &'static str) -> impl FnOnce(io::Error) -> StateError + 'a {
        move |source| StateError::Io { path: path.to_owned(), action, source }
    }

    fn corrupt(&self, detail: impl Into<String>) -> StateError {
        StateError::Corrupt { path: self.path(), detail: detail.into() }
    }

    /// What the file holds: `None` when there is none (a first start, or a lost disk).
    pub fn load(&self) -> Result<Option<Persistent>, StateError> {
        let path = self.path();
        let file = match File::open(&path) {
            Ok(file) => file,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Self::io(&path, "opening")(e)),
        };
        let len = file.metadata().map_err(Self::io(&path, "reading its size"))?.len();
        if len > MAX_BYTES {
            return Err(self.corrupt(format!("{len} bytes, more than a state file's {MAX_BYTES}")));
        }
        let bytes = fs::read(&path).map_err(Self::io(&path, "reading"))?;
        let value: Value = serde_json::from_slice(&bytes).map_err(|e| self.corrupt(format!("not JSON: {e}")))?;
        let Value::Object(object) = value else { return Err(self.corrupt("not a JSON object")) };
        self.parse(&object).map(Some)
    }

    fn parse(&self, object: &Map<String, Value>) -> Result<Persistent, StateError> {
        const FIELDS: [&str; 6] = ["format", "robot", "swarm", "term", "voted_for", "object"];
        if let Some(unknown) = object.keys().find(|k| !FIELDS.contains(&k.as_str())) {
            return Err(self.corrupt(format!("unknown field `{unknown}`")));
        }
        let uint = |field: &str| -> Result<u64, StateError> {
            object
                .get(field)
                .ok_or_else(|| self.corrupt(format!("field `{field}` is missing")))?
                .as_u64()
                .ok_or_else(|| self.corrupt(format!("field `{field}` is not a whole number")))
        };
        if uint("format")? != FORMAT {
            return Err(self.corrupt(format!("format {} (this build reads {FORMAT})", uint("format")?)));
        }
        if uint("robot")? != u64::from(self.robot) {
            return Err(self.corrupt(format!("written by robot {}, this is robot {}", uint("robot")?, self.robot)));
        }
        match object.get("swarm").and_then(Value::as_str) {
            Some(swarm) if swarm == self.swarm => {}
            Some(swarm) => return Err(self.corrupt(format!("written for swarm {swarm:?}, this is {:?}", self.swarm))),
            None => return Err(self.corrupt("field `swarm` is missing or not a string")),
        }
        let term = uint("term")?;
        let voted_for = match object.get("voted_for") {
            Some(Value::Null) => None,
            Some(v) => Some(
                v.as_u64()
                    .and_then(|id| u32::try_from(id).ok())
                    .ok_or_else(|| self.corrupt("field `voted_for` is not a robot id"))?,
            ),
            None => return Err(self.corrupt("field `voted_for` is missing")),
        };
        let object_xy = match object.get("object") {
            Some(Value::Null) => None,
            Some(Value::Array(xy)) if xy.len() == 2 => {
                let x = xy[0].as_f64().filter(|v| v.is_finite());
                let y = xy[1].as_f64().filter(|v| v.is_finite());
                match (x, y) {
                    (Some(x), Some(y)) => Some([x, y]),
                    _ => return Err(self.corrupt("field `object` is not two finite numbers")),
                }
            }
            Some(_) => return Err(self.corrupt("field `object` is not [x, y] or null")),
            None => return Err(self.corrupt("field `object` is missing")),
        };
        if voted_for.is_some() && term == 0 {
            return Err(self.corrupt("a vote in term 0"));
        }
        Ok(Persistent { term, voted_for, object: object_xy })
    }

    /// Provisions a robot: writes the initial state (no term, no vote, no object) where there is
    /// no state file yet, so that its first start is told apart from a lost disk and does not
    /// wait out the amnesia wait. An existing file is an error and stays as it is.
    pub fn provision(&self) -> Result<(), StateError> {
        let path = self.path();
        if fs::symlink_metadata(&path).is_ok() {
            return Err(StateError::Exists { path });
        }
        self.store(&Persistent::default())
    }

    /// Writes `state` so that the file holds either the old state or the new one, whole,
    /// whatever happens meanwhile (power loss included), and returns once it is on disk.
    pub fn store(&self, state: &Persistent) -> Result<(), StateError> {
        let dir = &self.dir;
        fs::create_dir_all(dir).map_err(Self::io(dir, "creating the state directory"))?;
        let text = json!({
            "format": FORMAT,
            "robot": self.robot,
            "swarm": self.swarm,
            "term": state.term,
            "voted_for": state.voted_for,
            "object": state.object,
        })
        .to_string();
        let temporary = dir.join(TEMPORARY);
        let mut file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&temporary)
            .map_err(Self::io(&temporary, "creating"))?;
        file.write_all(text.as_bytes()).map_err(Self::io(&temporary, "writing"))?;
        file.sync_all().map_err(Self::io(&temporary, "syncing"))?;
        drop(file);
        let path = self.path();
        fs::rename(&temporary, &path).map_err(Self::io(&path, "renaming the new state over"))?;
        File::open(dir).and_then(|d| d.sync_all()).map_err(Self::io(dir, "syncing the state directory"))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("swarm-state-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_stored_state_loads_back_and_a_missing_one_is_none() {
        let dir = scratch("roundtrip");
        let file = StateFile::new(&dir, 2, "lab");
        assert!(file.load().expect("no file is no error").is_none());
        for state in [
            Persistent::default(),
            Persistent { term: 7, voted_for: Some(3), object: Some([0.45, -0.2]) },
            Persistent { term: 8, voted_for: None, object: Some([1.0, 2.0]) },
        ] {
            file.store(&state).expect("stored");
            assert_eq!(file.load().expect("loads"), Some(state));
        }
        assert!(!dir.join(TEMPORARY).exists(), "the temporary file was renamed");
        fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn anything_but_this_robots_state_is_a_clear_error_naming_the_file() {
        let dir = scratch("corrupt");
        fs::create_dir_all(&dir).expect("dir");
        let file = StateFile::new(&dir, 2, "lab");
        let good = r#"{"format":1,"robot":2,"swarm":"lab","term":3,"voted_for":1,"object":[0.1,0.2]}"#;
        let cases = [
            (String::new(), "not JSON"),
            (good[..40].to_owned(), "not JSON"),
            ("[1,2]".to_owned(), "not a JSON object"),
            (good.replace("\"robot\":2", "\"robot\":3"), "written by robot 3, this is robot 2"),
            (good.replace("\"lab\"", "\"other\""), "written for swarm \"other\""),
            (good.replace("\"format\":1", "\"format\":2"), "format 2"),
            (good.replace("\"term\":3", "\"term\":-3"), "`term` is not a whole number"),
            (good.replace(",\"voted_for\":1", ""), "`voted_for` is missing"),
            (good.replace("[0.1,0.2]", "[0.1]"), "`object` is not [x, y]"),
            (good.replace("\"term\":3", "\"term\":0"), "a vote in term 0"),
            (good.replace("}", ",\"extra\":1}"), "unknown field `extra`"),
            (" ".repeat(5_000), "more than a state file's"),
        ];
        for (text, expected) in cases {
            fs::write(file.path(), &text).expect("written");
            let err = file.load().expect_err(expected).to_string();
            assert!(err.contains(expected) && err.contains(STATE_FILE), "{expected}: {err}");
        }
        fs::write(file.path(), good).expect("written");
        assert_eq!(file.load().expect("the good one").map(|p| p.term), Some(3));
        fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn provisioning_writes_the_initial_state_once_and_never_over_a_file() {
        let dir = scratch("provision");
        let file = StateFile::new(&dir, 4, "lab");
        file.provision().expect("a new robot");
        assert_eq!(file.load().expect("loads"), Some(Persistent::default()));
        let voted = Persistent { term: 3, voted_for: Some(2), object: None };
        file.store(&voted).expect("stored");
        let err = file.provision().expect_err("a file is there");
        assert!(matches!(err, StateError::Exists { .. }) && err.to_string().contains(STATE_FILE), "{err}");
        assert_eq!(file.load().expect("loads"), Some(voted), "the vote is kept");
        fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_store_that_cannot_write_says_where() {
        let dir = scratch("blocked");
        fs::create_dir_all(&dir).expect("dir");
        // A directory where the temporary file should go.
        fs::create_dir_all(dir.join(TEMPORARY)).expect("blocker");
        let err = StateFile::new(&dir, 1, "lab").store(&Persistent::default()).expect_err("cannot create");
        assert!(err.to_string().contains(TEMPORARY), "{err}");
        fs::remove_dir_all(&dir).ok();
    }
}

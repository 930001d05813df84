//! The message files of a recorded run: written on a thread of their own, read back in order.
//!
//! A run's messages go to `run.mcap` (MCAP with zstd-compressed chunks: one channel per key
//! `swarm-sim serve` publishes on, each message's JSON payload byte for byte as it goes on the
//! bus, `message_encoding` `json` without a schema, as the MCAP registry allows for JSON) or, on
//! request, to JSON lines (`scans.jsonl`, `wheels.jsonl`, `truth.jsonl`, one payload per line).
//! A message's MCAP `log_time` and `publish_time` are the sim time it became available: a scan's
//! is the end of its revolution, every other message's its stamp. Readers get the messages in
//! the order they were written, which is the order the engine produced them.
//!
//! Encoding, compression and the CARMEN log's text run on a writer thread, fed through a bounded
//! queue, so the simulation on the calling thread does not wait for them.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread::JoinHandle;

use swarm_protocols::{decode_on_key, Received, SimMessage, SwarmName, Topic, PROTOCOL_VERSION};

use crate::engine::Output;
use crate::logs::carmen::LaserRecord;

/// The MCAP file of a run.
pub const MCAP_FILE: &str = "run.mcap";
/// The MCAP file while it is written: renamed to [`MCAP_FILE`] once its summary is written, so
/// a recording that failed or was interrupted leaves no `run.mcap` for a reader to trust.
pub const MCAP_PARTIAL_FILE: &str = "run.mcap.partial";
/// The JSON-lines files of a run, by message family.
pub const JSONL_FILES: [&str; 3] = ["scans.jsonl", "wheels.jsonl", "truth.jsonl"];

/// How a run's messages are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Format {
    /// `run.mcap`: MCAP, zstd chunks, one channel per key.
    #[default]
    Mcap,
    /// `scans.jsonl`, `wheels.jsonl`, `truth.jsonl`: one JSON payload per line.
    Jsonl,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Mcap => "mcap",
            Format::Jsonl => "jsonl",
        })
    }
}

/// Why writing or reading a run's messages failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP library refused a record, or the file is not valid MCAP.
    #[error("{path}: {source}")]
    Mcap {
        /// The file.
        path: String,
        /// The cause.
        source: mcap::McapError,
    },
    /// A message the engine produced does not encode (a bug: it would not go on the bus).
    #[error("encoding a {kind} message: {source}")]
    Encode {
        /// Its kind.
        kind: &'static str,
        /// The cause.
        source: swarm_protocols::EncodeError,
    },
    /// A stored message is not a valid message for its key.
    #[error("{path}: message {index} (on {key}): {reason}")]
    BadMessage {
        /// The file.
        path: String,
        /// 1-based position in the file (the line, for JSON lines).
        index: usize,
        /// Its key (the JSON-lines file name for JSON lines).
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// The folder holds neither form of a run's messages.
    #[error("{dir} holds no recorded messages: neither {MCAP_FILE} nor scans.jsonl, wheels.jsonl and truth.jsonl")]
    NoMessages {
        /// The folder.
        dir: String,
    },
    /// The writer thread stopped without saying why (it panicked).
    #[error("the recording's writer thread stopped unexpectedly")]
    WriterLost,
}

/// What the writer thread is asked to do, in order.
enum Job {
    Message(Output),
    ClfLine(ClfLine),
    Finish,
}

/// A CARMEN record to write with the accuracy and host name of the log's format.
struct ClfLine {
    record: LaserRecord,
    accuracy_m: f64,
    hostname: &'static str,
}

/// Jobs queued before the simulation waits for the writer: about a second of sim time.
const QUEUE_DEPTH: usize = 256;

/// The writer of a run's message files and its CARMEN log, on a thread of its own.
pub struct RunWriter {
    jobs: Option<SyncSender<Job>>,
    thread: Option<JoinHandle<Result<(), RecordingError>>>,
}

impl RunWriter {
    /// Creates the message files in `dir` (as `format` stores them; the other form's files, from
    /// an earlier recording, are removed so that no reader takes them for this run's) and `clf`
    /// with its header lines, and starts the writer thread. Topics are `swarm`'s keys.
    pub fn create(
        dir: &Path,
        format: Format,
        swarm: &SwarmName,
        clf: &Path,
        clf_header: &[String],
    ) -> Result<Self, RecordingError> {
        // An earlier recording's run.mcap goes in either form: this one's is written under
        // another name until it is complete.
        let stale: &[&str] = match format {
            Format::Mcap => &[JSONL_FILES[0], JSONL_FILES[1], JSONL_FILES[2], MCAP_FILE],
            Format::Jsonl => &[MCAP_FILE],
        };
        for name in stale {
            remove_if_present(&dir.join(name))?;
        }
        let messages = MessageFiles::create(dir, format, swarm)?;
        let mut clf = LineFile::create(clf)?;
        for line in clf_header {
            clf.line(line.as_bytes())?;
        }
        let (jobs, queue) = sync_channel(QUEUE_DEPTH);
        let thread = std::thread::Builder::new()
            .name("record-writer".to_owned())
            .spawn(move || write_jobs(&queue, messages, &mut clf))
            .map_err(|source| RecordingError::Io { path: dir.display().to_string(), source })?;
        Ok(Self { jobs: Some(jobs), thread: Some(thread) })
    }

    /// Queues one engine output for its file.
    pub fn message(&mut self, output: Output) -> Result<(), RecordingError> {
        self.send(Job::Message(output))
    }

    /// Queues one CARMEN `ROBOTLASER1` line.
    pub fn clf_line(
        &mut self,
        record: LaserRecord,
        accuracy_m: f64,
        hostname: &'static str,
    ) -> Result<(), RecordingError> {
        self.send(Job::ClfLine(ClfLine { record, accuracy_m, hostname }))
    }

    /// Writes what is queued, closes the files and waits for the thread.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.send(Job::Finish)?;
        self.join()
    }

    fn send(&mut self, job: Job) -> Result<(), RecordingError> {
        let sent = self.jobs.as_ref().is_some_and(|jobs| jobs.send(job).is_ok());
        if sent {
            Ok(())
        } else {
            // The thread has stopped: its result says why.
            self.join().and(Err(RecordingError::WriterLost))
        }
    }

    fn join(&mut self) -> Result<(), RecordingError> {
        self.jobs = None;
        match self.thread.take() {
            Some(thread) => thread.join().map_err(|_| RecordingError::WriterLost)?,
            None => Err(RecordingError::WriterLost),
        }
    }
}

impl Drop for RunWriter {
    fn drop(&mut self) {
        // Unfinished (an error elsewhere): stop the thread. JSON lines keep what was written;
        // an MCAP file stays under its partial name.
        self.jobs = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn write_jobs(queue: &Receiver<Job>, mut messages: MessageFiles, clf: &mut LineFile) -> Result<(), RecordingError> {
    while let Ok(job) = queue.recv() {
        match job {
            Job::Message(output) => messages.write(output)?,
            Job::ClfLine(line) => clf.line(line.record.to_robotlaser1(line.accuracy_m, line.hostname).as_bytes())?,
            Job::Finish => {
                messages.finish()?;
                return clf.finish();
            }
        }
    }
    // The sender went away without finishing: leave the files as they are (an MCAP file under
    // its partial name).
    Ok(())
}

/// Removes `path` if it exists.
pub(crate) fn remove_if_present(path: &Path) -> Result<(), RecordingError> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_error(path, e)),
        _ => Ok(()),
    }
}

/// A buffered text file written line by line.
pub(crate) struct LineFile {
    path: PathBuf,
    writer: BufWriter<File>,
}

impl LineFile {
    /// Creates (or empties) the file.
    pub(crate) fn create(path: &Path) -> Result<Self, RecordingError> {
        let file = File::create(path).map_err(|source| io_error(path, source))?;
        Ok(Self { path: path.to_owned(), writer: BufWriter::new(file) })
    }

    /// Writes `bytes` and a newline.
    pub(crate) fn line(&mut self, bytes: &[u8]) -> Result<(), RecordingError> {
        self.writer
            .write_all(bytes)
            .and_then(|()| self.writer.write_all(b"\n"))
            .map_err(|source| io_error(&self.path, source))
    }

    /// Flushes what is buffered.
    pub(crate) fn finish(&mut self) -> Result<(), RecordingError> {
        self.writer.flush().map_err(|source| io_error(&self.path, source))
    }
}

fn io_error(path: &Path, source: std::io::Error) -> RecordingError {
    RecordingError::Io { path: path.display().to_string(), source }
}

enum MessageFiles {
    Mcap(Box<McapFile>),
    Jsonl { scans: LineFile, wheels: LineFile, truth: LineFile },
}

impl MessageFiles {
    fn create(dir: &Path, format: Format, swarm: &SwarmName) -> Result<Self, RecordingError> {
        match format {
            Format::Mcap => Ok(Self::Mcap(Box::new(McapFile::create(dir, swarm.clone())?))),
            Format::Jsonl => {
                let [scans, wheels, truth] = JSONL_FILES.map(|name| dir.join(name));
                Ok(Self::Jsonl {
                    scans: LineFile::create(&scans)?,
                    wheels: LineFile::create(&wheels)?,
                    truth: LineFile::create(&truth)?,
                })
            }
        }
    }

    fn write(&mut self, output: Output) -> Result<(), RecordingError> {
        let topic = output.topic();
        let available = match &output {
            Output::Scan(scan) => scan.last_point_stamp().as_nanos(),
            other => other.stamp().as_nanos(),
        };
        let message = SimMessage::from(output);
        let kind = message.kind();
        let bytes = message.encode().map_err(|source| RecordingError::Encode { kind, source })?;
        match self {
            Self::Mcap(file) => file.write(topic, kind, available, &bytes),
            Self::Jsonl { scans, wheels, truth } => match topic {
                Topic::SimScan(_) => scans.line(&bytes),
                Topic::SimWheels(_) => wheels.line(&bytes),
                // The engine's outputs are scans, wheel readings, true poses and the clock;
                // the clock is not recorded.
                Topic::SimTruth => truth.line(&bytes),
                _ => Ok(()),
            },
        }
    }

    fn finish(self) -> Result<(), RecordingError> {
        match self {
            Self::Mcap(file) => file.finish(),
            Self::Jsonl { mut scans, mut wheels, mut truth } => {
                scans.finish()?;
                wheels.finish()?;
                truth.finish()
            }
        }
    }
}

struct McapFile {
    /// Where it is written, and where it goes once complete.
    path: PathBuf,
    done: PathBuf,
    swarm: SwarmName,
    writer: mcap::Writer<BufWriter<File>>,
    /// Channel id and the next sequence number of each key written so far.
    channels: HashMap<Topic, (u16, u32)>,
}

impl McapFile {
    fn create(dir: &Path, swarm: SwarmName) -> Result<Self, RecordingError> {
        let (path, done) = (dir.join(MCAP_PARTIAL_FILE), dir.join(MCAP_FILE));
        let file = File::create(&path).map_err(|source| io_error(&path, source))?;
        // zstd at level 1 on this thread alone: the scans' base64 repeats from one revolution to
        // the next at shifting offsets, which lz4 barely finds and zstd's entropy coding does.
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0)
            .profile("")
            .library(concat!("swarm-sim ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|source| RecordingError::Mcap { path: path.display().to_string(), source })?;
        Ok(Self { path, done, swarm, writer, channels: HashMap::new() })
    }

    fn mcap_error(&self, source: mcap::McapError) -> RecordingError {
        RecordingError::Mcap { path: self.path.display().to_string(), source }
    }

    fn write(&mut self, topic: Topic, kind: &str, log_time: u64, bytes: &[u8]) -> Result<(), RecordingError> {
        if matches!(topic, Topic::SimClock) {
            return Ok(());
        }
        let (channel_id, sequence) = match self.channels.get(&topic) {
            Some(&entry) => entry,
            None => {
                let metadata = BTreeMap::from([
                    ("kind".to_owned(), kind.to_owned()),
                    ("protocol_version".to_owned(), PROTOCOL_VERSION.to_string()),
                ]);
                let id = self
                    .writer
                    .add_channel(0, &topic.key(&self.swarm), "json", &metadata)
                    .map_err(|e| self.mcap_error(e))?;
                (id, 0)
            }
        };
        self.channels.insert(topic, (channel_id, sequence.wrapping_add(1)));
        let header = mcap::records::MessageHeader { channel_id, sequence, log_time, publish_time: log_time };
        self.writer.write_to_known_channel(&header, bytes).map_err(|e| self.mcap_error(e))
    }

    fn finish(self) -> Result<(), RecordingError> {
        let Self { path, done, mut writer, .. } = self;
        writer.finish().map_err(|source| RecordingError::Mcap { path: path.display().to_string(), source })?;
        writer.into_inner().flush().map_err(|source| io_error(&path, source))?;
        std::fs::rename(&path, &done).map_err(|source| io_error(&done, source))
    }
}

/// Whether `dir` holds a run's messages as MCAP (else JSON lines are looked for).
pub fn stored_format(dir: &Path) -> Result<Format, RecordingError> {
    if dir.join(MCAP_FILE).is_file() {
        Ok(Format::Mcap)
    } else if JSONL_FILES.iter().all(|name| dir.join(name).is_file()) {
        Ok(Format::Jsonl)
    } else {
        Err(RecordingError::NoMessages { dir: dir.display().to_string() })
    }
}

/// Every recorded message of the run in `dir`, in the order written: from `run.mcap` if there
/// is one, else from the JSON-lines files (scans, then wheel readings, then true poses). Each
/// MCAP message is checked against its key (kind and robot id) as a subscriber would.
pub fn read_messages(dir: &Path) -> Result<Vec<SimMessage>, RecordingError> {
    match stored_format(dir)? {
        Format::Mcap => read_mcap(&dir.join(MCAP_FILE)),
        Format::Jsonl => {
            let mut all = Vec::new();
            for name in JSONL_FILES {
                all.extend(read_jsonl(&dir.join(name))?);
            }
            Ok(all)
        }
    }
}

fn read_mcap(path: &Path) -> Result<Vec<SimMessage>, RecordingError> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| io_error(path, source))?;
    let stream = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::ValidateChunkCrcs.into())
        .map_err(|source| RecordingError::Mcap { path: shown.clone(), source })?;
    let mut swarm: Option<SwarmName> = None;
    let mut out = Vec::new();
    for (i, message) in stream.enumerate() {
        let message = message.map_err(|source| RecordingError::Mcap { path: shown.clone(), source })?;
        let key = &message.channel.topic;
        let bad =
            |reason: String| RecordingError::BadMessage { path: shown.clone(), index: i + 1, key: key.clone(), reason };
        if message.channel.message_encoding != "json" {
            return Err(bad(format!("message encoding {:?}, not json", message.channel.message_encoding)));
        }
        // Every key names the swarm second (`sim/{swarm}/…`); one recording holds one swarm.
        let named = key.split('/').nth(1).unwrap_or_default();
        let swarm = match &swarm {
            Some(s) => s,
            None => swarm.insert(SwarmName::new(named).map_err(|e| bad(e.to_string()))?),
        };
        if swarm.as_str() != named {
            return Err(bad(format!("a second swarm {named:?} in a recording of {:?}", swarm.as_str())));
        }
        match decode_on_key(swarm, key, &message.data) {
            Ok((_, Received::Sim(m))) => out.push(m),
            Ok((_, Received::Swarm(_))) => return Err(bad("a swarm message among the simulator's".to_owned())),
            Err(e) => return Err(bad(e.to_string())),
        }
    }
    Ok(out)
}

fn read_jsonl(path: &Path) -> Result<Vec<SimMessage>, RecordingError> {
    let shown = path.display().to_string();
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let text = std::fs::read_to_string(path).map_err(|source| io_error(path, source))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            SimMessage::decode(l.as_bytes()).map_err(|e| RecordingError::BadMessage {
                path: shown.clone(),
                index: i + 1,
                key: name.clone(),
                reason: e.to_string(),
            })
        })
        .collect()
}

//! Recordings of a run's bus traffic: every message of every topic, in one file.
//!
//! The only module that knows the codec (bincode 2.0.1 over serde, so it can be swapped here
//! alone). Layout:
//!
//! ```text
//! b"PADSREC\n"          8 bytes: what the file is
//! version               u32 little-endian: RECORDING_VERSION (checked before anything else)
//! entry 0 … entry n     each framed: length (u32 LE), CRC-32 of the payload (u32 LE), payload
//!   entry 0             the Header: the launch file (path and text), the epoch, the topics and
//!                       the message type name of each (padstream/GyroSample/v1 …)
//!   Entry::Message …    topic index + message, in the order the recorder received them
//!   Entry::Footer       per-topic message counts and the SHA-256 of every byte before the
//!                       footer's frame: a file without it was cut off
//! ```
//!
//! Recordings come from elsewhere and are untrusted: a wrong magic, another format version, a
//! topic whose message type changed, an entry over 1 MiB, a damaged entry (its checksum), a
//! message on the wrong topic, a missing or disagreeing footer, entries reordered or spliced
//! in from another recording (the digest) are each refused with a sentence naming the entry
//! and its byte offset.

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use padstream_messages::topics::{FilterName, Stream, Topic};
use padstream_messages::wire::{self, type_name};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The first bytes of a recording.
pub const MAGIC: &[u8; 8] = b"PADSREC\n";
/// The format version this build writes and reads (2: framed entries with checksums, the
/// digest in the footer).
pub const RECORDING_VERSION: u32 = 2;
/// The largest entry a reader accepts (a spliced chunk is ~14 kB).
const ENTRY_LIMIT: usize = 1 << 20;
/// Bytes of an entry's frame before its payload: length and CRC-32.
const FRAME_HEAD: usize = 8;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<ENTRY_LIMIT>()
}

/// Why a recording cannot be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file could not be opened, read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// Not a padstream recording.
    #[error("{file}: not a padstream recording (it does not begin with `PADSREC`)")]
    NotARecording {
        /// The file.
        file: PathBuf,
    },
    /// Written in another format version.
    #[error(
        "{file}: recording format version {found}; this padstream reads version {RECORDING_VERSION}"
    )]
    Version {
        /// The file.
        file: PathBuf,
        /// The version in the file.
        found: u32,
    },
    /// A topic's message type is not this build's.
    #[error(
        "{file}: topic `{topic}` was recorded as `{recorded}`; this padstream's type is `{current}`"
    )]
    MessageType {
        /// The file.
        file: PathBuf,
        /// The topic.
        topic: String,
        /// The recorded type name.
        recorded: String,
        /// This build's.
        current: String,
    },
    /// An entry that is damaged, cannot be decoded, or does not fit the header.
    #[error("{file}: entry {entry} at byte {offset}: {reason}")]
    Corrupt {
        /// The file.
        file: PathBuf,
        /// Index of the entry (0 = the header).
        entry: u64,
        /// Byte offset of the entry's frame in the file.
        offset: u64,
        /// What is wrong, as a sentence.
        reason: String,
    },
}

/// A sentence for a payload that passed its checksum and still does not decode: a writer of
/// another build, or a bug (bincode's own messages are Debug dumps).
fn undecodable(e: &bincode::error::DecodeError) -> String {
    use bincode::error::DecodeError as D;
    let why = match e {
        D::UnexpectedEnd { .. } => "it ends before its last field".to_string(),
        D::LimitExceeded => "it declares more than the 1 MiB an entry may hold".to_string(),
        D::UnexpectedVariant { found, .. } => {
            format!("it names variant {found}, which no type here has")
        }
        D::Utf8 { .. } => "a text field is not UTF-8".to_string(),
        D::InvalidBooleanValue(v) => format!("a boolean field holds {v}"),
        D::OutsideUsizeRange(v) => format!("a length of {v} does not fit this machine"),
        other => format!("the codec says {other}"),
    };
    format!("its bytes do not decode as a recording entry: {why}")
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// `gyro`.
    Gyro(wire::GyroSample),
    /// `star`.
    Star(wire::StarFrame),
    /// `*/watermark`.
    Watermark(wire::Watermark),
    /// `*/end`.
    End(wire::EndOfStream),
    /// `attitude/ekf`.
    Estimate(wire::AttitudeEstimate),
    /// `gap`.
    Gap(wire::GapEvent),
    /// `attitude/splice`.
    Chunk(Box<wire::SplicedChunk>),
}

impl Message {
    /// The type name the message has on the bus.
    pub fn type_name(&self) -> &'static str {
        match self {
            Message::Gyro(_) => type_name::<wire::GyroSample>(),
            Message::Star(_) => type_name::<wire::StarFrame>(),
            Message::Watermark(_) => type_name::<wire::Watermark>(),
            Message::End(_) => type_name::<wire::EndOfStream>(),
            Message::Estimate(_) => type_name::<wire::AttitudeEstimate>(),
            Message::Gap(_) => type_name::<wire::GapEvent>(),
            Message::Chunk(_) => type_name::<wire::SplicedChunk>(),
        }
    }
}

/// The topics a recorder subscribes to, with the message type of each: the sensor streams,
/// every filter's (`filters`), the smoother's in runs with one (`smoothed`), the splice topics
/// in runs that splice.
pub fn recorded_topics(
    splices: bool,
    smoothed: bool,
    filters: &[FilterName],
) -> Vec<(Topic, &'static str)> {
    let mut t = vec![
        (Topic::Gyro, type_name::<wire::GyroSample>()),
        (Topic::End(Stream::Gyro), type_name::<wire::EndOfStream>()),
        (Topic::Star, type_name::<wire::StarFrame>()),
        (
            Topic::Watermark(Stream::Star),
            type_name::<wire::Watermark>(),
        ),
        (Topic::End(Stream::Star), type_name::<wire::EndOfStream>()),
    ];
    for f in filters {
        t.extend([
            (Topic::Filter(*f), type_name::<wire::AttitudeEstimate>()),
            (
                Topic::End(Stream::Filter(*f)),
                type_name::<wire::EndOfStream>(),
            ),
        ]);
    }
    if smoothed {
        t.extend([
            (
                Topic::AttitudeSmoothed,
                type_name::<wire::AttitudeEstimate>(),
            ),
            (
                Topic::End(Stream::AttitudeSmoothed),
                type_name::<wire::EndOfStream>(),
            ),
        ]);
    }
    if splices {
        t.extend([
            (Topic::Gap, type_name::<wire::GapEvent>()),
            (
                Topic::Watermark(Stream::Gap),
                type_name::<wire::Watermark>(),
            ),
            (Topic::End(Stream::Gap), type_name::<wire::EndOfStream>()),
            (Topic::AttitudeSplice, type_name::<wire::SplicedChunk>()),
            (Topic::End(Stream::Splice), type_name::<wire::EndOfStream>()),
        ]);
    }
    t
}

/// What a recording says of itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// The launch file of the recorded run, as given.
    pub launch_path: String,
    /// Its text, so that a replay runs the same configuration; the recorder writes the run's
    /// resolved tuning into its `[filter]` ([`crate::launch::pin_tuning`]), since the scenario
    /// or tuning file it came from may not travel with the recording.
    pub launch_text: String,
    /// Mission time 0 (TAI label).
    pub epoch: String,
    /// Topic suffix (`gyro`, `star/watermark` …) and message type name, by index.
    pub topics: Vec<(String, String)>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Entry {
    Message { topic: u16, message: Message },
    Footer { counts: Vec<u64>, digest: [u8; 32] },
}

/// Writes a recording.
#[derive(Debug)]
pub struct Recorder {
    out: BufWriter<File>,
    path: PathBuf,
    topics: usize,
    counts: Vec<u64>,
    /// Every byte written so far: the footer's digest.
    digest: Sha256,
    payload: Vec<u8>,
}

impl Recorder {
    /// Creates `path` and writes the header.
    pub fn create(path: &Path, header: &Header) -> Result<Recorder, RecordingError> {
        let io = |source| RecordingError::Io {
            file: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let out = BufWriter::with_capacity(1 << 20, File::create(path).map_err(io)?);
        let mut r = Recorder {
            out,
            path: path.to_path_buf(),
            topics: header.topics.len(),
            counts: vec![0; header.topics.len()],
            digest: Sha256::new(),
            payload: Vec::new(),
        };
        r.write(MAGIC)?;
        r.write(&RECORDING_VERSION.to_le_bytes())?;
        r.frame(header)?;
        Ok(r)
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), RecordingError> {
        self.digest.update(bytes);
        self.out
            .write_all(bytes)
            .map_err(|source| RecordingError::Io {
                file: self.path.clone(),
                source,
            })
    }

    /// Writes `value` as one framed entry.
    fn frame<T: Serialize>(&mut self, value: &T) -> Result<(), RecordingError> {
        let mut payload = std::mem::take(&mut self.payload);
        payload.clear();
        let encoded = bincode::serde::encode_into_std_write(value, &mut payload, config());
        let result = match encoded {
            Err(e) => Err(RecordingError::Io {
                file: self.path.clone(),
                source: io::Error::other(format!("an entry could not be encoded: {e}")),
            }),
            // The limit is the reader's: an entry it would refuse is not written.
            Ok(n) if n > ENTRY_LIMIT => Err(RecordingError::Io {
                file: self.path.clone(),
                source: io::Error::other(format!("an entry of {n} bytes is over the 1 MiB limit")),
            }),
            Ok(n) => {
                let mut head = [0u8; FRAME_HEAD];
                head[..4].copy_from_slice(&(n as u32).to_le_bytes());
                head[4..].copy_from_slice(&crc32fast::hash(&payload).to_le_bytes());
                self.write(&head).and_then(|()| self.write(&payload))
            }
        };
        self.payload = payload;
        result
    }

    /// Appends a message received on topic `topic` (an index into the header's topics).
    pub fn record(&mut self, topic: usize, message: Message) -> Result<(), RecordingError> {
        debug_assert!(topic < self.topics);
        self.counts[topic] += 1;
        self.frame(&Entry::Message {
            topic: topic as u16,
            message,
        })
    }

    /// Writes the footer and closes the file; returns the per-topic counts.
    pub fn finish(mut self) -> Result<Vec<u64>, RecordingError> {
        let counts = self.counts.clone();
        let digest = self.digest.clone().finalize().into();
        self.frame(&Entry::Footer {
            counts: counts.clone(),
            digest,
        })?;
        self.out.flush().map_err(|source| RecordingError::Io {
            file: self.path.clone(),
            source,
        })?;
        Ok(counts)
    }
}

/// Reads the framed entries of a recording, checking each one's length and checksum and
/// hashing every byte for the footer's digest.
struct EntryReader<R> {
    r: R,
    file: PathBuf,
    offset: u64,
    entry: u64,
    digest: Sha256,
    payload: Vec<u8>,
}

/// What a frame read found.
enum Frame {
    /// The payload of entry `entry` at byte `offset`.
    Entry,
    /// The file ended exactly before a frame.
    End,
}

impl<R: Read> EntryReader<R> {
    fn corrupt(&self, reason: impl Into<String>) -> RecordingError {
        RecordingError::Corrupt {
            file: self.file.clone(),
            entry: self.entry,
            offset: self.offset,
            reason: reason.into(),
        }
    }

    /// Fills `buf` from the file: `None` when it is full, `Some(n)` when the file ended after
    /// `n` bytes of it.
    fn fill(&mut self, buf: &mut [u8]) -> Result<Option<usize>, RecordingError> {
        let mut got = 0;
        while got < buf.len() {
            match self.r.read(&mut buf[got..]) {
                Ok(0) => return Ok(Some(got)),
                Ok(n) => got += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(RecordingError::Io {
                        file: self.file.clone(),
                        source,
                    });
                }
            }
        }
        Ok(None)
    }

    /// Reads the next frame into `self.payload`.
    fn next_frame(&mut self) -> Result<Frame, RecordingError> {
        let cut = "the file ends inside this entry: the recording was cut off";
        let mut head = [0u8; FRAME_HEAD];
        match self.fill(&mut head)? {
            None => {}
            Some(0) => return Ok(Frame::End),
            Some(_) => return Err(self.corrupt(cut)),
        }
        let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
        let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
        if len > ENTRY_LIMIT {
            return Err(self.corrupt(format!(
                "its length field says {len} bytes, over the 1 MiB an entry may hold: the \
                 entry is damaged"
            )));
        }
        let mut payload = std::mem::take(&mut self.payload);
        payload.resize(len, 0);
        let short = self.fill(&mut payload)?;
        self.payload = payload;
        if short.is_some() {
            return Err(self.corrupt(cut));
        }
        let found = crc32fast::hash(&self.payload);
        if found != crc {
            return Err(self.corrupt(format!(
                "its checksum is {found:08x}, the file says {crc:08x}: the entry is damaged"
            )));
        }
        self.digest.update(head);
        self.digest.update(&self.payload);
        Ok(Frame::Entry)
    }

    /// Decodes the payload just read.
    fn decode<T: serde::de::DeserializeOwned>(&self) -> Result<T, RecordingError> {
        let (value, used) = bincode::serde::decode_from_slice(&self.payload, config())
            .map_err(|e| self.corrupt(undecodable(&e)))?;
        if used != self.payload.len() {
            return Err(self.corrupt(format!(
                "its payload has {} bytes after the entry",
                self.payload.len() - used
            )));
        }
        Ok(value)
    }

    /// Moves past the entry just read.
    fn advance(&mut self) {
        self.offset += (FRAME_HEAD + self.payload.len()) as u64;
        self.entry += 1;
    }
}

/// Checks the magic, the version and the topics' message types, and returns the header with
/// the reader positioned after it.
fn read_header<R: Read>(r: R, file: &Path) -> Result<(Header, EntryReader<R>), RecordingError> {
    let mut e = EntryReader {
        r,
        file: file.to_path_buf(),
        offset: 0,
        entry: 0,
        digest: Sha256::new(),
        payload: Vec::new(),
    };
    let not = || RecordingError::NotARecording {
        file: file.to_path_buf(),
    };
    let mut start = [0u8; 12];
    if e.fill(&mut start)?.is_some() || &start[..8] != MAGIC {
        return Err(not());
    }
    let found = u32::from_le_bytes([start[8], start[9], start[10], start[11]]);
    if found != RECORDING_VERSION {
        return Err(RecordingError::Version {
            file: file.to_path_buf(),
            found,
        });
    }
    e.digest.update(start);
    e.offset = start.len() as u64;
    if let Frame::End = e.next_frame()? {
        return Err(e.corrupt("the file ends before its header: the recording was cut off"));
    }
    let header: Header = e.decode()?;
    // A filter's topics carry its name: those the recording has are this build's too.
    let filters: Vec<FilterName> = header
        .topics
        .iter()
        .filter_map(|(t, _)| t.strip_prefix("attitude/"))
        .filter_map(|name| FilterName::new(name).ok())
        .collect();
    let current: Vec<(String, &str)> = recorded_topics(true, true, &filters)
        .into_iter()
        .map(|(t, n)| (t.suffix().to_string(), n))
        .collect();
    for (topic, recorded) in &header.topics {
        match current.iter().find(|(t, _)| t == topic) {
            Some((_, now)) if now == recorded => {}
            Some((_, now)) => {
                return Err(RecordingError::MessageType {
                    file: file.to_path_buf(),
                    topic: topic.clone(),
                    recorded: recorded.clone(),
                    current: now.to_string(),
                });
            }
            None => {
                return Err(e.corrupt(format!(
                    "the header names topic `{}`, which this padstream does not have",
                    topic.escape_debug()
                )));
            }
        }
    }
    e.advance();
    Ok((header, e))
}

/// A recording read back whole.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The header.
    pub header: Header,
    /// Every message with its topic index, in file order.
    pub messages: Vec<(usize, Message)>,
}

impl Recording {
    /// Reads and checks `path`.
    pub fn read(path: &Path) -> Result<Recording, RecordingError> {
        let file = path.to_path_buf();
        let f = File::open(path).map_err(|source| RecordingError::Io {
            file: file.clone(),
            source,
        })?;
        Recording::from_reader(BufReader::new(f), &file)
    }

    /// Reads only the header of `path` (checked as [`Recording::read`] checks it).
    pub fn read_header(path: &Path) -> Result<Header, RecordingError> {
        let f = File::open(path).map_err(|source| RecordingError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Recording::read_header_from(BufReader::new(f), path)
    }

    /// Reads only the header from `r` (checked as [`Recording::read`] checks it); `file`
    /// names it in errors.
    pub fn read_header_from(r: impl Read, file: &Path) -> Result<Header, RecordingError> {
        read_header(r, file).map(|(h, _)| h)
    }

    /// Reads a recording from `r`; `file` names it in errors.
    pub fn from_reader(r: impl Read, file: &Path) -> Result<Recording, RecordingError> {
        let (header, mut e) = read_header(r, file)?;
        let mut messages = Vec::new();
        let mut counts = vec![0u64; header.topics.len()];
        loop {
            // The digest covers every byte before the footer's frame.
            let before = e.digest.clone();
            if let Frame::End = e.next_frame()? {
                return Err(e.corrupt(
                    "the file ends where an entry should begin, without its footer: the \
                     recording was cut off",
                ));
            }
            match e.decode::<Entry>()? {
                Entry::Message { topic, message } => {
                    let t = topic as usize;
                    let Some((name, ty)) = header.topics.get(t) else {
                        return Err(e.corrupt(format!(
                            "a message on topic index {t}, which the header does not have"
                        )));
                    };
                    if message.type_name() != ty {
                        return Err(e.corrupt(format!(
                            "a {} message on topic `{name}`, which carries {ty}",
                            message.type_name()
                        )));
                    }
                    counts[t] += 1;
                    messages.push((t, message));
                }
                Entry::Footer {
                    counts: footer,
                    digest,
                } => {
                    if footer != counts {
                        return Err(e.corrupt(format!(
                            "the footer counts {footer:?} messages per topic; the file holds \
                             {counts:?}"
                        )));
                    }
                    let found: [u8; 32] = before.finalize().into();
                    if found != digest {
                        return Err(e.corrupt(
                            "the footer's digest does not match the bytes before it: entries \
                             were reordered, dropped or taken from another recording",
                        ));
                    }
                    e.advance();
                    let mut rest = [0u8; 1];
                    if e.fill(&mut rest)?.is_none() {
                        return Err(e.corrupt("bytes follow the footer: the file was appended to"));
                    }
                    break;
                }
            }
            e.advance();
        }
        Ok(Recording { header, messages })
    }

    /// The index of `topic` in this recording, if it was recorded.
    pub fn topic_index(&self, topic: Topic) -> Option<usize> {
        let suffix = topic.suffix();
        self.header.topics.iter().position(|(t, _)| *t == suffix)
    }

    /// The messages of `topic` picked by `pick`, in the order recorded.
    pub fn on<T>(&self, topic: Topic, pick: impl Fn(&Message) -> Option<T>) -> Vec<T> {
        let Some(i) = self.topic_index(topic) else {
            return Vec::new();
        };
        self.messages
            .iter()
            .filter(|(t, _)| *t == i)
            .filter_map(|(_, m)| pick(m))
            .collect()
    }

    /// The gyro samples recorded.
    pub fn gyro(&self) -> Vec<wire::GyroSample> {
        self.on(Topic::Gyro, |m| match m {
            Message::Gyro(g) => Some(*g),
            _ => None,
        })
    }

    /// The star frames recorded.
    pub fn stars(&self) -> Vec<wire::StarFrame> {
        self.on(Topic::Star, |m| match m {
            Message::Star(s) => Some(*s),
            _ => None,
        })
    }

    /// Messages per topic suffix.
    pub fn counts(&self) -> Vec<(String, u64)> {
        self.header
            .topics
            .iter()
            .enumerate()
            .map(|(i, (t, _))| {
                (
                    t.clone(),
                    self.messages.iter().filter(|(k, _)| *k == i).count() as u64,
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            launch_path: "launch/x.toml".into(),
            launch_text: "name = \"x\"".into(),
            epoch: "2003-10-01T00:00:00".into(),
            topics: recorded_topics(true, true, &[FilterName::EKF])
                .into_iter()
                .map(|(t, n)| (t.suffix().to_string(), n.to_string()))
                .collect(),
        }
    }

    fn write(path: &Path) -> Vec<(usize, Message)> {
        let mut r = Recorder::create(path, &header()).unwrap();
        let g = wire::GyroSample {
            time_ns: 5,
            seq: 1,
            interval_ns: 100,
            angle_increment_rad: [1e-4, -2e-4, 3e-4],
            ..Default::default()
        };
        let chunk = wire::SplicedChunk {
            request_id: 9,
            epochs: 3,
            ..Default::default()
        };
        let index = |topic: Topic| {
            recorded_topics(true, true, &[FilterName::EKF])
                .iter()
                .position(|(t, _)| *t == topic)
                .unwrap()
        };
        let msgs = vec![
            (index(Topic::Gyro), Message::Gyro(g)),
            (index(Topic::Gap), Message::Gap(wire::GapEvent::default())),
            (
                index(Topic::AttitudeSplice),
                Message::Chunk(Box::new(chunk)),
            ),
            (
                index(Topic::End(Stream::Gyro)),
                Message::End(wire::EndOfStream::default()),
            ),
        ];
        for (t, m) in &msgs {
            r.record(*t, m.clone()).unwrap();
        }
        assert_eq!(r.finish().unwrap().iter().sum::<u64>(), 4);
        msgs
    }

    #[test]
    fn round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.padrec");
        let msgs = write(&p);
        let back = Recording::read(&p).unwrap();
        assert_eq!(back.header, header());
        assert_eq!(back.messages, msgs);
        assert_eq!(back.gyro().len(), 1);
    }

    /// Byte offsets of the frames of `bytes`, the header's first.
    fn frames(bytes: &[u8]) -> Vec<usize> {
        let mut at = 12;
        let mut out = Vec::new();
        while at < bytes.len() {
            out.push(at);
            let len = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
            at += FRAME_HEAD + len;
        }
        out
    }

    #[test]
    fn damaged_recordings_say_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.padrec");
        write(&p);
        let good = std::fs::read(&p).unwrap();
        let check = |bytes: &[u8], want: &str| {
            let e = Recording::from_reader(bytes, Path::new("r.padrec"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{want}: {e}");
        };
        let at = frames(&good);
        assert_eq!(at.len(), 6, "header, four messages, footer");
        let mut v1 = good.clone();
        v1[8..12].copy_from_slice(&1u32.to_le_bytes());
        check(
            &v1,
            "recording format version 1; this padstream reads version 2",
        );
        check(b"CSV,1,2\n", "not a padstream recording");
        check(&good[..5], "not a padstream recording");
        check(&good[..good.len() - 3], "entry 5 at byte");
        check(&good[..good.len() - 3], "the recording was cut off");
        check(
            &good[..at[5]],
            &format!(
                "entry 5 at byte {}: the file ends where an entry should begin",
                at[5]
            ),
        );
        let mut extra = good.clone();
        extra.push(0);
        check(&extra, "bytes follow the footer");
        // One flipped bit in the gyro sample's payload: its checksum names it.
        let mut flipped = good.clone();
        flipped[at[1] + FRAME_HEAD + 6] ^= 0x10;
        check(
            &flipped,
            &format!("r.padrec: entry 1 at byte {}: its checksum is", at[1]),
        );
        check(&flipped, "the entry is damaged");
        // A damaged length field.
        let mut long = good.clone();
        long[at[2] + 3] = 0x7f;
        check(
            &long,
            &format!("entry 2 at byte {}: its length field says", at[2]),
        );
        // Two whole entries swapped: each passes its checksum, the digest does not.
        let (a, b, c) = (at[1], at[2], at[3]);
        let mut swapped = good[..a].to_vec();
        swapped.extend_from_slice(&good[b..c]);
        swapped.extend_from_slice(&good[a..b]);
        swapped.extend_from_slice(&good[c..]);
        check(&swapped, "the footer's digest does not match");
        // The gyro topic's type renamed (and the header's checksum made to fit): a build that
        // changed the message refuses the file.
        let name = good
            .windows(23)
            .position(|w| w == b"padstream/GyroSample/v1")
            .unwrap();
        let mut changed = good.clone();
        changed[name + 22] = b'9';
        let len = u32::from_le_bytes(changed[12..16].try_into().unwrap()) as usize;
        let crc = crc32fast::hash(&changed[20..20 + len]);
        changed[16..20].copy_from_slice(&crc.to_le_bytes());
        check(&changed, "was recorded as `padstream/GyroSample/v9`");
    }

    #[test]
    fn the_codec_errors_are_sentences() {
        use bincode::error::DecodeError as D;
        for (e, want) in [
            (D::LimitExceeded, "more than the 1 MiB"),
            (D::InvalidBooleanValue(7), "a boolean field holds 7"),
            (
                D::UnexpectedEnd { additional: 3 },
                "it ends before its last field",
            ),
        ] {
            let s = undecodable(&e);
            assert!(s.contains(want) && !s.contains('{'), "{s}");
        }
    }
}

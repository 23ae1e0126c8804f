//! Recordings of a run's bus traffic: every message of every topic, in one file.
//!
//! The only module that knows the codec (bincode 2.0.1 over serde, so it can be swapped here
//! alone). Layout:
//!
//! ```text
//! b"PADSREC\n"          8 bytes: what the file is
//! version               u32 little-endian: RECORDING_VERSION (checked before anything else)
//! Header                the launch file (path and text), the epoch, the topics and the
//!                       message type name of each (padstream/GyroSample/v1 …)
//! Entry::Message …      topic index + message, in the order the recorder received them
//! Entry::Footer         per-topic message counts: a file without it was cut off
//! ```
//!
//! Recordings come from elsewhere and are untrusted: a wrong magic, another format version, a
//! topic whose message type changed, an entry over 1 MiB, a message on the wrong topic, a
//! missing or disagreeing footer are each refused with a message saying which.

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use padstream_messages::topics::{Stream, Topic};
use padstream_messages::wire::{self, type_name};
use serde::{Deserialize, Serialize};

/// The first bytes of a recording.
pub const MAGIC: &[u8; 8] = b"PADSREC\n";
/// The format version this build writes and reads.
pub const RECORDING_VERSION: u32 = 1;
/// The largest entry a reader accepts (a spliced chunk is ~14 kB).
const ENTRY_LIMIT: usize = 1 << 20;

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
    #[error("{file}: not a padstream recording (no `PADSREC` header)")]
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
    /// An entry that cannot be decoded, or does not fit the header.
    #[error("{file}: entry {entry}: {reason}")]
    Corrupt {
        /// The file.
        file: PathBuf,
        /// Index of the entry (0 = the header).
        entry: u64,
        /// What is wrong.
        reason: String,
    },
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

/// The topics a recorder subscribes to, with the message type of each. The splice topics are
/// recorded only in runs that splice.
pub fn recorded_topics(splices: bool) -> Vec<(Topic, &'static str)> {
    let mut t = vec![
        (Topic::Gyro, type_name::<wire::GyroSample>()),
        (Topic::End(Stream::Gyro), type_name::<wire::EndOfStream>()),
        (Topic::Star, type_name::<wire::StarFrame>()),
        (
            Topic::Watermark(Stream::Star),
            type_name::<wire::Watermark>(),
        ),
        (Topic::End(Stream::Star), type_name::<wire::EndOfStream>()),
        (Topic::AttitudeEkf, type_name::<wire::AttitudeEstimate>()),
        (
            Topic::End(Stream::AttitudeEkf),
            type_name::<wire::EndOfStream>(),
        ),
    ];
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
    /// Its text, so that a replay runs the same configuration.
    pub launch_text: String,
    /// Mission time 0 (TAI label).
    pub epoch: String,
    /// Topic suffix (`gyro`, `star/watermark` …) and message type name, by index.
    pub topics: Vec<(String, String)>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Entry {
    Message { topic: u16, message: Message },
    Footer { counts: Vec<u64> },
}

/// Writes a recording.
#[derive(Debug)]
pub struct Recorder {
    out: BufWriter<File>,
    path: PathBuf,
    topics: usize,
    counts: Vec<u64>,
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
        let mut out = BufWriter::with_capacity(1 << 20, File::create(path).map_err(io)?);
        out.write_all(MAGIC).map_err(io)?;
        out.write_all(&RECORDING_VERSION.to_le_bytes())
            .map_err(io)?;
        let mut r = Recorder {
            out,
            path: path.to_path_buf(),
            topics: header.topics.len(),
            counts: vec![0; header.topics.len()],
        };
        r.encode(header)?;
        Ok(r)
    }

    fn encode<T: Serialize>(&mut self, value: &T) -> Result<(), RecordingError> {
        bincode::serde::encode_into_std_write(value, &mut self.out, config()).map_err(|e| {
            RecordingError::Io {
                file: self.path.clone(),
                source: io::Error::other(e.to_string()),
            }
        })?;
        Ok(())
    }

    /// Appends a message received on topic `topic` (an index into the header's topics).
    pub fn record(&mut self, topic: usize, message: Message) -> Result<(), RecordingError> {
        debug_assert!(topic < self.topics);
        self.counts[topic] += 1;
        self.encode(&Entry::Message {
            topic: topic as u16,
            message,
        })
    }

    /// Writes the footer and closes the file; returns the per-topic counts.
    pub fn finish(mut self) -> Result<Vec<u64>, RecordingError> {
        let counts = self.counts.clone();
        self.encode(&Entry::Footer {
            counts: counts.clone(),
        })?;
        self.out.flush().map_err(|source| RecordingError::Io {
            file: self.path.clone(),
            source,
        })?;
        Ok(counts)
    }
}

/// Checks the magic, the version and the topics' message types, and returns the header.
fn read_header(r: &mut impl Read, file: &Path) -> Result<Header, RecordingError> {
    let file = file.to_path_buf();
    let mut magic = [0u8; 8];
    let mut version = [0u8; 4];
    if r.read_exact(&mut magic).is_err() || &magic != MAGIC {
        return Err(RecordingError::NotARecording { file });
    }
    r.read_exact(&mut version)
        .map_err(|_| RecordingError::NotARecording { file: file.clone() })?;
    let found = u32::from_le_bytes(version);
    if found != RECORDING_VERSION {
        return Err(RecordingError::Version { file, found });
    }
    let corrupt = |entry: u64, reason: String| RecordingError::Corrupt {
        file: file.clone(),
        entry,
        reason,
    };
    let header: Header = bincode::serde::decode_from_std_read(r, config())
        .map_err(|e| corrupt(0, format!("header: {e}")))?;
    let current: Vec<(String, &str)> = recorded_topics(true)
        .into_iter()
        .map(|(t, n)| (t.suffix().to_string(), n))
        .collect();
    for (topic, recorded) in &header.topics {
        match current.iter().find(|(t, _)| t == topic) {
            Some((_, now)) if now == recorded => {}
            Some((_, now)) => {
                return Err(RecordingError::MessageType {
                    file,
                    topic: topic.clone(),
                    recorded: recorded.clone(),
                    current: now.to_string(),
                });
            }
            None => return Err(corrupt(0, format!("unknown topic `{topic}`"))),
        }
    }
    Ok(header)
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
        read_header(&mut BufReader::new(f), path)
    }

    /// Reads a recording from `r`; `file` names it in errors.
    pub fn from_reader(mut r: impl Read, file: &Path) -> Result<Recording, RecordingError> {
        let header = read_header(&mut r, file)?;
        let file = file.to_path_buf();
        let corrupt = |entry: u64, reason: String| RecordingError::Corrupt {
            file: file.clone(),
            entry,
            reason,
        };
        let mut messages = Vec::new();
        let mut counts = vec![0u64; header.topics.len()];
        for entry in 1u64.. {
            let e: Entry = bincode::serde::decode_from_std_read(&mut r, config()).map_err(|e| {
                let cut = matches!(&e, bincode::error::DecodeError::Io { inner, .. }
                    if inner.kind() == io::ErrorKind::UnexpectedEof);
                if cut {
                    corrupt(
                        entry,
                        "the file ends without its footer: the recording was cut off".into(),
                    )
                } else {
                    corrupt(entry, e.to_string())
                }
            })?;
            match e {
                Entry::Message { topic, message } => {
                    let t = topic as usize;
                    let Some((name, ty)) = header.topics.get(t) else {
                        return Err(corrupt(
                            entry,
                            format!("topic index {t} is not in the header"),
                        ));
                    };
                    if message.type_name() != ty {
                        return Err(corrupt(
                            entry,
                            format!("a {} message on topic `{name}` ({ty})", message.type_name()),
                        ));
                    }
                    counts[t] += 1;
                    messages.push((t, message));
                }
                Entry::Footer { counts: footer } => {
                    if footer != counts {
                        return Err(corrupt(
                            entry,
                            format!(
                                "the footer counts {footer:?} messages per topic, the file holds {counts:?}"
                            ),
                        ));
                    }
                    let mut rest = [0u8; 1];
                    if r.read(&mut rest).map_err(|source| RecordingError::Io {
                        file: file.clone(),
                        source,
                    })? != 0
                    {
                        return Err(corrupt(entry + 1, "bytes after the footer".into()));
                    }
                    break;
                }
            }
        }
        Ok(Recording { header, messages })
    }

    /// The index of `topic` in this recording, if it was recorded.
    pub fn topic_index(&self, topic: Topic) -> Option<usize> {
        let suffix = topic.suffix();
        self.header.topics.iter().position(|(t, _)| t == suffix)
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
            topics: recorded_topics(true)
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
        let msgs = vec![
            (0, Message::Gyro(g)),
            (7, Message::Gap(wire::GapEvent::default())),
            (10, Message::Chunk(Box::new(chunk))),
            (1, Message::End(wire::EndOfStream::default())),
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
        let mut v2 = good.clone();
        v2[8..12].copy_from_slice(&2u32.to_le_bytes());
        check(
            &v2,
            "recording format version 2; this padstream reads version 1",
        );
        check(b"CSV,1,2\n", "not a padstream recording");
        check(&good[..good.len() - 3], "cut off");
        let mut extra = good.clone();
        extra.push(0);
        check(&extra, "bytes after the footer");
        // The gyro topic's type renamed: a build that changed the message refuses the file.
        let at = good
            .windows(23)
            .position(|w| w == b"padstream/GyroSample/v1")
            .unwrap();
        let mut changed = good.clone();
        changed[at + 22] = b'9';
        check(&changed, "was recorded as `padstream/GyroSample/v9`");
    }
}

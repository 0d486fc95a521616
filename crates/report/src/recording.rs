//! An MCAP recording of every wire sample of a run, for Foxglove Studio and for checking a run
//! afterwards.
//!
//! [`McapRecorder`] writes one MCAP file. Each topic (`/state`, `/torque`, `/telemetry`,
//! `/verdict`, ...) is a channel registered once with [`McapRecorder::add_channel`], with its
//! schema (name, schema encoding, schema text) and message encoding; the recorder itself does
//! not care what the bytes are. nerve's processes record `ros2msg` schemas with `cdr`
//! messages (nerve-ipc's `cdr` module): an encoding Foxglove Studio and the MCAP tools decode
//! without a plugin, a quarter the size of JSON text. Each message is stamped with the
//! sample's own CLOCK_MONOTONIC time as both log time and publish time, and with its wire
//! sequence number.
//!
//! # File layout
//!
//! Messages go into zstd-compressed chunks of about 1 MiB (the `mcap` crate's zstd, a C
//! library built by the crate), each followed by its message indexes: per channel, every
//! message's log time and offset in the chunk (16 bytes a message, not compressed). The
//! summary section holds the schemas, the channels, the statistics (messages per channel),
//! a chunk index per chunk (its time range, where its message indexes are) and the summary
//! offsets. The readers that seek need all of it: @mcap/core's McapIndexedReader (Foxglove's
//! for an indexed file) refuses a chunk index without message indexes, and python mcap's
//! SeekingReader reads only the channels a chunk's message indexes name (none without them).
//! [`McapRecorder::finish`] writes that summary section and the footer; a recorder dropped
//! without `finish` still gets them (the `mcap` writer finishes on drop) but any error is then
//! lost, so call `finish`.
//!
//! # Cost
//!
//! Writing a message appends it to the open chunk; a full chunk is compressed and written. It
//! is meant for a recording thread fed from the control loop, not for the control cycle
//! itself (the `mcap` writer allocates when it starts a chunk or grows its indexes).
//!
//! [`read_messages`] reads a whole file back, checking chunk CRCs, for tests and for `nerve` to
//! rebuild a run's time series.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;
use mcap::{Compression, McapError, WriteOptions, Writer};

/// zstd's default level 3: on a 60 s segment of the paper cell (lockstep, every state and
/// torque, estimates every 10th tick; 4 MiB chunks, before the message indexes), 5.90 MB
/// against 5.94 MB at level 9, with a compression context of about 1 MB instead of about
/// 12 MB, which mlockall keeps resident.
const ZSTD_LEVEL: u32 = 3;
/// The writer builds a chunk's message indexes in memory until the chunk is written (16 bytes
/// a message: some 3 000 a channel in 1 MiB of the paper cell's samples). With 4 MiB chunks
/// (11 000, in buffers of 256 KiB freed and taken again every chunk) the supervisor's
/// resident memory grew by 0.9 and 1.5 MiB (two debug runs) from the first minute of
/// tests/e2e/longrun.rs's 10-minute run, whose bound is 1 MiB; with 1 MiB chunks by 0.4 MiB
/// (without the indexes, 0.6 MiB at 4 MiB). The file is no larger (a 60 s segment
/// 8.32 MB against 8.34 MB), the writer no slower, and Foxglove, which reads a chunk whole,
/// reads less per seek.
const CHUNK_BYTES: u64 = 1 << 20;

/// A channel's schema: its name, the schema encoding (`ros2msg`, `jsonschema`, ...) and the
/// schema text itself.
#[derive(Debug, Clone, Copy)]
pub struct Schema<'a> {
    pub name: &'a str,
    pub encoding: &'a str,
    pub data: &'a [u8],
}

/// What went wrong with a recording; the message names the file and the step that failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{}: cannot create the MCAP recording: {source}", .path.display())]
    Create { path: PathBuf, source: io::Error },

    #[error("{}: cannot write the MCAP recording: {source}", .path.display())]
    Write { path: PathBuf, source: io::Error },

    #[error("{}: cannot read the MCAP recording: {source}", .path.display())]
    Read { path: PathBuf, source: io::Error },

    /// The `mcap` crate failed while doing `what` ("cannot write message 7 on \"/state\"").
    #[error("{}: {what}: {}", .path.display(), error_chain(.source))]
    Mcap {
        path: PathBuf,
        what: String,
        source: McapError,
    },

    #[error("{}: channel {topic:?} is already registered", .path.display())]
    DuplicateTopic { path: PathBuf, topic: String },
}

/// `error: its source: its source's source ...`: `McapError::Io`'s own message does not say
/// what the I/O error was, its source does.
fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(e) = source {
        text.push_str(": ");
        text.push_str(&e.to_string());
        source = e.source();
    }
    text
}

/// Writes one MCAP file; see the [module docs](self).
pub struct McapRecorder {
    path: PathBuf,
    writer: Writer<BufWriter<File>>,
    /// Topic by channel id, to name the channel in errors.
    topics: BTreeMap<u16, String>,
}

impl McapRecorder {
    /// Creates (or truncates) the file at `path` and writes the MCAP header.
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let file = File::create(path).map_err(|source| RecordingError::Create {
            path: path.to_owned(),
            source,
        })?;
        let options = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            // In the calling thread: mcap's default starts a zstd worker per CPU, threads
            // that would compete with the control loop's, and whose buffers (some 40 MB per
            // context, measured with heaptrack) mlockall keeps resident.
            .compression_threads(0)
            // The message indexes the readers that seek read a chunk by (module docs): 16
            // bytes a message, a third more file (the paper cell: 105 bytes a cycle without,
            // 139 with), and about 3 % more of the writer's CPU time. Without them
            // Foxglove's reader refuses the file and python mcap's seeking one reads none of
            // its messages.
            .emit_message_indexes(true)
            .chunk_size(Some(CHUNK_BYTES))
            .library(format!(
                "nerve-report {} / {}",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ));
        let writer =
            options
                .create(BufWriter::new(file))
                .map_err(|source| RecordingError::Mcap {
                    path: path.to_owned(),
                    what: "cannot write the MCAP header".to_owned(),
                    source,
                })?;
        Ok(McapRecorder {
            path: path.to_owned(),
            writer,
            topics: BTreeMap::new(),
        })
    }

    /// Registers the channel `topic` with `schema` and `message_encoding` (e.g. `"cdr"`), and
    /// returns the channel id to pass to [`write`](Self::write). Each topic may be registered
    /// once; identical schemas are stored once.
    pub fn add_channel(
        &mut self,
        topic: &str,
        schema: Schema<'_>,
        message_encoding: &str,
    ) -> Result<u16, RecordingError> {
        if self.topics.values().any(|t| t == topic) {
            return Err(RecordingError::DuplicateTopic {
                path: self.path.clone(),
                topic: topic.to_owned(),
            });
        }
        let schema_id = self
            .writer
            .add_schema(schema.name, schema.encoding, schema.data)
            .map_err(|source| {
                self.mcap_error(format!("cannot add schema {:?}", schema.name), source)
            })?;
        let id = self
            .writer
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(|source| self.mcap_error(format!("cannot add channel {topic:?}"), source))?;
        self.topics.insert(id, topic.to_owned());
        Ok(id)
    }

    /// Writes `data` (a message in the channel's encoding) to `channel` (an id from
    /// [`add_channel`](Self::add_channel)), with `log_time_ns` (the sample's CLOCK_MONOTONIC
    /// time) as log and publish time and `seq` as its sequence number.
    pub fn write(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        seq: u32,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        let Some(topic) = self.topics.get(&channel) else {
            return Err(self.mcap_error(
                format!("cannot write message {seq}"),
                McapError::UnknownChannel(seq, channel),
            ));
        };
        let header = MessageHeader {
            channel_id: channel,
            sequence: seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        if let Err(source) = self.writer.write_to_known_channel(&header, data) {
            let what = format!("cannot write message {seq} on {topic:?}");
            return Err(self.mcap_error(what, source));
        }
        Ok(())
    }

    /// Ends the last chunk, writes the summary section (schemas, channels, statistics, chunk
    /// indexes) and the footer, and flushes the file.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer.finish().map_err(|source| {
            self.mcap_error("cannot write the summary and footer".to_owned(), source)
        })?;
        // into_inner hands back the BufWriter; its into_inner flushes and reports a failed
        // flush, which dropping it would swallow.
        let McapRecorder { path, writer, .. } = self;
        writer
            .into_inner()
            .into_inner()
            .map_err(|e| RecordingError::Write {
                path,
                source: e.into_error(),
            })?;
        Ok(())
    }

    fn mcap_error(&self, what: String, source: McapError) -> RecordingError {
        RecordingError::Mcap {
            path: self.path.clone(),
            what,
            source,
        }
    }
}

/// One message read back by [`read_messages`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    pub topic: String,
    pub schema_name: String,
    pub message_encoding: String,
    pub log_time_ns: u64,
    pub sequence: u32,
    pub data: Vec<u8>,
}

/// Reads every message of the MCAP file at `path`, in file order (the order they were
/// written), checking chunk CRCs.
pub fn read_messages(path: &Path) -> Result<Vec<RecordedMessage>, RecordingError> {
    let mut messages = Vec::new();
    visit_messages(path, |m| messages.push(m))?;
    Ok(messages)
}

/// As [`read_messages`], handing each message to `visit` instead of keeping them all: the
/// file's bytes are held, its chunks decompressed one at a time.
pub fn visit_messages(
    path: &Path,
    mut visit: impl FnMut(RecordedMessage),
) -> Result<(), RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Read {
        path: path.to_owned(),
        source,
    })?;
    let mcap_error = |what: &str, source| RecordingError::Mcap {
        path: path.to_owned(),
        what: what.to_owned(),
        source,
    };
    let stream = mcap::MessageStream::new_with_options(
        &bytes,
        mcap::read::Options::ValidateChunkCrcs.into(),
    )
    .map_err(|e| mcap_error("not a readable MCAP file", e))?;

    for (n, message) in stream.enumerate() {
        let message =
            message.map_err(|e| mcap_error(&format!("cannot read message {}", n + 1), e))?;
        let channel = &message.channel;
        visit(RecordedMessage {
            topic: channel.topic.clone(),
            schema_name: channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            message_encoding: channel.message_encoding.clone(),
            log_time_ns: message.log_time,
            sequence: message.sequence,
            data: message.data.into_owned(),
        });
    }
    Ok(())
}

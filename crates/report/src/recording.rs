//! An MCAP recording of every wire sample of a run, for Foxglove Studio and for checking a run
//! afterwards.
//!
//! [`McapRecorder`] writes one MCAP file. Each topic (`/state`, `/torque`, `/telemetry`,
//! `/verdict`, ...) is a channel registered once with [`McapRecorder::add_channel`], with
//! message encoding `json` and a schema of encoding `jsonschema`: the two well-known MCAP
//! encodings Foxglove Studio decodes without any plugin, and ones that need nothing but serde on
//! our side. Each message is the sample serialised with serde_json, stamped with the sample's own
//! CLOCK_MONOTONIC time as both log time and publish time, and with its wire sequence number.
//!
//! # File layout
//!
//! The `mcap` crate is built without compression (no zstd/lz4, to keep C code out of the
//! build), so messages go into *uncompressed* chunks of about 1 MiB. Chunking is kept because
//! the chunk and message indexes in the summary section are what let Foxglove seek in a long
//! recording instead of scanning it. [`McapRecorder::finish`] writes that summary section and
//! the footer; a recorder dropped without `finish` still gets them (the `mcap` writer finishes
//! on drop) but any error is then lost, so call `finish`.
//!
//! # Cost
//!
//! Writing a message serialises into a buffer reused from message to message and appends to a
//! buffered file; it is meant for a recording thread fed from the control loop, not for the
//! control cycle itself (the `mcap` writer may allocate when it starts a chunk or grows its
//! indexes).
//!
//! [`read_messages`] reads a whole file back, checking chunk CRCs, for tests and for `nerve` to
//! verify a recording.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;
use mcap::{McapError, WriteOptions, Writer};
use serde::Serialize;

/// MCAP message encoding of every channel: JSON text (serde_json).
pub const MESSAGE_ENCODING: &str = "json";
/// MCAP schema encoding of every channel: a JSON Schema document.
pub const SCHEMA_ENCODING: &str = "jsonschema";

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

    /// serde_json failed while doing `what` ("cannot serialise message 7 on \"/state\"").
    #[error("{}: {what}: {source}", .path.display())]
    Json {
        path: PathBuf,
        what: String,
        source: serde_json::Error,
    },

    #[error(
        "{}: message {sequence} on {topic:?} has message encoding {encoding:?}, not \"json\"",
        .path.display()
    )]
    NotJson {
        path: PathBuf,
        topic: String,
        sequence: u32,
        encoding: String,
    },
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
    /// Reused for every message so that serialising does not allocate once it has grown.
    buffer: Vec<u8>,
}

impl McapRecorder {
    /// Creates (or truncates) the file at `path` and writes the MCAP header.
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let file = File::create(path).map_err(|source| RecordingError::Create {
            path: path.to_owned(),
            source,
        })?;
        let options = WriteOptions::new()
            // Without the zstd/lz4 features this is already the default; say it anyway, as the
            // crate's default changes with its features.
            .compression(None)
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
            buffer: Vec::with_capacity(4096),
        })
    }

    /// Registers the channel `topic`, with JSON messages described by `json_schema` (a JSON
    /// Schema document) under the name `schema_name` (e.g. `"nerve.State"`), and returns the
    /// channel id to pass to [`write`](Self::write). Each topic may be registered once.
    pub fn add_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        json_schema: &serde_json::Value,
    ) -> Result<u16, RecordingError> {
        if self.topics.values().any(|t| t == topic) {
            return Err(RecordingError::DuplicateTopic {
                path: self.path.clone(),
                topic: topic.to_owned(),
            });
        }
        let schema = serde_json::to_vec(json_schema).map_err(|source| RecordingError::Json {
            path: self.path.clone(),
            what: format!("cannot serialise the schema {schema_name:?}"),
            source,
        })?;
        // Identical schemas are stored once by the writer, so channels may share one freely.
        let schema_id = self
            .writer
            .add_schema(schema_name, SCHEMA_ENCODING, &schema)
            .map_err(|source| {
                self.mcap_error(format!("cannot add schema {schema_name:?}"), source)
            })?;
        let id = self
            .writer
            .add_channel(schema_id, topic, MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(|source| self.mcap_error(format!("cannot add channel {topic:?}"), source))?;
        self.topics.insert(id, topic.to_owned());
        Ok(id)
    }

    /// Writes `message` as JSON to `channel` (an id from [`add_channel`](Self::add_channel)),
    /// with `log_time_ns` (the sample's CLOCK_MONOTONIC time) as log and publish time and `seq`
    /// as its sequence number.
    pub fn write<T: Serialize>(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        seq: u32,
        message: &T,
    ) -> Result<(), RecordingError> {
        let Some(topic) = self.topics.get(&channel) else {
            return Err(self.mcap_error(
                format!("cannot write message {seq}"),
                McapError::UnknownChannel(seq, channel),
            ));
        };
        self.buffer.clear();
        if let Err(source) = serde_json::to_writer(&mut self.buffer, message) {
            return Err(RecordingError::Json {
                path: self.path.clone(),
                what: format!("cannot serialise message {seq} on {topic:?}"),
                source,
            });
        }
        let header = MessageHeader {
            channel_id: channel,
            sequence: seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        if let Err(source) = self.writer.write_to_known_channel(&header, &self.buffer) {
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
    pub log_time_ns: u64,
    pub sequence: u32,
    pub message: serde_json::Value,
}

/// Reads every message of the MCAP file at `path`, in file order (the order they were
/// written), checking chunk CRCs. Every channel must have JSON messages.
///
/// The file holds serde_json's shortest round-trip text for every f64, but parsing it back
/// with serde_json's default (fast) float parser can be one ulp off for some values; compare
/// floats with a tolerance, or enable serde_json's `float_roundtrip` feature for exact values.
pub fn read_messages(path: &Path) -> Result<Vec<RecordedMessage>, RecordingError> {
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

    let mut messages = Vec::new();
    for message in stream {
        let message = message
            .map_err(|e| mcap_error(&format!("cannot read message {}", messages.len() + 1), e))?;
        let channel = &message.channel;
        if channel.message_encoding != MESSAGE_ENCODING {
            return Err(RecordingError::NotJson {
                path: path.to_owned(),
                topic: channel.topic.clone(),
                sequence: message.sequence,
                encoding: channel.message_encoding.clone(),
            });
        }
        let value =
            serde_json::from_slice(&message.data).map_err(|source| RecordingError::Json {
                path: path.to_owned(),
                what: format!(
                    "message {} on {:?} is not valid JSON",
                    message.sequence, channel.topic
                ),
                source,
            })?;
        messages.push(RecordedMessage {
            topic: channel.topic.clone(),
            log_time_ns: message.log_time,
            sequence: message.sequence,
            message: value,
        });
    }
    Ok(messages)
}

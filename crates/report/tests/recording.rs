//! McapRecorder files read back with read_messages and with the mcap crate's own summary reader.

use std::collections::BTreeMap;
use std::fs;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use nerve_report::recording::{McapRecorder, RecordingError, Schema, read_messages};
use serde_json::{Value, json};

/// A fresh, empty directory under the system temp dir; the caller removes it.
fn temp_dir(test: &str) -> PathBuf {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "nerve-report-recording-{}-{test}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// Registers `topic` with a `ros2msg` schema text and `cdr` messages, as nerve records them
/// (the recorder does not look inside either).
fn channel(rec: &mut McapRecorder, topic: &str, name: &str, schema: &str) -> u16 {
    rec.add_channel(
        topic,
        Schema {
            name,
            encoding: "ros2msg",
            data: schema.as_bytes(),
        },
        "cdr",
    )
    .unwrap()
}

const STATE_SCHEMA: &str = "uint64 seq\nfloat64[] q\n";
const T0_NS: u64 = 123_456_789_000;
const PERIOD_NS: u64 = 1_000_000;

/// A message's bytes: something that differs per message and compresses like real samples.
fn payload(i: u64, salt: u8) -> Vec<u8> {
    let mut b = vec![0, 1, 0, 0];
    b.extend(i.to_le_bytes());
    b.extend((0.001 * i as f64).to_le_bytes());
    b.push(salt);
    b
}

#[test]
fn three_channels_of_a_thousand_messages_read_back_in_order_from_compressed_chunks() {
    let dir = temp_dir("three-channels");
    let path = dir.join("run.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    let state = channel(&mut rec, "/state", "nerve.State", STATE_SCHEMA);
    let torque = channel(&mut rec, "/torque", "nerve.Torque", "uint64 seq\n");
    let telemetry = channel(&mut rec, "/telemetry", "nerve.Telemetry", "uint64 seq\n");
    assert_eq!(
        std::collections::BTreeSet::from([state, torque, telemetry]).len(),
        3,
        "distinct channel ids"
    );

    // What the loop would do: per cycle a state, then the torque computed from it 30 µs later,
    // then telemetry; interleaved across channels in file order.
    let mut expected = Vec::new();
    for i in 0..1000u64 {
        let t = T0_NS + i * PERIOD_NS;
        let seq = i as u32 + 1;
        for (id, topic, time, salt) in [
            (state, "/state", t, 1),
            (torque, "/torque", t + 30_000, 2),
            (telemetry, "/telemetry", t + 40_000, 3),
        ] {
            let data = payload(i, salt);
            rec.write(id, time, seq, &data).unwrap();
            expected.push((topic, time, seq, data));
        }
    }
    rec.finish().unwrap();

    let got = read_messages(&path).unwrap();
    assert_eq!(got.len(), 3000);
    for (i, (g, (topic, time, seq, data))) in got.iter().zip(&expected).enumerate() {
        assert_eq!(
            (g.topic.as_str(), g.log_time_ns, g.sequence, &g.data),
            (*topic, *time, *seq, data),
            "message {i}"
        );
        assert_eq!(g.message_encoding, "cdr");
    }
    assert_eq!(got[0].schema_name, "nerve.State");

    let bytes = fs::read(&path).unwrap();
    assert_eq!(&bytes[..8], mcap::MAGIC, "starts with the MCAP magic");
    assert_eq!(
        &bytes[bytes.len() - 8..],
        mcap::MAGIC,
        "ends with the MCAP magic"
    );
    // The summary Foxglove relies on to seek: channels with their encodings and schemas,
    // statistics, and chunk indexes, of zstd chunks.
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, 3000);
    assert_eq!(stats.channel_count, 3);
    assert_eq!(stats.message_start_time, T0_NS);
    assert_eq!(stats.message_end_time, T0_NS + 999 * PERIOD_NS + 40_000);
    assert!(!summary.chunk_indexes.is_empty());
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd")
    );
    let ch = &summary.channels[&state];
    assert_eq!(
        (ch.topic.as_str(), ch.message_encoding.as_str()),
        ("/state", "cdr")
    );
    let schema = ch.schema.as_ref().unwrap();
    assert_eq!(
        (
            schema.name.as_str(),
            schema.encoding.as_str(),
            schema.data.as_ref()
        ),
        ("nerve.State", "ros2msg", STATE_SCHEMA.as_bytes())
    );
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_recording_with_no_messages_is_still_valid() {
    let dir = temp_dir("empty");
    let path = dir.join("empty.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    channel(&mut rec, "/verdict", "nerve.Verdict", "uint64 seq\n");
    rec.finish().unwrap();
    assert_eq!(read_messages(&path).unwrap(), []);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn creating_at_a_bad_path_names_the_path() {
    let dir = temp_dir("bad-path");
    let path = dir.join("no-such-dir").join("run.mcap");
    let err = match McapRecorder::create(&path) {
        Ok(_) => panic!("created a recording in a missing directory"),
        Err(e) => e,
    };
    assert!(matches!(err, RecordingError::Create { .. }), "{err:?}");
    let text = err.to_string();
    assert!(text.contains(&*path.to_string_lossy()), "{text}");
    assert!(text.contains("cannot create"), "{text}");
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn writing_to_an_unknown_channel_is_an_error_naming_the_file() {
    let dir = temp_dir("unknown-channel");
    let path = dir.join("run.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    let id = channel(&mut rec, "/state", "nerve.State", STATE_SCHEMA);
    let err = rec.write(id + 100, 1, 7, &payload(7, 0)).unwrap_err();
    let text = err.to_string();
    assert!(text.contains(&*path.to_string_lossy()), "{text}");
    assert!(text.contains("message 7"), "{text}");
    // The recorder is still usable after a rejected write.
    rec.write(id, 1, 1, &payload(1, 0)).unwrap();
    rec.finish().unwrap();
    assert_eq!(read_messages(&path).unwrap().len(), 1);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_topic_is_registered_once() {
    let dir = temp_dir("duplicate");
    let path = dir.join("run.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    channel(&mut rec, "/state", "nerve.State", STATE_SCHEMA);
    let other = json!({});
    let data = serde_json::to_vec(&other).unwrap();
    let err = rec
        .add_channel(
            "/state",
            Schema {
                name: "nerve.Other",
                encoding: "jsonschema",
                data: &data,
            },
            "json",
        )
        .unwrap_err();
    assert!(
        matches!(err, RecordingError::DuplicateTopic { .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("\"/state\""), "{err}");
    rec.finish().unwrap();
    let _: Value = other;
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn reading_a_missing_or_foreign_file_names_it() {
    let dir = temp_dir("read-errors");
    let missing = dir.join("missing.mcap");
    let err = read_messages(&missing).unwrap_err();
    assert!(matches!(err, RecordingError::Read { .. }), "{err:?}");
    assert!(
        err.to_string().contains(&*missing.to_string_lossy()),
        "{err}"
    );

    let foreign = dir.join("not.mcap");
    fs::write(&foreign, b"this is not an MCAP file at all").unwrap();
    let err = read_messages(&foreign).unwrap_err();
    assert!(
        err.to_string().contains(&*foreign.to_string_lossy()),
        "{err}"
    );

    // A truncated recording (e.g. the process was killed) is reported, not silently short.
    let cut = dir.join("cut.mcap");
    let mut rec = McapRecorder::create(&cut).unwrap();
    let id = channel(&mut rec, "/state", "nerve.State", STATE_SCHEMA);
    for i in 0..20_000 {
        rec.write(id, i, i as u32, &payload(i, 0)).unwrap();
    }
    rec.finish().unwrap();
    let bytes = fs::read(&cut).unwrap();
    fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = read_messages(&cut).unwrap_err();
    assert!(err.to_string().contains(&*cut.to_string_lossy()), "{err}");

    fs::remove_dir_all(&dir).unwrap();
}

/// The indexes a reader that seeks needs, in every chunk: @mcap/core's McapIndexedReader
/// (Foxglove's for an indexed file) refuses a chunk index without message indexes, and
/// python mcap's SeekingReader takes a chunk's channels from its message index offsets (it
/// read no message at all of a recording without them). tests/e2e/recording.rs runs both.
#[test]
fn every_chunk_indexes_each_of_its_messages_for_the_readers_that_seek() {
    let dir = temp_dir("message-indexes");
    let path = dir.join("run.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    let state = channel(&mut rec, "/state", "nerve.State", STATE_SCHEMA);
    let torque = channel(&mut rec, "/torque", "nerve.Torque", "uint64 seq\n");
    let verdict = channel(&mut rec, "/verdict", "nerve.Verdict", "uint64 seq\n");
    // Some 4.3 MB of messages of about 430 bytes: four chunks and a part of 1 MiB, the verdict
    // (one, at the start) in the first only.
    let mut written: BTreeMap<u16, u64> = BTreeMap::new();
    for i in 0..5_000u64 {
        let t = T0_NS + i * PERIOD_NS;
        let mut data = payload(i, 0);
        data.resize(400, (i % 251) as u8);
        for (id, time) in [(state, t), (torque, t + 30_000)] {
            rec.write(id, time, i as u32, &data).unwrap();
            *written.entry(id).or_default() += 1;
        }
        if i == 0 {
            rec.write(verdict, t + 50_000, 1, &payload(i, 9)).unwrap();
            *written.entry(verdict).or_default() += 1;
        }
    }
    rec.finish().unwrap();

    let bytes = fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.channel_message_counts, written);
    assert!(
        summary.chunk_indexes.len() >= 3,
        "{} chunks",
        summary.chunk_indexes.len()
    );
    let mut indexed: BTreeMap<u16, u64> = BTreeMap::new();
    for (n, chunk) in summary.chunk_indexes.iter().enumerate() {
        // Each channel's messages in the chunk, in file order, as (log time, channel).
        let mut in_chunk: BTreeMap<u16, Vec<u64>> = BTreeMap::new();
        for m in summary.stream_chunk(&bytes, chunk).unwrap() {
            let m = m.unwrap();
            in_chunk.entry(m.channel.id).or_default().push(m.log_time);
        }
        let indexes = summary
            .read_message_indexes(&bytes, chunk)
            .unwrap_or_else(|e| panic!("chunk {n}: no message indexes: {e}"));
        let by_channel: BTreeMap<u16, &Vec<mcap::records::MessageIndexEntry>> =
            indexes.iter().map(|(c, e)| (c.id, e)).collect();
        assert_eq!(
            by_channel.keys().collect::<Vec<_>>(),
            in_chunk.keys().collect::<Vec<_>>(),
            "chunk {n}: the channels indexed are the channels it holds"
        );
        for (id, entries) in by_channel {
            let times: Vec<u64> = entries.iter().map(|e| e.log_time).collect();
            assert_eq!(times, in_chunk[&id], "chunk {n}, channel {id}");
            assert!(
                times
                    .iter()
                    .all(|t| (chunk.message_start_time..=chunk.message_end_time).contains(t)),
                "chunk {n}: a message outside the chunk's time range"
            );
            // The offsets point at the messages (the readers seek to them).
            for entry in [entries.first().unwrap(), entries.last().unwrap()] {
                let m = summary.seek_message(&bytes, chunk, entry).unwrap();
                assert_eq!((m.channel.id, m.log_time), (id, entry.log_time));
            }
            *indexed.entry(id).or_default() += entries.len() as u64;
        }
    }
    assert_eq!(indexed, written, "every message is indexed once");
    fs::remove_dir_all(&dir).unwrap();
}

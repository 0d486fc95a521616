//! McapRecorder files read back with read_messages and with the mcap crate's own summary reader.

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

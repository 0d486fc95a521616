//! McapRecorder files read back with read_messages and with the mcap crate's own summary reader.

use std::fs;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use nerve_report::recording::{McapRecorder, RecordedMessage, RecordingError, read_messages};
use serde::Serialize;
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

#[derive(Serialize)]
struct State {
    seq: u64,
    t_ns: u64,
    q: [f64; 2],
    qd: [f64; 2],
}

#[derive(Serialize)]
struct Torque {
    seq: u64,
    tau: [f64; 2],
    saturated: bool,
}

#[derive(Serialize)]
struct Telemetry {
    seq: u64,
    note: Option<String>,
}

fn state_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "seq": { "type": "integer" },
            "t_ns": { "type": "integer" },
            "q": { "type": "array", "items": { "type": "number" } },
            "qd": { "type": "array", "items": { "type": "number" } }
        }
    })
}

fn torque_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "seq": { "type": "integer" },
            "tau": { "type": "array", "items": { "type": "number" } },
            "saturated": { "type": "boolean" }
        }
    })
}

fn telemetry_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "seq": { "type": "integer" },
            "note": { "type": ["string", "null"] }
        }
    })
}

const T0_NS: u64 = 123_456_789_000;
const PERIOD_NS: u64 = 1_000_000;

#[test]
fn three_channels_of_a_thousand_messages_read_back_in_order() {
    let dir = temp_dir("three-channels");
    let path = dir.join("run.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    let state = rec
        .add_channel("/state", "nerve.State", &state_schema())
        .unwrap();
    let torque = rec
        .add_channel("/torque", "nerve.Torque", &torque_schema())
        .unwrap();
    let telemetry = rec
        .add_channel("/telemetry", "nerve.Telemetry", &telemetry_schema())
        .unwrap();
    assert_eq!(
        [state, torque, telemetry].len(),
        std::collections::BTreeSet::from([state, torque, telemetry]).len(),
        "distinct channel ids"
    );

    // What the loop would do: per cycle a state, then the torque computed from it 30 µs later,
    // then telemetry; interleaved across channels in file order.
    let mut expected = Vec::new();
    for i in 0..1000u64 {
        let t = T0_NS + i * PERIOD_NS;
        let seq = i as u32 + 1;
        let s = State {
            seq: i + 1,
            t_ns: t,
            q: [0.001 * i as f64, -0.5 + 1e-7 * i as f64],
            qd: [f64::MIN_POSITIVE * i as f64, 1.0 / 3.0],
        };
        let tq = Torque {
            seq: i + 1,
            tau: [i as f64 * 0.25, -(i as f64)],
            saturated: i % 97 == 0,
        };
        let tm = Telemetry {
            seq: i + 1,
            note: (i % 10 == 0).then(|| format!("cycle {i} ✓ \"quoted\"")),
        };
        rec.write(state, t, seq, &s).unwrap();
        rec.write(torque, t + 30_000, seq, &tq).unwrap();
        rec.write(telemetry, t + 40_000, seq, &tm).unwrap();
        for (topic, time, json) in [
            ("/state", t, serde_json::to_vec(&s).unwrap()),
            ("/torque", t + 30_000, serde_json::to_vec(&tq).unwrap()),
            ("/telemetry", t + 40_000, serde_json::to_vec(&tm).unwrap()),
        ] {
            expected.push((topic, time, seq, json));
        }
    }
    rec.finish().unwrap();

    let got = read_messages(&path).unwrap();
    assert_eq!(got.len(), 3000);
    for topic in ["/state", "/torque", "/telemetry"] {
        let on_topic: Vec<&RecordedMessage> = got.iter().filter(|m| m.topic == topic).collect();
        assert_eq!(on_topic.len(), 1000, "{topic}");
        assert!(
            on_topic
                .iter()
                .enumerate()
                .all(|(i, m)| m.sequence == i as u32 + 1),
            "{topic}: sequences 1..=1000 in order"
        );
        assert!(
            on_topic
                .windows(2)
                .all(|w| w[1].log_time_ns - w[0].log_time_ns == PERIOD_NS),
            "{topic}: one period apart"
        );
    }
    // Whole-file equality: order across channels, times, sequences and payloads. The payload
    // is compared with what serde_json parses from the JSON text we wrote, not with
    // `to_value(&sample)`: without serde_json's `float_roundtrip` feature its parser may land
    // one ulp off for some f64s (0.013 did), although the text itself is exact.
    for (i, (g, (topic, time, seq, json))) in got.iter().zip(&expected).enumerate() {
        let want = RecordedMessage {
            topic: topic.to_string(),
            log_time_ns: *time,
            sequence: *seq,
            message: serde_json::from_slice(json).unwrap(),
        };
        assert_eq!(*g, want, "message {i}");
    }

    // The file holds exactly the JSON text serde_json wrote (shortest round-trip floats), and
    // publish time is the sample time too.
    let bytes = fs::read(&path).unwrap();
    let raw: Vec<mcap::Message> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(raw.len(), expected.len());
    for (i, (m, (_, time, _, json))) in raw.iter().zip(&expected).enumerate() {
        assert_eq!(m.data.as_ref(), json.as_slice(), "message {i}");
        assert_eq!(m.publish_time, *time, "message {i}");
    }

    assert_eq!(&bytes[..8], mcap::MAGIC, "starts with the MCAP magic");
    assert_eq!(
        &bytes[bytes.len() - 8..],
        mcap::MAGIC,
        "ends with the MCAP magic"
    );

    // The summary Foxglove relies on to seek: channels with their encodings and schemas,
    // statistics, and chunk indexes of uncompressed chunks.
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, 3000);
    assert_eq!(stats.channel_count, 3);
    assert_eq!(stats.schema_count, 3);
    assert_eq!(stats.message_start_time, T0_NS);
    assert_eq!(stats.message_end_time, T0_NS + 999 * PERIOD_NS + 40_000);
    assert!(!summary.chunk_indexes.is_empty());
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression.is_empty())
    );
    let channel = &summary.channels[&state];
    assert_eq!(channel.topic, "/state");
    assert_eq!(channel.message_encoding, "json");
    let schema = channel.schema.as_ref().unwrap();
    assert_eq!(schema.name, "nerve.State");
    assert_eq!(schema.encoding, "jsonschema");
    assert_eq!(
        serde_json::from_slice::<Value>(&schema.data).unwrap(),
        state_schema()
    );

    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_recording_with_no_messages_is_still_valid() {
    let dir = temp_dir("empty");
    let path = dir.join("empty.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    rec.add_channel("/verdict", "nerve.Verdict", &json!({ "type": "object" }))
        .unwrap();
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
    let id = rec
        .add_channel("/state", "nerve.State", &state_schema())
        .unwrap();
    let err = rec.write(id + 100, 1, 7, &json!({})).unwrap_err();
    let text = err.to_string();
    assert!(text.contains(&*path.to_string_lossy()), "{text}");
    assert!(text.contains("message 7"), "{text}");
    // The recorder is still usable after a rejected write.
    rec.write(id, 1, 1, &json!({ "seq": 1 })).unwrap();
    rec.finish().unwrap();
    assert_eq!(read_messages(&path).unwrap().len(), 1);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_topic_is_registered_once() {
    let dir = temp_dir("duplicate");
    let path = dir.join("run.mcap");
    let mut rec = McapRecorder::create(&path).unwrap();
    rec.add_channel("/state", "nerve.State", &state_schema())
        .unwrap();
    let err = rec
        .add_channel("/state", "nerve.Other", &json!({}))
        .unwrap_err();
    assert!(
        matches!(err, RecordingError::DuplicateTopic { .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("\"/state\""), "{err}");
    rec.finish().unwrap();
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
    let id = rec
        .add_channel("/state", "nerve.State", &state_schema())
        .unwrap();
    for i in 0..100 {
        rec.write(id, i, i as u32, &json!({ "seq": i })).unwrap();
    }
    rec.finish().unwrap();
    let bytes = fs::read(&cut).unwrap();
    fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = read_messages(&cut).unwrap_err();
    assert!(err.to_string().contains(&*cut.to_string_lossy()), "{err}");

    fs::remove_dir_all(&dir).unwrap();
}

//! Every recording a run writes (recording.mcap, the finished recording-NNNN.mcap segments,
//! flight-recorder.mcap) read by the readers people open MCAP files with: npm's @mcap/core
//! McapIndexedReader (Foxglove's reader for an indexed file; each message decoded by
//! Foxglove's ROS 2 CDR decoder) and PyPI's mcap make_reader on a file (its SeekingReader),
//! both through the summary's chunk indexes and the chunks' message indexes. Each must read
//! every message nerve's own reader reads. The readers are the scripts in tools/mcap-readers,
//! with the packages tools/setup.sh installs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use nerve_report::recording::read_messages;

use crate::harness::{Scratch, cell, json, namespace, nerve, realtime_lock, text};

/// Messages per topic, of one file.
type Counts = BTreeMap<String, u64>;

/// What a reader read of one file: the chunks its summary indexes, and the messages.
#[derive(Debug)]
struct Read {
    chunks: u64,
    messages: Counts,
}

fn readers_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/mcap-readers")
}

/// Whether `program ARGS` runs in the readers' directory and exits 0.
fn succeeds(program: &str, args: &[&str]) -> bool {
    Command::new(program)
        .args(args)
        .current_dir(readers_dir())
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Runs a reader script on `files` and returns, per file, what it read or its error.
fn read_with(
    program: &str,
    script: &str,
    files: &[PathBuf],
) -> BTreeMap<String, Result<Read, String>> {
    let out = Command::new(program)
        .arg(readers_dir().join(script))
        .args(files)
        .output()
        .unwrap_or_else(|e| panic!("{program} {script}: {e}"));
    let stdout = text(&out.stdout);
    let results: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_else(|e| {
        panic!(
            "{program} {script} printed no JSON ({e}), exit {:?}:\n{stdout}\n{}",
            out.status.code(),
            text(&out.stderr)
        )
    });
    files
        .iter()
        .map(|file| {
            let key = file.to_str().unwrap();
            let result = &results[key];
            let read = match (&result["messages"], &result["error"]) {
                (serde_json::Value::Object(m), _) => Ok(Read {
                    chunks: result["chunks"].as_u64().unwrap(),
                    messages: m
                        .iter()
                        .map(|(topic, n)| (topic.clone(), n.as_u64().unwrap()))
                        .collect(),
                }),
                (_, serde_json::Value::String(e)) => Err(format!("{}: {e}", result["reader"])),
                _ => Err(format!("no result: {result}")),
            };
            (key.to_owned(), read)
        })
        .collect()
}

/// What nerve's own reader (every chunk in file order, CRCs checked) reads of `file`.
fn nerve_counts(file: &Path) -> Counts {
    let mut counts = Counts::new();
    for m in read_messages(file).unwrap() {
        *counts.entry(m.topic).or_default() += 1;
    }
    counts
}

/// `counts` without the topics it read nothing of (a segment may hold no verdict: they are
/// recorded when they change).
fn nonzero(counts: &Counts) -> Counts {
    counts
        .iter()
        .filter(|(_, n)| **n > 0)
        .map(|(t, n)| (t.clone(), *n))
        .collect()
}

#[test]
fn every_recording_of_a_run_reads_whole_in_mcap_core_and_in_python_mcap() {
    if !nerve_testkit::precondition(
        succeeds("node", &["--version"]) && succeeds("npm", &["ls", "--all"]),
        "node with tools/mcap-readers' npm packages (tools/setup.sh)",
    ) || !nerve_testkit::precondition(
        succeeds(
            "python3",
            &[
                "-c",
                "import sys; from importlib.metadata import version; sys.exit(version('mcap') != '1.2.2')",
            ],
        ),
        "python3 with mcap 1.2.2 (tools/setup.sh)",
    ) {
        return;
    }
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("recording-readers");
    let ns = namespace("recording-readers");
    // 8 s in 3 s segments: two finished ones of two 1 MiB chunks or more each, and the
    // current one. The tracking bound is far below the paper cell's error, so the run
    // safe-stops when the grace period ends, in the last segment, and the flight recorder
    // (5 s, two chunks) is saved; the plant brakes to the end of the run.
    let cell = cell(
        &scratch,
        "readers",
        "paper-two-link.toml",
        "[plant]\nmax_missed_cycles = 200\n[loop]\nduration_s = 8.0\n[supervisor]\nheartbeat_timeout_ms = 1000.0\nplant_timeout_ms = 2000.0\nrecording_rotate_s = 3.0\nflight_recorder_s = 5.0\nmax_tracking_error = 1e-5\ngrace_s = 6.5\n",
    );
    let out = scratch.path("run");
    let run = nerve(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    assert_eq!(
        json(&out.join("summary.json"))["safe_stop"]["reason"],
        "tracking_error"
    );

    let mut files: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    let names: Vec<_> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "flight-recorder.mcap",
            "recording-0000.mcap",
            "recording-0001.mcap",
            "recording.mcap"
        ]
    );

    let expected: BTreeMap<String, Counts> = files
        .iter()
        .map(|f| (f.to_str().unwrap().to_owned(), nerve_counts(f)))
        .collect();
    for (file, counts) in &expected {
        for topic in ["/state", "/torque", "/telemetry"] {
            assert!(
                counts.get(topic).is_some_and(|n| *n > 0),
                "{file}: {counts:?}"
            );
        }
    }
    let mut wrong = Vec::new();
    for (program, script) in [("node", "read.mjs"), ("python3", "read.py")] {
        for (file, got) in read_with(program, script, &files) {
            let want = &expected[&file];
            // More than one chunk, so the readers merge chunks by their indexes (the current
            // segment holds only the 1.5 s after the stop).
            let chunks = if file.ends_with("/recording.mcap") {
                1
            } else {
                2
            };
            match got {
                Ok(read) if nonzero(&read.messages) == *want && read.chunks >= chunks => {}
                Ok(read) => wrong.push(format!(
                    "{script} {file}: read {read:?}, holds {want:?} in {chunks}+ chunks"
                )),
                Err(e) => wrong.push(format!("{script} {file}: {e}")),
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

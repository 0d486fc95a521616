//! A service runs until it is stopped: bounded memory and a bounded run directory over a
//! long run, and a run without a set duration.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::harness::{SIGTERM, Scratch, cell, json, namespace, realtime_lock, start, text};

/// Resident memory of `pid` in KiB, from /proc (None once it has exited).
fn rss_kib(pid: &str) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// `nerve run`'s children by role (plant, controller, supervisor).
fn children(parent: u32) -> Vec<(String, String)> {
    std::fs::read_to_string(format!("/proc/{parent}/task/{parent}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|pid| {
            let cmdline = std::fs::read_to_string(format!("/proc/{pid}/cmdline")).ok()?;
            Some((cmdline.split('\0').nth(1)?.to_owned(), pid.to_owned()))
        })
        .collect()
}

/// The bytes of every file in `dir`.
fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok()?.metadata().ok())
                .filter(|m| m.is_file())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

fn files_matching(dir: &Path, prefix: &str, suffix: &str) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| Some(e.ok()?.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with(prefix) && n.ends_with(suffix))
        .collect();
    names.sort();
    names
}

/// One sample of the run: its progress (cycles) and every process's resident memory.
struct Sample {
    cycles: u64,
    rss_kib: Vec<(String, u64)>,
    dir_bytes: u64,
}

#[test]
fn a_ten_minute_run_keeps_every_process_flat_in_memory_and_its_directory_bounded() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("long-run");
    // 10 minutes of the paper cell in lockstep (under two minutes here in a debug build), a
    // segment a minute, two finished segments kept.
    let cell = cell(
        &scratch,
        "long",
        "paper-two-link.toml",
        "[loop]\nduration_s = 600.0\n[supervisor]\nrecording_rotate_s = 60.0\nrecording_keep = 2\nhistogram_interval_s = 0.5\n",
    );
    let out = scratch.path("run");
    let ns = namespace("long-run");
    let run = start(&scratch, "run", &cell, &ns, &out, &["--mode", "lockstep"]);
    let parent = run.child.id();
    let mut samples: Vec<Sample> = Vec::new();
    let until = Instant::now() + Duration::from_secs(600);
    while Instant::now() < until {
        let kids = children(parent);
        if kids.is_empty() && !samples.is_empty() {
            break;
        }
        if let Some(live) = std::fs::read(out.join("progress.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        {
            let rss_kib = kids
                .iter()
                .filter_map(|(role, pid)| Some((role.clone(), rss_kib(pid)?)))
                .collect();
            samples.push(Sample {
                cycles: live["cycles"].as_u64().unwrap(),
                rss_kib,
                dir_bytes: dir_bytes(&out),
            });
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let done = run.wait(Duration::from_secs(120));
    let stderr = text(&done.stderr);
    assert_eq!(done.status.code(), Some(0), "{stderr}");
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["cycles"], 600_000, "{summary}");
    assert!(summary["safe_stop"].is_null() && summary["error"].is_null());

    // Memory: after the first minute of the run, while the loop runs (progress lags the
    // loop by an interval; the last minute holds the end-of-run outputs), no process grows
    // by more than 3 MiB, nor by more than 512 KiB over the second half. What this catches is
    // memory sized by the run: a trace or a recording held in memory (tens of MB here), a
    // flight recorder counted in wall time (200 MB in lockstep), a leak of a few bytes a
    // tick (over 480 KB in the second half's 240 000 ticks). The supervisor's live heap is
    // flat (heaptrack, README); its resident memory settles in steps over the first minutes
    // (measured: +1.5 MiB by cycle 250 000 in two runs here, then +0.2 MiB and -0.03 MiB
    // over the second half; a fixed glibc mmap threshold changed neither).
    let loop_phase: Vec<&Sample> = samples
        .iter()
        .filter(|s| (60_000..=540_000).contains(&s.cycles))
        .collect();
    assert!(loop_phase.len() >= 20, "{} samples", loop_phase.len());
    for role in ["plant", "controller", "supervisor"] {
        let series: Vec<(u64, u64)> = loop_phase
            .iter()
            .filter_map(|s| {
                let (_, kib) = s.rss_kib.iter().find(|(r, _)| r == role)?;
                Some((s.cycles, *kib))
            })
            .collect();
        assert!(series.len() >= 20, "{role}: {series:?}");
        let growth = |from_cycle: u64| {
            let later: Vec<u64> = series
                .iter()
                .filter(|(c, _)| *c >= from_cycle)
                .map(|(_, kib)| *kib)
                .collect();
            (later[0], later.iter().copied().max().unwrap())
        };
        let (first, most) = growth(0);
        assert!(
            most <= first + 3 * 1024,
            "{role} grew from {first} KiB to {most} KiB: {series:?}"
        );
        let (half, most_after) = growth(300_000);
        assert!(
            most_after <= half + 512,
            "{role} grew from {half} KiB to {most_after} KiB over the second half: {series:?}"
        );
    }

    // The run directory: the current segment and the newest two finished ones, each with its
    // interval logs, and never more than that on disk. Ten minutes are segments 0 to 9; the
    // run's end (the arm brought to rest after tick 600 000) opens an eleventh.
    let end_seq = json(&out.join("plant-status.json"))["end"]["at_rest_seq"]
        .as_u64()
        .expect("at rest");
    assert!(end_seq > 600_000, "{end_seq}");
    let finished = files_matching(&out, "recording-", ".mcap");
    assert_eq!(finished, ["recording-0008.mcap", "recording-0009.mcap"]);
    assert_eq!(
        files_matching(&out, "roundtrip-", ".hlog"),
        ["roundtrip-0008.hlog", "roundtrip-0009.hlog"]
    );
    let segment = std::fs::metadata(out.join("recording-0008.mcap"))
        .unwrap()
        .len();
    assert!(segment > 1_000_000, "a minute of the cell: {segment} bytes");
    let largest = loop_phase.iter().map(|s| s.dir_bytes).max().unwrap();
    assert!(
        largest <= 4 * segment + 4_000_000,
        "the run directory reached {largest} bytes with {segment}-byte segments"
    );
    // The time series and plots cover the last minute, not the whole run, and are all the
    // end adds.
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let end = dir_bytes(&out);
    assert!(
        end <= 4 * segment + csv.len() as u64 + 8_000_000,
        "{end} bytes at the end"
    );
    assert_eq!(
        csv.lines().count(),
        60_001,
        "header and the last 60 000 ticks, to the end at rest"
    );
    let first_t: f64 = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let expected = (end_seq - 60_000) as f64 / 1000.0;
    assert!(
        (first_t - expected).abs() < 1e-9,
        "{first_t}, not {expected}"
    );
    assert!(summary["model_error"]["m_rms"].is_f64(), "{summary}");
}

#[test]
fn a_run_until_stopped_keeps_current_figures_and_ends_on_sigterm() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("until-stopped");
    let cell = cell(
        &scratch,
        "service",
        "paper-two-link.toml",
        "[loop]\nduration_s = \"until_stopped\"\n[plant]\nmax_missed_cycles = 200\n[supervisor]\nheartbeat_timeout_ms = 1000.0\nplant_timeout_ms = 2000.0\nhistogram_interval_s = 0.25\n",
    );
    let out = scratch.path("run");
    let ns = namespace("until-stopped");
    let run = start(&scratch, "run", &cell, &ns, &out, &[]);
    // A summary of the figures so far appears while the run goes on.
    let until = Instant::now() + Duration::from_secs(30);
    let running = loop {
        assert!(Instant::now() < until, "no summary.json during the run");
        let current = std::fs::read(out.join("summary.json"))
            .ok()
            .map(|b| serde_json::from_slice::<serde_json::Value>(&b).expect("a whole file"));
        if let Some(s) = current.filter(|s| s["cycles"].as_u64() > Some(1000)) {
            break s;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(running["duration_s"].is_null(), "{running}");
    assert!(running["tracking"]["rms"].is_f64(), "{running}");
    run.signal(SIGTERM);
    let done = run.wait(Duration::from_secs(20));
    assert_eq!(done.status.code(), Some(0), "{}", text(&done.stderr));
    let summary = json(&out.join("summary.json"));
    assert!(summary["duration_s"].is_null(), "{summary}");
    assert!(summary["cycles"].as_u64() >= running["cycles"].as_u64());
    assert!(
        summary["safe_stop"].is_null() && summary["error"].is_null(),
        "{summary}"
    );
    assert_eq!(summary["samples"]["state"]["lost"], 0);
    // No second half of a run without an end; the model error is over its time series.
    assert!(summary["tracking"]["rms_second_half"].is_null());
    assert!(summary["model_error"]["m_rms"].is_f64(), "{summary}");
}

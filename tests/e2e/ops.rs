//! Operations: `nerve doctor`, run as a user runs it.

use std::process::Output;

use crate::harness::{Scratch, cell, config, nerve, realtime_lock, text};

/// Every check the doctor makes without measuring, in its order.
const STATIC_CHECKS: &[&str] = &[
    "kernel",
    "rt_throttling",
    "rt_cgroup",
    "rt_cgroup_systemd",
    "cpu_affinity",
    "cpu_isolation",
    "cpu_frequency",
    "cpu_idle",
    "dma_latency",
    "rlimit_rtprio",
    "rlimit_memlock",
    "cap_sys_nice",
    "cap_ipc_lock",
    "shm",
    "stale_ipc",
];

/// The doctor's exit status when the cell cannot run as configured.
const CANNOT_RUN: i32 = 3;

fn doctor_json(scratch: &Scratch, args: &[&str]) -> (Output, serde_json::Value) {
    let mut all = vec!["doctor", "--json"];
    all.extend_from_slice(args);
    let out = nerve(&scratch.dir, &all);
    let value: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "doctor --json printed no JSON ({e}):\n{}\n{}",
            text(&out.stdout),
            text(&out.stderr)
        )
    });
    (out, value)
}

fn check<'a>(report: &'a serde_json::Value, id: &str) -> &'a serde_json::Value {
    report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["id"] == id)
        .unwrap_or_else(|| panic!("no check {id}: {report:#}"))
}

#[test]
fn doctor_checks_and_measures_the_paper_cell() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("doctor-paper");
    let paper = config("paper-two-link.toml");
    let (out, report) = doctor_json(&scratch, &[paper.to_str().unwrap(), "--seconds", "0.5"]);

    let ids: Vec<&str> = report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_str().unwrap())
        .collect();
    assert_eq!(&ids[..STATIC_CHECKS.len()], STATIC_CHECKS);
    for id in ["wake_latency", "deadline_misses", "safe_stop"] {
        assert!(ids.contains(&id), "no measured check {id}: {ids:?}");
    }
    for c in report["checks"].as_array().unwrap() {
        assert!(
            ["ok", "warn", "fail"].contains(&c["verdict"].as_str().unwrap()),
            "{c}"
        );
        assert!(!c["found"].as_str().unwrap().is_empty(), "{c}");
    }
    let m = &report["measurement"];
    assert!(m["cycles"].as_u64().unwrap() >= 400, "{m}");
    assert_eq!(m["budget_ns"], 800_000);
    assert_eq!(m["stall_limit_ns"], 9_800_000, "10 misses at 1 kHz");
    assert!(m["p50_ns"].as_u64().unwrap() <= m["max_ns"].as_u64().unwrap());
    // The exit status follows the verdict, and the JSON says which it is.
    let can_run = report["can_run"].as_bool().unwrap();
    let any_fail = report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .any(|c| c["verdict"] == "fail");
    assert_eq!(can_run, !any_fail);
    let code = out.status.code().unwrap();
    assert_eq!(
        code,
        if can_run { 0 } else { CANNOT_RUN },
        "{}",
        text(&out.stderr)
    );
    assert_eq!(report["exit_code"], code);
    assert!(
        report["one_line"]
            .as_str()
            .unwrap()
            .starts_with("nerve doctor: paper-two-link")
    );
}

#[test]
fn doctor_text_is_one_line_per_check() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("doctor-text");
    // Without a cell: the paper cell.
    let out = nerve(&scratch.dir, &["doctor", "--seconds", "0.2"]);
    let stdout = text(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert!(
        lines[0].starts_with("nerve doctor: paper-two-link at 1000 Hz: deadline budget 800.0 us"),
        "{stdout}"
    );
    let verdicts = lines
        .iter()
        .filter(|l| {
            ["  ok ", "  warn ", "  fail "]
                .iter()
                .any(|v| l.starts_with(v))
        })
        .count();
    assert_eq!(verdicts, STATIC_CHECKS.len() + 3, "{stdout}");
    assert!(
        lines.iter().any(|l| l.starts_with("  measured 0.2 s")),
        "{stdout}"
    );
    assert!(
        lines
            .last()
            .unwrap()
            .starts_with("nerve doctor: paper-two-link"),
        "{stdout}"
    );
}

#[test]
fn doctor_fails_a_cell_that_cannot_get_its_cpu() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("doctor-cpu");
    let path = cell(
        &scratch,
        "pinned-away",
        "paper-two-link.toml",
        "[loop]\nrate_hz = 1000.0\nduration_s = 10.0\nrequire_rt = true\n\
         [loop.plant]\nwait = \"sleep\"\npriority = 80\ncpu = 4095\n",
    );
    let (out, report) = doctor_json(&scratch, &[path.to_str().unwrap(), "--seconds", "0.1"]);
    assert_eq!(out.status.code(), Some(CANNOT_RUN), "{}", text(&out.stderr));
    let affinity = check(&report, "cpu_affinity");
    assert_eq!(affinity["verdict"], "fail");
    assert!(
        affinity["found"]
            .as_str()
            .unwrap()
            .contains("CPU 4095 (plant) is not online"),
        "{affinity}"
    );
    assert!(
        report["one_line"]
            .as_str()
            .unwrap()
            .contains("cannot run as configured here: CPU affinity: CPU 4095"),
        "{report:#}"
    );
    // The measurement ran without the pin and says so.
    assert_eq!(report["measurement"]["as_configured"], false);
}

#[test]
fn doctor_does_not_measure_a_lockstep_cell() {
    let scratch = Scratch::new("doctor-lockstep");
    let path = cell(
        &scratch,
        "stepped",
        "paper-two-link.toml",
        "[loop]\nrate_hz = 1000.0\nduration_s = 10.0\nmode = \"lockstep\"\n",
    );
    let (out, report) = doctor_json(&scratch, &[path.to_str().unwrap()]);
    assert!(report["measurement"].is_null(), "{report:#}");
    // Lockstep asks for no SCHED_FIFO, so nothing about priorities can fail.
    assert_eq!(check(&report, "rlimit_rtprio")["verdict"], "ok");
    assert!(
        text(&out.stderr).contains("lockstep"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn doctor_rejects_a_bad_measurement_length() {
    let scratch = Scratch::new("doctor-seconds");
    let out = nerve(&scratch.dir, &["doctor", "--seconds", "0"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("--seconds"),
        "{}",
        text(&out.stderr)
    );
}

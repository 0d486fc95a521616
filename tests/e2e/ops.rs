//! Operations: `nerve doctor` and `nerve units`, run as a user runs them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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

// ---- nerve units ---------------------------------------------------------------------

/// A unit file as systemd reads it: continued lines joined, comments dropped, settings
/// per section in order.
fn parse_unit(path: &Path) -> BTreeMap<String, Vec<(String, String)>> {
    let raw = std::fs::read_to_string(path).unwrap();
    let joined = raw.replace("\\\n", " ");
    let mut sections: BTreeMap<String, Vec<(String, String)>> = BTreeMap::new();
    let mut current = String::new();
    for line in joined.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = name.to_owned();
            continue;
        }
        let (key, value) = line.split_once('=').unwrap_or_else(|| panic!("{line}"));
        sections
            .entry(current.clone())
            .or_default()
            .push((key.to_owned(), value.to_owned()));
    }
    sections
}

fn value<'a>(
    unit: &'a BTreeMap<String, Vec<(String, String)>>,
    section: &str,
    key: &str,
) -> &'a str {
    unit[section]
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
        .unwrap_or_else(|| panic!("no {key}= in [{section}]: {unit:?}"))
}

fn generate(scratch: &Scratch, cell: &Path, dir: &str, extra: &[&str]) -> PathBuf {
    let out_dir = scratch.path(dir);
    let mut args = vec![
        "units",
        cell.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = nerve(&scratch.dir, &args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    out_dir
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    files
}

/// `systemd-analyze verify` on every file; any output at all is a finding.
fn verify(files: &[PathBuf], user: bool, runtime_dir: &Path) -> Option<String> {
    let mut command = Command::new("systemd-analyze");
    if user {
        // The user manager's paths need a runtime directory; no manager is started.
        command.arg("--user").env("XDG_RUNTIME_DIR", runtime_dir);
    }
    let out = match command.arg("verify").args(files).output() {
        Ok(out) => out,
        Err(e) => {
            let why = format!("systemd-analyze cannot run: {e}");
            if std::env::var_os("NERVE_ALLOW_SKIP").is_some() {
                eprintln!("skipped (NERVE_ALLOW_SKIP): {why}");
                return None;
            }
            panic!("{why} (install systemd, or set NERVE_ALLOW_SKIP=1 to skip this check)");
        }
    };
    let said = format!("{}{}", text(&out.stdout), text(&out.stderr));
    assert!(
        out.status.success() && said.is_empty(),
        "systemd-analyze verify:\n{said}"
    );
    Some(said)
}

/// A cell exercising every setting: pinned CPUs, a spin wait, other priorities.
fn pinned_cell(scratch: &Scratch) -> PathBuf {
    cell(
        scratch,
        "pinned",
        "paper-two-link.toml",
        "[loop]\nrate_hz = 1000.0\nduration_s = 10.0\nstart_timeout_s = 20.0\n\
         [loop.plant]\nwait = \"sleep\"\npriority = 85\ncpu = 1\n\
         [loop.controller]\nwait = \"spin\"\npriority = 84\ncpu = 0\n",
    )
}

#[test]
fn every_generated_unit_passes_systemd_analyze_verify() {
    let scratch = Scratch::new("units-verify");
    let runtime_dir = scratch.path("xdg-runtime");
    std::fs::create_dir_all(&runtime_dir).unwrap();
    let lockstep = cell(
        &scratch,
        "stepped",
        "paper-two-link.toml",
        "[loop]\nrate_hz = 1000.0\nduration_s = 10.0\nmode = \"lockstep\"\n",
    );
    let cells = [
        config("paper-two-link.toml"),
        pinned_cell(&scratch),
        lockstep,
    ];
    for (i, cell) in cells.iter().enumerate() {
        for user in [false, true] {
            let dir = format!("units-{i}-{user}");
            let extra: &[&str] = if user { &["--user"] } else { &[] };
            let generated = files(&generate(&scratch, cell, &dir, extra));
            assert_eq!(generated.len(), if user { 4 } else { 6 }, "{generated:?}");
            verify(&generated, user, &runtime_dir);
        }
    }
}

#[test]
fn units_carry_the_cells_settings() {
    let scratch = Scratch::new("units-settings");
    let cell = pinned_cell(&scratch);
    let dir = generate(&scratch, &cell, "units", &["--namespace", "ops-ns"]);
    let plant = parse_unit(&dir.join("nerve-pinned-plant.service"));
    assert_eq!(value(&plant, "Service", "Type"), "notify");
    assert_eq!(value(&plant, "Service", "WatchdogSec"), "2s");
    assert_eq!(value(&plant, "Service", "CPUSchedulingPolicy"), "fifo");
    assert_eq!(value(&plant, "Service", "CPUSchedulingPriority"), "85");
    assert_eq!(value(&plant, "Service", "LimitRTPRIO"), "85");
    assert_eq!(value(&plant, "Service", "CPUAffinity"), "1");
    assert_eq!(value(&plant, "Service", "LimitMEMLOCK"), "infinity");
    assert_eq!(value(&plant, "Service", "Restart"), "on-failure");
    assert_eq!(value(&plant, "Service", "RestartPreventExitStatus"), "2");
    assert_eq!(value(&plant, "Service", "TimeoutStartSec"), "35s");
    assert_eq!(value(&plant, "Service", "Slice"), "nerve.slice");
    assert_eq!(value(&plant, "Unit", "BindsTo"), "nerve-pinned.target");
    assert_eq!(value(&plant, "Unit", "PartOf"), "nerve-pinned.target");
    let exec: Vec<&str> = value(&plant, "Service", "ExecStart").split(' ').collect();
    assert_eq!(exec[0], env!("CARGO_BIN_EXE_nerve"));
    assert!(Path::new(exec[0]).is_absolute());
    assert_eq!(exec[1], "plant");
    assert_eq!(Path::new(exec[2]), cell.canonicalize().unwrap());
    assert_eq!(&exec[3..6], ["--namespace", "ops-ns", "--out"]);
    assert!(
        Path::new(exec[6]).is_absolute() && exec[6].ends_with("runs/pinned"),
        "{exec:?}"
    );
    let controller = parse_unit(&dir.join("nerve-pinned-controller.service"));
    assert_eq!(value(&controller, "Service", "CPUSchedulingPriority"), "84");
    assert_eq!(value(&controller, "Service", "CPUAffinity"), "0");
    let target = parse_unit(&dir.join("nerve-pinned.target"));
    assert_eq!(
        value(&target, "Unit", "Wants"),
        "nerve-pinned-supervisor.service nerve-pinned-controller.service nerve-pinned-plant.service"
    );
    let slice = parse_unit(&dir.join("nerve.slice"));
    assert_eq!(value(&slice, "Slice", "DisableControllers"), "cpu cpuacct");

    // Lockstep runs under normal scheduling: no SCHED_FIFO in its units.
    let lockstep = cell_file(&scratch, "mode = \"lockstep\"\n");
    let dir = generate(&scratch, &lockstep, "lockstep-units", &[]);
    let plant = parse_unit(&dir.join("nerve-stepped2-plant.service"));
    assert!(
        !plant["Service"]
            .iter()
            .any(|(k, _)| k.starts_with("CPUScheduling"))
    );
}

fn cell_file(scratch: &Scratch, loop_extra: &str) -> PathBuf {
    cell(
        scratch,
        "stepped2",
        "paper-two-link.toml",
        &format!("[loop]\nrate_hz = 1000.0\nduration_s = 10.0\n{loop_extra}"),
    )
}

/// The words of every `systemd-run` line in `script`, as a POSIX shell splits them: the
/// script runs with `systemd-run` and `systemctl` replaced by functions that print their
/// arguments.
fn systemd_run_calls(script: &str) -> Vec<Vec<String>> {
    let prelude = "systemd_run_call() { for a in \"$@\"; do printf '%s\\036' \"$a\"; done; printf '\\035'; }\n";
    let body = script.replace("systemd-run ", "systemd_run_call ");
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!("{prelude}{body}"))
        .output()
        .expect("sh runs");
    assert!(out.status.success(), "sh: {}", text(&out.stderr));
    text(&out.stdout)
        .split('\u{1d}')
        .filter(|call| !call.is_empty())
        .map(|call| {
            call.split('\u{1e}')
                .filter(|w| !w.is_empty())
                .map(str::to_owned)
                .collect()
        })
        .collect()
}

#[test]
fn systemd_run_lines_parse_back_to_the_units_properties() {
    let scratch = Scratch::new("units-run");
    let cell = pinned_cell(&scratch);
    let dir = generate(&scratch, &cell, "units", &[]);
    let out = nerve(
        &scratch.dir,
        &["units", cell.to_str().unwrap(), "--systemd-run"],
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let calls = systemd_run_calls(&text(&out.stdout));
    assert_eq!(calls.len(), 3, "{calls:?}");
    // Settings naming units a transient service does not have.
    let file_only = ["BindsTo", "PartOf", "Requires", "After"];
    for call in &calls {
        let (mut props, mut argv, mut unit) = (Vec::new(), Vec::new(), None);
        for word in call {
            if !argv.is_empty() || !word.starts_with("--") {
                argv.push(word.clone());
            } else if let Some(p) = word.strip_prefix("--property=") {
                let (k, v) = p.split_once('=').unwrap();
                props.push((k.to_owned(), v.to_owned()));
            } else if let Some(u) = word.strip_prefix("--unit=") {
                unit = Some(format!("{u}.service"));
            } else if let Some(s) = word.strip_prefix("--slice=") {
                props.push(("Slice".into(), s.to_owned()));
            } else if let Some(d) = word.strip_prefix("--description=") {
                props.push(("Description".into(), d.to_owned()));
            } else {
                assert!(
                    ["--no-block", "--collect"].contains(&word.as_str()),
                    "{word}"
                );
            }
        }
        let unit = unit.expect("--unit=");
        props.push(("ExecStart".into(), argv.join(" ")));
        let file = parse_unit(&dir.join(&unit));
        let mut expected: Vec<(String, String)> = file["Unit"]
            .iter()
            .chain(&file["Service"])
            .filter(|(k, _)| !file_only.contains(&k.as_str()))
            .cloned()
            .collect();
        expected.sort();
        props.sort();
        assert_eq!(props, expected, "{unit}");
    }
}

#[test]
fn the_budget_unit_gives_a_starved_cgroup_a_budget() {
    let scratch = Scratch::new("units-budget");
    let dir = generate(&scratch, &config("paper-two-link.toml"), "units", &[]);
    let budget = parse_unit(&dir.join("nerve-rt-budget.service"));
    let exec = value(&budget, "Service", "ExecStart");
    let script = exec
        .strip_prefix(":/bin/sh -c '")
        .and_then(|s| s.strip_suffix('\''))
        .unwrap_or_else(|| panic!("{exec}"));
    assert!(
        !script.contains('\''),
        "a quote inside the single-quoted script: {script}"
    );

    // Where this kernel has RT group scheduling (a cgroup v1 cpu hierarchy with
    // cpu.rt_runtime_us) and we may create cgroups, run it as systemd would: in a fresh
    // cgroup, which the kernel gives cpu.rt_runtime_us = 0. Elsewhere it must do nothing.
    let hierarchy = Path::new("/sys/fs/cgroup/cpu");
    let starved = hierarchy.join(format!("nerve-e2e-budget-{}", std::process::id()));
    let rt_groups = hierarchy.join("cpu.rt_runtime_us").exists();
    if !(rt_groups && std::fs::create_dir(&starved).is_ok()) {
        let out = Command::new("sh").arg("-c").arg(script).output().unwrap();
        assert!(out.status.success(), "{}", text(&out.stderr));
        let said = text(&out.stdout);
        assert!(
            said.contains("nothing to do") || said.contains("has cpu.rt_runtime_us"),
            "{said}"
        );
        return;
    }
    struct Remove(PathBuf);
    impl Drop for Remove {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir(&self.0);
        }
    }
    let _remove = Remove(starved.clone());
    let runtime = || std::fs::read_to_string(starved.join("cpu.rt_runtime_us")).unwrap();
    assert_eq!(
        runtime().trim(),
        "0",
        "a new cgroup starts without a budget"
    );
    let procs = starved.join("cgroup.procs");
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!("echo $$ > {} && {script}", procs.display()))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    assert!(
        text(&out.stdout).contains("cpu.rt_runtime_us = "),
        "{}",
        text(&out.stdout)
    );
    let granted: i64 = runtime().trim().parse().unwrap();
    assert!(granted > 0 || granted == -1, "budget {granted}");
    // Running it again changes nothing.
    let again = Command::new("sh")
        .arg("-c")
        .arg(format!("echo $$ > {} && {script}", procs.display()))
        .output()
        .unwrap();
    assert!(
        text(&again.stdout).contains("has cpu.rt_runtime_us"),
        "{}",
        text(&again.stdout)
    );
    assert_eq!(runtime().trim(), granted.to_string());
}

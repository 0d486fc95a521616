//! The real-time service end to end: real processes over iceoryx2, each test in its own
//! namespace, behaviour checked by seq numbers and counts, never by timing maxima.

use std::path::Path;
use std::time::Duration;

use nerve_report::recording::read_messages;

use crate::harness::{
    Proc, SIGKILL, SIGTERM, Scratch, cell, config, json, namespace, nerve, realtime_lock, text,
    wait_for_file,
};

/// Generous deadline handling, so a loaded CI machine does not safe-stop a run that tests
/// something else.
const TOLERANT: &str =
    "[plant]\nmax_missed_cycles = 200\n[supervisor]\nheartbeat_timeout_ms = 1000.0\n";

fn seqs(recording: &Path, topic: &str) -> Vec<u64> {
    read_messages(recording)
        .unwrap()
        .into_iter()
        .filter(|m| m.topic == topic)
        .map(|m| m.message["seq"].as_u64().unwrap())
        .collect()
}

fn start(scratch: &Scratch, role: &str, cell: &Path, ns: &str, out: &Path, extra: &[&str]) -> Proc {
    let mut args = vec![
        role,
        cell.to_str().unwrap(),
        "--namespace",
        ns,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    Proc::start(&scratch.dir, &args)
}

#[test]
fn lockstep_reproduces_the_offline_simulation_exactly() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("lockstep");
    let ns = namespace("lockstep");
    let paper = config("paper-two-link.toml");
    let (sim_out, run_out) = (scratch.path("sim"), scratch.path("run"));
    let sim = nerve(
        &scratch.dir,
        &[
            "sim",
            paper.to_str().unwrap(),
            "--out",
            sim_out.to_str().unwrap(),
            "--no-plots",
        ],
    );
    assert!(sim.status.success(), "{}", text(&sim.stderr));
    let run = nerve(
        &scratch.dir,
        &[
            "run",
            paper.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--namespace",
            &ns,
            "--out",
            run_out.to_str().unwrap(),
        ],
    );
    assert!(
        run.status.success(),
        "exit {:?}: {}",
        run.status,
        text(&run.stderr)
    );
    let (offline, lockstep) = (
        json(&sim_out.join("summary.json")),
        json(&run_out.join("summary.json")),
    );
    assert_eq!(lockstep["mode"], "lockstep");
    assert_eq!(
        lockstep["tracking"], offline["tracking"],
        "tracking metrics differ"
    );
    assert_eq!(
        lockstep["torque"], offline["torque"],
        "torque metrics differ"
    );
    assert_eq!(lockstep["cycles"], offline["cycles"]);
    assert_eq!(lockstep["deadline_misses"], 0);
    assert_eq!(lockstep["samples"]["lost"], 0);
    assert!(lockstep["safe_stop"].is_null());
}

#[test]
fn a_realtime_run_loses_no_sample_ends_normally_and_never_allocates_in_its_cycles() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("realtime");
    let ns = namespace("realtime");
    let cell = cell(&scratch, "rt", "paper-two-link.toml", TOLERANT);
    let out = scratch.path("run");
    let run = nerve(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--duration",
            "3",
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    let stdout = text(&run.stdout);
    assert!(
        stdout.contains("wake_latency") && stdout.contains("roundtrip"),
        "{stdout}"
    );

    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["mode"], "realtime");
    assert_eq!(summary["cycles"], 3000);
    assert_eq!(summary["samples"]["lost"], 0);
    assert_eq!(
        summary["samples"]["published"],
        summary["samples"]["received"]
    );
    assert!(summary["safe_stop"].is_null());
    for name in [
        "wake_latency",
        "cycle_period",
        "roundtrip",
        "controller_compute",
    ] {
        assert!(
            summary["timing"][name]["count"].as_u64().unwrap() > 2000,
            "{name}: {}",
            summary["timing"][name]
        );
        let log = std::fs::read_to_string(out.join(format!("{name}.hlog"))).unwrap();
        assert!(
            log.contains("#[StartTime:")
                && log
                    .lines()
                    .filter(|l| !l.starts_with('#') && !l.starts_with('"'))
                    .count()
                    >= 3
        );
    }
    // Every state from 0 to the final one, in order, in the recording.
    let states = seqs(&out.join("recording.mcap"), "/state");
    assert_eq!(states, (0..=3000).collect::<Vec<_>>());
    assert!(seqs(&out.join("recording.mcap"), "/verdict").len() >= 2990);
    // The same time series and plots as `nerve sim`, rebuilt from the recording, and the
    // latency percentile plot.
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3001, "header and one row per tick");
    for png in ["tracking.png", "error.png", "estimates.png", "latency.png"] {
        assert!(
            std::fs::read(out.join(png))
                .unwrap()
                .starts_with(b"\x89PNG"),
            "{png}"
        );
    }

    for status in [
        "plant-status.json",
        "controller-status.json",
        "supervisor-status.json",
    ] {
        assert_eq!(json(&out.join(status))["cycle_allocations"], 0, "{status}");
    }
}

#[test]
fn killing_the_controller_safe_stops_the_plant_within_the_missed_cycle_budget() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("kill-controller");
    let ns = namespace("kill-controller");
    let cell = cell(
        &scratch,
        "kc",
        "paper-two-link.toml",
        "[plant]\nmax_missed_cycles = 3\n[supervisor]\nheartbeat_timeout_ms = 1000.0\n",
    );
    let out = scratch.path("run");
    let supervisor = start(
        &scratch,
        "supervisor",
        &cell,
        &ns,
        &out,
        &["--duration", "20"],
    );
    let controller = start(
        &scratch,
        "controller",
        &cell,
        &ns,
        &out,
        &["--duration", "20"],
    );
    let plant = start(&scratch, "plant", &cell, &ns, &out, &["--duration", "20"]);
    std::thread::sleep(Duration::from_millis(1500));
    controller.signal(SIGKILL);
    let plant_out = plant.wait(Duration::from_secs(15));
    assert_eq!(
        plant_out.status.code(),
        Some(2),
        "{}",
        text(&plant_out.stderr)
    );
    supervisor.wait(Duration::from_secs(15));

    let status = json(&out.join("plant-status.json"));
    assert_eq!(status["safe_stop"]["reason"], "deadline_miss");
    let stop_seq = status["safe_stop"]["seq"].as_u64().unwrap();
    let last_answer = *seqs(&out.join("recording.mcap"), "/torque").last().unwrap();
    assert!(
        stop_seq > last_answer && stop_seq - last_answer <= 3 + 1,
        "stop at seq {stop_seq}, last torque answered seq {last_answer}"
    );
    assert_eq!(status["at_rest"], true);
    assert!(
        status["final_dq"]
            .as_array()
            .unwrap()
            .iter()
            .all(|v| v.as_f64() == Some(0.0))
    );

    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["safe_stop"]["reason"], "deadline_miss");
    assert_eq!(summary["safe_stop"]["seq"], stop_seq);
    // The recording shows the brake: the last states are at rest, flagged as stopped.
    let messages = read_messages(&out.join("recording.mcap")).unwrap();
    let last_state = messages.iter().rev().find(|m| m.topic == "/state").unwrap();
    assert!(
        last_state.message["dq"]
            .as_array()
            .unwrap()
            .iter()
            .all(|v| v.as_f64() == Some(0.0))
    );
    assert_eq!(last_state.message["stop_reason"], "deadline_miss");
    assert!(out.join("flight-recorder.mcap").exists());
    assert!(
        !read_messages(&out.join("flight-recorder.mcap"))
            .unwrap()
            .is_empty()
    );
}

#[test]
fn killing_the_supervisor_safe_stops_the_plant() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("kill-supervisor");
    let ns = namespace("kill-supervisor");
    let cell = cell(
        &scratch,
        "ks",
        "paper-two-link.toml",
        "[plant]\nmax_missed_cycles = 200\n",
    );
    let out = scratch.path("run");
    let supervisor = start(
        &scratch,
        "supervisor",
        &cell,
        &ns,
        &out,
        &["--duration", "20"],
    );
    let _controller = start(
        &scratch,
        "controller",
        &cell,
        &ns,
        &out,
        &["--duration", "20"],
    );
    let plant = start(&scratch, "plant", &cell, &ns, &out, &["--duration", "20"]);
    std::thread::sleep(Duration::from_millis(1500));
    supervisor.signal(SIGKILL);
    let plant_out = plant.wait(Duration::from_secs(15));
    assert_eq!(
        plant_out.status.code(),
        Some(2),
        "{}",
        text(&plant_out.stderr)
    );
    let status = json(&out.join("plant-status.json"));
    assert_eq!(status["safe_stop"]["reason"], "supervisor_silent");
    assert_eq!(status["at_rest"], true);
}

#[test]
fn a_tracking_bound_exceeded_safe_stops_with_reason_and_seq() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("tracking-bound");
    let ns = namespace("tracking-bound");
    // The robust scenario drifts millimetres off the circle after the payload step at 5 s.
    let cell = cell(
        &scratch,
        "tb",
        "paper-two-link-robust.toml",
        &format!("{TOLERANT}max_tracking_error = 0.002\ngrace_s = 2.0\n"),
    );
    let out = scratch.path("run");
    let run = nerve(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
            "--mode",
            "lockstep",
        ],
    );
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    let summary = json(&out.join("summary.json"));
    let stop = &summary["safe_stop"];
    assert_eq!(stop["reason"], "tracking_error", "{summary}");
    let seq = stop["seq"].as_u64().unwrap();
    assert!(seq >= 2000, "not before the grace period: {seq}");
    assert!(
        stop["detail"]
            .as_str()
            .unwrap()
            .contains("exceeded 2.0000e-3"),
        "{stop}"
    );
    assert!(text(&run.stdout).contains("SAFE STOP       tracking_error"));
}

#[test]
fn a_non_finite_torque_safe_stops() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("nan");
    let ns = namespace("nan");
    let cell = cell(
        &scratch,
        "nan",
        "paper-two-link.toml",
        &format!("{TOLERANT}[faults]\nnan_torque_at_s = 0.5\n"),
    );
    let out = scratch.path("run");
    let run = nerve(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--duration",
            "3",
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["safe_stop"]["reason"], "non_finite_torque");
    assert_eq!(summary["safe_stop"]["seq"], 500);
}

#[test]
fn a_controller_that_stops_answering_is_a_deadline_miss() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("silent");
    let ns = namespace("silent");
    let cell = cell(
        &scratch,
        "silent",
        "paper-two-link.toml",
        "[plant]\nmax_missed_cycles = 3\n[faults]\ncontroller_silent_at_s = 0.1\n[supervisor]\nheartbeat_timeout_ms = 1000.0\n",
    );
    let out = scratch.path("run");
    let run = nerve(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--duration",
            "3",
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["safe_stop"]["reason"], "deadline_miss");
    let seq = summary["safe_stop"]["seq"].as_u64().unwrap();
    assert!(
        (102..=104).contains(&seq),
        "three misses from seq 100 (early, so a VM stall before it is unlikely): stop at {seq}"
    );
}

#[test]
fn sigterm_to_nerve_run_ends_it_in_order_with_a_summary() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("sigterm");
    let ns = namespace("sigterm");
    let cell = cell(&scratch, "term", "paper-two-link.toml", TOLERANT);
    let out = scratch.path("run");
    let run = Proc::start(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--duration",
            "60",
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    wait_for_file(&out.join("cell.toml"), Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1500));
    run.signal(SIGTERM);
    let done = run.wait(Duration::from_secs(20));
    assert_eq!(done.status.code(), Some(0), "{}", text(&done.stderr));
    let summary = json(&out.join("summary.json"));
    let cycles = summary["cycles"].as_u64().unwrap();
    assert!(cycles > 100 && cycles < 60_000, "{cycles}");
    assert!(
        summary["safe_stop"].is_null() && summary["error"].is_null(),
        "{summary}"
    );
    assert_eq!(summary["samples"]["lost"], 0);
    // Stopped long before the second half of its 60 s: no second-half error, not a zero.
    assert!(
        summary["tracking"]["rms_second_half"].is_null(),
        "{summary}"
    );
    assert!(
        text(&done.stdout).contains("second half n/a"),
        "{}",
        text(&done.stdout)
    );
}

#[test]
fn after_kill_9_of_all_three_the_next_run_needs_no_clean_up() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("kill-all");
    let ns = namespace("kill-all");
    let cell = cell(&scratch, "ka", "paper-two-link.toml", TOLERANT);
    let first = scratch.path("first");
    let procs = ["supervisor", "controller", "plant"]
        .map(|role| start(&scratch, role, &cell, &ns, &first, &["--duration", "20"]));
    std::thread::sleep(Duration::from_millis(1500));
    for p in &procs {
        p.signal(SIGKILL);
    }
    drop(procs);
    let second = scratch.path("second");
    let run = nerve(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--duration",
            "1",
            "--namespace",
            &ns,
            "--out",
            second.to_str().unwrap(),
        ],
    );
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    assert_eq!(json(&second.join("summary.json"))["cycles"], 1000);
}

#[test]
fn processes_start_in_any_order() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("order");
    let ns = namespace("order");
    let cell = cell(&scratch, "order", "paper-two-link.toml", TOLERANT);
    let out = scratch.path("run");
    let plant = start(&scratch, "plant", &cell, &ns, &out, &["--duration", "1"]);
    std::thread::sleep(Duration::from_millis(300));
    let controller = start(
        &scratch,
        "controller",
        &cell,
        &ns,
        &out,
        &["--duration", "1"],
    );
    std::thread::sleep(Duration::from_millis(300));
    let supervisor = start(
        &scratch,
        "supervisor",
        &cell,
        &ns,
        &out,
        &["--duration", "1"],
    );
    assert_eq!(plant.wait(Duration::from_secs(20)).status.code(), Some(0));
    assert_eq!(
        supervisor.wait(Duration::from_secs(20)).status.code(),
        Some(0)
    );
    assert_eq!(
        controller.wait(Duration::from_secs(20)).status.code(),
        Some(0)
    );
    assert_eq!(json(&out.join("summary.json"))["cycles"], 1000);
}

#[test]
fn another_user_can_neither_write_the_cells_memory_nor_publish_torque() {
    if !nix_is_root() {
        eprintln!("skipped: needs root to start a child of another uid");
        return;
    }
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("uid");
    let ns = namespace("uid");
    let cell = cell(
        &scratch,
        "uid",
        "paper-two-link.toml",
        &format!("{TOLERANT}[loop]\nstart_timeout_s = 5.0\n"),
    );
    let out = scratch.path("run");
    let _supervisor = start(
        &scratch,
        "supervisor",
        &cell,
        &ns,
        &out,
        &["--duration", "2"],
    );
    let plant = start(&scratch, "plant", &cell, &ns, &out, &["--duration", "2"]);
    std::thread::sleep(Duration::from_millis(500));

    // Shared memory and iceoryx2's files are the owner's alone.
    for dir in [
        "/dev/shm",
        "/tmp/iceoryx2",
        "/tmp/iceoryx2/services",
        "/tmp/iceoryx2/nodes",
    ] {
        for entry in std::fs::read_dir(dir).unwrap().flatten() {
            use std::os::unix::fs::MetadataExt;
            let meta = entry.metadata().unwrap();
            if entry.file_name().to_string_lossy().starts_with("iox2_") {
                assert_eq!(
                    meta.mode() & 0o022,
                    0,
                    "{} is writable by others: {:o}",
                    entry.path().display(),
                    meta.mode()
                );
            }
        }
    }
    // A controller of another uid cannot open the cell; the plant never hears a torque and
    // gives up waiting for a controller.
    use std::os::unix::process::CommandExt;
    let intruder = std::process::Command::new(env!("CARGO_BIN_EXE_nerve"))
        .args(["controller", cell.to_str().unwrap(), "--namespace", &ns])
        .uid(65534)
        .gid(65534)
        .current_dir("/")
        .output()
        .unwrap();
    assert_ne!(
        intruder.status.code(),
        Some(0),
        "a foreign controller ran: {}",
        text(&intruder.stderr)
    );
    let plant_out = plant.wait(Duration::from_secs(20));
    assert_eq!(
        plant_out.status.code(),
        Some(1),
        "{}",
        text(&plant_out.stderr)
    );
    assert!(
        text(&plant_out.stderr).contains("no controller"),
        "{}",
        text(&plant_out.stderr)
    );
}

fn nix_is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe extern "C" {
        fn geteuid() -> u32;
    }
    unsafe { geteuid() == 0 }
}

#[test]
fn the_plant_clamps_torque_to_the_robots_limits() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("clamp");
    let ns = namespace("clamp");
    let cell = cell(
        &scratch,
        "clamp",
        "paper-two-link.toml",
        "[robot]\ntorque_limit = [60.0, 20.0]\n",
    );
    let out = scratch.path("run");
    let run = nerve(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--duration",
            "2",
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    let torque = &json(&out.join("summary.json"))["torque"];
    // The controller asks for 251 N m on joint 1 early on (see the offline run); the plant
    // applies at most the limit.
    assert_eq!(torque["max_nm"][0], 60.0);
    assert!(
        torque["max_nm"][1].as_f64().unwrap() <= 20.0
            && torque["min_nm"][1].as_f64().unwrap() >= -20.0,
        "{torque}"
    );
}

#[test]
fn require_rt_refuses_to_start_when_a_setting_cannot_be_applied() {
    let scratch = Scratch::new("require-rt");
    let cell = cell(
        &scratch,
        "strict",
        "paper-two-link.toml",
        "[loop]\nrequire_rt = true\n[loop.plant]\nwait = \"sleep\"\ncpu = 4096\n",
    );
    let out = nerve(
        &scratch.dir,
        &[
            "plant",
            cell.to_str().unwrap(),
            "--namespace",
            &namespace("require-rt"),
        ],
    );
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("loop.require_rt = true") && stderr.contains("CPU 4096 does not exist"),
        "{stderr}"
    );
}

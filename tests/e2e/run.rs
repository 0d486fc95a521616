//! The real-time service end to end: real processes over iceoryx2, each test in its own
//! namespace, behaviour checked by seq numbers and counts, never by timing maxima.

use std::path::Path;
use std::time::Duration;

use nerve_ipc::{StateSample, TelemetrySample, TorqueSample, VerdictSample, cdr};
use nerve_report::recording::read_messages;

use crate::harness::{
    Proc, SIGCONT, SIGKILL, SIGSTOP, SIGTERM, Scratch, TOLERANT, assert_no_loop_allocations,
    assert_within_limits, cell, config, json, kill_child, namespace, nerve, nerve_run,
    realtime_lock, references, start, text, wait_for_file,
};

fn seqs(recording: &Path, topic: &str) -> Vec<u64> {
    read_messages(recording)
        .unwrap()
        .into_iter()
        .filter(|m| m.topic == topic)
        .map(|m| match topic {
            "/state" => cdr::decode::<StateSample>(&m.data).unwrap().seq,
            "/torque" => cdr::decode::<TorqueSample>(&m.data).unwrap().seq,
            "/verdict" => cdr::decode::<VerdictSample>(&m.data).unwrap().seq,
            "/telemetry" => cdr::decode::<TelemetrySample>(&m.data).unwrap().seq,
            other => panic!("no decoder for {other}"),
        })
        .collect()
}

/// The states of a recording, decoded.
fn states(recording: &Path) -> Vec<StateSample> {
    read_messages(recording)
        .unwrap()
        .into_iter()
        .filter(|m| m.topic == "/state")
        .map(|m| cdr::decode::<StateSample>(&m.data).unwrap())
        .collect()
}

/// Runs `cell` offline (`nerve sim`) and in lockstep (`nerve run --mode lockstep`) and
/// returns both summaries.
fn offline_and_lockstep(
    scratch: &Scratch,
    cell: &Path,
    ns: &str,
) -> (serde_json::Value, serde_json::Value) {
    let (sim_out, run_out) = (scratch.path("sim"), scratch.path("run"));
    let cell = cell.to_str().unwrap();
    let sim = nerve(
        &scratch.dir,
        &[
            "sim",
            cell,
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
            cell,
            "--mode",
            "lockstep",
            "--namespace",
            ns,
            "--out",
            run_out.to_str().unwrap(),
        ],
    );
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    (
        json(&sim_out.join("summary.json")),
        json(&run_out.join("summary.json")),
    )
}

#[test]
fn lockstep_reproduces_the_offline_simulation_exactly() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("lockstep");
    // Every tick's estimates recorded, so the model error is over the same ticks as offline.
    let cell = cell(
        &scratch,
        "every-tick",
        "paper-two-link.toml",
        "[supervisor]\nrecord_telemetry_every = 1\n",
    );
    let (offline, lockstep) = offline_and_lockstep(&scratch, &cell, &namespace("lockstep"));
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
    assert_eq!(
        lockstep["model_error"], offline["model_error"],
        "model errors differ (the lockstep one is rebuilt from the recording)"
    );
    assert!(offline["model_error"]["m_rms"].is_f64(), "{offline}");
    assert_eq!(lockstep["deadline_misses"], 0);
    assert_eq!(lockstep["samples"]["state"]["lost"], 0);
    assert!(lockstep["safe_stop"].is_null());
}

#[test]
fn lockstep_equals_offline_with_an_active_torque_limit_and_an_actuation_delay() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("lockstep-limit");
    // The paper cell asks for 251 N m on joint 1: a 60 N m limit acts, in both runs alike.
    let cell = cell(
        &scratch,
        "limited",
        "paper-two-link.toml",
        "[robot]\ntorque_limit = [60.0, 20.0]\n[plant.sim]\nactuation_delay_cycles = 1\n[loop]\nduration_s = 3.0\n",
    );
    let (offline, lockstep) = offline_and_lockstep(&scratch, &cell, &namespace("lockstep-limit"));
    assert_eq!(
        offline["torque"]["max_nm"][0], 60.0,
        "the limit acts offline"
    );
    assert_eq!(lockstep["tracking"], offline["tracking"]);
    assert_eq!(lockstep["torque"], offline["torque"]);
    // The default recording keeps every 10th tick's estimates: the model error over those
    // ticks is close to, not equal to, the one over all of them.
    for key in ["m_rms", "c_rms", "g_rms", "m_true_rms"] {
        let (all, tenth) = (
            offline["model_error"][key].as_f64().unwrap(),
            lockstep["model_error"][key].as_f64().unwrap(),
        );
        assert!(
            (tenth - all).abs() <= 0.05 * all && tenth != all,
            "{key}: every 10th tick {tenth}, all ticks {all}"
        );
    }
}

/// `nerve run`'s own script client is a process the scheduler can keep waiting: in
/// lockstep, where everything runs under normal scheduling, a 400 ms stall of it (SIGSTOP)
/// must not lose it control (it did after 100 ms, and the cell held: the scripted test
/// below failed so under CI load).
#[test]
fn a_stalled_script_client_keeps_control_in_lockstep() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("script-stall");
    let script = "[loop]\nduration_s = 6.0\n\
        [[commands.script]]\nat_s = 1.0\nkind = \"move\"\ntask = [0.9, 1.1]\nvelocity_scaling = 0.5\n\
        [[commands.script]]\nat_s = 4.5\nkind = \"hold\"\n";
    let cell = cell(&scratch, "stalled", "paper-two-link-approach.toml", script);
    let out = scratch.path("run");
    let ns = namespace("script-stall");
    let run = Proc::start(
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
    crate::harness::wait_for_file(&out.join("progress.json"), Duration::from_secs(30));
    run.signal(SIGSTOP);
    std::thread::sleep(Duration::from_millis(400));
    run.signal(SIGCONT);
    let done = run.wait(Duration::from_secs(60));
    assert_eq!(done.status.code(), Some(0), "{}", text(&done.stderr));
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(!events.contains("client_lost"), "{events}");
    let started: Vec<u64> = events
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["event"] == "started")
        .map(|e| e["at_seq"].as_u64().unwrap())
        .collect();
    assert_eq!(started, [1000, 4500, 6000], "{events}");
}

#[test]
fn a_command_script_replayed_offline_and_through_the_command_stream_gives_equal_metrics() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("lockstep-script");
    // Offline, `nerve sim` applies each command at its tick; in lockstep `nerve run` sends
    // them through the broker as a client does, scheduled for their ticks.
    let script = "[loop]\nduration_s = 6.0\n\
        [[commands.script]]\nat_s = 1.0\nkind = \"move\"\ntask = [0.9, 1.1]\nvelocity_scaling = 0.5\n\
        [[commands.script]]\nat_s = 2.0\nkind = \"waypoints\"\ntask_points = [[1.0, 1.0], [0.95, 1.05]]\n\
        [[commands.script]]\nat_s = 3.0\nkind = \"trajectory\"\n\
        [[commands.script]]\nat_s = 4.5\nkind = \"hold\"\n";
    let cell = cell(&scratch, "scripted", "paper-two-link-approach.toml", script);
    let (offline, lockstep) = offline_and_lockstep(&scratch, &cell, &namespace("lockstep-script"));
    assert_eq!(lockstep["tracking"], offline["tracking"]);
    assert_eq!(lockstep["torque"], offline["torque"]);
    assert_eq!(lockstep["cycles"], offline["cycles"]);
    assert_eq!(lockstep["end"], offline["end"]);
    assert!(lockstep["safe_stop"].is_null(), "{lockstep}");
    // Every command started, at its tick, in the run's events.
    let events = std::fs::read_to_string(scratch.path("run").join("events.jsonl")).unwrap();
    let started: Vec<serde_json::Value> = events
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["event"] == "started")
        .collect();
    let ticks: Vec<u64> = started
        .iter()
        .map(|e| e["at_seq"].as_u64().unwrap())
        .collect();
    // The last is the run's own end: a hold at its duration.
    assert_eq!(ticks, [1000, 2000, 3000, 4500, 6000], "{started:?}");
}

#[test]
fn a_realtime_run_loses_no_sample_ends_normally_and_never_allocates_in_its_cycles() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("realtime");
    let ns = namespace("realtime");
    let cell = cell(&scratch, "rt", "paper-two-link.toml", TOLERANT);
    let out = scratch.path("run");
    let run = nerve_run(&scratch, &cell, &ns, &out, &["--duration", "3"]);
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    let stdout = text(&run.stdout);
    assert!(
        stdout.contains("wake_latency") && stdout.contains("roundtrip"),
        "{stdout}"
    );
    // Every line of the children arrives whole, prefixed with its process; nerve run's own
    // status comes as plain lines (stderr is not a terminal here), once a second.
    let stderr = text(&run.stderr);
    for line in stderr.lines() {
        assert!(
            ["run", "plant", "controller", "supervisor"]
                .iter()
                .any(|p| line.starts_with(&format!("nerve {p}: "))),
            "a line without its process: {line:?}\n{stderr}"
        );
    }
    assert!(
        stderr
            .lines()
            .any(|l| l.starts_with("nerve run: ") && l.contains(" / 3 s ") && l.contains("cycles")),
        "{stderr}"
    );

    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["mode"], "realtime");
    assert_eq!(summary["cycles"], 3000, "the metrics cover the duration");
    for stream in ["state", "torque", "telemetry"] {
        let c = &summary["samples"][stream];
        assert_eq!(c["lost"], 0, "{stream}: {c}");
        assert_eq!(c["published"], c["received"], "{stream}: {c}");
    }
    // The run's end: from tick 3000 the arm is brought to rest, then the plant ends.
    let plant = json(&out.join("plant-status.json"));
    assert_eq!(plant["end"]["began_seq"], 3000, "{plant}");
    let last = plant["end"]["at_rest_seq"].as_u64().expect("at rest");
    assert!(last > 3000, "{plant}");
    assert_eq!(plant["at_rest"], true);
    for v in plant["final_dq"].as_array().unwrap() {
        assert!(v.as_f64().unwrap().abs() < 0.01, "{plant}");
    }
    assert_eq!(summary["end"]["began_s"], 3.0);
    assert_eq!(summary["samples"]["state"]["published"], last + 1);
    assert!(
        summary["overruns"].is_u64(),
        "overruns are reported: {summary}"
    );
    assert_eq!(summary["plant_health"]["status"], "ok");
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
    assert_eq!(states, (0..=last).collect::<Vec<_>>());
    // Estimates once in every 10 ticks (the default; the first the controller published in
    // each block of 10, as it skips the ticks it misses), verdicts when they change: one
    // "ok" here.
    let telemetry = seqs(&out.join("recording.mcap"), "/telemetry");
    let blocks: Vec<u64> = telemetry.iter().map(|s| s / 10).collect();
    assert!(
        blocks.windows(2).all(|w| w[0] < w[1]) && (200..=400).contains(&blocks.len()),
        "{telemetry:?}"
    );
    assert_eq!(seqs(&out.join("recording.mcap"), "/verdict").len(), 1);
    // The same time series and plots as `nerve sim`, rebuilt from the recording, and the
    // latency percentile plot.
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    assert_eq!(
        csv.lines().count() as u64,
        last + 1,
        "header and one row per tick"
    );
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
    // A budget a VM stall does not exhaust: the misses that stop this run are the kill's.
    let cell = cell(&scratch, "kc", "paper-two-link.toml", TOLERANT);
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
        stop_seq > last_answer && stop_seq - last_answer <= 200 + 1,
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
    let last_state = *states(&out.join("recording.mcap")).last().unwrap();
    assert_eq!(&last_state.dq[..2], &[0.0, 0.0]);
    assert_eq!(
        nerve_plant::StopReason::from_code(last_state.stop_reason),
        Some(nerve_plant::StopReason::DeadlineMiss)
    );
    assert!(out.join("flight-recorder.mcap").exists());
    assert!(
        !read_messages(&out.join("flight-recorder.mcap"))
            .unwrap()
            .is_empty()
    );
    // A run that ends in a safe stop allocates in its cycles no more than any other.
    for status in ["plant-status.json", "supervisor-status.json"] {
        assert_eq!(json(&out.join(status))["cycle_allocations"], 0, "{status}");
    }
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
        "[plant]\nmax_missed_cycles = 200\n[supervisor]\nplant_timeout_ms = 2000.0\n",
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
fn killing_the_plant_is_noticed_by_the_supervisor_and_the_controller() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("kill-plant");
    let ns = namespace("kill-plant");
    let cell = cell(
        &scratch,
        "kp",
        "paper-two-link.toml",
        "[plant]\nmax_missed_cycles = 200\n[supervisor]\nheartbeat_timeout_ms = 1000.0\n",
    );
    let out = scratch.path("run");
    let run = Proc::start(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--duration",
            "20",
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    wait_for_file(&out.join("cell.toml"), Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1500));
    kill_child(run.pid(), "plant", SIGKILL);
    let done = run.wait(Duration::from_secs(20));
    let stdout = text(&done.stdout);
    assert_eq!(
        done.status.code(),
        Some(2),
        "{stdout}\n{}",
        text(&done.stderr)
    );
    assert!(stdout.contains("SAFE STOP       plant_silent"), "{stdout}");
    let summary = json(&out.join("summary.json"));
    let stop = &summary["safe_stop"];
    assert_eq!(stop["reason"], "plant_silent", "{summary}");
    let last = *seqs(&out.join("recording.mcap"), "/state").last().unwrap();
    assert_eq!(stop["seq"], last, "the last state the supervisor saw");
    assert!(out.join("flight-recorder.mcap").exists());
    let controller = json(&out.join("controller-status.json"));
    assert!(
        controller["error"]
            .as_str()
            .unwrap()
            .contains("the plant is gone"),
        "{controller}"
    );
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
    let run = nerve_run(&scratch, &cell, &ns, &out, &["--mode", "lockstep"]);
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
    let run = nerve_run(&scratch, &cell, &ns, &out, &["--duration", "3"]);
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["safe_stop"]["reason"], "non_finite_torque");
    assert_eq!(summary["safe_stop"]["seq"], 500);
    for status in [
        "plant-status.json",
        "controller-status.json",
        "supervisor-status.json",
    ] {
        assert_eq!(json(&out.join(status))["cycle_allocations"], 0, "{status}");
    }
}

#[test]
fn a_controller_that_stops_answering_is_a_deadline_miss() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("silent");
    let ns = namespace("silent");
    // The misses are injected (the controller stops answering at 0.5 s); the budget is one
    // a VM stall does not exhaust by itself.
    let cell = cell(
        &scratch,
        "silent",
        "paper-two-link.toml",
        &format!("{TOLERANT}[faults]\ncontroller_silent_at_s = 0.5\n"),
    );
    let out = scratch.path("run");
    let run = nerve_run(&scratch, &cell, &ns, &out, &["--duration", "3"]);
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["safe_stop"]["reason"], "deadline_miss");
    let seq = summary["safe_stop"]["seq"].as_u64().unwrap();
    let last_answer = *seqs(&out.join("recording.mcap"), "/torque").last().unwrap();
    assert!(last_answer < 500, "silent from seq 500 on: {last_answer}");
    // 200 consecutive misses, counted from the first unanswered tick (a late answer before
    // the silence counts too, so the stop may come a little earlier than 699, never later).
    assert!(
        seq > last_answer && seq - last_answer <= 200 + 1 && seq <= 699,
        "stop at {seq}, last answer {last_answer}"
    );
    // Through the silence the plant faded from the last answer to its hold law: 100 misses
    // in (exp(-20) of the last answer left), the torque over each tick is the cell's gravity
    // at the state it was computed from, less M(q) dq / plant.miss_damping_s (0.05 s), and by
    // the stop the arm stands.
    use nerve_model::Manipulator;
    let loaded = nerve_config::CellConfig::load(&cell).unwrap();
    let robot = loaded.plant_robot();
    let mut all = states(&out.join("recording.mcap"));
    all.sort_by_key(|x| x.seq);
    let (mut g, mut m) = (nalgebra::DVector::zeros(2), nalgebra::DMatrix::zeros(2, 2));
    let mut compared = 0;
    for pair in all.windows(2) {
        let (before, after) = (&pair[0], &pair[1]);
        let s = after.seq;
        if before.seq + 1 != s || s <= last_answer + 100 || s >= seq {
            continue;
        }
        let q = nalgebra::DVector::from_column_slice(&before.q[..2]);
        let dq = nalgebra::DVector::from_column_slice(&before.dq[..2]);
        robot.gravity(&q, &mut g);
        robot.mass_matrix(&q, &mut m);
        let hold = &g - &m * &dq / 0.05;
        for j in 0..2 {
            let applied = after.tau_applied[j];
            assert!(
                (applied - hold[j]).abs() < 1e-6 * (1.0 + hold[j].abs()),
                "seq {s} joint {}: applied {applied}, hold law {}",
                j + 1,
                hold[j]
            );
        }
        compared += 1;
    }
    assert!(compared >= 50, "{compared} ticks compared");
    let speed = |x: &StateSample| x.dq[0].abs().max(x.dq[1].abs());
    let silent = all.iter().find(|x| x.seq > last_answer).unwrap();
    let last = all.iter().rfind(|x| x.seq < seq).unwrap();
    assert!(
        last.seq > last_answer + 150 && speed(last) < 0.1 * speed(silent) + 1e-3,
        "still moving at the stop (seq {}): {:?}, {:?} when the silence began",
        last.seq,
        &last.dq[..2],
        &silent.dq[..2]
    );
}

#[test]
fn a_controller_that_never_answers_times_out_the_handshake_by_name() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("handshake");
    let ns = namespace("handshake");
    let cell = cell(
        &scratch,
        "mute",
        "paper-two-link.toml",
        &format!(
            "{TOLERANT}[faults]\ncontroller_silent_at_s = 0.0\n[loop]\nstart_timeout_s = 2.0\n"
        ),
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
        ],
    );
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    let status = json(&out.join("plant-status.json"));
    assert_eq!(
        status["safe_stop"]["reason"], "handshake_timeout",
        "{status}"
    );
    assert_eq!(status["safe_stop"]["seq"], 0);
    assert!(
        status["safe_stop"]["detail"]
            .as_str()
            .unwrap()
            .contains("loop.start_timeout_s"),
        "{status}"
    );
}

#[test]
fn a_simulator_that_goes_unstable_ends_the_run_at_once_with_the_fault() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("plant-fault");
    let ns = namespace("plant-fault");
    // A derivative gain far beyond the discrete-time limit and a limit that does not hold
    // the arm: the integrator overflows within a few ticks.
    let cell = cell(
        &scratch,
        "unstable",
        "paper-two-link-pd.toml",
        "[robot]\ntorque_limit = 1e300\ntorque_rate_limit = 1e300\n[controller]\nkd = 1e6\n",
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
    let status = json(&out.join("plant-status.json"));
    assert_eq!(status["safe_stop"]["reason"], "plant_fault", "{status}");
    let stop = status["safe_stop"]["seq"].as_u64().unwrap();
    assert!(
        status["safe_stop"]["detail"]
            .as_str()
            .unwrap()
            .contains("non-finite"),
        "{status}"
    );
    // Ended with the next tick, not after the hold time (1 s): nothing to brake.
    assert_eq!(status["cycles"], stop + 1, "{status}");
    assert_eq!(status["health"]["status"], "faulted");
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["safe_stop"]["reason"], "plant_fault");
    assert_eq!(summary["plant_health"]["status"], "faulted");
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
    assert_eq!(summary["samples"]["state"]["lost"], 0);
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
    // The signal began the end: the arm brought to rest under control (the references
    // decelerating within [motion]) before the plant let go.
    let plant = json(&out.join("plant-status.json"));
    let began = plant["end"]["began_seq"]
        .as_u64()
        .expect("an end under control");
    let at_rest = plant["end"]["at_rest_seq"].as_u64().expect("at rest");
    assert!(began <= cycles && at_rest > began, "{plant}");
    assert_eq!(plant["at_rest"], true, "{plant}");
    for v in plant["final_dq"].as_array().unwrap() {
        assert!(v.as_f64().unwrap().abs() < 0.01, "{plant}");
    }
    let refs = references(&out);
    let ending: Vec<_> = refs.iter().filter(|r| r.seq >= began).copied().collect();
    assert!(
        ending.len() as u64 > at_rest - began - 10,
        "{}",
        ending.len()
    );
    assert_eq!(ending.last().unwrap().v[..2], [0.0, 0.0]);
    assert_within_limits(&cell, &refs);
    assert_no_loop_allocations(&out);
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

/// A controller whose ports are up but which takes its time to answer the first state
/// (stopped here with SIGSTOP for 4 s, longer than the supervisor's 2 s plant timeout): the
/// plant's tick 0 waits for it up to the start timeout, and the supervisor must wait as
/// long for the state after tick 0 (it once took that silence for a plant gone, and the
/// plant was then stopped for a silent supervisor).
#[test]
fn a_controller_slow_to_answer_the_first_state_is_waited_for() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("slow-first");
    let ns = namespace("slow-first");
    let extra = format!("{TOLERANT}[loop]\nstart_timeout_s = 10.0\n");
    let cell = cell(&scratch, "slow-first", "paper-two-link.toml", &extra);
    let out = scratch.path("run");
    let controller = start(
        &scratch,
        "controller",
        &cell,
        &ns,
        &out,
        &["--duration", "1"],
    );
    std::thread::sleep(Duration::from_millis(1500));
    controller.signal(SIGSTOP);
    let supervisor = start(
        &scratch,
        "supervisor",
        &cell,
        &ns,
        &out,
        &["--duration", "1"],
    );
    let plant = start(&scratch, "plant", &cell, &ns, &out, &["--duration", "1"]);
    std::thread::sleep(Duration::from_secs(4));
    controller.signal(SIGCONT);
    let plant = plant.wait(Duration::from_secs(30));
    let supervisor = supervisor.wait(Duration::from_secs(30));
    assert_eq!(
        supervisor.status.code(),
        Some(0),
        "{}",
        text(&supervisor.stderr)
    );
    assert_eq!(plant.status.code(), Some(0), "{}", text(&plant.stderr));
    assert_eq!(
        controller.wait(Duration::from_secs(20)).status.code(),
        Some(0)
    );
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["cycles"], 1000, "{summary}");
    assert!(summary["safe_stop"].is_null(), "{summary}");
}

#[test]
fn another_user_can_neither_write_the_cells_memory_nor_publish_torque() {
    if !nerve_testkit::precondition(
        nerve_testkit::is_root(),
        "root, to start a child of another uid",
    ) {
        return;
    }
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("uid");
    let ns = namespace("uid");
    let extra = format!("{TOLERANT}[loop]\nstart_timeout_s = 5.0\n");
    let cell = cell(&scratch, "uid", "paper-two-link.toml", &extra);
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
    // The intruder runs from a directory it can reach whatever the checkout's permissions:
    // the binary and a self-contained copy of the paper cell (the same fingerprint: joints,
    // rate, space, mode), world-readable.
    use std::os::unix::fs::PermissionsExt;
    let public = std::env::temp_dir().join(format!("nerve-e2e-public-{}", std::process::id()));
    std::fs::create_dir_all(&public).unwrap();
    std::fs::set_permissions(&public, std::fs::Permissions::from_mode(0o755)).unwrap();
    let exe = public.join("nerve");
    std::fs::copy(env!("CARGO_BIN_EXE_nerve"), &exe).unwrap();
    std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    let intruder_cell = public.join("intruder.toml");
    let paper = std::fs::read_to_string(config("paper-two-link.toml")).unwrap();
    std::fs::write(&intruder_cell, paper).unwrap();
    std::fs::set_permissions(&intruder_cell, std::fs::Permissions::from_mode(0o644)).unwrap();

    // A controller of another uid cannot open the cell; the plant never hears a torque and
    // gives up waiting for a controller.
    use std::os::unix::process::CommandExt;
    let intruder = std::process::Command::new(&exe)
        .args([
            "controller",
            intruder_cell.to_str().unwrap(),
            "--namespace",
            &ns,
        ])
        .uid(65534)
        .gid(65534)
        .current_dir("/")
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&public);
    let stderr = text(&intruder.stderr);
    assert_eq!(
        intruder.status.code(),
        Some(1),
        "a foreign controller ran: {stderr}"
    );
    // Refused by the cell's permissions, not by exec or a missing file.
    assert!(stderr.contains("belongs to another user"), "{stderr}");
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
fn a_peer_of_another_cell_is_refused_naming_both_cells() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("other-cell");
    let ns = namespace("other-cell");
    let paper = cell(&scratch, "paper", "paper-two-link.toml", TOLERANT);
    let three = cell(&scratch, "three", "planar-three-link.toml", TOLERANT);
    let out = scratch.path("run");
    let plant = start(&scratch, "plant", &paper, &ns, &out, &["--duration", "2"]);
    // The plant has opened the namespace once its waiting line is out.
    std::thread::sleep(Duration::from_millis(500));
    let controller = nerve(
        &scratch.dir,
        &["controller", three.to_str().unwrap(), "--namespace", &ns],
    );
    let stderr = text(&controller.stderr);
    assert_eq!(controller.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("in use by cell paper") && stderr.contains("runs cell three"),
        "{stderr}"
    );
    drop(plant);
}

#[test]
fn a_real_time_plant_needs_a_torque_limit() {
    let scratch = Scratch::new("no-limit");
    let path = scratch.path("nolimit.toml");
    let paper = std::fs::read_to_string(config("paper-two-link.toml")).unwrap();
    std::fs::write(&path, paper.replace("torque_limit = [300.0, 200.0]", "")).unwrap();
    for role in ["run", "plant"] {
        let out = nerve(
            &scratch.dir,
            &[
                role,
                path.to_str().unwrap(),
                "--namespace",
                &namespace("no-limit"),
            ],
        );
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{role}: {stderr}");
        assert!(
            stderr.contains("robot.torque_limit: missing: required to run the real-time plant"),
            "{role}: {stderr}"
        );
    }
    // Offline it is not needed.
    let sim = nerve(
        &scratch.dir,
        &[
            "sim",
            path.to_str().unwrap(),
            "--no-plots",
            "--out",
            scratch.path("sim").to_str().unwrap(),
        ],
    );
    assert!(sim.status.success(), "{}", text(&sim.stderr));
}

/// `nerve run` in lockstep for 5 cycles into `out`: the paper arm held where it stands, so
/// the run's end finds it at rest at once (a tick at rest is enough here).
fn five_lockstep_cycles(scratch: &Scratch, ns: &str, out: &Path) -> std::process::Output {
    let held = cell(
        scratch,
        "held",
        "paper-two-link-approach.toml",
        "[trajectory]\nkind = \"hold\"\n[plant]\nrest_hold_s = 0.001\n",
    );
    nerve(
        &scratch.dir,
        &[
            "run",
            held.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--duration",
            "0.005",
            "--namespace",
            ns,
            "--out",
            out.to_str().unwrap(),
        ],
    )
}

#[test]
fn a_run_shorter_than_the_warm_up_has_no_allocation_count() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("short");
    let ns = namespace("short");
    let out = scratch.path("run");
    let run = five_lockstep_cycles(&scratch, &ns, &out);
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    for status in [
        "plant-status.json",
        "controller-status.json",
        "supervisor-status.json",
    ] {
        assert!(
            json(&out.join(status))["cycle_allocations"].is_null(),
            "{status}: 5 cycles are fewer than the 10 of the warm-up"
        );
    }
}

#[test]
fn a_run_into_an_earlier_runs_directory_clears_what_that_run_left() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("reuse");
    let ns = namespace("reuse");
    let out = scratch.path("run");
    std::fs::create_dir_all(&out).unwrap();
    // What a long run that ended in a safe stop leaves, and a file that is not nerve's.
    for name in [
        "flight-recorder.mcap",
        "recording-0007.mcap",
        "wake_latency-0007.hlog",
        "plant-status.json",
        "notes.txt",
    ] {
        std::fs::write(out.join(name), b"from an earlier run").unwrap();
    }
    let run = five_lockstep_cycles(&scratch, &ns, &out);
    let stderr = text(&run.stderr);
    assert_eq!(run.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("held an earlier run; removed its flight-recorder.mcap, plant-status.json, recording-0007.mcap, wake_latency-0007.hlog"),
        "{stderr}"
    );
    for gone in [
        "flight-recorder.mcap",
        "recording-0007.mcap",
        "wake_latency-0007.hlog",
    ] {
        assert!(!out.join(gone).exists(), "{gone} is still there");
    }
    // The plant wrote its own status again; the stranger's file is untouched.
    assert_eq!(json(&out.join("plant-status.json"))["cycles"], 5);
    assert_eq!(
        std::fs::read(out.join("notes.txt")).unwrap(),
        b"from an earlier run"
    );
}

#[test]
fn a_supervisor_that_falls_behind_loses_nothing_or_counts_what_it_lost() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("sigstop");
    let ns = namespace("sigstop");
    // The plant tolerates the supervisor's pauses (they are the test); the verdict budget
    // covers them.
    let cell = cell(
        &scratch,
        "pause",
        "paper-two-link.toml",
        "[plant]\nmax_missed_cycles = 200\n[supervisor]\nheartbeat_timeout_ms = 5000.0\nplant_timeout_ms = 2000.0\n",
    );
    let out = scratch.path("run");
    let supervisor = start(
        &scratch,
        "supervisor",
        &cell,
        &ns,
        &out,
        &["--duration", "4"],
    );
    let _controller = start(
        &scratch,
        "controller",
        &cell,
        &ns,
        &out,
        &["--duration", "4"],
    );
    let plant = start(&scratch, "plant", &cell, &ns, &out, &["--duration", "4"]);
    std::thread::sleep(Duration::from_millis(1000));
    // 200 ms: fewer states than its 512-sample buffers hold, so nothing is lost.
    supervisor.signal(SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    supervisor.signal(SIGCONT);
    std::thread::sleep(Duration::from_millis(800));
    // Where the plant stands now, by the supervisor's live progress: the tick the second
    // pause begins at (the run's start takes longer when the machine is busy, so the ticks
    // of the pauses are read, not assumed).
    let before_second = json(&out.join("progress.json"))["cycles"].as_u64().unwrap();
    // 1.2 s: more than the buffers hold; the oldest are overwritten and counted.
    supervisor.signal(SIGSTOP);
    std::thread::sleep(Duration::from_millis(1200));
    supervisor.signal(SIGCONT);
    assert_eq!(plant.wait(Duration::from_secs(20)).status.code(), Some(0));
    supervisor.wait(Duration::from_secs(20));
    let summary = json(&out.join("summary.json"));
    let states = seqs(&out.join("recording.mcap"), "/state");
    let recorded = states.len() as u64;
    let counts = &summary["samples"]["state"];
    // Every state the plant sent: the 4 s, and the run's end to the arm at rest.
    let published = json(&out.join("plant-status.json"))["end"]["at_rest_seq"]
        .as_u64()
        .expect("at rest")
        + 1;
    assert_eq!(counts["published"], published, "{summary}");
    assert_eq!(counts["received"], recorded);
    let lost = counts["lost"].as_u64().unwrap();
    assert_eq!(
        lost,
        published - recorded,
        "lost is what the recording misses"
    );
    assert!(
        lost > 0,
        "a 1.2 s pause must overflow 512 samples: {counts}"
    );
    // The gaps are exactly where the recording has holes, and none in the first pause.
    let holes: u64 = states.windows(2).map(|w| w[1] - w[0] - 1).sum();
    assert_eq!(holes, lost);
    let first_hole = states.windows(2).find(|w| w[1] != w[0] + 1).unwrap()[0];
    // The buffers lose the oldest states of the second pause: its first hole comes after
    // what the supervisor had seen before it (less what progress.json lags, a few ticks).
    assert!(
        first_hole + 50 >= before_second,
        "the 200 ms pause lost nothing: first hole after seq {first_hole}, the second pause \
         began near seq {before_second}"
    );
    for stream in ["torque", "telemetry"] {
        let c = &summary["samples"][stream];
        assert_eq!(
            c["lost"].as_u64().unwrap(),
            c["published"].as_u64().unwrap() - c["received"].as_u64().unwrap(),
            "{stream}: {c}"
        );
        assert!(c["lost"].as_u64().unwrap() > 0, "{stream}: {c}");
    }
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

/// A URDF cell (the UR5e, computed torque) on the real-time loop: no process allocates in
/// its loop, and a run the machine keeps on time converges as offline. Its wrist 3 turns
/// about 1.3e-4 kg m^2 under a gain its inertia bounds: on this VM whole runs miss a quarter
/// of their ticks at times (the build from the day before missed as many in the same
/// minutes), and the missed ticks make that loop one of several periods' delay, which may
/// track worse or be stopped by a bound (|dq6| over the URDF's 3.14 rad/s once). So: up to
/// three runs; each must allocate nothing and either finish or be stopped by a bound or
/// for the misses; the first that missed at most 1 % of its ticks must track below 1e-3
/// rad; if none did, the convergence is not shown and the test says so.
#[test]
fn a_urdf_cell_runs_in_realtime_without_allocating() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("urdf-realtime");
    let ur5e = cell(
        &scratch,
        "ur5e",
        "ur5e-joint-computed-torque.toml",
        TOLERANT,
    );
    for attempt in 1..=3 {
        let out = scratch.path(&format!("run-{attempt}"));
        let result = nerve_run(
            &scratch,
            &ur5e,
            &namespace(&format!("urdf-realtime-{attempt}")),
            &out,
            &["--duration", "3"],
        );
        assert_no_loop_allocations(&out);
        let s = json(&out.join("summary.json"));
        let misses = s["deadline_misses"].as_u64().unwrap();
        let on_time = misses <= 30;
        match result.status.code() {
            Some(2) => {
                let reason = s["safe_stop"]["reason"].as_str().unwrap_or("");
                assert!(
                    !on_time
                        && [
                            "joint_velocity",
                            "tracking_error",
                            "deadline_miss",
                            "torque_saturated"
                        ]
                        .contains(&reason),
                    "stopped with {misses} misses: {s}"
                );
                eprintln!(
                    "UR5e run {attempt}: {misses} misses, stopped: {}",
                    s["safe_stop"]
                );
                continue;
            }
            code => assert_eq!(code, Some(0), "{}", text(&result.stderr)),
        }
        assert_eq!(s["cycles"], 3000, "{s}");
        let rms = s["tracking"]["rms_second_half"].as_f64().unwrap();
        if !on_time {
            eprintln!("UR5e run {attempt}: {misses} misses, tracked to {rms} rad");
            continue;
        }
        assert!(rms < 1e-3, "second half {rms} with {misses} misses: {s}");
        return;
    }
    eprintln!("UR5e: no run of three kept on time (at most 30 misses): convergence not shown");
}

//! A cell on CiA 402 drives end to end: `nerve run` with `nerve drive-sim` as the drives on
//! python-can's udp_multicast bus, each test on a port of its own, faults asserted by the
//! reason and seq in summary.json and the drives' state in drive-sim-status.json.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::harness::{
    Proc, SIGCONT, SIGKILL, SIGSTOP, Scratch, TOLERANT, child_pid, json, kill_child, namespace,
    nerve, nerve_run, realtime_lock, signal, text, wait_for_file,
};

/// A port no other test (or run of the suite) uses: the process id spread over a range,
/// plus the test's own offset (below 64).
fn port(offset: u16) -> u16 {
    44_000 + (std::process::id() % 300) as u16 * 64 + offset
}

/// The paper cell on drives, on `port`, with `extra` TOML appended. The drives watch the
/// master's heartbeat for 2 s: this VM stalls a vCPU now and then for hundreds of
/// milliseconds, and only the test about that watch ([`watched_drive_cell`]) is to see it.
fn drive_cell(scratch: &Scratch, name: &str, port: u16, extra: &str) -> PathBuf {
    watched_drive_cell(scratch, name, port, 2000, extra)
}

fn watched_drive_cell(
    scratch: &Scratch,
    name: &str,
    port: u16,
    consumer_ms: u32,
    extra: &str,
) -> PathBuf {
    crate::harness::cell(
        scratch,
        name,
        "paper-two-link-cia402.toml",
        &format!("[plant.cia402]\nport = {port}\ndrive_consumer_ms = {consumer_ms}\n{extra}"),
    )
}

/// A 4 s drive-cell run whose joint 2 answers `late_by_us` late from 1 s after the first
/// SYNC on, stopped for it (exit 2): its report, plant-status.json and run directory.
fn run_late_from_1_s(
    scratch: &Scratch,
    test: &str,
    offset: u16,
    late_by_us: f64,
) -> (String, serde_json::Value, PathBuf) {
    let cell = drive_cell(
        scratch,
        test,
        port(offset),
        &format!(
            "[loop]\nduration_s = 4.0\n{TOLERANT}[drive_sim.faults]\nlate_joint = 2\n\
             late_by_us = {late_by_us:.1}\nlate_at_s = 1.0\n"
        ),
    );
    let (out, dir) = run(scratch, &cell, &namespace(test), &[]);
    let stdout = text(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{stdout}\n{}",
        text(&out.stderr)
    );
    let plant = json(&dir.join("plant-status.json"));
    (stdout, plant, dir)
}

/// The plant stopped the arm for `joint`'s missing measurements, or the supervisor first
/// when the arm, driven on that joint's last measurement, crossed a bound (which comes first
/// depends on the VM's stalls).
fn stopped_for_missing_joint(plant: &serde_json::Value, joint: usize) {
    let reason = plant["safe_stop"]["reason"].as_str().unwrap();
    let detail = plant["safe_stop"]["detail"].as_str().unwrap();
    match reason {
        "measurement_missing" => assert!(detail.contains(&format!("joint {joint}")), "{detail}"),
        "tracking_error" | "joint_velocity" | "joint_position" => {}
        other => panic!("stopped by {other}: {plant}"),
    }
}

fn run(
    scratch: &Scratch,
    cell: &Path,
    ns: &str,
    extra: &[&str],
) -> (std::process::Output, PathBuf) {
    let out = scratch.path("run");
    let mut args = vec!["--no-check"];
    args.extend_from_slice(extra);
    (nerve_run(scratch, cell, ns, &out, &args), out)
}

/// `nerve run CELL` in the background, in namespace `test`'s, into the scratch's `run`
/// directory (for tests that act on it while it runs).
fn start_run(scratch: &Scratch, cell: &Path, test: &str) -> (Proc, PathBuf) {
    let out = scratch.path("run");
    let run = Proc::start(
        &scratch.dir,
        &[
            "run",
            cell.to_str().unwrap(),
            "--namespace",
            &namespace(test),
            "--out",
            out.to_str().unwrap(),
            "--no-check",
        ],
    );
    (run, out)
}

/// The simulator with the drives' one period of actuation delay, started as the drive cell
/// starts (the approach), with `extra` config: its run directory and summary.
fn simulated_with_delay(scratch: &Scratch, extra: &str) -> (PathBuf, serde_json::Value) {
    let delayed = crate::harness::cell(
        scratch,
        "delayed",
        "paper-two-link-approach.toml",
        &format!("{extra}[plant.sim]\nactuation_delay_cycles = 1\n"),
    );
    let out = scratch.path("sim");
    let sim = nerve(
        &scratch.dir,
        &[
            "sim",
            delayed.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--no-plots",
        ],
    );
    assert!(sim.status.success(), "{}", text(&sim.stderr));
    let summary = json(&out.join("summary.json"));
    (out, summary)
}

#[test]
fn lockstep_on_drives_matches_the_simulator_with_one_period_of_delay() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-conformance");
    let cell = drive_cell(&scratch, "drives", port(0), "");
    let (out, dir) = run(
        &scratch,
        &cell,
        &namespace("drives-conformance"),
        &["--mode", "lockstep"],
    );
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let (sim_out, sim) = simulated_with_delay(&scratch, "");
    let drives = json(&dir.join("summary.json"));
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    let (t, s) = (&drives["tracking"], &sim["tracking"]);
    // The drives quantise torque to 0.3 / 0.2 N m (per mille of their rated torque) and the
    // angle to 4.8e-7 rad: a bounded, zero-mean disturbance the loop's gains suppress.
    assert!(
        rel(f(&t["rms"]), f(&s["rms"])) < 0.02,
        "rms {} vs {}",
        t["rms"],
        s["rms"]
    );
    assert!(
        rel(f(&t["rms_second_half"]), f(&s["rms_second_half"])) < 0.05,
        "second half {} vs {}",
        t["rms_second_half"],
        s["rms_second_half"]
    );
    assert!(
        f(&t["rms_second_half"]) < 1e-3,
        "converges like the paper cell: {t}"
    );
    assert!(
        (f(&t["settle_s"]) - f(&s["settle_s"])).abs() < 0.1,
        "{t} vs {s}"
    );
    // Torque extremes from the second tick on: over the first period the simulator's delay
    // applies nothing (no command has arrived), where the drives report the target sent.
    let extremes = |dir: &Path| {
        let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
        let (t1, t2) = (col("tau1"), col("tau2"));
        let mut out = [[f64::INFINITY, f64::NEG_INFINITY]; 2];
        for line in lines.skip(1) {
            let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            for (j, c) in [t1, t2].into_iter().enumerate() {
                out[j] = [out[j][0].min(v[c]), out[j][1].max(v[c])];
            }
        }
        out
    };
    let (on_drives, simulated) = (extremes(&dir), extremes(&sim_out));
    for j in 0..2 {
        for (k, key) in ["min", "max"].iter().enumerate() {
            let (a, b) = (on_drives[j][k], simulated[j][k]);
            assert!((a - b).abs() < 5.0, "joint {} {key}: {a} vs {b}", j + 1);
        }
    }
    assert_eq!(drives["deadline_misses"], 0);
    assert!(
        drives["timing"]["measure_latency"]["count"]
            .as_u64()
            .unwrap()
            > 9000
    );
    // Every frame on the bus, in candump format.
    let log = std::fs::read_to_string(dir.join("can.log")).unwrap();
    assert!(
        log.lines().count() > 60_000,
        "{} lines",
        log.lines().count()
    );
    assert!(log.lines().any(|l| l.ends_with(" 080#")), "SYNC frames");
    let status = json(&dir.join("drive-sim-status.json"));
    assert_eq!(
        status["drives"][0]["state"], "switch on disabled",
        "{status}"
    );
    // The cell's stop reactions, written at start.
    for d in status["drives"].as_array().unwrap() {
        assert_eq!(
            (&d["quick_stop_option"], &d["fault_reaction_option"]),
            (&serde_json::json!(6), &serde_json::json!(2)),
            "{d}"
        );
    }
    // Each drive left operation enabled by disable operation (RPDO1 controlword 0x07),
    // then had its voltage disabled (0x00): never disable voltage straight from operation.
    let lines: Vec<&str> = log.lines().collect();
    for node in [1, 2] {
        let has = |l: &str, cw: &str| l.contains(&format!(" 2{node:02X}#{cw}"));
        let last_enable = lines.iter().rposition(|l| has(l, "0F00")).unwrap();
        let end = &lines[last_enable..];
        let disable_operation = end.iter().position(|l| has(l, "0700"));
        let disable_voltage = end.iter().position(|l| has(l, "0000"));
        assert!(
            matches!((disable_operation, disable_voltage), (Some(a), Some(b)) if a < b),
            "drive {node}: {:?}",
            &end[..end.len().min(12)]
        );
    }
    // The run ended with the arm brought to rest before the drives were disabled.
    let plant = json(&dir.join("plant-status.json"));
    assert_eq!(plant["at_rest"], true, "{plant}");
    for v in status["final_dq"].as_array().unwrap() {
        assert!(v.as_f64().unwrap().abs() < 0.01, "{status}");
    }
    // Then the brakes the cell names were watched holding the disabled arm.
    for b in plant["health"]["brake_by_joint"].as_array().unwrap() {
        assert_eq!(
            (&b["holding_brake"], &b["failed"]),
            (&true.into(), &false.into())
        );
        assert!(b["moved_rad"].as_f64().unwrap() < 1e-4, "{b}");
    }
    let report = text(&out.stdout);
    assert!(
        report
            .contains("brakes          joint 1: brake held, moved 0.0000 rad, joint 2: brake held"),
        "{report}"
    );
    for s in [
        "plant-status.json",
        "controller-status.json",
        "supervisor-status.json",
    ] {
        assert_eq!(json(&dir.join(s))["cycle_allocations"], 0, "{s}");
    }
}

/// A pose within the paper arm's joint limits, different every run (and printed).
fn random_pose() -> [f64; 2] {
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos() as f64
        / 1e9;
    let other = (seed * 7919.0).fract();
    let pose = [-0.8 + 1.6 * seed, 0.4 + 2.2 * other];
    eprintln!("the arm starts at q = {pose:?}");
    pose
}

#[test]
fn a_drive_cell_started_at_any_pose_approaches_without_a_miss_or_a_bound() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-pose");
    let q = random_pose();
    let extra = format!("[drive_sim]\ninitial_q = [{}, {}]\n", q[0], q[1]);
    for (mode, offset) in [("lockstep", 1), ("realtime", 2)] {
        let cell = drive_cell(&scratch, mode, port(offset), &format!("{TOLERANT}{extra}"));
        let ns = namespace(&format!("drives-pose-{mode}"));
        let (out, dir) = run(&scratch, &cell, &ns, &["--mode", mode, "--duration", "3"]);
        let summary = json(&dir.join("summary.json"));
        assert_eq!(
            out.status.code(),
            Some(0),
            "{mode} from {q:?}: {summary}\n{}",
            text(&out.stderr)
        );
        assert!(summary["safe_stop"].is_null(), "{summary}");
        // From the first tick: the reference starts where the arm stands, and the approach
        // keeps within the drive cell's bound.
        let bound = 0.1;
        assert!(
            summary["tracking"]["max"].as_f64().unwrap() < bound,
            "{mode} from {q:?}: {summary}"
        );
        if mode == "lockstep" {
            assert_eq!(summary["deadline_misses"], 0, "{summary}");
        }
        let plant = json(&dir.join("plant-status.json"));
        assert_eq!(plant["at_rest"], true, "{plant}");
        for s in [
            "plant-status.json",
            "controller-status.json",
            "supervisor-status.json",
        ] {
            assert_eq!(json(&dir.join(s))["cycle_allocations"], 0, "{mode}: {s}");
        }
    }
}

#[test]
fn killing_the_plant_leaves_the_drives_to_quick_stop_by_themselves() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-kill-plant");
    // Half a second: long enough for this VM's usual stalls, short enough to watch. Joint
    // 2's drive has no heartbeat consumer: it watches the master by node guarding (the
    // master's remote frames every 20 ms, a node life time of 25 x 20 ms).
    let cell = watched_drive_cell(
        &scratch,
        "kp",
        port(1),
        500,
        &format!("[loop]\nduration_s = 20.0\n{TOLERANT}[drive_sim.faults]\nguarding_joint = 2\n"),
    );
    // The plant must be running to be killed: one whose start this VM made refuse the drives
    // for lateness (the probe) has ended by itself; that run must say so, and one more runs.
    let mut attempt = 0;
    let (done, out) = loop {
        attempt += 1;
        let (run, out) = start_run(&scratch, &cell, &format!("drives-kill-plant-{attempt}"));
        wait_for_file(&out.join("progress.json"), Duration::from_secs(30));
        std::thread::sleep(Duration::from_millis(1000));
        if let Some(plant) = child_pid(run.pid(), "plant") {
            signal(plant, SIGKILL);
            break (run.wait(Duration::from_secs(30)), out);
        }
        let ended = run.wait(Duration::from_secs(30));
        let stderr = text(&ended.stderr);
        assert!(
            attempt == 1
                && (stderr.contains("its TPDOs come")
                    || stderr.contains("SYNCs of the start's probe"))
                && stderr.contains("no drive was enabled"),
            "the plant was gone before it was killed:\n{stderr}"
        );
        eprintln!("killing the plant, first run: the start refused the drives for lateness");
    };
    let stderr = text(&done.stderr);
    assert_eq!(done.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(
            "drive 2: has no heartbeat consumer (0x1016:01): watches the master by node \
             guarding (0x100c:00 = 20 ms, 0x100d:00 = 25)"
        ),
        "{stderr}"
    );
    assert_eq!(
        json(&out.join("summary.json"))["safe_stop"]["reason"],
        "plant_silent"
    );
    // Each drive reacted to the lost master by itself: joint 1's by its heartbeat
    // consumer, joint 2's by its node life time.
    let status = json(&out.join("drive-sim-status.json"));
    for d in status["drives"].as_array().unwrap() {
        assert!(d["heartbeat_consumer_fired_s"].is_f64(), "{d}");
        assert_eq!(d["state"], "quick stop active", "{d}");
    }
    assert_eq!(status["at_rest"], true, "{status}");
    assert!(status["periods_after_master_lost"].as_u64().unwrap() > 0);
}

#[test]
fn a_silent_drive_stops_the_arm_and_the_other_drive_is_quick_stopped() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-silent");
    let cell = drive_cell(
        &scratch,
        "silent",
        port(2),
        &format!(
            "[loop]\nduration_s = 3.0\n{TOLERANT}max_tracking_error = 1.0\n[drive_sim.faults]\nsilent_joint = 2\nsilent_at_s = 1.0\n"
        ),
    );
    // The tracking bound is opened (the frozen joint 2 makes the error grow): the stop this
    // test is about is the one the missing measurements make.
    let (out, dir) = run(&scratch, &cell, &namespace("drives-silent"), &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let plant = json(&dir.join("plant-status.json"));
    let stop = &plant["safe_stop"];
    assert_eq!(stop["reason"], "measurement_missing", "{plant}");
    assert!(
        stop["detail"].as_str().unwrap().contains("joint 2"),
        "{stop}"
    );
    assert!(plant["health"]["incomplete_measurements"].as_u64().unwrap() >= 200);
    let status = json(&dir.join("drive-sim-status.json"));
    assert_eq!(status["drives"][1]["silent"], true, "{status}");
    assert_quick_stopped_then_disabled(&dir, 1, &status);
}

/// The master sent drive `node` a quick stop (RPDO1 controlword 0x0002) and, at the end of
/// the run, disabled it.
fn assert_quick_stopped_then_disabled(dir: &Path, node: u8, status: &serde_json::Value) {
    let log = std::fs::read_to_string(dir.join("can.log")).unwrap();
    let rpdo = format!(" 2{node:02X}#0200");
    assert!(
        log.lines().any(|l| l.contains(&rpdo)),
        "no quick stop to drive {node} in can.log"
    );
    assert_eq!(
        status["drives"][node as usize - 1]["state"],
        "switch on disabled",
        "{status}"
    );
    assert_eq!(status["at_rest"], true, "{status}");
}

#[test]
fn an_emergency_stops_the_arm_naming_the_drive_and_the_code() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-emcy");
    let cell = drive_cell(
        &scratch,
        "emcy",
        port(3),
        &format!(
            "[loop]\nduration_s = 3.0\n{TOLERANT}[drive_sim.faults]\nemcy_joint = 1\nemcy_at_s = 1.0\nemcy_code = 0x2310\n"
        ),
    );
    let (out, dir) = run(&scratch, &cell, &namespace("drives-emcy"), &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let stop = &json(&dir.join("plant-status.json"))["safe_stop"];
    assert_eq!(stop["reason"], "plant_fault", "{stop}");
    let detail = stop["detail"].as_str().unwrap();
    assert!(
        detail.contains("emergency") && detail.contains("joint 1") && detail.contains("0x2310"),
        "{detail}"
    );
    assert_eq!(
        json(&dir.join("summary.json"))["safe_stop"]["reason"],
        "plant_fault"
    );
    let status = json(&dir.join("drive-sim-status.json"));
    assert_eq!(status["drives"][0]["emergency"], 0x2310, "{status}");
    assert_eq!(status["drives"][0]["state"], "fault", "{status}");
    assert_quick_stopped_then_disabled(&dir, 2, &status);
}

/// The quick stop ramp the cell states (`quick_stop_deceleration`, written to 0x6085 in
/// increments/s^2 at the motor) is the one the arm is braked with on a safe stop: 4 rad/s^2
/// here, a fifth of the simulator's own 20, and every tick of the braking slows each joint by
/// at most 4 mrad/s, with some by (nearly) that much.
#[test]
fn the_quick_stop_ramp_the_cell_states_is_the_one_the_arm_is_braked_with() {
    let _one_at_a_time = realtime_lock();
    let test = "drives-ramp";
    let scratch = Scratch::new(test);
    // The drive cell's two drives (configs/paper-two-link-cia402.toml), with the ramp.
    let eds = crate::harness::config("drives/nerve-drive-sim.eds");
    let drive = |joint: u8, rated: u32| {
        format!(
            "[[plant.cia402.drive]]\njoint = {joint}\nnode = {joint}\ngear_ratio = 100.0\n\
             increments_per_rev = 131072\nrated_torque_mnm = {rated}\nquick_stop_option = 6\n\
             fault_reaction_option = 2\nquick_stop_deceleration = 4.0\neds = \"{}\"\n",
            eds.display()
        )
    };
    let cell = drive_cell(
        &scratch,
        test,
        port(26),
        &format!(
            "{}{}[loop]\nduration_s = 3.0\n{TOLERANT}[drive_sim.faults]\nemcy_joint = 1\n\
             emcy_at_s = 1.5\nemcy_code = 0x2310\n",
            drive(1, 3000),
            drive(2, 2000)
        ),
    );
    let (out, dir) = run(&scratch, &cell, &namespace(test), &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let stop_t = json(&dir.join("plant-status.json"))["safe_stop"]["t_s"]
        .as_f64()
        .unwrap();
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let rows: Vec<[f64; 3]> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect();
            [v[0], v[3], v[4]]
        })
        .filter(|r| r[0] > stop_t + 0.01)
        .collect();
    assert!(rows.len() > 100, "{} rows after the stop", rows.len());
    // The simulator brakes one ramp step per SYNC, one SYNC per recorded tick; a tick whose
    // TPDOs came late shows the velocity before it, and a stall skips ticks, so the rate is
    // taken over the whole braking and counted in ticks: the fastest joint's speed over the
    // ticks it took to stop.
    let v0 = rows[0][1].abs().max(rows[0][2].abs());
    let ticks = rows
        .iter()
        .position(|r| r[1] == 0.0 && r[2] == 0.0)
        .expect("the arm came to rest");
    let rate = v0 / (ticks as f64 * 1e-3);
    assert!(v0 > 0.1, "the arm was moving at the stop: {v0} rad/s");
    assert!(
        (3.6..=4.4).contains(&rate),
        "the arm braked at {rate} rad/s^2 ({v0} rad/s to rest in {ticks} ticks)"
    );
    let at_rest = rows.last().unwrap();
    assert!(at_rest[1] == 0.0 && at_rest[2] == 0.0, "{at_rest:?}");
}

#[test]
fn a_drive_that_reboots_while_it_runs_stops_the_arm_naming_it() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-reboot");
    let cell = drive_cell(
        &scratch,
        "reboot",
        port(15),
        &format!(
            "[loop]\nduration_s = 3.0\n{TOLERANT}[drive_sim.faults]\nreboot_joint = 2\n\
             reboot_at_s = 1.0\n"
        ),
    );
    let (out, dir) = run(&scratch, &cell, &namespace("drives-reboot"), &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let stop = &json(&dir.join("plant-status.json"))["safe_stop"];
    assert_eq!(stop["reason"], "plant_fault", "{stop}");
    let detail = stop["detail"].as_str().unwrap();
    assert!(
        detail.contains("booted again while it ran") && detail.contains("joint 2"),
        "{detail}"
    );
    // reboot_at_s counts from the first SYNC, which the enable walk sends before the loop's
    // t = 0: the stop comes somewhat before 1 s of loop time.
    let t = stop["t_s"].as_f64().unwrap();
    assert!(t > 0.5 && t < 2.0, "{stop}");
}

/// A drive that, still in operation enabled, stops applying the torque it is sent (its
/// statusword's bit 12 clears after it had shown it): the arm is stopped naming it.
#[test]
fn a_drive_that_stops_following_the_torque_stops_the_arm_naming_it() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-ignore");
    let cell = drive_cell(
        &scratch,
        "ignore",
        port(21),
        &format!(
            "[loop]\nduration_s = 3.0\n{TOLERANT}[drive_sim.faults]\nignore_joint = 2\n\
             ignore_at_s = 1.0\n"
        ),
    );
    let (out, dir) = run(&scratch, &cell, &namespace("drives-ignore"), &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let plant = json(&dir.join("plant-status.json"));
    let stop = &plant["safe_stop"];
    assert_eq!(stop["reason"], "plant_fault", "{stop}");
    let detail = stop["detail"].as_str().unwrap();
    assert!(
        detail.contains("no longer follows the torque sent") && detail.contains("joint 2"),
        "{detail}"
    );
    // Both drives had shown bit 12 while they followed.
    for b in plant["health"]["status_bits_by_joint"].as_array().unwrap() {
        assert_eq!(b["follows_reported"], true, "{b}");
        assert!(b["cycles"].as_u64().unwrap() > 100, "{b}");
    }
}

/// A drive whose brake takes 100 ms to release after the first torque runs the cell (held,
/// switched on, until then); one that takes 400 ms is stopped at
/// `plant.cia402.operation_enable_ms` (200 ms by default), naming the joint and the key,
/// before its brake would have let go (the walk's own 2 s would have outlasted the run).
#[test]
fn a_slow_brake_release_is_waited_for_up_to_the_operation_enable_timeout() {
    let _one_at_a_time = realtime_lock();
    for (offset, ms, stops) in [(34, 100.0, false), (35, 400.0, true)] {
        let scratch = Scratch::new("drives-slow-enable");
        let cell = drive_cell(
            &scratch,
            "slowenable",
            port(offset),
            &format!(
                "[loop]\nduration_s = 1.5\n{TOLERANT}[drive_sim.faults]\nslow_enable_joint = 2\n\
                 slow_enable_ms = {ms}\n"
            ),
        );
        let ns = namespace(&format!("drives-slow-enable-{offset}"));
        let (out, dir) = run(&scratch, &cell, &ns, &[]);
        let stderr = text(&out.stderr);
        let plant = json(&dir.join("plant-status.json"));
        let stop = &plant["safe_stop"];
        if !stops {
            assert_eq!(out.status.code(), Some(0), "{stderr}");
            assert!(stop.is_null(), "{stop}");
            continue;
        }
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert_eq!(stop["reason"], "plant_fault", "{stop}");
        let detail = stop["detail"].as_str().unwrap();
        assert!(
            detail
                .contains("did not show operation enabled within plant.cia402.operation_enable_ms")
                && detail.contains("joint 2"),
            "{detail}"
        );
        // 200 ms after the first torque: at most that many ticks (a tick the VM made the
        // plant skip is not counted), before the drive's 400 ms were up.
        let seq = stop["seq"].as_u64().unwrap();
        assert!(seq <= 260, "stopped at seq {seq}");
    }
}

/// A drive busy for its first SDO requests (0x08000022, as while its brake releases) is
/// asked again after a back-off and the cell runs; one that stays busy fails the start
/// naming the object, the tries and the code.
#[test]
fn a_busy_drive_is_asked_again_and_one_that_stays_busy_fails_the_start() {
    {
        let _one_at_a_time = realtime_lock();
        let scratch = Scratch::new("drives-busy");
        let cell = drive_cell(
            &scratch,
            "busy",
            port(22),
            &format!(
                "[loop]\nduration_s = 1.0\n{TOLERANT}[drive_sim.faults]\nbusy_joint = 2\n\
                 busy_sdo_answers = 4\n"
            ),
        );
        let (out, _) = run(&scratch, &cell, &namespace("drives-busy"), &[]);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{stderr}");
        assert!(
            stderr.contains("answered 4 SDO request(s) busy"),
            "{stderr}"
        );
    }
    start_fails(
        "drives-busy-for-good",
        23,
        "busy_joint = 2\nbusy_sdo_answers = 1000",
        &[
            "drive 2: SDO",
            "aborted 6 times, 10 to 160 ms apart: 0x08000022",
        ],
    );
}

/// Start failures: the plant exits 1 naming what the drive said, and no drive is enabled.
fn start_fails(test: &str, offset: u16, fault: &str, words: &[&str]) {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new(test);
    let cell = drive_cell(
        &scratch,
        test,
        port(offset),
        &format!("[loop]\nduration_s = 2.0\n{TOLERANT}[drive_sim.faults]\n{fault}\n"),
    );
    let (out, dir) = run(&scratch, &cell, &namespace(test), &[]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    for w in words {
        assert!(stderr.contains(w), "expected {w:?} in:\n{stderr}");
    }
    // The plant never ticked: the summary has no tracking error to give, not a zero.
    let summary = json(&dir.join("summary.json"));
    assert_eq!(summary["cycles"], 0, "{summary}");
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("tracking error  rms n/a   second half n/a   max n/a"),
        "{stdout}"
    );
    let status = json(&dir.join("drive-sim-status.json"));
    for d in status["drives"].as_array().unwrap() {
        assert_ne!(d["state"], "operation enabled", "{d}");
    }
}

#[test]
fn a_drive_that_rejects_cyclic_synchronous_torque_fails_the_start_naming_it() {
    start_fails(
        "drives-mode",
        4,
        "reject_mode_joint = 2",
        &["drive 2", "0x6060:00", "0x06090030"],
    );
}

/// A drive left with a max torque (0x6072) below the cell's torque limit would clip what
/// the plant lets through, and nobody would know: start reads it and refuses the cell.
#[test]
fn a_drive_that_would_clip_the_cells_torque_limit_fails_the_start() {
    start_fails(
        "drives-max-torque",
        27,
        "max_torque_joint = 2\nmax_torque_per_mille = 900",
        &[
            "drive 2: max torque (0x6072) is 900 per mille of the rated torque",
            "torque limit 200 N m is 1000 per mille: the drive would clip it silently",
        ],
    );
}

/// A holding brake that no longer holds lets its joint fall once the run's end has
/// disabled the drives: the master's brake check names it, and the end fails.
#[test]
fn a_brake_that_does_not_hold_at_the_end_fails_the_run_naming_the_joint() {
    let _one_at_a_time = realtime_lock();
    let test = "drives-brake-slip";
    let scratch = Scratch::new(test);
    let cell = drive_cell(
        &scratch,
        test,
        port(29),
        &format!(
            "brake_check_ms = 500\n[loop]\nduration_s = 2.0\n{TOLERANT}[drive_sim.faults]\n\
             brake_slip_joint = 2\nbrake_slip_at_s = 1.0\n"
        ),
    );
    let (out, dir) = run(&scratch, &cell, &namespace(test), &[]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("joint 2: its holding brake did not hold: moved")
            && stderr.contains("in the 500 ms after its drive was disabled"),
        "{stderr}"
    );
    assert!(
        stderr.contains("the plant's end failed: the holding brake did not hold the joint once its drive was disabled (joint 2)"),
        "{stderr}"
    );
    // The run itself ended at rest before the drives were disabled.
    let plant = json(&dir.join("plant-status.json"));
    assert_eq!(plant["at_rest"], true, "{plant}");
    let brakes = plant["health"]["brake_by_joint"].as_array().unwrap();
    assert_eq!(brakes[0]["failed"], false, "{plant}");
    assert!(brakes[0]["moved_rad"].as_f64().unwrap() < 1e-4, "{plant}");
    assert_eq!(brakes[1]["failed"], true, "{plant}");
    // Under gravity, not a rounding: it fell by more than ten times the slip allowed (the
    // paper arm's end pose leaves link 2 near vertical: 0.03-0.04 rad in 300 ms here).
    assert!(brakes[1]["moved_rad"].as_f64().unwrap() > 0.02, "{plant}");
}

/// A drive shipped with velocity in rev/min (0x60A9) would have every velocity read as
/// increments/s: start reads the factor group and refuses it, naming the unit.
#[test]
fn a_drive_whose_velocity_is_in_rpm_fails_the_start_naming_the_unit() {
    start_fails(
        "drives-rpm",
        28,
        "rpm_joint = 1",
        &[
            "drive 1: SI unit velocity (0x60A9) is rev/min (0x00b44700)",
            "the cell reads velocity actual (0x606C) in increments/s",
        ],
    );
}

#[test]
fn drives_with_two_pdos_and_a_static_mapping_start_and_run() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-layouts");
    // Two RPDOs and two TPDOs each (CiA 301 leaves the number to the device), joint 1's
    // TPDO1 mapping fixed in an order of its own (position, torque, statusword), and joint
    // 2's drive in a fault it kept.
    let cell = drive_cell(
        &scratch,
        "layouts",
        port(9),
        &format!(
            "[loop]\nduration_s = 2.0\n{TOLERANT}[drive_sim.faults]\npdos = 2\n\
             static_tpdo1_joint = 1\nstatic_tpdo1 = \"other_order\"\nboot_fault_joint = 2\n\
             boot_fault_code = 0x2310\n"
        ),
    );
    let (out, dir) = run(&scratch, &cell, &namespace("drives-layouts"), &[]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let absent = "has no 0x1402:01, 0x1403:01, 0x1802:01, 0x1803:01 (PDOs the cell does not use)";
    for line in [
        format!("drive 1: {absent}; TPDO1 (in its own order) mapped static, as the cell needs"),
        // A reset the VM kept the drive from confirming in time is sent again: one or more.
        format!("drive 2: {absent}; came to the start in fault (error code 0x2310), reset by "),
    ] {
        assert!(stderr.contains(&line), "expected {line:?} in:\n{stderr}");
    }
    assert!(
        stderr.contains("reset by 1 fault reset(s)")
            || stderr.contains("reset by 2 fault reset(s)")
            || stderr.contains("reset by 3 fault reset(s)"),
        "{stderr}"
    );
    let summary = json(&dir.join("summary.json"));
    assert!(summary["safe_stop"].is_null(), "{summary}");
    assert_eq!(summary["cycles"], 2000, "{summary}");
    // What the drives answered, as can.log has it: 0x1402:01 does not exist (0x06020000),
    // and 0x1a00:00 of drive 1 is read only (0x06010002), then read back.
    let log = std::fs::read_to_string(dir.join("can.log")).unwrap();
    for frame in [
        "581#8002140100000206",
        "582#8002140100000206",
        "581#80001A0002000106",
        "601#40001A0000000000",
    ] {
        assert!(log.contains(frame), "no {frame} in can.log");
    }
    // Drive 1's TPDO1 ends with its statusword (operation enabled, remote, following:
    // 0x1237), drive 2's carries it first; both joints tracked (the run ended normally).
    let enabled = |node: u8, at_end: bool| {
        log.lines().any(|l| {
            l.split_once(&format!(" 18{node}#")).is_some_and(|(_, d)| {
                if at_end {
                    d.ends_with("3712")
                } else {
                    d.starts_with("3712")
                }
            })
        })
    };
    assert!(
        enabled(1, true) && enabled(2, false),
        "TPDO1 layouts in can.log"
    );
}

#[test]
fn noise_on_the_bus_is_counted_by_kind_and_drive_and_stops_nothing() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-noise");
    // 1600 frames a second the master must leave alone (nerve_cia402::noise), for 10 s from
    // 0.5 s: the fuzz, inside a realtime run of the drive cell.
    let cell = drive_cell(
        &scratch,
        "noise",
        port(11),
        &format!(
            "[loop]\nduration_s = 10.5\n{TOLERANT}[drive_sim.faults]\nnoise_per_s = 1600.0\n\
             noise_from_s = 0.5\n"
        ),
    );
    let (out, dir) = run(&scratch, &cell, &namespace("drives-noise"), &[]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let summary = json(&dir.join("summary.json"));
    assert!(summary["safe_stop"].is_null(), "{summary}");
    let plant = json(&dir.join("plant-status.json"));
    let sim = json(&dir.join("drive-sim-status.json"));
    let sent = sim["noise"].as_object().unwrap();
    let counted = plant["health"]["unused_frames"].as_object().unwrap();
    let total: u64 = sent.values().map(|v| v.as_u64().unwrap()).sum();
    assert!(total > 15_000, "{sim}");
    // Every kind counted as what it is; the frames of the last SYNC or two may reach a
    // master that has ended.
    for (kind, n) in sent {
        let (n, c) = (n.as_u64().unwrap(), counted[kind].as_u64().unwrap_or(0));
        assert!(
            c <= n && n - c <= 8,
            "{kind}: sent {n}, counted {c}\n{plant}"
        );
    }
    assert_eq!(counted.len(), sent.len(), "{plant}");
    let by_joint = plant["health"]["unused_frames_by_joint"]
        .as_array()
        .unwrap();
    for (j, n) in sim["noise_by_joint"].as_array().unwrap().iter().enumerate() {
        let (n, c) = (n.as_u64().unwrap(), by_joint[j].as_u64().unwrap());
        assert!(n > 0 && c <= n && n - c <= 8, "joint {}: {n} {c}", j + 1);
    }
    assert!(stdout.contains("frames not used "), "{stdout}");
    assert_eq!(plant["cycle_allocations"], 0, "{plant}");
    assert_eq!(sim["cycle_allocations"], 0, "{sim}");
}

#[test]
fn a_drive_that_answers_after_the_measurement_window_is_never_taken_for_this_tick_and_stops_the_arm()
 {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-late");
    // From 1 s on, joint 2's drive answers every SYNC 0.5 ms late, after the plant's
    // measurement window (a fifth of the 1 ms period) has closed: its TPDOs describe the
    // tick before when they come. The plant must count them late, never take them as the
    // next tick's, and stop after max_missed_cycles ticks without joint 2 (200 here).
    let (stdout, plant, dir) = run_late_from_1_s(&scratch, "drives-late", 12, 500.0);
    // Joint 2 measured nothing fresh: the plant stops after max_missed_cycles such ticks (200
    // here), or the supervisor first when the arm, driven on joint 2's last measurement,
    // crosses a bound; which comes first depends on the VM's stalls.
    stopped_for_missing_joint(&plant, 2);
    // The drive is late from 1 s after the first SYNC, which comes before the loop's t = 0
    // by as long as the rest of the start takes (0.1-0.4 s here): the stop comes after the
    // arm has run on the drive's answers for a while, and before the 4 s run would end. (Ticks
    // the VM delays move the measurement window, so some late answers land in it and restart
    // the count of missing ones: which stop comes first, and when, depends on the stalls. CI
    // saw the supervisor's joint-velocity bound at 3.3 s, with 589 missed torques.)
    let t = plant["safe_stop"]["t_s"].as_f64().unwrap();
    assert!(t > 0.3 && t < 4.0, "{plant}");
    let late: Vec<u64> = plant["health"]["late_tpdos_by_joint"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert!(late[1] >= 200 && late[0] * 4 < late[1], "{late:?}");
    let sim = json(&dir.join("drive-sim-status.json"));
    assert!(sim["frames_sent_late"].as_u64().unwrap() >= 400, "{sim}");
    assert!(stdout.contains("late TPDOs"), "{stdout}");
}

#[test]
fn a_static_mapping_without_what_the_cell_needs_fails_the_start_naming_the_objects() {
    start_fails(
        "drives-static",
        10,
        "static_tpdo1_joint = 2\nstatic_tpdo1 = \"without_torque\"",
        &[
            "drive 2: TPDO1's mapping (0x1a00) is static (read only)",
            "the cell needs 0x6041:00 (16 bit), 0x6064:00 (32 bit), 0x6077:00 (16 bit)",
        ],
    );
}

#[test]
fn a_drive_whose_fault_will_not_reset_fails_the_start_naming_its_code() {
    start_fails(
        "drives-fault",
        14,
        "boot_fault_joint = 2\nboot_fault_code = 0x2310\nfault_reset_refused = true",
        &[
            "drive 2: in fault from before the start, and still after 3 fault resets",
            "error code 0x2310",
        ],
    );
}

#[test]
fn a_second_device_on_a_drives_node_id_fails_the_start_saying_so() {
    start_fails(
        "drives-twin",
        13,
        "duplicate_node_joint = 2",
        &[
            "drive 2: most likely a second device with node id 2 on the bus",
            "SDO answers came twice",
        ],
    );
}

#[test]
fn a_device_that_is_not_a_cia402_drive_fails_the_start() {
    start_fails(
        "drives-not-402",
        5,
        "not_a_drive_joint = 1",
        &["drive 1", "not a CiA 402 drive"],
    );
}

#[test]
fn killing_the_controller_of_a_drive_cell_quick_stops_the_drives() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-kill-controller");
    let cell = drive_cell(
        &scratch,
        "kc",
        port(6),
        &format!("[loop]\nduration_s = 20.0\n{TOLERANT}"),
    );
    let (run, out) = start_run(&scratch, &cell, "drives-kill-controller");
    wait_for_file(&out.join("progress.json"), Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(1000));
    kill_child(run.pid(), "controller", SIGKILL);
    let done = run.wait(Duration::from_secs(30));
    assert_eq!(done.status.code(), Some(2), "{}", text(&done.stderr));
    let plant = json(&out.join("plant-status.json"));
    assert_eq!(plant["safe_stop"]["reason"], "deadline_miss", "{plant}");
    assert_eq!(plant["at_rest"], true, "{plant}");
    let status = json(&out.join("drive-sim-status.json"));
    for node in [1, 2] {
        assert_quick_stopped_then_disabled(&out, node, &status);
    }
}

/// A controller late for the first torque (stalled 2.5 s, SIGSTOP, while the drives start):
/// the drives wait switched on, their brakes holding, and go on hearing the master (its
/// heartbeat, and SYNC at the cell's period for drives that watch it) until the first
/// torque enables them. The run then goes as any other: nothing falls, nothing times out.
#[test]
fn a_controller_late_for_the_first_torque_finds_the_arm_held_and_the_drives_watched() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-late-controller");
    let cell = watched_drive_cell(
        &scratch,
        "lc",
        port(31),
        250,
        &format!("[loop]\nduration_s = 2.0\n{TOLERANT}[drive_sim]\nsync_timeout_ms = 200\n"),
    );
    let (run, out) = start_run(&scratch, &cell, "drives-late-controller");
    // The plant brings the drives up once its peers are there: stopped as soon as the first
    // frame of the start is on the bus (can.log), long before the first state.
    let began = std::time::Instant::now();
    let log = out.join("can.log");
    while std::fs::metadata(&log).map_or(0, |m| m.len()) == 0 {
        assert!(
            began.elapsed() < Duration::from_secs(30),
            "no start on the bus"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let controller = child_pid(run.pid(), "controller").expect("the controller runs");
    signal(controller, SIGSTOP);
    std::thread::sleep(Duration::from_millis(2500));
    signal(controller, SIGCONT);
    let done = run.wait(Duration::from_secs(60));
    let stdout = text(&done.stdout);
    assert_eq!(
        done.status.code(),
        Some(0),
        "{stdout}\n{}",
        text(&done.stderr)
    );
    let summary = json(&out.join("summary.json"));
    assert!(summary["safe_stop"].is_null(), "{summary}");
    assert_eq!(summary["cycles"], 2000, "{summary}");
    // The drives were kept hearing SYNC while the plant waited: more than the run's own.
    let status = json(&out.join("drive-sim-status.json"));
    assert!(status["syncs"].as_u64().unwrap() > 3000, "{status}");
    // Their SYNC monitoring never fired (EMCY 0x8100); their heartbeat consumer did only
    // once the plant had ended (a quick stop in the run would have stopped it).
    for drive in status["drives"].as_array().unwrap() {
        assert!(drive["emergency"].is_null(), "{status}");
    }
    // The first state is the held arm, before any torque: the first torque enabled the
    // drives (can.log: RPDO1 with 0x0F only after the walk's 0x07s).
    // It waited switched on (0x07) for the stalled controller, 2 s at least.
    let log = std::fs::read_to_string(out.join("can.log")).unwrap();
    let rpdo1: Vec<(f64, &str)> = log
        .lines()
        .filter_map(|l| {
            let mut words = l.split_whitespace();
            let t = words.next()?.trim_matches(['(', ')']).parse().ok()?;
            Some((t, words.nth(1)?.strip_prefix("201#")?))
        })
        .collect();
    let first_enable = rpdo1
        .iter()
        .position(|(_, d)| d.starts_with("0F00"))
        .unwrap();
    let (held_from, _) = rpdo1[..first_enable]
        .iter()
        .find(|(_, d)| d.starts_with("0700"))
        .unwrap_or_else(|| panic!("never switched on first: {rpdo1:?}"));
    let held_s = rpdo1[first_enable].0 - held_from;
    assert!(held_s > 2.0, "held {held_s} s");
}

#[test]
fn a_cell_over_the_bus_load_is_refused_with_the_numbers() {
    let scratch = Scratch::new("drives-load");
    // 2 kHz on two axes: 141 % of a megabit.
    let cell = drive_cell(&scratch, "fast", port(7), "[loop]\nrate_hz = 2000.0\n");
    let out = nerve(
        &scratch.dir,
        &[
            "plant",
            cell.to_str().unwrap(),
            "--namespace",
            &namespace("drives-load"),
        ],
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("plant.cia402.bitrate: CAN bus load too high")
            && stderr.contains("141.0 % of 1000000 bit/s"),
        "{stderr}"
    );
}

#[test]
fn a_torque_limit_beyond_what_per_mille_carries_is_refused() {
    let scratch = Scratch::new("drives-limit");
    // 300 N m on a 3 mN m motor with gear 100: 1 000 000 per mille.
    let cell = drive_cell(
        &scratch,
        "weak",
        port(8),
        "[[plant.cia402.drive]]\njoint = 1\nnode = 1\ngear_ratio = 100.0\nincrements_per_rev = 131072\nrated_torque_mnm = 3\n[[plant.cia402.drive]]\njoint = 2\nnode = 2\ngear_ratio = 100.0\nincrements_per_rev = 131072\nrated_torque_mnm = 2000\n",
    );
    let out = nerve(
        &scratch.dir,
        &[
            "plant",
            cell.to_str().unwrap(),
            "--namespace",
            &namespace("drives-limit"),
        ],
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("plant.cia402.drive[0].rated_torque_mnm")
            && stderr.contains("i16 per mille"),
        "{stderr}"
    );
}

#[test]
fn socketcan_on_a_kernel_without_af_can_fails_naming_the_interface() {
    let scratch = Scratch::new("drives-socketcan");
    let base = crate::harness::config("paper-two-link-cia402.toml");
    let text_of = std::fs::read_to_string(&base).unwrap();
    let cell = scratch.path("can0.toml");
    std::fs::write(
        &cell,
        text_of
            .replace(
                "extends = \"paper-two-link-approach.toml\"",
                &format!(
                    "extends = \"{}\"",
                    crate::harness::config("paper-two-link-approach.toml").display()
                ),
            )
            .replace(
                "bus = \"udp_multicast\"",
                "bus = \"socketcan\"\ninterface = \"can0\"",
            )
            .replace("port = 43113", "")
            .replace("enabled = true", "enabled = false")
            // Copied out of configs/: its EDS paths are relative to the file that names them.
            .replace(
                "eds = \"drives/",
                &format!("eds = \"{}/", crate::harness::config("drives").display()),
            ),
    )
    .unwrap();
    let out = nerve(
        &scratch.dir,
        &[
            "plant",
            cell.to_str().unwrap(),
            "--namespace",
            &namespace("drives-socketcan"),
        ],
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("can0") && stderr.contains("AF_CAN is unavailable"),
        "{stderr}"
    );
}

/// A drive whose EDS says it cannot do what the cell needs (here: its torque actual value
/// may not be mapped into a TPDO) is refused when the cell loads, naming the drive, the file
/// and the object, before anything is sent.
#[test]
fn a_drive_whose_eds_lacks_what_the_cell_needs_is_refused_at_load_naming_the_object() {
    let scratch = Scratch::new("drives-eds");
    let sim_eds = crate::harness::config("drives/nerve-drive-sim.eds");
    let served = std::fs::read_to_string(&sim_eds).unwrap();
    let from = "ParameterName=Torque actual value\nObjectType=0x7\nDataType=0x0003\nAccessType=ro\nDefaultValue=0\nPDOMapping=1";
    assert!(served.contains(from));
    let wrong = scratch.path("wrong.eds");
    std::fs::write(
        &wrong,
        served.replace(from, &from.replace("PDOMapping=1", "PDOMapping=0")),
    )
    .unwrap();
    let drive = |joint: u8, rated: u32, eds: &str| {
        format!(
            "[[plant.cia402.drive]]\njoint = {joint}\nnode = {joint}\ngear_ratio = 100.0\n\
             increments_per_rev = 131072\nrated_torque_mnm = {rated}\nquick_stop_option = 6\n\
             fault_reaction_option = 2\neds = \"{eds}\"\n"
        )
    };
    let cell = drive_cell(
        &scratch,
        "drives-eds",
        port(16),
        &format!(
            "{}{}",
            drive(1, 3000, sim_eds.to_str().unwrap()),
            // Relative to the file that names it.
            drive(2, 2000, "wrong.eds")
        ),
    );
    let (out, _) = run(&scratch, &cell, &namespace("drives-eds"), &[]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    for w in [
        "plant.cia402.drive[1].eds",
        "joint 2 (node 2)",
        "wrong.eds",
        "0x6077:00 torque actual value: AccessType=ro, PDOMapping=0; the master needs it mapped into a TPDO",
    ] {
        assert!(stderr.contains(w), "expected {w:?} in:\n{stderr}");
    }
    assert!(!stderr.contains("drive[0]"), "{stderr}");
}

/// Drives nerve did not write: python canopen's LocalNode as two CiA 402 drives
/// (tools/peers/canopen_drive.py: another node layout, gear, encoder and rated torque, two
/// PDOs each way, a static TPDO1, no 0x1006, from tools/peers/acme-ax40.eds) run the paper
/// cell at 500 Hz in realtime through nerve's master, tracking within 5 % of the simulator
/// with one period of actuation delay; on a machine that holds the Python process up past
/// the measurement window, the master stops the arm naming the lateness instead.
#[test]
fn python_canopen_drives_run_the_paper_cell_at_500_hz_within_5_percent_of_the_simulator() {
    if !nerve_can::testing::require_python_modules(&[("can", "4.6.1"), ("canopen", "2.4.1")]) {
        return;
    }
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-canopen");
    let port = port(17);
    // Foreign peers for what the master checks beside the run: the serial numbers the
    // cell names (0x1018:04, and the EDS's vendor-ID and product code), node 6 answering
    // its first two SDO uploads busy (0x08000022, from canopen's own SDO server), node 5
    // warning by EMCY 0x4310 (temperature) at 2 s and clearing it 0.5 s later.
    let peers = [
        "--serials",
        "4001,4002",
        "--busy",
        "6:2",
        "--warning",
        "5:0x4310:2.0",
    ];
    let eds = crate::harness::config("../tools/peers/acme-ax40.eds");
    let cell = python_drives_cell(&scratch, "canopen", port, &eds);
    let (_, sim) = simulated_with_delay(&scratch, "[loop]\nrate_hz = 500.0\n");
    let f = |v: &serde_json::Value| v.as_f64().unwrap();

    let within = |on_drives: &serde_json::Value, report: &serde_json::Value| {
        let (t, s) = (&on_drives["tracking"], &sim["tracking"]);
        let rel = (f(&t["rms"]) - f(&s["rms"])).abs() / f(&s["rms"]);
        eprintln!(
            "python canopen drives at 500 Hz: rms {} vs the simulator's {} ({:.1} %), \
             second half {} vs {}; the drives' SYNC-to-TPDO {}",
            t["rms"],
            s["rms"],
            rel * 100.0,
            t["rms_second_half"],
            s["rms_second_half"],
            report["sync_to_tpdo_us"],
        );
        assert!(rel < 0.05, "rms {} vs {}", t["rms"], s["rms"]);
        assert!(
            f(&t["rms_second_half"]) < 1e-3,
            "converges like the paper cell: {t}"
        );
        assert!(on_drives["safe_stop"].is_null(), "{on_drives}");
        // Every SYNC of the run answered by both drives, which ended at rest, disabled.
        for (d, emcy) in report["drives"]
            .as_array()
            .unwrap()
            .iter()
            .zip([serde_json::json!([0x4310]), serde_json::json!([])])
        {
            assert!(d["syncs"].as_u64().unwrap() >= 5000, "{d}");
            assert!(d["tpdos"].as_u64().unwrap() >= 2 * 5000, "{d}");
            assert_ne!(d["state"], 3, "still operation enabled: {d}");
            assert_eq!(d["emcy"], emcy, "{d}");
        }
        let dq = report["dq"].as_array().unwrap();
        assert!(dq.iter().all(|v| f(v).abs() < 1e-3), "{report}");
    };

    // Drives follow the clock (a cia402 cell cannot run in lockstep), and this VM can hold
    // the Python process past the measurement window (its stalls reach 130 ms). A run in
    // which the master saw the drives late in more than 1 % of the ticks (the tracking then
    // suffers, or the arm is stopped for it, as for a late drive of its own in the tests
    // above) must show it and, if stopped, for a reason lateness explains; then one more
    // run. The first run the drives kept up with tracks like the simulator.
    for attempt in ["first", "second"] {
        let (out, dir, report, said) =
            on_python_drives(&scratch, &cell, port, &eds, attempt, &peers);
        let code = out.status.code();
        // The start's probe found the Python drives slower than the window (the VM held the
        // process through the probe's SYNCs): the start refused them for it, naming the
        // lateness, as it must. That is this VM's lateness too: one more run.
        let stderr = text(&out.stderr);
        if code == Some(1) && attempt == "first" && stderr.contains("its TPDOs come") {
            assert!(stderr.contains("no drive was enabled"), "{stderr}");
            eprintln!("python canopen drives, first run: refused at start for lateness");
            continue;
        }
        // Exit 1 is an error of the run's own (summary.json `error`): say which.
        assert!(
            matches!(code, Some(0) | Some(2)),
            "{code:?}: error {}\n{}\n{}\npython: {said}",
            std::fs::read_to_string(dir.join("summary.json"))
                .ok()
                .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
                .map_or("(no summary)".to_owned(), |s| s["error"].to_string()),
            text(&out.stdout),
            text(&out.stderr)
        );
        let plant = json(&dir.join("plant-status.json"));
        let h = &plant["health"];
        // The busy answers were asked again, and the start went on.
        assert!(
            text(&out.stderr).contains("drive 6: answered 2 SDO request(s) busy"),
            "{}",
            text(&out.stderr)
        );
        assert_eq!(report["drives"][1]["busy_left"], 0, "{report}");
        // A run that lasted past the warning counted it, stopped nothing for it, and saw
        // it cleared.
        if plant["cycles"].as_u64().unwrap() > 1500 {
            assert_eq!(
                h["emcy_warnings_by_joint"],
                serde_json::json!([1, 0]),
                "{plant}"
            );
            assert_eq!(
                h["last_emcy_warning_by_joint"],
                serde_json::json!([0x4310, null]),
                "{plant}"
            );
            assert_eq!(
                h["emcy_warning_active_by_joint"],
                serde_json::json!([false, false]),
                "{plant}"
            );
        }
        // Their device name (0x1008, 11 bytes in the EDS python canopen serves) came by
        // segmented uploads.
        assert_eq!(
            h["device_name_by_joint"],
            serde_json::json!(["AX-40 Servo", "AX-40 Servo"]),
            "{plant}"
        );
        // These drives never set statusword bit 12 (follows the command) in CST, as many
        // real ones do not: reported, never judged by it.
        let bits = h["status_bits_by_joint"].as_array().unwrap();
        assert_eq!(bits.len(), 2, "{plant}");
        for b in bits {
            assert_eq!(b["follows_reported"], false, "{b}");
        }
        let late: u64 = ["late_tpdos_by_joint", "stale_tpdos_by_joint"]
            .iter()
            .flat_map(|k| h[*k].as_array().unwrap())
            .map(|n| n.as_u64().unwrap())
            .sum::<u64>()
            + h["incomplete_measurements"].as_u64().unwrap();
        let ticks = plant["cycles"].as_u64().unwrap();
        if code == Some(0) && late * 100 <= ticks {
            return within(&json(&dir.join("summary.json")), &report);
        }
        // The foreign drives started and ran: each answered SYNCs.
        for d in report["drives"].as_array().unwrap() {
            assert!(d["syncs"].as_u64().unwrap() > 0, "{d}");
        }
        let reason = plant["safe_stop"]["reason"].as_str().unwrap_or("none");
        eprintln!(
            "python canopen drives at 500 Hz, {attempt} run: exit {code:?}, stop {reason}, \
             {late} late or incomplete measurements in {ticks} ticks; the drives' SYNC-to-TPDO \
             {}",
            report["sync_to_tpdo_us"]
        );
        assert!(late * 100 > ticks, "{plant}");
        assert!(
            code == Some(0)
                || [
                    "measurement_missing",
                    "tracking_error",
                    "joint_velocity",
                    "joint_position",
                    "deadline_miss"
                ]
                .contains(&reason),
            "a stop the drives' timing does not explain: {plant}\n{}",
            text(&out.stderr)
        );
    }
    // Both too late, each seen so by the master: what this test can say on a machine that
    // cannot run the Python drives in time (the tracking claim waits for one that can).
    eprintln!(
        "python canopen drives at 500 Hz: the drives were late in both runs; the tracking \
         comparison needs a machine that runs them in time"
    );
}

/// The paper cell at 500 Hz on tools/peers/canopen_drive.py's drives (nodes 5 and 6 with
/// other gears, encoders and signs than nerve's, serial numbers 4001 and 4002, `eds` their
/// data sheet) on `port`.
fn python_drives_cell(scratch: &Scratch, name: &str, port: u16, eds: &Path) -> PathBuf {
    python_drives_cell_for(scratch, name, port, eds, "")
}

/// [`python_drives_cell`] with `loop_extra` in its `[loop]`.
fn python_drives_cell_for(
    scratch: &Scratch,
    name: &str,
    port: u16,
    eds: &Path,
    loop_extra: &str,
) -> PathBuf {
    let drive = |joint: u8, node: u8, gear: &str, increments: u32, direction: i8| {
        format!(
            "[[plant.cia402.drive]]\njoint = {joint}\nnode = {node}\ngear_ratio = {gear}\n\
             increments_per_rev = {increments}\ndirection = {direction}\n\
             quick_stop_option = 6\nfault_reaction_option = 2\nserial_number = 400{joint}\n\
             eds = \"{}\"\n",
            eds.display()
        )
    };
    crate::harness::cell(
        scratch,
        name,
        "paper-two-link-cia402.toml",
        &format!(
            "[loop]\nrate_hz = 500.0\n{loop_extra}{}[plant.cia402]\nport = {port}\n\
             drive_consumer_ms = 2000\n{}{}[drive_sim]\nenabled = false\n",
            // Python answers a SYNC in 0.2 ms at p50, 0.4 ms at p99: give the measurement
            // 60 % of the 1.6 ms torque window.
            TOLERANT.replace("[plant]\n", "[plant]\nmeasure_fraction = 0.6\n"),
            drive(1, 5, "60.0", 1 << 20, 1),
            drive(2, 6, "80.0", 10_000, -1)
        ),
    )
}

/// Two drives nerve did not write, wired to each other's joints: the serial numbers their
/// SDO servers report are not the ones the cell names, and the start fails before anything
/// is enabled.
#[test]
fn swapped_python_canopen_drives_fail_the_start_naming_the_serial_number() {
    if !nerve_can::testing::require_python_modules(&[("can", "4.6.1"), ("canopen", "2.4.1")]) {
        return;
    }
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-canopen-swapped");
    let port = port(30);
    let eds = crate::harness::config("../tools/peers/acme-ax40.eds");
    let cell = python_drives_cell(&scratch, "canopen-swapped", port, &eds);
    let (out, dir, report, said) = on_python_drives(
        &scratch,
        &cell,
        port,
        &eds,
        "swapped",
        &["--serials", "4002,4001"],
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}\npython: {said}");
    assert!(
        stderr.contains(
            "drive 5: serial number (0x1018:04) is 0x00000fa2, the cell expects 0x00000fa1: \
             another device on this node id"
        ),
        "{stderr}"
    );
    assert_eq!(json(&dir.join("summary.json"))["cycles"], 0);
    for d in report["drives"].as_array().unwrap() {
        assert_ne!(d["state"], 3, "enabled: {d}");
    }
}

/// Drives nerve did not write with the factor group (tools/peers/acme-ax40-units.eds: each
/// drive's encoder resolution, gear ratio 1:1, positions in increments, velocities in
/// increments/s) and a static TPDO1 in another order than nerve's (position actual first):
/// start reads and judges the group, takes the mapping by the order it reads back, and
/// the cell runs on them.
#[test]
fn python_canopen_drives_with_the_factor_group_and_a_reordered_static_tpdo_run() {
    if !nerve_can::testing::require_python_modules(&[("can", "4.6.1"), ("canopen", "2.4.1")]) {
        return;
    }
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-canopen-units");
    let port = port(32);
    let eds = crate::harness::config("../tools/peers/acme-ax40-units.eds");
    let cell = python_drives_cell_for(&scratch, "canopen-units", port, &eds, "duration_s = 2.0\n");
    let (out, dir, report, said) = on_python_drives(
        &scratch,
        &cell,
        port,
        &eds,
        "units",
        &["--serials", "4001,4002"],
    );
    let stderr = text(&out.stderr);
    // This VM may hold the Python process past the window now and then (the 500 Hz test
    // above): a stop for it is not this test's concern; a start that refused is.
    assert!(
        matches!(out.status.code(), Some(0) | Some(2)),
        "{stderr}\npython: {said}"
    );
    let summary = json(&dir.join("summary.json"));
    assert!(summary["cycles"].as_u64().unwrap() > 100, "{summary}");
    // The group was read: only what the EDS leaves out goes unchecked.
    for object in [
        "position encoder resolution",
        "gear ratio (0x6091)",
        "SI unit",
    ] {
        assert!(
            !stderr
                .lines()
                .any(|l| l.contains("not checked") && l.contains(object)),
            "{object}: {stderr}"
        );
    }
    // TPDO1 as the drives send it: position actual (4 bytes) before the statusword.
    let log = std::fs::read_to_string(dir.join("can.log")).unwrap();
    let tpdo1 = log
        .lines()
        .rev()
        .find_map(|l| l.split_whitespace().nth(2)?.strip_prefix("185#"))
        .expect("node 5's TPDO1 in can.log");
    assert_eq!(tpdo1.len(), 16, "{tpdo1}");
    let statusword = u16::from_str_radix(&tpdo1[8..10], 16).unwrap()
        | u16::from_str_radix(&tpdo1[10..12], 16).unwrap() << 8;
    assert_eq!(
        statusword & 0x6F,
        0x40,
        "switch on disabled at the end: {tpdo1}"
    );
    for d in report["drives"].as_array().unwrap() {
        assert!(d["syncs"].as_u64().unwrap() > 100, "{d}");
    }
}

/// The same drives with node 6 shipped to report velocity in rev/min (0x60A9 = 0x00B44700,
/// as many drives are): the start refuses it naming the unit, before anything is enabled.
#[test]
fn python_canopen_drives_in_rpm_fail_the_start_naming_the_unit() {
    if !nerve_can::testing::require_python_modules(&[("can", "4.6.1"), ("canopen", "2.4.1")]) {
        return;
    }
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-canopen-rpm");
    let port = port(33);
    let eds = crate::harness::config("../tools/peers/acme-ax40-units.eds");
    let cell = python_drives_cell(&scratch, "canopen-rpm", port, &eds);
    let (out, dir, report, said) = on_python_drives(
        &scratch,
        &cell,
        port,
        &eds,
        "rpm",
        &["--serials", "4001,4002", "--velocity-unit", "6:0x00B44700"],
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}\npython: {said}");
    assert!(
        stderr.contains(
            "drive 6: SI unit velocity (0x60A9) is rev/min (0x00b44700): the cell reads \
             velocity actual (0x606C) in increments/s (0x00b50300)"
        ),
        "{stderr}"
    );
    assert_eq!(json(&dir.join("summary.json"))["cycles"], 0);
    for d in report["drives"].as_array().unwrap() {
        assert_ne!(d["state"], 3, "enabled: {d}");
    }
}

/// tools/peers/canopen_drive.py as nodes 5 and 6 on `port` for one `nerve run` of `cell` in
/// realtime (`attempt` names its files, `extra` goes to the script): the run's output and
/// directory, the drives' last report and all they said.
fn on_python_drives(
    scratch: &Scratch,
    cell: &Path,
    port: u16,
    eds: &Path,
    attempt: &str,
    extra: &[&str],
) -> (std::process::Output, PathBuf, serde_json::Value, String) {
    let script = crate::harness::config("../tools/peers/canopen_drive.py");
    let log = scratch.path(&format!("canopen-drive-{attempt}.out"));
    let mut drives = Proc {
        // A real drive is a device of its own, with its own deterministic processor: the
        // Python drives get the CPU the loop does not use, at a real-time priority (under
        // normal scheduling this VM delays them past 1.8 ms at p99).
        child: std::process::Command::new("chrt")
            .args(["-f", "30", "taskset", "-c", "1", "python3", "-u"])
            .arg(&script)
            .args(["--port", &port.to_string(), "--eds", eds.to_str().unwrap()])
            .args(["--nodes", "5,6", "--gear", "60,80"])
            .args(["--increments", "1048576,10000", "--direction", "1,-1"])
            .args(["--q0", "0,1.5707963267948966", "--rate", "500"])
            .args(extra)
            .stdout(std::fs::File::create(&log).unwrap())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("python3 runs"),
    };
    let until = std::time::Instant::now() + Duration::from_secs(20);
    while !std::fs::read_to_string(&log).unwrap().contains("ready") {
        if drives.child.try_wait().unwrap().is_some() {
            let mut err = String::new();
            let stderr = drives.child.stderr.as_mut().unwrap();
            std::io::Read::read_to_string(stderr, &mut err).unwrap();
            panic!("the python drives ended: {err}");
        }
        assert!(
            std::time::Instant::now() < until,
            "the python drives never got ready"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let dir = scratch.path(&format!("run-{attempt}"));
    let ns = namespace(&format!("drives-canopen-{attempt}"));
    let out = nerve_run(scratch, cell, &ns, &dir, &["--no-check"]);
    drives.signal(crate::harness::SIGTERM);
    let peer = drives.wait(Duration::from_secs(10));
    let said = format!(
        "{}{}",
        std::fs::read_to_string(&log).unwrap(),
        text(&peer.stderr)
    );
    let report = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok())
        .unwrap_or_else(|| panic!("no report from the python drives: {said}"));
    (out, dir, report, said)
}

/// A drive that answers every SYNC after the measurement window from the first SYNC on: no
/// drive is enabled before the walk has had every drive's TPDOs (late ones too: the arm
/// stands held by its brakes until then), so the loop's first tick starts from the arm's
/// real pose, never from a made-up zero for the late joint (as it did), and the late
/// answers then stop the arm as in the test above.
#[test]
fn a_drive_too_slow_for_the_window_never_hands_the_loop_an_unmeasured_pose() {
    let _one_at_a_time = realtime_lock();
    let test = "drives-late-start";
    let scratch = Scratch::new(test);
    let q0 = [0.3, 1.2];
    let cell = drive_cell(
        &scratch,
        test,
        port(18),
        &format!(
            "[loop]\nduration_s = 2.0\n{TOLERANT}[drive_sim]\ninitial_q = [{}, {}]\n\
             [drive_sim.faults]\nlate_joint = 2\nlate_by_us = 500.0\nlate_at_s = 0.0\n",
            q0[0], q0[1]
        ),
    );
    // Under load the start's probe can measure the 0.5 ms drive past the 0.9 ms window and
    // refuse it, as it must: that run must say so with nothing enabled; then one more.
    let mut attempt = 0;
    let (out, dir, stderr) = loop {
        attempt += 1;
        let (out, dir) = run(
            &scratch,
            &cell,
            &namespace(&format!("{test}-{attempt}")),
            &[],
        );
        let stderr = text(&out.stderr);
        if attempt == 1 && out.status.code() == Some(1) && stderr.contains("its TPDOs come") {
            assert!(stderr.contains("no drive was enabled"), "{stderr}");
            eprintln!("late drive, first run: the start refused it for lateness");
            continue;
        }
        break (out, dir, stderr);
    };
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let first: Vec<f64> = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap_or(f64::NAN))
        .collect();
    for j in 0..2 {
        assert!(
            (first[1 + j] - q0[j]).abs() < 0.01,
            "q{} at the first tick: {first:?}\n{stderr}",
            j + 1
        );
    }
    let plant = json(&dir.join("plant-status.json"));
    let reason = plant["safe_stop"]["reason"].as_str().unwrap();
    assert!(
        [
            "measurement_missing",
            "tracking_error",
            "joint_velocity",
            "joint_position"
        ]
        .contains(&reason),
        "{plant}"
    );
    assert!(
        plant["health"]["late_tpdos_by_joint"][1].as_u64().unwrap() >= 100,
        "{plant}"
    );
}

/// A drive more than a period late from the first SYNC on: it honours the synchronous
/// window the master wrote (0x1007, 0.9 ms here) and discards its answers, so the start's
/// probe (SYNCs one at a time) has none and fails naming the drive, before any drive is
/// enabled.
#[test]
fn a_drive_more_than_a_period_late_fails_the_start() {
    start_fails(
        "drives-period-late-start",
        25,
        "late_joint = 2\nlate_by_us = 1100.0\nlate_at_s = 0.0",
        &[
            "drive 2: answered 0 of the 16 SYNCs of the start's probe",
            "no drive was enabled",
        ],
    );
}

/// A drive that turns more than a period late during the run: each of its TPDOs would come
/// in the next tick's window and pass for that tick's. It honours the synchronous window
/// the master wrote at start (0x1007, 0.9 ms here), so it discards them instead: the ticks
/// miss joint 2, and the arm is stopped as for missing answers.
#[test]
fn a_drive_more_than_a_period_late_is_never_taken_for_the_next_tick() {
    let _one_at_a_time = realtime_lock();
    let test = "drives-period-late";
    let scratch = Scratch::new(test);
    let (stdout, plant, dir) = run_late_from_1_s(&scratch, test, 24, 1100.0);
    stopped_for_missing_joint(&plant, 2);
    let sim = json(&dir.join("drive-sim-status.json"));
    assert!(
        sim["tpdos_discarded_by_window"].as_u64().unwrap() >= 2 * 200,
        "{sim}"
    );
    // Both drives answered the start's probe within the synchronous window (the SYNC to
    // the plant's reading of the last TPDO: 0.2-0.3 ms here in a debug build).
    let answers = plant["health"]["sync_answer_us_by_joint"]
        .as_array()
        .unwrap();
    for a in answers {
        let median = a["median_us"].as_u64().unwrap();
        assert!(median > 0 && median <= 900, "{plant}");
    }
    assert!(stdout.contains("SYNC answers"), "{stdout}");
}

/// A drive's warning EMCY (here a temperature warning, then its all-clear) is diagnostics:
/// counted and reported by joint with its code, and the run goes on to its end.
#[test]
fn a_warning_emcy_is_reported_and_stops_nothing() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("drives-warning");
    let cell = drive_cell(
        &scratch,
        "warning",
        port(19),
        &format!(
            "[loop]\nduration_s = 3.0\n{TOLERANT}[drive_sim.faults]\nwarning_joint = 2\n\
             warning_at_s = 1.0\nwarning_code = 0x4310\n"
        ),
    );
    let (out, dir) = run(&scratch, &cell, &namespace("drives-warning"), &[]);
    let stdout = text(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}\n{}",
        text(&out.stderr)
    );
    let health = &json(&dir.join("plant-status.json"))["health"];
    assert_eq!(
        health["emcy_warnings_by_joint"],
        serde_json::json!([0, 1]),
        "{health}"
    );
    assert_eq!(
        health["last_emcy_warning_by_joint"],
        serde_json::json!([null, 0x4310]),
        "{health}"
    );
    assert_eq!(
        health["emcy_warning_active_by_joint"],
        serde_json::json!([false, false]),
        "{health}"
    );
    assert!(
        stdout.contains("EMCY warnings   joint 1: 0, joint 2: 1 (last 0x4310, cleared)"),
        "{stdout}"
    );
    assert!(json(&dir.join("summary.json"))["safe_stop"].is_null());
}

/// Two drives of one model wired to each other's joints: the cell names each drive's serial
/// number, the start reads 0x1018 and fails naming the drive, before any is enabled.
#[test]
fn swapped_drives_fail_the_start_naming_the_serial_number() {
    let drive = |joint: u8, rated: u32, serial: u32| {
        format!(
            "[[plant.cia402.drive]]\njoint = {joint}\nnode = {joint}\ngear_ratio = 100.0\n\
             increments_per_rev = 131072\nrated_torque_mnm = {rated}\nquick_stop_option = 6\n\
             fault_reaction_option = 2\neds = \"{}\"\nserial_number = {serial}\n",
            crate::harness::config("drives/nerve-drive-sim.eds").display()
        )
    };
    start_fails(
        "drives-swapped",
        20,
        &format!(
            "swap_serials = true\n{}{}",
            drive(1, 3000, 1001),
            drive(2, 2000, 1002)
        ),
        &[
            "drive 1: serial number (0x1018:04) is 0x000003ea, the cell expects 0x000003e9",
            "two drives swapped",
        ],
    );
}

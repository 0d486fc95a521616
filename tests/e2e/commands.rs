//! Commanding a running cell, as other programs do: the Rust client (nerve-client), the CLI
//! (`nerve move`, `nerve hold`, `nerve watch`) and the Python client (python/nerve_client on
//! PyPI's iceoryx2), against a cell run by `nerve run`, each with the run's events and exit
//! code.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nerve_client::{Client, Error, MoveOptions, Target};
use nerve_ipc::{Fields, MotionRecord, cdr};
use nerve_motion::Reason;
use nerve_report::recording::read_messages;

use crate::harness::{
    Proc, SIGKILL, SIGTERM, Scratch, TOLERANT, assert_no_loop_allocations, assert_within_limits,
    config, json, namespace, nerve, realtime_lock, references, text,
};

/// The paper arm on the simulator as a service: it holds where it stands until commanded,
/// until stopped.
pub(crate) const SERVICE: &str =
    "[trajectory]\nkind = \"hold\"\n[loop]\nduration_s = \"until_stopped\"\n";

/// For tests not about a silent client: a client the VM stalls for 10-130 ms (several times
/// a minute here) keeps control; the default 100 ms would hand it back mid-test.
pub(crate) const PATIENT: &str = "[commands]\nclient_timeout_ms = 1000.0\n";

/// A cell run by `nerve run` in the background, killed if the test lets go of it.
pub(crate) struct RunningCell {
    pub run: Proc,
    pub ns: String,
    pub out: PathBuf,
    pub file: PathBuf,
}

impl RunningCell {
    /// `nerve run` of `base` with `extra`, waiting until its command broker serves.
    pub fn start(scratch: &Scratch, test: &str, base: &str, extra: &str, args: &[&str]) -> Self {
        let file = crate::harness::cell(scratch, test, base, extra);
        let ns = namespace(test);
        let out = scratch.path(&format!("{test}-run"));
        let mut all = vec![
            "run",
            file.to_str().unwrap(),
            "--namespace",
            &ns,
            "--out",
            out.to_str().unwrap(),
            "--no-check",
        ];
        all.extend_from_slice(args);
        let run = Proc::start(&scratch.dir, &all);
        let cell = Self { run, ns, out, file };
        cell.wait_for_status();
        cell
    }

    /// Until the cell publishes its status (the broker is up and the loop ticks).
    fn wait_for_status(&self) {
        let until = Instant::now() + Duration::from_secs(30);
        loop {
            if let Ok(mut c) = Client::read_only(&self.ns)
                && c.state(Duration::from_secs(2)).is_ok()
            {
                return;
            }
            assert!(Instant::now() < until, "the cell never served its status");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn client(&self, name: &str) -> Client {
        Client::connect(&self.ns, name).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Ends the run (SIGTERM, as systemd would) and returns its exit code and stderr.
    pub fn stop(self) -> (Option<i32>, String, PathBuf) {
        self.run.signal(SIGTERM);
        let out = self.run.wait(Duration::from_secs(30));
        // The run's report (stdout) after its log (stderr): a failed exit names its cause there.
        let said = format!("{}{}", text(&out.stderr), text(&out.stdout));
        (out.status.code(), said, self.out)
    }
}

pub(crate) fn events(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

pub(crate) fn events_named<'a>(
    events: &'a [serde_json::Value],
    name: &str,
) -> Vec<&'a serde_json::Value> {
    events.iter().filter(|e| e["event"] == name).collect()
}

fn python_ready() -> bool {
    Command::new("python3")
        .args(["-c", "import nerve_client, iceoryx2"])
        .status()
        .is_ok_and(|s| s.success())
}

fn python_example() -> PathBuf {
    config("").join("../python/examples/servo_circle.py")
}

#[test]
fn a_move_ends_done_within_tolerance_and_waypoints_pass_each_point() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("cmd-move");
    let cell = RunningCell::start(
        &scratch,
        "cmd-move",
        "paper-two-link-approach.toml",
        &format!("{SERVICE}{TOLERANT}{PATIENT}"),
        &[],
    );
    let mut c = cell.client("e2e-move");
    c.claim(Duration::from_secs(2)).unwrap();
    let done = c
        .move_to(Target::Task(&[0.9, 1.1]), MoveOptions::default())
        .unwrap()
        .wait(Duration::from_secs(10))
        .unwrap();
    assert!(done.done() && done.error() < 1e-3, "{done:?}");
    let p = done.position();
    assert!(
        (p[0] - 0.9).abs() < 2e-3 && (p[1] - 1.1).abs() < 2e-3,
        "{p:?}"
    );
    // Waypoints in joint space: each reached at rest, the last one held.
    let points: [&[f64]; 3] = [&[0.2, 1.4], &[-0.1, 1.7], &[0.0, 1.5]];
    let targets: Vec<Target> = points.iter().map(|p| Target::Joints(p)).collect();
    let done = c
        .waypoints(
            &targets,
            MoveOptions {
                velocity_scaling: 0.5,
                acceleration_scaling: 0.5,
            },
        )
        .unwrap()
        .wait(Duration::from_secs(20))
        .unwrap();
    assert!(
        (done.q()[0] - 0.0).abs() < 5e-3 && (done.q()[1] - 1.5).abs() < 5e-3,
        "{done:?}"
    );
    c.release().unwrap();
    let cell_file = cell.file.clone();
    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    let ev = events(&out);
    assert_eq!(events_named(&ev, "claim").len(), 1, "{ev:?}");
    let started: Vec<_> = events_named(&ev, "started")
        .into_iter()
        .map(|e| e["kind"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(started[..2], ["move", "waypoints"], "{started:?}");
    assert_eq!(events_named(&ev, "release").len(), 1);
    // The supervisor followed the same reference: no stop, and its records are the
    // controller's commands.
    let summary = json(&out.join("summary.json"));
    assert!(summary["safe_stop"].is_null(), "{summary}");
    let motions: Vec<MotionRecord> = read_messages(&out.join("recording.mcap"))
        .unwrap()
        .into_iter()
        .filter(|m| m.topic == MotionRecord::TOPIC)
        .map(|m| cdr::decode(&m.data).unwrap())
        .collect();
    assert!(
        motions.len() >= 4,
        "move, waypoints, release's hold, the end's hold"
    );
    assert_within_limits(&cell_file, &references(&out));
    assert_no_loop_allocations(&out);
}

#[test]
fn a_second_client_is_refused_naming_the_first_and_every_invalid_command_by_its_reason() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("cmd-refuse");
    // The paper cell's own circle plays: the refusals must not disturb it.
    let cell = RunningCell::start(
        &scratch,
        "cmd-refuse",
        "paper-two-link-approach.toml",
        &format!("[loop]\nduration_s = \"until_stopped\"\n{TOLERANT}{PATIENT}"),
        &[],
    );
    let mut first = cell.client("first");
    first.claim(Duration::from_secs(2)).unwrap();
    let mut second = cell.client("second");
    match second.claim(Duration::from_secs(2)) {
        Err(Error::Refused {
            reason: Reason::HeldByOther,
            holder: Some(h),
            ..
        }) => {
            assert_eq!(h.name, "first");
            assert_eq!(h.client, first.id());
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        second.move_to(Target::Task(&[1.0, 1.0]), MoveOptions::default()),
        Err(Error::NotInControl)
    ));
    // On the circle (after the approach), before and after the refusals.
    let until = Instant::now() + Duration::from_secs(10);
    let before = loop {
        let s = first.state(Duration::from_secs(1)).unwrap();
        if s.phase() == Some(nerve_motion::Phase::Trajectory) {
            break s;
        }
        assert!(Instant::now() < until, "never on the circle: {s:?}");
        std::thread::sleep(Duration::from_millis(10));
    };
    let bad: Vec<(Target, MoveOptions, Reason)> = vec![
        (
            Target::Task(&[1.0]),
            MoveOptions::default(),
            Reason::WrongDimension,
        ),
        (
            Target::Task(&[f64::NAN, 1.0]),
            MoveOptions::default(),
            Reason::NonFinite,
        ),
        (
            Target::Joints(&[0.0, 3.0]),
            MoveOptions::default(),
            Reason::OutsideJointLimits,
        ),
        (
            Target::Task(&[2.5, 0.0]),
            MoveOptions::default(),
            Reason::Unreachable,
        ),
        (
            Target::Task(&[1.0, 1.0]),
            MoveOptions {
                velocity_scaling: 0.0,
                acceleration_scaling: 1.0,
            },
            Reason::BadScaling,
        ),
    ];
    for (target, options, reason) in bad {
        match first.move_to(target, options) {
            Err(Error::Refused { reason: r, .. }) => assert_eq!(r, reason, "{target:?}"),
            Err(e) => panic!("{target:?}: {e}"),
            Ok(_) => panic!("{target:?} was taken"),
        }
    }
    // The circle went on untouched.
    let after = first.state(Duration::from_secs(1)).unwrap();
    assert_eq!(
        after.phase(),
        Some(nerve_motion::Phase::Trajectory),
        "{after:?}"
    );
    assert!(after.seq() > before.seq());
    drop((first, second));
    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    let ev = events(&out);
    assert_eq!(events_named(&ev, "claim_refused").len(), 1, "{ev:?}");
    let reasons: Vec<&str> = events_named(&ev, "refused")
        .iter()
        .map(|e| e["reason"].as_str().unwrap())
        .collect();
    for r in [
        "not_owner",
        "wrong_dimension",
        "non_finite",
        "outside_joint_limits",
        "unreachable",
        "bad_scaling",
    ] {
        assert!(reasons.contains(&r), "{r} not in {reasons:?}");
    }
    let summary = json(&out.join("summary.json"));
    assert!(summary["safe_stop"].is_null(), "{summary}");
    assert_no_loop_allocations(&out);
}

#[test]
fn a_client_of_another_cell_is_refused_by_the_fingerprint() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("cmd-other");
    let cell = RunningCell::start(
        &scratch,
        "cmd-other",
        "paper-two-link-approach.toml",
        &format!("{SERVICE}{TOLERANT}"),
        &[],
    );
    // The three-link cell under the paper cell's namespace: another fingerprint.
    let mut other = nerve_config::CellConfig::load(&config("planar-three-link.toml")).unwrap();
    other.ipc.namespace = Some(cell.ns.clone());
    match Client::connect_cell(&other, "intruder") {
        Err(Error::OtherCell(m)) => {
            assert!(
                m.contains("planar-three-link") && m.contains("cmd-other"),
                "{m}"
            )
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("another cell's client joined"),
    }
    // Its own cell's config joins.
    let own = nerve_config::CellConfig::load(&cell.file).unwrap();
    let mut own = own;
    own.ipc.namespace = Some(cell.ns.clone());
    Client::connect_cell(&own, "own").unwrap();
    let (code, stderr, _) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
}

#[test]
fn the_cli_moves_holds_and_watches() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("cmd-cli");
    let cell = RunningCell::start(
        &scratch,
        "cmd-cli",
        "paper-two-link-approach.toml",
        &format!("{SERVICE}{TOLERANT}{PATIENT}"),
        &[],
    );
    let moved = nerve(&scratch.dir, &["move", &cell.ns, "--task", "0.95", "1.05"]);
    assert_eq!(moved.status.code(), Some(0), "{}", text(&moved.stderr));
    assert!(
        text(&moved.stdout).contains("nerve move: done in"),
        "{}",
        text(&moved.stdout)
    );
    // By its config file: checked against the running cell.
    let file = cell.file.to_str().unwrap();
    let moved = nerve(
        &scratch.dir,
        &[
            "move",
            file,
            "--namespace",
            &cell.ns,
            "--joints",
            "0.1",
            "1.4",
        ],
    );
    assert_eq!(moved.status.code(), Some(0), "{}", text(&moved.stderr));
    let refused = nerve(&scratch.dir, &["move", &cell.ns, "--task", "3", "0"]);
    assert_eq!(refused.status.code(), Some(1));
    assert!(
        text(&refused.stderr).contains("unreachable"),
        "{}",
        text(&refused.stderr)
    );
    let held = nerve(&scratch.dir, &["hold", &cell.ns]);
    assert_eq!(held.status.code(), Some(0), "{}", text(&held.stderr));
    // Not a terminal: plain lines, once a second.
    let watched = nerve(&scratch.dir, &["watch", &cell.ns, "--seconds", "2.5"]);
    assert_eq!(watched.status.code(), Some(0), "{}", text(&watched.stderr));
    let lines: Vec<String> = text(&watched.stdout).lines().map(str::to_owned).collect();
    assert!((2..=4).contains(&lines.len()), "{lines:?}");
    assert!(
        lines
            .iter()
            .all(|l| l.starts_with("seq ") && l.contains("held")),
        "{lines:?}"
    );
    let nowhere = nerve(&scratch.dir, &["watch", "no-such-cell", "--seconds", "1"]);
    assert_eq!(nowhere.status.code(), Some(1));
    assert!(text(&nowhere.stderr).contains("no cell in namespace no-such-cell"));
    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    // Each command claimed control (the refused move's too) and gave it back.
    let ev = events(&out);
    assert_eq!(events_named(&ev, "claim").len(), 4, "{ev:?}");
    assert_eq!(events_named(&ev, "release").len(), 4, "{ev:?}");
}

/// The approach cell as a service, for a Python client (None: no Python peer installed,
/// where that may be skipped).
pub(crate) struct PythonCell {
    // Dropped in this order: the cell killed, its directory removed, the next test let in.
    pub cell: RunningCell,
    pub scratch: Scratch,
    pub _one_at_a_time: std::sync::MutexGuard<'static, ()>,
}

impl PythonCell {
    fn start(test: &str) -> Option<Self> {
        Self::start_with(test, "")
    }

    /// With `extra` config after the service's.
    pub fn start_with(test: &str, extra: &str) -> Option<Self> {
        if !nerve_testkit::precondition(
            python_ready(),
            "python3 with nerve_client and iceoryx2 0.9.3 (tools/setup.sh)",
        ) {
            return None;
        }
        let _one_at_a_time = realtime_lock();
        let scratch = Scratch::new(test);
        let cell = RunningCell::start(
            &scratch,
            test,
            "paper-two-link-approach.toml",
            &format!("{SERVICE}{TOLERANT}{extra}"),
            &[],
        );
        Some(Self {
            cell,
            scratch,
            _one_at_a_time,
        })
    }
}

/// Runs the Python servo example at `rate` Hz against `ns`; returns its output.
fn servo_from_python(scratch: &Scratch, ns: &str, rate: &str, seconds: &str) -> Proc {
    let child = Command::new("python3")
        .arg(python_example())
        .args([ns, "--rate", rate, "--seconds", seconds])
        .current_dir(&scratch.dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    Proc { child }
}

#[test]
fn python_servos_a_circle_at_250_hz_and_1_khz() {
    // Bound in this order so that they drop in the struct's (the reverse).
    let Some(PythonCell {
        _one_at_a_time,
        scratch,
        cell,
    }) = PythonCell::start("cmd-python")
    else {
        return;
    };
    for rate in ["250", "1000"] {
        let out = servo_from_python(&scratch, &cell.ns, rate, "2").wait(Duration::from_secs(30));
        let stdout = text(&out.stdout);
        assert_eq!(out.status.code(), Some(0), "{stdout}{}", text(&out.stderr));
        // "servo_circle: N targets at R Hz, the reference p50 X mm, p99 X mm, at most X mm
        // and the tip p50 Y mm, ..."
        let number = |after: &str| -> f64 {
            stdout
                .split(after)
                .nth(1)
                .and_then(|s| s.split(' ').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("no number after {after:?}: {stdout}"))
        };
        let sent = number("servo_circle: ");
        let rate: f64 = rate.parse().unwrap();
        assert!(
            sent > 1.5 * rate,
            "{sent} targets in 2 s at {rate} Hz: {stdout}"
        );
        // The reference on the client's path (a plan's duration behind each target it
        // would be millimetres off at every status), the arm within the cell's tracking. The
        // median: on a loaded VM the worst reaches millimetres with no gap in the stream
        // (likeliest: targets delivered in bunches; not pinned down).
        assert!(number("the reference p50 ") < 1.0, "{stdout}");
        assert!(number("and the tip p50 ") < 5.0, "{stdout}");
    }
    let cell_file = cell.file.clone();
    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    let ev = events(&out);
    assert!(
        events_named(&ev, "servo_targets_started")
            .iter()
            .map(|e| e["count"].as_u64().unwrap())
            .sum::<u64>()
            > 2000,
        "{ev:?}"
    );
    assert_within_limits(&cell_file, &references(&out));
    assert_no_loop_allocations(&out);
}

#[test]
fn a_client_killed_mid_servo_leaves_the_cell_holding_within_the_limits() {
    // Bound in this order so that they drop in the struct's (the reverse).
    let Some(PythonCell {
        _one_at_a_time,
        scratch,
        cell,
    }) = PythonCell::start("cmd-kill")
    else {
        return;
    };
    let servo = servo_from_python(&scratch, &cell.ns, "250", "30");
    // Mid-circle: the stream is moving the arm.
    let mut watcher = Client::read_only(&cell.ns).unwrap();
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        let s = watcher.state(Duration::from_secs(1)).unwrap();
        if s.phase() == Some(nerve_motion::Phase::Servo) && s.holder().is_some() {
            break;
        }
        assert!(Instant::now() < until, "the servo never started: {s:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1500));
    servo.signal(SIGKILL);
    let killed = Instant::now();
    // The cell holds: no one in control, the arm at rest, within the motion limits.
    let held = loop {
        let s = watcher.state(Duration::from_secs(1)).unwrap();
        if s.holder().is_none() && s.phase() == Some(nerve_motion::Phase::Held) {
            break s;
        }
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "not held: {s:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(held.dq().iter().all(|v| v.abs() < 0.05), "{held:?}");
    drop(servo);
    let cell_file = cell.file.clone();
    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    let ev = events(&out);
    let lost = events_named(&ev, "client_lost");
    assert_eq!(lost.len(), 1, "{ev:?}");
    assert_eq!(lost[0]["owner"]["name"], "servo_circle");
    let silent = lost[0]["silent_ms"].as_f64().unwrap();
    assert!(silent < 1000.0, "{silent} ms");
    assert_within_limits(&cell_file, &references(&out));
    assert!(json(&out.join("summary.json"))["safe_stop"].is_null());
    assert_no_loop_allocations(&out);
}

/// nerve-client's example (built by `cargo test`), run against a live cell as a user runs it.
#[test]
fn the_rust_example_moves_servos_holds_and_releases() {
    let _one_at_a_time = realtime_lock();
    let example = Path::new(env!("CARGO_BIN_EXE_nerve"))
        .parent()
        .unwrap()
        .join("examples/move_and_servo");
    assert!(
        example.exists(),
        "{} is not built (cargo build -p nerve-client --example move_and_servo)",
        example.display()
    );
    let scratch = Scratch::new("cmd-example");
    let cell = RunningCell::start(
        &scratch,
        "cmd-example",
        "paper-two-link-approach.toml",
        &format!("{SERVICE}{TOLERANT}{PATIENT}"),
        &[],
    );
    let start = Client::read_only(&cell.ns)
        .unwrap()
        .state(Duration::from_secs(2))
        .unwrap()
        .q()
        .to_vec();
    // The broker serves clients off the loop's CPU: the cell pins its controller to CPU 0.
    let controller = crate::harness::child_pid(cell.run.pid(), "controller").unwrap();
    let broker = std::fs::read_dir(format!("/proc/{controller}/task"))
        .unwrap()
        .filter_map(|t| t.ok())
        .find(|t| {
            std::fs::read_to_string(t.path().join("comm")).is_ok_and(|c| c.trim() == "broker")
        })
        .expect("a broker thread");
    let status = std::fs::read_to_string(broker.path().join("status")).unwrap();
    let allowed = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap()
        .trim()
        .to_owned();
    if std::thread::available_parallelism().unwrap().get() > 1 {
        assert!(
            !allowed.split([',', '-']).any(|c| c == "0"),
            "the broker may run on CPU 0: {allowed}"
        );
    }
    let out = Command::new(&example)
        .arg(&cell.ns)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("move_and_servo: moved to"), "{stdout}");
    assert!(
        stdout.contains("in task space (0 refused, 0 stale)"),
        "{stdout}"
    );
    // The move took every joint 0.1 rad on; the stream then took the tip 2 cm back along x
    // (the paper cell works in task space). It let go: nobody holds control, and the cell
    // holds where the stream ended.
    let vectors: Vec<Vec<f64>> = stdout
        .split('[')
        .skip(1)
        .map(|v| {
            let inside = v.split(']').next().unwrap();
            inside.split(", ").map(|x| x.parse().unwrap()).collect()
        })
        .collect();
    let [moved, from, held] = &vectors[..] else {
        panic!("{stdout}")
    };
    for (m, s) in moved.iter().zip(&start) {
        assert!((m - s - 0.1).abs() < 2e-3, "{moved:?} from {start:?}");
    }
    assert!(
        (held[0] - from[0] + 0.02).abs() < 2e-3,
        "{held:?} from {from:?}"
    );
    assert!((held[1] - from[1]).abs() < 2e-3, "{held:?} from {from:?}");
    let mut watch = Client::read_only(&cell.ns).unwrap();
    let s = watch.state(Duration::from_secs(2)).unwrap();
    assert!(s.holder().is_none(), "{s:?}");
    assert!(s.task_space(), "{s:?}");
    for (p, h) in s.position().iter().zip(held) {
        assert!((p - h).abs() < 2e-3, "{:?} against {held:?}", s.position());
    }
    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    let events = events(&out);
    assert_eq!(events_named(&events, "claim").len(), 1, "{events:#?}");
    assert_eq!(events_named(&events, "release").len(), 1, "{events:#?}");
    assert!(
        events_named(&events, "client_lost").is_empty(),
        "{events:#?}"
    );
}

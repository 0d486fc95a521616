//! `nerve bench`, run as a user runs it: every figure, its files and well-formed numbers
//! (never a timing: this VM stalls too often for a latency to be a test's verdict).

use std::path::Path;

use crate::harness::{Scratch, config, json, nerve, realtime_lock, text};

/// The figures' rows, in the table's order.
const ROWS: &[&str] = &[
    "wake_latency_p99",
    "deadline_misses_per_10k",
    "deadline_misses_one_cpu_per_10k",
    "roundtrip_spin_p50",
    "roundtrip_event_p50",
    "lockstep_cycles_per_s",
    "lockstep_whole_process_cycles_per_s",
    "highest_sustained_rate",
    "command_to_broker",
    "command_to_loop",
];

fn cyclictest_installed() -> bool {
    std::process::Command::new("cyclictest")
        .arg("--help")
        .output()
        .is_ok()
}

/// The intervals of an HdrHistogram interval log: one line per window.
fn intervals(log: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    assert!(
        text.contains("#[Histogram log format version 1.3]"),
        "{}: not an interval log:\n{text}",
        log.display()
    );
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("\"StartTimestamp\""))
        .map(str::to_owned)
        .collect()
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(b"\x89PNG"),
        "{} is not a PNG",
        path.display()
    );
}

fn row<'a>(bench: &'a serde_json::Value, id: &str) -> &'a serde_json::Value {
    bench["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["id"] == id)
        .unwrap_or_else(|| panic!("no row {id}: {bench:#}"))
}

#[test]
fn a_quick_bench_measures_every_figure_beside_its_baseline_and_leaves_its_files() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("bench-quick");
    let dir = scratch.path("bench");
    let out = nerve(
        &scratch.dir,
        &["bench", "--quick", "--out", dir.to_str().unwrap()],
    );
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "{stdout}\n{stderr}");

    // The table on stdout, the same in table.md, every row in bench.json.
    assert!(
        stdout.contains("| figure | nerve | baseline, same run | ratio | goal | verdict |"),
        "{stdout}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("table.md")).unwrap(),
        stdout
    );
    // Progress on stderr, one line per window.
    let bench = json(&dir.join("bench.json"));
    let ids: Vec<&str> = bench["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ROWS, "{bench:#}");
    for r in bench["rows"].as_array().unwrap() {
        let verdict = r["verdict"].as_str().unwrap();
        assert!(
            ["met", "missed", "reported"].contains(&verdict),
            "every figure was measured: {r:#}"
        );
        for ratio in r["ratios"].as_array().unwrap() {
            // A ratio is a number (0 when nerve saw nothing, as a quiet second may), or null
            // when only the baseline saw nothing.
            let value = &ratio["ratio"];
            assert!(
                value.is_null() || value.as_f64().is_some_and(|x| x.is_finite() && x >= 0.0),
                "{r:#}"
            );
        }
        assert!(stdout.contains(r["figure"].as_str().unwrap()), "{stdout}");
    }
    for id in [
        "highest_sustained_rate",
        "command_to_broker",
        "command_to_loop",
    ] {
        assert_eq!(row(&bench, id)["verdict"], "reported", "{bench:#}");
    }

    // Every window ran, in order, and says what it measured (cyclictest runs at the
    // plant's priority, which needs root).
    let cyclictest = cyclictest_installed();
    let root = nerve_testkit::is_root();
    let windows = bench["windows"].as_array().unwrap();
    // cell: nerve, nerve on one CPU, probe (, cyclictest); spin: nerve, raw; event: nerve
    // and two raw; lockstep: nerve, raw and the two whole processes; rates: nerve and probe
    // at each of four rates; commands: the cell with its two clients, the raw one-way.
    // When even the faster whole process was the slower of the pair, the pair is measured
    // once or twice more (its row's notes say so).
    let whole = windows
        .iter()
        .filter(|w| {
            w["side"]
                .as_str()
                .is_some_and(|s| s.starts_with("nerve_whole"))
        })
        .count();
    assert!([2, 4, 6].contains(&whole), "{windows:#?}");
    let expected = if cyclictest { 4 } else { 3 } + 2 + 3 + 2 + whole + 8 + 2;
    assert_eq!(windows.len(), expected, "{windows:#?}");
    let mut last_start = -1.0;
    for w in windows {
        let start = w["start_s"].as_f64().unwrap();
        assert!(start >= last_start, "{windows:#?}");
        last_start = start;
        let result = w["result"].as_str().unwrap();
        assert!(
            !result.starts_with("failed") || (w["side"] == "cyclictest" && !root),
            "{w:#}"
        );
        if let Some(run) = w["dir"].as_str() {
            let summary = json(&Path::new(run).join("summary.json"));
            assert!(summary["cycles"].as_u64().unwrap() > 0, "{run}");
        }
    }
    assert!(
        stderr.contains(&format!("[{expected}/{expected}]")),
        "{stderr}"
    );

    // Per figure a plot and one interval per window of each side.
    for figure in [
        "wake_latency",
        "deadline_misses",
        "roundtrip_spin",
        "roundtrip_event",
        "lockstep",
        "rates",
        "decomposition",
        "decomposition_one_cpu",
        "decomposition_spin",
        "decomposition_event",
        "command_to_broker",
        "command_to_loop",
    ] {
        assert_png(&dir.join(figure).join("latency.png"));
    }
    for (figure, side) in [
        ("wake_latency", "nerve"),
        ("wake_latency", "probe"),
        ("deadline_misses", "nerve"),
        ("deadline_misses", "nerve_one_cpu"),
        ("roundtrip_spin", "nerve"),
        ("roundtrip_spin", "raw"),
        ("roundtrip_event", "raw"),
        ("roundtrip_event", "raw_fd_poll"),
        ("lockstep", "raw"),
        ("rates", "nerve_10khz"),
        ("rates", "probe_10khz"),
        ("decomposition", "controller_wake"),
        ("command_to_broker", "rust"),
        ("command_to_broker", "python"),
        ("command_to_broker", "raw"),
        ("command_to_loop", "rust"),
        ("command_to_loop", "python"),
    ] {
        let log = dir.join(figure).join(format!("{side}.hlog"));
        assert_eq!(intervals(&log).len(), 1, "{}", log.display());
    }

    // The wake-up figure sets cyclictest beside the doctor's thread, or says why it could not.
    let wake = row(&bench, "wake_latency_p99");
    let baselines: Vec<&str> = wake["ratios"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["baseline"].as_str().unwrap())
        .collect();
    if cyclictest && root {
        assert_eq!(baselines, ["probe", "cyclictest"]);
        assert_eq!(
            intervals(&dir.join("wake_latency/cyclictest.hlog")).len(),
            1
        );
    } else {
        assert_eq!(baselines, ["probe"]);
        let why = if cyclictest {
            "cyclictest failed"
        } else {
            "cyclictest not installed"
        };
        assert!(wake["baseline"].as_str().unwrap().contains(why), "{wake:#}");
    }

    // The decomposition covers every answered tick, and its misses add up.
    let cell = &bench["decomposition"]["cell"];
    let stages = cell["stages"].as_object().unwrap();
    for stage in [
        "plant_wake",
        "plant_publish",
        "controller_wake",
        "compute",
        "controller_publish",
        "plant_receive",
    ] {
        assert!(stages[stage]["count"].as_u64().unwrap() > 0, "{cell:#}");
    }
    let misses = &cell["misses"];
    let n = misses["misses"].as_u64().unwrap();
    let late: u64 = misses["late_by_stage"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(
        misses["unanswered"].as_u64().unwrap() + late,
        n,
        "{misses:#}"
    );
    let lengths: u64 = misses["episode_lengths"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(lengths, misses["episodes"].as_u64().unwrap());
    assert_eq!(
        cell["stages"]["plant_wake"]["count"], misses["ticks"],
        "every tick has a plant wake-up"
    );
    let lockstep = &bench["details"]["lockstep"];
    assert!(lockstep["nerve_cycles_per_s"].as_f64().unwrap() > 0.0);
    assert!(lockstep["raw_cycles_per_s"].as_f64().unwrap() > 0.0);
    // The whole processes, --quick's 1 s and 5 s of simulated time, timed from start to exit.
    let whole = &lockstep["whole_process"];
    for (length, seconds, cycles) in [("short", 1.0, 1000), ("long", 5.0, 5000)] {
        assert_eq!(whole[length]["seconds"], seconds, "{whole:#}");
        let runs = whole[length]["runs"].as_array().unwrap();
        assert_eq!(runs.len(), 1, "{whole:#}");
        assert_eq!(runs[0]["cycles"], cycles, "{whole:#}");
        assert!(runs[0]["wall_s"].as_f64().unwrap() > 0.0, "{whole:#}");
    }
    assert!(whole["marginal_cycles_per_s"].as_f64().unwrap() > 0.0);
    // The command path: both clients' targets taken by the loop and seen in the status, the
    // raw stream's received; per target the broker reads it before the loop takes it.
    let commands = &bench["details"]["commands"];
    for client in ["rust", "python"] {
        let (sent, seen) = (
            commands[client]["sent"].as_u64().unwrap(),
            commands[client]["seen"].as_u64().unwrap(),
        );
        assert!(
            sent >= 200 && seen > sent / 2 && seen <= sent,
            "{commands:#}"
        );
        let (broker, to_loop) = (&commands["to_broker"][client], &commands["to_loop"][client]);
        assert_eq!(broker["count"], seen, "{commands:#}");
        assert!(
            broker["p50_ns"].as_u64().unwrap() <= to_loop["p50_ns"].as_u64().unwrap(),
            "{commands:#}"
        );
    }
    assert!(
        commands["raw"]["received"].as_u64().unwrap() >= 200,
        "{commands:#}"
    );
    assert!(
        commands["problems"].as_array().unwrap().is_empty(),
        "{commands:#}"
    );
    // The built-in paper cell, written where the variants extend it.
    assert!(dir.join("cells/paper-two-link.toml").exists());
    assert!(
        bench["machine"]["kernel"]
            .as_str()
            .unwrap()
            .starts_with("Linux")
    );
}

#[test]
fn bench_runs_only_the_groups_asked_for() {
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("bench-only");
    let dir = scratch.path("bench");
    let cell = config("paper-two-link.toml");
    let out = nerve(
        &scratch.dir,
        &[
            "bench",
            cell.to_str().unwrap(),
            "--only",
            "lockstep",
            "--rounds",
            "2",
            "--lockstep-cycles",
            "2000",
            "--process-seconds",
            "1,2",
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let bench = json(&dir.join("bench.json"));
    let rows = bench["rows"].as_array().unwrap();
    let ids: Vec<&str> = rows.iter().map(|r| r["id"].as_str().unwrap()).collect();
    assert_eq!(
        ids,
        [
            "lockstep_cycles_per_s",
            "lockstep_whole_process_cycles_per_s"
        ]
    );
    assert_eq!(
        bench["plan"]["process_seconds"],
        serde_json::json!([1.0, 2.0])
    );
    // Two rounds, each side once a round, the order flipped in the second; then, when
    // even the fastest 1 s process was the slower (1 s against 2 s is close here), the pair
    // once or twice more, said so in the row's notes.
    let sides: Vec<&str> = bench["windows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["side"].as_str().unwrap())
        .collect();
    assert_eq!(
        sides[..8],
        [
            "nerve",
            "raw",
            "nerve_whole_short",
            "nerve_whole_long",
            "nerve_whole_long",
            "nerve_whole_short",
            "raw",
            "nerve"
        ]
    );
    let again = &sides[8..];
    assert!(
        again.len() <= 4
            && again
                .chunks(2)
                .all(|p| p == ["nerve_whole_short", "nerve_whole_long"]),
        "{sides:?}"
    );
    let notes = rows[1]["notes"].to_string();
    assert_eq!(
        notes.matches("both measured again").count(),
        again.len() / 2,
        "{notes}"
    );
    assert_eq!(intervals(&dir.join("lockstep/nerve.hlog")).len(), 2);
    assert!(!dir.join("wake_latency").exists());
}

#[test]
fn bench_refuses_bad_options_by_name() {
    let scratch = Scratch::new("bench-bad");
    for (args, says) in [
        (
            &["--seconds", "0"][..],
            "--seconds must be 0.1 to 600 seconds, got 0",
        ),
        (&["--rounds", "0"][..], "--rounds must be 1 to 100, got 0"),
        (
            &["--lockstep-cycles", "5"][..],
            "--lockstep-cycles must be 100 to 10 000 000, got 5",
        ),
        (
            &["--process-seconds", "60,6"][..],
            "--process-seconds must be two lengths, the shorter first, each 0.1 to 3600 \
             seconds, got [60.0, 6.0]",
        ),
    ] {
        let mut all = vec!["bench", "--out", "unused"];
        all.extend_from_slice(args);
        let out = nerve(&scratch.dir, &all);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        assert!(text(&out.stderr).contains(says), "{}", text(&out.stderr));
    }
    // A cell the real-time plant cannot run is refused with the config's own message.
    let no_limit = scratch.path("no-limit.toml");
    let paper = std::fs::read_to_string(config("paper-two-link.toml")).unwrap();
    let without: String = paper
        .lines()
        .filter(|l| !l.starts_with("torque_limit"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&no_limit, without).unwrap();
    let out = nerve(&scratch.dir, &["bench", no_limit.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("robot.torque_limit"),
        "{}",
        text(&out.stderr)
    );
}

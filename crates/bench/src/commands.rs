//! The command path: a servo target from a client's publish to the broker's receipt, and
//! on to the loop's take, from a Rust client (nerve-client) and a Python one
//! (python/nerve_client), beside a raw iceoryx2 one-way stream of the same samples waited
//! for the same way (`baseline::oneway`).
//!
//! The cell's side is one `nerve run` of the cell holding its pose (`[trajectory] kind =
//! "hold"`, realtime at its own rate) with the clients, one after the other, each servoing
//! the pose the arm holds at [`CLIENT_RATE_HZ`] for the window's length, as a user's program
//! would. Each command the loop takes comes back in the status with three stamps (its
//! client's send, the broker's read, the loop's take: CLOCK_MONOTONIC, the same clock in
//! every process of the host); a client reads the status between its sends and keeps each
//! command once. The loop takes commands at its ticks, so the path to the loop includes the
//! wait for the next tick (up to a period); the path to the broker is the one the raw
//! stream compares with.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nerve_client::{Client, Target};
use nerve_config::{LoopMode, Space};
use nerve_motion::Phase;
use serde::Serialize;
use serde_json::json;

use crate::baseline;
use crate::cell_run::{Variant, Waits};
use crate::report::{Ratio, Row, Verdict, percentiles, ratio, us};
use crate::series::{Series, plot};
use crate::{Bench, Group, Outcome, Window, note_plot};

/// How often the clients send a servo target: ur_rtde's servoJ rate, and the README's
/// Python example's.
pub const CLIENT_RATE_HZ: f64 = 250.0;

/// Start-up, the approach to the held pose and the clients' hand-over, in the cell's run
/// beyond the clients' own seconds.
const MARGIN_S: f64 = 4.0;

/// How long a client waits for the cell to be up and at rest.
const PATIENCE: Duration = Duration::from_secs(30);

const PYTHON_CLIENT: &str = include_str!("servo_client.py");

/// A cell that holds its pose until commanded (approached from where the arm stands: a
/// held pose has no trajectory to step onto).
const HOLD: &str = "\n[trajectory]\nkind = \"hold\"\n\n[motion]\nstart = \"approach\"\n";

/// One command's way: its client's send, the broker's read, the loop's take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hop {
    pub sent_ns: u64,
    pub brokered_ns: u64,
    pub taken_ns: u64,
}

impl Hop {
    fn to_broker(self) -> u64 {
        self.brokered_ns.saturating_sub(self.sent_ns)
    }
    fn to_loop(self) -> u64 {
        self.taken_ns.saturating_sub(self.sent_ns)
    }
}

/// What one client saw: the targets it sent, and the way of each the loop took that it saw
/// in the status (a target the loop took in the same tick as a newer one shows only as the
/// newer one's).
#[derive(Debug, Clone, Default)]
pub struct ClientWindow {
    pub sent: u64,
    pub taken: Vec<Hop>,
}

/// Connects to the cell under `namespace` once it is up and at rest, claims control, servos
/// the held pose for `seconds` and releases control.
pub fn rust_client(namespace: &str, space: Space, seconds: f64) -> Result<ClientWindow, String> {
    let e = |e: nerve_client::Error| format!("Rust client: {e}");
    let until = Instant::now() + PATIENCE;
    let mut cell = loop {
        match Client::connect(namespace, "bench-rust") {
            Ok(c) => break c,
            Err(err) if Instant::now() > until => return Err(e(err)),
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    };
    loop {
        let s = cell.state(PATIENCE).map_err(e)?;
        if s.phase() == Some(Phase::Held) {
            break;
        }
        if Instant::now() > until {
            return Err(format!(
                "Rust client: the cell did not come to rest ({s:?})"
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    cell.claim(Duration::from_secs(5)).map_err(e)?;
    let pose = cell.state(PATIENCE).map_err(e)?.position().to_vec();
    let target = match space {
        Space::Joint => Target::Joints(&pose),
        Space::Task => Target::Task(&pose),
    };
    let period = Duration::from_secs_f64(1.0 / CLIENT_RATE_HZ);
    let start_ns = nerve_ipc::now_ns();
    let start = Instant::now();
    let mut w = ClientWindow::default();
    let mut last = 0;
    while start.elapsed().as_secs_f64() < seconds {
        if start.elapsed() >= period * w.sent as u32 {
            cell.servo(target, None, None).map_err(e)?;
            w.sent += 1;
        }
        if let Some(s) = cell.status().map_err(e)? {
            let r = &s.0;
            if r.last_sent_ns != last && r.last_sent_ns >= start_ns {
                last = r.last_sent_ns;
                w.taken.push(Hop {
                    sent_ns: r.last_sent_ns,
                    brokered_ns: r.last_brokered_ns,
                    taken_ns: r.last_taken_ns,
                });
            }
        }
        std::thread::sleep(Duration::from_micros(250));
    }
    cell.release().map_err(e)?;
    Ok(w)
}

/// The same from Python: `python3` running this crate's servo_client.py with
/// python/nerve_client (tools/setup.sh installs it).
pub fn python_client(namespace: &str, space: Space, seconds: f64) -> Result<ClientWindow, String> {
    let space = match space {
        Space::Joint => "joint",
        Space::Task => "task",
    };
    let mut child = Command::new("python3")
        .arg("-c")
        .arg(PYTHON_CLIENT)
        .args([
            namespace,
            space,
            &seconds.to_string(),
            &CLIENT_RATE_HZ.to_string(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("Python client: cannot start python3: {e}"))?;
    // Its pipes drained as it runs, and killed if it outlasts its patience.
    let (mut out, mut err) = (child.stdout.take(), child.stderr.take());
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(o) = out.as_mut() {
            let _ = o.read_to_string(&mut text);
        }
        text
    });
    let err_reader = std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(e) = err.as_mut() {
            let _ = e.read_to_string(&mut text);
        }
        text
    });
    let until = Instant::now() + PATIENCE * 2 + Duration::from_secs_f64(seconds);
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if Instant::now() > until => {
                let _ = child.kill();
                let _ = child.wait();
                return Err("Python client: did not end in time (killed)".into());
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(format!("Python client: {e}")),
        }
    };
    let (stdout, stderr) = (
        reader.join().unwrap_or_default(),
        err_reader.join().unwrap_or_default(),
    );
    if !status.success() {
        return Err(format!(
            "Python client exited with {status}: {}",
            stderr.trim()
        ));
    }
    let v: serde_json::Value = serde_json::from_str(stdout.trim())
        .map_err(|e| format!("Python client printed no result ({e}): {stdout}"))?;
    let taken = v["taken"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|h| {
            let n = |i: usize| h.get(i).and_then(serde_json::Value::as_u64);
            Some(Hop {
                sent_ns: n(0)?,
                brokered_ns: n(1)?,
                taken_ns: n(2)?,
            })
        })
        .collect();
    Ok(ClientWindow {
        sent: v["sent"].as_u64().unwrap_or(0),
        taken,
    })
}

/// What the group counted over its windows, per client.
#[derive(Debug, Clone, Default, Serialize)]
struct Counts {
    sent: u64,
    seen: u64,
    /// Why a window of this client measured nothing.
    failures: Vec<String>,
}

impl Counts {
    fn add(&mut self, w: &Result<ClientWindow, String>) {
        match w {
            Ok(w) => {
                self.sent += w.sent;
                self.seen += w.taken.len() as u64;
            }
            Err(e) => self.failures.push(e.clone()),
        }
    }
}

/// The two clients' sides of one figure, and the raw stream's.
struct Sides {
    rust: Series,
    python: Series,
}

impl Bench {
    /// The command path from the Rust and the Python client, beside the raw one-way stream.
    pub(super) fn commands_group(&mut self) -> Result<Outcome, String> {
        let seconds = self.plan.seconds;
        let rate = self.cell.timing.rate_hz;
        let space = self.cell.controller.space;
        let mut broker = Sides {
            rust: self.series("command_to_broker", "rust", "Rust client to the broker")?,
            python: self.series("command_to_broker", "python", "Python client to the broker")?,
        };
        let mut raw = self.series(
            "command_to_broker",
            "raw",
            "raw iceoryx2 one-way, ppoll wait",
        )?;
        let mut to_loop = Sides {
            rust: self.series("command_to_loop", "rust", "Rust client to the loop")?,
            python: self.series("command_to_loop", "python", "Python client to the loop")?,
        };
        let (mut rust, mut python) = (Counts::default(), Counts::default());
        let (mut raw_sent, mut raw_received) = (0u64, 0u64);
        let (mut ticks, mut misses) = (0u64, 0u64);
        let mut problems = Vec::new();
        for round in 0..self.plan.rounds {
            let mut order = ["nerve", "raw"];
            if round % 2 == 1 {
                order.reverse();
            }
            for side in order {
                if side == "raw" {
                    self.announce(&format!(
                        "raw iceoryx2 one-way command stream ({seconds} s at {CLIENT_RATE_HZ} Hz)"
                    ));
                    let start_s = self.elapsed_s();
                    let result = baseline::oneway(&self.namespace(), CLIENT_RATE_HZ, seconds);
                    let summary = match &result {
                        Ok(w) => {
                            for &v in &w.latencies_ns {
                                raw.record(v);
                            }
                            raw_sent += w.sent;
                            raw_received += w.latencies_ns.len() as u64;
                            format!(
                                "{} sent, {} received, publish to receipt p50 {}",
                                w.sent,
                                w.latencies_ns.len(),
                                us(crate::median(&w.latencies_ns))
                            )
                        }
                        Err(e) => {
                            problems.push(e.clone());
                            format!("failed: {e}")
                        }
                    };
                    raw.end_window(start_s, seconds)?;
                    self.done(Window {
                        group: Group::Commands,
                        side: "raw",
                        round,
                        start_s,
                        seconds,
                        result: summary,
                        dir: None,
                    });
                    continue;
                }
                let variant = Variant {
                    name: "commands".into(),
                    mode: LoopMode::Realtime,
                    rate_hz: rate,
                    duration_s: 2.0 * seconds + MARGIN_S,
                    waits: Waits::AsConfigured,
                    extra: HOLD,
                };
                // The run's namespace, as nerve_window takes it before the window is done.
                let ns = self.namespace();
                let (run, start_s, clients) = std::thread::scope(|scope| {
                    let clients = scope.spawn(|| {
                        let r = rust_client(&ns, space, seconds);
                        let p = python_client(&ns, space, seconds);
                        (r, p)
                    });
                    let (run, start_s) = self.nerve_window(Group::Commands, round, &variant);
                    let clients = clients.join().unwrap_or_else(|_| {
                        let e = || Err("the client thread panicked".to_owned());
                        (e(), e())
                    });
                    (run, start_s, clients)
                });
                match run {
                    Ok(run) => {
                        ticks += run.ticks.len() as u64;
                        misses += run.ticks.iter().filter(|t| t.missed).count() as u64;
                        problems.extend(run.problem);
                    }
                    Err(e) => problems.push(e),
                }
                let (r, p) = clients;
                for (w, into_broker, into_loop) in [
                    (&r, &mut broker.rust, &mut to_loop.rust),
                    (&p, &mut broker.python, &mut to_loop.python),
                ] {
                    for h in w.iter().flat_map(|w| &w.taken) {
                        into_broker.record(h.to_broker());
                        into_loop.record(h.to_loop());
                    }
                    into_broker.end_window(start_s, variant.duration_s)?;
                    into_loop.end_window(start_s, variant.duration_s)?;
                }
                rust.add(&r);
                python.add(&p);
                problems.extend(r.err().into_iter().chain(p.err()));
            }
        }
        let name = &self.cell.name;
        note_plot(
            &mut problems,
            plot(
                &self.dir.join("command_to_broker"),
                &format!("{name}: a servo target from the client's publish to the broker"),
                &[&broker.rust, &broker.python, &raw],
            ),
        );
        note_plot(
            &mut problems,
            plot(
                &self.dir.join("command_to_loop"),
                &format!("{name}: a servo target from the client's publish to the loop's take"),
                &[&to_loop.rust, &to_loop.python],
            ),
        );
        let raw_s = raw.summary();
        let [rb, pb, rl, pl] =
            [&broker.rust, &broker.python, &to_loop.rust, &to_loop.python].map(|s| s.summary());
        let p50_p99 =
            |s: &nerve_report::TimingSummary| format!("p50 {}, p99 {}", us(s.p50_ns), us(s.p99_ns));
        let both = |r: &nerve_report::TimingSummary, p: &nerve_report::TimingSummary| {
            format!("Rust {}; Python {}", p50_p99(r), p50_p99(p))
        };
        let ratios = |r: &nerve_report::TimingSummary, p: &nerve_report::TimingSummary| {
            [("Rust / raw", r), ("Python / raw", p)]
                .into_iter()
                .filter(|(_, s)| s.count > 0 && raw_s.count > 0)
                .map(|(name, s)| Ratio {
                    baseline: name.into(),
                    ratio: ratio(s.p50_ns as f64, raw_s.p50_ns as f64),
                })
                .collect::<Vec<_>>()
        };
        let verdict = |ratios: &[Ratio]| {
            if ratios.len() == 2 {
                Verdict::Reported
            } else {
                Verdict::NotMeasured
            }
        };
        let counted = format!(
            "targets sent / seen taken: Rust {} / {}, Python {} / {}; raw {} sent, {} received; \
             the cell's deadline misses while the clients servoed: {misses} in {ticks} ticks",
            rust.sent, rust.seen, python.sent, python.seen, raw_sent, raw_received
        );
        let mut notes = vec![
            format!(
                "Rust {}; Python {}; raw {}",
                percentiles(&rb),
                percentiles(&pb),
                percentiles(&raw_s)
            ),
            counted.clone(),
        ];
        notes.extend(problems.iter().cloned());
        let broker_ratios = ratios(&rb, &pb);
        let loop_ratios = ratios(&rl, &pl);
        let period_ns = self.period_ns();
        let rows = vec![
            Row {
                id: "command_to_broker",
                figure: format!(
                    "a servo target at {CLIENT_RATE_HZ} Hz from the client's publish to the broker's receipt"
                ),
                nerve: both(&rb, &pb),
                baseline: format!("raw iceoryx2 one-way, ppoll wait: {}", p50_p99(&raw_s)),
                verdict: verdict(&broker_ratios),
                ratios: broker_ratios,
                goal: "report both".into(),
                notes,
            },
            Row {
                id: "command_to_loop",
                figure: format!(
                    "the same to the loop's take (it takes commands at its ticks: up to a period, {}, later)",
                    us(period_ns)
                ),
                nerve: both(&rl, &pl),
                baseline: format!("raw iceoryx2 one-way, ppoll wait: {}", p50_p99(&raw_s)),
                verdict: verdict(&loop_ratios),
                ratios: loop_ratios,
                goal: "report both".into(),
                notes: vec![
                    format!("Rust {}; Python {}", percentiles(&rl), percentiles(&pl)),
                    counted,
                ],
            },
        ];
        let mut details = serde_json::Map::new();
        details.insert(
            "commands".into(),
            json!({
                "client_rate_hz": CLIENT_RATE_HZ,
                "to_broker": {"rust": rb, "python": pb, "raw": raw_s},
                "to_loop": {"rust": rl, "python": pl},
                "rust": rust, "python": python,
                "raw": {"sent": raw_sent, "received": raw_received},
                "cell": {"ticks": ticks, "deadline_misses": misses},
                "problems": problems,
            }),
        );
        Ok(Outcome {
            rows,
            details,
            ..Outcome::default()
        })
    }
}

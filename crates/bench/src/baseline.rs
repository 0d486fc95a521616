//! The baselines, each measured in a window of its own between the cell's: the doctor's
//! wake-up thread (`nerve_rt::probe`), cyclictest when installed, and the raw iceoryx2
//! ping-pongs (nerve-ipc's `pingpong`) on threads of this process, periodic (spin or event
//! waits) and in lockstep.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use nerve_ipc::pingpong::{EventWait, PingPong, Side};
use nerve_ipc::{StateSample, TorqueSample, VerdictSample, flags};
use nerve_rt::probe::Request;
use nerve_rt::probe::measure::{Measurement, analyse, record};
use nerve_rt::{
    PeriodicClock, RtReport, RtRequest, WaitStrategy, apply, now_ns, spawn_normal_thread,
};

/// A window of the doctor's measuring thread.
pub struct ProbeWindow {
    /// Every tick's wake-up latency, the backlog after a stall included.
    pub latencies: Vec<u64>,
    pub period_ns: u64,
    pub measurement: Measurement,
}

impl ProbeWindow {
    /// The latencies of the wake-ups: the ticks that were not yet due when the thread last
    /// woke, as the probe counts them (after a tick a period or more late, the next was
    /// already due: backlog, not a wake-up) and as cyclictest and the plant see them.
    pub fn wakeups(&self) -> impl Iterator<Item = u64> + '_ {
        let l = &self.latencies;
        (0..l.len())
            .filter(move |&k| k == 0 || l[k - 1] < self.period_ns)
            .map(move |k| l[k])
    }
}

/// The doctor's measurement for `seconds`, with its raw latencies kept.
pub fn probe(request: &Request, seconds: f64) -> Result<ProbeWindow, String> {
    let recorded = record(request, seconds)?;
    let measurement = analyse(
        request,
        &recorded.latencies,
        seconds,
        recorded.scheduling,
        recorded.as_configured,
    );
    Ok(ProbeWindow {
        latencies: recorded.latencies,
        period_ns: request.period_ns(),
        measurement,
    })
}

/// A cyclictest window: its histogram (1 us bins) and what fell past it.
pub struct CyclictestWindow {
    /// (latency in us, count) for the bins with counts.
    pub bins: Vec<(u64, u64)>,
    /// Wake-ups past the last bin, and the longest latency (us).
    pub overflows: u64,
    pub max_us: u64,
}

impl CyclictestWindow {
    pub fn wakeups(&self) -> u64 {
        self.bins.iter().map(|b| b.1).sum::<u64>() + self.overflows
    }

    /// Wake-ups later than `budget_ns`: bin b holds [b, b + 1) us, so it counts when its
    /// upper edge is past the budget (bin 800 is late against 800 us, as the probe's strict
    /// `latency > budget` has it).
    pub fn late(&self, budget_ns: u64) -> u64 {
        self.bins
            .iter()
            .filter(|b| (b.0 + 1) * 1000 > budget_ns)
            .map(|b| b.1)
            .sum::<u64>()
            + self.overflows
    }
}

/// Histogram bins cyclictest keeps: 20 ms; longer wake-ups are counted as overflows.
const CYCLICTEST_BINS: u64 = 20_000;

/// Whether cyclictest can be started, or why not.
pub fn cyclictest_available() -> Result<(), String> {
    match Command::new("cyclictest").arg("--help").output() {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            Err("cyclictest not installed (Debian: apt-get install rt-tests)".into())
        }
        Err(e) => Err(format!("cyclictest cannot start: {e}")),
    }
}

/// `cyclictest -m -p PRIO -i PERIOD -l LOOPS -q -h 20000 [-a CPU]`, its output kept in
/// `out`.
pub fn cyclictest(
    priority: Option<u8>,
    cpu: Option<usize>,
    period_ns: u64,
    seconds: f64,
    out: &Path,
) -> Result<CyclictestWindow, String> {
    let loops = ((seconds * 1e9) / period_ns as f64).ceil() as u64;
    let mut cmd = Command::new("cyclictest");
    cmd.args(["-m", "-q"])
        .arg(format!("-i{}", (period_ns / 1000).max(1)))
        .arg(format!("-l{loops}"))
        .arg(format!("-h{CYCLICTEST_BINS}"));
    if let Some(p) = priority {
        cmd.arg(format!("-p{p}"));
    }
    if let Some(c) = cpu {
        cmd.arg(format!("-a{c}"));
    }
    let output = cmd
        .output()
        .map_err(|e| format!("cannot start cyclictest: {e}"))?;
    let text = String::from_utf8_lossy(&output.stdout).into_owned();
    let _ = std::fs::write(out, &text);
    if !output.status.success() {
        let why = String::from_utf8_lossy(&output.stderr);
        return Err(format!(
            "cyclictest failed ({}): {}",
            output.status,
            why.lines().next().unwrap_or("no message")
        ));
    }
    parse_cyclictest(&text)
}

/// Reads cyclictest's `-q -h` output: `BIN COUNT` lines, then `# Max Latencies:` and
/// `# Histogram Overflows:`.
fn parse_cyclictest(text: &str) -> Result<CyclictestWindow, String> {
    let mut w = CyclictestWindow {
        bins: Vec::new(),
        overflows: 0,
        max_us: 0,
    };
    let number = |line: &str| -> Option<u64> { line.split_whitespace().last()?.parse().ok() };
    let mut saw_max = false;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            w.max_us = number(rest).ok_or("cyclictest: unreadable Max Latencies line")?;
            saw_max = true;
        } else if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            w.overflows = number(rest).ok_or("cyclictest: unreadable overflow line")?;
        } else if !line.starts_with('#') {
            let mut fields = line.split_whitespace().map(str::parse::<u64>);
            if let (Some(Ok(bin)), Some(Ok(count)), None) =
                (fields.next(), fields.next(), fields.next())
                && count > 0
            {
                w.bins.push((bin, count));
            }
        }
    }
    if !saw_max {
        return Err("cyclictest printed no histogram (no `# Max Latencies:` line)".into());
    }
    Ok(w)
}

/// How the ping-pong's two ends wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PingPongWaits {
    Spin,
    Event(EventWait),
}

/// A periodic ping-pong window: a plant-like thread publishes a state each period and waits
/// for the torque answering it until the deadline; a controller-like thread answers each
/// state at once.
#[derive(Debug, Clone)]
pub struct PingPongSetup {
    pub namespace: String,
    pub waits: PingPongWaits,
    pub period_ns: u64,
    pub budget_ns: u64,
    pub seconds: f64,
    pub plant: RtRequest,
    pub controller: RtRequest,
}

pub struct PingPongWindow {
    pub exchanges: Exchanges,
    /// How each end's real-time set-up went.
    pub plant_rt: RtReport,
    pub controller_rt: RtReport,
}

/// What the plant-like end saw.
pub struct Exchanges {
    /// Per answered tick: state sent to torque received, minus the answering side's time
    /// from receiving the state to sending the torque.
    pub roundtrips_ns: Vec<u64>,
    pub cycles: u64,
    /// Torques that did not come by the deadline.
    pub misses: u64,
}

/// The ping-pong threads' stacks: opening an iceoryx2 node takes more than nerve-rt's small
/// helper stack in an unoptimised build.
const STACK_BYTES: usize = 1 << 20;

/// How long either side waits for the other to appear or answer the handshake.
const PEER_TIMEOUT: Duration = Duration::from_secs(5);
/// The longest single event wait of the answering side, so a vanished peer is noticed.
const WAIT_SLICE: Duration = Duration::from_millis(50);

/// Runs a periodic ping-pong for `setup.seconds`, each end on a thread of its own.
pub fn pingpong(setup: &PingPongSetup) -> Result<PingPongWindow, String> {
    let events = match setup.waits {
        PingPongWaits::Spin => None,
        PingPongWaits::Event(wait) => Some(wait),
    };
    let (ns, rt) = (setup.namespace.clone(), setup.controller.clone());
    let spin = setup.waits == PingPongWaits::Spin;
    let controller = spawn_normal_thread("bench-pong", STACK_BYTES, move || {
        let (report, _guard) = apply(&rt);
        let ports = PingPong::open(&ns, Side::Controller, events).map_err(|e| e.to_string())?;
        answer_states(&ports, spin).map(|()| report)
    })
    .map_err(|e| format!("cannot start the answering thread: {e}"))?;
    let s = setup.clone();
    let plant = spawn_normal_thread("bench-ping", STACK_BYTES, move || {
        let (report, _guard) = apply(&s.plant);
        let ports = PingPong::open(&s.namespace, Side::Plant, events).map_err(|e| e.to_string())?;
        let window = send_states(&ports, &s);
        // Ends the answering side whatever happened.
        let _ = ports.send_state(&StateSample {
            flags: flags::END,
            ..Default::default()
        });
        window.map(|w| (w, report))
    })
    .map_err(|e| format!("cannot start the sending thread: {e}"))?;
    let sent = plant.join().map_err(|_| "the sending thread panicked")?;
    let answered = controller
        .join()
        .map_err(|_| "the answering thread panicked")?;
    let ((exchanges, plant_rt), controller_rt) = (sent?, answered?);
    Ok(PingPongWindow {
        exchanges,
        plant_rt,
        controller_rt,
    })
}

/// The controller-like end: answers the newest state at once until the end flag.
fn answer_states(ports: &PingPong, spin: bool) -> Result<(), String> {
    let mut last_seen = now_ns();
    loop {
        let mut newest = None;
        while let Ok(Some(s)) = ports.receive_state() {
            newest = Some(s);
        }
        let Some(state) = newest else {
            if now_ns() - last_seen > PEER_TIMEOUT.as_nanos() as u64 {
                return Err("the sending side went silent".into());
            }
            if spin {
                std::hint::spin_loop();
            } else {
                let _ = ports.wait_state(WAIT_SLICE);
            }
            continue;
        };
        let received_ns = now_ns();
        last_seen = received_ns;
        if state.flags & flags::END != 0 {
            return Ok(());
        }
        let mut torque = TorqueSample {
            seq: state.seq,
            state_received_ns: received_ns,
            joints: state.joints,
            ..Default::default()
        };
        torque.t_ns = now_ns();
        torque.compute_ns = torque.t_ns - received_ns;
        let _ = ports.send_torque(&torque);
    }
}

/// The plant-like end: the handshake, then one state per period until the window is over.
fn send_states(ports: &PingPong, s: &PingPongSetup) -> Result<Exchanges, String> {
    let give_up = now_ns() + PEER_TIMEOUT.as_nanos() as u64;
    while !ports.controller_present() {
        if now_ns() > give_up {
            return Err("the answering side never appeared".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let ticks = ((s.seconds * 1e9) / s.period_ns as f64).ceil() as u64;
    let mut window = Exchanges {
        roundtrips_ns: Vec::with_capacity(ticks as usize),
        cycles: 0,
        misses: 0,
    };
    // Tick 0 is the handshake: the answering side may still be connecting.
    if exchange(ports, s.waits, 0, now_ns() + PEER_TIMEOUT.as_nanos() as u64).is_none() {
        return Err("no answer to the first state".into());
    }
    let mut clock = PeriodicClock::starting_now(s.period_ns);
    for k in 1..=ticks {
        let wake = clock.wait();
        // The plant's rule (SafetyPolicy::torque_deadline): the budget after the tick was
        // due, and at least half of it after a late wake-up.
        let deadline = (wake.scheduled_ns + s.budget_ns).max(now_ns() + s.budget_ns / 2);
        match exchange(ports, s.waits, k, deadline) {
            Some(rt) => window.roundtrips_ns.push(rt),
            None => window.misses += 1,
        }
        window.cycles += 1;
        if clock.scheduled_ns() + s.period_ns < now_ns() {
            clock.skip_to_now();
        }
    }
    Ok(window)
}

/// Sends state `k` and waits until `deadline_ns` for its torque; the round trip minus the
/// answering side's own time, or `None` when it did not come.
fn exchange(ports: &PingPong, waits: PingPongWaits, k: u64, deadline_ns: u64) -> Option<u64> {
    let state = StateSample {
        seq: k,
        joints: 2,
        t_ns: now_ns(),
        ..Default::default()
    };
    ports.send_state(&state).ok()?;
    let poll = || {
        while let Ok(Some(t)) = ports.receive_torque() {
            if t.seq == k {
                return Some(t.compute_ns);
            }
        }
        None
    };
    let compute = match waits {
        PingPongWaits::Spin => WaitStrategy::Spin.wait_until(deadline_ns, poll),
        PingPongWaits::Event(_) => loop {
            if let Some(c) = poll() {
                break Some(c);
            }
            let now = now_ns();
            if now >= deadline_ns {
                break None;
            }
            let _ = ports.wait_torque(Duration::from_nanos(deadline_ns - now));
        },
    }?;
    Some((now_ns() - state.t_ns).saturating_sub(compute))
}

/// A lockstep window: every state goes to a controller-like and a supervisor-like thread,
/// and the next one only once its torque and its verdict are back; everyone polls with
/// sched_yield under normal scheduling, as the cell's lockstep does.
pub struct LockstepWindow {
    /// When each state went out.
    pub state_times_ns: Vec<u64>,
}

pub fn lockstep(namespace: &str, cycles: u64) -> Result<LockstepWindow, String> {
    let answerer = |side: Side, name: &str| {
        let ns = namespace.to_owned();
        spawn_normal_thread(name, STACK_BYTES, move || {
            let ports = PingPong::open(&ns, side, None).map_err(|e| e.to_string())?;
            answer_lockstep(&ports, side)
        })
        .map_err(|e| format!("cannot start the {name} thread: {e}"))
    };
    let controller = answerer(Side::Controller, "bench-lockstep-controller")?;
    let supervisor = answerer(Side::Supervisor, "bench-lockstep-supervisor")?;
    let ns = namespace.to_owned();
    let plant = spawn_normal_thread("bench-lockstep-plant", STACK_BYTES, move || {
        let ports = PingPong::open(&ns, Side::Plant, None).map_err(|e| e.to_string())?;
        let result = drive_lockstep(&ports, cycles);
        let _ = ports.send_state(&StateSample {
            flags: flags::END,
            ..Default::default()
        });
        result
    })
    .map_err(|e| format!("cannot start the lockstep plant thread: {e}"))?;
    let result = plant.join().map_err(|_| "the lockstep plant panicked")?;
    for t in [controller, supervisor] {
        t.join().map_err(|_| "a lockstep peer panicked")??;
    }
    result
}

fn answer_lockstep(ports: &PingPong, side: Side) -> Result<(), String> {
    let mut last_seen = now_ns();
    loop {
        let Ok(Some(state)) = ports.receive_state() else {
            if now_ns() - last_seen > PEER_TIMEOUT.as_nanos() as u64 {
                return Err("the lockstep plant went silent".into());
            }
            std::thread::yield_now();
            continue;
        };
        last_seen = now_ns();
        if state.flags & flags::END != 0 {
            return Ok(());
        }
        let sent = match side {
            Side::Controller => ports.send_torque(&TorqueSample {
                seq: state.seq,
                t_ns: now_ns(),
                ..Default::default()
            }),
            _ => ports.send_verdict(&VerdictSample {
                seq: state.seq,
                t_ns: now_ns(),
                ..Default::default()
            }),
        };
        sent.map_err(|e| e.to_string())?;
    }
}

fn drive_lockstep(ports: &PingPong, cycles: u64) -> Result<LockstepWindow, String> {
    let give_up = now_ns() + PEER_TIMEOUT.as_nanos() as u64;
    while !(ports.controller_present() && ports.supervisor_present()) {
        if now_ns() > give_up {
            return Err("the lockstep peers never appeared".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut times = Vec::with_capacity(cycles as usize);
    // Tick 0 is the handshake, as in the cell; the peers' subscribers may still connect.
    for k in 0..=cycles {
        let t_ns = now_ns();
        ports
            .send_state(&StateSample {
                seq: k,
                t_ns,
                ..Default::default()
            })
            .map_err(|e| e.to_string())?;
        if k > 0 {
            times.push(t_ns);
        }
        let until = now_ns() + PEER_TIMEOUT.as_nanos() as u64;
        let (mut torque, mut verdict) = (false, false);
        while !(torque && verdict) {
            while let Ok(Some(t)) = ports.receive_torque() {
                torque |= t.seq == k;
            }
            while let Ok(Some(v)) = ports.receive_verdict() {
                verdict |= v.seq == k;
            }
            if now_ns() > until {
                return Err(format!("no torque or verdict for lockstep tick {k}"));
            }
            if !(torque && verdict) {
                std::thread::yield_now();
            }
        }
    }
    Ok(LockstepWindow {
        state_times_ns: times,
    })
}

/// A window of the raw one-way stream of command samples (nerve-ipc's `OneWay`): what a
/// client's command costs to reach a thread that waits for it as the broker does.
pub struct OneWayWindow {
    /// Per command received: its publish (the stamp the sender put in it) to its receipt.
    pub latencies_ns: Vec<u64>,
    pub sent: u64,
}

/// The broker's wait between looks (`nerve_broker`'s): the receiver waits the same.
const BROKER_WAKE: Duration = Duration::from_micros(500);

/// Sends a command sample every `1 / rate_hz` for `seconds` from one thread to another that
/// waits in ppoll on the event's descriptor, both under normal scheduling and unpinned, as a
/// client process and the broker's thread run.
pub fn oneway(namespace: &str, rate_hz: f64, seconds: f64) -> Result<OneWayWindow, String> {
    use nerve_ipc::CommandSample;
    use nerve_ipc::pingpong::{End, OneWay};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    let stop = Arc::new(AtomicBool::new(false));
    let (ns, stopped) = (namespace.to_owned(), Arc::clone(&stop));
    let (ready, opened) = std::sync::mpsc::sync_channel::<Result<(), String>>(1);
    let receiver = spawn_normal_thread("bench-oneway-rx", STACK_BYTES, move || {
        let ports = match OneWay::open(&ns, End::Receiver) {
            Ok(p) => p,
            Err(e) => {
                let _ = ready.send(Err(e.to_string()));
                return Ok(Vec::new());
            }
        };
        let _ = ready.send(Ok(()));
        let mut latencies = Vec::new();
        while !stopped.load(Ordering::Relaxed) {
            ports.wait(BROKER_WAKE).map_err(|e| e.to_string())?;
            while let Some(c) = ports.receive().map_err(|e| e.to_string())? {
                latencies.push(now_ns().saturating_sub(c.sent_ns));
            }
        }
        Ok::<_, String>(latencies)
    })
    .map_err(|e| format!("cannot start the receiving thread: {e}"))?;
    let received = |r: std::thread::JoinHandle<Result<Vec<u64>, String>>| {
        r.join()
            .map_err(|_| "the receiving thread panicked".to_owned())?
    };
    if let Err(e) = opened.recv().unwrap_or_else(|_| Err("no receiver".into())) {
        stop.store(true, Ordering::Relaxed);
        let _ = received(receiver);
        return Err(format!("raw one-way: {e}"));
    }
    let sent = (|| {
        let ports = OneWay::open(namespace, End::Sender).map_err(|e| e.to_string())?;
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let start = std::time::Instant::now();
        let mut sent = 0u64;
        while start.elapsed().as_secs_f64() < seconds {
            let c = CommandSample {
                id: sent + 1,
                sent_ns: now_ns(),
                ..Default::default()
            };
            ports.send(&c).map_err(|e| e.to_string())?;
            sent += 1;
            if let Some(rest) =
                (start + period * sent as u32).checked_duration_since(std::time::Instant::now())
            {
                std::thread::sleep(rest);
            }
        }
        // The last one's way through.
        std::thread::sleep(Duration::from_millis(20));
        Ok::<u64, String>(sent)
    })();
    stop.store(true, Ordering::Relaxed);
    let latencies = received(receiver);
    Ok(OneWayWindow {
        latencies_ns: latencies.map_err(|e| format!("raw one-way: {e}"))?,
        sent: sent.map_err(|e| format!("raw one-way: {e}"))?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclictest_output_is_read_bin_by_bin() {
        let text = "# /dev/cpu_dma_latency set to 0us\n000020 000007\n000021 000002\n\
                    000900 000001\n001000 000000\n# Total: 000000010\n# Min Latencies: 00020\n\
                    # Avg Latencies: 00021\n# Max Latencies: 39486\n\
                    # Histogram Overflows: 00003\n# Histogram Overflow at cycle number:\n\
                    # Thread 0: 00004 00005 00006\n";
        let w = parse_cyclictest(text).unwrap();
        assert_eq!(w.bins, [(20, 7), (21, 2), (900, 1)]);
        assert_eq!((w.overflows, w.max_us, w.wakeups()), (3, 39486, 13));
        assert_eq!(w.late(800_000), 4);
        // The bin [900, 901) us is late against 900 us, not against 901 us.
        assert_eq!((w.late(900_000), w.late(901_000)), (4, 3));
        assert!(parse_cyclictest("cyclictest: no permission\n").is_err());
    }

    #[test]
    fn the_probe_counts_a_stall_as_one_wakeup() {
        let w = ProbeWindow {
            latencies: vec![10, 2_500_000, 1_500_000, 500_000, 10],
            period_ns: 1_000_000,
            measurement: analyse(
                &Request {
                    cell: "c".into(),
                    rate_hz: 1000.0,
                    deadline_fraction: 0.8,
                    max_missed_cycles: 3,
                    duration_s: Some(1.0),
                    processes: vec![],
                    lock_memory: false,
                    dma_latency: false,
                    require_rt: false,
                },
                &[10],
                1.0,
                String::new(),
                true,
            ),
        };
        assert_eq!(w.wakeups().collect::<Vec<_>>(), [10, 2_500_000, 10]);
    }
}

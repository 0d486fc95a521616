//! The verdicts: pure functions of the [`Request`] and the [`Facts`], so they can be tested
//! on machines that exist only in a test.

use super::facts::{CgroupFacts, DMA_LATENCY, Facts, ICEORYX2_ROOT, SHM_DIR, format_cpulist};
use super::{Check, Measurement, Request, Verdict, fmt_ns};

/// What a cell's iceoryx2 services take in /dev/shm (the paper cell: about 4 MiB), with room.
const SHM_NEEDED_BYTES: u64 = 8 * 1024 * 1024;
/// An idle state whose exit takes longer than this adds visible wake-up latency.
const IDLE_EXIT_TOLERABLE_US: u64 = 10;

pub(crate) fn judge(req: &Request, facts: &Facts) -> Vec<Check> {
    vec![
        kernel(facts),
        rt_throttling(req, facts),
        rt_cgroup(req, &facts.cgroup),
        rt_cgroup_systemd(req, facts),
        cpu_affinity(req, facts),
        cpu_isolation(req, facts),
        cpu_frequency(facts),
        cpu_idle(req, facts),
        dma_latency(req, facts),
        rlimit_rtprio(req, facts),
        rlimit_memlock(req, facts),
        cap_sys_nice(req, facts),
        cap_ipc_lock(req, facts),
        shm_space(facts),
        stale_ipc(facts),
    ]
}

/// What a check is about: its stable id and its title.
#[derive(Clone, Copy)]
pub(crate) struct Item {
    id: &'static str,
    title: &'static str,
}

impl Item {
    const fn new(id: &'static str, title: &'static str) -> Self {
        Self { id, title }
    }

    pub(crate) fn check(
        self,
        verdict: Verdict,
        found: impl Into<String>,
        advice: impl Into<String>,
    ) -> Check {
        Check {
            id: self.id,
            title: self.title,
            verdict,
            found: found.into(),
            advice: advice.into(),
        }
    }

    /// `ok`, or `warn` with `advice` when `warn` holds.
    fn ok_unless(self, warn: bool, found: String, advice: &str) -> Check {
        if warn {
            self.check(Verdict::Warn, found, advice)
        } else {
            self.check(Verdict::Ok, found, "")
        }
    }
}

const KERNEL: Item = Item::new("kernel", "PREEMPT_RT");
pub(crate) const MEASUREMENT: Item = Item::new("measurement", "measurement");
const WAKE_LATENCY: Item = Item::new("wake_latency", "wake-up latency");
const DEADLINE_MISSES: Item = Item::new("deadline_misses", "deadline misses");
const SAFE_STOP: Item = Item::new("safe_stop", "safe-stop risk");

/// A real-time setting the cell asks for that cannot be applied: the processes refuse to
/// start with `require_rt`, and run without it otherwise.
fn setup_failure(req: &Request) -> Verdict {
    if req.require_rt {
        Verdict::Fail
    } else {
        Verdict::Warn
    }
}

fn without_rt_note(req: &Request) -> &'static str {
    if req.require_rt {
        " (loop.require_rt = true: the processes refuse to start)"
    } else {
        " (the processes run without it: loop.require_rt = false)"
    }
}

fn kernel(f: &Facts) -> Check {
    let uname = format!("{} {}", f.kernel_release, f.kernel_version);
    if f.realtime || f.kernel_version.contains("PREEMPT_RT") {
        return KERNEL.check(Verdict::Ok, format!("yes: {uname}"), "");
    }
    let mode = f
        .preempt_param
        .as_ref()
        .map(|p| format!(", preempt={p}"))
        .unwrap_or_default();
    KERNEL.check(
        Verdict::Warn,
        format!("no: {uname}{mode}"),
        "SCHED_FIFO still waits behind non-preemptible kernel sections: expect worst-case \
         wake-ups of hundreds of us; a PREEMPT_RT kernel (Debian: linux-image-rt-amd64) gives tens",
    )
}

fn rt_throttling(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("rt_throttling", "RT throttling");
    let (Some(runtime), Some(period)) = (f.rt_runtime_us, f.rt_period_us) else {
        return T.check(Verdict::Warn, "cannot read /proc/sys/kernel/sched_rt_*", "");
    };
    if runtime < 0 {
        return T.check(
            Verdict::Ok,
            "off (sched_rt_runtime_us = -1)",
            "a runaway SCHED_FIFO loop can now hang its CPU; keep spin waits on isolated CPUs",
        );
    }
    let gap_ns = (period - runtime).max(0) as u64 * 1000;
    let found = format!(
        "sched_rt_runtime_us = {runtime} of {period}: SCHED_FIFO may take {:.0} % of each CPU, \
         normal tasks get the CPU for {} each period",
        runtime as f64 / period as f64 * 100.0,
        fmt_ns(gap_ns)
    );
    let spinners: Vec<&str> = req
        .processes
        .iter()
        .filter(|p| p.spins && p.priority.is_some())
        .map(|p| p.name.as_str())
        .collect();
    if spinners.is_empty() {
        return T.check(Verdict::Ok, found + "; the cell's waits sleep", "");
    }
    let verdict = if gap_ns > req.stall_limit_ns() {
        Verdict::Fail
    } else {
        Verdict::Warn
    };
    T.check(
        verdict,
        format!(
            "{found}; {} spin at SCHED_FIFO, so they lose their CPU for up to {} at a time \
             (the cell tolerates {})",
            spinners.join(" and "),
            fmt_ns(gap_ns),
            fmt_ns(req.stall_limit_ns())
        ),
        "use sleep or event waits, or give spinning loops isolated CPUs and \
         `sysctl kernel.sched_rt_runtime_us=-1`",
    )
}

const RT_GROUP_FIX: &str = "boot with rt_group_sched=0 (Linux 6.16+) or a kernel without \
    CONFIG_RT_GROUP_SCHED (Debian's, Fedora's), or give the cgroup a budget";

fn rt_cgroup(req: &Request, cg: &CgroupFacts) -> Check {
    const T: Item = Item::new("rt_cgroup", "RT budget of this cgroup");
    if !cg.rt_groups {
        return T.check(
            Verdict::Ok,
            "no RT group scheduling (no cpu.rt_runtime_us): SCHED_FIFO works in any cgroup",
            "",
        );
    }
    let mount = cg
        .mount
        .as_ref()
        .map(|m| m.display().to_string())
        .unwrap_or_default();
    let starved = cg
        .own_chain
        .iter()
        .skip(1)
        .find(|(_, runtime)| *runtime == Some(0));
    match starved {
        Some((group, _)) if req.highest_priority().is_some() => T.check(
            setup_failure(req),
            format!(
                "{mount}{group}/cpu.rt_runtime_us = 0: SCHED_FIFO fails here with EPERM, even \
                 as root{}",
                without_rt_note(req)
            ),
            format!(
                "{RT_GROUP_FIX} (echo 950000 > {mount}{group}/cpu.rt_runtime_us, parents first)"
            ),
        ),
        _ => {
            let own = cg.own_chain.last().and_then(|(_, r)| *r);
            T.check(
                Verdict::Ok,
                format!(
                    "RT group scheduling is on; this process's cgroup {} has {}",
                    cg.own_path,
                    own.map_or("no budget of its own".into(), |r| format!(
                        "cpu.rt_runtime_us = {r}"
                    ))
                ),
                "",
            )
        }
    }
}

fn rt_cgroup_systemd(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("rt_cgroup_systemd", "RT budget under systemd");
    let cg = &f.cgroup;
    if !cg.rt_groups {
        return T.check(
            Verdict::Ok,
            "no RT group scheduling: services get SCHED_FIFO in any slice",
            "",
        );
    }
    if f.in_systemd_service {
        return T.check(
            Verdict::Ok,
            "running as a systemd service: the line above is its cgroup",
            "",
        );
    }
    let pid1 = if f.systemd_is_pid1 {
        ""
    } else {
        " (PID 1 is not systemd here)"
    };
    if let Some(budget) = cg.nerve_slice.filter(|b| *b != 0) {
        return T.check(
            Verdict::Ok,
            format!("nerve.slice has cpu.rt_runtime_us = {budget}{pid1}"),
            "",
        );
    }
    if req.highest_priority().is_none() {
        return T.check(Verdict::Ok, format!("no SCHED_FIFO requested{pid1}"), "");
    }
    let system = match cg.system_slice {
        Some(budget) => format!("system.slice has cpu.rt_runtime_us = {budget}"),
        None => "system.slice does not exist yet, and a new cgroup gets cpu.rt_runtime_us = 0"
            .to_owned(),
    };
    T.check(
        Verdict::Warn,
        format!(
            "RT group scheduling is on{pid1}; {system}: a service there gets no SCHED_FIFO \
             (CPUSchedulingPolicy=fifo: status 214/SETSCHEDULER; the loop's own request: EPERM)"
        ),
        format!(
            "run the units from `nerve units` (nerve.slice keeps the cpu controller off its \
             services and nerve-rt-budget.service gives it a budget), or {RT_GROUP_FIX}"
        ),
    )
}

fn cpu_affinity(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("cpu_affinity", "CPU affinity");
    let online = format_cpulist(&f.online_cpus);
    let allowed = format_cpulist(&f.allowed_cpus);
    let pinned: Vec<String> = req
        .processes
        .iter()
        .filter_map(|p| p.cpu.map(|c| format!("{} on CPU {c}", p.name)))
        .collect();
    let mut problems = Vec::new();
    for p in &req.processes {
        let Some(cpu) = p.cpu else { continue };
        if !f.online_cpus.contains(&cpu) {
            problems.push(format!("CPU {cpu} ({}) is not online", p.name));
        } else if !f.allowed_cpus.is_empty() && !f.allowed_cpus.contains(&cpu) {
            problems.push(format!(
                "CPU {cpu} ({}) is outside this process's allowed CPUs {allowed}",
                p.name
            ));
        }
    }
    if !problems.is_empty() {
        return T.check(
            setup_failure(req),
            format!(
                "{}; online {online}{}",
                problems.join("; "),
                without_rt_note(req)
            ),
            "pin to an online CPU in [loop.<process>] cpu, or widen the cpuset / taskset",
        );
    }
    let what = if pinned.is_empty() {
        "no process pinned".to_owned()
    } else {
        pinned.join(", ")
    };
    T.check(
        Verdict::Ok,
        format!("{what}; online {online}, allowed {allowed}"),
        "",
    )
}

fn cpu_isolation(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("cpu_isolation", "CPU isolation");
    let found = format!(
        "isolated {}, nohz_full {}, rcu_nocbs {}",
        format_cpulist(&f.isolated_cpus),
        f.nohz_full_cpus
            .as_ref()
            .map_or("n/a (kernel without NO_HZ_FULL)".to_owned(), |c| {
                format_cpulist(c)
            }),
        f.rcu_nocbs_cpus
            .as_ref()
            .map_or("none".to_owned(), |c| format_cpulist(c)),
    );
    let mut pinned: Vec<usize> = req.processes.iter().filter_map(|p| p.cpu).collect();
    pinned.sort_unstable();
    pinned.dedup();
    if pinned.is_empty() {
        return T.check(
            Verdict::Ok,
            format!("{found}; the cell pins nothing"),
            "for the lowest latency, isolate CPUs (isolcpus=, nohz_full=, rcu_nocbs= on the \
             kernel command line) and pin the plant and controller there ([loop.plant] cpu)",
        );
    }
    let shared: Vec<usize> = pinned
        .iter()
        .copied()
        .filter(|c| !f.isolated_cpus.contains(c))
        .collect();
    if !shared.is_empty() {
        return T.check(
            Verdict::Warn,
            format!(
                "{found}; the cell's CPU {} is not isolated: other tasks share it",
                format_cpulist(&shared)
            ),
            format!(
                "isolcpus={} on the kernel command line",
                format_cpulist(&pinned)
            ),
        );
    }
    let ticking: Vec<usize> = pinned
        .iter()
        .copied()
        .filter(|c| {
            !f.nohz_full_cpus.as_ref().is_some_and(|n| n.contains(c))
                || !f.rcu_nocbs_cpus.as_ref().is_some_and(|n| n.contains(c))
        })
        .collect();
    if ticking.is_empty() {
        T.check(
            Verdict::Ok,
            format!("{found}; the cell's CPUs are isolated"),
            "",
        )
    } else {
        T.check(
            Verdict::Warn,
            format!(
                "{found}; CPU {} is isolated but still gets the tick or RCU callbacks",
                format_cpulist(&ticking)
            ),
            format!(
                "nohz_full={0} rcu_nocbs={0} on the kernel command line",
                format_cpulist(&pinned)
            ),
        )
    }
}

fn cpu_frequency(f: &Facts) -> Check {
    const T: Item = Item::new("cpu_frequency", "CPU frequency governor");
    if f.governors.is_empty() {
        return T.check(
            Verdict::Ok,
            "no cpufreq (fixed frequency, or the hypervisor's)",
            "",
        );
    }
    let slow: Vec<String> = f
        .governors
        .iter()
        .filter(|(_, g)| g != "performance")
        .map(|(cpu, g)| format!("CPU {cpu}: {g}"))
        .collect();
    if slow.is_empty() {
        return T.check(Verdict::Ok, "performance", "");
    }
    T.check(
        Verdict::Warn,
        slow.join(", "),
        "`cpupower frequency-set -g performance`: ramping up from a low clock adds latency",
    )
}

fn cpu_idle(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("cpu_idle", "CPU idle states");
    let Some(driver) = &f.idle.driver else {
        return T.check(Verdict::Ok, "no cpuidle driver", "");
    };
    let deepest = f.idle.states.iter().max_by_key(|(_, _, latency)| *latency);
    // Every CPU usually has the same states: name each once.
    let mut names: Vec<String> = Vec::new();
    for (_, name, latency) in &f.idle.states {
        let state = format!("{name} {latency} us");
        if !names.contains(&state) {
            names.push(state);
        }
    }
    let found = format!(
        "{driver} (governor {}): {}",
        f.idle.governor.as_deref().unwrap_or("?"),
        if names.is_empty() {
            "no enabled states".to_owned()
        } else {
            names.join(", ")
        }
    );
    match deepest {
        Some((_, name, latency)) if *latency > IDLE_EXIT_TOLERABLE_US => {
            if req.dma_latency && f.dma_latency_writable {
                T.check(
                    Verdict::Ok,
                    format!("{found}; kept out of them while the cell runs (loop.dma_latency)"),
                    "",
                )
            } else {
                T.check(
                    Verdict::Warn,
                    format!("{found}; waking from {name} takes {latency} us"),
                    "set loop.dma_latency = true (needs a writable /dev/cpu_dma_latency), or \
                     limit C-states (intel_idle.max_cstate=1 processor.max_cstate=1)",
                )
            }
        }
        _ => T.check(Verdict::Ok, found, ""),
    }
}

fn dma_latency(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("dma_latency", "/dev/cpu_dma_latency");
    if !req.dma_latency {
        return T.check(Verdict::Ok, "not requested (loop.dma_latency = false)", "");
    }
    if !f.dma_latency_exists {
        return T.check(
            setup_failure(req),
            format!("{DMA_LATENCY} is missing{}", without_rt_note(req)),
            "containers: pass it in (--device /dev/cpu_dma_latency)",
        );
    }
    if !f.dma_latency_writable {
        return T.check(setup_failure(req),
            format!("not writable by uid {}{}", f.euid, without_rt_note(req)),
            "it is root-only (mode 0600): run as root, or a udev rule granting a group write access",
        );
    }
    T.check(
        Verdict::Ok,
        "writable: held at 0 us while the cell runs",
        "",
    )
}

fn fmt_limit(limit: Option<u64>, unit: impl Fn(u64) -> String) -> String {
    limit.map_or("unlimited".into(), unit)
}

fn fmt_bytes(bytes: u64) -> String {
    const MIB: u64 = 1024 * 1024;
    if bytes >= 1024 * MIB {
        format!("{:.1} GiB", bytes as f64 / (1024 * MIB) as f64)
    } else if bytes >= MIB {
        format!("{:.1} MiB", bytes as f64 / MIB as f64)
    } else {
        format!("{} KiB", bytes / 1024)
    }
}

fn rlimit_rtprio(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("rlimit_rtprio", "RLIMIT_RTPRIO");
    let (soft, hard) = f.rlimit_rtprio;
    let found = format!(
        "soft {}, hard {}",
        fmt_limit(soft, |v| v.to_string()),
        fmt_limit(hard, |v| v.to_string())
    );
    let Some(needed) = req.highest_priority() else {
        return T.check(Verdict::Ok, found + "; no SCHED_FIFO requested", "");
    };
    if soft.is_none_or(|s| s >= u64::from(needed)) {
        return T.check(
            Verdict::Ok,
            format!("{found}: enough for priority {needed}"),
            "",
        );
    }
    if f.cap_sys_nice {
        return T.check(
            Verdict::Ok,
            format!("{found}; CAP_SYS_NICE overrides it"),
            "",
        );
    }
    T.check(setup_failure(req),
        format!(
            "{found}: below priority {needed}, and no CAP_SYS_NICE{}",
            without_rt_note(req)
        ),
        format!(
            "`ulimit -r {needed}`, `<user> - rtprio {needed}` in /etc/security/limits.d, or LimitRTPRIO={needed} in the unit"
        ),
    )
}

fn rlimit_memlock(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("rlimit_memlock", "RLIMIT_MEMLOCK");
    let (soft, hard) = f.rlimit_memlock;
    let found = format!(
        "soft {}, hard {}",
        fmt_limit(soft, fmt_bytes),
        fmt_limit(hard, fmt_bytes)
    );
    if !req.lock_memory {
        return T.check(Verdict::Ok, found + "; loop.lock_memory = false", "");
    }
    if soft.is_none() {
        return T.check(Verdict::Ok, found, "");
    }
    if f.cap_ipc_lock {
        return T.check(
            Verdict::Ok,
            format!("{found}; CAP_IPC_LOCK overrides it"),
            "",
        );
    }
    T.check(
        setup_failure(req),
        format!(
            "{found}, no CAP_IPC_LOCK: mlockall(MCL_CURRENT) needs the whole virtual size{}",
            without_rt_note(req)
        ),
        "`ulimit -l unlimited`, `<user> - memlock unlimited` in /etc/security/limits.d, or \
         LimitMEMLOCK=infinity in the unit",
    )
}

fn cap_sys_nice(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("cap_sys_nice", "CAP_SYS_NICE");
    if f.cap_sys_nice {
        return T.check(Verdict::Ok, "in the effective set", "");
    }
    let Some(needed) = req.highest_priority() else {
        return T.check(Verdict::Ok, "absent; no SCHED_FIFO requested", "");
    };
    if f.rlimit_rtprio.0.is_none_or(|s| s >= u64::from(needed)) {
        return T.check(Verdict::Ok, "absent; RLIMIT_RTPRIO suffices", "");
    }
    T.check(
        setup_failure(req),
        format!(
            "absent, and RLIMIT_RTPRIO is below {needed}{}",
            without_rt_note(req)
        ),
        "run as root, `setcap cap_sys_nice,cap_ipc_lock+ep` on the nerve executable, or \
         AmbientCapabilities=CAP_SYS_NICE; containers: --cap-add=SYS_NICE",
    )
}

fn cap_ipc_lock(req: &Request, f: &Facts) -> Check {
    const T: Item = Item::new("cap_ipc_lock", "CAP_IPC_LOCK");
    if f.cap_ipc_lock {
        return T.check(Verdict::Ok, "in the effective set", "");
    }
    if !req.lock_memory {
        return T.check(Verdict::Ok, "absent; loop.lock_memory = false", "");
    }
    if f.rlimit_memlock.0.is_none() {
        return T.check(Verdict::Ok, "absent; RLIMIT_MEMLOCK is unlimited", "");
    }
    T.check(
        setup_failure(req),
        format!(
            "absent, and RLIMIT_MEMLOCK is limited{}",
            without_rt_note(req)
        ),
        "run as root, AmbientCapabilities=CAP_IPC_LOCK, or raise RLIMIT_MEMLOCK; containers: \
         --cap-add=IPC_LOCK",
    )
}

fn shm_space(f: &Facts) -> Check {
    const T: Item = Item::new("shm", "/dev/shm space");
    let Some((free, total)) = f.shm else {
        return T.check(
            Verdict::Fail,
            format!("{SHM_DIR} cannot be read"),
            "iceoryx2 keeps the cell's samples there: mount a tmpfs on /dev/shm",
        );
    };
    let found = format!(
        "{} free of {}; a cell takes about 4 MiB",
        fmt_bytes(free),
        fmt_bytes(total)
    );
    let verdict = if free < SHM_NEEDED_BYTES {
        Verdict::Fail
    } else if free < 4 * SHM_NEEDED_BYTES {
        Verdict::Warn
    } else {
        Verdict::Ok
    };
    let advice = if verdict == Verdict::Ok {
        ""
    } else {
        "free space in /dev/shm (containers: --shm-size=64m)"
    };
    T.check(verdict, found, advice)
}

fn stale_ipc(f: &Facts) -> Check {
    const T: Item = Item::new("stale_ipc", "stale iceoryx2 resources");
    let s = &f.stale;
    if let Some(why) = &s.unreadable {
        return T.check(
            Verdict::Warn,
            format!("cannot inspect: {why}"),
            "run nerve doctor as the user the cell runs as",
        );
    }
    if s.dead_nodes.is_empty() {
        return T.check(
            Verdict::Ok,
            format!("none ({} live iceoryx2 nodes)", s.live_nodes),
            "",
        );
    }
    let mut names = s.dead_nodes.clone();
    names.sort();
    T.check(Verdict::Warn,
        format!(
            "{} node(s) whose process is gone ({}): {} files under {ICEORYX2_ROOT}, {} in {SHM_DIR}",
            names.len(),
            names.join(", "),
            s.root_files,
            s.shm_files
        ),
        "nothing to delete by hand: iceoryx2 removes them when the next nerve process of that \
         namespace starts",
    )
}

/// The verdicts on a measurement.
pub(crate) fn judge_measurement(req: &Request, m: &Measurement) -> Vec<Check> {
    let mut checks = Vec::new();
    if !m.as_configured {
        checks.push(MEASUREMENT.check(
            Verdict::Warn,
            m.scheduling.clone(),
            "measured as the cell would run here, without the settings that failed",
        ));
    }
    let latency = format!(
        "p99.9 {}, max {} against the budget {}",
        fmt_ns(m.p999_ns),
        fmt_ns(m.max_ns),
        fmt_ns(m.budget_ns)
    );
    checks.push(WAKE_LATENCY.ok_unless(
        m.p999_ns > m.budget_ns,
        latency,
        "more than 1 in 1000 wake-ups miss the budget: see the kernel and CPU lines above",
    ));
    let basis = if m.controller_shares_clock_cpu {
        " (the controller shares the plant's CPU: one or two per stall, the plant skips the \
         rest as its own overruns)"
    } else {
        ""
    };
    let misses = format!(
        "{} of {} wake-ups later than {} ({:.1} per 10 000, as cyclictest counts); with the \
         backlog of their {} stalls {} of {} ticks late ({:.1} per 10 000, the longest stall \
         {} ticks): expect {:.1} to {:.1} misses per 10 000 cycles{basis}",
        m.late_wakeups,
        m.wakeups,
        fmt_ns(m.budget_ns),
        m.late_wakeups_per_10k,
        m.stalls,
        m.late_ticks,
        m.cycles,
        m.late_ticks_per_10k,
        m.longest_stall_ticks,
        m.misses_per_10k_low,
        m.misses_per_10k_high
    );
    checks.push(DEADLINE_MISSES.ok_unless(
        m.misses_per_10k_low >= 1.0,
        misses,
        "each miss fades the previous torque towards the plant's hold law; fewer need a quieter CPU for the controller",
    ));
    let horizon = if req.duration_s.is_some() {
        format!("the cell's {} s", m.horizon_s)
    } else {
        "an hour".to_owned()
    };
    let risk = if m.controller_shares_clock_cpu {
        format!(
            "{} stall(s) in {} s, each one or two misses (the controller shares the plant's \
             CPU) against {} consecutive: {:.2} expected in {horizon}, P(deadline_miss safe \
             stop) {:.0} %",
            m.stalls,
            m.seconds,
            req.max_missed_cycles,
            m.expected_safe_stops,
            m.safe_stop_probability * 100.0
        )
    } else {
        format!(
            "{} stall(s) over {} ({} consecutive misses) and {} one tick short in {} s: {:.2} \
             expected in {horizon}, P(deadline_miss safe stop) {:.0} %",
            m.stalls_at_limit,
            fmt_ns(m.stall_limit_ns),
            req.max_missed_cycles,
            m.stalls_one_short,
            m.seconds,
            m.expected_safe_stops,
            m.safe_stop_probability * 100.0
        )
    };
    let p = m.safe_stop_probability;
    let (verdict, advice) = if p >= 0.5 {
        (
            Verdict::Fail,
            "likely: raise plant.max_missed_cycles, shorten the run, or find a quieter machine",
        )
    } else if p >= 0.05 {
        (Verdict::Warn, "possible: see the remedies above")
    } else if m.stalls_at_limit + m.stalls_one_short == 0 {
        (
            Verdict::Ok,
            "none seen; a longer --seconds bounds the risk better",
        )
    } else {
        (Verdict::Ok, "")
    };
    checks.push(SAFE_STOP.check(verdict, risk, advice));
    checks
}

#[cfg(test)]
mod tests {
    use super::super::facts::IdleFacts;
    use super::super::stale::StaleReport;
    use super::super::test_request;
    use super::*;

    fn request() -> Request {
        test_request()
    }

    /// This VM, more or less: root with every capability, RT group scheduling, no systemd.
    fn facts() -> Facts {
        Facts {
            kernel_release: "6.18.44".into(),
            kernel_version: "#1 SMP PREEMPT_DYNAMIC".into(),
            rt_runtime_us: Some(950_000),
            rt_period_us: Some(1_000_000),
            cgroup: CgroupFacts {
                rt_groups: true,
                mount: Some("/sys/fs/cgroup/cpu".into()),
                own_path: "/".into(),
                own_chain: vec![("/".into(), Some(950_000))],
                system_slice: None,
                nerve_slice: None,
            },
            online_cpus: vec![0, 1],
            allowed_cpus: vec![0, 1],
            idle: IdleFacts {
                driver: Some("haltpoll".into()),
                governor: Some("haltpoll".into()),
                states: vec![(0, "POLL".into(), 0), (0, "haltpoll idle".into(), 1)],
            },
            dma_latency_exists: true,
            dma_latency_writable: true,
            rlimit_rtprio: (Some(0), Some(0)),
            rlimit_memlock: (Some(8 << 20), Some(8 << 20)),
            cap_sys_nice: true,
            cap_ipc_lock: true,
            shm: Some((24 << 30, 24 << 30)),
            stale: StaleReport::default(),
            ..Facts::default()
        }
    }

    fn verdict_of(checks: &[Check], id: &str) -> Verdict {
        checks.iter().find(|c| c.id == id).unwrap().verdict
    }

    #[test]
    fn this_vm_can_run_the_paper_cell_with_warnings() {
        let checks = judge(&request(), &facts());
        let warned: Vec<&str> = checks
            .iter()
            .filter(|c| c.verdict != Verdict::Ok)
            .map(|c| c.id)
            .collect();
        assert_eq!(warned, ["kernel", "rt_cgroup_systemd"], "{checks:#?}");
    }

    #[test]
    fn a_starved_cgroup_fails_only_with_require_rt() {
        let mut f = facts();
        f.cgroup.own_path = "/system.slice/x.service".into();
        f.cgroup.own_chain = vec![
            ("/".into(), Some(950_000)),
            ("/system.slice".into(), Some(0)),
            ("/system.slice/x.service".into(), Some(0)),
        ];
        let mut req = request();
        let c = rt_cgroup(&req, &f.cgroup);
        assert_eq!(c.verdict, Verdict::Warn);
        assert!(
            c.found
                .contains("/sys/fs/cgroup/cpu/system.slice/cpu.rt_runtime_us = 0"),
            "{c}"
        );
        req.require_rt = true;
        assert_eq!(rt_cgroup(&req, &f.cgroup).verdict, Verdict::Fail);
        // Without SCHED_FIFO there is nothing to fail.
        req.processes.iter_mut().for_each(|p| p.priority = None);
        assert_eq!(rt_cgroup(&req, &f.cgroup).verdict, Verdict::Ok);
    }

    #[test]
    fn a_budgeted_nerve_slice_satisfies_systemd() {
        let mut f = facts();
        f.cgroup.nerve_slice = Some(950_000);
        assert_eq!(rt_cgroup_systemd(&request(), &f).verdict, Verdict::Ok);
        f.cgroup.rt_groups = false;
        f.cgroup.nerve_slice = None;
        assert_eq!(rt_cgroup_systemd(&request(), &f).verdict, Verdict::Ok);
    }

    #[test]
    fn spinning_under_throttling_fails_when_the_gap_exceeds_the_stall_limit() {
        let mut req = request();
        req.processes[1].spins = true;
        // 50 ms without the CPU > 9.8 ms.
        assert_eq!(rt_throttling(&req, &facts()).verdict, Verdict::Fail);
        req.max_missed_cycles = 100; // 99.8 ms: survives one gap
        assert_eq!(rt_throttling(&req, &facts()).verdict, Verdict::Warn);
        let mut f = facts();
        f.rt_runtime_us = Some(-1);
        assert_eq!(rt_throttling(&req, &f).verdict, Verdict::Ok);
    }

    #[test]
    fn missing_permissions_are_named() {
        let mut f = facts();
        f.cap_sys_nice = false;
        f.cap_ipc_lock = false;
        f.dma_latency_writable = false;
        f.euid = 1000;
        let mut req = request();
        req.require_rt = true;
        let checks = judge(&req, &f);
        for id in [
            "rlimit_rtprio",
            "rlimit_memlock",
            "cap_sys_nice",
            "cap_ipc_lock",
            "dma_latency",
        ] {
            assert_eq!(verdict_of(&checks, id), Verdict::Fail, "{id}: {checks:#?}");
        }
        // A high enough rtprio limit and unlimited memlock need no capabilities.
        f.rlimit_rtprio = (Some(99), Some(99));
        f.rlimit_memlock = (None, None);
        let checks = judge(&req, &f);
        for id in [
            "rlimit_rtprio",
            "rlimit_memlock",
            "cap_sys_nice",
            "cap_ipc_lock",
        ] {
            assert_eq!(verdict_of(&checks, id), Verdict::Ok, "{id}");
        }
    }

    #[test]
    fn pinned_cpus_are_checked_against_online_and_isolated() {
        let mut req = request();
        req.processes[0].cpu = Some(3);
        req.require_rt = true;
        let c = cpu_affinity(&req, &facts());
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.found.contains("CPU 3 (plant) is not online"), "{c}");

        req.processes[0].cpu = Some(1);
        assert_eq!(cpu_affinity(&req, &facts()).verdict, Verdict::Ok);
        assert_eq!(cpu_isolation(&req, &facts()).verdict, Verdict::Warn);
        let mut f = facts();
        f.isolated_cpus = vec![1];
        let c = cpu_isolation(&req, &f);
        assert_eq!(c.verdict, Verdict::Warn);
        assert!(c.advice.contains("nohz_full=1 rcu_nocbs=1"), "{c}");
        f.nohz_full_cpus = Some(vec![1]);
        f.rcu_nocbs_cpus = Some(vec![1]);
        assert_eq!(cpu_isolation(&req, &f).verdict, Verdict::Ok);
    }

    #[test]
    fn deep_idle_states_matter_only_without_the_latency_request() {
        let mut f = facts();
        f.idle.states.push((0, "C6".into(), 133));
        assert_eq!(cpu_idle(&request(), &f).verdict, Verdict::Ok);
        let mut req = request();
        req.dma_latency = false;
        let c = cpu_idle(&req, &f);
        assert_eq!(c.verdict, Verdict::Warn);
        assert!(c.found.contains("C6 takes 133 us"), "{c}");
    }

    #[test]
    fn governors_other_than_performance_warn() {
        let mut f = facts();
        f.governors = vec![(0, "performance".into()), (1, "schedutil".into())];
        let c = cpu_frequency(&f);
        assert_eq!(
            (c.verdict, c.found.as_str()),
            (Verdict::Warn, "CPU 1: schedutil")
        );
    }

    #[test]
    fn shm_and_stale_resources() {
        let mut f = facts();
        f.shm = Some((1 << 20, 64 << 20));
        assert_eq!(shm_space(&f).verdict, Verdict::Fail);
        f.shm = None;
        assert_eq!(shm_space(&f).verdict, Verdict::Fail);
        f.stale.dead_nodes = vec!["nerve-plant-x".into()];
        f.stale.root_files = 19;
        f.stale.shm_files = 8;
        let c = stale_ipc(&f);
        assert_eq!(c.verdict, Verdict::Warn);
        assert!(c.found.contains("(nerve-plant-x): 19 files"), "{c}");
    }

    fn measurement(p: f64, at_limit: u64) -> Measurement {
        Measurement {
            seconds: 5.0,
            cycles: 5000,
            scheduling: "SCHED_FIFO priority 80, any CPU".into(),
            as_configured: true,
            p50_ns: 20_000,
            p99_ns: 50_000,
            p999_ns: 150_000,
            max_ns: 12_000_000,
            budget_ns: 800_000,
            wakeups: 4990,
            late_wakeups: 2,
            late_wakeups_per_10k: 4.0,
            late_ticks: 14,
            stalls: 2,
            longest_stall_ticks: 11,
            stall_limit_ns: 9_800_000,
            controller_shares_clock_cpu: false,
            stalls_at_limit: at_limit,
            stalls_one_short: 0,
            late_ticks_per_10k: 28.0,
            misses_per_10k_low: 4.0,
            misses_per_10k_high: 29.6,
            safe_stops_per_s: 0.2,
            horizon_s: 10.0,
            expected_safe_stops: 2.0,
            safe_stop_probability: p,
        }
    }

    #[test]
    fn the_safe_stop_risk_decides_the_measured_verdict() {
        let req = request();
        let v = |p, n| verdict_of(&judge_measurement(&req, &measurement(p, n)), "safe_stop");
        assert_eq!(v(0.86, 1), Verdict::Fail);
        assert_eq!(v(0.2, 1), Verdict::Warn);
        assert_eq!(v(0.0, 0), Verdict::Ok);
        let checks = judge_measurement(&req, &measurement(0.0, 0));
        assert_eq!(verdict_of(&checks, "deadline_misses"), Verdict::Warn);
        assert_eq!(verdict_of(&checks, "wake_latency"), Verdict::Ok);
    }
}

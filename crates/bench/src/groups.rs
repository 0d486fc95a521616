//! The groups of figures: each runs its windows, interleaved with its baselines, and
//! turns them into rows, details for bench.json and decompositions.

use nerve_config::LoopMode;
use nerve_ipc::pingpong::EventWait;
use nerve_rt::RtRequest;
use serde::Serialize;
use serde_json::json;

use crate::baseline::{self, PingPongSetup, PingPongWaits};
use crate::cell_run::{self, CellRun, Variant, Waits, WholeRun};
use crate::decompose::{Decomposition, DecompositionReport};
use crate::report::{self, Ratio, Row, Verdict, grouped, percentiles, ratio, us, within};
use crate::series::{Series, plot};
use crate::{
    Bench, Group, Outcome, RATE_NERVE, RATE_PROBE, RATES_HZ, Window, cycles_per_s, median,
    note_plot, per_10k, plant_wakeups, ratio_or_zero,
};

impl Bench {
    /// The cell as configured: wake-up latency and deadline misses, beside the doctor's
    /// thread and cyclictest.
    pub(super) fn cell_group(&mut self) -> Result<Outcome, String> {
        let (rate, seconds) = (self.cell.timing.rate_hz, self.plan.seconds);
        let (period, budget) = (self.period_ns(), self.budget_ns());
        let mut wake = [
            self.series("wake_latency", "nerve", "nerve plant")?,
            self.series("wake_latency", "probe", "doctor's thread")?,
            self.series("wake_latency", "cyclictest", "cyclictest")?,
        ];
        let mut lateness = [
            self.series(
                "deadline_misses",
                "nerve",
                "nerve: the controller's answer, after the tick was due",
            )?,
            self.series(
                "deadline_misses",
                "probe",
                "doctor's thread: the wake-up, backlog included",
            )?,
        ];
        let mut decomposition =
            Decomposition::create(&self.dir.join("decomposition"), self.start_unix_s)?;
        let mut nerve = MissCount::default();
        // The same cell with its plant and controller on one CPU (event waits): where the
        // exchange never crosses CPUs, beside the same baselines.
        let mut one_cpu_lateness = self.series(
            "deadline_misses",
            "nerve_one_cpu",
            "nerve, plant and controller on one CPU: the controller's answer",
        )?;
        let mut one_cpu_decomposition =
            Decomposition::create(&self.dir.join("decomposition_one_cpu"), self.start_unix_s)?;
        let mut one_cpu = MissCount::default();
        let mut probe = ProbeCount::default();
        let (mut cyclic_wakeups, mut cyclic_late) = (0u64, 0u64);
        let mut cyclic_failure: Option<String> = None;
        let mut problems = Vec::new();
        for round in 0..self.plan.rounds {
            let mut order = ["nerve", "one_cpu", "probe", "cyclictest"];
            if round % 2 == 1 {
                order.reverse();
            }
            for side in order {
                match side {
                    "one_cpu" => {
                        let variant = Variant {
                            name: "one-cpu".into(),
                            mode: LoopMode::Realtime,
                            rate_hz: rate,
                            duration_s: seconds,
                            waits: Waits::OneCpu,
                            extra: "",
                        };
                        let (run, start_s) = self.nerve_window(Group::Cell, round, &variant);
                        match run {
                            Ok(run) => {
                                for l in cell_run::service_latencies(&run.ticks)
                                    .into_iter()
                                    .flatten()
                                {
                                    one_cpu_lateness.record(l);
                                }
                                one_cpu.add(&run);
                                one_cpu_decomposition.add(&run.ticks, budget, start_s, seconds);
                                problems.extend(run.problem);
                            }
                            Err(e) => problems.push(e),
                        }
                        one_cpu_lateness.end_window(start_s, seconds)?;
                    }
                    "nerve" => {
                        let variant = Variant {
                            name: "cell".into(),
                            mode: LoopMode::Realtime,
                            rate_hz: rate,
                            duration_s: seconds,
                            waits: Waits::AsConfigured,
                            extra: "",
                        };
                        let (run, start_s) = self.nerve_window(Group::Cell, round, &variant);
                        match run {
                            Ok(run) => {
                                for l in plant_wakeups(&run.ticks, period) {
                                    wake[0].record(l);
                                }
                                for l in cell_run::service_latencies(&run.ticks)
                                    .into_iter()
                                    .flatten()
                                {
                                    lateness[0].record(l);
                                }
                                nerve.add(&run);
                                decomposition.add(&run.ticks, budget, start_s, seconds);
                                problems.extend(run.problem);
                            }
                            Err(e) => problems.push(e),
                        }
                        wake[0].end_window(start_s, seconds)?;
                        lateness[0].end_window(start_s, seconds)?;
                    }
                    "probe" => {
                        let (w, start_s) = self.probe_window(Group::Cell, round, rate, seconds);
                        match w {
                            Ok(w) => {
                                for l in w.wakeups() {
                                    wake[1].record(l);
                                }
                                for &l in &w.latencies {
                                    lateness[1].record(l);
                                }
                                probe.add(&w.measurement);
                            }
                            Err(e) => problems.push(format!("probe: {e}")),
                        }
                        wake[1].end_window(start_s, seconds)?;
                        lateness[1].end_window(start_s, seconds)?;
                    }
                    _ => {
                        if self.cyclictest.is_err() {
                            continue;
                        }
                        let plant = &self.cell.timing.plant;
                        self.announce(&format!("cyclictest ({seconds} s at {rate} Hz)"));
                        let start_s = self.elapsed_s();
                        let out = self
                            .dir
                            .join("wake_latency")
                            .join(format!("cyclictest-{round}.txt"));
                        let result =
                            baseline::cyclictest(plant.priority, plant.cpu, period, seconds, &out);
                        let summary = match &result {
                            Ok(w) => {
                                for &(bin, count) in &w.bins {
                                    for _ in 0..count {
                                        wake[2].record(bin * 1000 + 500);
                                    }
                                }
                                for _ in 0..w.overflows {
                                    wake[2].record(w.max_us * 1000);
                                }
                                cyclic_wakeups += w.wakeups();
                                cyclic_late += w.late(budget);
                                format!(
                                    "{} wake-ups, {} later than {}, max {} us",
                                    w.wakeups(),
                                    w.late(budget),
                                    us(budget),
                                    w.max_us
                                )
                            }
                            Err(e) => {
                                problems.push(e.clone());
                                cyclic_failure = Some(e.clone());
                                format!("failed: {e}")
                            }
                        };
                        wake[2].end_window(start_s, seconds)?;
                        self.done(Window {
                            group: Group::Cell,
                            side: "cyclictest",
                            round,
                            start_s,
                            seconds,
                            result: summary,
                            dir: None,
                        });
                    }
                }
            }
        }
        let title = format!("{}: wake-up latency at {rate} Hz", self.cell.name);
        note_plot(
            &mut problems,
            plot(
                &self.dir.join("wake_latency"),
                &title,
                &wake.iter().collect::<Vec<_>>(),
            ),
        );
        let title = format!(
            "{}: how late each tick was served (budget {})",
            self.cell.name,
            us(budget)
        );
        note_plot(
            &mut problems,
            plot(
                &self.dir.join("deadline_misses"),
                &title,
                &[&lateness[0], &one_cpu_lateness, &lateness[1]],
            ),
        );
        let title = format!("{}: the cycle, stage by stage", self.cell.name);
        note_plot(
            &mut problems,
            decomposition.plot(&self.dir.join("decomposition"), &title),
        );
        let title = format!(
            "{}: the cycle, stage by stage, plant and controller on one CPU",
            self.cell.name
        );
        note_plot(
            &mut problems,
            one_cpu_decomposition.plot(&self.dir.join("decomposition_one_cpu"), &title),
        );

        let [nerve_wake, probe_wake, cyclic_wake] = wake.map(|s| s.summary());
        let cyclictest_row = match &self.cyclictest {
            Ok(()) if cyclic_wake.count > 0 => Some(cyclic_wake.clone()),
            _ => None,
        };
        // Wake-up latency, p99.
        let mut ratios = vec![Ratio {
            baseline: "probe".into(),
            ratio: ratio(nerve_wake.p99_ns as f64, probe_wake.p99_ns as f64),
        }];
        let mut baseline = format!("probe {}", us(probe_wake.p99_ns));
        match &cyclictest_row {
            Some(c) => {
                ratios.push(Ratio {
                    baseline: "cyclictest".into(),
                    ratio: ratio(nerve_wake.p99_ns as f64, c.p99_ns as f64),
                });
                baseline.push_str(&format!("; cyclictest {}", us(c.p99_ns)));
            }
            None => baseline.push_str(&format!(
                "; cyclictest: {}",
                self.cyclictest
                    .clone()
                    .err()
                    .or(cyclic_failure.clone())
                    .unwrap_or_else(|| "no wake-ups".into())
            )),
        }
        let counted = nerve_wake.count > 0 && probe_wake.count > 0;
        let wake_row = Row {
            id: "wake_latency_p99",
            figure: format!("plant wake-up latency p99 at {rate} Hz"),
            nerve: us(nerve_wake.p99_ns),
            baseline,
            verdict: if counted {
                within(&ratios, 1.05)
            } else {
                Verdict::NotMeasured
            },
            ratios,
            goal: "p99 within 1.05x".into(),
            notes: problems.clone(),
        };
        // Deadline misses against the wake-ups later than the budget.
        let baselines = MissBaselines {
            probe: &probe,
            cyclictest: cyclictest_row
                .is_some()
                .then_some((cyclic_late, cyclic_wakeups)),
        };
        let d = decomposition.report();
        let cell_row = misses_row(
            "deadline_misses_per_10k",
            format!(
                "deadline misses per 10 000 cycles at {rate} Hz (budget {})",
                us(budget)
            ),
            &nerve,
            &d,
            &baselines,
        );
        let d_one = one_cpu_decomposition.report();
        let one_cpu_row = misses_row(
            "deadline_misses_one_cpu_per_10k",
            "the same, plant and controller on one CPU, event waits".into(),
            &one_cpu,
            &d_one,
            &baselines,
        );
        let mut details = serde_json::Map::new();
        details.insert(
            "cell".into(),
            json!({
                "rate_hz": rate,
                "budget_ns": budget,
                "wake_latency": {"nerve": nerve_wake, "probe": probe_wake, "cyclictest": cyclictest_row},
                "nerve": nerve,
                "nerve_one_cpu": one_cpu,
                "probe": probe,
                "cyclictest": {"wakeups": cyclic_wakeups, "late_wakeups": cyclic_late,
                               "available": self.cyclictest.clone().err().unwrap_or_else(|| "yes".into())},
                "problems": problems,
            }),
        );
        Ok(Outcome {
            rows: vec![wake_row, cell_row, one_cpu_row],
            details,
            decompositions: vec![("cell", d), ("one CPU", d_one)],
            tables: Vec::new(),
        })
    }

    /// The round trip minus the controller's compute, spin or event waits, beside the raw
    /// ping-pong waiting the same way (with events: in iceoryx2's own wait, and in nerve's
    /// ppoll on the listener's descriptor).
    pub(super) fn roundtrip_group(&mut self, waits: Waits) -> Result<Outcome, String> {
        let (rate, seconds) = (self.cell.timing.rate_hz, self.plan.seconds);
        let budget = self.budget_ns();
        let (name, group, goal) = match waits {
            Waits::Spin => ("spin", Group::Spin, 1.5),
            _ => ("event", Group::Event, 1.2),
        };
        // (file stem, label, waits) of each raw side.
        let raws: &[(&'static str, &'static str, PingPongWaits)] = match waits {
            Waits::Spin => &[("raw", "raw iceoryx2, spin", PingPongWaits::Spin)],
            _ => &[
                (
                    "raw",
                    "raw iceoryx2, timed_wait_all",
                    PingPongWaits::Event(EventWait::Iceoryx2),
                ),
                (
                    "raw_fd_poll",
                    "raw iceoryx2, fd poll",
                    PingPongWaits::Event(EventWait::PollFd),
                ),
            ],
        };
        let figure = format!("roundtrip_{name}");
        let mut nerve_rt = self.series(&figure, "nerve", "nerve")?;
        let mut raw_rt = raws
            .iter()
            .map(|&(file, label, _)| self.series(&figure, file, label))
            .collect::<Result<Vec<_>, _>>()?;
        let mut raw_counts = vec![(0u64, 0u64); raws.len()];
        let mut decomposition = Decomposition::create(
            &self.dir.join(format!("decomposition_{name}")),
            self.start_unix_s,
        )?;
        let mut nerve = MissCount::default();
        let mut problems = Vec::new();
        let t = &self.cell.timing;
        // The raw ends run where the variant's plant and controller run: pinned, the
        // plant's CPU 0 and the controller's CPU 1 (unpinned, this VM's kernel placed the
        // raw threads so that a hop took 40-65 us where a pinned one takes 6-15 us).
        let rt_request = |priority, cpu| RtRequest {
            priority,
            cpu: Some(cpu),
            lock_memory: false,
            dma_latency: t.dma_latency,
        };
        let (plant_rt, controller_rt) = (
            rt_request(t.plant.priority, 0),
            rt_request(t.controller.priority, 1),
        );
        for round in 0..self.plan.rounds {
            // Side 0 is nerve, then the raw ones; every other round backwards.
            let mut order: Vec<usize> = (0..=raws.len()).collect();
            if round % 2 == 1 {
                order.reverse();
            }
            for side in order {
                if side == 0 {
                    let variant = Variant {
                        name: name.into(),
                        mode: LoopMode::Realtime,
                        rate_hz: rate,
                        duration_s: seconds,
                        waits,
                        extra: "",
                    };
                    let (run, start_s) = self.nerve_window(group, round, &variant);
                    match run {
                        Ok(run) => {
                            for t in &run.ticks {
                                if let (Some(a), Some(r)) = (t.torque, t.received_ns) {
                                    nerve_rt.record(
                                        r.saturating_sub(t.published_ns)
                                            .saturating_sub(a.compute_ns),
                                    );
                                }
                            }
                            nerve.add(&run);
                            decomposition.add(&run.ticks, budget, start_s, seconds);
                            problems.extend(run.problem);
                        }
                        Err(e) => problems.push(e),
                    }
                    nerve_rt.end_window(start_s, seconds)?;
                    continue;
                }
                let (_, label, raw_waits) = raws[side - 1];
                self.announce(&format!(
                    "{label} ping-pong, {name} waits ({seconds} s at {rate} Hz)"
                ));
                let start_s = self.elapsed_s();
                let result = baseline::pingpong(&PingPongSetup {
                    namespace: self.namespace(),
                    waits: raw_waits,
                    period_ns: self.period_ns(),
                    budget_ns: budget,
                    seconds,
                    plant: plant_rt.clone(),
                    controller: controller_rt.clone(),
                });
                let summary = match &result {
                    Ok(w) => {
                        for &v in &w.exchanges.roundtrips_ns {
                            raw_rt[side - 1].record(v);
                        }
                        raw_counts[side - 1].0 += w.exchanges.misses;
                        raw_counts[side - 1].1 += w.exchanges.cycles;
                        let failed: Vec<String> = w
                            .plant_rt
                            .failures()
                            .into_iter()
                            .chain(w.controller_rt.failures())
                            .map(|(what, why)| format!("{what}: {why}"))
                            .collect();
                        if !failed.is_empty() {
                            problems.push(format!("{label} set-up: {}", failed.join("; ")));
                        }
                        format!(
                            "{} cycles, {} misses, round trip minus compute p50 {}",
                            w.exchanges.cycles,
                            w.exchanges.misses,
                            us(median(&w.exchanges.roundtrips_ns))
                        )
                    }
                    Err(e) => {
                        problems.push(e.clone());
                        format!("failed: {e}")
                    }
                };
                raw_rt[side - 1].end_window(start_s, seconds)?;
                self.done(Window {
                    group,
                    side: label,
                    round,
                    start_s,
                    seconds,
                    result: summary,
                    dir: None,
                });
            }
        }
        let all: Vec<&Series> = std::iter::once(&nerve_rt).chain(&raw_rt).collect();
        let title = format!(
            "{}: state -> torque round trip minus compute, {name} waits",
            self.cell.name
        );
        note_plot(&mut problems, plot(&self.dir.join(&figure), &title, &all));
        let title = format!(
            "{}: the cycle, stage by stage, {name} waits",
            self.cell.name
        );
        note_plot(
            &mut problems,
            decomposition.plot(&self.dir.join(format!("decomposition_{name}")), &title),
        );
        let n = nerve_rt.summary();
        let raw: Vec<_> = raw_rt.iter().map(Series::summary).collect();
        let ratios: Vec<Ratio> = raws
            .iter()
            .zip(&raw)
            .map(|((_, label, _), r)| Ratio {
                baseline: (*label).into(),
                ratio: ratio(n.p50_ns as f64, r.p50_ns as f64),
            })
            .collect();
        let mut notes: Vec<String> = raws
            .iter()
            .zip(&raw)
            .zip(&raw_counts)
            .map(|(((_, label, _), r), &(misses, cycles))| {
                format!(
                    "p99: nerve {}, {label} {} ({}); deadline misses per 10 000: nerve {:.1}, {label} {:.1}",
                    us(n.p99_ns),
                    us(r.p99_ns),
                    report::fmt_ratio(ratio(n.p99_ns as f64, r.p99_ns as f64)),
                    per_10k(nerve.misses, nerve.ticks),
                    per_10k(misses, cycles)
                )
            })
            .collect();
        notes.extend(problems.iter().cloned());
        let measured = n.count > 0 && raw.iter().all(|r| r.count > 0);
        let row = Row {
            id: if waits == Waits::Spin {
                "roundtrip_spin_p50"
            } else {
                "roundtrip_event_p50"
            },
            figure: format!("state -> torque round trip minus compute, {name} waits, p50"),
            nerve: us(n.p50_ns),
            baseline: raws
                .iter()
                .zip(&raw)
                .map(|((_, label, _), r)| format!("{label} ping-pong {}", us(r.p50_ns)))
                .collect::<Vec<_>>()
                .join("; "),
            verdict: if measured {
                within(&ratios, goal)
            } else {
                Verdict::NotMeasured
            },
            ratios,
            goal: format!("within {goal}x of two one-way hops"),
            notes,
        };
        let raw_json: serde_json::Map<String, serde_json::Value> = raws
            .iter()
            .zip(&raw)
            .zip(&raw_counts)
            .map(|(((_, label, _), r), &(misses, cycles))| {
                (
                    (*label).to_owned(),
                    json!({"roundtrip": r, "misses": misses, "cycles": cycles}),
                )
            })
            .collect();
        let mut details = serde_json::Map::new();
        details.insert(
            figure.clone(),
            json!({"nerve": n, "nerve_counts": nerve, "raw": raw_json, "problems": problems}),
        );
        Ok(Outcome {
            rows: vec![row],
            details,
            decompositions: vec![(name, decomposition.report())],
            tables: Vec::new(),
        })
    }

    /// One whole `nerve run --mode lockstep` of length `i` (0: the shorter), into `whole`.
    fn whole_run(&mut self, whole: &mut WholeProcesses, round: u32, i: usize) {
        let seconds = whole.seconds[i];
        let variant = Variant {
            name: format!("whole-{seconds}s"),
            mode: LoopMode::Lockstep,
            rate_hz: self.cell.timing.rate_hz,
            duration_s: seconds,
            waits: Waits::AsConfigured,
            extra: "",
        };
        match self.whole_window(round, WHOLE_SIDES[i], &variant) {
            Ok(run) => {
                whole.problems.extend(run.problem.clone());
                whole.runs[i].push(run);
            }
            Err(e) => whole.problems.push(e),
        }
    }

    /// Lockstep cycles per second: in a window inside the loop beside a raw lockstep
    /// ping-pong, and over the whole process a user waits for, at two lengths.
    pub(super) fn lockstep_group(&mut self) -> Result<Outcome, String> {
        let cycles = self.plan.lockstep_cycles;
        let rate = self.cell.timing.rate_hz;
        let mut period = [
            self.series("lockstep", "nerve", "nerve")?,
            self.series("lockstep", "raw", "raw iceoryx2")?,
        ];
        let mut spans = [(0u64, 0u64); 2];
        let mut problems = Vec::new();
        let mut whole = WholeProcesses {
            seconds: self.plan.process_seconds,
            ..WholeProcesses::default()
        };
        for round in 0..self.plan.rounds {
            // The window inside the loop, the raw ping-pong, the shorter and the longer
            // whole process; every other round backwards.
            let mut order = [0, 1, 2, 3];
            if round % 2 == 1 {
                order.reverse();
            }
            for side in order {
                if side >= 2 {
                    self.whole_run(&mut whole, round, side - 2);
                    continue;
                }
                let (times, start_s) = if side == 0 {
                    let variant = Variant {
                        name: "lockstep".into(),
                        mode: LoopMode::Lockstep,
                        rate_hz: rate,
                        duration_s: cycles as f64 / rate,
                        waits: Waits::AsConfigured,
                        extra: "",
                    };
                    let (run, start_s) = self.nerve_window(Group::Lockstep, round, &variant);
                    (
                        run.map(|r| {
                            problems.extend(r.problem);
                            r.state_times_ns
                        }),
                        start_s,
                    )
                } else {
                    self.announce(&format!(
                        "raw iceoryx2 lockstep ping-pong ({cycles} cycles)"
                    ));
                    let start_s = self.elapsed_s();
                    let result =
                        baseline::lockstep(&self.namespace(), cycles).map(|w| w.state_times_ns);
                    let summary = match &result {
                        Ok(t) => format!("{} cycles, {} /s", t.len(), grouped(cycles_per_s(t))),
                        Err(e) => format!("failed: {e}"),
                    };
                    self.done(Window {
                        group: Group::Lockstep,
                        side: "raw",
                        round,
                        start_s,
                        seconds: self.elapsed_s() - start_s,
                        result: summary,
                        dir: None,
                    });
                    (result, start_s)
                };
                match times {
                    Ok(t) => {
                        for w in t.windows(2) {
                            period[side].record(w[1].saturating_sub(w[0]));
                        }
                        if let (Some(a), Some(b)) = (t.first(), t.last()) {
                            spans[side].0 += t.len() as u64 - 1;
                            spans[side].1 += b - a;
                        }
                    }
                    Err(e) => problems.push(e),
                }
                period[side].end_window(start_s, self.elapsed_s() - start_s)?;
            }
        }
        // Even the fastest shorter run can be slower than a longer one when every run of
        // it was disturbed (--quick has one each): measure the pair again, twice at most.
        let mut again = 0;
        while again < 2 && whole.runs.iter().all(|r| !r.is_empty()) && whole.marginal() <= 0.0 {
            again += 1;
            whole.problems.push(format!(
                "the {} s process took longer than the {} s one (another process had the CPU): \
                 both measured again",
                whole.seconds[0], whole.seconds[1]
            ));
            for i in 0..2 {
                self.whole_run(&mut whole, self.plan.rounds + again - 1, i);
            }
        }
        let title = format!("{}: lockstep cycle time", self.cell.name);
        note_plot(
            &mut problems,
            plot(
                &self.dir.join("lockstep"),
                &title,
                &period.iter().collect::<Vec<_>>(),
            ),
        );
        let rate_of = |(n, ns): (u64, u64)| {
            if ns > 0 {
                n as f64 * 1e9 / ns as f64
            } else {
                0.0
            }
        };
        let (nerve, raw) = (rate_of(spans[0]), rate_of(spans[1]));
        let r = ratio(nerve, raw);
        let verdict = if nerve == 0.0 || raw == 0.0 {
            Verdict::NotMeasured
        } else if r.is_some_and(|r| r >= 1.0 / 3.0) && nerve >= 100_000.0 {
            Verdict::Met
        } else {
            Verdict::Missed
        };
        let [n, w] = period.map(|s| s.summary());
        let mut notes = vec![format!(
            "cycle time: nerve {}; raw {}",
            percentiles(&n),
            percentiles(&w)
        )];
        notes.extend(problems.iter().cloned());
        let mut details = serde_json::Map::new();
        details.insert(
            "lockstep".into(),
            json!({"nerve_cycles_per_s": nerve, "raw_cycles_per_s": raw,
                   "nerve_cycle": n, "raw_cycle": w, "problems": problems,
                   "whole_process": whole.details()}),
        );
        Ok(Outcome {
            rows: vec![
                Row {
                    id: "lockstep_cycles_per_s",
                    figure: "lockstep cycles per second, a window inside the loop".into(),
                    nerve: grouped(nerve),
                    baseline: format!("raw 4-message lockstep ping-pong: {}", grouped(raw)),
                    ratios: vec![Ratio {
                        baseline: "raw".into(),
                        ratio: r,
                    }],
                    goal: "at least 1/3 of raw, and at least 100 000".into(),
                    verdict,
                    notes,
                },
                whole.row(nerve),
            ],
            details,
            ..Outcome::default()
        })
    }

    /// The highest rate without a miss, the cell's and the doctor's thread's.
    pub(super) fn rates_group(&mut self) -> Result<Outcome, String> {
        let seconds = self.plan.rate_seconds;
        let mut nerve_series = Vec::new();
        let mut probe_series = Vec::new();
        for i in 0..RATES_HZ.len() {
            let khz = RATES_HZ[i] / 1e3;
            nerve_series.push(self.series("rates", RATE_NERVE[i], &format!("nerve {khz} kHz"))?);
            probe_series.push(self.series(
                "rates",
                RATE_PROBE[i],
                &format!("doctor's thread {khz} kHz"),
            )?);
        }
        let mut rows = Vec::new();
        let mut problems = Vec::new();
        for (i, &rate) in RATES_HZ.iter().enumerate() {
            let mut order = ["nerve", "probe"];
            if i % 2 == 1 {
                order.reverse();
            }
            let mut nerve: Option<MissCount> = None;
            let mut probe: Option<ProbeCount> = None;
            for side in order {
                if side == "nerve" {
                    let variant = Variant {
                        name: format!("rate-{rate}"),
                        mode: LoopMode::Realtime,
                        rate_hz: rate,
                        duration_s: seconds,
                        waits: Waits::AsConfigured,
                        extra: "",
                    };
                    let (run, start_s) = self.nerve_window(Group::Rates, 0, &variant);
                    match run {
                        Ok(run) => {
                            for l in cell_run::service_latencies(&run.ticks)
                                .into_iter()
                                .flatten()
                            {
                                nerve_series[i].record(l);
                            }
                            let mut c = MissCount::default();
                            c.add(&run);
                            nerve = Some(c);
                            problems.extend(run.problem);
                        }
                        Err(e) => problems.push(e),
                    }
                    nerve_series[i].end_window(start_s, seconds)?;
                } else {
                    let (w, start_s) = self.probe_window(Group::Rates, 0, rate, seconds);
                    match w {
                        Ok(w) => {
                            for &l in &w.latencies {
                                probe_series[i].record(l);
                            }
                            let mut c = ProbeCount::default();
                            c.add(&w.measurement);
                            probe = Some(c);
                        }
                        Err(e) => problems.push(format!("probe: {e}")),
                    }
                    probe_series[i].end_window(start_s, seconds)?;
                }
            }
            rows.push(RateRow {
                rate_hz: rate,
                nerve,
                probe,
            });
        }
        let all: Vec<&Series> = nerve_series.iter().chain(&probe_series).collect();
        let title = format!("{}: how late each tick was served, by rate", self.cell.name);
        note_plot(&mut problems, plot(&self.dir.join("rates"), &title, &all));
        let highest = |ok: &dyn Fn(&RateRow) -> bool| {
            rows.iter()
                .filter(|r| ok(r))
                .map(|r| r.rate_hz)
                .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.max(r))))
        };
        let nerve_best = highest(&|r| {
            r.nerve
                .as_ref()
                .is_some_and(|n| n.ticks > 0 && n.misses == 0 && n.overruns == 0)
        });
        let probe_best = highest(&|r| {
            r.probe
                .as_ref()
                .is_some_and(|p| p.wakeups > 0 && p.late_wakeups == 0)
        });
        let khz = |r: Option<f64>| r.map_or("none".to_owned(), |r| format!("{} kHz", r / 1e3));
        let mut table = format!(
            "Sustained rates, {seconds} s each (nerve: the cell as configured at each rate; probe: the doctor's thread):\n\n\
             | rate | nerve misses | nerve overruns | cycles | probe wake-ups later than the budget | probe late ticks | wake-ups |\n|---|---|---|---|---|---|---|\n"
        );
        for r in &rows {
            let n = r.nerve.as_ref();
            let p = r.probe.as_ref();
            let cell = |v: Option<u64>| v.map_or("-".to_owned(), |v| v.to_string());
            table.push_str(&format!(
                "| {} kHz | {} | {} | {} | {} | {} | {} |\n",
                r.rate_hz / 1e3,
                cell(n.map(|n| n.misses)),
                cell(n.map(|n| n.overruns)),
                cell(n.map(|n| n.ticks)),
                cell(p.map(|p| p.late_wakeups)),
                cell(p.map(|p| p.late_ticks)),
                cell(p.map(|p| p.wakeups)),
            ));
        }
        let mut details = serde_json::Map::new();
        details.insert(
            "rates".into(),
            json!({"seconds": seconds, "rates": rows, "problems": problems}),
        );
        Ok(Outcome {
            rows: vec![Row {
                id: "highest_sustained_rate",
                figure: format!("highest rate of 1, 2, 5, 10 kHz with no miss over {seconds} s"),
                nerve: khz(nerve_best),
                baseline: format!("probe: {}", khz(probe_best)),
                ratios: Vec::new(),
                goal: "report both".into(),
                verdict: Verdict::Reported,
                notes: problems,
            }],
            details,
            tables: vec![table],
            ..Outcome::default()
        })
    }
}

/// What the cell's deadline misses are set beside: the doctor's thread, and cyclictest's
/// (late wake-ups, wake-ups) when it ran.
struct MissBaselines<'a> {
    probe: &'a ProbeCount,
    cyclictest: Option<(u64, u64)>,
}

/// A deadline-miss row: the cell's misses per 10 000 cycles against the baselines' wake-ups
/// later than the budget per 10 000, and in a note the like-for-like counts (stalls against
/// stalls, misses per stall against late ticks per stall).
fn misses_row(
    id: &'static str,
    figure: String,
    nerve: &MissCount,
    d: &DecompositionReport,
    b: &MissBaselines<'_>,
) -> Row {
    let nerve_rate = per_10k(nerve.misses, nerve.ticks);
    let probe_rate = per_10k(b.probe.late_wakeups, b.probe.wakeups);
    let mut ratios = vec![Ratio {
        baseline: "probe".into(),
        ratio: ratio(nerve_rate, probe_rate),
    }];
    let mut baseline = format!(
        "probe {probe_rate:.1} late wake-ups ({:.0} late ticks per 10 000 with the backlog)",
        per_10k(b.probe.late_ticks, b.probe.ticks)
    );
    if let Some((late, wakeups)) = b.cyclictest {
        let cyclic_rate = per_10k(late, wakeups);
        ratios.push(Ratio {
            baseline: "cyclictest".into(),
            ratio: ratio(nerve_rate, cyclic_rate),
        });
        baseline.push_str(&format!("; cyclictest {cyclic_rate:.1}"));
    }
    Row {
        id,
        figure,
        nerve: format!(
            "{nerve_rate:.1} ({} in {} cycles; {} stalls; {} overruns)",
            nerve.misses, nerve.ticks, d.misses.episodes, nerve.overruns
        ),
        baseline,
        verdict: if nerve.ticks > 0 && b.probe.wakeups > 0 {
            within(&ratios, 2.0)
        } else {
            Verdict::NotMeasured
        },
        ratios,
        goal: "no more than 2x".into(),
        notes: vec![format!(
            "stalls per 10 000 cycles: nerve {:.1} (runs of consecutive misses), probe {:.1} \
             (runs of late ticks); misses per stall: nerve {:.1}, probe late ticks per stall {:.1}; \
             ticks the plant skipped after its own overruns: {} (the probe's late ticks: {})",
            per_10k(d.misses.episodes, nerve.ticks),
            per_10k(b.probe.stalls, b.probe.ticks),
            ratio_or_zero(nerve.misses, d.misses.episodes),
            ratio_or_zero(b.probe.late_ticks, b.probe.stalls),
            nerve.skipped_ticks,
            b.probe.late_ticks
        )],
    }
}

/// The cell's own counts over some windows.
#[derive(Debug, Clone, Default, Serialize)]
struct MissCount {
    ticks: u64,
    misses: u64,
    /// The plant's overruns (it woke more than a period late) and the ticks they skipped.
    overruns: u64,
    skipped_ticks: u64,
    late_torques: u64,
}

impl MissCount {
    fn add(&mut self, run: &CellRun) {
        self.ticks += run.ticks.len() as u64;
        self.misses += run.ticks.iter().filter(|t| t.missed).count() as u64;
        if let Some(p) = &run.plant {
            self.overruns += p.overruns;
            self.skipped_ticks += p.skipped_ticks;
            self.late_torques += p.late_torques;
        }
    }
}

/// The doctor's thread's counts over some windows.
#[derive(Debug, Clone, Default, Serialize)]
struct ProbeCount {
    ticks: u64,
    wakeups: u64,
    late_wakeups: u64,
    late_ticks: u64,
    stalls: u64,
    longest_stall_ticks: u64,
    max_ns: u64,
    scheduling: String,
}

impl ProbeCount {
    fn add(&mut self, m: &nerve_rt::probe::Measurement) {
        self.ticks += m.cycles;
        self.wakeups += m.wakeups;
        self.late_wakeups += m.late_wakeups;
        self.late_ticks += m.late_ticks;
        self.stalls += m.stalls;
        self.longest_stall_ticks = self.longest_stall_ticks.max(m.longest_stall_ticks);
        self.max_ns = self.max_ns.max(m.max_ns);
        self.scheduling = m.scheduling.clone();
    }
}

/// One rate of the sustained-rate figure.
#[derive(Debug, Clone, Serialize)]
struct RateRow {
    rate_hz: f64,
    nerve: Option<MissCount>,
    probe: Option<ProbeCount>,
}

/// The window sides of the two whole lockstep processes, shorter first.
const WHOLE_SIDES: [&str; 2] = ["nerve_whole_short", "nerve_whole_long"];

/// The whole `nerve run --mode lockstep` processes of the lockstep group: the runs of each
/// of the two lengths.
#[derive(Debug, Default)]
struct WholeProcesses {
    /// The simulated lengths, shorter first.
    seconds: [f64; 2],
    runs: [Vec<WholeRun>; 2],
    problems: Vec<String>,
}

/// One length's fastest run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
struct Mean {
    cycles: f64,
    wall_s: f64,
    /// The loop's part, over the runs whose recording could be read (`None`: none).
    loop_s: Option<f64>,
}

/// Cycles per second from the differences between two lengths (0 when not measured).
fn marginal_rate(cycles: [f64; 2], seconds: [f64; 2]) -> f64 {
    let (dc, dt) = (cycles[1] - cycles[0], seconds[1] - seconds[0]);
    if dc > 0.0 && dt > 0.0 { dc / dt } else { 0.0 }
}

impl WholeProcesses {
    /// Per length, its fastest run (`None` without a run): another process taking the
    /// CPU can only add to a run's wall time (a 1 s run once took 12.2 s in CI beside a 5 s
    /// run's 7.5 s, making the mean's marginal negative), so the fastest is the run least
    /// disturbed. The loop's part is the fastest among the runs whose recording was read.
    fn means(&self) -> [Option<Mean>; 2] {
        self.runs.each_ref().map(|runs| {
            let fastest = runs.iter().min_by(|a, b| a.wall_s.total_cmp(&b.wall_s))?;
            Some(Mean {
                cycles: fastest.cycles as f64,
                wall_s: fastest.wall_s,
                loop_s: runs.iter().filter_map(|r| r.loop_s).min_by(f64::total_cmp),
            })
        })
    }

    /// The marginal cycles per second: what the longer process's extra cycles cost in wall
    /// time, the start-up and every other fixed cost cancelled (0 when not measured).
    fn marginal(&self) -> f64 {
        match self.means() {
            [Some(a), Some(b)] => marginal_rate([a.cycles, b.cycles], [a.wall_s, b.wall_s]),
            _ => 0.0,
        }
    }

    /// The same for the loop's part of each run alone (`None` when not measured).
    fn marginal_in_loop(&self) -> Option<f64> {
        match self.means() {
            [Some(a), Some(b)] => {
                let rate = marginal_rate([a.cycles, b.cycles], [a.loop_s?, b.loop_s?]);
                (rate > 0.0).then_some(rate)
            }
            _ => None,
        }
    }

    /// The row, beside the rate of the window inside the loop (`in_loop`).
    fn row(&self, in_loop: f64) -> Row {
        let [short, long] = self.seconds;
        let marginal = self.marginal();
        let means = self.means();
        let wall = |i: usize| {
            means[i].map_or(format!("{} s not measured", self.seconds[i]), |m| {
                format!("{} s in {:.3} s", self.seconds[i], m.wall_s)
            })
        };
        let runs = match self.runs.each_ref().map(Vec::len) {
            [1, 1] => "one run each".to_owned(),
            [n0, n1] if n0 == n1 => format!("fastest of {n0} runs each"),
            [n0, n1] => format!("fastest of {n0} and {n1} runs"),
        };
        let each = |i: usize| {
            self.runs[i]
                .iter()
                .map(|r| format!("{:.3}", r.wall_s))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut notes = vec![format!(
            "the whole process, run by run: {short} s {} s; {long} s {} s. Marginal: (cycles of \
             the longer - cycles of the shorter) / (wall time of the longer - wall time of the \
             shorter), so the start-up and every other fixed cost cancel; what remains is the \
             loop and whatever after it grows with the run's length",
            each(0),
            each(1)
        )];
        if let ([Some(a), Some(b)], Some(rate)) = (means, self.marginal_in_loop())
            && let (Some(l0), Some(l1)) = (a.loop_s, b.loop_s)
        {
            notes.push(format!(
                "of which in the loop (the recording's first state to its last), fastest: {short} s \
                 {l0:.3} s, {long} s {l1:.3} s, {} cycles/s marginal; outside it (start-up, and \
                 the outputs after the loop): {:.3} s and {:.3} s",
                grouped(rate),
                a.wall_s - l0,
                b.wall_s - l1
            ));
        }
        notes.extend(self.problems.iter().cloned());
        Row {
            id: "lockstep_whole_process_cycles_per_s",
            figure: format!(
                "lockstep cycles per second, the whole process a user waits for (`nerve run`, \
                 {short} s against {long} s simulated, marginal)"
            ),
            nerve: format!("{} ({}, {}; {runs})", grouped(marginal), wall(0), wall(1)),
            baseline: format!("a window inside the loop: {}", grouped(in_loop)),
            ratios: vec![Ratio {
                baseline: "window inside the loop".into(),
                ratio: ratio(marginal, in_loop),
            }],
            goal: "report both".into(),
            verdict: if marginal > 0.0 && in_loop > 0.0 {
                Verdict::Reported
            } else {
                Verdict::NotMeasured
            },
            notes,
        }
    }

    /// For bench.json.
    fn details(&self) -> serde_json::Value {
        let means = self.means();
        let length = |i: usize| json!({"seconds": self.seconds[i], "runs": self.runs[i], "fastest": means[i]});
        json!({"short": length(0), "long": length(1),
               "marginal_cycles_per_s": self.marginal(),
               "marginal_in_loop_cycles_per_s": self.marginal_in_loop(),
               "problems": self.problems})
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cycles: u64, wall_s: f64, loop_s: Option<f64>) -> WholeRun {
        WholeRun {
            cycles,
            wall_s,
            loop_s,
            problem: None,
        }
    }

    #[test]
    fn the_whole_process_figure_is_the_marginal_cycle() {
        // Issue 13's figures: 6 s of simulated time in 0.22 s, 60 s in 1.42 s (at 1 kHz).
        let whole = WholeProcesses {
            seconds: [6.0, 60.0],
            runs: [
                vec![run(6_000, 0.21, Some(0.06)), run(6_000, 0.23, None)],
                vec![run(60_000, 1.40, Some(0.60)), run(60_000, 1.44, Some(0.62))],
            ],
            problems: Vec::new(),
        };
        let [short, long] = whole.means().map(Option::unwrap);
        assert_eq!((short.cycles, short.wall_s), (6_000.0, 0.21));
        // The loop's part over the runs whose recording was read.
        assert_eq!((short.loop_s, long.loop_s), (Some(0.06), Some(0.60)));
        // 54 000 more cycles in 0.54 s more of loop.
        let in_loop = whole.marginal_in_loop().unwrap();
        assert!((in_loop - 54_000.0 / 0.54).abs() < 1e-6, "{in_loop}");
        assert!(
            (whole.marginal() - 54_000.0 / 1.19).abs() < 1e-6,
            "{}",
            whole.marginal()
        );
        let row = whole.row(95_000.0);
        assert_eq!(row.verdict, Verdict::Reported);
        assert_eq!(
            row.nerve,
            "45 378 (6 s in 0.210 s, 60 s in 1.400 s; fastest of 2 runs each)"
        );
        assert!(row.figure.contains("the whole process"), "{}", row.figure);
        assert!((row.ratios[0].ratio.unwrap() - 54.0 / 1.19 / 95.0).abs() < 1e-9);
        assert!(row.notes[0].contains("6 s 0.210, 0.230 s; 60 s 1.400, 1.440 s"));
        let details = whole.details();
        assert!(
            row.notes[1].contains(
                "outside it (start-up, and the outputs after the loop): 0.150 s and 0.800 s"
            ),
            "{}",
            row.notes[1]
        );
        assert_eq!(details["long"]["fastest"]["cycles"], 60_000.0);
        assert_eq!(details["short"]["runs"][1]["wall_s"], 0.23);
    }

    #[test]
    fn a_length_without_a_run_is_not_measured() {
        let whole = WholeProcesses {
            seconds: [6.0, 60.0],
            runs: [vec![run(6_000, 0.22, Some(0.06))], Vec::new()],
            problems: vec!["nerve run did not end".into()],
        };
        assert_eq!((whole.marginal(), whole.marginal_in_loop()), (0.0, None));
        let row = whole.row(95_000.0);
        assert_eq!(row.verdict, Verdict::NotMeasured);
        assert!(row.nerve.contains("60 s not measured"), "{}", row.nerve);
        assert!(row.notes.iter().any(|n| n == "nerve run did not end"));
    }
}

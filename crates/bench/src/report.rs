//! The bench's results as rows of the table (one per figure: nerve, the baselines measured
//! in the same run, the ratio the goal reads, the goal and whether it was met), the machine
//! they were measured on, and their markdown.

use std::fmt::Write as _;

use nerve_report::TimingSummary;
use serde::Serialize;

use crate::decompose::{self, DecompositionReport};

/// How a figure came out against its goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Met,
    Missed,
    /// The figure has no goal to meet: both sides are reported.
    Reported,
    /// A side could not be measured (the row says why).
    NotMeasured,
}

impl Verdict {
    fn text(self) -> &'static str {
        match self {
            Verdict::Met => "met",
            Verdict::Missed => "**missed**",
            Verdict::Reported => "reported",
            Verdict::NotMeasured => "not measured",
        }
    }
}

/// nerve's figure divided by one baseline's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Ratio {
    pub baseline: String,
    /// `None` when the baseline's figure is 0 (and nerve's is not).
    pub ratio: Option<f64>,
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    pub id: &'static str,
    pub figure: String,
    pub nerve: String,
    pub baseline: String,
    pub ratios: Vec<Ratio>,
    pub goal: String,
    pub verdict: Verdict,
    /// What the row's numbers need said beside them (where a side could not run, what a
    /// missed goal comes from).
    pub notes: Vec<String>,
}

/// `nerve / baseline`, with 0 / 0 = 1 (the same figure) and x / 0 = none.
pub fn ratio(nerve: f64, baseline: f64) -> Option<f64> {
    if baseline > 0.0 {
        Some(nerve / baseline)
    } else if nerve == 0.0 {
        Some(1.0)
    } else {
        None
    }
}

/// Met when every ratio is within `limit` (an infinite ratio is not).
pub fn within(ratios: &[Ratio], limit: f64) -> Verdict {
    if ratios.is_empty() {
        Verdict::NotMeasured
    } else if ratios.iter().all(|r| r.ratio.is_some_and(|x| x <= limit)) {
        Verdict::Met
    } else {
        Verdict::Missed
    }
}

pub fn fmt_ratio(r: Option<f64>) -> String {
    r.map_or("inf".to_owned(), |x| format!("{x:.2}x"))
}

pub fn us(ns: u64) -> String {
    let us = ns as f64 / 1e3;
    if us >= 10_000.0 {
        format!("{:.1} ms", us / 1e3)
    } else {
        format!("{us:.1} us")
    }
}

/// `123 456`: digits in groups of three, as the README writes large numbers.
pub fn grouped(n: f64) -> String {
    let digits = format!("{:.0}", n.max(0.0));
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

/// `p50 1.2 us, p99 3.4 us, max 5.6 us (n 1000)`.
pub fn percentiles(s: &TimingSummary) -> String {
    format!(
        "p50 {}, p99 {}, p99.9 {}, max {} ({} values)",
        us(s.p50_ns),
        us(s.p99_ns),
        us(s.p999_ns),
        us(s.max_ns),
        s.count
    )
}

/// The machine and its state while the bench ran.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Machine {
    pub kernel: String,
    pub preempt_rt: bool,
    pub cpu_model: String,
    pub cpus: usize,
    pub root: bool,
    pub sched_rt_runtime_us: Option<i64>,
    pub load_average_start: String,
    pub load_average_end: String,
    /// CPU time the hypervisor took from this VM's vCPUs during the bench (/proc/stat's
    /// steal), summed over the vCPUs, in ms.
    pub steal_ms: Option<f64>,
    pub cyclictest: String,
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_owned())
}

/// Steal time so far, in jiffies summed over the CPUs (/proc/stat's `cpu` line, field 8).
pub fn steal_jiffies() -> Option<u64> {
    let stat = read("/proc/stat")?;
    stat.lines().next()?.split_whitespace().nth(8)?.parse().ok()
}

pub fn load_average() -> String {
    read("/proc/loadavg")
        .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|| "unknown".into())
}

impl Machine {
    /// What the machine is, with the load as it is now; `finish` adds the end of the run.
    pub fn now(cyclictest: String) -> Self {
        let kernel = format!(
            "Linux {} {}",
            read("/proc/sys/kernel/osrelease").unwrap_or_default(),
            read("/proc/sys/kernel/version").unwrap_or_default()
        );
        let cpu_model = read("/proc/cpuinfo")
            .and_then(|c| {
                c.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split(':').nth(1))
                    .map(|m| m.trim().to_owned())
            })
            .unwrap_or_else(|| "unknown".into());
        Machine {
            kernel,
            preempt_rt: read("/sys/kernel/realtime").as_deref() == Some("1"),
            cpu_model,
            cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            root: nix::unistd::geteuid().is_root(),
            sched_rt_runtime_us: read("/proc/sys/kernel/sched_rt_runtime_us")
                .and_then(|s| s.parse().ok()),
            load_average_start: load_average(),
            load_average_end: String::new(),
            steal_ms: None,
            cyclictest,
        }
    }

    pub fn one_line(&self) -> String {
        format!(
            "{} ({}), {} CPUs ({}), {}, sched_rt_runtime_us {}, load average {} at the start and {} at the end{}",
            self.kernel,
            if self.preempt_rt {
                "PREEMPT_RT"
            } else {
                "not PREEMPT_RT"
            },
            self.cpus,
            self.cpu_model,
            if self.root { "root" } else { "not root" },
            self.sched_rt_runtime_us
                .map_or("unknown".into(), |v| v.to_string()),
            self.load_average_start,
            self.load_average_end,
            self.steal_ms
                .map(|s| format!(", {s:.0} ms of steal time during the bench"))
                .unwrap_or_default()
        )
    }
}

/// The main table, markdown.
pub fn table(rows: &[Row]) -> String {
    let mut out = String::from(
        "| figure | nerve | baseline, same run | ratio | goal | verdict |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let ratios = r
            .ratios
            .iter()
            .map(|x| {
                if r.ratios.len() > 1 {
                    format!("{} (vs {})", fmt_ratio(x.ratio), x.baseline)
                } else {
                    fmt_ratio(x.ratio)
                }
            })
            .collect::<Vec<_>>()
            .join(", ");
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} |",
            r.figure,
            r.nerve,
            r.baseline,
            if ratios.is_empty() {
                "-".into()
            } else {
                ratios
            },
            r.goal,
            r.verdict.text()
        );
    }
    out
}

/// One stage table and the miss attribution, markdown.
pub fn decomposition_text(name: &str, d: &DecompositionReport) -> String {
    let mut out = format!(
        "\nThe cycle, stage by stage ({name}):\n\n| stage | p50 | p99 | p99.9 | max | values |\n|---|---|---|---|---|---|\n"
    );
    for stage in decompose::STAGES {
        if let Some(s) = d.stages.get(stage) {
            out.push_str(&format!(
                "| {stage} | {} | {} | {} | {} | {} |\n",
                us(s.p50_ns),
                us(s.p99_ns),
                us(s.p999_ns),
                us(s.max_ns),
                s.count
            ));
        }
    }
    let m = &d.misses;
    if m.misses > 0 {
        let median_max = |v: &[u64]| {
            let mut v = v.to_vec();
            v.sort_unstable();
            match (v.get(v.len() / 2), v.last()) {
                (Some(&p50), Some(&max)) => format!("p50 {}, at most {}", us(p50), us(max)),
                _ => "-".into(),
            }
        };
        let late: Vec<String> = m
            .late_by_stage
            .iter()
            .map(|(s, n)| format!("{n} at {s}"))
            .collect();
        out.push_str(&format!(
            "\nMisses ({name}): {} in {} ticks. {} never answered (the controller answered a later \
             state first); {} answered late ({}), {} after the deadline, {} of them in ticks the \
             plant too woke for later than the budget. {} stalls (runs of consecutive misses; \
             lengths 1 / 2-3 / 4-9 / 10-99 / 100+: {:?}), the longest {} ticks; the plant too \
             woke later than the budget in {} of them; the controller was away {} per stall.\n",
            m.misses,
            m.ticks,
            m.unanswered,
            m.misses - m.unanswered,
            if late.is_empty() {
                "none".into()
            } else {
                late.join(", ")
            },
            median_max(&m.late_answers_ns),
            m.late_answers_plant_late,
            m.episodes,
            m.episode_lengths,
            m.longest_episode,
            m.episodes_plant_late,
            median_max(&m.controller_gaps_ns),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratios_read_as_the_goals_do() {
        assert_eq!(ratio(3.0, 2.0), Some(1.5));
        assert_eq!(ratio(0.0, 0.0), Some(1.0));
        assert_eq!(ratio(1.0, 0.0), None);
        let r = |x| Ratio {
            baseline: "b".into(),
            ratio: x,
        };
        assert_eq!(within(&[r(Some(1.0)), r(Some(1.05))], 1.05), Verdict::Met);
        assert_eq!(within(&[r(Some(1.0)), r(None)], 1.05), Verdict::Missed);
        assert_eq!(within(&[], 1.05), Verdict::NotMeasured);
    }

    #[test]
    fn numbers_print_as_the_readme_writes_them() {
        assert_eq!(grouped(1234567.4), "1 234 567");
        assert_eq!(grouped(999.0), "999");
        assert_eq!(us(34_700), "34.7 us");
        assert_eq!(us(26_361_900), "26.4 ms");
    }
}

//! Where a cycle's time goes, from the timestamps in the samples: the plant wakes
//! (scheduled to woken), measures and publishes (woken to state sent), the controller wakes
//! (state sent to state received), computes, publishes (computed to torque sent), and the
//! plant receives (torque sent to taken). And where each deadline miss came from.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nerve_report::TimingSummary;
use serde::Serialize;

use crate::cell_run::Tick;
use crate::series::{Series, plot};

pub const STAGES: [&str; 6] = [
    "plant_wake",
    "plant_publish",
    "controller_wake",
    "compute",
    "controller_publish",
    "plant_receive",
];

/// A tick's stages, as far as its timestamps reach (a missed tick has no plant_receive, an
/// unanswered one nothing past plant_publish).
pub fn stages(t: &Tick) -> [Option<u64>; 6] {
    let a = t.torque;
    [
        Some(t.wake_ns.saturating_sub(t.scheduled_ns)),
        Some(t.published_ns.saturating_sub(t.wake_ns)),
        a.map(|a| a.state_received_ns.saturating_sub(t.published_ns)),
        a.map(|a| a.compute_ns),
        a.map(|a| {
            a.published_ns
                .saturating_sub(a.state_received_ns + a.compute_ns)
        }),
        a.and_then(|a| t.received_ns.map(|r| r.saturating_sub(a.published_ns))),
    ]
}

/// Where the misses of some windows came from.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Misses {
    pub ticks: u64,
    pub misses: u64,
    /// Misses whose state the controller never answered: it answered a later state first,
    /// so it did not run in time (its CPU stalled, or something ran before it).
    pub unanswered: u64,
    /// Misses answered after the deadline, by the stage that took longest.
    pub late_by_stage: BTreeMap<&'static str, u64>,
    /// Per miss answered after the deadline: by how much (ns), the deadline being the
    /// plant's (the budget after the tick was due, at least half of it after the state went
    /// out).
    pub late_answers_ns: Vec<u64>,
    /// Of those, the ones whose tick the plant itself woke for later than the budget.
    pub late_answers_plant_late: u64,
    /// Runs of consecutive misses: one stall each.
    pub episodes: u64,
    pub longest_episode: u64,
    /// Episode lengths: 1, 2-3, 4-9, 10-99 and 100 or more ticks.
    pub episode_lengths: [u64; 5],
    /// Episodes in which the plant, too, woke later than the deadline budget.
    pub episodes_plant_late: u64,
    /// Per episode, from its first state going out to the controller receiving its next
    /// state: how long the controller was away (ns).
    pub controller_gaps_ns: Vec<u64>,
}

impl Misses {
    /// Adds the ticks of one window, judged against the deadline budget.
    pub fn add(&mut self, ticks: &[Tick], budget_ns: u64) {
        self.ticks += ticks.len() as u64;
        let mut k = 0;
        while k < ticks.len() {
            if !ticks[k].missed {
                k += 1;
                continue;
            }
            let start = k;
            while k < ticks.len() && ticks[k].missed {
                self.count_miss(&ticks[k], budget_ns);
                k += 1;
            }
            let episode = &ticks[start..k];
            let len = episode.len() as u64;
            self.episodes += 1;
            self.longest_episode = self.longest_episode.max(len);
            self.episode_lengths[match len {
                1 => 0,
                2..=3 => 1,
                4..=9 => 2,
                10..=99 => 3,
                _ => 4,
            }] += 1;
            if episode
                .iter()
                .any(|t| t.wake_ns.saturating_sub(t.scheduled_ns) > budget_ns)
            {
                self.episodes_plant_late += 1;
            }
            let first_out = episode[0].published_ns;
            if let Some(back) = ticks[start..]
                .iter()
                .filter_map(|t| t.torque)
                .map(|a| a.state_received_ns)
                .next()
            {
                self.controller_gaps_ns.push(back.saturating_sub(first_out));
            }
        }
    }

    fn count_miss(&mut self, t: &Tick, budget_ns: u64) {
        self.misses += 1;
        let Some(answer) = t.torque else {
            self.unanswered += 1;
            return;
        };
        let deadline = (t.scheduled_ns + budget_ns).max(t.published_ns + budget_ns / 2);
        self.late_answers_ns
            .push(answer.published_ns.saturating_sub(deadline));
        if t.wake_ns.saturating_sub(t.scheduled_ns) > budget_ns {
            self.late_answers_plant_late += 1;
        }
        let s = stages(t);
        let (worst, _) = s
            .iter()
            .enumerate()
            .filter_map(|(i, v)| v.map(|v| (i, v)))
            .max_by_key(|&(_, v)| v)
            .expect("a tick always has its plant stages");
        *self.late_by_stage.entry(STAGES[worst]).or_default() += 1;
    }
}

/// The stages of some windows as histograms and logs (`<dir>/<stage>.hlog`, one interval per
/// window), their plot, and the miss attribution.
pub struct Decomposition {
    series: Vec<Series>,
    pub misses: Misses,
}

/// What [`Decomposition::report`] gives: each stage's summary and the misses.
#[derive(Debug, Clone, Serialize)]
pub struct DecompositionReport {
    pub stages: BTreeMap<&'static str, TimingSummary>,
    pub misses: Misses,
}

impl Decomposition {
    pub fn create(dir: &Path, start_unix_s: f64) -> Result<Self, String> {
        Ok(Self {
            series: STAGES
                .iter()
                .map(|name| Series::create(dir, name, name, start_unix_s))
                .collect::<Result<_, _>>()?,
            misses: Misses::default(),
        })
    }

    pub fn add(&mut self, ticks: &[Tick], budget_ns: u64, start_s: f64, seconds: f64) {
        for t in ticks {
            for (series, v) in self.series.iter_mut().zip(stages(t)) {
                if let Some(v) = v {
                    series.record(v);
                }
            }
        }
        for s in &mut self.series {
            // A log that cannot be written is said once, at the end (the plot).
            let _ = s.end_window(start_s, seconds);
        }
        self.misses.add(ticks, budget_ns);
    }

    pub fn report(&self) -> DecompositionReport {
        DecompositionReport {
            stages: self
                .series
                .iter()
                .map(|s| (s.name, s.summary()))
                .filter(|(_, s)| s.count > 0)
                .collect(),
            misses: self.misses.clone(),
        }
    }

    pub fn plot(&self, dir: &Path, title: &str) -> Result<PathBuf, String> {
        plot(dir, title, &self.series.iter().collect::<Vec<_>>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cell_run::Answer;

    fn tick(seq: u64, answered: bool, missed: bool) -> Tick {
        let t0 = seq * 1_000_000;
        Tick {
            seq,
            scheduled_ns: t0,
            wake_ns: t0 + 20_000,
            published_ns: t0 + 25_000,
            received_ns: (!missed).then_some(t0 + 70_000),
            missed,
            torque: answered.then_some(Answer {
                state_received_ns: t0 + if missed { 900_000 } else { 45_000 },
                compute_ns: 2_000,
                published_ns: t0 + if missed { 902_500 } else { 47_500 },
            }),
        }
    }

    #[test]
    fn a_tick_splits_into_its_stages() {
        let s = stages(&tick(1, true, false));
        assert_eq!(
            s,
            [
                Some(20_000),
                Some(5_000),
                Some(20_000),
                Some(2_000),
                Some(500),
                Some(22_500)
            ]
        );
        assert_eq!(stages(&tick(1, false, true))[2..], [None; 4]);
    }

    #[test]
    fn misses_are_grouped_into_episodes_and_attributed() {
        // Tick 2 answered late (the controller woke 875 us after the state), ticks 4-6 never
        // answered: the controller came back with tick 7's state.
        let ticks: Vec<Tick> = (1..=8)
            .map(|k| match k {
                2 => tick(k, true, true),
                4..=6 => tick(k, false, true),
                _ => tick(k, true, false),
            })
            .collect();
        let mut m = Misses::default();
        m.add(&ticks, 800_000);
        assert_eq!((m.ticks, m.misses, m.unanswered), (8, 4, 3));
        assert_eq!(m.late_by_stage.get("controller_wake"), Some(&1));
        // Tick 2's deadline is 2.8 ms; its torque went out at 2.9025 ms.
        assert_eq!(
            (m.late_answers_ns.clone(), m.late_answers_plant_late),
            (vec![102_500], 0)
        );
        assert_eq!((m.episodes, m.longest_episode), (2, 3));
        assert_eq!(m.episode_lengths, [1, 1, 0, 0, 0]);
        assert_eq!(m.episodes_plant_late, 0);
        // Tick 4's state went out at 4.025 ms; the controller received tick 7's at 7.045 ms.
        assert_eq!(m.controller_gaps_ns, [875_000, 3_020_000]);
    }
}

//! How a run ends: the arm brought to rest under control before the plant lets go.
//!
//! At its duration, or on SIGTERM or Ctrl-C, a run does not just stop: the plant marks its
//! states as ending, the controller's generator holds (decelerating within the motion
//! limits), and the plant goes on until every joint has been slower than
//! `plant.rest_velocity` for `plant.rest_hold_s` in a row. Only then does it publish its last
//! state and hand the arm to the adapter's end (drives: disable). An arm still moving
//! `plant.end_timeout_s` after the end began is stopped by the adapter's own safe stop
//! (`end_timeout`). Ticks and velocities only: the same decisions in realtime, in lockstep
//! and offline.

use nerve_config::CellConfig;

/// Where the end of a run stands after a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndStep {
    /// The run has not begun to end.
    Running,
    /// Bringing the arm to rest.
    Ending,
    /// At rest for long enough: this tick is the run's last.
    AtRest,
    /// Not at rest within the timeout: the adapter's safe stop takes over.
    TimedOut,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunEnd {
    rest_velocity: f64,
    rest_ticks: u64,
    timeout_ticks: u64,
    began: Option<u64>,
    still_since: Option<u64>,
    at_rest: Option<u64>,
}

impl RunEnd {
    pub fn from_cell(cell: &CellConfig) -> Self {
        let rate = cell.timing.rate_hz;
        let p = &cell.plant;
        Self {
            rest_velocity: p.rest_velocity,
            rest_ticks: ((p.rest_hold_s * rate).round() as u64).max(1),
            timeout_ticks: ((p.end_timeout_s * rate).round() as u64).max(1),
            began: None,
            still_since: None,
            at_rest: None,
        }
    }

    /// The end begins at tick `k` (later calls keep the first).
    pub fn begin(&mut self, k: u64) {
        self.began.get_or_insert(k);
    }

    /// The tick the end began at.
    pub fn began(&self) -> Option<u64> {
        self.began
    }

    /// The tick the arm was found at rest (the run's last).
    pub fn at_rest(&self) -> Option<u64> {
        self.at_rest
    }

    /// Tick `k`'s measured joint velocities.
    pub fn observe(&mut self, k: u64, dq: &[f64]) -> EndStep {
        let Some(began) = self.began else {
            return EndStep::Running;
        };
        if self.at_rest.is_some() {
            return EndStep::AtRest;
        }
        if dq.iter().all(|v| v.abs() < self.rest_velocity) {
            let since = *self.still_since.get_or_insert(k);
            if k - since + 1 >= self.rest_ticks {
                self.at_rest = Some(k);
                return EndStep::AtRest;
            }
        } else {
            self.still_since = None;
        }
        if k.saturating_sub(began) >= self.timeout_ticks {
            EndStep::TimedOut
        } else {
            EndStep::Ending
        }
    }
}

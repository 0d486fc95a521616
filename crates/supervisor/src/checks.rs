//! The supervisor's bounds: tracking error, joint position, velocity and applied torque,
//! checked after a grace period and only when violated on `debounce` consecutive cycles, and
//! the controller's torque at `robot.torque_limit` for `max_saturated_s` in a row (a loop
//! that only bangs between its limits has failed, whatever its error; the commanded torque,
//! not the applied one, because the plant's slew limit moves the applied torque through the
//! values between the limits of a loop that bangs); the first confirmed violation is latched
//! for the rest of the run.

use nerve_config::CellConfig;

/// What a bound is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoundKind {
    TrackingError,
    JointPosition,
    JointVelocity,
    Torque,
    TorqueSaturated,
}

/// A joint's torque counts as at its limit within this fraction of it (a drive's per-mille
/// torque steps land just below the limit: 999 of 1000).
pub const SATURATED_FRACTION: f64 = 0.995;

/// A confirmed violation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Violation {
    pub kind: BoundKind,
    /// Joint (from 0) for per-joint bounds, 0 for the tracking error.
    pub index: usize,
    pub value: f64,
    pub bound: f64,
    /// The cycle it was confirmed on.
    pub seq: u64,
    pub t_s: f64,
}

impl Violation {
    pub fn describe(&self) -> String {
        match self.kind {
            BoundKind::TrackingError => format!(
                "|e| = {:.4e} exceeded {:.4e} for the debounce window",
                self.value, self.bound
            ),
            BoundKind::JointPosition => format!(
                "|q{}| = {:.4} rad exceeded {:.4} rad",
                self.index + 1,
                self.value,
                self.bound
            ),
            BoundKind::JointVelocity => format!(
                "|dq{}| = {:.4} rad/s exceeded {:.4} rad/s",
                self.index + 1,
                self.value,
                self.bound
            ),
            BoundKind::Torque => format!(
                "|tau{}| = {:.2} N m exceeded {:.2} N m",
                self.index + 1,
                self.value,
                self.bound
            ),
            BoundKind::TorqueSaturated => format!(
                "the controller's torque was at the limit ({:.2} N m, joint {} at the last of them) for {} answers in a row (supervisor.max_saturated_s)",
                self.bound,
                self.index + 1,
                self.value
            ),
        }
    }
}

pub struct BoundChecker {
    tracking: Option<f64>,
    position: Option<Vec<f64>>,
    velocity: Option<Vec<f64>>,
    torque: Option<Vec<f64>>,
    /// `robot.torque_limit` per joint and the ticks in a row at it that stop the cell.
    saturation: Option<(Vec<f64>, u32)>,
    grace_s: f64,
    debounce: u32,
    /// Consecutive violating cycles per bound kind.
    streak: [u32; 5],
    latched: Option<Violation>,
}

impl BoundChecker {
    pub fn from_config(cell: &CellConfig) -> Self {
        let s = &cell.supervisor;
        let n = cell.joints();
        Self {
            tracking: s.max_tracking_error,
            position: s.max_joint_position.as_ref().map(|v| v.resolve(n)),
            velocity: s.max_joint_velocity.as_ref().map(|v| v.resolve(n)),
            torque: s.max_torque.as_ref().map(|v| v.resolve(n)),
            saturation: cell.robot.torque_limit.as_ref().map(|l| {
                let ticks = (s.max_saturated_s * cell.timing.rate_hz).ceil().max(1.0);
                (l.resolve(n), ticks.min(u32::MAX as f64) as u32)
            }),
            grace_s: s.grace_s,
            debounce: s.debounce_cycles,
            streak: [0; 5],
            latched: None,
        }
    }

    pub fn latched(&self) -> Option<&Violation> {
        self.latched.as_ref()
    }

    /// Checks one cycle; returns the latched violation, if any. Allocation-free.
    pub fn check(
        &mut self,
        seq: u64,
        t_s: f64,
        e_norm: f64,
        q: &[f64],
        dq: &[f64],
        tau: &[f64],
    ) -> Option<&Violation> {
        if self.latched.is_some() || t_s < self.grace_s {
            return self.latched.as_ref();
        }
        let worst = |values: &[f64], bounds: &Option<Vec<f64>>| -> Option<(usize, f64, f64)> {
            let bounds = bounds.as_ref()?;
            values
                .iter()
                .zip(bounds)
                .enumerate()
                // A NaN is a violation too: `!(x <= b)`.
                .find(|(_, (v, b))| v.is_nan() || v.abs() > **b)
                .map(|(i, (v, b))| (i, v.abs(), *b))
        };
        let found = [
            self.tracking
                .and_then(|b| (e_norm.is_nan() || e_norm > b).then_some((0, e_norm, b))),
            worst(q, &self.position),
            worst(dq, &self.velocity),
            worst(tau, &self.torque),
        ];
        let kinds = [
            BoundKind::TrackingError,
            BoundKind::JointPosition,
            BoundKind::JointVelocity,
            BoundKind::Torque,
        ];
        for (i, hit) in found.into_iter().enumerate() {
            match hit {
                Some((index, value, bound)) => {
                    self.streak[i] += 1;
                    if self.streak[i] >= self.debounce && self.latched.is_none() {
                        self.latched = Some(Violation {
                            kind: kinds[i],
                            index,
                            value,
                            bound,
                            seq,
                            t_s,
                        });
                    }
                }
                None => self.streak[i] = 0,
            }
        }
        self.latched.as_ref()
    }

    /// Checks the controller's torque answering tick `seq`: saturated when some joint is at
    /// its limit (within [`SATURATED_FRACTION`]), for `max_saturated_s` of answers in a row.
    /// Returns the latched violation, if any. Allocation-free.
    pub fn commanded(&mut self, seq: u64, t_s: f64, tau: &[f64]) -> Option<&Violation> {
        if self.latched.is_some() || t_s < self.grace_s {
            return self.latched.as_ref();
        }
        let (limits, ticks) = self.saturation.as_ref()?;
        match tau
            .iter()
            .zip(limits)
            // A NaN counts as saturated (the plant stops on it anyway).
            .position(|(v, l)| v.is_nan() || v.abs() >= SATURATED_FRACTION * l)
        {
            Some(index) => {
                self.streak[4] += 1;
                if self.streak[4] >= *ticks {
                    self.latched = Some(Violation {
                        kind: BoundKind::TorqueSaturated,
                        index,
                        value: self.streak[4] as f64,
                        bound: limits[index],
                        seq,
                        t_s,
                    });
                }
            }
            None => self.streak[4] = 0,
        }
        self.latched.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker(extra: &str) -> BoundChecker {
        // Into the paper cell's own [supervisor] table, without its own bounds: each test
        // sets the one it checks.
        let paper: String = include_str!("../../../configs/paper-two-link.toml")
            .lines()
            .filter(|l| {
                ![
                    "max_tracking_error",
                    "max_joint_position",
                    "max_joint_velocity",
                ]
                .iter()
                .any(|k| l.starts_with(k))
            })
            .map(|l| format!("{l}\n"))
            .collect();
        let text = paper.replacen(
            "\n[supervisor]\n",
            &format!("\n[supervisor]\ngrace_s = 1.0\ndebounce_cycles = 3\n{extra}\n"),
            1,
        );
        BoundChecker::from_config(
            &CellConfig::parse(&text, "t").unwrap_or_else(|p| panic!("{p:#?}")),
        )
    }

    fn run(
        c: &mut BoundChecker,
        from_seq: u64,
        cycles: u64,
        e: f64,
        q: [f64; 2],
        dq: [f64; 2],
        tau: [f64; 2],
    ) -> Option<Violation> {
        (from_seq..from_seq + cycles)
            .filter_map(|seq| c.check(seq, seq as f64 * 1e-3, e, &q, &dq, &tau).copied())
            .next()
    }

    #[test]
    fn nothing_is_checked_during_the_grace_period() {
        let mut c = checker("max_tracking_error = 0.01");
        assert_eq!(run(&mut c, 0, 999, 1.0, [0.0; 2], [0.0; 2], [0.0; 2]), None);
        let v = run(&mut c, 1000, 10, 1.0, [0.0; 2], [0.0; 2], [0.0; 2]).unwrap();
        assert_eq!(
            (v.kind, v.seq),
            (BoundKind::TrackingError, 1002),
            "confirmed on the third cycle"
        );
    }

    #[test]
    fn a_violation_must_last_the_debounce_window() {
        let mut c = checker("max_tracking_error = 0.01");
        for seq in 1000..1100 {
            // Two bad cycles, one good: never three in a row.
            let e = if seq % 3 == 2 { 0.0 } else { 1.0 };
            assert!(
                c.check(
                    seq,
                    1.0 + seq as f64 * 1e-3,
                    e,
                    &[0.0; 2],
                    &[0.0; 2],
                    &[0.0; 2]
                )
                .is_none()
            );
        }
    }

    #[test]
    fn per_joint_bounds_name_the_joint_and_the_first_violation_latches() {
        let mut c = checker(
            "max_joint_position = [3.0, 3.0]\nmax_joint_velocity = 2.0\nmax_torque = [100.0, 50.0]",
        );
        assert_eq!(
            run(&mut c, 1000, 10, 0.0, [1.0, -1.0], [0.5, 0.5], [10.0, 10.0]),
            None
        );
        let v = run(
            &mut c,
            1010,
            10,
            0.0,
            [1.0, -1.0],
            [0.5, -2.5],
            [10.0, -60.0],
        )
        .unwrap();
        assert_eq!(
            (v.kind, v.index, v.bound, v.seq),
            (BoundKind::JointVelocity, 1, 2.0, 1012)
        );
        assert!(
            v.describe()
                .contains("|dq2| = 2.5000 rad/s exceeded 2.0000 rad/s"),
            "{}",
            v.describe()
        );
        // Latched: the torque violation that started at the same time does not replace it.
        let again = run(&mut c, 1020, 10, 0.0, [5.0, 5.0], [0.0; 2], [0.0; 2]).unwrap();
        assert_eq!(again.kind, BoundKind::JointVelocity);
    }

    #[test]
    fn a_nan_is_a_violation() {
        let mut c = checker("max_joint_position = 3.0");
        let v = run(&mut c, 1000, 5, 0.0, [f64::NAN, 0.0], [0.0; 2], [0.0; 2]).unwrap();
        assert_eq!((v.kind, v.index), (BoundKind::JointPosition, 0));
    }
}

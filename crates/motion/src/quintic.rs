//! The servo segment: a quintic per axis from one state to another in a fixed time.
//!
//! A stream of servo targets is followed by replanning at every target, from wherever the
//! reference is to the target's path a lookahead on, in exactly the lookahead. Ruckig's
//! time-optimal profiles are the wrong tool for that: bang-bang in jerk, they turn the
//! slightest disagreement between two targets (a client clock 0.1 ms off) into a limit
//! cycle of centimetres, and a fixed-duration Ruckig profile does the same. The quintic
//! that matches position, velocity and acceleration at both ends is linear in its end
//! states, so a small disagreement makes a small correction and a stream on a smooth path
//! is followed on it. It has no limits of its own: [`Quintic::within`] checks it against
//! them before it is used (else the servo falls back to Ruckig's time-optimal plan).

use nerve_model::MAX_JOINTS;

use crate::limits::Limits;
use crate::planner::State;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quintic {
    dim: usize,
    /// p(t) = c0 + c1 t + ... + c5 t^5 per axis.
    c: [[f64; 6]; MAX_JOINTS],
    duration: f64,
}

impl Quintic {
    /// From `from` to `to` in `duration` s (> 0).
    pub fn between(dim: usize, from: &State, to: &State, duration: f64) -> Self {
        let t = duration;
        let mut c = [[0.0; 6]; MAX_JOINTS];
        for (i, c) in c.iter_mut().enumerate().take(dim) {
            let (p0, v0, a0) = (from.p[i], from.v[i], from.a[i]);
            let (p1, v1, a1) = (to.p[i], to.v[i], to.a[i]);
            let dp = p1 - p0;
            *c = [
                p0,
                v0,
                0.5 * a0,
                (20.0 * dp - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t * t)
                    / (2.0 * t.powi(3)),
                (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t * t)
                    / (2.0 * t.powi(4)),
                (12.0 * dp - 6.0 * (v1 + v0) * t - (a0 - a1) * t * t) / (2.0 * t.powi(5)),
            ];
        }
        Self { dim, c, duration }
    }

    /// The segment at `t` s from its start (clamped to it).
    pub fn sample(&self, t: f64, out: &mut State) {
        let t = t.clamp(0.0, self.duration);
        for i in 0..self.dim {
            let c = &self.c[i];
            out.p[i] = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
            out.v[i] =
                c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
            out.a[i] = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
        }
    }

    /// Whether the segment stays within `limits`: its jerk everywhere (a quadratic, so its
    /// largest magnitude is at an end or the vertex), its velocity and acceleration at every
    /// tick it will be sampled at (`tick` s apart) and at its end. Finite coefficients only.
    pub fn within(&self, limits: &Limits, tick: f64) -> bool {
        let t_end = self.duration;
        for i in 0..self.dim {
            let c = &self.c[i];
            let jerk = |t: f64| 6.0 * c[3] + t * (24.0 * c[4] + t * 60.0 * c[5]);
            let mut worst = jerk(0.0).abs().max(jerk(t_end).abs());
            if c[5] != 0.0 {
                let vertex = -24.0 * c[4] / (120.0 * c[5]);
                if vertex > 0.0 && vertex < t_end {
                    worst = worst.max(jerk(vertex).abs());
                }
            }
            // NaN coefficients fail here too (as NaN compares false).
            if worst.is_nan() || worst > limits.jerk[i] {
                return false;
            }
        }
        let mut s = State::ZERO;
        let mut n = 0u32;
        loop {
            let t = (n as f64 * tick).min(t_end);
            self.sample(t, &mut s);
            for i in 0..self.dim {
                if !(s.v[i].abs() <= limits.velocity[i] && s.a[i].abs() <= limits.acceleration[i]) {
                    return false;
                }
            }
            if t >= t_end {
                return true;
            }
            n += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(p: f64, v: f64, a: f64) -> State {
        let mut s = State::ZERO;
        (s.p[0], s.v[0], s.a[0]) = (p, v, a);
        s
    }

    #[test]
    fn it_matches_both_ends() {
        let (from, to) = (state(0.1, -0.3, 2.0), state(0.4, 0.5, -1.0));
        let q = Quintic::between(1, &from, &to, 0.05);
        let mut s = State::ZERO;
        q.sample(0.0, &mut s);
        assert_eq!((s.p[0], s.v[0], s.a[0]), (0.1, -0.3, 2.0));
        q.sample(0.05, &mut s);
        for (got, want) in [(s.p[0], 0.4), (s.v[0], 0.5), (s.a[0], -1.0)] {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
    }

    #[test]
    fn a_state_carried_at_constant_acceleration_is_its_own_quintic() {
        let (p, v, a, t) = (0.2, 0.3, -0.5, 0.05);
        let to = state(p + (v + 0.5 * a * t) * t, v + a * t, a);
        let q = Quintic::between(1, &state(p, v, a), &to, t);
        assert!(q.c[0][3].abs() < 1e-9 && q.c[0][4].abs() < 1e-6 && q.c[0][5].abs() < 1e-4);
    }

    #[test]
    fn it_is_refused_beyond_any_limit() {
        let limits = Limits {
            dim: 1,
            velocity: [1.0; MAX_JOINTS],
            acceleration: [8.0; MAX_JOINTS],
            jerk: [40.0; MAX_JOINTS],
        };
        let from = state(0.0, 0.0, 0.0);
        // 60 dp / T^3 of jerk at the start: 1e-6 m in 20 ms is 7.5 m/s^3, 1e-4 m is 750.
        assert!(Quintic::between(1, &from, &state(1e-6, 0.0, 0.0), 0.02).within(&limits, 1e-3));
        assert!(!Quintic::between(1, &from, &state(1e-4, 0.0, 0.0), 0.02).within(&limits, 1e-3));
        // 1.875 dp / T of velocity at the middle.
        let slow = Quintic::between(1, &from, &state(0.5, 0.0, 0.0), 1.0);
        assert!(slow.within(&limits, 1e-3));
        let fast = Quintic::between(1, &from, &state(0.6, 0.0, 0.0), 1.0);
        assert!(!fast.within(&limits, 1e-3), "1.125 m/s");
        let nan = Quintic::between(1, &from, &state(f64::NAN, 0.0, 0.0), 1.0);
        assert!(!nan.within(&limits, 1e-3));
    }
}

//! The generator's time-optimal durations against the official Ruckig (PyPI `ruckig` 0.19.4,
//! installed by tools/setup.sh): the same problems, through nerve's planner (rsruckig with
//! its input checks) and through tools/peers/ruckig_durations.py, equal to 1e-9 s.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use nerve_model::MAX_JOINTS;
use nerve_motion::{Limits, Planner, State};

/// A problem: the current state, a target and the limits, for `dofs` axes.
struct Problem {
    dofs: usize,
    /// A stop (velocity interface, each axis on its own) rather than a move.
    stop: bool,
    from: State,
    to: State,
    limits: Limits,
}

impl Problem {
    fn line(&self) -> String {
        let n = self.dofs;
        let mut parts = vec![n.to_string(), (self.stop as u8).to_string()];
        for values in [
            &self.from.p,
            &self.from.v,
            &self.from.a,
            &self.to.p,
            &self.to.v,
            &self.to.a,
            &self.limits.velocity,
            &self.limits.acceleration,
            &self.limits.jerk,
        ] {
            parts.extend(values[..n].iter().map(|v| format!("{v:e}")));
        }
        parts.join(" ")
    }
}

/// xorshift64: the same problems every run.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        lo + (hi - lo) * (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn problems(count: usize) -> Vec<Problem> {
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    (0..count)
        .map(|i| {
            let dofs = 1 + i % 7;
            let stop = i % 4 == 3;
            let mut limits = Limits {
                dim: dofs,
                velocity: [0.0; MAX_JOINTS],
                acceleration: [0.0; MAX_JOINTS],
                jerk: [0.0; MAX_JOINTS],
            };
            let (mut from, mut to) = (State::ZERO, State::ZERO);
            for a in 0..dofs {
                let (v, acc, j) = (
                    rng.uniform(0.2, 3.0),
                    rng.uniform(0.5, 10.0),
                    rng.uniform(2.0, 100.0),
                );
                limits.velocity[a] = v;
                limits.acceleration[a] = acc;
                limits.jerk[a] = j;
                from.p[a] = rng.uniform(-2.0, 2.0);
                from.v[a] = rng.uniform(-0.9, 0.9) * v;
                from.a[a] = rng.uniform(-0.9, 0.9) * acc;
                to.p[a] = rng.uniform(-2.0, 2.0);
                // Half the moves arrive moving (the approach to a trajectory, a servo
                // target with a velocity), within what Ruckig accepts as a target.
                if i % 2 == 0 && !stop {
                    to.a[a] = rng.uniform(-0.5, 0.5) * acc.min((j * v).sqrt());
                    let decay = to.a[a] * to.a[a] / (2.0 * j);
                    to.v[a] = rng.uniform(-0.5, 0.5) * (v - decay);
                }
            }
            Problem {
                dofs,
                stop,
                from,
                to,
                limits,
            }
        })
        .collect()
}

#[test]
fn durations_equal_the_official_ruckig() {
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tools/peers/ruckig_durations.py");
    let has_ruckig = Command::new("python3")
        .args(["-c", "import ruckig"])
        .status()
        .is_ok_and(|s| s.success());
    if !nerve_testkit::precondition(has_ruckig, "python3 with ruckig 0.19.4 (tools/setup.sh)") {
        return;
    }
    let problems = problems(2000);
    let mut child = Command::new("python3")
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    {
        let mut stdin = child.stdin.take().unwrap();
        for p in &problems {
            writeln!(stdin, "{}", p.line()).unwrap();
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let reference: Vec<String> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect();
    assert_eq!(reference.len(), problems.len());
    let mut worst = 0.0f64;
    let (mut moving_targets, mut stops) = (0, 0);
    for (i, (p, line)) in problems.iter().zip(&reference).enumerate() {
        let official: f64 = line
            .parse()
            .unwrap_or_else(|_| panic!("problem {i}: ruckig found no motion: {line}"));
        let mut planner = Planner::new(p.dofs, 1000.0);
        let ours = if p.stop {
            stops += 1;
            planner.plan_stop(&p.from, &p.limits)
        } else {
            moving_targets += usize::from(p.to.v[..p.dofs].iter().any(|v| *v != 0.0));
            planner.plan_to(&p.from, &p.to, &p.limits)
        }
        .unwrap_or_else(|_| panic!("problem {i}: nerve's planner found no motion: {}", p.line()));
        let diff = (ours - official).abs();
        worst = worst.max(diff);
        assert!(
            diff < 1e-9,
            "problem {i}: {ours} s against ruckig's {official} s\n{}",
            p.line()
        );
    }
    assert!(
        moving_targets > 400 && stops > 400,
        "{moving_targets} {stops}"
    );
    eprintln!("2000 problems, largest difference {worst:e} s");
}

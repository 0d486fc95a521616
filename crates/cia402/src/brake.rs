//! The brake check at the end of a run.
//!
//! Once the drives are disabled, nothing but a holding brake holds a joint against gravity.
//! The plant adapter goes on cycling for `plant.cia402.brake_check_ms` after the disable,
//! and this watch takes every joint's measured position each cycle it answered: a joint
//! the cell says is held by a brake (`holding_brake = true`) that moves more than
//! `brake_slip_rad` from where it stood when the watch began did not hold, and the run's
//! end fails naming it; one the cell gives no brake that moves is reported (nothing holds
//! it once the run ends, which on an arm under gravity means it falls).

use nerve_plant::BrakeCheck;

/// The watch over every joint; see the module documentation. Allocates only in `new`.
#[derive(Debug, Clone)]
pub struct BrakeWatch {
    brakes: Vec<bool>,
    slip_rad: f64,
    from: Vec<Option<f64>>,
    moved: Vec<Option<f64>>,
}

impl BrakeWatch {
    /// `brakes[j]`: the cell says joint j has a holding brake.
    pub fn new(brakes: Vec<bool>, slip_rad: f64) -> Self {
        let n = brakes.len();
        Self {
            brakes,
            slip_rad,
            from: vec![None; n],
            moved: vec![None; n],
        }
    }

    /// Joint `j` measured at `q` (rad) this cycle; a non-finite angle is not taken.
    pub fn observe(&mut self, j: usize, q: f64) {
        if !q.is_finite() || j >= self.from.len() {
            return;
        }
        let from = *self.from[j].get_or_insert(q);
        let moved = (q - from).abs();
        self.moved[j] = Some(self.moved[j].map_or(moved, |m| m.max(moved)));
    }

    pub fn checks(&self) -> Vec<BrakeCheck> {
        self.brakes
            .iter()
            .zip(&self.moved)
            .map(|(&holding_brake, &moved_rad)| BrakeCheck {
                holding_brake,
                moved_rad,
                moved_beyond_slip: moved_rad.is_some_and(|m| m > self.slip_rad),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_braked_joint_that_moves_beyond_the_slip_fails_and_one_without_is_only_reported() {
        let mut w = BrakeWatch::new(vec![true, true, false, true], 1e-3);
        for k in 0..10 {
            let k = f64::from(k);
            w.observe(0, 0.5 + 1e-5 * k); // held: 9e-5 rad
            w.observe(1, -0.2 - 2e-4 * k); // slips: 1.8e-3 rad
            w.observe(2, 1.0 + 0.01 * k * k); // no brake: falls
            w.observe(3, f64::NAN); // never measured
        }
        let c = w.checks();
        assert!(!c[0].failed() && c[0].moved_rad.unwrap() < 1e-4);
        assert!(c[1].failed() && (c[1].moved_rad.unwrap() - 1.8e-3).abs() < 1e-12);
        assert!(!c[2].failed() && c[2].moved_beyond_slip);
        assert_eq!(c[3].moved_rad, None);
        assert!(!c[3].failed());
    }

    #[test]
    fn the_largest_excursion_counts_even_if_the_joint_swings_back() {
        let mut w = BrakeWatch::new(vec![true], 1e-3);
        for q in [0.0, 0.002, 0.0] {
            w.observe(0, q);
        }
        assert!(w.checks()[0].failed());
    }
}

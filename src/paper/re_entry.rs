//! Re-entry on the trajectory after a gap: what the controller does when it answers again after
//! ticks it did not answer (frozen, late, restarted from a checkpoint). Not in the paper, whose
//! loop has no gap: there this never acts, and the experiment's numbers are the paper's.
//!
//! Over the gap the plant held, then braked (or applied a standby's command), while the
//! reference went on: e_k at the first answered tick is the lag the gap left, and the law of
//! eq (35), asked to remove it at the rate of the poles of eq (36), commands many times the
//! run's speeds (12-45 m/s after a 0.3-1 s freeze of the paper's scenario). A machine tool does
//! not jump back onto its path after a feed hold either. So the law's feedback acts on
//! e_k − ρ_k e_0: e_0 is the error at the first answered tick, ρ_k falls linearly from 1 to 0
//! over `controller.re_entry.ramp_s`. The loop starts from where the robot is, and the lag is
//! taken back over the ramp instead of in a few ticks. The terms the law cancels (eq 33, the
//! networks' estimates) are taken at the true e_k, and the estimator learns from the true e_k:
//! only the feedback is eased.

use nalgebra::Vector3;

use crate::paper::flags;

/// The ramp under way: the error it started from and its first tick.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    start_tick: u64,
    e0: Vector3<f64>,
}

/// The controller's re-entry: off between gaps, a ramp after one.
#[derive(Debug, Clone, PartialEq)]
pub struct ReEntry {
    /// Ticks of a ramp (0: re-entry off, the law's feedback on e_k at once).
    ramp_ticks: u64,
    ramp: Option<Ramp>,
}

impl ReEntry {
    /// A re-entry whose ramps last `ramp_s` at the period `period_s` (0: off).
    pub fn new(ramp_s: f64, period_s: f64) -> Self {
        ReEntry {
            ramp_ticks: (ramp_s / period_s).round() as u64,
            ramp: None,
        }
    }

    /// The error the law's feedback acts on at tick `tick` with tracking error `e`, and the
    /// flag ([`flags::RE_ENTERING`] while a ramp is under way). `gap`: the controller did not
    /// answer the tick before this one (it answered an earlier one): a ramp starts here.
    pub fn feedback_error(
        &mut self,
        tick: u64,
        e: &Vector3<f64>,
        gap: bool,
    ) -> (Vector3<f64>, u32) {
        if gap && self.ramp_ticks > 0 {
            self.ramp = Some(Ramp {
                start_tick: tick,
                e0: *e,
            });
        }
        let Some(ramp) = self.ramp else {
            return (*e, 0);
        };
        let elapsed = tick.saturating_sub(ramp.start_tick);
        if elapsed >= self.ramp_ticks {
            self.ramp = None;
            return (*e, 0);
        }
        let rho = 1.0 - elapsed as f64 / self.ramp_ticks as f64;
        (e - ramp.e0 * rho, flags::RE_ENTERING)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_a_gap_the_feedback_is_the_error_itself() {
        let mut re_entry = ReEntry::new(2.0, 0.01);
        let e = Vector3::new(0.1, -0.2, 0.3);
        for tick in 0..500 {
            assert_eq!(re_entry.feedback_error(tick, &e, false), (e, 0));
        }
    }

    #[test]
    fn after_a_gap_the_lag_is_taken_back_linearly_over_the_ramp() {
        let mut re_entry = ReEntry::new(1.0, 0.01);
        let e0 = Vector3::new(1.0, -2.0, 0.5);
        // The first answered tick: the loop starts from where the robot is.
        assert_eq!(
            re_entry.feedback_error(400, &e0, true),
            (Vector3::zeros(), flags::RE_ENTERING)
        );
        // Halfway, with the error still e0: half of it is acted on.
        let (half, flag) = re_entry.feedback_error(450, &e0, false);
        assert!((half - e0 * 0.5).norm() < 1e-12, "{half}");
        assert_eq!(flag, flags::RE_ENTERING);
        // A new error is acted on beyond what is left of e0.
        let e = Vector3::new(0.2, 0.0, 0.0);
        let (eased, _) = re_entry.feedback_error(475, &e, false);
        assert!((eased - (e - e0 * 0.25)).norm() < 1e-12, "{eased}");
        // After the ramp, the error itself, unflagged.
        assert_eq!(re_entry.feedback_error(500, &e, false), (e, 0));
        assert_eq!(re_entry.feedback_error(501, &e, false), (e, 0));
    }

    #[test]
    fn a_gap_during_a_ramp_starts_it_again_and_a_ramp_of_zero_is_off() {
        let mut re_entry = ReEntry::new(1.0, 0.01);
        let e0 = Vector3::new(1.0, 0.0, 0.0);
        re_entry.feedback_error(100, &e0, true);
        let e1 = Vector3::new(0.0, 3.0, 0.0);
        assert_eq!(
            re_entry.feedback_error(150, &e1, true),
            (Vector3::zeros(), flags::RE_ENTERING)
        );
        let mut off = ReEntry::new(0.0, 0.01);
        assert_eq!(off.feedback_error(100, &e0, true), (e0, 0));
    }
}

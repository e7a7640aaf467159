//! The controller's input discipline: pair pose k with reference sample k, in tick order, and
//! reject what does not fit (a tick out of order or repeated). Pure logic, no transport.

use crate::samples;

/// Why an input sample was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Its tick is not after the last tick the controller answered (stale, repeated, reordered).
    StaleTick,
}

/// References kept while waiting for their pose (the reference runs one tick ahead).
const REFERENCE_SLOTS: usize = 8;

/// Pairs poses and references by tick.
#[derive(Debug, Clone, Default)]
pub struct TickPairer {
    /// Last tick a pair was produced for.
    answered: Option<u64>,
    pose: Option<samples::Pose>,
    references: [Option<samples::Reference>; REFERENCE_SLOTS],
}

impl TickPairer {
    /// A pairer that continues after `answered` (a restarted controller resuming a run).
    pub fn after(answered: Option<u64>) -> Self {
        TickPairer {
            answered,
            ..Default::default()
        }
    }

    fn is_stale(&self, tick: u64) -> bool {
        self.answered.is_some_and(|done| tick <= done)
    }

    /// Offers a pose; the newest pose wins over an older unanswered one.
    pub fn push_pose(&mut self, pose: samples::Pose) -> Result<(), Rejection> {
        if self.is_stale(pose.tick) || self.pose.is_some_and(|p| pose.tick <= p.tick) {
            return Err(Rejection::StaleTick);
        }
        self.pose = Some(pose);
        Ok(())
    }

    /// Offers a reference sample.
    pub fn push_reference(&mut self, reference: samples::Reference) -> Result<(), Rejection> {
        if self.is_stale(reference.tick) {
            return Err(Rejection::StaleTick);
        }
        let slot = &mut self.references[(reference.tick % REFERENCE_SLOTS as u64) as usize];
        if slot.is_some_and(|r| r.tick >= reference.tick) {
            return Err(Rejection::StaleTick);
        }
        *slot = Some(reference);
        Ok(())
    }

    /// The pose and reference of one tick, once both are there; marks the tick answered.
    pub fn take_pair(&mut self) -> Option<(samples::Pose, samples::Reference)> {
        let pose = self.pose?;
        let slot = &mut self.references[(pose.tick % REFERENCE_SLOTS as u64) as usize];
        let reference = slot.filter(|r| r.tick == pose.tick)?;
        *slot = None;
        self.pose = None;
        self.answered = Some(pose.tick);
        Some((pose, reference))
    }

    pub fn answered(&self) -> Option<u64> {
        self.answered
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(tick: u64) -> samples::Pose {
        samples::Pose {
            tick,
            ..Default::default()
        }
    }

    fn reference(tick: u64) -> samples::Reference {
        samples::Reference {
            tick,
            ..Default::default()
        }
    }

    #[test]
    fn pairs_by_tick_whatever_arrives_first() {
        let mut pairer = TickPairer::default();
        pairer.push_reference(reference(0)).unwrap();
        pairer.push_reference(reference(1)).unwrap();
        pairer.push_pose(pose(0)).unwrap();
        let (p, r) = pairer.take_pair().unwrap();
        assert_eq!((p.tick, r.tick), (0, 0));
        assert!(pairer.take_pair().is_none());
        // Pose first, reference later.
        pairer.push_pose(pose(2)).unwrap();
        assert!(pairer.take_pair().is_none(), "reference 2 is not there yet");
        pairer.push_reference(reference(2)).unwrap();
        assert_eq!(pairer.take_pair().map(|(p, _)| p.tick), Some(2));
    }

    #[test]
    fn stale_and_repeated_ticks_are_rejected() {
        let mut pairer = TickPairer::default();
        pairer.push_reference(reference(5)).unwrap();
        pairer.push_pose(pose(5)).unwrap();
        pairer.take_pair().unwrap();
        assert_eq!(pairer.push_pose(pose(5)), Err(Rejection::StaleTick));
        assert_eq!(pairer.push_pose(pose(3)), Err(Rejection::StaleTick));
        assert_eq!(
            pairer.push_reference(reference(4)),
            Err(Rejection::StaleTick)
        );
        pairer.push_pose(pose(7)).unwrap();
        assert_eq!(
            pairer.push_pose(pose(6)),
            Err(Rejection::StaleTick),
            "older than the waiting pose"
        );
        assert_eq!(pairer.answered(), Some(5));
    }
}

//! The controller's input discipline: pair pose k with reference sample k, in tick order, and
//! reject what does not fit (a tick out of order or repeated, a stamp that cannot be right).
//! Pure logic, no transport: the current time is passed in.

use crate::paper::flags;
use crate::wire::samples;

/// Why an input sample was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Its tick is not after the last tick the controller answered (stale, repeated, reordered).
    StaleTick,
    /// Its `stamp_ns` is 0 (never stamped) or more than [`MAX_STAMP_AHEAD_NS`] in the future.
    BadStamp,
    /// A pose the plant does not trust ([`flags::ODOMETRY_STALE`]): no command is decided on it.
    UntrustedPose,
}

/// How far ahead of the receiver's clock a sample's stamp may be (CLOCK_MONOTONIC is shared by
/// every process of the machine, so a real sample is never ahead; this only absorbs the time
/// between stamping `now` and reading the sample).
pub const MAX_STAMP_AHEAD_NS: u64 = 1_000_000_000;

/// A sample's CLOCK_MONOTONIC stamp is plausible at `now_ns`: not 0 and not in the future.
pub fn check_stamp(stamp_ns: u64, now_ns: u64) -> Result<(), Rejection> {
    if stamp_ns == 0 || stamp_ns > now_ns.saturating_add(MAX_STAMP_AHEAD_NS) {
        Err(Rejection::BadStamp)
    } else {
        Ok(())
    }
}

/// References kept: the reference runs up to `reference.horizon_ticks` ahead, a few more absorb
/// a pose that is late, and those of the ticks a stalled controller missed stay for its
/// catch-up (`controller.catch_up.max_ticks` behind).
const REFERENCE_SLOTS: usize =
    (crate::config::MAX_HORIZON_TICKS + crate::config::MAX_CATCH_UP_TICKS as u64) as usize + 8;

/// Pairs poses and references by tick.
#[derive(Debug, Clone)]
pub struct TickPairer {
    /// Last tick a pair was produced for.
    answered: Option<u64>,
    pose: Option<samples::Pose>,
    /// Reference k in slot k mod [`REFERENCE_SLOTS`], allocated once.
    references: Box<[Option<samples::Reference>]>,
}

impl Default for TickPairer {
    fn default() -> Self {
        TickPairer {
            answered: None,
            pose: None,
            references: vec![None; REFERENCE_SLOTS].into_boxed_slice(),
        }
    }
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

    /// Offers a pose received at `now_ns`: its stamp is checked, then its tick.
    pub fn offer_pose(&mut self, pose: samples::Pose, now_ns: u64) -> Result<(), Rejection> {
        check_stamp(pose.stamp_ns, now_ns)?;
        if pose.flags & flags::ODOMETRY_STALE != 0 {
            return Err(Rejection::UntrustedPose);
        }
        self.push_pose(pose)
    }

    /// Offers a reference sample received at `now_ns`: its stamp is checked, then its tick.
    pub fn offer_reference(
        &mut self,
        reference: samples::Reference,
        now_ns: u64,
    ) -> Result<(), Rejection> {
        check_stamp(reference.stamp_ns, now_ns)?;
        self.push_reference(reference)
    }

    /// Offers a pose; the newest pose wins over an older unanswered one.
    pub fn push_pose(&mut self, pose: samples::Pose) -> Result<(), Rejection> {
        if self.is_stale(pose.tick) || self.pose.is_some_and(|p| pose.tick <= p.tick) {
            return Err(Rejection::StaleTick);
        }
        self.pose = Some(pose);
        Ok(())
    }

    /// Offers a reference sample. The same sample again (a restarted reference process sends
    /// its horizon anew) is taken as it was; a different one for a tick already held is
    /// rejected and the first kept.
    pub fn push_reference(&mut self, reference: samples::Reference) -> Result<(), Rejection> {
        if self.is_stale(reference.tick) {
            return Err(Rejection::StaleTick);
        }
        let slot = &mut self.references[(reference.tick % REFERENCE_SLOTS as u64) as usize];
        if let Some(held) = slot.filter(|r| r.tick >= reference.tick) {
            return match held.tick == reference.tick && held.sample() == reference.sample() {
                true => Ok(()),
                false => Err(Rejection::StaleTick),
            };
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

    /// Undoes [`Self::take_pair`] for a tick not answered after all: its reference is held
    /// again and the last tick answered is `answered` again.
    pub fn pass_over(&mut self, reference: samples::Reference, answered: Option<u64>) {
        self.references[(reference.tick % REFERENCE_SLOTS as u64) as usize] = Some(reference);
        self.answered = answered;
    }

    /// The reference sample of `tick` still held: one ahead of the poses, or one of a tick
    /// that was passed over (its pose superseded by a newer one before it was answered).
    pub fn held_reference(&self, tick: u64) -> Option<samples::Reference> {
        self.references[(tick % REFERENCE_SLOTS as u64) as usize].filter(|r| r.tick == tick)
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

    /// A sample to push: the pose or the reference of a tick.
    enum Push {
        P(u64),
        R(u64),
    }
    use Push::{P, R};

    /// Pushes each of `pushes` in turn, each accepted.
    fn push_all(pairer: &mut TickPairer, pushes: &[Push]) {
        for push in pushes {
            match *push {
                P(tick) => pairer.push_pose(pose(tick)).unwrap(),
                R(tick) => pairer.push_reference(reference(tick)).unwrap(),
            }
        }
    }

    /// A new pairer that has taken `pushes`.
    fn fed(pushes: &[Push]) -> TickPairer {
        let mut pairer = TickPairer::default();
        push_all(&mut pairer, pushes);
        pairer
    }

    #[test]
    fn pairs_by_tick_whatever_arrives_first() {
        let mut pairer = fed(&[R(0), R(1), P(0)]);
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
        let mut pairer = fed(&[R(5), P(5)]);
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

    #[test]
    fn a_repeated_tick_while_waiting_is_rejected_and_the_first_sample_kept() {
        let mut pairer = TickPairer::default();
        let first = samples::Reference {
            tick: 4,
            v: 1.0,
            ..Default::default()
        };
        pairer.push_reference(first).unwrap();
        let again = samples::Reference { v: 2.0, ..first };
        assert_eq!(pairer.push_reference(again), Err(Rejection::StaleTick));
        pairer.push_pose(pose(4)).unwrap();
        assert_eq!(
            pairer.push_pose(pose(4)),
            Err(Rejection::StaleTick),
            "the same pose tick twice"
        );
        let (p, r) = pairer.take_pair().unwrap();
        assert_eq!(
            (p.tick, r.v),
            (4, 1.0),
            "the first reference of tick 4 is used"
        );
    }

    #[test]
    fn a_whole_horizon_of_references_ahead_pairs_tick_by_tick() {
        let horizon = crate::config::MAX_HORIZON_TICKS;
        let mut pairer = TickPairer::default();
        for tick in 0..=horizon {
            pairer.push_reference(reference(tick)).unwrap();
        }
        for tick in 0..=horizon {
            pairer.push_pose(pose(tick)).unwrap();
            assert_eq!(pairer.take_pair().map(|(_, r)| r.tick), Some(tick));
            // The horizon moves on as the ticks are answered.
            pairer
                .push_reference(reference(tick + horizon + 1))
                .unwrap();
        }
    }

    #[test]
    fn the_same_reference_again_is_taken_as_it_was() {
        // A restarted reference process sends its horizon anew.
        let mut pairer = fed(&[R(6), R(6), R(7)]);
        pairer.push_pose(pose(6)).unwrap();
        assert_eq!(pairer.take_pair().map(|(_, r)| r.tick), Some(6));
        assert_eq!(
            pairer.push_reference(reference(6)),
            Err(Rejection::StaleTick)
        );
    }

    #[test]
    fn references_out_of_order_within_the_window_still_pair() {
        let mut pairer = TickPairer::default();
        for tick in [3, 1, 2] {
            pairer.push_reference(reference(tick)).unwrap();
        }
        for tick in 1..=3 {
            pairer.push_pose(pose(tick)).unwrap();
            assert_eq!(
                pairer.take_pair().map(|(p, r)| (p.tick, r.tick)),
                Some((tick, tick))
            );
        }
        assert_eq!(pairer.answered(), Some(3));
    }

    #[test]
    fn a_newer_pose_replaces_an_unanswered_older_one() {
        let mut pairer = fed(&[P(7), P(8), R(7)]);
        assert!(pairer.take_pair().is_none(), "pose 7 was superseded");
        pairer.push_reference(reference(8)).unwrap();
        assert_eq!(pairer.take_pair().map(|(p, _)| p.tick), Some(8));
        assert_eq!(pairer.push_pose(pose(7)), Err(Rejection::StaleTick));
    }

    #[test]
    fn rejected_samples_leave_the_pairing_untouched() {
        let mut pairer = fed(&[R(0), P(0)]);
        pairer.take_pair().unwrap();
        push_all(&mut pairer, &[P(2), R(2)]);
        let before = format!("{pairer:?}");
        for _ in 0..3 {
            assert!(pairer.push_pose(pose(0)).is_err());
            assert!(pairer.push_pose(pose(1)).is_err());
            assert!(pairer.push_pose(pose(2)).is_err());
            assert!(pairer.push_reference(reference(0)).is_err());
            let other = samples::Reference {
                v: 1.0,
                ..reference(2)
            };
            assert!(pairer.push_reference(other).is_err());
        }
        assert_eq!(format!("{pairer:?}"), before);
        assert_eq!(pairer.take_pair().map(|(p, _)| p.tick), Some(2));
    }

    #[test]
    fn stamps_of_zero_or_from_the_future_are_rejected() {
        let now = 50_000_000_000;
        assert_eq!(check_stamp(0, now), Err(Rejection::BadStamp));
        assert_eq!(
            check_stamp(1, now),
            Ok(()),
            "old is fine (stale ticks catch replays)"
        );
        assert_eq!(check_stamp(now, now), Ok(()));
        assert_eq!(check_stamp(now + MAX_STAMP_AHEAD_NS, now), Ok(()));
        assert_eq!(
            check_stamp(now + MAX_STAMP_AHEAD_NS + 1, now),
            Err(Rejection::BadStamp)
        );
        assert_eq!(check_stamp(u64::MAX, now), Err(Rejection::BadStamp));
        assert_eq!(check_stamp(u64::MAX, u64::MAX), Ok(()), "no overflow");
    }

    #[test]
    fn a_pose_the_plant_does_not_trust_is_not_answered_and_its_tick_not_used_up() {
        let now = 10_000_000_000;
        let stale = samples::Pose {
            tick: 3,
            stamp_ns: now - 1,
            flags: flags::ODOMETRY_STALE | flags::COMMAND_HELD,
            ..Default::default()
        };
        let mut pairer = fed(&[R(3), R(4)]);
        assert_eq!(pairer.offer_pose(stale, now), Err(Rejection::UntrustedPose));
        assert!(pairer.take_pair().is_none());
        let trusted = samples::Pose {
            tick: 4,
            flags: flags::COMMAND_HELD,
            ..stale
        };
        pairer.offer_pose(trusted, now).unwrap();
        assert_eq!(pairer.take_pair().map(|(p, _)| p.tick), Some(4));
    }

    #[test]
    fn a_badly_stamped_sample_is_rejected_without_using_up_its_tick() {
        let now = 10_000_000_000;
        let stamped = |tick, stamp_ns| samples::Pose {
            tick,
            stamp_ns,
            ..Default::default()
        };
        let mut pairer = TickPairer::default();
        let good_reference = samples::Reference {
            stamp_ns: now - 5,
            ..reference(0)
        };
        assert_eq!(
            pairer.offer_reference(
                samples::Reference {
                    stamp_ns: 0,
                    ..good_reference
                },
                now
            ),
            Err(Rejection::BadStamp)
        );
        assert_eq!(
            pairer.offer_pose(stamped(0, now + 2 * MAX_STAMP_AHEAD_NS), now),
            Err(Rejection::BadStamp)
        );
        assert_eq!(
            pairer.offer_pose(stamped(0, 0), now),
            Err(Rejection::BadStamp)
        );
        assert!(pairer.take_pair().is_none(), "nothing bad was kept");
        pairer.offer_reference(good_reference, now).unwrap();
        pairer.offer_pose(stamped(0, now - 1), now).unwrap();
        assert_eq!(pairer.take_pair().map(|(p, _)| p.tick), Some(0));
        assert_eq!(
            pairer.offer_pose(stamped(0, now), now),
            Err(Rejection::StaleTick),
            "a good stamp does not excuse a stale tick"
        );
    }
}

//! The controller slot's rule for ROS 2 answers: every tick is asked under its own stamp, and an
//! answer (`geometry_msgs/TwistStamped`) is applied only when it names, in `header.stamp`, the
//! tick the slot is asking now, comes from the node that is the controller, and carries finite
//! numbers. Anything else is refused and counted by why. Pure logic: the caller passes the time.
//!
//! The controller is the first writer whose answer is applied; answers of any other writer are
//! foreign, unless the controller has said nothing for [`REBIND_AFTER_NS`] (a node restarted
//! gets a new writer): then the first good answer of another writer makes it the controller.

use std::collections::VecDeque;

use ros2_client::Gid;

use super::msgs::{Time, TwistStamped};
use super::participant::Received;

/// Ticks whose stamps are remembered, to tell a late or stale answer from one naming no tick.
pub const ASKED_KEPT: usize = 1024;
/// After this long without a word from the controller's writer, another writer may take over.
pub const REBIND_AFTER_NS: u64 = 1_000_000_000;

/// Why an answer was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// It names a tick that is over and had no answer in time (it came after the next tick).
    Late,
    /// It names a tick already answered (a repeat, or an old one).
    Stale,
    /// Its stamp is no tick's this slot asked (of the last [`ASKED_KEPT`]).
    UnknownStamp,
    /// It came from another writer than the controller's.
    Foreign,
    /// Its `v` or `w` is NaN or infinite.
    NonFinite,
    /// It was not a `TwistStamped` (the bytes did not decode).
    Undecodable,
}

impl Refusal {
    pub const ALL: [Refusal; 6] = [
        Refusal::Late,
        Refusal::Stale,
        Refusal::UnknownStamp,
        Refusal::Foreign,
        Refusal::NonFinite,
        Refusal::Undecodable,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Refusal::Late => "late",
            Refusal::Stale => "stale",
            Refusal::UnknownStamp => "unknown stamp",
            Refusal::Foreign => "foreign",
            Refusal::NonFinite => "non-finite",
            Refusal::Undecodable => "undecodable",
        }
    }
}

/// An answer applied to its tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    pub tick: u64,
    pub v: f64,
    pub w: f64,
}

/// A tick asked, and whether it was answered.
#[derive(Debug, Clone, Copy)]
struct Asked {
    tick: u64,
    stamp: Time,
    answered: bool,
    /// The slot stopped waiting for it (the next pose came, or the run ended).
    closed: bool,
}

/// The one writer a slot takes from: the first whose message it used; any other is foreign
/// until that one has been silent for [`REBIND_AFTER_NS`].
#[derive(Debug, Default, Clone, Copy)]
pub struct WriterBinding {
    bound: Option<Gid>,
    /// When the bound writer was last heard.
    heard_ns: u64,
}

impl WriterBinding {
    /// Whether a message of `writer` at `now_ns` may be used (it is the bound writer's, or the
    /// bound writer has been silent long enough, or none is bound yet).
    pub fn admits(&mut self, writer: Gid, now_ns: u64) -> bool {
        if self.bound.is_none_or(|bound| bound == writer) {
            self.heard_ns = now_ns;
            return true;
        }
        now_ns.saturating_sub(self.heard_ns) >= REBIND_AFTER_NS
    }

    /// `writer`'s message was used at `now_ns`: it is the bound writer from now on.
    pub fn bind(&mut self, writer: Gid, now_ns: u64) {
        self.bound = Some(writer);
        self.heard_ns = now_ns;
    }
}

/// The ticks asked, the controller's writer, and the count of every refusal.
#[derive(Debug, Default)]
pub struct AnswerDesk {
    /// Newest last; the newest is the open question.
    asked: VecDeque<Asked>,
    controller: WriterBinding,
    refused: [u64; Refusal::ALL.len()],
    /// Ticks asked that had no answer when the next one was asked.
    missing: u64,
    applied: u64,
}

impl AnswerDesk {
    /// Asks tick `tick` under `stamp`: the tick asked before is over.
    pub fn ask(&mut self, tick: u64, stamp: Time) {
        self.close();
        if self.asked.len() == ASKED_KEPT {
            self.asked.pop_front();
        }
        self.asked.push_back(Asked {
            tick,
            stamp,
            answered: false,
            closed: false,
        });
    }

    /// The slot stops waiting for the tick asked last (the next pose came, or the run ended):
    /// unanswered, it counts as missing, and an answer to it from now on is late.
    pub fn close(&mut self) {
        if let Some(open) = self.asked.back_mut()
            && !open.answered
            && !open.closed
        {
            self.missing += 1;
            open.closed = true;
        }
    }

    /// What to do with what came at `now_ns`: the answer to apply, or why not (counted).
    pub fn screen(
        &mut self,
        received: Received<TwistStamped>,
        now_ns: u64,
    ) -> Result<Answer, Refusal> {
        let outcome = self.judge(received, now_ns);
        match outcome {
            Ok(_) => self.applied += 1,
            Err(refusal) => self.refused[refusal as usize] += 1,
        }
        outcome
    }

    fn judge(&mut self, received: Received<TwistStamped>, now_ns: u64) -> Result<Answer, Refusal> {
        let (message, writer) = match received {
            Received::Message(message, writer) => (message, writer),
            Received::Undecodable(_) => return Err(Refusal::Undecodable),
        };
        if !self.controller.admits(writer, now_ns) {
            return Err(Refusal::Foreign);
        }
        let stamp = message.header.stamp;
        let (index, asked) = self
            .asked
            .iter()
            .enumerate()
            .rev()
            .find(|(_, a)| a.stamp == stamp)
            .ok_or(Refusal::UnknownStamp)?;
        match (asked.answered, asked.closed) {
            (true, _) => return Err(Refusal::Stale),
            (false, true) => return Err(Refusal::Late),
            (false, false) => {}
        }
        let (v, w) = (message.twist.linear.x, message.twist.angular.z);
        if !(v.is_finite() && w.is_finite()) {
            return Err(Refusal::NonFinite);
        }
        let tick = asked.tick;
        self.asked[index].answered = true;
        self.controller.bind(writer, now_ns);
        Ok(Answer { tick, v, w })
    }

    /// Answers refused for `refusal` so far.
    pub fn refused(&self, refusal: Refusal) -> u64 {
        self.refused[refusal as usize]
    }

    pub fn refused_total(&self) -> u64 {
        self.refused.iter().sum()
    }

    pub fn missing(&self) -> u64 {
        self.missing
    }

    pub fn applied(&self) -> u64 {
        self.applied
    }

    /// "1500 applied; refused: 0 late, 0 stale, ...; 0 ticks unanswered".
    pub fn describe(&self) -> String {
        let refused: Vec<String> = Refusal::ALL
            .iter()
            .map(|&r| format!("{} {}", self.refused(r), r.name()))
            .collect();
        format!(
            "{} applied; refused: {}; {} ticks unanswered",
            self.applied,
            refused.join(", "),
            self.missing
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::ros2::msgs::{Header, Twist};

    fn stamp(tick: u64) -> Time {
        Time::from_ns(1_000_000_000 + tick * 10_000_000)
    }

    fn gid(n: u8) -> Gid {
        let mut bytes = [0u8; 16];
        bytes[0] = n;
        Gid::from(bytes)
    }

    fn answer(stamp: Time, v: f64, writer: Gid) -> Received<TwistStamped> {
        Received::Message(
            TwistStamped {
                header: Header {
                    stamp,
                    frame_id: "base_link".into(),
                },
                twist: Twist::unicycle(v, 0.25),
            },
            writer,
        )
    }

    #[test]
    fn the_open_tick_is_answered_once_and_everything_else_refused_by_why() {
        let mut desk = AnswerDesk::default();
        let (controller, rogue) = (gid(1), gid(2));
        desk.ask(0, stamp(0));
        assert_eq!(
            desk.screen(answer(stamp(0), 0.5, controller), 10),
            Ok(Answer {
                tick: 0,
                v: 0.5,
                w: 0.25
            })
        );
        assert_eq!(
            desk.screen(answer(stamp(0), 0.6, controller), 11),
            Err(Refusal::Stale),
            "a repeat"
        );
        desk.ask(1, stamp(1));
        // Another writer, however right its stamp: the controller is the first one applied.
        assert_eq!(
            desk.screen(answer(stamp(1), 9.0, rogue), 12),
            Err(Refusal::Foreign)
        );
        assert_eq!(
            desk.screen(answer(Time::from_ns(7), 0.5, controller), 13),
            Err(Refusal::UnknownStamp)
        );
        assert_eq!(
            desk.screen(answer(stamp(1), f64::NAN, controller), 14),
            Err(Refusal::NonFinite)
        );
        assert_eq!(
            desk.screen(Received::Undecodable("3 bytes".into()), 15),
            Err(Refusal::Undecodable)
        );
        // Tick 1 unanswered, tick 2 asked: an answer to 1 now is late.
        desk.ask(2, stamp(2));
        assert_eq!(
            desk.screen(answer(stamp(1), 0.5, controller), 16),
            Err(Refusal::Late)
        );
        assert_eq!(
            desk.screen(answer(stamp(0), 0.5, controller), 17),
            Err(Refusal::Stale)
        );
        assert_eq!(
            desk.screen(answer(stamp(2), 0.4, controller), 18)
                .map(|a| a.tick),
            Ok(2)
        );
        desk.ask(3, stamp(3));
        desk.close();
        assert_eq!((desk.applied(), desk.missing()), (2, 2));
        assert_eq!(desk.refused_total(), 7);
        assert_eq!(
            desk.describe(),
            "2 applied; refused: 1 late, 2 stale, 1 unknown stamp, 1 foreign, 1 non-finite, \
             1 undecodable; 2 ticks unanswered"
        );
    }

    #[test]
    fn another_writer_takes_over_only_once_the_controller_has_been_silent() {
        let mut desk = AnswerDesk::default();
        let (first, restarted) = (gid(1), gid(3));
        desk.ask(0, stamp(0));
        desk.screen(answer(stamp(0), 0.5, first), 0).unwrap();
        desk.ask(1, stamp(1));
        let soon = REBIND_AFTER_NS - 1;
        assert_eq!(
            desk.screen(answer(stamp(1), 0.5, restarted), soon),
            Err(Refusal::Foreign)
        );
        assert_eq!(
            desk.screen(answer(stamp(1), 0.5, restarted), REBIND_AFTER_NS)
                .map(|a| a.tick),
            Ok(1)
        );
        desk.ask(2, stamp(2));
        assert_eq!(
            desk.screen(answer(stamp(2), 0.5, first), REBIND_AFTER_NS + 1),
            Err(Refusal::Foreign),
            "the old writer is the foreign one now"
        );
    }

    #[test]
    fn only_the_last_asked_ticks_are_remembered() {
        let mut desk = AnswerDesk::default();
        let controller = gid(1);
        for tick in 0..(ASKED_KEPT as u64 + 5) {
            desk.ask(tick, stamp(tick));
        }
        assert_eq!(
            desk.screen(answer(stamp(0), 0.5, controller), 1),
            Err(Refusal::UnknownStamp)
        );
        assert_eq!(
            desk.screen(answer(stamp(10), 0.5, controller), 1),
            Err(Refusal::Late)
        );
        assert_eq!(desk.missing(), ASKED_KEPT as u64 + 4);
    }
}

//! The fixed-layout payloads the processes exchange over iceoryx2 shared memory, defined once.
//! Every sample carries its tick and a CLOCK_MONOTONIC stamp taken just before sending.
//! Layouts are pinned by a test: a change must be deliberate (and bump the type name's version).
//! All fields are 8-byte values or explicit padding, so no byte of a sample is uninitialised.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;

use crate::paper::reference::ReferenceSample;
use crate::paper::robot;

/// Plant -> everyone: the robot's pose q_k at the start of tick k.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("neuroadaptive.Pose.v1")]
#[repr(C)]
pub struct Pose {
    pub tick: u64,
    pub stamp_ns: u64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Round trip of the previous tick: command k−1 received at the plant minus pose k−1's stamp
    /// (0 when that command did not arrive in time).
    pub command_latency_ns: u64,
    /// Deadline misses so far in this run.
    pub deadline_misses: u64,
    /// Plant bits of [`crate::paper::flags`] for this tick.
    pub flags: u32,
    pub _pad: u32,
}

/// Reference -> controller, logger, monitors: reference sample k, published one tick ahead.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("neuroadaptive.Reference.v1")]
#[repr(C)]
pub struct Reference {
    pub tick: u64,
    pub stamp_ns: u64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub w: f64,
}

/// Controller -> plant: the command u_k for the interval [k, k+1). Exactly one publisher.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("neuroadaptive.Command.v1")]
#[repr(C)]
pub struct Command {
    pub tick: u64,
    pub stamp_ns: u64,
    pub v: f64,
    pub w: f64,
    /// Controller bits of [`crate::paper::flags`] (DIVERGED tells the plant to end the run).
    pub flags: u32,
    pub _pad: u32,
}

/// Controller -> logger, monitors: what the controller computed on tick k.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("neuroadaptive.Status.v2")]
#[repr(C)]
pub struct Status {
    pub tick: u64,
    pub stamp_ns: u64,
    /// Stamp of the pose this tick answered.
    pub pose_stamp_ns: u64,
    pub e: [f64; 3],
    pub v: f64,
    pub w: f64,
    pub p_mean_diag: f64,
    pub weight_min: f64,
    pub weight_max: f64,
    /// The three weights of Figure 1 (d), see `AdaptiveController::tracked_weights`.
    pub tracked_weights: [f64; 3],
    /// Time from having both inputs to the command being ready (EKF update, networks, law).
    pub compute_ns: u64,
    /// Time of this tick's deferred work (the pass over P), done after its command went out and
    /// before this status.
    pub deferred_ns: u64,
    /// Inputs rejected so far (non-finite, out of order, repeated).
    pub rejected_inputs: u64,
    pub flags: u32,
    pub _pad: u32,
    /// [T̂_v/T, T̂_w/T] after this tick's update, before the clamp (NaN: nominal controller).
    /// Added in v2, at the end: the v1 fields keep their offsets.
    pub t_hat_over_t: [f64; 2],
}

/// Plant -> logger, monitors: the command the plant actually applied over [k, k+1), known once
/// tick k's deadline has passed (or, in lockstep, its command has arrived). It is command k when
/// that arrived in time, otherwise the one held or the braking step (flags say which).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("neuroadaptive.Applied.v1")]
#[repr(C)]
pub struct Applied {
    pub tick: u64,
    pub stamp_ns: u64,
    pub v: f64,
    pub w: f64,
    /// Plant bits of [`crate::paper::flags`] for this interval: `COMMAND_LATE`, with
    /// `COMMAND_HELD` or `BRAKING` saying what was applied instead.
    pub flags: u32,
    pub _pad: u32,
}

/// Plant -> everyone: where the run is. Published on start, at the end, and once a second.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("neuroadaptive.RunState.v1")]
#[repr(C)]
pub struct RunState {
    pub stamp_ns: u64,
    /// Last tick whose pose was published.
    pub last_tick: u64,
    pub ticks_planned: u64,
    pub deadline_misses: u64,
    /// One of the `RUN_*` constants.
    pub state: u32,
    pub _pad: u32,
}

/// Controller -> supervisor (and a restarted controller): the header of an estimator checkpoint,
/// whose payload is a slice of f64: the weights, then P's upper triangle row by row.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("neuroadaptive.CheckpointHeader.v1")]
#[repr(C)]
pub struct CheckpointHeader {
    /// The state is the one after this tick's update.
    pub tick: u64,
    pub stamp_ns: u64,
    /// The command sent on that tick (held again by a restarted controller until it computes one).
    pub v: f64,
    pub w: f64,
}

/// Logger -> plant (lockstep): the newest tick whose samples the logger has taken in, so that a
/// plant running as fast as it can never outruns the logger's buffers.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("neuroadaptive.LoggerProgress.v1")]
#[repr(C)]
pub struct LoggerProgress {
    pub tick: u64,
    pub stamp_ns: u64,
}

pub const RUN_RUNNING: u32 = 1;
/// Every planned tick ran.
pub const RUN_FINISHED: u32 = 2;
/// The controller reported divergence; the run stopped there.
pub const RUN_DIVERGED: u32 = 3;
/// Stopped by a signal (Ctrl-C, SIGTERM) before the end.
pub const RUN_INTERRUPTED: u32 = 4;
/// The plant gave up (lockstep: no command within the timeout).
pub const RUN_FAILED: u32 = 5;

/// Name of a `RUN_*` state, for summaries and messages.
pub fn run_state_name(state: u32) -> &'static str {
    match state {
        RUN_RUNNING => "running",
        RUN_FINISHED => "finished",
        RUN_DIVERGED => "diverged",
        RUN_INTERRUPTED => "interrupted",
        RUN_FAILED => "failed",
        _ => "unknown",
    }
}

impl Pose {
    pub fn pose(&self) -> robot::Pose {
        robot::Pose {
            x: self.x,
            y: self.y,
            theta: self.theta,
        }
    }
}

impl Reference {
    pub fn from_sample(sample: &ReferenceSample, stamp_ns: u64) -> Self {
        Reference {
            tick: sample.tick,
            stamp_ns,
            x: sample.pose.x,
            y: sample.pose.y,
            theta: sample.pose.theta,
            v: sample.v,
            w: sample.w,
        }
    }

    pub fn sample(&self) -> ReferenceSample {
        ReferenceSample {
            tick: self.tick,
            pose: robot::Pose {
                x: self.x,
                y: self.y,
                theta: self.theta,
            },
            v: self.v,
            w: self.w,
        }
    }
}

impl Command {
    pub fn command(&self) -> robot::Command {
        robot::Command {
            v: self.v,
            w: self.w,
        }
    }
}

impl Applied {
    pub fn command(&self) -> robot::Command {
        robot::Command {
            v: self.v,
            w: self.w,
        }
    }
}

/// The type name a sample carries (`neuroadaptive.Pose.v1`, ...): its iceoryx2 type name, the
/// schema of its MCAP channel and of its Zenoh key (docs/protocol.md).
pub fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: only reads the name. The trait's safety contract is on implementing it (a uniform
    // layout), which the derives above do.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// A sample as the bytes of its fixed layout (native byte order), as remote readers get it.
pub fn to_bytes<T: Pod>(sample: &T) -> &[u8] {
    bytemuck::bytes_of(sample)
}

/// A sample back from the bytes of its layout; None when there are not exactly that many.
/// Every bit pattern is a valid sample (integers and floats only), so no other check is needed.
pub fn from_bytes<T: Pod>(bytes: &[u8]) -> Option<T> {
    bytemuck::try_pod_read_unaligned(bytes).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn samples_round_trip_through_their_bytes() {
        let pose = Pose {
            tick: 7,
            stamp_ns: 123,
            x: -0.5,
            theta: f64::NAN,
            flags: 3,
            ..Pose::default()
        };
        let bytes = to_bytes(&pose);
        assert_eq!(bytes.len(), 64);
        assert_eq!(&bytes[..8], 7u64.to_ne_bytes());
        let back: Pose = from_bytes(bytes).unwrap();
        assert_eq!((back.tick, back.x, back.flags), (7, -0.5, 3));
        assert!(back.theta.is_nan());
        // A byte short or long is not a pose; an unaligned copy still is.
        assert!(from_bytes::<Pose>(&bytes[1..]).is_none());
        assert!(from_bytes::<Pose>(&[bytes, &[0]].concat()).is_none());
        let shifted = [&[0u8][..], bytes].concat();
        assert_eq!(from_bytes::<Pose>(&shifted[1..]).unwrap().tick, 7);
        assert_eq!(type_name::<Status>(), "neuroadaptive.Status.v2");
    }

    #[test]
    fn layouts_are_pinned() {
        assert_eq!(size_of::<Pose>(), 64);
        assert_eq!(
            [
                offset_of!(Pose, tick),
                offset_of!(Pose, stamp_ns),
                offset_of!(Pose, x),
                offset_of!(Pose, theta)
            ],
            [0, 8, 16, 32]
        );
        assert_eq!(
            [
                offset_of!(Pose, command_latency_ns),
                offset_of!(Pose, deadline_misses),
                offset_of!(Pose, flags)
            ],
            [40, 48, 56]
        );
        assert_eq!(size_of::<Reference>(), 56);
        assert_eq!(
            [
                offset_of!(Reference, x),
                offset_of!(Reference, v),
                offset_of!(Reference, w)
            ],
            [16, 40, 48]
        );
        assert_eq!(size_of::<Command>(), 40);
        assert_eq!(
            [
                offset_of!(Command, v),
                offset_of!(Command, w),
                offset_of!(Command, flags)
            ],
            [16, 24, 32]
        );
        assert_eq!(size_of::<Status>(), 160);
        assert_eq!(
            [
                offset_of!(Status, pose_stamp_ns),
                offset_of!(Status, e),
                offset_of!(Status, v),
                offset_of!(Status, p_mean_diag),
                offset_of!(Status, weight_max),
                offset_of!(Status, tracked_weights),
                offset_of!(Status, compute_ns),
                offset_of!(Status, rejected_inputs),
                offset_of!(Status, flags),
                offset_of!(Status, t_hat_over_t),
            ],
            [16, 24, 48, 64, 80, 88, 112, 128, 136, 144]
        );
        assert_eq!(size_of::<Applied>(), 40);
        assert_eq!(
            [
                offset_of!(Applied, v),
                offset_of!(Applied, w),
                offset_of!(Applied, flags)
            ],
            [16, 24, 32]
        );
        assert_eq!(size_of::<RunState>(), 40);
        assert_eq!(size_of::<CheckpointHeader>(), 32);
        assert_eq!(
            [
                offset_of!(CheckpointHeader, v),
                offset_of!(CheckpointHeader, w)
            ],
            [16, 24]
        );
        assert_eq!(
            [offset_of!(RunState, last_tick), offset_of!(RunState, state)],
            [8, 32]
        );
    }
}

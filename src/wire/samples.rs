//! The fixed-layout payloads the processes exchange over iceoryx2 shared memory, defined once.
//! Every sample carries its tick and a CLOCK_MONOTONIC stamp taken just before sending.
//! Layouts are pinned by docs/protocol.md (tests/protocol_doc.rs): a change must be deliberate
//! (and bump the type name's version). All fields are 8-byte values or explicit padding, so no
//! byte of a sample is uninitialised. Each struct is declared with its field table
//! ([`super::schema`]): a field added here is in the services' layout attribute, the MCAP log
//! and the Zenoh keys at once.

use bytemuck::Pod;
use iceoryx2::prelude::ZeroCopySend;

use super::schema::wire_samples;
use crate::paper::reference::ReferenceSample;
use crate::paper::robot;

wire_samples! {
    /// Plant -> everyone: the robot's pose q_k at the start of tick k.
    #[type_name("neuroadaptive.Pose.v1")]
    #[topic("pose")]
    #[logged("Plant: the robot's pose q_k at the start of tick k \
        (x, y [m], theta [rad]); command_latency_ns is the previous tick's round trip.")]
    pub struct Pose {
        pub tick: u64 as Count "",
        pub stamp_ns: u64 as Stamp "(CLOCK_MONOTONIC ns at sending)",
        pub x: f64 as Number "[m]",
        pub y: f64 as Number "[m]",
        pub theta: f64 as Number "[rad]",
        /// Round trip of the previous tick: command k−1 received at the plant minus pose k−1's
        /// stamp (0 when that command did not arrive in time).
        pub command_latency_ns: u64 as Count "(previous tick's round trip)",
        /// Deadline misses so far in this run.
        pub deadline_misses: u64 as Count "(so far)",
        /// Plant bits of [`crate::paper::flags`] for this tick.
        pub flags: u32 as Count "",
        pub _pad: u32 as Padding "",
    }

    /// Reference -> controller, logger, monitors: reference sample k, published one tick ahead.
    #[type_name("neuroadaptive.Reference.v1")]
    #[topic("reference")]
    #[logged("Reference sample k of the figure of eight, eq (37): \
        pose (x, y [m], theta [rad]) and velocities v [m/s], w [rad/s].")]
    pub struct Reference {
        pub tick: u64 as Count "",
        pub stamp_ns: u64 as Stamp "(CLOCK_MONOTONIC ns at sending)",
        pub x: f64 as Number "[m]",
        pub y: f64 as Number "[m]",
        pub theta: f64 as Number "[rad]",
        pub v: f64 as Number "[m/s]",
        pub w: f64 as Number "[rad/s]",
    }

    /// Controller -> plant: the command u_k for the interval [k, k+1). Exactly one publisher.
    #[type_name("neuroadaptive.Command.v1")]
    #[topic("command")]
    #[logged("Controller: the command u_k = (v [m/s], w [rad/s]) for the interval [k, k+1).")]
    pub struct Command {
        pub tick: u64 as Count "",
        pub stamp_ns: u64 as Stamp "(CLOCK_MONOTONIC ns at sending)",
        pub v: f64 as Number "[m/s]",
        pub w: f64 as Number "[rad/s]",
        /// Controller bits of [`crate::paper::flags`] (DIVERGED tells the plant to end the run).
        pub flags: u32 as Count "(bit 5: diverged, the run stops)",
        pub _pad: u32 as Padding "",
    }

    /// Controller -> logger, monitors: what the controller computed on tick k.
    #[type_name("neuroadaptive.Status.v2")]
    #[topic("status")]
    #[logged("Controller: what it computed on tick k. e1, e2 [m], \
        e3 [rad] (eq 2), the command, mean diag(P) and weight extremes after the EKF update \
        (null for the nominal controller), the three weights of Figure 1 (d), the estimated \
        input gains T̂_v/T and T̂_w/T, timings [ns].")]
    pub struct Status {
        pub tick: u64 as Count "",
        pub stamp_ns: u64 as Stamp "",
        /// Stamp of the pose this tick answered.
        pub pose_stamp_ns: u64 as Stamp "",
        pub e: [f64; 3] as Numbers(&["e1", "e2", "e3"]) "(m, m, rad)",
        pub v: f64 as Number "",
        pub w: f64 as Number "",
        pub p_mean_diag: f64 as Number "",
        pub weight_min: f64 as Number "",
        pub weight_max: f64 as Number "",
        /// The three weights of Figure 1 (d), see `AdaptiveController::tracked_weights`; in the
        /// log under the names of weights.csv's columns (`run_folder::WEIGHTS_HEADER`).
        pub tracked_weights: [f64; 3] as Numbers(&["w_f_1_1", "s_f_1_1", "w_g_11"]) "",
        /// Time from having both inputs to the command being ready (EKF update, networks, law).
        pub compute_ns: u64 as Count "",
        /// Time of this tick's deferred work (the pass over P), done after its command went out
        /// and before this status.
        pub deferred_ns: u64 as Count "",
        /// Inputs rejected so far (non-finite, out of order, repeated).
        pub rejected_inputs: u64 as Count "",
        pub flags: u32 as Count "",
        /// Ticks missed before this one that the controller learnt from before it answered
        /// (`controller.catch_up`; 0 on every tick that follows no gap). Was padding (0).
        pub caught_up_ticks: u32 as Count "",
        /// [T̂_v/T, T̂_w/T] after this tick's update, before the clamp (NaN: nominal
        /// controller). Added in v2, at the end: the v1 fields keep their offsets.
        pub t_hat_over_t: [f64; 2] as Numbers(&["t_hat_v_over_t", "t_hat_w_over_t"]) "",
    }

    /// Plant -> logger, monitors: the command the plant actually applied over [k, k+1), known
    /// once tick k's deadline has passed (or, in lockstep, its command has arrived). It is
    /// command k when that arrived in time, otherwise the one held or the braking step (flags
    /// say which).
    #[type_name("neuroadaptive.Applied.v1")]
    #[topic("applied")]
    #[logged("Plant: the command (v [m/s], w [rad/s]) it actually applied \
        over [k, k+1): u_k when it arrived in time, else the held one or the braking step (flags).")]
    pub struct Applied {
        pub tick: u64 as Count "",
        pub stamp_ns: u64 as Stamp "",
        pub v: f64 as Number "[m/s]",
        pub w: f64 as Number "[rad/s]",
        /// Plant bits of [`crate::paper::flags`] for this interval: `COMMAND_LATE`, with
        /// `COMMAND_HELD` or `BRAKING` saying what was applied instead.
        pub flags: u32 as Count "(bit 9: command late, 7: held, 8: braking)",
        pub _pad: u32 as Padding "",
    }

    /// Plant -> everyone: where the run is. Published on start, at the end, and once a second.
    #[type_name("neuroadaptive.RunState.v1")]
    #[topic("run_state")]
    #[logged("Plant: where the run is (on start, once a second, at the end).")]
    pub struct RunState {
        pub stamp_ns: u64 as Stamp "",
        /// Last tick whose pose was published.
        pub last_tick: u64 as Count "",
        pub ticks_planned: u64 as Count "",
        pub deadline_misses: u64 as Count "",
        /// A [`RunPhase`]'s code.
        pub state: u32 as Named("state_name", run_state_name)
            "(1 running, 2 finished, 3 diverged, 4 interrupted, 5 failed)",
        pub _pad: u32 as Padding "",
    }

    /// Controller -> supervisor (and a restarted controller): the header of an estimator
    /// checkpoint, whose payload is a slice of f64: the weights, then P's upper triangle row by
    /// row.
    #[type_name("neuroadaptive.CheckpointHeader.v1")]
    #[topic("checkpoint")]
    pub struct CheckpointHeader {
        /// The state is the one after this tick's update.
        pub tick: u64 as Count "",
        pub stamp_ns: u64 as Stamp "",
        /// The command sent on that tick (held again by a restarted controller until it
        /// computes one).
        pub v: f64 as Number "",
        pub w: f64 as Number "(the command sent on that tick)",
    }

    /// Logger -> plant (lockstep): the newest tick whose samples the logger has taken in, so
    /// that a plant running as fast as it can never outruns the logger's buffers.
    #[type_name("neuroadaptive.LoggerProgress.v1")]
    #[topic("logger_progress")]
    pub struct LoggerProgress {
        pub tick: u64 as Count "",
        pub stamp_ns: u64 as Stamp "(CLOCK_MONOTONIC ns at sending)",
    }
}

/// The state of a run, as the plant announces it: [`RunState::state`] holds its code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RunPhase {
    Running = 1,
    /// Every planned tick ran.
    Finished = 2,
    /// The controller reported divergence; the run stopped there.
    Diverged = 3,
    /// Stopped by a signal (Ctrl-C, SIGTERM) before the end.
    Interrupted = 4,
    /// The plant gave up (lockstep: no command within the timeout).
    Failed = 5,
}

impl RunPhase {
    pub const ALL: [RunPhase; 5] = [
        RunPhase::Running,
        RunPhase::Finished,
        RunPhase::Diverged,
        RunPhase::Interrupted,
        RunPhase::Failed,
    ];

    /// The code on the wire.
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// The phase of a code; None for a code this version does not know.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|phase| phase.code() == code)
    }

    /// The phase's name in summaries, logs and messages.
    pub const fn name(self) -> &'static str {
        match self {
            RunPhase::Running => "running",
            RunPhase::Finished => "finished",
            RunPhase::Diverged => "diverged",
            RunPhase::Interrupted => "interrupted",
            RunPhase::Failed => "failed",
        }
    }
}

/// Name of a run state's code, for summaries and messages (`unknown` for a code this version
/// does not know).
pub fn run_state_name(state: u32) -> &'static str {
    RunPhase::from_code(state).map_or("unknown", RunPhase::name)
}

impl RunState {
    pub fn phase(&self) -> Option<RunPhase> {
        RunPhase::from_code(self.state)
    }

    /// The run goes on (any other code, a known end or not, means it is over).
    pub fn is_running(&self) -> bool {
        self.phase() == Some(RunPhase::Running)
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
    use crate::wire::schema::{FieldRole, FieldType, WireSample};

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
        assert_eq!(bytes.len(), Pose::SCHEMA.size);
        assert_eq!(bytes.len(), std::mem::size_of::<Pose>());
        assert_eq!(&bytes[..8], 7u64.to_ne_bytes());
        let back: Pose = from_bytes(bytes).unwrap();
        assert_eq!((back.tick, back.x, back.flags), (7, -0.5, 3));
        assert!(back.theta.is_nan());
        // A byte short or long is not a pose; an unaligned copy still is.
        assert!(from_bytes::<Pose>(&bytes[1..]).is_none());
        assert!(from_bytes::<Pose>(&[bytes, &[0]].concat()).is_none());
        let shifted = [&[0u8][..], bytes].concat();
        assert_eq!(from_bytes::<Pose>(&shifted[1..]).unwrap().tick, 7);
    }

    #[test]
    fn every_layout_fits_a_service_attribute() {
        for schema in SCHEMAS {
            let layout = schema.layout();
            assert!(
                layout.len() <= iceoryx2::constants::MAX_ATTRIBUTE_VALUE_LENGTH,
                "{}: {layout}",
                schema.topic
            );
            assert!(layout.starts_with("tick u64") || layout.starts_with("stamp_ns u64"));
        }
    }

    #[test]
    fn the_schema_names_what_iceoryx2_matches_services_by() {
        // SAFETY: only reads the name the derive was given.
        let iceoryx2_name = unsafe { <Status as ZeroCopySend>::type_name() };
        assert_eq!(Status::SCHEMA.type_name, iceoryx2_name);
        assert_eq!(iceoryx2_name, "neuroadaptive.Status.v2");
        assert_eq!(Status::SCHEMA.service, "neuroadaptive/status");
        assert_eq!(
            SCHEMAS.iter().map(|s| s.topic).collect::<Vec<_>>(),
            [
                "pose",
                "reference",
                "command",
                "status",
                "applied",
                "run_state",
                "checkpoint",
                "logger_progress"
            ]
        );
    }

    #[test]
    fn every_field_table_tiles_its_struct() {
        for schema in SCHEMAS {
            let mut end = 0;
            for field in schema.fields {
                assert_eq!(field.offset, end, "{}.{}", schema.type_name, field.name);
                end += field.ty.size();
            }
            assert_eq!(
                end, schema.size,
                "{}: bytes after the last field",
                schema.type_name
            );
        }
        assert_eq!(
            Status::SCHEMA
                .fields
                .iter()
                .find(|f| f.name == "t_hat_over_t")
                .map(|f| (f.offset, f.ty)),
            Some((144, FieldType::F64s(2)))
        );
    }

    #[test]
    fn every_role_fits_its_fields_type() {
        for schema in SCHEMAS {
            for field in schema.fields {
                let fits = match field.role {
                    FieldRole::Count => matches!(field.ty, FieldType::U32 | FieldType::U64),
                    FieldRole::Stamp => field.ty == FieldType::U64 && field.name.ends_with("_ns"),
                    FieldRole::Number => field.ty == FieldType::F64,
                    FieldRole::Numbers(names) => field.ty == FieldType::F64s(names.len()),
                    FieldRole::Named(..) => field.ty == FieldType::U32,
                    FieldRole::Padding => {
                        field.ty == FieldType::U32 && field.name.starts_with("_pad")
                    }
                };
                assert!(
                    fits,
                    "{}.{}: {:?} on {}",
                    schema.type_name, field.name, field.role, field.ty
                );
            }
        }
    }

    #[test]
    fn fields_read_their_values_from_the_sample() {
        let status = Status {
            tick: 9,
            flags: 1 << 5,
            e: [0.5, -1.0, 2.0],
            t_hat_over_t: [1.5, f64::NAN],
            ..Status::default()
        };
        let field = |name| {
            Status::SCHEMA
                .fields
                .iter()
                .find(|f| f.name == name)
                .unwrap()
        };
        assert_eq!(field("tick").integer(&status), Some(9));
        assert_eq!(field("flags").integer(&status), Some(32));
        assert_eq!(field("e").numbers(&status), [0.5, -1.0, 2.0]);
        assert_eq!(field("e").integer(&status), None);
        let t_hat = field("t_hat_over_t").numbers(&status);
        assert!(t_hat[0] == 1.5 && t_hat[1].is_nan());
        assert!(field("tick").numbers(&status).is_empty());
    }

    #[test]
    fn the_layout_attribute_lists_the_fields_with_their_units() {
        assert_eq!(
            Pose::SCHEMA.layout(),
            "tick u64; stamp_ns u64 (CLOCK_MONOTONIC ns at sending); x f64 [m]; y f64 [m]; theta f64 [rad]; command_latency_ns u64 (previous tick's round trip); deadline_misses u64 (so far); flags u32; _pad u32"
        );
        // The status's with its units would not fit the attribute's 256 bytes: without them.
        assert!(
            Status::SCHEMA
                .layout()
                .ends_with("; flags u32; caught_up_ticks u32; t_hat_over_t [f64; 2]")
        );
        assert!(!Status::SCHEMA.layout().contains("(m, m, rad)"));
    }

    #[test]
    fn run_phases_keep_their_wire_codes_and_names() {
        let pinned = [
            (1, "running"),
            (2, "finished"),
            (3, "diverged"),
            (4, "interrupted"),
            (5, "failed"),
        ];
        for (phase, (code, name)) in RunPhase::ALL.into_iter().zip(pinned) {
            assert_eq!((phase.code(), phase.name()), (code, name));
            assert_eq!(RunPhase::from_code(code), Some(phase));
        }
        assert_eq!(run_state_name(9), "unknown");
        let state = |state| RunState {
            state,
            ..Default::default()
        };
        assert!(state(1).is_running());
        assert!(!state(2).is_running() && !state(9).is_running());
    }
}

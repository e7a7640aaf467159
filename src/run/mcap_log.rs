//! `run.mcap`: every sample of a run as an MCAP message, for Foxglove Studio and PlotJuggler.
//!
//! One channel per sample type — `/pose`, `/reference`, `/command`, `/status`, `/run_state`,
//! `/applied` —
//! with JSON messages (`json` message encoding) described by a JSON Schema per channel
//! (`jsonschema` schema encoding, schema named after the iceoryx2 type, e.g.
//! `neuroadaptive.Pose.v1`). A message's fields are the sample's fields in order, without
//! padding; arrays are split into named fields (`e1`, `e2`, `e3`; the tracked weights under
//! the names of `weights.csv`). Non-finite numbers (NaN for the nominal controller's estimator
//! fields) are JSON `null`. Log and publish time of a message are the sample's `stamp_ns`.
//! Every ns stamp is written twice: as the integer `stamp_ns` (exact for Rust, Python, C++;
//! kept for compatibility) and as `stamp: {sec, nsec}`, Foxglove's time type, exact in
//! JavaScript tools too (a JSON number past 2^53 loses its last digits there).
//!
//! [`McapLog`] takes samples one at a time as they arrive (the logger process) and keeps no
//! more than the chunk mcap is filling. [`write_run`] writes an in-process run of `sim`, whose
//! samples it makes from the trace rows; there is no real clock there, so their stamps are the
//! simulated time, `t · 1e9` ns from the start of the run (the file's metadata says so).

use std::collections::BTreeMap;
use std::collections::btree_map::Entry;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use iceoryx2::prelude::ZeroCopySend;
use serde::ser::{Serialize, SerializeMap, Serializer};

use crate::config::Scenario;
use crate::paper::flags;
use crate::run::sim::RunOutcome;
use crate::run::trace::TraceRow;
use crate::wire::samples::{self, Applied, Command, Pose, Reference, RunState, Status};

/// What a message field holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Count(u64),
    Number(f64),
    Text(&'static str),
    /// A CLOCK_MONOTONIC (or simulated) instant in ns, written as Foxglove's time type
    /// `{"sec": u32-range integer, "nsec": 0..1e9}`: both parts stay below 2^53, so JavaScript
    /// tools read it exactly (a bare ns count past 2^53 ≈ 104 days of uptime would be rounded).
    Time(u64),
}

/// Splits a ns instant into Foxglove's `{sec, nsec}`.
pub fn sec_nsec(ns: u64) -> (u64, u64) {
    (ns / 1_000_000_000, ns % 1_000_000_000)
}

/// A sample that can be logged: its channel and its fields, in the order of the struct.
pub trait LogSample: ZeroCopySend + Default {
    const TOPIC: &'static str;
    /// The schema's description (what the sample is, units).
    const DESCRIPTION: &'static str;
    fn stamp_ns(&self) -> u64;
    fn fields(&self) -> Vec<(&'static str, Value)>;
}

impl LogSample for Pose {
    const TOPIC: &'static str = "/pose";
    const DESCRIPTION: &'static str = "Plant: the robot's pose q_k at the start of tick k \
        (x, y [m], theta [rad]); command_latency_ns is the previous tick's round trip.";
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn fields(&self) -> Vec<(&'static str, Value)> {
        use Value::*;
        vec![
            ("tick", Count(self.tick)),
            ("stamp_ns", Count(self.stamp_ns)),
            ("stamp", Time(self.stamp_ns)),
            ("x", Number(self.x)),
            ("y", Number(self.y)),
            ("theta", Number(self.theta)),
            ("command_latency_ns", Count(self.command_latency_ns)),
            ("deadline_misses", Count(self.deadline_misses)),
            ("flags", Count(self.flags.into())),
        ]
    }
}

impl LogSample for Reference {
    const TOPIC: &'static str = "/reference";
    const DESCRIPTION: &'static str = "Reference sample k of the figure of eight, eq (37): \
        pose (x, y [m], theta [rad]) and velocities v [m/s], w [rad/s].";
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn fields(&self) -> Vec<(&'static str, Value)> {
        use Value::*;
        vec![
            ("tick", Count(self.tick)),
            ("stamp_ns", Count(self.stamp_ns)),
            ("stamp", Time(self.stamp_ns)),
            ("x", Number(self.x)),
            ("y", Number(self.y)),
            ("theta", Number(self.theta)),
            ("v", Number(self.v)),
            ("w", Number(self.w)),
        ]
    }
}

impl LogSample for Command {
    const TOPIC: &'static str = "/command";
    const DESCRIPTION: &'static str =
        "Controller: the command u_k = (v [m/s], w [rad/s]) for the interval [k, k+1).";
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn fields(&self) -> Vec<(&'static str, Value)> {
        velocity_fields(self.tick, self.stamp_ns, self.v, self.w, self.flags)
    }
}

/// The fields of a command-like sample (`/command`, `/applied`: the same layout).
fn velocity_fields(
    tick: u64,
    stamp_ns: u64,
    v: f64,
    w: f64,
    flags: u32,
) -> Vec<(&'static str, Value)> {
    use Value::*;
    vec![
        ("tick", Count(tick)),
        ("stamp_ns", Count(stamp_ns)),
        ("stamp", Time(stamp_ns)),
        ("v", Number(v)),
        ("w", Number(w)),
        ("flags", Count(flags.into())),
    ]
}

impl LogSample for Applied {
    const TOPIC: &'static str = "/applied";
    const DESCRIPTION: &'static str = "Plant: the command (v [m/s], w [rad/s]) it actually applied \
        over [k, k+1): u_k when it arrived in time, else the held one or the braking step (flags).";
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn fields(&self) -> Vec<(&'static str, Value)> {
        velocity_fields(self.tick, self.stamp_ns, self.v, self.w, self.flags)
    }
}

impl LogSample for Status {
    const TOPIC: &'static str = "/status";
    const DESCRIPTION: &'static str = "Controller: what it computed on tick k. e1, e2 [m], \
        e3 [rad] (eq 2), the command, mean diag(P) and weight extremes after the EKF update \
        (null for the nominal controller), the three weights of Figure 1 (d), the estimated \
        input gains T̂_v/T and T̂_w/T, timings [ns].";
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn fields(&self) -> Vec<(&'static str, Value)> {
        use Value::*;
        let [w0, w1, w2] = self.tracked_weights;
        let [t_v, t_w] = self.t_hat_over_t;
        vec![
            ("tick", Count(self.tick)),
            ("stamp_ns", Count(self.stamp_ns)),
            ("stamp", Time(self.stamp_ns)),
            ("pose_stamp_ns", Count(self.pose_stamp_ns)),
            ("pose_stamp", Time(self.pose_stamp_ns)),
            ("e1", Number(self.e[0])),
            ("e2", Number(self.e[1])),
            ("e3", Number(self.e[2])),
            ("v", Number(self.v)),
            ("w", Number(self.w)),
            ("p_mean_diag", Number(self.p_mean_diag)),
            ("weight_min", Number(self.weight_min)),
            ("weight_max", Number(self.weight_max)),
            // The names of weights.csv's columns (run_folder::WEIGHTS_HEADER).
            ("w_f_1_1", Number(w0)),
            ("s_f_1_1", Number(w1)),
            ("w_g_11", Number(w2)),
            ("t_hat_v_over_t", Number(t_v)),
            ("t_hat_w_over_t", Number(t_w)),
            ("compute_ns", Count(self.compute_ns)),
            ("deferred_ns", Count(self.deferred_ns)),
            ("rejected_inputs", Count(self.rejected_inputs)),
            ("flags", Count(self.flags.into())),
        ]
    }
}

impl LogSample for RunState {
    const TOPIC: &'static str = "/run_state";
    const DESCRIPTION: &'static str =
        "Plant: where the run is (on start, once a second, at the end).";
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn fields(&self) -> Vec<(&'static str, Value)> {
        use Value::*;
        vec![
            ("stamp_ns", Count(self.stamp_ns)),
            ("stamp", Time(self.stamp_ns)),
            ("last_tick", Count(self.last_tick)),
            ("ticks_planned", Count(self.ticks_planned)),
            ("deadline_misses", Count(self.deadline_misses)),
            ("state", Count(self.state.into())),
            ("state_name", Text(samples::run_state_name(self.state))),
        ]
    }
}

/// The schema name of a sample: its iceoryx2 type name, e.g. `neuroadaptive.Pose.v1`.
fn schema_name<S: LogSample>() -> &'static str {
    samples::type_name::<S>()
}

/// The JSON Schema of `S`'s messages, from the fields of a default sample.
fn schema<S: LogSample>() -> serde_json::Value {
    let fields = S::default().fields();
    let properties: serde_json::Map<String, serde_json::Value> = fields
        .iter()
        .map(|(name, value)| {
            let kind = match value {
                Value::Count(_) => serde_json::json!({ "type": "integer", "minimum": 0 }),
                // Not ["number", "null"]: Foxglove's schema parser takes one type per field.
                Value::Number(_) => serde_json::json!({
                    "type": "number",
                    "description": "null when not a finite number (NaN)"
                }),
                Value::Text(_) => serde_json::json!({ "type": "string" }),
                Value::Time(_) => serde_json::json!({
                    "type": "object",
                    "title": "time",
                    "description": "the ns stamp as Foxglove's time: sec * 1e9 + nsec, exact in JavaScript",
                    "properties": {
                        "sec": { "type": "integer", "minimum": 0 },
                        "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 },
                    },
                    "required": ["sec", "nsec"],
                }),
            };
            (name.to_string(), kind)
        })
        .collect();
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": schema_name::<S>(),
        "description": S::DESCRIPTION,
        "type": "object",
        "properties": properties,
        "required": fields.iter().map(|(name, _)| name).collect::<Vec<_>>(),
    })
}

/// A message body: the fields as one JSON object, in order (non-finite numbers as null).
struct Message<'a>(&'a [(&'static str, Value)]);

impl Serialize for Message<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (name, value) in self.0 {
            match value {
                Value::Count(n) => map.serialize_entry(name, n)?,
                Value::Number(x) => map.serialize_entry(name, x)?,
                Value::Text(s) => map.serialize_entry(name, s)?,
                Value::Time(ns) => {
                    let (sec, nsec) = sec_nsec(*ns);
                    map.serialize_entry(name, &serde_json::json!({ "sec": sec, "nsec": nsec }))?
                }
            }
        }
        map.end()
    }
}

/// Where the stamps of a log come from (written into the file's `run` metadata).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stamps {
    /// CLOCK_MONOTONIC ns of the sending process (the multi-process set).
    Monotonic,
    /// Simulated time of an in-process run, t · 1e9 ns from its start.
    Simulated,
}

/// Uncompressed bytes of one MCAP chunk.
const CHUNK_BYTES: u64 = 256 * 1024;

struct Channel {
    id: u16,
    sequence: u32,
}

/// Streams samples into an MCAP file. Call [`McapLog::finish`] at the end: it writes the
/// summary and footer and reports any error (dropping the log tries the same, silently).
pub struct McapLog {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, Channel>,
    body: Vec<u8>,
}

impl McapLog {
    /// Creates `path` and writes the run's metadata: the scenario as run and the stamp clock.
    pub fn create(path: &Path, scenario: &Scenario, seed: u64, stamps: Stamps) -> io::Result<Self> {
        let file = File::create(path)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
        let options = mcap::WriteOptions::new()
            .library(concat!("neuroadaptive ", env!("CARGO_PKG_VERSION")))
            // Compress in the calling thread: sweeps already run one log per core.
            .compression_threads(0)
            // Memory: 256 KiB chunks (mcap's default is 1 MiB, held uncompressed) and zstd
            // level 1 (a 512 KiB window, not level 3's 2 MiB): about 3 MiB less in the logger.
            .chunk_size(Some(CHUNK_BYTES))
            .compression_level(1);
        let writer = options
            .create(BufWriter::new(file))
            .map_err(|e| in_file(path, e))?;
        let mut log = McapLog {
            path: path.to_path_buf(),
            writer,
            channels: BTreeMap::new(),
            body: Vec::new(),
        };
        let stamps = match stamps {
            Stamps::Monotonic => "CLOCK_MONOTONIC ns of the sending process",
            Stamps::Simulated => {
                "simulated time: t * 1e9 ns from the start of the run (no real clock)"
            }
        };
        let run = [
            ("controller", scenario.controller.kind.as_str().to_string()),
            ("seed", seed.to_string()),
            ("period_s", scenario.timing.period_s.to_string()),
            ("ticks_planned", scenario.ticks().to_string()),
            ("stamps", stamps.to_string()),
        ];
        log.metadata("run", run.into_iter().map(|(k, v)| (k.to_string(), v)))?;
        let scenario_text = scenario.resolved_text(seed).map_err(io::Error::other)?;
        log.metadata("scenario.toml", [("toml".to_string(), scenario_text)])?;
        Ok(log)
    }

    fn metadata(
        &mut self,
        name: &str,
        entries: impl IntoIterator<Item = (String, String)>,
    ) -> io::Result<()> {
        let metadata = mcap::records::Metadata {
            name: name.to_string(),
            metadata: entries.into_iter().collect(),
        };
        self.writer
            .write_metadata(&metadata)
            .map_err(|e| in_file(&self.path, e))
    }

    /// Writes one sample on its channel (the channel and its schema are added on first use).
    pub fn write<S: LogSample>(&mut self, sample: &S) -> io::Result<()> {
        let path = &self.path;
        let channel = match self.channels.entry(S::TOPIC) {
            Entry::Occupied(entry) => entry.into_mut(),
            Entry::Vacant(entry) => {
                let schema = serde_json::to_vec(&schema::<S>()).map_err(io::Error::other)?;
                let schema_id = self
                    .writer
                    .add_schema(schema_name::<S>(), "jsonschema", &schema)
                    .map_err(|e| in_file(path, e))?;
                let id = self
                    .writer
                    .add_channel(schema_id, S::TOPIC, "json", &BTreeMap::new())
                    .map_err(|e| in_file(path, e))?;
                entry.insert(Channel { id, sequence: 0 })
            }
        };
        self.body.clear();
        serde_json::to_writer(&mut self.body, &Message(&sample.fields()))
            .map_err(io::Error::other)?;
        let header = mcap::records::MessageHeader {
            channel_id: channel.id,
            sequence: channel.sequence,
            log_time: sample.stamp_ns(),
            publish_time: sample.stamp_ns(),
        };
        channel.sequence = channel.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, &self.body)
            .map_err(|e| in_file(path, e))
    }

    /// Writes the summary and the footer, and flushes the file.
    pub fn finish(mut self) -> io::Result<()> {
        self.writer.finish().map_err(|e| in_file(&self.path, e))?;
        let path = self.path.clone();
        let mut out = self.writer.into_inner();
        out.flush().map_err(|e| in_file(&path, e))
    }
}

fn in_file(path: &Path, e: impl std::fmt::Display) -> io::Error {
    io::Error::other(format!("{}: {e}", path.display()))
}

/// Bits of [`crate::paper::flags`] the plant sets (the rest are the controller's).
const PLANT_FLAGS: u32 = flags::MODEL_CHANGED;

/// Simulated time of a tick in ns.
fn simulated_stamp(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

/// The samples an in-process tick stands for. `rejected` counts rejected inputs so far. Things
/// an in-process run has no measure of are zero (latency, deadline misses, timings) or NaN
/// (per-tick weight extremes: trace.csv keeps only their largest magnitude).
fn tick_samples(
    row: &TraceRow,
    tracked_weights: [f64; 3],
    rejected: u64,
) -> (Reference, Pose, Status, Command, Applied) {
    let stamp_ns = simulated_stamp(row.t);
    let controller_flags = row.flags & !PLANT_FLAGS;
    let pose = Pose {
        tick: row.tick,
        stamp_ns,
        x: row.pose.x,
        y: row.pose.y,
        theta: row.pose.theta,
        flags: row.flags & PLANT_FLAGS,
        ..Pose::default()
    };
    let status = Status {
        tick: row.tick,
        stamp_ns,
        pose_stamp_ns: stamp_ns,
        e: row.e,
        v: row.command.v,
        w: row.command.w,
        p_mean_diag: row.p_mean_diag,
        weight_min: f64::NAN,
        weight_max: f64::NAN,
        tracked_weights,
        t_hat_over_t: [f64::NAN; 2],
        rejected_inputs: rejected,
        flags: controller_flags,
        ..Status::default()
    };
    let command = Command {
        tick: row.tick,
        stamp_ns,
        v: row.command.v,
        w: row.command.w,
        flags: controller_flags,
        _pad: 0,
    };
    let applied = Applied {
        tick: row.tick,
        stamp_ns,
        v: row.command.v,
        w: row.command.w,
        flags: row.flags & flags::COMMAND_LATE,
        _pad: 0,
    };
    (
        Reference::from_sample(&row.reference, stamp_ns),
        pose,
        status,
        command,
        applied,
    )
}

/// Writes `path` for an in-process run: per tick a reference, pose, status, command and applied sample
/// made from its trace row, a run state at the start and one at the end. Stamps are simulated.
pub fn write_run(path: &Path, scenario: &Scenario, outcome: &RunOutcome) -> io::Result<()> {
    let summary = &outcome.summary;
    let mut log = McapLog::create(path, scenario, summary.seed, Stamps::Simulated)?;
    let ticks_planned = scenario.ticks();
    log.write(&RunState {
        ticks_planned,
        state: samples::RUN_RUNNING,
        ..RunState::default()
    })?;
    let mut rejected = 0;
    for (row, weights) in outcome.rows.iter().zip(&outcome.tracked_weights) {
        rejected += u64::from(row.flags & flags::INPUT_REJECTED != 0);
        let (reference, pose, status, command, applied) = tick_samples(row, *weights, rejected);
        log.write(&reference)?;
        log.write(&pose)?;
        log.write(&status)?;
        log.write(&command)?;
        log.write(&applied)?;
    }
    let last = outcome.rows.last();
    let state = if summary.diverged_at_s.is_some() {
        samples::RUN_DIVERGED
    } else if summary.completed {
        samples::RUN_FINISHED
    } else {
        samples::RUN_INTERRUPTED
    };
    log.write(&RunState {
        stamp_ns: last.map_or(0, |r| simulated_stamp(r.t)),
        last_tick: last.map_or(0, |r| r.tick),
        ticks_planned,
        state,
        ..RunState::default()
    })?;
    log.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_name_every_field_with_its_json_type() {
        let status = schema::<Status>();
        assert_eq!(status["title"], "neuroadaptive.Status.v2");
        assert_eq!(status["properties"]["e1"]["type"], "number");
        assert_eq!(status["properties"]["tick"]["type"], "integer");
        let required = status["required"].as_array().expect("a list");
        assert_eq!(required.len(), Status::default().fields().len());
        assert_eq!(
            schema::<RunState>()["properties"]["state_name"]["type"],
            "string"
        );
    }

    #[test]
    fn messages_keep_field_order_and_write_non_finite_numbers_as_null() {
        let fields = [
            ("tick", Value::Count(3)),
            ("x", Value::Number(0.1)),
            ("p", Value::Number(f64::NAN)),
            ("s", Value::Text("finished")),
            ("t", Value::Time((1 << 53) + 1)),
        ];
        let text = serde_json::to_string(&Message(&fields)).expect("serialises");
        assert_eq!(
            text,
            r#"{"tick":3,"x":0.1,"p":null,"s":"finished","t":{"sec":9007199,"nsec":254740993}}"#
        );
    }

    #[test]
    fn the_plant_flags_go_to_the_pose_and_the_rest_to_the_controller_samples() {
        let row = TraceRow {
            tick: 7,
            t: 0.07,
            pose: Default::default(),
            reference: Default::default(),
            e: [0.0; 3],
            command: Default::default(),
            p_mean_diag: 1.0,
            weight_max_abs: 1.0,
            flags: flags::MODEL_CHANGED | flags::DIVERGED,
        };
        let (reference, pose, status, command, _) = tick_samples(&row, [0.0; 3], 0);
        assert_eq!(pose.flags, flags::MODEL_CHANGED);
        assert_eq!(
            (status.flags, command.flags),
            (flags::DIVERGED, flags::DIVERGED)
        );
        assert_eq!(reference.stamp_ns, 70_000_000);
    }
}

//! `run.mcap`: every sample of a run as an MCAP message, for Foxglove Studio and PlotJuggler.
//!
//! One channel per sample type — `/pose`, `/reference`, `/command`, `/status`, `/run_state`,
//! `/applied` —
//! with JSON messages (`json` message encoding) described by a JSON Schema per channel
//! (`jsonschema` schema encoding, schema named after the iceoryx2 type, e.g.
//! `neuroadaptive.Pose.v1`). Channels, schemas and messages all come from the samples' field
//! tables (`crate::wire::schema`): a message's fields are the sample's fields in order, without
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

use serde::ser::{Serialize, SerializeMap, Serializer};

use crate::config::Scenario;
use crate::paper::flags;
use crate::run::sim::RunOutcome;
use crate::run::trace::TraceRow;
use crate::wire::samples::{Applied, Command, Pose, Reference, RunPhase, RunState, Status};
use crate::wire::schema::{Logged, Role};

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

/// A sample's message: its fields in the order of the struct, as its schema's roles show them
/// (padding left out, arrays split into their named elements, stamps also as times).
fn message<S: Logged>(sample: &S) -> Vec<(&'static str, Value)> {
    let mut message = Vec::new();
    for field in S::SCHEMA.fields {
        let integer = || field.integer(sample).unwrap_or_default();
        match field.role {
            Role::Count => message.push((field.name, Value::Count(integer()))),
            Role::Stamp => {
                let time_name = field.name.strip_suffix("_ns").unwrap_or(field.name);
                message.push((field.name, Value::Count(integer())));
                message.push((time_name, Value::Time(integer())));
            }
            Role::Number => message.extend(
                (field.numbers(sample).into_iter()).map(|x| (field.name, Value::Number(x))),
            ),
            Role::Numbers(names) => message.extend(
                (names.iter().zip(field.numbers(sample)))
                    .map(|(name, x)| (*name, Value::Number(x))),
            ),
            Role::Named(name_field, name_of) => {
                let code = integer();
                message.push((field.name, Value::Count(code)));
                let name = u32::try_from(code).map_or("unknown", name_of);
                message.push((name_field, Value::Text(name)));
            }
            Role::Padding => {}
        }
    }
    message
}

/// The JSON Schema of `S`'s messages, from the fields of a default sample.
fn schema<S: Logged>() -> serde_json::Value {
    let fields = message(&S::default());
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
        "title": S::SCHEMA.type_name,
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
    pub fn write<S: Logged>(&mut self, sample: &S) -> io::Result<()> {
        let path = &self.path;
        let channel = match self.channels.entry(S::CHANNEL) {
            Entry::Occupied(entry) => entry.into_mut(),
            Entry::Vacant(entry) => {
                let schema = serde_json::to_vec(&schema::<S>()).map_err(io::Error::other)?;
                let schema_id = self
                    .writer
                    .add_schema(S::SCHEMA.type_name, "jsonschema", &schema)
                    .map_err(|e| in_file(path, e))?;
                let id = self
                    .writer
                    .add_channel(schema_id, S::CHANNEL, "json", &BTreeMap::new())
                    .map_err(|e| in_file(path, e))?;
                entry.insert(Channel { id, sequence: 0 })
            }
        };
        self.body.clear();
        serde_json::to_writer(&mut self.body, &Message(&message(sample)))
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
        state: RunPhase::Running.code(),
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
        RunPhase::Diverged
    } else if summary.completed {
        RunPhase::Finished
    } else {
        RunPhase::Interrupted
    };
    log.write(&RunState {
        stamp_ns: last.map_or(0, |r| simulated_stamp(r.t)),
        last_tick: last.map_or(0, |r| r.tick),
        ticks_planned,
        state: state.code(),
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
        assert_eq!(required.len(), message(&Status::default()).len());
        assert_eq!(
            schema::<RunState>()["properties"]["state_name"]["type"],
            "string"
        );
    }

    #[test]
    fn status_messages_name_the_tracked_weights_as_weights_csv_does() {
        let names: Vec<&str> = message(&Status::default())
            .iter()
            .map(|(n, _)| *n)
            .collect();
        let columns = crate::run::run_folder::WEIGHTS_HEADER.split(',').skip(1);
        for column in columns {
            assert!(names.contains(&column), "{column} in {names:?}");
        }
        let run_state = message(&RunState {
            state: RunPhase::Diverged.code(),
            ..RunState::default()
        });
        assert_eq!(
            &run_state[run_state.len() - 2..],
            [
                ("state", Value::Count(3)),
                ("state_name", Value::Text("diverged"))
            ]
        );
        assert_eq!(
            message(&Pose::default()).len(),
            9,
            "8 fields, the stamp twice, no padding"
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

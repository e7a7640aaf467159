//! `run.mcap`: every sample of a run as an MCAP message, for Foxglove Studio and PlotJuggler.
//!
//! One channel per sample type — `/pose`, `/reference`, `/command`, `/status`, `/run_state`,
//! `/applied` —
//! with JSON messages (`json` message encoding) described by a JSON Schema per channel
//! (`jsonschema` schema encoding, schema named after the iceoryx2 type, e.g.
//! `neuroadaptive.Pose.v1`). Messages and schemas are [`crate::wire::json`]'s, which the live
//! Foxglove server sends too. Log and publish time of a message are the sample's `stamp_ns`.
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

use crate::config::Scenario;
use crate::paper::flags;
use crate::run::folder_io::{self, Open};
use crate::run::sim::RunOutcome;
use crate::run::trace::TraceRow;
use crate::wire::json;
use crate::wire::samples::{Applied, Command, Pose, Reference, RunPhase, RunState, Status};
use crate::wire::schema::Logged;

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

/// The channel of the standby's commands (`Command`'s layout, beside `/command`).
pub const STANDBY_COMMAND_CHANNEL: &str = "/standby_command";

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
        let file = folder_io::open_file(path, Open::New)?;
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
        self.write_on(S::CHANNEL, sample)
    }

    /// Writes one sample on the channel `topic`, for a second topic of the same layout (the
    /// standby's commands beside the controller's).
    pub fn write_on<S: Logged>(&mut self, topic: &'static str, sample: &S) -> io::Result<()> {
        let path = &self.path;
        let channel = match self.channels.entry(topic) {
            Entry::Occupied(entry) => entry.into_mut(),
            Entry::Vacant(entry) => {
                let schema = serde_json::to_vec(&json::schema::<S>()).map_err(io::Error::other)?;
                let schema_id = self
                    .writer
                    .add_schema(S::SCHEMA.type_name, "jsonschema", &schema)
                    .map_err(|e| in_file(path, e))?;
                let id = self
                    .writer
                    .add_channel(schema_id, topic, "json", &BTreeMap::new())
                    .map_err(|e| in_file(path, e))?;
                entry.insert(Channel { id, sequence: 0 })
            }
        };
        json::write_message(sample, &mut self.body).map_err(io::Error::other)?;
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
        out.flush()
            .map_err(|e| in_file(&path, mcap::McapError::Io(e)))
    }
}

/// An error of the MCAP writer on `path`; an I/O error keeps its kind and its own words (a full
/// disk says "No space left on device", not the writer's "I/O error from writing").
fn in_file(path: &Path, e: mcap::McapError) -> io::Error {
    match e {
        mcap::McapError::Io(inner) => {
            io::Error::new(inner.kind(), format!("{}: {inner}", path.display()))
        }
        other => io::Error::other(format!("{}: {other}", path.display())),
    }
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
            command_source: Default::default(),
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

//! Reading a run's log back: the samples of `run.mcap` (and of the `run.N.mcap` a restarted
//! logger went on in), decoded by the same field tables that wrote them ([`crate::wire::schema`]),
//! bit for bit (the numbers are written in their shortest exact form, NaN as `null`).

use std::path::{Path, PathBuf};

use crate::run::mcap_log::STANDBY_COMMAND_CHANNEL;
use crate::run::run_folder::MCAP_FILE;
use crate::wire::samples::{Applied, Command, Pose, Reference, RunState, Status};
use crate::wire::schema::{FieldRole, FieldType, Logged};

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LogReadError {
    /// The folder holds no `run.mcap`.
    #[error("{}: no such file", .0.display())]
    Missing(PathBuf),
    #[error("{path}: {reason}", path = .0.display(), reason = .1)]
    Io(PathBuf, std::io::Error),
    /// A message that is not its channel's sample: the file, the channel, the message's index
    /// in the file and what was wrong.
    #[error("{}: message {index} of {channel}: {reason}", file.display())]
    Message {
        file: PathBuf,
        channel: String,
        index: usize,
        reason: String,
    },
}

/// The samples of a run's log, per topic in the order they were logged.
#[derive(Debug, Default)]
pub struct LoggedSamples {
    pub poses: Vec<Pose>,
    pub references: Vec<Reference>,
    pub commands: Vec<Command>,
    /// The standby's commands (`/standby_command`; none in a run without a standby).
    pub standby_commands: Vec<Command>,
    pub statuses: Vec<Status>,
    pub applied: Vec<Applied>,
    pub run_states: Vec<RunState>,
    /// The files read, in order.
    pub files: Vec<PathBuf>,
    /// Files that end without their footer (a logger killed while writing), with the reason
    /// reading stopped: their messages up to there are kept.
    pub cut_short: Vec<(PathBuf, String)>,
}

/// The logs of the run folder `dir`: `run.mcap`, then `run.1.mcap`, `run.2.mcap`, ...
pub fn read_run_logs(dir: &Path) -> Result<LoggedSamples, LogReadError> {
    let first = dir.join(MCAP_FILE);
    if !first.exists() {
        return Err(LogReadError::Missing(first));
    }
    let mut samples = LoggedSamples::default();
    let later = (1..).map(|n| dir.join(format!("run.{n}.mcap")));
    for file in std::iter::once(first).chain(later.take_while(|p| p.exists())) {
        read_file(&file, &mut samples)?;
        samples.files.push(file);
    }
    Ok(samples)
}

fn read_file(file: &Path, into: &mut LoggedSamples) -> Result<(), LogReadError> {
    let bytes = std::fs::read(file).map_err(|e| LogReadError::Io(file.to_path_buf(), e))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| LogReadError::Message {
        file: file.to_path_buf(),
        channel: "-".into(),
        index: 0,
        reason: e.to_string(),
    })?;
    for (index, message) in stream.enumerate() {
        let message = match message {
            Ok(message) => message,
            Err(e) => {
                into.cut_short.push((file.to_path_buf(), e.to_string()));
                return Ok(());
            }
        };
        let bad = |reason: String| LogReadError::Message {
            file: file.to_path_buf(),
            channel: message.channel.topic.clone(),
            index,
            reason,
        };
        let json: serde_json::Value =
            serde_json::from_slice(&message.data).map_err(|e| bad(e.to_string()))?;
        let topic = message.channel.topic.as_str();
        match topic {
            _ if topic == Pose::CHANNEL => into.poses.push(decode(&json).map_err(bad)?),
            _ if topic == Reference::CHANNEL => into.references.push(decode(&json).map_err(bad)?),
            _ if topic == Command::CHANNEL => into.commands.push(decode(&json).map_err(bad)?),
            STANDBY_COMMAND_CHANNEL => into.standby_commands.push(decode(&json).map_err(bad)?),
            _ if topic == Status::CHANNEL => into.statuses.push(decode(&json).map_err(bad)?),
            _ if topic == Applied::CHANNEL => into.applied.push(decode(&json).map_err(bad)?),
            _ if topic == RunState::CHANNEL => into.run_states.push(decode(&json).map_err(bad)?),
            // A channel a later version added: not this reader's.
            _ => {}
        }
    }
    Ok(())
}

/// Integer fields named after a log could have been written without them (they were padding,
/// 0, before): a message without one reads it as 0.
const NAMED_LATER: &[&str] = &["caught_up_ticks"];

/// The sample a log message holds: each field of `S`'s table read from the message fields its
/// role wrote (the inverse of the log's message).
pub fn decode<S: Logged>(message: &serde_json::Value) -> Result<S, String> {
    let mut sample = S::default();
    let bytes = bytemuck::bytes_of_mut(&mut sample);
    for field in S::SCHEMA.fields {
        let at = &mut bytes[field.offset..field.offset + field.ty.size()];
        let integer = || match message.get(field.name) {
            None if NAMED_LATER.contains(&field.name) => Ok(0),
            value => value
                .and_then(|v| v.as_u64())
                .ok_or_else(|| format!("field `{}` is not an integer", field.name)),
        };
        let number = |name: &str| match &message[name] {
            serde_json::Value::Null if message.get(name).is_some() => Ok(f64::NAN),
            value => value
                .as_f64()
                .ok_or_else(|| format!("field `{name}` is not a number")),
        };
        match (field.role, field.ty) {
            (FieldRole::Count | FieldRole::Stamp | FieldRole::Named(..), FieldType::U32) => {
                let value = u32::try_from(integer()?)
                    .map_err(|_| format!("field `{}` is out of range", field.name))?;
                at.copy_from_slice(&value.to_ne_bytes());
            }
            (FieldRole::Count | FieldRole::Stamp | FieldRole::Named(..), _) => {
                at.copy_from_slice(&integer()?.to_ne_bytes())
            }
            (FieldRole::Number, _) => at.copy_from_slice(&number(field.name)?.to_ne_bytes()),
            (FieldRole::Numbers(names), _) => {
                for (chunk, name) in at.chunks_exact_mut(8).zip(names.iter()) {
                    chunk.copy_from_slice(&number(name)?.to_ne_bytes());
                }
            }
            (FieldRole::Padding, _) => {}
        }
    }
    Ok(sample)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_folders_log_reads_back_bit_for_bit() {
        let mut scenario = crate::node::paper_scenario();
        scenario.timing.duration_s = 1.0;
        let folder = tempfile::tempdir().unwrap();
        let mut ticks = Vec::new();
        crate::run::sim::drive(&scenario, 2, |tick| ticks.push(*tick));
        // Through the logger's node: the samples as the process set logs them.
        let mut recorder =
            crate::run::recorder::Recorder::create(folder.path(), &scenario, 2, true, false)
                .unwrap();
        for tick in &ticks {
            recorder.pose(tick.pose).unwrap();
            recorder.reference(tick.reference).unwrap();
            recorder.command(tick.command).unwrap();
            recorder.status(tick.status).unwrap();
            recorder.applied(tick.applied).unwrap();
        }
        recorder.finish(false).unwrap();
        let read = read_run_logs(folder.path()).unwrap();
        assert!(read.cut_short.is_empty());
        let bits = |s: &Status| bytemuck::bytes_of(s).to_vec();
        assert_eq!(read.statuses.len(), ticks.len());
        for (logged, sent) in read.statuses.iter().zip(&ticks) {
            assert_eq!(bits(logged), bits(&sent.status), "tick {}", sent.pose.tick);
        }
        assert_eq!(read.poses, ticks.iter().map(|t| t.pose).collect::<Vec<_>>());
        assert_eq!(read.commands[3], ticks[3].command);
        assert_eq!(read.applied[5], ticks[5].applied);
    }

    #[test]
    fn a_message_missing_a_field_is_refused_by_name() {
        let message = serde_json::json!({"tick": 1, "stamp_ns": 2, "x": 0.5});
        let error = decode::<Pose>(&message).unwrap_err();
        assert!(error.contains("`y`"), "{error}");
        let nan = serde_json::json!({"tick": 1, "stamp_ns": 2, "v": null, "w": 0.25, "flags": 0});
        let command: Command = decode(&nan).unwrap();
        assert!(command.v.is_nan());
        assert_eq!(command.w, 0.25);
        // A status logged before `caught_up_ticks` was named reads it as 0; not so another.
        let mut status = serde_json::Map::new();
        for field in <Status as crate::wire::schema::WireSample>::SCHEMA.fields {
            match field.role {
                FieldRole::Numbers(names) => names.iter().for_each(|name| {
                    status.insert(name.to_string(), 0.5.into());
                }),
                FieldRole::Number => {
                    status.insert(field.name.into(), 0.5.into());
                }
                FieldRole::Padding => {}
                _ => {
                    status.insert(field.name.into(), 3.into());
                }
            }
        }
        let mut status = serde_json::Value::Object(status);
        assert_eq!(decode::<Status>(&status).unwrap().caught_up_ticks, 3);
        status.as_object_mut().unwrap().remove("caught_up_ticks");
        assert_eq!(decode::<Status>(&status).unwrap().caught_up_ticks, 0);
        status.as_object_mut().unwrap().remove("compute_ns");
        assert!(
            decode::<Status>(&status)
                .unwrap_err()
                .contains("`compute_ns`")
        );
    }
}

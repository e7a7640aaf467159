//! `trace.csv`: one row per tick, the run folder's fixed contract (columns are only ever added
//! at the end). Floats are written in Rust's shortest round-trip form, so equal numbers give
//! equal text and a trace can be compared byte for byte.

use std::io::{self, Write};

use crate::paper::flags;
use crate::paper::reference::ReferenceSample;
use crate::paper::robot::{Command, Pose};

/// The header of `trace.csv`, exactly.
pub const HEADER: &str = "tick,t,x,y,theta,x_r,y_r,theta_r,v_r,w_r,e1,e2,e3,v,w,p_mean_diag,weight_max_abs,flags,command_source";

/// The columns of a trace written before `command_source` was added (still read).
const COLUMNS_BEFORE_SOURCE: usize = 18;

/// Whose command the row's `v`, `w` are: the `command_source` column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CommandSource {
    /// The controller's own command for the tick (0).
    #[default]
    Controller,
    /// The controller's was late: the standby controller's command for the tick (1).
    Standby,
    /// The controller's was late: the last command held (2).
    Held,
    /// The controller's was late too many times in a row: the braking step (3).
    Braked,
}

impl CommandSource {
    /// From the plant's bits for the tick (its `Applied` sample's flags).
    pub fn of_applied_flags(bits: u32) -> Self {
        if bits & flags::STANDBY_COMMAND != 0 {
            CommandSource::Standby
        } else if bits & flags::BRAKING != 0 {
            CommandSource::Braked
        } else if bits & flags::COMMAND_HELD != 0 {
            CommandSource::Held
        } else {
            CommandSource::Controller
        }
    }

    /// The number written in `trace.csv`.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Every source, in code order.
    pub const ALL: [CommandSource; 4] = [
        CommandSource::Controller,
        CommandSource::Standby,
        CommandSource::Held,
        CommandSource::Braked,
    ];

    /// Its name in `summary.json`'s `command_sources`.
    pub fn name(self) -> &'static str {
        match self {
            CommandSource::Controller => "controller",
            CommandSource::Standby => "standby",
            CommandSource::Held => "held",
            CommandSource::Braked => "braked",
        }
    }

    fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }
}

/// One tick of a run: the robot's pose q_k, reference sample k, error e_k, command u_k and the
/// estimator's state after update k (NaN for the nominal controller).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    pub tick: u64,
    pub t: f64,
    pub pose: Pose,
    pub reference: ReferenceSample,
    pub e: [f64; 3],
    pub command: Command,
    pub p_mean_diag: f64,
    pub weight_max_abs: f64,
    pub flags: u32,
    /// Whose command `command` is.
    pub command_source: CommandSource,
}

/// Writes `trace.csv` row by row.
pub struct TraceWriter<W: Write> {
    out: W,
}

impl<W: Write> TraceWriter<W> {
    /// Starts a trace: writes the header.
    pub fn new(mut out: W) -> io::Result<Self> {
        writeln!(out, "{HEADER}")?;
        Ok(TraceWriter { out })
    }

    /// Continues a trace whose header (and rows) are already written.
    pub fn appending(out: W) -> Self {
        TraceWriter { out }
    }

    pub fn write(&mut self, row: &TraceRow) -> io::Result<()> {
        let (q, r) = (&row.pose, &row.reference);
        writeln!(
            self.out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            row.tick,
            row.t,
            q.x,
            q.y,
            q.theta,
            r.pose.x,
            r.pose.y,
            r.pose.theta,
            r.v,
            r.w,
            row.e[0],
            row.e[1],
            row.e[2],
            row.command.v,
            row.command.w,
            row.p_mean_diag,
            row.weight_max_abs,
            row.flags,
            row.command_source.code()
        )
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

/// Parses one row of `trace.csv` (or of a trace written before `command_source`, whose rows
/// are the controller's); None when it is not a complete, well-formed row.
pub fn parse_row(line: &str) -> Option<TraceRow> {
    let cells: Vec<&str> = line.split(',').collect();
    let command_source = match cells.len() {
        COLUMNS_BEFORE_SOURCE => CommandSource::Controller,
        n if n == COLUMNS_BEFORE_SOURCE + 1 => {
            CommandSource::from_code(cells[COLUMNS_BEFORE_SOURCE].parse().ok()?)?
        }
        _ => return None,
    };
    let f = |i: usize| cells[i].parse::<f64>().ok();
    Some(TraceRow {
        tick: cells[0].parse().ok()?,
        t: f(1)?,
        pose: Pose {
            x: f(2)?,
            y: f(3)?,
            theta: f(4)?,
        },
        reference: ReferenceSample {
            tick: cells[0].parse().ok()?,
            pose: Pose {
                x: f(5)?,
                y: f(6)?,
                theta: f(7)?,
            },
            v: f(8)?,
            w: f(9)?,
        },
        e: [f(10)?, f(11)?, f(12)?],
        command: Command {
            v: f(13)?,
            w: f(14)?,
        },
        p_mean_diag: f(15)?,
        weight_max_abs: f(16)?,
        flags: cells[17].parse().ok()?,
        command_source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_through_text() {
        let row = TraceRow {
            tick: 7,
            t: 0.07,
            pose: Pose {
                x: 1.5,
                y: -0.25,
                theta: 3.0,
            },
            reference: ReferenceSample {
                tick: 7,
                pose: Pose {
                    x: 1.0,
                    y: 2.0,
                    theta: -1.0,
                },
                v: 0.9,
                w: 0.1,
            },
            e: [0.001, -0.002, 0.003],
            command: Command { v: 1.1, w: -0.3 },
            p_mean_diag: f64::NAN,
            weight_max_abs: 4.5,
            flags: 3,
            command_source: CommandSource::Standby,
        };
        let mut text = Vec::new();
        TraceWriter::new(&mut text).unwrap().write(&row).unwrap();
        let line = String::from_utf8(text)
            .unwrap()
            .lines()
            .nth(1)
            .unwrap()
            .to_string();
        let back = parse_row(&line).unwrap();
        assert_eq!(
            (back.tick, back.pose, back.command, back.flags),
            (7, row.pose, row.command, 3)
        );
        assert_eq!(back.command_source, CommandSource::Standby);
        assert!(line.ends_with(",3,1"), "{line}");
        assert!(back.p_mean_diag.is_nan());
        assert!(
            parse_row(&line[..line.len() - 5]).is_none_or(|r| r.flags != 3),
            "a cut line is not the row"
        );
        assert!(parse_row("1,2,3").is_none());
        // A trace written before the column: its rows are the controller's.
        let old = parse_row(&line[..line.len() - 2]).unwrap();
        assert_eq!(
            (old.flags, old.command_source),
            (3, CommandSource::Controller)
        );
        assert!(parse_row(&format!("{}9", &line[..line.len() - 1])).is_none());
    }

    #[test]
    fn the_source_follows_the_plants_bits() {
        let of = CommandSource::of_applied_flags;
        assert_eq!(of(0), CommandSource::Controller);
        assert_eq!(
            of(flags::COMMAND_LATE | flags::STANDBY_COMMAND),
            CommandSource::Standby
        );
        assert_eq!(
            of(flags::COMMAND_LATE | flags::COMMAND_HELD),
            CommandSource::Held
        );
        assert_eq!(
            of(flags::COMMAND_LATE | flags::COMMAND_HELD | flags::BRAKING),
            CommandSource::Braked
        );
    }
}

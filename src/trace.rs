//! `trace.csv`: one row per tick, the run folder's fixed contract (columns are only ever added
//! at the end). Floats are written in Rust's shortest round-trip form, so equal numbers give
//! equal text and a trace can be compared byte for byte.

use std::io::{self, Write};

use crate::reference::ReferenceSample;
use crate::robot::{Command, Pose};

/// The header of `trace.csv`, exactly.
pub const HEADER: &str =
    "tick,t,x,y,theta,x_r,y_r,theta_r,v_r,w_r,e1,e2,e3,v,w,p_mean_diag,weight_max_abs,flags";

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

    pub fn write(&mut self, row: &TraceRow) -> io::Result<()> {
        let (q, r) = (&row.pose, &row.reference);
        writeln!(
            self.out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
            row.flags
        )
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

//! `--floor`: the transport's own round trip on this machine, measured before the loop (two bare
//! processes, ping and pong, polled and woken).

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use crate::process::bus::{self, RunName};
use crate::process::cli::Failure;
use crate::process::launch::ChildProcess;
use crate::program::latency::floor::{self, Floor, FloorWait};
use crate::say;

use super::LatencyArgs as Args;

/// Runs both floor measurements, each against a pong process of its own.
pub(super) fn measure_floor(
    args: &Args,
    run: &RunName,
    stop: &AtomicBool,
) -> Result<Floor, Failure> {
    let floor_run = RunName::new(&format!("{}-floor", run.as_str()))
        .map_err(|e| Failure::bad_input(format!("--run {run}: {e}")))?;
    let exe = std::env::current_exe().map_err(|e| Failure::runtime(e.to_string()))?;
    let period = Duration::from_secs_f64(args.period_ms.max(1.0) / 1e3);
    let mut figures = Vec::new();
    for wait in [FloorWait::Polled, FloorWait::Woken] {
        let _ = bus::cleanup_dead_nodes(&floor_run);
        let pong_args: Vec<std::ffi::OsString> = vec![
            "--run".into(),
            floor_run.as_str().into(),
            "--floor-pong".into(),
            wait.as_str().into(),
        ];
        let mut pong = ChildProcess::start("floor-pong", &exe, &pong_args, Duration::from_secs(10))
            .map_err(Failure::runtime)?;
        let round_trips = floor::ping(&floor_run, wait, args.floor_ticks, period, stop);
        pong.stop(Duration::from_secs(2));
        let round_trips = round_trips?;
        say!(
            "floor, {} ({} pings every {:?}): round trip {}",
            wait.as_str(),
            round_trips.len(),
            period,
            round_trips.percentiles_us().map_or("-".into(), |p| format!(
                "p50 {:.1} µs, p99 {:.1} µs",
                p.p50, p.p99
            ))
        );
        figures.push(round_trips.percentiles_us());
    }
    let _ = bus::cleanup_dead_nodes(&floor_run);
    bus::remove_run_files(&floor_run)?;
    Ok(Floor {
        polled_us: figures[0],
        woken_us: figures[1],
    })
}

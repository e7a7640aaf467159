//! Monte-Carlo studies: a grid of scenario fields × a range of seeds, run compactly (one
//! `sweep.csv` row per run, run folders only for the runs kept), resumable, and in shards that
//! `merge` combines into exactly what one machine would have written.
//!
//! - [`plan`]: the study — `--set` grids validated as the config is, seeds, shards, what is kept
//! - [`folder`]: the sweep folder on disk — open or resume, stream rows, finish
//! - [`merge`]: the shards' folders combined, built aside and put in place when complete
//! - [`report`]: the table and the figure's data, read back from `sweep.csv`
//! - [`median`]: medians in bounded memory; [`parallel`]: work on all cores, results in order

pub mod folder;
pub mod median;
pub mod merge;
pub mod parallel;
pub mod plan;
pub mod report;

//! One run and its record, free of transport: the loop in one process, and the run folder every
//! experiment writes (its contract: docs/inspecting.md).
//!
//! - [`sim`]: the whole loop in one process
//! - [`sweep`]: Monte-Carlo studies over seeds and parameter grids, in shards
//! - [`stall`]: a controller stall (frozen or restarted) scripted in one process
//! - [`trace`], [`summary`], [`stats`], [`run_folder`]: the rows, the summary and the folder;
//!   [`folder_io`]: its files opened and written, never through a symbolic link
//! - [`tick_rows`]: a tick's row from its received samples, whatever order they come in;
//!   [`recorder`]: the logger's node, which writes the run folder from them; [`switches`]: the
//!   standby's ticks and switches
//! - [`figure`]: `figure.png` (the paper's Figure 1 from a run) and `sweep.png`;
//!   [`mcap_log`]: `run.mcap`, every sample as JSON messages for Foxglove and PlotJuggler

pub mod figure;
pub mod folder_io;
pub mod mcap_log;
pub mod mcap_read;
pub mod recorder;
pub mod replay;
pub mod run_folder;
pub mod sim;
pub mod stall;
pub mod stats;
pub mod summary;
pub mod sweep;
pub mod switches;
pub mod tick_rows;
pub mod trace;

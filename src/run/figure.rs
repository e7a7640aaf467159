//! Pictures of runs, for a person to look at: `figure.png` (the paper's Figure 1 redrawn from
//! one run) and `sweep.png` (the spread over the seeds of a sweep, or its figures against the
//! swept fields of a grid).
//!
//! Drawn with plotters into an in-memory bitmap and encoded as PNG. Text is rendered by
//! plotters' pure-Rust `ab_glyph` path from DejaVu Sans embedded in the binary
//! (`assets/fonts/`), so a figure renders the same on a machine without any system font.

mod band;
mod canvas;
mod grid;
mod run;
mod sweep;

pub use grid::{GridSeries, GridSpread, GridStat, write_grid_figure};
pub use run::{SIZE as RUN_FIGURE_SIZE, write_figure};
pub use sweep::{SIZE as SWEEP_FIGURE_SIZE, SeedPoint, SeedSpread, write_sweep_figure};

/// How the figures name a controller (`Summary::controller`): the paper's words.
fn controller_name(kind: &str) -> &str {
    match kind {
        "nominal" => "non-adaptive (nominal)",
        other => other,
    }
}

//! `--load`: processes that only spin, so that a profile is measured under other work.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::process::cli::Failure;

/// The `--load` processes: each spins until it is stopped, which dropping this does.
pub(super) struct BusyLoad(Vec<std::process::Child>);

impl BusyLoad {
    /// Starts `count` of them (before any knob is applied here, so they inherit none).
    pub(super) fn start(count: usize) -> Result<Self, Failure> {
        let exe = std::env::current_exe().map_err(|e| Failure::runtime(e.to_string()))?;
        let mut load = BusyLoad(Vec::new());
        for _ in 0..count {
            let child = std::process::Command::new(&exe)
                .arg("--busy")
                .stdin(std::process::Stdio::null())
                .stdout(std::process::Stdio::null())
                .spawn()
                .map_err(|e| Failure::runtime(format!("starting a --load process: {e}")))?;
            load.0.push(child);
        }
        Ok(load)
    }
}

impl Drop for BusyLoad {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// A `--load` process's body.
pub(super) fn busy(stop: &AtomicBool) {
    let mut x = 0u64;
    while !stop.load(Ordering::Relaxed) {
        for _ in 0..10_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }
}

//! A process that touches a page of shared memory the kernel cannot back (`/dev/shm` full) gets
//! SIGBUS and, by default, dies with no word. Every process of a run says why first: a handler
//! writes one line to stderr, puts back the default action and returns, so that the access
//! faults again and the process ends as before (killed by signal 7, which the supervisor names).

use std::sync::{Once, OnceLock};

/// The line, made before any signal can come (a handler may only write what exists).
static LINE: OnceLock<Vec<u8>> = OnceLock::new();

extern "C" fn report(_signal: libc::c_int) {
    if let Some(line) = LINE.get() {
        // SAFETY: write and signal are async-signal-safe; `line` lives for the whole program.
        unsafe {
            libc::write(libc::STDERR_FILENO, line.as_ptr().cast(), line.len());
        }
    }
    // SAFETY: as above.
    unsafe {
        libc::signal(libc::SIGBUS, libc::SIG_DFL);
    }
}

/// Installs the handler once per process.
pub fn name_sigbus() {
    static INSTALLED: Once = Once::new();
    INSTALLED.call_once(|| {
        let program = std::env::args_os()
            .next()
            .and_then(|arg| {
                std::path::Path::new(&arg)
                    .file_name()
                    .map(|name| name.to_string_lossy().into_owned())
            })
            .unwrap_or_else(|| "process".into());
        let _ = LINE.set(
            format!(
                "{program}: SIGBUS: a page of shared memory could not be had; /dev/shm is \
                 probably full (df -h /dev/shm)\n"
            )
            .into_bytes(),
        );
        // SAFETY: `report` is an extern "C" fn that only calls async-signal-safe functions.
        unsafe {
            libc::signal(libc::SIGBUS, report as *const () as libc::sighandler_t);
        }
    });
}

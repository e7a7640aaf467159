//! Opening and writing the files of a run or sweep folder, never through a symbolic link: what
//! the run folder ([`crate::run::run_folder`]) and the MCAP log ([`crate::run::mcap_log`]) both
//! write through, errors naming the file.

use std::fs::File;
use std::io::{self, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

/// `e` with the path it happened on.
pub(crate) fn with_path(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// Creates the folder `dir`, which must not exist yet (its parents are created as needed).
pub fn create_new_dir(dir: &Path) -> io::Result<()> {
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| with_path(parent, e))?;
    }
    std::fs::create_dir(dir).map_err(|e| with_path(dir, e))
}

/// How [`open_file`] opens a file of a run or sweep folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Open {
    /// A file this run creates: it must not be there yet.
    New,
    /// Created, or emptied when it is there (a file written again: `summary.json`, ...).
    Replace,
    /// A file already there, read and then written in place (a resumed trace, `sweep.csv`).
    Continue,
}

/// [`open_file`] with errors that do not name the file.
pub(crate) fn open_unnamed(path: &Path, how: Open) -> io::Result<File> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).custom_flags(libc::O_NOFOLLOW);
    match how {
        Open::New => options.create_new(true),
        Open::Replace => options.create(true).truncate(true),
        Open::Continue => options.read(true),
    };
    options
        .open(path)
        .map_err(|e| match std::fs::symlink_metadata(path) {
            Ok(meta) if meta.file_type().is_symlink() => io::Error::new(
                e.kind(),
                "is a symbolic link, and no file of a run folder is written through one \
                 (remove it, or choose another --out)",
            ),
            _ => e,
        })
}

/// Opens the file `path` of a run or sweep folder for writing, never through a symbolic link: a
/// link planted there is an error that names it, and what it points to is left alone.
pub fn open_file(path: &Path, how: Open) -> io::Result<File> {
    open_unnamed(path, how).map_err(|e| with_path(path, e))
}

/// Writes the whole file `path` of a run or sweep folder (opened by [`open_file`]).
pub fn write_file(path: &Path, how: Open, text: &str) -> io::Result<()> {
    open_file(path, how)?
        .write_all(text.as_bytes())
        .map_err(|e| with_path(path, e))
}

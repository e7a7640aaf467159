//! Keeping a run's transport files to the user who runs it. iceoryx2 puts a run's shared memory in
//! `/dev/shm` (files named by the run's prefix) and its node, service and socket files under its
//! root path. Left at iceoryx2's defaults, the root path is one `/tmp/iceoryx2` for every user
//! (whoever comes first owns it) and the node counter of the run (`…global_mgmt`) is writable by
//! anyone, so another user could stop restarts and monitors with a 4-byte write. So:
//!
//! - the root path is a folder of this user's own, [`transport_root`]: created 0700, and refused
//!   when it is a symlink, belongs to someone else or others may write it;
//! - the node counter is made 0600 right after a node of the run is created ([`make_private`]);
//! - a file under the run's prefix that another user owns is named, with its owner
//!   ([`foreign_files`]): someone else holds this run name.

use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Where the run's shared memory lives (POSIX shared memory on Linux).
pub const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// iceoryx2's name ending of the node counter of a prefix.
const NODE_COUNTER_SUFFIX: &str = ".global_mgmt";
/// Its size: one 32-bit counter after iceoryx2's version word and padding.
const NODE_COUNTER_BYTES: u64 = 16;

/// The user this process runs as (its effective uid: what owns the files it creates).
pub fn current_uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// The root path of every run of user `uid`: `/tmp/neuroadaptive-iox2-<uid>/`. A fixed place, so
/// that every process of the user (a monitor in another shell, a program in the controller slot)
/// finds the same one.
pub fn transport_root_of(uid: u32) -> PathBuf {
    PathBuf::from(format!("/tmp/neuroadaptive-iox2-{uid}"))
}

/// What is wrong with a transport file or folder of the run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PrivacyError {
    #[error(
        "{path}: belongs to {owner}, not to you ({you}); another user holds this name. {advice}"
    )]
    Foreign {
        path: String,
        owner: UserId,
        you: UserId,
        advice: &'static str,
    },
    #[error("{path}: {why}; remove it (it holds no run of yours) and start again")]
    Unfit { path: String, why: String },
    #[error("{path}: {error}")]
    Io { path: String, error: String },
}

/// A uid as the messages show it: `user 1000`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UserId(pub u32);

impl fmt::Display for UserId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "user {}", self.0)
    }
}

fn io_error(path: &Path, error: io::Error) -> PrivacyError {
    PrivacyError::Io {
        path: path.display().to_string(),
        error: error.to_string(),
    }
}

/// This user's transport root, created 0700 if it is not there. Checked without following a
/// symlink: a folder, owned by this user, that nobody else may write (a group or world bit is
/// taken away, since the folder is this user's own).
pub fn transport_root() -> Result<PathBuf, PrivacyError> {
    let uid = current_uid();
    let root = transport_root_of(uid);
    match fs::DirBuilder::new().mode(0o700).create(&root) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(io_error(&root, e)),
    }
    let found = fs::symlink_metadata(&root).map_err(|e| io_error(&root, e))?;
    if found.file_type().is_symlink() || !found.is_dir() {
        return Err(PrivacyError::Unfit {
            path: root.display().to_string(),
            why: "is not a folder (a symlink or a file stands in place of the transport's root)"
                .into(),
        });
    }
    if found.uid() != uid {
        return Err(PrivacyError::Foreign {
            path: root.display().to_string(),
            owner: UserId(found.uid()),
            you: UserId(uid),
            advice: "It is the transport's folder of your runs: ask its owner or root to remove it",
        });
    }
    if found.mode() & 0o077 != 0 {
        fs::set_permissions(&root, fs::Permissions::from_mode(0o700))
            .map_err(|e| io_error(&root, e))?;
    }
    Ok(root)
}

/// Opens a file of the run without following a symlink and checks that this user owns it.
fn open_own(path: &Path) -> Result<Option<File>, PrivacyError> {
    let file = match OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
        .open(path)
    {
        Ok(file) => file,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_error(path, e)),
    };
    let owner = file.metadata().map_err(|e| io_error(path, e))?.uid();
    if owner != current_uid() {
        return Err(foreign(path, owner));
    }
    Ok(Some(file))
}

fn foreign(path: &Path, owner: u32) -> PrivacyError {
    PrivacyError::Foreign {
        path: path.display().to_string(),
        owner: UserId(owner),
        you: UserId(current_uid()),
        advice: "Choose another run name (--run NAME)",
    }
}

/// Makes the run's node counter (iceoryx2 creates it writable by all) readable and writable by
/// this user only. Called after each node of the run is created: the first one creates it.
pub fn make_private(prefix: &str) -> Result<(), PrivacyError> {
    for path in node_counters(prefix) {
        if let Some(file) = open_own(&path)? {
            file.set_permissions(fs::Permissions::from_mode(0o600))
                .map_err(|e| io_error(&path, e))?;
        }
    }
    Ok(())
}

/// iceoryx2's node counter of the prefix as a message: which file, and why it is suspect (it is
/// 16 bytes when sound).
pub fn damaged_node_counter(prefix: &str) -> String {
    let counters = node_counters(prefix);
    let described: Vec<String> = counters
        .iter()
        .map(|path| match fs::symlink_metadata(path) {
            Ok(meta) if meta.len() != NODE_COUNTER_BYTES => format!(
                "{} is {} bytes, iceoryx2 writes {NODE_COUNTER_BYTES}: damaged; remove it once \
                 no process of the run is left",
                path.display(),
                meta.len()
            ),
            Ok(_) => format!("{} looks sound", path.display()),
            Err(e) => format!("{}: {e}", path.display()),
        })
        .collect();
    match described.is_empty() {
        true => format!("no node counter {SHARED_MEMORY_DIR}/{prefix}*{NODE_COUNTER_SUFFIX}"),
        false => described.join("; "),
    }
}

/// The node counters of the prefix in shared memory (one per iceoryx2 version that ran).
fn node_counters(prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = fs::read_dir(SHARED_MEMORY_DIR) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|entry| {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            name.starts_with(prefix) && name.ends_with(NODE_COUNTER_SUFFIX)
        })
        .map(|entry| entry.path())
        .collect()
}

/// A file under the run's prefix, with its owner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFile {
    pub path: PathBuf,
    pub owner: u32,
}

impl RunFile {
    /// Whether this user owns it.
    pub fn is_own(&self) -> bool {
        self.owner == current_uid()
    }

    /// The error of a file another user owns: someone else holds the run's name.
    pub fn error(&self) -> PrivacyError {
        foreign(&self.path, self.owner)
    }
}

/// Every file named `prefix*` in `dir` (and below it when `recursive`), symlinks not followed.
/// A missing folder holds none.
pub fn prefixed_files(dir: &Path, prefix: &str, recursive: bool) -> io::Result<Vec<RunFile>> {
    let entries = match fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e),
    };
    let mut found = Vec::new();
    for entry in entries.flatten() {
        let Ok(meta) = entry.path().symlink_metadata() else {
            continue;
        };
        if meta.is_dir() {
            if recursive {
                found.extend(prefixed_files(&entry.path(), prefix, true)?);
            }
        } else if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(RunFile {
                path: entry.path(),
                owner: meta.uid(),
            });
        }
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_transport_root_is_this_users_own_folder() {
        let root = transport_root().expect("the root can be made");
        assert_eq!(root, transport_root_of(current_uid()));
        let meta = fs::symlink_metadata(&root).unwrap();
        assert!(meta.is_dir());
        assert_eq!(meta.uid(), current_uid());
        assert_eq!(meta.mode() & 0o077, 0, "nobody else may enter it");
    }

    #[test]
    fn a_foreign_file_is_named_with_its_owner() {
        let error = RunFile {
            path: PathBuf::from("/dev/shm/na_lab_junk"),
            owner: 4242,
        }
        .error()
        .to_string();
        assert!(
            error.starts_with("/dev/shm/na_lab_junk: belongs to user 4242"),
            "{error}"
        );
        assert!(error.contains("--run"), "{error}");
    }
}

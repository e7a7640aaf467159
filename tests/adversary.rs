//! Another user of the machine against a run. Each case runs the run and the other users'
//! commands in a stage of its own: a private mount namespace with a fresh `/dev/shm`, so that
//! nothing it does reaches another run. The other users are uids with no account (`setpriv`
//! switches to them): unprivileged in every way, and nothing to add to or remove from
//! `/etc/passwd`. Needs root, `unshare`, `nsenter` and `setpriv`; without them each case says
//! why it is skipped.

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use common::{TestRun, binary, send_signal, text, wait_bounded, wait_until};

/// The programs the cases run, where every user can reach them: the checkout may be in a
/// folder other users cannot enter (a clone under a 0700 home, `mktemp -d`), so the cases'
/// programs and the scenario are staged in a folder of `/tmp` that anyone may enter (hard
/// links, or copies across filesystems), once per test process; folders of processes that are
/// gone are removed first.
fn reachable_programs() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let prefix = "na-adversary-programs-";
        for stale in common::names_starting_with(&std::env::temp_dir(), prefix) {
            let pid = stale.trim_start_matches(prefix);
            if !Path::new("/proc").join(pid).exists() {
                let _ = std::fs::remove_dir_all(std::env::temp_dir().join(&stale));
            }
        }
        let dir = std::env::temp_dir().join(format!("{prefix}{}", std::process::id()));
        std::fs::create_dir_all(dir.join("configs")).unwrap();
        use std::os::unix::fs::PermissionsExt;
        // Readable (and the programs runnable) by anyone, whatever the umask they were made
        // with (a link shares the built file's mode: the build's output is then world-readable).
        let stage = |from: &Path, to: PathBuf, mode: u32| {
            let _ = std::fs::remove_file(&to);
            if std::fs::hard_link(from, &to).is_err() {
                std::fs::copy(from, &to).unwrap_or_else(|e| panic!("{}: {e}", from.display()));
            }
            std::fs::set_permissions(&to, std::fs::Permissions::from_mode(mode)).unwrap();
        };
        for name in [
            "supervisor",
            "plant",
            "reference",
            "controller",
            "logger",
            "monitor",
        ] {
            stage(Path::new(binary(name).get_program()), dir.join(name), 0o755);
        }
        stage(
            &common::repo_file("configs/paper.toml"),
            dir.join("configs/paper.toml"),
            0o644,
        );
        for folder in [&dir, &dir.join("configs")] {
            std::fs::set_permissions(folder, std::fs::Permissions::from_mode(0o755)).unwrap();
        }
        dir
    })
}

/// The staged program `name` ([`reachable_programs`]), run from the folder it is staged in.
fn program(name: &str) -> Command {
    let dir = reachable_programs();
    let mut command = Command::new(dir.join(name));
    command.current_dir(dir);
    command
}

const START_TIMEOUT: Duration = Duration::from_secs(30);
const RUN_TIMEOUT: Duration = Duration::from_secs(90);
const CHILDREN: [&str; 4] = ["logger", "controller", "reference", "plant"];

/// Why this machine cannot stage the cases, if it cannot.
fn unstageable() -> Option<String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Some("not root: cannot make namespaces or switch users".into());
    }
    ["unshare", "nsenter", "setpriv"]
        .into_iter()
        .find_map(|tool| {
            let found = Command::new(tool).arg("--version").output();
            (!found.is_ok_and(|o| o.status.success())).then(|| format!("`{tool}` is missing"))
        })
}

macro_rules! stage_or_skip {
    ($stage:expr) => {
        match unstageable() {
            Some(why) => {
                eprintln!("skipped: {why}");
                return;
            }
            None => $stage,
        }
    };
    () => {
        stage_or_skip!(Stage::new())
    };
}

/// A uid with no account, unused by anyone: one per call, in a range of this test process.
fn fresh_uid() -> u32 {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    3_000_000 + (std::process::id() % 100_000) * 16 + NEXT.fetch_add(1, Ordering::SeqCst)
}

/// A private mount namespace with its own `/dev/shm`, held open by a sleeping process; every
/// command of a case runs in it ([`Stage::as_root`], [`Stage::as_user`]). What the case made under
/// `/tmp` for its users is removed when it is dropped.
struct Stage {
    holder: Child,
    made: Vec<PathBuf>,
}

impl Stage {
    fn new() -> Self {
        Stage::with_shared_memory("256m")
    }

    /// A stage whose `/dev/shm` holds `size` (tmpfs's `size=`).
    fn with_shared_memory(size: &str) -> Self {
        let mut holder = Command::new("unshare")
            .args(["--mount", "--propagation", "private", "--", "sh", "-c"])
            .arg(format!(
                "mount -t tmpfs -o mode=1777,size={size} none /dev/shm && echo staged && exec sleep 600"
            ))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .expect("unshare starts");
        let mut line = String::new();
        BufReader::new(holder.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(
            line.trim(),
            "staged",
            "the stage could not mount its /dev/shm"
        );
        Stage {
            holder,
            made: Vec::new(),
        }
    }

    /// `command`, run in the stage as `user` (None: root), from the same folder.
    fn staged(&self, user: Option<u32>, command: &Command) -> Command {
        let mut staged = Command::new("nsenter");
        staged.arg(format!("--mount=/proc/{}/ns/mnt", self.holder.id()));
        // nsenter starts in the namespace's root folder unless it is told where.
        let dir = command
            .get_current_dir()
            .map_or_else(|| std::env::current_dir().unwrap(), Path::to_path_buf);
        staged.arg(format!("--wd={}", dir.display()));
        staged.arg("--");
        if let Some(uid) = user {
            staged.args([
                "setpriv",
                &format!("--reuid={uid}"),
                &format!("--regid={uid}"),
                "--clear-groups",
                "--",
            ]);
        }
        staged.arg(command.get_program()).args(command.get_args());
        staged
    }

    fn as_root(&self, command: &Command) -> Command {
        self.staged(None, command)
    }

    fn as_user(&self, uid: u32, command: &Command) -> Command {
        self.staged(Some(uid), command)
    }

    /// A shell line run by `uid` in the stage, to its end.
    fn user_shell(&self, uid: u32, line: &str) -> Output {
        let mut shell = Command::new("sh");
        shell.args(["-c", line]);
        self.as_user(uid, &shell).output().expect("nsenter runs")
    }

    /// A folder `uid` owns, for its run folders; removed at the end.
    fn folder_of(&mut self, uid: u32) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("na-adversary-{uid}"));
        std::fs::create_dir_all(&dir).unwrap();
        std::os::unix::fs::chown(&dir, Some(uid), Some(uid)).unwrap();
        self.made.push(dir.clone());
        dir
    }

    /// `uid`'s transport root is removed at the end (whoever made it).
    fn forget_root_of(&mut self, uid: u32) -> PathBuf {
        let root = PathBuf::from(format!("/tmp/neuroadaptive-iox2-{uid}"));
        self.made.push(root.clone());
        root
    }
}

impl Drop for Stage {
    fn drop(&mut self) {
        let _ = self.holder.kill();
        let _ = self.holder.wait();
        for path in &self.made {
            let _ = std::fs::remove_file(path);
            let _ = std::fs::remove_dir_all(path);
        }
    }
}

/// The supervisor of `test`'s real-time run, `duration` s long, writing into `out`.
fn supervisor(test: &TestRun, duration: &str, out: &Path) -> Command {
    let mut command = program("supervisor");
    command
        .args([
            "configs/paper.toml",
            "--run",
            &test.name,
            "--duration",
            duration,
        ])
        .arg("--out")
        .arg(out);
    command
}

/// `test`'s real-time run started by root on the stage, `duration` s long, writing into `out`
/// (output to "supervisor"); returns once its four children run.
fn start_root_run(stage: &Stage, test: &TestRun, duration: &str, out: &Path) -> Child {
    let run = test.spawn_logged(
        &mut stage.as_root(&supervisor(test, duration, out)),
        "supervisor",
    );
    test.wait_for_processes(&CHILDREN, START_TIMEOUT);
    run
}

/// Files of the run in the stage's shared memory (the test itself sees the machine's).
fn staged_shm_files(stage: &Stage, test: &TestRun) -> Vec<String> {
    let mut ls = Command::new("ls");
    ls.arg("/dev/shm");
    let out = stage.as_root(&ls).output().unwrap();
    let prefix = format!("na_{}_", test.name);
    text(&out.stdout)
        .lines()
        .filter(|name| name.starts_with(&prefix))
        .map(|name| format!("/dev/shm/{name}"))
        .collect()
}

/// Mode and owner of a file in the stage.
fn staged_stat(stage: &Stage, path: &str) -> String {
    let mut stat = Command::new("stat");
    stat.args(["-c", "%a %u %s", path]);
    text(&stage.as_root(&stat).output().unwrap().stdout)
        .trim()
        .to_string()
}

fn node_counter(stage: &Stage, test: &TestRun) -> String {
    staged_shm_files(stage, test)
        .into_iter()
        .find(|f| f.ends_with(".global_mgmt"))
        .expect("the run's node counter")
}

/// A root run's files: private, its node counter included; another user can neither read nor
/// write them (a 4-byte write once stopped restarts and monitors), nor signal its processes,
/// nor join the run; a controller killed afterwards is restarted and the run completes.
#[test]
fn another_user_can_neither_read_nor_write_a_runs_files() {
    let stage = stage_or_skip!();
    let test = TestRun::new("adv-private");
    let other = fresh_uid();
    let mut run = start_root_run(&stage, &test, "8", &test.out());
    std::thread::sleep(Duration::from_millis(800));
    let files = staged_shm_files(&stage, &test);
    assert!(files.len() > 20, "{files:?}");
    for file in &files {
        let stat = staged_stat(&stage, file);
        assert!(
            stat.starts_with("600 0 "),
            "{file}: mode, owner, size {stat}"
        );
    }
    let counter = node_counter(&stage, &test);
    let write = stage.user_shell(
        other,
        &format!("printf '\\377\\377\\377\\377' | dd of={counter} conv=notrunc"),
    );
    assert!(!write.status.success(), "another user wrote {counter}");
    let truncate = stage.user_shell(other, &format!("truncate -s 0 {counter}"));
    assert!(!truncate.status.success(), "another user emptied {counter}");
    let read = stage.user_shell(other, &format!("head -c1 {}", files[0]));
    assert!(!read.status.success(), "another user read {}", files[0]);
    let plant = test.process("plant").unwrap();
    let signal = stage.user_shell(other, &format!("kill -0 {plant}"));
    assert!(
        !signal.status.success(),
        "another user may signal the plant"
    );
    let mut join = program("controller");
    join.args(["configs/paper.toml", "--run", &test.name]);
    let joined = stage.as_user(other, &join).output().unwrap();
    assert!(!joined.status.success(), "another user joined the run");
    assert!(
        staged_stat(&stage, &counter).ends_with(" 16"),
        "{counter} changed"
    );

    send_signal(test.process("controller").unwrap(), libc::SIGKILL);
    let status = wait_bounded(&mut run, RUN_TIMEOUT, "supervisor");
    let (stdout, stderr) = test.log("supervisor");
    assert!(status.success(), "{stdout}{stderr}");
    let summary = test.summary();
    // The run ends by itself: finished, or diverged on the re-entry after the restart when a
    // loaded machine made the restart take seconds (the plant braked meanwhile; docs/stalls.md).
    assert!(
        summary["run_state"] == "finished" || summary["run_state"] == "diverged",
        "{summary}"
    );
    assert_eq!(
        summary["restarts"].as_array().map(Vec::len),
        Some(1),
        "{summary}"
    );
    assert!(staged_shm_files(&stage, &test).is_empty());
}

/// Each user's transport root is their own: a root run does not keep an ordinary user from
/// running, another user cannot see a user's run, and a root path planted by someone else (their
/// folder, or a symlink) is refused with its path and owner instead of being used.
#[test]
fn each_user_has_a_transport_root_of_their_own() {
    let mut stage = stage_or_skip!();
    let root_run = TestRun::new("adv-root");
    let mut first = start_root_run(&stage, &root_run, "6", &root_run.out());

    // An ordinary user runs beside it, and sees only their own run.
    let user = fresh_uid();
    stage.forget_root_of(user);
    let theirs = stage.folder_of(user);
    let user_run = TestRun::new("adv-user");
    let ran = stage
        .as_user(user, &supervisor(&user_run, "2", &theirs.join("run")))
        .output()
        .unwrap();
    assert!(ran.status.success(), "{}", text(&ran.stderr));
    let mut watch = program("monitor");
    watch.args(["--run", &root_run.name, "--plain", "--wait", "1"]);
    let watched = stage.as_user(user, &watch).output().unwrap();
    assert!(!watched.status.success(), "another user watched a root run");
    assert!(
        text(&watched.stderr).contains(&format!("no run named `{}`", root_run.name)),
        "{}",
        text(&watched.stderr)
    );
    assert!(wait_bounded(&mut first, RUN_TIMEOUT, "root's run").success());

    // A root path that someone else made first, or a symlink in its place: refused, named.
    let victim = fresh_uid();
    let squatter = fresh_uid();
    let root = stage.forget_root_of(victim);
    let out = stage.folder_of(victim).join("run");
    for plant in [
        format!("mkdir -m 0777 {}", root.display()),
        format!("ln -s /tmp {}", root.display()),
    ] {
        let planted = stage.user_shell(squatter, &plant);
        assert!(planted.status.success(), "{}", text(&planted.stderr));
        let refused = stage
            .as_user(victim, &supervisor(&user_run, "2", &out))
            .output()
            .unwrap();
        let stderr = text(&refused.stderr);
        assert!(!refused.status.success(), "{plant}: the run used it");
        assert!(stderr.contains(&root.display().to_string()), "{stderr}");
        let owner_named = stderr.contains(&format!("belongs to user {squatter}"));
        let symlink_named = stderr.contains("is not a folder");
        assert!(owner_named || symlink_named, "{plant}: {stderr}");
        let _ = std::fs::remove_file(&root);
        let _ = std::fs::remove_dir(&root);
    }
}

/// A file under a run's name that another user made: before the start the supervisor refuses
/// with its path and owner; made mid-run, the run ends normally, with its whole summary.
#[test]
fn a_squatted_run_name_is_named_not_fatal_mid_run() {
    let mut stage = stage_or_skip!();
    let user = fresh_uid();
    let squatter = fresh_uid();
    stage.forget_root_of(user);
    let theirs = stage.folder_of(user);
    let test = TestRun::new("adv-squat");
    let junk = format!("/dev/shm/na_{}_junk", test.name);

    let planted = stage.user_shell(squatter, &format!("touch {junk}"));
    assert!(planted.status.success(), "{}", text(&planted.stderr));
    let refused = stage
        .as_user(user, &supervisor(&test, "2", &theirs.join("refused")))
        .output()
        .unwrap();
    let stderr = text(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("{junk}: belongs to user {squatter}")) && stderr.contains("--run"),
        "{stderr}"
    );
    let mut remove = Command::new("rm");
    remove.arg(&junk);
    assert!(stage.as_root(&remove).status().unwrap().success());

    let out = theirs.join("run");
    let mut run = test.spawn_logged(
        &mut stage.as_user(user, &supervisor(&test, "4", &out)),
        "supervisor",
    );
    test.wait_for_processes(&CHILDREN, START_TIMEOUT);
    let planted = stage.user_shell(squatter, &format!("touch {junk}"));
    assert!(planted.status.success(), "{}", text(&planted.stderr));
    let status = wait_bounded(&mut run, RUN_TIMEOUT, "supervisor");
    let (stdout, stderr) = test.log("supervisor");
    assert!(status.success(), "{stdout}{stderr}");
    assert!(stderr.contains(&junk), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    assert!(
        summary["restarts"].is_array() && summary["realtime"].is_object(),
        "{summary}"
    );
    wait_until(START_TIMEOUT, "the run's own files gone", || {
        staged_shm_files(&stage, &test) == [junk.clone()]
    });
}

/// Another user fills `/dev/shm` mid-run: the controller killed then is not restarted into a
/// SIGBUS (or a process of the loop that needs a new page dies of it, saying so); the supervisor
/// says why and stops the run, and the folder still has a summary that says so. A new run on the full `/dev/shm` is refused before it starts, leaving nothing.
#[test]
fn a_full_shared_memory_is_named_before_a_restart_and_a_start() {
    let stage = stage_or_skip!(Stage::with_shared_memory("96m"));
    let test = TestRun::new("adv-shm-full");
    let filler = fresh_uid();
    let mut run = start_root_run(&stage, &test, "30", &test.out());
    std::thread::sleep(Duration::from_millis(500));
    let filled = stage.user_shell(filler, "dd if=/dev/zero of=/dev/shm/filler bs=1M count=96");
    assert!(
        text(&filled.stderr).contains("No space left"),
        "{}",
        text(&filled.stderr)
    );
    send_signal(test.process("controller").unwrap(), libc::SIGKILL);
    let status = wait_bounded(&mut run, RUN_TIMEOUT, "supervisor");
    let (_, stderr) = test.log("supervisor");
    assert_eq!(status.code(), Some(1), "{stderr}");
    // Either the restart is refused for want of room, or a process of the loop touched a new
    // page first and died of SIGBUS: both say so and name /dev/shm.
    assert!(
        stderr.contains("/dev/shm") && stderr.contains("SIGBUS"),
        "{stderr}"
    );
    let summary = test.summary();
    assert_eq!(summary["completed"], false, "{summary}");
    assert!(
        summary["failure"]
            .as_str()
            .is_some_and(|f| f.contains("/dev/shm")),
        "{summary}"
    );

    let again = TestRun::new("adv-shm-start");
    let refused = stage
        .as_root(&supervisor(&again, "2", &again.out()))
        .output()
        .unwrap();
    let stderr = text(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("/dev/shm: only"), "{stderr}");
    assert!(!again.out().exists(), "a refused start made its folder");
    assert!(staged_shm_files(&stage, &again).is_empty());
}

/// The run folder's disk fills up mid-run: the logger says "No space left on device" (not the
/// MCAP writer's "I/O error from writing"), and the run ends with a summary.json that says what
/// happened, written into the room the supervisor kept back.
#[test]
fn a_full_disk_under_the_run_folder_is_named_and_the_summary_still_written() {
    let stage = stage_or_skip!();
    let test = TestRun::new("adv-disk-full");
    let disk = test.dir.path().join("disk");
    std::fs::create_dir(&disk).unwrap();
    let mut mount = Command::new("mount");
    mount
        .args(["-t", "tmpfs", "-o", "size=4m", "none"])
        .arg(&disk);
    assert!(stage.as_root(&mount).status().unwrap().success());
    let out = disk.join("run");
    let mut run = start_root_run(&stage, &test, "20", &out);
    let mut fill = Command::new("sh");
    fill.args([
        "-c",
        &format!("dd if=/dev/zero of={}/filler bs=64k", disk.display()),
    ]);
    let _ = stage.as_root(&fill).output().unwrap();
    let status = wait_bounded(&mut run, RUN_TIMEOUT, "supervisor");
    let (_, stderr) = test.log("supervisor");
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    let mut cat = Command::new("cat");
    cat.arg(out.join("summary.json"));
    let shown = stage.as_root(&cat).output().unwrap();
    let summary: serde_json::Value = serde_json::from_slice(&shown.stdout)
        .unwrap_or_else(|e| panic!("summary.json: {e}: {}", text(&shown.stderr)));
    assert_eq!(summary["completed"], false, "{summary}");
    assert!(summary["failure"].is_string(), "{summary}");
    assert!(summary["restarts"].is_array(), "{summary}");
}

/// A program of the set that this user may not reach (it lies in a folder the user cannot
/// enter, as a checkout in a 0700 home is to everyone else) is named as such, with the folder,
/// not as missing.
#[test]
fn a_program_the_user_cannot_reach_is_named_with_the_folder_it_cannot_enter() {
    let mut stage = stage_or_skip!();
    use std::os::unix::fs::PermissionsExt;
    let reachable = tempfile::tempdir().unwrap();
    std::fs::set_permissions(reachable.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let locked = tempfile::tempdir().unwrap();
    std::fs::set_permissions(locked.path(), std::fs::Permissions::from_mode(0o700)).unwrap();
    let staged = reachable_programs();
    for name in ["supervisor", "plant", "reference", "controller"] {
        std::fs::hard_link(staged.join(name), reachable.path().join(name)).unwrap();
    }
    std::fs::hard_link(staged.join("logger"), locked.path().join("logger")).unwrap();
    std::os::unix::fs::symlink(
        locked.path().join("logger"),
        reachable.path().join("logger"),
    )
    .unwrap();
    let user = fresh_uid();
    stage.forget_root_of(user);
    let theirs = stage.folder_of(user);
    let test = TestRun::new("adv-denied");
    let mut supervisor = Command::new(reachable.path().join("supervisor"));
    supervisor
        .current_dir(staged)
        .args(["configs/paper.toml", "--run", &test.name, "--duration", "1"])
        .arg("--out")
        .arg(theirs.join("run"));
    let out = stage.as_user(user, &supervisor).output().unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "logger: permission denied: this user (uid {user}) cannot enter {}",
            locked.path().display()
        )),
        "{stderr}"
    );
    assert!(!stderr.contains("not found next to"), "{stderr}");
}

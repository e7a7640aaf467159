//! The studies of docs/shards.md on a real Slurm: a private one-node cluster (Debian's
//! slurmctld, slurmd and munge, installed by `.ci/install-slurm`) started in a temporary folder
//! on loopback ports of its own, a study submitted with `docs/slurm-sweep.sh`, one task
//! cancelled before it ran and one while it ran, the submission run again as the docs say, and
//! the merged folder compared byte for byte with `sim` unsharded. The daemons it started are
//! stopped and no job is left behind, whatever the test's outcome. Where the cluster cannot be
//! started (not root, no packages), the test says why and is skipped. Also the docs' GNU
//! parallel line and Kubernetes commands, run as written.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::{assert_same_folder, binary, data_rows, repo_file, run_bounded, text, wait_until};

const LIMIT: Duration = Duration::from_secs(600);

/// The study of the docs' worked example: 60 runs of 200 s each (so that a task runs long
/// enough to be cancelled in the middle), in 4 shards.
const STUDY: [&str; 7] = [
    "configs/paper.toml",
    "--seeds",
    "0-59",
    "--set",
    "timing.duration_s=200",
    "--keep",
    "2",
];
const SHARDS: usize = 4;

/// Says why the test cannot run here and that it is skipped (never a silent pass): straight to
/// stderr, past the test harness's capture, so that it shows in every run.
fn skipped(why: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED: {why}");
}

/// The Debian packages (`.ci/install-slurm`), installed when missing (once for all the tests
/// here: two package installs at once would fight over dpkg's lock); why not, if they cannot be.
fn slurm_installed() -> Result<(), String> {
    static INSTALLED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    INSTALLED.get_or_init(install_slurm).clone()
}

fn install_slurm() -> Result<(), String> {
    // SAFETY: a plain syscall.
    if unsafe { libc::geteuid() } != 0 {
        return Err(
            "not root: a Slurm cluster (slurmd runs the jobs as root here) cannot be started"
                .into(),
        );
    }
    let output = Command::new(repo_file(".ci/install-slurm"))
        .output()
        .map_err(|e| format!(".ci/install-slurm: {e}"))?;
    if !output.status.success() {
        return Err(format!(
            ".ci/install-slurm failed: {}",
            text(&output.stderr).trim()
        ));
    }
    Ok(())
}

fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("a free loopback port");
    listener.local_addr().unwrap().port()
}

fn short_hostname() -> String {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname").expect("the host's name");
    name.trim().split('.').next().unwrap().to_string()
}

/// A one-node Slurm cluster of its own: munged, slurmctld and slurmd, with their state, logs
/// and sockets in a temporary folder. Dropped, it cancels every job and stops the daemons.
struct Cluster {
    dir: tempfile::TempDir,
    daemons: Vec<(&'static str, Child)>,
}

impl Cluster {
    fn start() -> Cluster {
        let dir = tempfile::tempdir().unwrap();
        let path = |name: &str| dir.path().join(name);
        for folder in ["munge", "state", "spool", "log"] {
            std::fs::create_dir(path(folder)).unwrap();
        }
        let mut key = vec![0u8; 1024];
        std::io::Read::read_exact(&mut std::fs::File::open("/dev/urandom").unwrap(), &mut key)
            .unwrap();
        std::fs::write(path("munge/munge.key"), key).unwrap();
        use std::os::unix::fs::PermissionsExt;
        let mode =
            |p: PathBuf, m: u32| std::fs::set_permissions(p, std::fs::Permissions::from_mode(m));
        mode(path("munge/munge.key"), 0o400).unwrap();
        mode(path("munge"), 0o711).unwrap();
        let host = short_hostname();
        let d = dir.path().display();
        let config = format!(
            "ClusterName=natest\n\
             SlurmctldHost={host}(127.0.0.1)\n\
             SlurmctldPort={}\n\
             SlurmdPort={}\n\
             AuthType=auth/munge\n\
             AuthInfo=socket={d}/munge/munge.sock\n\
             CredType=cred/munge\n\
             SlurmUser=root\n\
             SlurmdUser=root\n\
             StateSaveLocation={d}/state\n\
             SlurmdSpoolDir={d}/spool\n\
             SlurmctldPidFile={d}/slurmctld.pid\n\
             SlurmdPidFile={d}/slurmd.pid\n\
             SlurmctldLogFile={d}/log/slurmctld.log\n\
             SlurmdLogFile={d}/log/slurmd.log\n\
             ProctrackType=proctrack/linuxproc\n\
             TaskPlugin=task/none\n\
             SelectType=select/cons_tres\n\
             SelectTypeParameters=CR_Core_Memory\n\
             MpiDefault=none\n\
             MailProg=/bin/true\n\
             ReturnToService=2\n\
             JobAcctGatherType=jobacct_gather/none\n\
             AccountingStorageType=accounting_storage/none\n\
             MinJobAge=600\n\
             NodeName={host} NodeAddr=127.0.0.1 CPUs=2 Sockets=1 CoresPerSocket=2 ThreadsPerCore=1 RealMemory=2000 State=UNKNOWN\n\
             PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
            free_port(),
            free_port(),
        );
        std::fs::write(path("slurm.conf"), config).unwrap();
        let mut cluster = Cluster {
            dir,
            daemons: Vec::new(),
        };
        let socket = cluster.path("munge/munge.sock");
        cluster.daemon(
            "munged",
            Command::new("munged")
                .args(["--foreground", "--force"])
                .args(
                    [
                        ("socket", "munge/munge.sock"),
                        ("key-file", "munge/munge.key"),
                        ("log-file", "log/munged.log"),
                        ("pid-file", "munge/munged.pid"),
                        ("seed-file", "munge/munged.seed"),
                    ]
                    .map(|(option, file)| format!("--{option}={}", cluster.path(file).display())),
                ),
        );
        wait_until(LIMIT, "munged's socket", || socket.exists());
        let conf = cluster.path("slurm.conf");
        cluster.daemon(
            "slurmctld",
            Command::new("slurmctld")
                .arg("-D")
                .arg("-i")
                .arg("-f")
                .arg(&conf),
        );
        cluster.daemon(
            "slurmd",
            Command::new("slurmd")
                .arg("-D")
                .arg("-f")
                .arg(&conf)
                .args(["-N", &host]),
        );
        wait_until(LIMIT, "the node idle", || {
            let out = cluster.run(cluster.client("sinfo").args(["--noheader", "--format=%T"]));
            out.trim() == "idle"
        });
        cluster
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn daemon(&mut self, name: &'static str, command: &mut Command) {
        let log = std::fs::File::create(self.path(&format!("log/{name}.out"))).unwrap();
        let child = command
            .env("SLURM_CONF", self.path("slurm.conf"))
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("{name} starts: {e}"));
        self.daemons.push((name, child));
    }

    /// A client command (sbatch, squeue, ...) of this cluster.
    fn client(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut client = Command::new(program);
        client.env("SLURM_CONF", self.path("slurm.conf"));
        client
    }

    /// Runs a client command to its end; its stdout (panics, with its stderr, if it fails).
    fn run(&self, command: &mut Command) -> String {
        let output = run_bounded(command, LIMIT);
        assert!(
            output.status.success(),
            "{command:?}: {}",
            text(&output.stderr)
        );
        text(&output.stdout)
    }

    fn jobs(&self) -> String {
        self.run(self.client("squeue").args(["--noheader", "--format=%i %T"]))
    }

    fn wait_for_no_jobs(&self, what: &str) {
        wait_until(LIMIT, what, || self.jobs().trim().is_empty());
    }

    /// The daemons' logs, for a failure's message.
    fn logs(&self) -> String {
        ["slurmctld.log", "slurmd.log"]
            .iter()
            .map(|name| {
                std::fs::read_to_string(self.path(&format!("log/{name}"))).unwrap_or_default()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let jobs = self.jobs();
        let ids: Vec<&str> = jobs.lines().filter_map(|l| l.split(' ').next()).collect();
        if !ids.is_empty() {
            let _ = self.client("scancel").args(&ids).status();
            for _ in 0..300 {
                if self.jobs().trim().is_empty() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        }
        // slurmd first (it ends the job steps it runs), then the controller, then munged.
        for (_, child) in self.daemons.iter_mut().rev() {
            common::send_signal(child.id(), libc::SIGTERM);
            for _ in 0..100 {
                if child.try_wait().ok().flatten().is_some() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// `docs/slurm-sweep.sh` run from the repository root, with the study dir and the sim program.
fn submit(cluster: &Cluster, study_dir: &Path) -> String {
    let sim = PathBuf::from(env!("CARGO_BIN_EXE_sim"));
    cluster.run(
        cluster
            .client(repo_file("docs/slurm-sweep.sh"))
            .current_dir(repo_file(""))
            .arg("--sim")
            .arg(sim)
            .arg(study_dir)
            .arg(SHARDS.to_string())
            .arg("--")
            .args(STUDY),
    )
}

/// The array job's id in the script's report (`... as array 12)`).
fn array_id(report: &str) -> String {
    let after = report
        .split("as array ")
        .nth(1)
        .unwrap_or_else(|| panic!("{report}"));
    after.split(')').next().unwrap().to_string()
}

#[test]
fn a_study_on_a_real_slurm_recovers_from_cancelled_tasks_and_merges_to_the_unsharded_folder() {
    if let Err(why) = slurm_installed() {
        return skipped(&why);
    }
    let cluster = Cluster::start();
    let work = tempfile::tempdir().unwrap();
    let study = work.path().join("study");

    let report = submit(&cluster, &study);
    assert!(report.contains("4 submitted (0 1 2 3"), "{report}");
    let array = array_id(&report);
    // Task 3 is cancelled while it waits (one task runs at a time: each takes both CPUs), task 1
    // once it has written rows: its folder is then a shard killed mid-way.
    cluster.run(cluster.client("scancel").arg(format!("{array}_3")));
    let shard_1 = study.join("shard-1/sweep.csv");
    wait_until(LIMIT, "shard 1's first rows", || data_rows(&shard_1) >= 1);
    cluster.run(cluster.client("scancel").arg(format!("{array}_1")));
    cluster.wait_for_no_jobs("the first submission's jobs to end");
    let rows = data_rows(&shard_1);
    assert!(
        (1..15).contains(&rows) && !study.join("shard-1/sweep.png").exists(),
        "shard 1 cancelled mid-way: {rows} of 15 rows\n{}",
        cluster.logs()
    );
    assert!(!study.join("merged").exists(), "nothing merged yet");
    let merge_log = std::fs::read_dir(study.join("logs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("merge-")
        })
        .map(|p| std::fs::read_to_string(p).unwrap())
        .unwrap_or_default();
    assert!(
        merge_log.contains("not merged: shards 1 3 of 4 did not finish")
            && merge_log.contains("docs/slurm-sweep.sh"),
        "the merge says what is missing and how to go on: {merge_log}"
    );

    // As the docs say: the same command again.
    let report = submit(&cluster, &study);
    assert!(
        report.contains("2 finished") && report.contains("2 submitted (1 3"),
        "{report}"
    );
    cluster.wait_for_no_jobs("the second submission's jobs to end");
    let whole = work.path().join("whole");
    let output = run_bounded(binary("sim").args(STUDY).arg("--out").arg(&whole), LIMIT);
    assert!(output.status.success(), "{}", text(&output.stderr));
    assert!(
        study.join("merged/sweep.png").exists(),
        "{}",
        cluster.logs()
    );
    assert_same_folder(&whole, &study.join("merged"));

    let report = submit(&cluster, &study);
    assert!(report.contains("nothing to do"), "{report}");
    assert!(cluster.jobs().trim().is_empty(), "no job left behind");
}

#[test]
fn the_docs_run_exactly_this_study() {
    let docs = std::fs::read_to_string(repo_file("docs/shards.md")).unwrap();
    let line = format!(
        "docs/slurm-sweep.sh runs/slurm-demo {SHARDS} -- {}",
        STUDY.join(" ")
    );
    assert!(docs.contains(&line), "docs/shards.md shows `{line}`");
}

/// The GNU parallel line of docs/shards.md, and the study it runs.
const PARALLEL_LINE: &str = "parallel ./target/release/sim configs/nominal.toml --seeds 0-199 \
     --shard {}/4 --resume --out runs/parallel-demo/shard-{} ::: 0 1 2 3 && ./target/release/sim \
     merge runs/parallel-demo/shard-* --out runs/parallel-demo/merged";
const PARALLEL_STUDY: [&str; 3] = ["configs/nominal.toml", "--seeds", "0-199"];

/// Asserts that `merged` is what `sim` writes for [`PARALLEL_STUDY`] unsharded (into `work`).
fn assert_unsharded(merged: &Path, work: &Path) {
    let whole = work.join("whole");
    let output = run_bounded(
        binary("sim").args(PARALLEL_STUDY).arg("--out").arg(&whole),
        LIMIT,
    );
    assert!(output.status.success(), "{}", text(&output.stderr));
    assert_same_folder(&whole, merged);
}

#[test]
fn the_gnu_parallel_line_of_the_docs_gives_the_unsharded_folder() {
    let docs = std::fs::read_to_string(repo_file("docs/shards.md")).unwrap();
    assert!(
        docs.contains(PARALLEL_LINE),
        "docs/shards.md shows `{PARALLEL_LINE}`"
    );
    let has_parallel = || Command::new("parallel").arg("--version").output().is_ok();
    if !has_parallel()
        && let Err(why) = slurm_installed()
    {
        return skipped(&format!("GNU parallel is not installed and {why}"));
    }
    // The line as written, with this test's folder and the sim program under test.
    let work = tempfile::tempdir().unwrap();
    let study = work.path().join("parallel-demo");
    let sim = env!("CARGO_BIN_EXE_sim");
    let line = PARALLEL_LINE
        .replace("runs/parallel-demo", &study.display().to_string())
        .replace("./target/release/sim", sim);
    let output = run_bounded(
        Command::new("bash")
            .args(["-c", &line])
            .current_dir(repo_file(""))
            .stdin(Stdio::null()),
        LIMIT,
    );
    assert!(output.status.success(), "{line}: {}", text(&output.stderr));
    assert_unsharded(&study.join("merged"), work.path());
}

/// The `sh -c` commands of the docs' Kubernetes manifests: the shards' Job, then the merge's.
fn kubernetes_commands(docs: &str) -> Vec<String> {
    const START: &str = "command: [\"sh\", \"-c\", \"";
    docs.lines()
        .filter_map(|l| l.split_once(START))
        .map(|(_, rest)| {
            rest.strip_suffix("\"]")
                .expect("a command's end")
                .to_string()
        })
        .collect()
}

#[test]
fn the_kubernetes_commands_of_the_docs_give_the_unsharded_folder() {
    let docs = std::fs::read_to_string(repo_file("docs/shards.md")).unwrap();
    let commands = kubernetes_commands(&docs);
    assert_eq!(
        commands.len(),
        2,
        "the shard's and the merge's: {commands:?}"
    );
    let work = tempfile::tempdir().unwrap();
    let volume = work.path().join("study");
    let sh = |command: &str, index: Option<usize>| {
        let command = command
            .replace("/study", &volume.display().to_string())
            .replace("./target/release/sim", env!("CARGO_BIN_EXE_sim"));
        let mut shell = Command::new("sh");
        shell.args(["-c", &command]).current_dir(repo_file(""));
        if let Some(i) = index {
            shell.env("JOB_COMPLETION_INDEX", i.to_string());
        }
        let output = run_bounded(&mut shell, LIMIT);
        assert!(
            output.status.success(),
            "{command}: {}",
            text(&output.stderr)
        );
    };
    for index in 0..4 {
        sh(&commands[0], Some(index));
    }
    sh(&commands[1], None);
    assert_unsharded(&volume.join("merged"), work.path());
}

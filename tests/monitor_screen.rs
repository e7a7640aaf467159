//! The full-screen `monitor` under a real pseudo-terminal against real runs: it draws its charts,
//! ends with the run or on `q` / Ctrl-C, exits 0 and leaves the terminal as it found it (the
//! alternate screen left, the cursor shown), judged from the escape sequences it wrote.

mod common;

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::process::{Child, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{TestRun, binary, send_signal, wait_bounded, wait_until};

const PAPER: &str = "configs/paper.toml";
const ENTER_ALTERNATE: &str = "\x1b[?1049h";
const LEAVE_ALTERNATE: &str = "\x1b[?1049l";
const HIDE_CURSOR: &str = "\x1b[?25l";
const SHOW_CURSOR: &str = "\x1b[?25h";

/// The controlling side of a new pseudo-terminal of `columns` × `rows`, and its terminal's path.
fn open_pty(columns: u16, rows: u16) -> (File, String) {
    // SAFETY: plain libc calls on a descriptor this function owns; ptsname_r writes into `name`.
    unsafe {
        let master = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY);
        assert!(master >= 0, "posix_openpt failed");
        let master = OwnedFd::from_raw_fd(master);
        assert_eq!(libc::grantpt(master.as_raw_fd()), 0);
        assert_eq!(libc::unlockpt(master.as_raw_fd()), 0);
        let mut name = [0 as libc::c_char; 128];
        assert_eq!(
            libc::ptsname_r(master.as_raw_fd(), name.as_mut_ptr(), name.len()),
            0
        );
        let size = libc::winsize {
            ws_row: rows,
            ws_col: columns,
            ws_xpixel: 0,
            ws_ypixel: 0,
        };
        assert_eq!(
            libc::ioctl(
                master.as_raw_fd(),
                libc::TIOCSWINSZ,
                &size as *const libc::winsize
            ),
            0
        );
        let name = std::ffi::CStr::from_ptr(name.as_ptr())
            .to_string_lossy()
            .into_owned();
        (File::from(master), name)
    }
}

/// A full-screen monitor of the test's run in its own 120 × 36 pseudo-terminal.
struct ScreenMonitor {
    child: Child,
    keys: File,
    output: Arc<Mutex<Vec<u8>>>,
}

impl ScreenMonitor {
    fn start(test: &TestRun, label: &str) -> Self {
        let (master, terminal) = open_pty(120, 36);
        let slave = File::options()
            .read(true)
            .write(true)
            .open(&terminal)
            .expect("the pseudo-terminal opens");
        let mut command = binary("monitor");
        command
            .args(["--run", &test.name])
            .stdin(slave.try_clone().unwrap())
            .stdout(slave)
            .stderr(
                File::create(test.dir.path().join(format!("{label}.stderr"))).expect("log file"),
            );
        // SAFETY: setsid and ioctl are async-signal-safe; the child makes the terminal on its
        // stdin its controlling terminal, as a shell would.
        unsafe {
            command.pre_exec(|| {
                if libc::setsid() < 0 || libc::ioctl(0, libc::TIOCSCTTY, 0) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = command.spawn().expect("monitor starts");
        drop(command); // our copies of the terminal's side: the reader sees EOF when it exits
        let output = Arc::new(Mutex::new(Vec::new()));
        let mut reader = master.try_clone().unwrap();
        let sink = Arc::clone(&output);
        std::thread::spawn(move || {
            let mut chunk = [0u8; 8192];
            while let Ok(n) = reader.read(&mut chunk) {
                if n == 0 {
                    break;
                }
                sink.lock().unwrap().extend_from_slice(&chunk[..n]);
            }
        });
        ScreenMonitor {
            child,
            keys: master,
            output,
        }
    }

    fn output(&self) -> String {
        String::from_utf8_lossy(&self.output.lock().unwrap()).into_owned()
    }

    /// Waits until the charts have been drawn.
    fn wait_for_charts(&self) {
        wait_until(
            Duration::from_secs(20),
            "the monitor draws its charts",
            || {
                let shown = self.output();
                shown.contains("tracking error") && shown.contains("numbers")
            },
        );
    }

    fn press(&mut self, keys: &[u8]) {
        self.keys.write_all(keys).unwrap();
    }

    /// Waits for the exit; the status and everything written to the terminal (read to its end).
    fn finish(mut self, timeout: Duration) -> (ExitStatus, String) {
        let status = wait_bounded(&mut self.child, timeout, "monitor");
        // The reader gets the last bytes, then an error once no process holds the terminal.
        let started = Instant::now();
        let mut last = 0;
        while started.elapsed() < Duration::from_secs(2) {
            std::thread::sleep(Duration::from_millis(100));
            let now = self.output.lock().unwrap().len();
            if now == last {
                break;
            }
            last = now;
        }
        (status, self.output())
    }
}

/// The terminal was left as found: the alternate screen entered and left again, and the
/// cursor shown after it was last hidden.
fn assert_restored(output: &str) {
    let entered = output
        .find(ENTER_ALTERNATE)
        .expect("alternate screen entered");
    let left = output
        .rfind(LEAVE_ALTERNATE)
        .expect("alternate screen left");
    assert!(entered < left, "left before entering");
    assert!(
        output.rfind(ENTER_ALTERNATE) < Some(left),
        "re-entered the alternate screen"
    );
    let hidden = output
        .rfind(HIDE_CURSOR)
        .expect("the cursor was hidden to draw");
    assert!(
        output
            .rfind(SHOW_CURSOR)
            .is_some_and(|shown| shown > hidden),
        "the cursor is left hidden"
    );
}

fn stderr(test: &TestRun, label: &str) -> String {
    std::fs::read_to_string(test.dir.path().join(format!("{label}.stderr"))).unwrap_or_default()
}

fn start_supervisor(test: &TestRun, duration: &str) -> Child {
    let child = binary("supervisor")
        .args([PAPER, "--run", &test.name, "--duration", duration, "--out"])
        .arg(test.out())
        .stdout(Stdio::null())
        .spawn()
        .expect("supervisor starts");
    test.wait_for_processes(&["plant"], Duration::from_secs(20));
    child
}

#[test]
fn the_screen_ends_with_the_run_and_restores_the_terminal() {
    let test = TestRun::new("screen-end");
    let mut supervisor = start_supervisor(&test, "4");
    let monitor = ScreenMonitor::start(&test, "monitor");
    monitor.wait_for_charts();
    wait_bounded(&mut supervisor, Duration::from_secs(30), "supervisor");
    let (status, output) = monitor.finish(Duration::from_secs(10));
    assert!(status.success(), "{status}: {}", stderr(&test, "monitor"));
    assert_eq!(stderr(&test, "monitor"), "");
    assert_restored(&output);
    let left = output.rfind(LEAVE_ALTERNATE).unwrap();
    let finished = format!(
        "monitor: run `{}` finished after 400 of 400 ticks",
        test.name
    );
    assert!(
        output[left..].contains(&finished),
        "after leaving the screen: {:?}",
        &output[left..]
    );
    for panel in ["numbers", "command", "mean diag(P)", "round trip", "10.0"] {
        assert!(output.contains(panel), "no {panel:?} drawn");
    }
    test.assert_left_nothing();
}

#[test]
fn q_and_ctrl_c_leave_the_screen_mid_run_and_restore_the_terminal() {
    let test = TestRun::new("screen-keys");
    let mut supervisor = start_supervisor(&test, "60");
    let mut monitors = [
        (ScreenMonitor::start(&test, "q"), &b"+q"[..]),
        (ScreenMonitor::start(&test, "ctrl-c"), &b"-\x03"[..]),
    ];
    for (monitor, keys) in monitors.iter_mut() {
        monitor.wait_for_charts();
        monitor.press(keys);
    }
    for ((monitor, _), label) in monitors.into_iter().zip(["q", "ctrl-c"]) {
        let (status, output) = monitor.finish(Duration::from_secs(10));
        assert!(
            status.success(),
            "{label}: {status}: {}",
            stderr(&test, label)
        );
        assert_eq!(stderr(&test, label), "", "{label}");
        assert_restored(&output);
    }
    // The run went on without them; it ends on SIGINT as usual.
    assert!(
        test.process("plant").is_some(),
        "the run stopped with the monitors"
    );
    send_signal(supervisor.id(), libc::SIGINT);
    wait_bounded(&mut supervisor, Duration::from_secs(30), "supervisor");
}

//! IPC round trip over iceoryx2 as the process set uses it: a pose published with a wake-up
//! event, an echo node woken by a WaitSet that answers with a command, the answer awaited on its
//! listener. The echo node runs on a second thread with its own node (same code path as a
//! second process, without process start-up in the measurement).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use neuroadaptive::process::bus::{self, Publisher, RunName, Subscriber};
use neuroadaptive::wire::samples;

fn echo(run: RunName, ready: mpsc::Sender<()>, stop: Arc<AtomicBool>) {
    let node = bus::node(&run, "echo").expect("echo node");
    let poses = Subscriber::open(&node, &bus::POSE).expect("pose subscriber");
    let commands = Publisher::open(&node, &bus::COMMAND).expect("command publisher");
    let waitset = bus::waitset().expect("waitset");
    let _guard = poses.attach_to(&waitset).expect("attach");
    ready.send(()).expect("bench waits");
    while !stop.load(Ordering::SeqCst) {
        bus::wait_for_wakeup(&waitset, Duration::from_millis(50)).expect("wait");
        poses.drain_events().expect("drain");
        while let Some(pose) = poses.receive().expect("receive") {
            commands
                .send(samples::Command {
                    tick: pose.tick,
                    ..Default::default()
                })
                .expect("send");
        }
    }
}

fn round_trip(c: &mut Criterion) {
    let run = RunName::new(&format!("bench-ipc-{}", std::process::id())).expect("run name");
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let echo_thread = {
        let (run, stop) = (run.clone(), stop.clone());
        std::thread::spawn(move || echo(run, ready_tx, stop))
    };
    ready_rx.recv().expect("echo node ready");
    let node = bus::node(&run, "bench").expect("bench node");
    let poses = Publisher::open(&node, &bus::POSE).expect("pose publisher");
    let commands = Subscriber::open(&node, &bus::COMMAND).expect("command subscriber");
    let mut tick = 0u64;
    c.bench_function("ipc_round_trip_event_wakeup", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                tick += 1;
                let started = Instant::now();
                poses
                    .send(samples::Pose {
                        tick,
                        ..Default::default()
                    })
                    .expect("send");
                'answer: loop {
                    commands.wait(Duration::from_secs(1)).expect("wait");
                    while let Some(command) = commands.receive().expect("receive") {
                        if command.tick == tick {
                            break 'answer;
                        }
                    }
                }
                total += started.elapsed();
            }
            total
        })
    });
    stop.store(true, Ordering::SeqCst);
    echo_thread.join().expect("echo thread");
    drop((poses, commands, node));
    let _ = bus::remove_run_files(&run);
}

criterion_group!(benches, round_trip);
criterion_main!(benches);

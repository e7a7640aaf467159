#!/usr/bin/env python3
"""Stalls of the real controller process, measured from the run folders.

Each run is a real-time run of the process set (`supervisor`), 25 s, in which the controller
(or `--process`: the standby, plant, reference, logger or bridge) is frozen (SIGSTOP ...
SIGCONT) for LENGTH seconds at each of the moments (default 8 s, before the model change; 12.6
s, right after it; 20 s, late), or killed (SIGKILL, `--kill`: the supervisor restarts it; the
controller from its latest checkpoint). `--load` keeps both cores busy (two `yes > /dev/null`).
Per stall it reads trace.csv: the silent ticks, the largest |v| and |w| applied after the stall
(to the next stall or the end) against the run's own envelope (largest from 1 s to the first
stall), the ticks until |(e1, e2)| is back within its RMS over the second before the stall; and
per run whether it stayed bounded: it ran to its end without diverging (summary.json's
`run_state` is `finished`).

    python3 examples/freeze_study.py [--config FILE] [--seeds 0-4] [--lengths 0.3,1,2]
        [--moments 8,12.6,20] [--kill] [--load] [--bin target/release] [--out DIR]
        [--process controller|standby|plant|reference|logger|bridge] [--duration S]

Per run it also prints what the run cost as its summary.json counts it: deadline misses, ticks
without a row, rows without their reference, ticks the controller did not answer, and whose
command the plant applied (controller, standby, held, braked).

Prints one markdown row per (length, moment): bounded runs, worst |v| and |w| after the stall
(worst envelope), median recovery ticks, and the worst jump at the switch back (|Δv|, |Δω|
between the last tick the controller did not answer and the first it did: with a
`[supervision.standby]`, from the standby's command to the controller's) against the law's
largest tick-to-tick step over the run's undisturbed part (1 s to the first stall, which is
before the model change). Run folders go to DIR (default runs/freeze-study-PID).
"""

import argparse
import csv
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import time

SILENT = 1 << 10


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="configs/paper.toml")
    p.add_argument("--seeds", default="0-4")
    p.add_argument("--lengths", default="0.3,1,2")
    p.add_argument("--moments", default="8,12.6,20")
    p.add_argument("--kill", action="store_true")
    p.add_argument("--load", action="store_true")
    p.add_argument("--bin", default="target/release")
    p.add_argument("--out", default=f"runs/freeze-study-{os.getpid()}")
    p.add_argument("--process", default="controller",
                   choices=["controller", "standby", "plant", "reference", "logger", "bridge"])
    p.add_argument("--duration", type=float, default=25.0)
    args = p.parse_args()
    first, _, last = args.seeds.partition("-")
    args.seeds = list(range(int(first), int(last or first) + 1))
    args.lengths = [0.0] if args.kill else [float(x) for x in args.lengths.split(",")]
    args.moments = [float(x) for x in args.moments.split(",")]
    return args


def process_pid(run, process):
    """The pid of the run's `process` (controller, standby, plant, reference, logger, bridge),
    or None."""
    program = "controller" if process == "standby" else process
    out = subprocess.run(["pgrep", "-af", f"/{program} .*--run {run}( |$)"], capture_output=True, text=True)
    for line in out.stdout.splitlines():
        pid, _, args = line.partition(" ")
        if (process == "standby") == ("--standby" in args.split()):
            return int(pid)
    return None


def wait_for(predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise SystemExit("timed out waiting for the run to start")


def one_run(args, seed, length, folder, run):
    supervisor = subprocess.Popen(
        [os.path.join(args.bin, "supervisor"), args.config, "--run", run, "--seed", str(seed), "--out", folder,
         "--duration", str(args.duration)] + (["--remote", f"tcp/127.0.0.1:{17000 + os.getpid() % 1000}"]
                                              if args.process == "bridge" else []),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(lambda: os.path.exists(os.path.join(folder, "trace.csv")) and process_pid(run, args.process), 60)
    # The plant starts last: tick 0 is when the trace gets its first row.
    started = time.monotonic()
    for moment in args.moments:
        time.sleep(max(0.0, started + moment - time.monotonic()))
        pid = process_pid(run, args.process)
        if pid is None:
            continue
        if args.kill:
            os.kill(pid, signal.SIGKILL)
        else:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(length)
            os.kill(pid, signal.SIGCONT)
    supervisor.wait(timeout=120)
    with open(os.path.join(folder, "trace.csv")) as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    with open(os.path.join(folder, "summary.json")) as f:
        summary = json.load(f)
    return rows, summary


def stretches(rows):
    """(first, end) of each run of silent ticks."""
    out, start = [], None
    for i, r in enumerate(rows):
        silent = int(r["flags"]) & SILENT
        if silent and start is None:
            start = i
        if not silent and start is not None:
            out.append((start, i))
            start = None
    return out


def largest(rows, key):
    return max((abs(r[key]) for r in rows), default=0.0)


def largest_step(rows, key):
    return max((abs(b[key] - a[key]) for a, b in zip(rows, rows[1:])), default=0.0)


def analyse(rows, period, min_silent):
    """The stalls caused here: silent stretches of at least `min_silent` ticks (under load a
    controller can also miss a tick or two on its own; those are not stalls of the study)."""
    second = round(1 / period)
    gaps = [(start, end) for start, end in stretches(rows) if end - start >= min_silent]
    envelope_rows = rows[second:gaps[0][0]] if gaps else rows[second:]
    envelope = (largest(envelope_rows, "v"), largest(envelope_rows, "w"),
                largest_step(envelope_rows, "v"), largest_step(envelope_rows, "w"))
    results = []
    for i, (start, end) in enumerate(gaps):
        until = gaps[i + 1][0] if i + 1 < len(gaps) else len(rows)
        after = rows[end:until]
        before = rows[max(0, start - second):start]
        rms = math.sqrt(sum(r["e1"] ** 2 + r["e2"] ** 2 for r in before) / max(1, len(before)))
        back = next((j for j, r in enumerate(after) if math.hypot(r["e1"], r["e2"]) <= rms), None)
        switch = rows[end - 1:end + 1]
        results.append({"silent": end - start, "v": largest(after, "v"), "w": largest(after, "w"), "back": back,
                        "jump_v": largest_step(switch, "v"), "jump_w": largest_step(switch, "w")})
    return envelope, results


def main():
    args = parse_args()
    os.makedirs(args.out, exist_ok=True)
    load = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(2)] if args.load else []
    table = {}
    try:
        for length in args.lengths:
            for seed in args.seeds:
                run = f"fz{os.getpid() % 100000}-{seed}-{int(length * 10)}"
                folder = os.path.join(args.out, run)
                rows, summary = one_run(args, seed, length, folder, run)
                # A kill's gap is the restart's (a few ticks); a freeze's about its length.
                min_silent = 3 if args.kill else max(3, round(0.5 * length / 0.01))
                envelope, stalls = analyse(rows, 0.01, min_silent)
                # Bounded: the run went to its end without diverging (a 2 s stall alone takes the
                # robot further than the summary's 0.5 m `bounded` limit).
                bounded = summary.get("run_state") == "finished"
                for moment, stall in zip(args.moments, stalls):
                    table.setdefault((length, moment), []).append((bounded, envelope, stall))
                sources = summary.get("command_sources", {})
                print(f"seed {seed} length {length}: misses {summary.get('deadline_misses')}, "
                      f"rows missing {summary.get('missing_ticks')}, "
                      f"without reference {summary.get('reference_not_received_ticks')}, "
                      f"controller silent {summary.get('flag_counts', {}).get('controller_silent')}, "
                      f"caught up {summary.get('flag_counts', {}).get('caught_up')}, "
                      f"sources {sources}, rows {len(rows)}", file=sys.stderr)
                print(f"seed {seed} length {length}: bounded {bounded}, envelope {envelope[0]:.2f}/{envelope[1]:.2f}, "
                      f"largest step {envelope[2]:.3f}/{envelope[3]:.3f}, "
                      f"stalls {[(s['silent'], round(s['v'], 2), round(s['w'], 2), s['back'], round(s['jump_v'], 3), round(s['jump_w'], 3)) for s in stalls]}",
                      file=sys.stderr)
    finally:
        for p in load:
            p.kill()
    what = "kill and restart" if args.kill else "freeze"
    print(f"{args.config}, {what}, {'both cores busy' if args.load else 'idle'}, seeds {args.seeds[0]}-{args.seeds[-1]}")
    print("| stall | at | bounded | silent ticks (max) | max abs v after (envelope) | max abs w after (envelope) | ticks back within pre-stall RMS (median) | switch-back jump abs dv / dw, worst (law's largest step) |")
    print("|---|---|---|---|---|---|---|---|")
    for (length, moment), cases in sorted(table.items()):
        backs = sorted(s["back"] for _, _, s in cases if s["back"] is not None)
        print(f"| {'kill' if args.kill else f'{length} s'} | {moment} s | {sum(b for b, _, _ in cases)}/{len(cases)} "
              f"| {max(s['silent'] for _, _, s in cases)} "
              f"| {max(s['v'] for _, _, s in cases):.2f} ({max(e[0] for _, e, _ in cases):.2f}) "
              f"| {max(s['w'] for _, _, s in cases):.2f} ({max(e[1] for _, e, _ in cases):.2f}) "
              f"| {backs[len(backs) // 2] if backs else 'never'} "
              f"| {max(s['jump_v'] for _, _, s in cases):.2f} / {max(s['jump_w'] for _, _, s in cases):.2f} "
              f"({max(e[2] for _, e, _ in cases):.2f} / {max(e[3] for _, e, _ in cases):.2f}) |")


if __name__ == "__main__":
    main()

#!/usr/bin/env bash
# What `balloon launch --foxglove` costs the loop (docs/foxglove.md, "Cost").
# Table 1: the realtime rig (config/rig-realtime-g5.toml, 2001 ticks at
# 1.6 kHz) REPS times each, interleaved: without --foxglove; with it and one
# reading client; with it and one client that never reads
# (tests/foxglove_client.py `stall`: a 4 KiB receive buffer); with a reading
# client at output.foxglove_rate = 10000 (every tick sent). Table 2: the
# stall test's run (tests/loops/foxglove.rs: 20 001 ticks, every tick sent, about
# 5 MB to each client, a stalled and a reading client at once) against the
# same run without --foxglove, LONG_REPS times each. Late and missing
# answers min–max over the runs, faults (two or more ticks in a row without
# an answer), and the CPU of the live view's two threads (`foxglove-feed`,
# which reads the telemetry, and `foxglove`, the server's runtime) from
# /proc/<pid>/task/<tid>/schedstat over the launch, per second of the run.
# The clients start 0.7 s before the launch (Python's start-up is then over)
# and run at nice 19, as a viewer on another machine would not take the
# rig's cores.
# Usage: benches/foxglove.sh [OUT_DIR] [REPS] [LONG_REPS]   (prints Markdown tables)
# BALLOON_PYTHON: a Python with `websockets` (default target/python/bin/python,
# which scripts/test sets up).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/bench-foxglove}
reps=${2:-5}
long_reps=${3:-3}
py=${BALLOON_PYTHON:-target/python/bin/python}
cargo build --release -q
mkdir -p "$out"
python3 - "$out" "$reps" "$long_reps" "$py" <<'PY'
import glob, json, os, socket, subprocess, sys, time

out, reps, long_reps, py = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
RIG = "config/rig-realtime-g5.toml"
ALL = ["--set", "output.foxglove_rate=10000"]
LONG = ["--set", "run.duration=10000"]
# Launch arguments, and the clients (None: no --foxglove).
MODES = {
    "off": ([], None),
    "read": ([], [["read"]]),
    "stall": ([], [["stall"]]),
    "read-all": (ALL, [["read"]]),
    "long-off": (LONG, None),
    "long-stall": (LONG + ALL, [["stall"], ["read"]]),
}
NAMES = {
    "off": "off",
    "read": "on, 1 reading client",
    "stall": "on, 1 client that never reads",
    "read-all": "on, 1 reading client, every tick (`output.foxglove_rate = 10000`)",
    "long-off": "off",
    "long-stall": "on, every tick, 1 client that never reads and 1 reading client",
}


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def threads_cpu(pid):
    """CPU ns of each thread of pid, by thread name."""
    cpu = {}
    for task in glob.glob(f"/proc/{pid}/task/*"):
        try:
            name = open(f"{task}/comm").read().strip()
            ns = int(open(f"{task}/schedstat").read().split()[0])
        except OSError:
            continue
        cpu[(os.path.basename(task), name)] = ns
    return cpu


def launch(label, mode):
    sets, clients = MODES[mode]
    d = f"{out}/{label}"
    args = ["target/release/balloon", "launch", "--scene", RIG, "--instance", f"bench-fg-{label}-{os.getpid()}",
            "--out", d] + sets
    started = []
    if clients is not None:
        addr = f"127.0.0.1:{free_port()}"
        args += ["--foxglove", addr]
        for i, c in enumerate(clients):
            started.append(subprocess.Popen([py, "tests/foxglove_client.py", f"ws://{addr}"] + c,
                                            stdin=subprocess.PIPE, stdout=open(f"{d}.{c[0]}.json", "w")))
        time.sleep(0.7)
    p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=open(f"{d}.log", "w"))
    seen = {}
    while p.poll() is None:
        seen.update(threads_cpu(p.pid))
        time.sleep(0.02)
    for c in started:
        c.stdin.close()
        c.wait()
    live = sum(ns for (_, name), ns in seen.items() if name.startswith("foxglove"))
    json.dump({"live_cpu_ns": live, "exit": p.returncode}, open(f"{d}.cpu.json", "w"))


def table(title, modes, n):
    print(title)
    print()
    print("| --foxglove | late answers min–max | missing min–max | faults min–max | lateness p99 µs, median run "
          "| plant CPU | live view CPU, % of a core | states read (reading client) | states through (stalled client) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mode in modes:
        runs = [f"{out}/{mode}-{r}" for r in range(1, n + 1)]
        s = [json.load(open(f"{d}/summary.json")) for d in runs]
        cpu = [json.load(open(f"{d}.cpu.json")) for d in runs]
        assert all(c["exit"] == 0 for c in cpu), mode
        rt = [x["realtime"] for x in s]
        span = lambda v: f"{min(v)}–{max(v)}"
        p99 = sorted(x["lateness_ns"]["p99"] for x in rt)[len(rt) // 2] / 1000
        plant = sorted(x["cpu_share"] for x in rt)[len(rt) // 2]
        share = [100 * c["live_cpu_ns"] / 1e9 / x["wall_seconds"] for c, x in zip(cpu, s)]
        live = "–" if MODES[mode][1] is None else f"{min(share):.1f}–{max(share):.1f}"
        clients = [c[0] for c in MODES[mode][1] or []]
        read = through = "–"
        if "read" in clients:
            read = span([len(json.load(open(f"{d}.read.json"))["messages"]["/balloon/state"]) for d in runs])
        if "stall" in clients:
            through = span([len(json.load(open(f"{d}.stall.json"))["states"]) for d in runs])
        print(f"| {NAMES[mode]} | {span([x['late_commands'] for x in rt])} | {span([x['missing_commands'] for x in rt])} "
              f"| {span([len(x['faults']) for x in s])} | {p99:.1f} | {plant:.2f} | {live} | {read} | {through} |")
    print()


short = ["off", "read", "stall", "read-all"]
for r in range(1, reps + 1):
    for mode in short:
        launch(f"{mode}-{r}", mode)
for r in range(1, long_reps + 1):
    for mode in ["long-off", "long-stall"]:
        launch(f"{mode}-{r}", mode)
table(f"Realtime, {RIG} (2001 ticks at 1.6 kHz), {reps} runs each:", short, reps)
table(f"The stall test's run: {RIG} with run.duration = 10000 (20 001 ticks, 12 s), {long_reps} runs each:",
      ["long-off", "long-stall"], long_reps)
PY

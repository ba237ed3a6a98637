#!/usr/bin/env bash
# The CPU share of `balloon monitor` attached to a running loop
# (docs/monitor.md): the monitor in an 80x24 tmux terminal, `balloon launch`
# with the given arguments, the monitor's utime + stime from /proc/<pid>/stat
# over SECONDS from 4 s in, and the screen then (capture-INSTANCE.txt).
#
#   benches/monitor_cpu.sh INSTANCE SECONDS [launch arguments...]
#   benches/monitor_cpu.sh rtdoc 10 --scene config/rig-realtime-g5.toml --set run.duration=20000
#
# The launch must outlast 4 s + SECONDS. BALLOON_BIN_DIR: the binaries
# (default target/release; build the workspace first).
set -euo pipefail
cd "$(dirname "$0")/.."
instance=$1 secs=$2
shift 2
bin=${BALLOON_BIN_DIR:-target/release}/balloon
server="monitor-cpu-$instance"
conf=$(mktemp) out=$(mktemp -d)
trap 'tmux -L "$server" kill-server 2>/dev/null || true; rm -rf "$conf" "$out"' EXIT
printf 'set -g status off\n' > "$conf"
tmux -L "$server" -f "$conf" new-session -d -s main -x 80 -y 24 -- "$bin" monitor --instance "$instance"
"$bin" launch --instance "$instance" --out "$out" "$@" > /dev/null 2>&1 &
launch=$!
sleep 4
pid=$(tmux -L "$server" display -p -t main '#{pane_pid}')
ticks() { awk '{ sub(/.*\) /, ""); print $12 + $13 }' "/proc/$pid/stat"; }
c0=$(ticks) t0=$(date +%s.%N)
sleep "$secs"
c1=$(ticks) t1=$(date +%s.%N)
tmux -L "$server" capture-pane -p -t main > "capture-$instance.txt"
awk -v c="$((c1 - c0))" -v hz="$(getconf CLK_TCK)" -v w="$(echo "$t1 - $t0" | bc)" \
  'BEGIN { printf "balloon monitor: %.1f %% of a core over %.1f s\n", 100 * c / hz / w, w }'
wait "$launch" || true

#!/usr/bin/env bash
# docs/performance.md's issue-15 benchmark, the three runs back to back: swarm-255 flown with no
# view, with --view and no browser, and with --view and headless Chromium watching
# (scripts/view_watch.py: as nobody at nice 19). Each run prints the load average before it and
# its figures from summary.json: the tick's wall time, its thread's own CPU time, late ticks,
# the lowest setpoint rate, datagrams dropped.
#   ./scripts/swarm255_bench.sh [BINARY] [ROUNDS]        (default ./target/release/quadform, 1)
# Extra `quadform fly` arguments (e.g. moved ports when another simulator holds the defaults)
# come from FLY_ARGS: FLY_ARGS="--offboard-bind-base 24580 --offboard-remote-base 24540
# --gcs-bind-base 28570 --gcs-remote-port 24550" ./scripts/swarm255_bench.sh
set -u
bin=${1:-./target/release/quadform}
rounds=${2:-1}
here=$(cd "$(dirname "$0")" && pwd)
mission="$here/../mission/swarm-255.toml"
report() {
    python3 - "$1" <<'EOF'
import json, sys
try:
    c = json.load(open(sys.argv[1] + "/summary.json"))["commander"]
except Exception as e:
    print(f"  no summary.json ({e})"); sys.exit(0)
t, u = c["tick_us"], c.get("tick_cpu_us") or {}
cpu = f"; its CPU p50 {u['p50']/1e3:.2f} ms, p99 {u['p99']/1e3:.2f} ms" if u else ""
print(f"  tick p50 {t['p50']/1e3:.2f} ms, p95 {t['p95']/1e3:.2f} ms, p99 {t['p99']/1e3:.2f} ms, max {t['max']/1e3:.2f} ms{cpu};"
      f" late ticks {c['late_ticks']}; lowest {c['setpoint_rate_hz_min']:.2f} Hz; dropped {c['datagrams_dropped']}")
EOF
}
fly() { # NAME, then extra arguments
    local name=$1; shift
    echo "$name: $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
    # shellcheck disable=SC2086
    "$bin" fly "$mission" --out "/tmp/sw255-$name" --log "/tmp/sw255-$name.tlog" -q ${FLY_ARGS:-} "$@"
    echo "  exit $?"
    report "/tmp/sw255-$name"
}
for r in $(seq 1 "$rounds"); do
    fly "noview-$r"
    fly "view-$r" --view 127.0.0.1:32596
    "$here/view_watch.py" http://127.0.0.1:32597/ 40 > "/tmp/sw255-watch-$r.txt" 2>&1 &
    watcher=$!
    fly "watched-$r" --view 127.0.0.1:32597
    wait "$watcher"
    echo "  the page: $(tail -n 1 "/tmp/sw255-watch-$r.txt")"
done

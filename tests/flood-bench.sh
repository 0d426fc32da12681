#!/bin/bash
# A live-post flood's effect on the loop's timing, measured: ROUNDS pairs of 10 s realtime
# runs of the paper's scenario, one quiet and one under a flood of 80 000 posts at 10 kHz
# (arm goto --repeat, pinned to CPU 0, the loop's processes on CPU 1), alternated so the
# machine's noise falls on both alike. Prints each run's tick jitter, missed deadlines and
# post counts from its summary.json. Usage: tests/flood-bench.sh [ROUNDS] (default 3).
# Needs the built binaries (cargo build --release --workspace --bins).
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
one() { # tag, flood (0/1)
    local d="flood-$$-$1" out="$work/$1"
    ./launch.sh --no-build --domain "$d" --duration 10 --out "$out" > "$out.log" 2>&1 &
    local pid=$!
    for _ in $(seq 100); do ./target/release/arm nodes "$d" 2>/dev/null | grep -q monitor && break; sleep 0.1; done
    sleep 1
    if [ "$2" = 1 ]; then
        taskset -c 0 ./target/release/arm goto 0.2 --in 2 --domain "$d" --repeat 80000 --rate-hz 10000 > "$out.post" 2>&1 || true
    fi
    wait "$pid"
    python3 - "$1" "$out/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[2]))
r = s["realtime"]; j = r["tick_jitter_us"]
print(f"{sys.argv[1]:8} jitter p50 {j['p50_us']:8.1f} p99 {j['p99_us']:8.1f} max {j['max_us']:9.1f} µs  missed {r['missed_deadlines']:5}  posts {s.get('posts')}")
PY
}
for i in $(seq "$rounds"); do one "quiet$i" 0; one "flood$i" 1; done

#!/usr/bin/env bash
# Two builds of the stack side by side on this machine: the paper's Tc = 3 run at the
# launcher's defaults (realtime clock, 10 s), alternating A, B, A, B… for ROUNDS rounds,
# so both see the same machine; prints each round's tick jitter, state → plant latency,
# missed deadlines and the processes' CPU, then the median of each column per build.
#
#   tests/ab-realtime.sh OLD_CHECKOUT NEW_CHECKOUT [ROUNDS]
#
# Each checkout must have its release binaries built (cargo build --release --workspace
# --bins in it). Only the ratios of one invocation mean anything: the machine is shared.
set -euo pipefail
a=${1:?usage: tests/ab-realtime.sh OLD_CHECKOUT NEW_CHECKOUT [ROUNDS]}
b=${2:?usage: tests/ab-realtime.sh OLD_CHECKOUT NEW_CHECKOUT [ROUNDS]}
rounds=${3:-5}
for dir in "$a" "$b"; do
  [ -x "$dir/target/release/arm" ] || { echo "ab-realtime: $dir/target/release/arm is not built" >&2; exit 2; }
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for r in $(seq 1 "$rounds"); do
  for side in A B; do
    dir=$a; [ "$side" = B ] && dir=$b
    out="$work/$side-$r"
    (cd "$dir" && ./launch.sh --no-build --duration 10 --out "$out" >"$out.stdout" 2>"$out.stderr") \
      || { echo "ab-realtime: round $r, $side ($dir) failed: see below" >&2; tail -5 "$out.stderr" >&2; exit 1; }
    echo "ab-realtime: round $r/$rounds, $side done" >&2
  done
done
python3 - "$work" "$rounds" "$a" "$b" <<'EOF'
import json, re, statistics, sys
work, rounds, a, b = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
def figures(side, r):
    s = json.load(open(f"{work}/{side}-{r}/summary.json"))["realtime"]
    cpu = sum(float(m) for m in re.findall(r": cpu ([0-9.]+) s", open(f"{work}/{side}-{r}.stderr").read()))
    return [s["tick_jitter_us"]["p50_us"], s["tick_jitter_us"]["p99_us"], s["latency_state_to_plant_us"]["p50_us"],
            s["latency_state_to_plant_us"]["p99_us"], s["missed_deadlines"], cpu]
cols = ["jitter p50 µs", "jitter p99 µs", "state→plant p50 µs", "state→plant p99 µs", "missed", "CPU s (4 processes)"]
print(f"A = {a}\nB = {b}\n")
print("| round | build | " + " | ".join(cols) + " |")
print("|---|---|" + "---|" * len(cols))
rows = {"A": [], "B": []}
for r in range(1, rounds + 1):
    for side in "AB":
        f = figures(side, r)
        rows[side].append(f)
        print(f"| {r} | {side} | " + " | ".join(f"{x:.1f}" if isinstance(x, float) else str(x) for x in f) + " |")
for side in "AB":
    med = [statistics.median(c) for c in zip(*rows[side])]
    print(f"| median | {side} | " + " | ".join(f"{x:.1f}" for x in med) + " |")
EOF

#!/usr/bin/env bash
# Runs the whole stack: builds the release binaries a run starts when needed (cargo's
# progress shows), then hands every option to `arm run`, the supervisor. `./launch.sh
# --help` lists them. What a run does not start (the bridge and Zenoh of a split run, the
# Dynamixel tools, the live view) is built when an option asks for it; the other tools
# (arm top, report, sweep, bench) by ./test.sh or `cargo build --release -p PACKAGE`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# The packages of a run's processes (arm, controller, gate, monitor, plant), and the one
# that keeps their crates' features those of the whole workspace (.ci/features-agree).
RUN_PACKAGES="launcher controller trigger monitor plant aligned-features"
build=1
args=()
extra=()
config=""
previous=""
for a in "$@"; do
  if [ "$a" = --no-build ]; then build=0; else args+=("$a"); fi
  case "$a" in
    --side | --side=*) extra+=(bridge) ;;                       # a split run's bridge
    --view | --view=*) extra+=(viewer) ;;                       # the live view (arm-view)
    *dxl-emulator* | *plant-dynamixel*) extra+=(dynamixel) ;;   # the emulated or the real servo
    --config=*) config="${a#--config=}" ;;
  esac
  [ "$previous" = --config ] && config="$a"
  previous="$a"
done
# A chain file's joints are driven by its bus host (plant-dynamixel-bus).
for f in "$config" "$root/$config"; do
  if [ -n "$config" ] && [ -f "$f" ] && grep -q '^\[\[joints\]\]' "$f"; then extra+=(dynamixel); break; fi
done
if [ "$build" = 1 ]; then
  packages=()
  for p in $RUN_PACKAGES "${extra[@]}"; do packages+=(-p "$p"); done
  # With the bridge or the Dynamixel tools, their crates' features too (.ci/features-agree).
  [ "${#extra[@]}" -gt 0 ] && packages+=(--features aligned-features/side)
  echo "launch.sh: cargo build --release of what the run starts (the first time on a fresh clone: a few minutes)" >&2
  (cd "$root" && cargo build --release "${packages[@]}" --bins) || { echo "launch.sh: the build failed" >&2; exit 1; }
fi
exec "$root/target/release/arm" run "${args[@]}"

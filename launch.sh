#!/usr/bin/env bash
# Runs the whole stack: builds the release binaries when needed (cargo's progress shows),
# then hands every option to `arm run`, the supervisor. `./launch.sh --help` lists them.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
build=1
args=()
for a in "$@"; do
  if [ "$a" = --no-build ]; then build=0; else args+=("$a"); fi
done
if [ "$build" = 1 ]; then
  echo "launch.sh: cargo build --release (the first time on a fresh clone: about 8 minutes)" >&2
  (cd "$root" && cargo build --release --bins) || { echo "launch.sh: the build failed" >&2; exit 1; }
fi
exec "$root/target/release/arm" run "${args[@]}"

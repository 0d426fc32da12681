#!/usr/bin/env bash
# The soak of the test command: a fresh clone of this repository's HEAD in DIR (default
# /tmp/arm-soak), then ./test.sh QUIET times in a row, then HOGGED times more beside a busy
# loop on each core. One line per run in DIR/tally.txt; each run's output in DIR/runN.log.
#   tests/soak.sh [DIR] [QUIET=10] [HOGGED=5]
set -uo pipefail
dir=${1:-/tmp/arm-soak}
quiet=${2:-10}
hogged=${3:-5}
rm -rf "$dir" && git clone -q "$(git -C "$(dirname "$0")" rev-parse --show-toplevel)" "$dir" || exit 1
cd "$dir"
cores=$(nproc)
for i in $(seq 1 $((quiet + hogged))); do
  hogs=()
  if [ "$i" -gt "$quiet" ]; then
    for _ in $(seq 1 "$cores"); do sh -c 'while :; do :; done' & hogs+=($!); done
  fi
  start=$(date +%s)
  ./test.sh >"run$i.log" 2>&1
  rc=$?
  [ ${#hogs[@]} -gt 0 ] && kill "${hogs[@]}"
  summary=$(grep -E '^ +Summary' "run$i.log" | tail -1)
  echo "run $i rc=$rc $(($(date +%s) - start)) s ${hogs:+with ${#hogs[@]} CPU hogs} $summary" | tee -a tally.txt
done

#!/usr/bin/env bash
# Runs the whole stack: monitor, gate, controller and plant as separate processes
# in a fresh iceoryx2 domain; prints the monitor's report; stops everything on Ctrl-C.
set -uo pipefail

usage() {
  cat <<'EOF'
Usage: ./launch.sh [options]

Runs plant, controller, gate and monitor as four processes over iceoryx2 shared
memory, waits for the run to end and prints the monitor's report.
Default: the paper's Tc = 3 s scenario, realtime clock, 20 s.

Options:
  --config FILE        scenario file (default config/paper-tc3.toml)
  --clock CLOCK        realtime (wall-clock ticks, default) or stepped (lockstep,
                       bit-identical to `sim`, as fast as the processes go)
  --tc S               predefined-time constant Tc, s (settling bound 2*Tc)
  --rule RULE          relative | fixed | periodic
  --threshold NM       fixed-rule threshold m, N*m
  --duration S         run length, s
  --sample-period S    sample period h, s
  --substeps N         RK4 sub-steps per sample (simulated arm)
  --q0 RAD             initial joint angle q(0), rad
  --q-dot0 RAD_S       initial joint velocity q'(0), rad/s
  --wait-readers-s S   how long the plant waits for the other processes before
                       tick 0, s (default 10)
  --step-timeout-s S   how long the plant waits for the gate to finish a tick
                       (stepped) or confirm the last one, s (default 10)
  --spin-us US         realtime: the plant wakes US before each tick and
                       busy-waits to the deadline (default 0: sleeps to it).
                       Costs US per period of one core's CPU; trims the
                       timer's wake-up lateness (README, "Against the
                       machine's own limits")
  --out DIR            write the run's records there (default out/<domain>):
                       summary.json, trace.csv, events.csv, run.mcap, and
                       config/iceoryx2.toml, the domain's iceoryx2 config for
                       outside readers (`cd DIR && iox2 service list`)
  --domain NAME        iceoryx2 domain (default: a fresh one per run)
  --pin CPUS           pin every process to these CPUs (taskset list, e.g. 1),
                       `auto` (default: plant, controller and gate on the last
                       CPU, the monitor on the others) or `none`. On the 2-core
                       machines measured, one shared core halves the
                       sensor-to-actuation latency and makes the stepped clock
                       5x faster (README, "Pinning")
  --rt-priority P      realtime clock: run plant, controller and gate under
                       SCHED_FIFO priorities P, P+1, P+2 (P in 1-97), `auto`
                       (default: 50 when permitted, else none) or `none`. The
                       monitor stays SCHED_OTHER: it is off the control loop
  --cpu-latency-us US  realtime clock: for the run, the loop's CPUs (--pin; all
                       when unpinned) enter no idle state slower than US µs to
                       leave (0: they poll when idle). A per-CPU PM QoS limit
                       in sysfs, restored when the last launcher using the CPU
                       exits. `auto` (default): 0 when permitted (root), else
                       none; `none` leaves idle states alone. Halves the loop's
                       wake-up lateness on the machines measured, and keeps
                       those CPUs busy while idle (README, "Against the
                       machine's own limits")
  --restart controller realtime clock: when the controller dies (a crash, kill -9),
                       start a new one that takes θ̂ from the gate's checkpoint and
                       resumes the loop; the plant holds the last torque for
                       safety.hold_s, then the safe torque, until it does. Without it
                       a dead controller ends the run on a fault
  --max-restarts N     with --restart: at most N restarts per run (default 3)
  --restart-wait-s S   how long the plant waits at the safe action for a restarted
                       controller before it ends the run on the fault, s (overrides
                       safety.restart_wait_s; with --restart and a scenario that sets
                       0: 5)
  --plant-cmd CMD      run CMD instead of the simulated plant (a hardware driver);
                       it gets the same arguments as the plant
                       (docs/driver-contract.md)
  --side SIDE          across two hosts over Zenoh (README, "Across machines"): run
                       only this host's part, with a bridge to the other's. SIDE:
                       plant       the plant (or --plant-cmd) and the bridge
                       controller  controller, gate, monitor and the bridge
                       publish     the whole loop, mirrored to a remote monitor
                       observe     a remote monitor of a `publish` host
                       Both hosts take the same --config, --clock, --duration and
                       --arm; each its own --domain
  --listen ENDPOINT    with --side: Zenoh endpoint to listen on, tcp/ADDR:PORT
  --connect ENDPOINT   with --side: the far bridge's endpoint, tcp/HOST:PORT
                       (either host may listen; one listens, the other connects)
  --arm NAME           with --side: the arm's name in the Zenoh keys, the same on
                       both hosts (default: arm)
  --lease-ms MS        with --side: the link lease, ms (default 500): a dead link
                       or far bridge ends the run on a fault within it
  --zenoh-config FILE  with --side: a Zenoh config file (JSON5) for the rest
  --progress-every-ms MS  with --side controller, realtime: send the gate's
                       tick-done (the plant's sign of progress) over the link at
                       most once per MS (default 5; 0: every tick)
  --zenoh-mode MODE    with --side: peer (default: the bridges talk directly) or
                       client (through a Zenoh router at --connect, e.g.
                       target/release/zenoh-router for a lab of arms)
  --no-build           do not run `cargo build --release` first
  --version            the stack's version
  -h, --help           this text

Exit status: 0 when every process finished its run (after a restart too, which the
report lists), 130 when interrupted (Ctrl-C),
1 when a process failed, died, or left the run without its end-of-run marker (the
launcher says which process and how).
EOF
}

root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
config="$root/config/paper-tc3.toml"
clock=realtime
domain="arm$$_$(date +%s%N | tail -c 7)"
out=""
pin=auto
rt_priority=auto
cpu_latency=auto
plant_cmd=""
restart=""
max_restarts=3
restart_wait=""
build=1
common=()
plant_only=()
side=""
bridge_args=()
arm=arm
wait_readers=""

need() { [ "$#" -ge 2 ] || { echo "launch.sh: $1 needs a value (see --help)" >&2; exit 2; }; }
while [ "$#" -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --config) need "$@"; config="$2"; shift 2 ;;
    --clock) need "$@"; clock="$2"; shift 2 ;;
    --tc) need "$@"; common+=(--tc "$2"); shift 2 ;;
    --rule) need "$@"; common+=(--rule "$2"); shift 2 ;;
    --threshold) need "$@"; common+=(--threshold "$2"); shift 2 ;;
    --duration) need "$@"; common+=(--duration "$2"); shift 2 ;;
    --sample-period) need "$@"; common+=(--sample-period "$2"); shift 2 ;;
    --substeps) need "$@"; common+=(--substeps "$2"); shift 2 ;;
    --q0) need "$@"; common+=(--q0 "$2"); shift 2 ;;
    --q-dot0) need "$@"; common+=(--q-dot0 "$2"); shift 2 ;;
    --wait-readers-s) need "$@"; wait_readers="$2"; shift 2 ;;
    --spin-us) need "$@"; [[ "$2" =~ ^[0-9]{1,7}$ ]] || { echo "launch.sh: --spin-us must be a whole number of µs below the sample period, not '$2'" >&2; exit 2; }
      plant_only+=(--spin-us "$2"); shift 2 ;;
    --step-timeout-s) need "$@"; plant_only+=(--step-timeout-s "$2"); shift 2 ;;
    --version) echo "launch.sh (arm-etc) $(sed -n 's/^version = "\(.*\)"/\1/p' "$root/Cargo.toml" | head -n 1)"; exit 0 ;;
    --out) need "$@"; out="$2"; shift 2 ;;
    --domain) need "$@"; domain="$2"; shift 2 ;;
    --pin) need "$@"; pin="$2"; shift 2 ;;
    --rt-priority) need "$@"; rt_priority="$2"; shift 2 ;;
    --cpu-latency-us) need "$@"; cpu_latency="$2"; shift 2 ;;
    --plant-cmd) need "$@"; plant_cmd="$2"; shift 2 ;;
    --restart) need "$@"; restart="$2"; shift 2 ;;
    --max-restarts) need "$@"; max_restarts="$2"; shift 2 ;;
    --restart-wait-s) need "$@"; restart_wait="$2"; common+=(--restart-wait-s "$2"); shift 2 ;;
    --side) need "$@"; side="$2"; shift 2 ;;
    --listen|--connect|--lease-ms|--zenoh-config|--progress-every-ms) need "$@"; bridge_args+=("$1" "$2"); shift 2 ;;
    --zenoh-mode) need "$@"; bridge_args+=(--mode "$2"); shift 2 ;;
    --arm) need "$@"; arm="$2"; shift 2 ;;
    --no-build) build=0; shift ;;
    *) echo "launch.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
case "$clock" in realtime|stepped) ;; *) echo "launch.sh: --clock must be realtime or stepped, not '$clock'" >&2; exit 2 ;; esac
[ -f "$config" ] || { echo "launch.sh: --config $config: no such file" >&2; exit 2; }
case "$restart" in
  "") ;;
  controller)
    [ "$clock" = realtime ] || { echo "launch.sh: --restart controller needs --clock realtime (a stepped run is reproduced, not resumed: run it again)" >&2; exit 2; }
    [[ "$max_restarts" =~ ^[0-9]+$ ]] && [ "$max_restarts" -ge 1 ] && [ "$max_restarts" -le 100 ] \
      || { echo "launch.sh: --max-restarts must be 1-100, not '$max_restarts'" >&2; exit 2; }
    if [ -z "$restart_wait" ]; then
      file_wait=$(sed -n 's/^[[:space:]]*restart_wait_s[[:space:]]*=[[:space:]]*\([0-9.eE+-]*\).*/\1/p' "$config" | head -n 1)
      if awk -v w="${file_wait:-0}" 'BEGIN { exit !(w + 0 == 0) }'; then
        restart_wait=5
        common+=(--restart-wait-s "$restart_wait")
        echo "launch.sh: --restart controller: the scenario sets no safety.restart_wait_s; the plant waits up to 5 s for a restarted controller (--restart-wait-s)" >&2
      fi
    fi ;;
  *) echo "launch.sh: --restart takes 'controller' (the process that can take its state from the gate), not '$restart'" >&2; exit 2 ;;
esac
case "$side" in
  "") [ "${#bridge_args[@]}" = 0 ] || { echo "launch.sh: ${bridge_args[0]} needs --side (plant, controller, publish or observe)" >&2; exit 2; } ;;
  plant|controller|publish|observe)
    [ "${#bridge_args[@]}" -gt 0 ] || { echo "launch.sh: --side $side needs --listen or --connect (tcp/HOST:PORT): the bridge never guesses its far side" >&2; exit 2; }
    [ -z "$restart" ] || { echo "launch.sh: --restart is for a stack on one host, not with --side" >&2; exit 2; }
    # The other host may start later: wait longer for it than for processes here.
    [ -n "$wait_readers" ] || wait_readers=60 ;;
  *) echo "launch.sh: --side must be plant, controller, publish or observe, not '$side'" >&2; exit 2 ;;
esac
[ -z "$wait_readers" ] || plant_only+=(--wait-readers-s "$wait_readers")
[[ "$domain" =~ ^[A-Za-z0-9_-]{1,40}$ ]] || { echo "launch.sh: --domain must be 1-40 of A-Z a-z 0-9 _ -" >&2; exit 2; }
[ -n "$out" ] || out="$root/out/$domain"
mkdir -p "$out" || exit 2

if [ "$build" = 1 ]; then
  (cd "$root" && cargo build --release --quiet --bins) || { echo "launch.sh: build failed" >&2; exit 1; }
fi
bin="$root/target/release"
for b in plant controller gate monitor sim arm-domain recover bridge; do
  [ -x "$bin/$b" ] || { echo "launch.sh: $bin/$b is missing: run without --no-build" >&2; exit 1; }
done

args=(--config "$config" --clock "$clock" --domain "$domain" "${common[@]}")
prefix=()
monitor_prefix=()
if [ "$pin" = auto ]; then
  cpus=$(nproc 2>/dev/null || echo 1)
  if [ "$cpus" -gt 1 ] && command -v taskset >/dev/null; then
    pin=$((cpus - 1))
    # The monitor (and its record writing) keeps off the control loop's core.
    monitor_prefix=(taskset -c "0-$((cpus - 2))")
  else
    pin=none
  fi
fi
if [ "$pin" != none ]; then
  command -v taskset >/dev/null || { echo "launch.sh: --pin needs taskset (util-linux)" >&2; exit 2; }
  taskset -c "$pin" true 2>/dev/null || { echo "launch.sh: --pin $pin: not a usable CPU list here" >&2; exit 2; }
  prefix=(taskset -c "$pin")
  [ "${#monitor_prefix[@]}" -gt 0 ] || monitor_prefix=("${prefix[@]}")
fi

plant_rt=(); controller_rt=(); gate_rt=()
if [ "$clock" = realtime ] && [ "$rt_priority" != none ]; then
  if [ "$rt_priority" = auto ]; then
    if command -v chrt >/dev/null && chrt -f 50 true 2>/dev/null; then rt_priority=50; else rt_priority=none; fi
  elif ! [[ "$rt_priority" =~ ^[0-9]+$ ]] || [ "$rt_priority" -lt 1 ] || [ "$rt_priority" -gt 99 ]; then
    echo "launch.sh: --rt-priority must be 1-99, auto or none, not '$rt_priority'" >&2; exit 2
  elif ! chrt -f "$rt_priority" true 2>/dev/null; then
    echo "launch.sh: --rt-priority $rt_priority: SCHED_FIFO is not permitted here (needs root or CAP_SYS_NICE)" >&2; exit 2
  fi
  if [ "$rt_priority" != none ]; then
    # Priorities rise along the pipeline (plant < controller < gate): each stage preempts
    # the one that fed it, so a sample is handled at once and a plant catching up after
    # a stall cannot flood the controller's queue while holding the core.
    [ "$rt_priority" -le 97 ] || rt_priority=97
    plant_rt=(chrt -f "$rt_priority"); controller_rt=(chrt -f "$((rt_priority + 1))"); gate_rt=(chrt -f "$((rt_priority + 2))")
  fi
else
  rt_priority=none
fi

if [ "$rt_priority" = none ]; then rt_words="no SCHED_FIFO"; else rt_words="SCHED_FIFO $rt_priority/$((rt_priority + 1))/$((rt_priority + 2)) (plant/controller/gate)"; fi

# CPU idle states: the loop sleeps ~90 % of each period, and leaving a halted CPU is most
# of its wake-up lateness. The loop's CPUs get a PM QoS resume-latency limit (sysfs, per
# CPU); the others keep their idle states, so a virtual machine's host does not see every
# vCPU busy (holding all CPUs with /dev/cpu_dma_latency cost 27-47 missed deadlines per
# 10 000 ticks in stolen time here, the loop's CPU alone 0-2).
qos_file() { echo "/sys/devices/system/cpu/cpu$1/power/pm_qos_resume_latency_us"; }
expand_cpus() { # a taskset list (1,3-5) -> words
  local part a b c out=()
  IFS=, read -ra parts <<< "$1"
  for part in "${parts[@]}"; do
    if [[ "$part" == *-* ]]; then a=${part%-*}; b=${part#*-}; for ((c = a; c <= b; c++)); do out+=("$c"); done
    else out+=("$part"); fi
  done
  echo "${out[@]}"
}
if [ "$pin" = none ]; then loop_cpus=$(expand_cpus "$(cat /sys/devices/system/cpu/online 2>/dev/null || echo 0)")
else loop_cpus=$(expand_cpus "$pin"); fi
qos_writable() { local c; for c in $loop_cpus; do [ -w "$(qos_file "$c")" ] || return 1; done; }
if [ "$clock" = realtime ] && [ "$cpu_latency" != none ]; then
  if [ "$cpu_latency" = auto ]; then
    if qos_writable; then cpu_latency=0; else cpu_latency=none; fi
  elif ! [[ "$cpu_latency" =~ ^[0-9]{1,7}$ ]]; then
    echo "launch.sh: --cpu-latency-us must be a whole number of µs, auto or none, not '$cpu_latency'" >&2; exit 2
  elif ! qos_writable; then
    echo "launch.sh: --cpu-latency-us $cpu_latency: $(qos_file "${loop_cpus%% *}") is not writable here (needs root)" >&2; exit 2
  fi
else
  cpu_latency=none
fi
[ "$cpu_latency" = none ] || rt_words="$rt_words, CPU $(echo "$loop_cpus" | tr ' ' ,) idle exit ≤ $cpu_latency µs"

# Several launchers may hold the same CPU: each leaves a holder file, the first saves the
# CPU's own value and the last restores it. A killed launcher's holder is stale (its pid is
# gone) and the saved value waits for the next launcher to restore it.
idle_dir=/run/arm-cpu-idle
idle_held=""
live_holder() { # CPU -> whether a launcher other than this one holds it
  local h
  for h in "$idle_dir/cpu$1".holder.*; do
    [ -e "$h" ] || continue
    if [ "${h##*.}" != "$$" ] && kill -0 "${h##*.}" 2>/dev/null; then return 0; fi
    [ "${h##*.}" = "$$" ] || rm -f "$h"
  done
  return 1
}
hold_idle_states() {
  local c value=$cpu_latency
  [ "$value" != 0 ] || value=n/a   # in this file 0 means "no limit", n/a "no idle state"
  mkdir -p "$idle_dir" && exec {idle_lock_fd}>"$idle_dir/lock" && flock "$idle_lock_fd" || return 1
  idle_held=1   # from here on, release undoes whatever part of the hold was made
  for c in $loop_cpus; do
    [ -f "$idle_dir/cpu$c.orig" ] || cat "$(qos_file "$c")" > "$idle_dir/cpu$c.orig" || return 1
    : > "$idle_dir/cpu$c.holder.$$" && echo "$value" > "$(qos_file "$c")" || return 1
  done
  flock -u "$idle_lock_fd"
}
release_idle_states() {
  local c
  [ -n "$idle_held" ] || return 0
  flock "$idle_lock_fd"
  for c in $loop_cpus; do
    rm -f "$idle_dir/cpu$c.holder.$$"
    if ! live_holder "$c" && [ -f "$idle_dir/cpu$c.orig" ]; then
      cat "$idle_dir/cpu$c.orig" > "$(qos_file "$c")" && rm -f "$idle_dir/cpu$c.orig"
    fi
  done
  flock -u "$idle_lock_fd"
  idle_held=""
}

# Check the scenario once, here, so a bad value is one clear message, not four.
"$bin/sim" --config "$config" "${common[@]}" --check || exit 2

# One stack per domain: a second one would join the first one's services and mix data.
# Outside readers (any other node name) may wait for a run; the stack's own may not.
in_use=$("$bin/arm-domain" nodes "$domain") || exit 2
in_use=$(echo "$in_use" | grep -E '^(plant|controller|gate|monitor|bridge) ' || true)
if [ -n "$in_use" ]; then
  echo "launch.sh: --domain $domain is in use by live processes (name pid): $(echo "$in_use" | paste -sd, -)" >&2
  echo "launch.sh: choose another --domain, or stop that stack first" >&2
  exit 2
fi

# Two launchers started at once would both pass the node check before either stack's
# nodes exist: the one that holds the domain's lock runs, the other is refused.
lock_file="${TMPDIR:-/tmp}/arm-stack-$domain.lock"
exec {lock_fd}<>"$lock_file" || { echo "launch.sh: cannot open the domain lock $lock_file" >&2; exit 2; }
if ! flock -n "$lock_fd"; then
  echo "launch.sh: --domain $domain is in use by another launcher (pid $(head -c 20 "$lock_file" 2>/dev/null || echo '?'), lock $lock_file): choose another --domain" >&2
  exit 2
fi
echo "$$" > "$lock_file"
trap 'release_idle_states; rm -f "$lock_file"' EXIT
if [ "$cpu_latency" != none ]; then
  hold_idle_states || { echo "launch.sh: --cpu-latency-us $cpu_latency: setting the loop's CPUs' PM QoS in $idle_dir and sysfs failed" >&2; exit 2; }
fi

declare -A pids=()
cleanup_shm() {
  # iceoryx2 removes a service when its last user leaves; the domain's one management
  # file (and anything a killed process left) is ours to remove once all have exited,
  # and only then: never under a process that still uses the domain (an outside reader).
  local live
  live=$("$bin/arm-domain" nodes "$domain" 2>/dev/null)
  if [ -n "$live" ]; then
    echo "launch.sh: left domain $domain's shared memory alone: still used by $(echo "$live" | paste -sd, -)" >&2
    return
  fi
  # A process killed before its own cleanup (SIGKILL, a stopped one) leaves its node's
  # directory, named by the node's id and holding files with the domain's prefix: remove
  # the files, then those directories once empty.
  local node_dirs
  node_dirs=$(find /tmp/iceoryx2/nodes -mindepth 2 -maxdepth 2 -name "${domain}_*" -printf '%h\n' 2>/dev/null | sort -u)
  rm -f /dev/shm/"${domain}"_* 2>/dev/null
  find /tmp/iceoryx2 -name "${domain}_*" -exec rm -rf {} + 2>/dev/null
  [ -z "$node_dirs" ] || echo "$node_dirs" | xargs -d '\n' rmdir 2>/dev/null
  true
}
stop_all() { # signal, then wait at most ~1 s before SIGKILL
  local sig="$1" name
  # The monitor first: once its signal is queued, a peer that leaves for the same stop
  # is no loss to it (runtime::peers::Watch::check), and its report says INTERRUPTED.
  [ -z "${pids[monitor]:-}" ] || kill -"$sig" "${pids[monitor]}" 2>/dev/null
  for name in "${!pids[@]}"; do [ "$name" = monitor ] || kill -"$sig" "${pids[$name]}" 2>/dev/null; done
  for _ in $(seq 20); do
    local alive=0
    for name in "${!pids[@]}"; do kill -0 "${pids[$name]}" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && break
    sleep 0.05
  done
  for name in "${!pids[@]}"; do kill -KILL "${pids[$name]}" 2>/dev/null; done
  wait 2>/dev/null
}
interrupted=0
on_signal() { interrupted=1; }
trap on_signal INT TERM

# Outside readers (iox2, the Python bindings) find the domain through this file: iox2
# reads ./config/iceoryx2.toml, so `cd "$out" && iox2 service list` sees this stack.
mkdir -p "$out/config" && cat > "$out/config/iceoryx2.toml" <<EOF_CFG || exit 2
# iceoryx2 configuration of the stack domain $domain: the prefix its shared memory uses.
[global]
prefix = "${domain}_"
EOF_CFG

echo "launch.sh: domain $domain, clock $clock, config $config, pinned to CPU(s) $pin, $rt_words, records in $out" >&2
echo "launch.sh: to watch from outside: cd $out && iox2 service list   (iceoryx2 config: $out/config/iceoryx2.toml)" >&2
here() { [ -z "$side" ] || case "$side:$1" in plant:plant|controller:controller|controller:gate|controller:monitor|publish:*|observe:monitor) true ;; *) false ;; esac; }
if [ -n "$side" ]; then
  # The bridge first, and its node up before the others start, so the plant's start-up
  # wait cannot pass before the bridge (and the far side behind it) is ready. Off the
  # loop's CPU and at SCHED_OTHER: its Zenoh threads wake on the network.
  echo "launch.sh: --side $side, arm $arm: this host runs $(for p in plant controller gate monitor; do here "$p" && printf '%s ' "$p"; done)and the bridge" >&2
  "${monitor_prefix[@]}" "$bin/bridge" --domain "$domain" --clock "$clock" --side "$side" --arm "$arm" \
    --ready-wait-s "$wait_readers" "${bridge_args[@]}" &
  pids[bridge]=$!
  for _ in $(seq 100); do
    "$bin/arm-domain" nodes "$domain" 2>/dev/null | grep -q '^bridge ' && break
    kill -0 "${pids[bridge]}" 2>/dev/null || break
    sleep 0.05
  done
fi
if here monitor; then
  "${monitor_prefix[@]}" "$bin/monitor" "${args[@]}" --out "$out" &
  pids[monitor]=$!
fi
if here gate; then
  "${prefix[@]}" "${gate_rt[@]}" "$bin/gate" "${args[@]}" &
  pids[gate]=$!
fi
if here controller; then
  "${prefix[@]}" "${controller_rt[@]}" "$bin/controller" "${args[@]}" &
  pids[controller]=$!
fi
if here plant; then
  if [ -n "$plant_cmd" ]; then
    # shellcheck disable=SC2086 # the driver command is a command line
    "${prefix[@]}" "${plant_rt[@]}" $plant_cmd "${args[@]}" "${plant_only[@]}" &
  else
    "${prefix[@]}" "${plant_rt[@]}" "$bin/plant" "${args[@]}" "${plant_only[@]}" &
  fi
  pids[plant]=$!
fi

describe() { # exit status -> words
  local rc="$1"
  if [ "$rc" -gt 128 ]; then echo "killed by signal $((rc - 128)) ($(kill -l "$((rc - 128))" 2>/dev/null || echo '?'))"; else echo "exit status $rc"; fi
}

# Exit statuses (protocol::services): 3-6 a peer left without its end marker, 7 the plant
# stopped the run on a fault.
lost_peer() { # exit status -> the peer whose loss it reports (protocol::services::exit_peer_lost)
  case "$1" in 3) echo plant ;; 4) echo controller ;; 5) echo gate ;; 6) echo monitor ;; *) echo "" ;; esac
}

# After a stop that the others notice by themselves: stop whoever is still there after
# 1 s (a stopped process needs SIGKILL).
start_reaper() {
  [ -z "$reaper" ] || return 0
  ( sleep 1; for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
    sleep 0.5; for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null; done ) &
  reaper=$!
  reaper_at=${EPOCHREALTIME/./}
}
failed=""
link_lost=""
restarts=0
incomplete=""
fault=""
reaper=""
reaper_at=0
while [ "${#pids[@]}" -gt 0 ]; do
  if [ "$interrupted" = 1 ]; then
    echo "launch.sh: interrupted: stopping every process" >&2
    stop_all TERM
    pids=()
    break
  fi
  wait -n -p done_pid "${pids[@]}"
  rc=$?
  if [ -z "${done_pid:-}" ]; then continue; fi  # a trapped signal woke `wait`
  for name in "${!pids[@]}"; do
    if [ "${pids[$name]}" = "$done_pid" ]; then
      unset "pids[$name]"
      # A controller that crashed (not one that stopped for a peer, a fault or a signal
      # we sent): start a new one, which resumes from the gate's checkpoint.
      if [ "$name" = controller ] && [ "$restart" = controller ] && [ "$interrupted" = 0 ] && [ -z "$fault$failed$reaper" ] \
         && [ "$rc" != 0 ] && [ "$rc" != 130 ] && [ -z "$(lost_peer "$rc")" ] && [ "$rc" != 7 ]; then
        if [ "$restarts" -lt "$max_restarts" ]; then
          restarts=$((restarts + 1))
          echo "launch.sh: the controller died ($(describe "$rc")): starting a new one (restart $restarts of $max_restarts); the plant holds the safe action meanwhile" >&2
          "${prefix[@]}" "${controller_rt[@]}" "$bin/controller" "${args[@]}" --resume &
          pids[controller]=$!
          break
        fi
        echo "launch.sh: the controller died ($(describe "$rc")) and --max-restarts $max_restarts is used up" >&2
      fi
      peer=$(lost_peer "$rc")
      if { [ -n "$peer" ] || [ "$rc" = 7 ] || [ "$rc" = 8 ]; } && [ "$interrupted" = 0 ]; then
        if [ "$rc" = 8 ]; then
          link_lost=1
          echo "launch.sh: the bridge lost the far host (its message is above): this host's processes fail safe" >&2
        elif [ "$rc" = 7 ]; then
          [ -n "$fault" ] || fault="$name"
          echo "launch.sh: the $name stopped the run on a FAULT and took the safe action (its message is above)" >&2
        elif [ -z "$fault" ]; then
          [ -n "$incomplete" ] || incomplete="$peer"
          echo "launch.sh: $name stopped: the $peer left the run without its end-of-run marker" >&2
        fi
        # The others notice by themselves (within ~50 ms) and the monitor writes what it
        # has (it drains every 10 ms); stop whoever is still there after 1 s (a stopped
        # process needs SIGKILL).
        start_reaper
      elif [ "$rc" != 0 ] && [ "$interrupted" = 0 ] && [ -z "$failed" ] && [ -n "$reaper" ] \
           && [ $(( ${EPOCHREALTIME/./} - reaper_at )) -ge 900000 ] && { [ "$rc" = 137 ] || [ "$rc" = 143 ]; }; then
        echo "launch.sh: $name did not end by itself after the run stopped: the launcher stopped it" >&2
      elif [ "$rc" != 0 ] && [ "$interrupted" = 0 ] && [ -z "$failed" ] && [ "$name" = bridge ]; then
        # The processes it stood for are gone with it: the ones here notice by themselves
        # (their watch, within ~20 ms), fail safe and record why; stop whoever is left.
        failed="$name"
        echo "launch.sh: the bridge died ($(describe "$rc")): this host's processes lose the far side and fail safe" >&2
        start_reaper
      elif [ "$rc" != 0 ] && [ "$interrupted" = 0 ] && [ -z "$failed" ]; then
        failed="$name"
        echo "launch.sh: $name died ($(describe "$rc")): stopping the others" >&2
        stop_all TERM
        pids=()
      fi
      break
    fi
  done
  done_pid=""
done
[ -z "$reaper" ] || kill "$reaper" 2>/dev/null
cleanup_shm

# A monitor that died wrote no summary: finish its records from what is on disk (every
# row and message up to its last flush, at most a second old).
if [ ! -f "$out/summary.json" ] && [ -f "$out/trace.csv" ]; then
  echo "launch.sh: the monitor left no summary: recovering the records in $out" >&2
  "$bin/recover" --out "$out" --config "$config" "${common[@]}" || echo "launch.sh: recovering the records failed" >&2
fi

if [ -n "$failed" ]; then exit 1; fi
if [ -n "$fault" ]; then
  echo "launch.sh: run stopped on a FAULT (see the plant's message and the monitor's report); records in $out" >&2
  exit 1
fi
if [ -n "$link_lost" ]; then
  echo "launch.sh: run stopped: the link to the far host was lost; records in $out" >&2
  exit 1
fi
if [ -n "$incomplete" ]; then
  echo "launch.sh: run INCOMPLETE: the $incomplete left the run without its end-of-run marker; records in $out" >&2
  exit 1
fi
if [ "$interrupted" = 1 ]; then exit 130; fi
[ "$restarts" = 0 ] || echo "launch.sh: the controller was restarted $restarts time(s); the report lists each gap" >&2
if here monitor; then
  echo "launch.sh: run complete; records in $out (summary.json, trace.csv, events.csv, run.mcap)" >&2
else
  echo "launch.sh: run complete on this host; the monitor's report and records are on the other host" >&2
fi
exit 0

#!/usr/bin/env bash
# Starts the three processes (trajectory-gen, controller-daemon, plant-sim) of one
# system, prints the controller's status line once per second, forwards
# Ctrl-C/SIGTERM so that all three stop cleanly, leaves no process and no
# iceoryx2 resource behind, and prints a summary at the end.
set -u -o pipefail
# Signals from the first instant: until the processes run there is nothing to
# stop, so a Ctrl-C here just ends the script (the real handler comes below).
trap 'echo "launch.sh: stopped before the run started" >&2; exit 0' INT TERM
# A reader of our output that goes away (`| tee`, ended by the same Ctrl-C)
# must not kill the launcher half-way through stopping the processes.
trap '' PIPE

usage() {
  cat <<'USAGE'
usage: scripts/launch.sh [options] [-- extra controller-daemon options]

  --controller NAME     control law (default ct-nominal; `armctl list` shows all)
  --mode MODE           realtime (default) or lockstep
  --rate-hz HZ          control rate (default: the scenario's, 1000)
  --duration S          simulated seconds; 0 = until Ctrl-C (default 0; lockstep needs > 0)
  --namespace NS        service-name prefix (default: arm-<pid>)
  --config PATH         scenario TOML (default: config/canonical.toml, compiled in)
  --traj-sine A1,W1,A2,W2   trajectory q1d = A1 sin(W1 t), q2d = A2 sin(W2 t)
  --traj-file PATH      trajectory TOML ([trajectory] table)
  --traj-csv PATH       trajectory CSV playback
  --swap-at T:LAW       swap to LAW at simulated time T s (repeatable; T:LAW:key=value,...
                        sets parameters); exact ticks, so lockstep runs stay deterministic
  --blend-ticks N       blend old and new torque over N ticks at each swap (default 0)
  --summary-json PATH   write the merged JSON summary here
  --out-dir DIR         where the processes' logs and summaries go (default: a temp dir)
  --no-pin              lockstep: do not pin (by default plant and controller share CPU 0
                        and trajectory-gen takes CPU 1: twice the throughput on this VM,
                        where a wake-up on another, halted vCPU costs ~35 us per hop)
  --no-build            do not run `cargo build --release` first
  --no-probe            realtime: skip the 0.5 s timer probe that warns when this
                        machine stalls a 1 kHz loop beyond the watchdog grace
  -h, --help            this text

Exit status: 0 if all three processes ended cleanly, non-zero otherwise.
USAGE
}

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
controller=""; mode=realtime; rate=""; duration=0; ns="arm-$$"; config=""; summary=""
traj=(); outdir=""; build=1; extra=(); swaps=(); pin=1; probe=1
while [ $# -gt 0 ]; do
  case "$1" in
    --controller) controller=$2; shift 2 ;;
    --mode) mode=$2; shift 2 ;;
    --rate-hz) rate=$2; shift 2 ;;
    --duration) duration=$2; shift 2 ;;
    --namespace) ns=$2; shift 2 ;;
    --config) config=$2; shift 2 ;;
    --traj-sine|--traj-file|--traj-csv) traj+=("$1" "$2"); shift 2 ;;
    --summary-json) summary=$2; shift 2 ;;
    --swap-at) swaps+=(--swap-at "$2"); shift 2 ;;
    --blend-ticks) swaps+=(--blend-ticks "$2"); shift 2 ;;
    --out-dir) outdir=$2; shift 2 ;;
    --no-build) build=0; shift ;;
    --no-pin) pin=0; shift ;;
    --no-probe) probe=0; shift ;;
    -h|--help) usage; exit 0 ;;
    --) shift; extra=("$@"); break ;;
    *) echo "launch.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
case "$mode" in realtime|lockstep) ;; *) echo "launch.sh: --mode '$mode': want realtime or lockstep" >&2; exit 2 ;; esac

bin="$root/target/release"
if [ "$build" = 1 ]; then
  (cd "$root" && cargo build --release --quiet --bins) || { echo "launch.sh: build failed" >&2; exit 1; }
fi
for b in plant-sim trajectory-gen controller-daemon armctl; do
  [ -x "$bin/$b" ] || { echo "launch.sh: $bin/$b missing (run without --no-build)" >&2; exit 1; }
done

if [ -z "$outdir" ]; then outdir=$(mktemp -d "${TMPDIR:-/tmp}/arm-run.XXXXXX"); fi
mkdir -p "$outdir" || { echo "launch.sh: --out-dir '$outdir': cannot create it; nothing started" >&2; exit 1; }

# Say what this machine can do before the watchdogs find out (realtime only:
# lockstep has no clock to miss).
if [ "$mode" = realtime ] && [ "$probe" = 1 ]; then
  "$bin/armctl" probe ${config:+--config "$config"} || { echo "launch.sh: the timer probe failed" >&2; exit 1; }
fi

common=(--namespace "$ns" --mode "$mode" --duration "$duration")
[ -n "$rate" ] && common+=(--rate-hz "$rate")
[ -n "$config" ] && common+=(--config "$config")
# One time origin for the three (realtime): tick 0 is 700 ms from now, time
# enough for all of them to start and connect.
common+=(--start-at-ns "$("$bin/armctl" clock --after-ms 700)")
ctrl_args=()
[ -n "$controller" ] && ctrl_args+=(--controller "$controller")
pair_cpu=(); traj_cpu=()
if [ "$mode" = lockstep ] && [ "$pin" = 1 ] && [ "$(nproc)" -ge 2 ]; then
  pair_cpu=(--cpu 0); traj_cpu=(--cpu 1)
fi

echo "launch.sh: namespace $ns, $mode; operate it with: target/release/armctl status --namespace $ns"

# Each process in its own process group: a Ctrl-C in the terminal then reaches
# only this script, which stops the controller first (controlled stop while the
# plant still runs), then the plant and the trajectory.
set -m
pids=()
stop_all() {
  # Controller first: it makes a controlled stop (hold, then a final zero
  # torque) while the plant still runs; then the plant and the trajectory.
  if [ -n "${cpid:-}" ] && kill -0 "$cpid" 2>/dev/null; then
    kill -TERM "$cpid" 2>/dev/null
    for _ in $(seq 30); do kill -0 "$cpid" 2>/dev/null || break; sleep 0.1; done
  fi
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
}
on_signal() {
  echo "launch.sh: stopping (signal)" >&2
  interrupted=1
  stop_all
}
interrupted=0
trap on_signal INT TERM

"$bin/trajectory-gen" "${common[@]}" "${traj_cpu[@]}" "${traj[@]}" --summary-json "$outdir/trajectory.json" 2>"$outdir/trajectory.log" &
pids+=($!); tpid=$!
"$bin/controller-daemon" "${common[@]}" "${pair_cpu[@]}" "${ctrl_args[@]}" "${swaps[@]}" "${extra[@]}" --summary-json "$outdir/controller.json" 2>"$outdir/controller.log" &
pids+=($!); cpid=$!
"$bin/plant-sim" "${common[@]}" "${pair_cpu[@]}" --summary-json "$outdir/plant.json" 2>"$outdir/plant.log" &
pids+=($!); ppid_=$!

# Wait for all three; if one fails, stop the others. Bounded: after a stop
# request each process has 5 s before it is killed.
status=0
declare -A rc
remaining=3
while [ $remaining -gt 0 ]; do
  wait -n "${pids[@]}" 2>/dev/null
  for p in "${pids[@]}"; do
    if [ -z "${rc[$p]+x}" ] && ! kill -0 "$p" 2>/dev/null; then
      wait "$p"; rc[$p]=$?; remaining=$((remaining - 1))
      if [ "${rc[$p]}" != 0 ]; then status=1; stop_all; fi
    fi
  done
  if [ "$interrupted" = 1 ]; then
    for _ in $(seq 50); do
      alive=0; for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
      [ $alive = 0 ] && break; sleep 0.1
    done
    for p in "${pids[@]}"; do
      if kill -0 "$p" 2>/dev/null; then echo "launch.sh: killing $p (did not stop in 5 s)" >&2; kill -KILL "$p" 2>/dev/null; status=1; fi
    done
    for p in "${pids[@]}"; do if [ -z "${rc[$p]+x}" ]; then wait "$p" 2>/dev/null; rc[$p]=$?; fi; done
    break
  fi
done
trap - INT TERM

names=([$tpid]=trajectory-gen [$cpid]=controller-daemon [$ppid_]=plant-sim)
for p in "${pids[@]}"; do
  if [ "${rc[$p]:-1}" != 0 ]; then
    log="$outdir/${names[$p]%%-*}.log"
    [ "${names[$p]}" = controller-daemon ] && log="$outdir/controller.log"
    [ "${names[$p]}" = trajectory-gen ] && log="$outdir/trajectory.log"
    [ "${names[$p]}" = plant-sim ] && log="$outdir/plant.log"
    echo "launch.sh: ${names[$p]} exited with status ${rc[$p]:-?}; last lines of $log:" >&2
    tail -n 5 "$log" >&2
    status=1
  fi
done

# A process that was killed leaves its resources; remove them, then make sure
# nothing of this namespace is left.
"$bin/armctl" cleanup --namespace "$ns" || status=1

if [ -f "$outdir/controller.json" ]; then
  sargs=(--controller "$outdir/controller.json")
  [ -f "$outdir/plant.json" ] && sargs+=(--plant "$outdir/plant.json")
  [ -f "$outdir/trajectory.json" ] && sargs+=(--trajectory "$outdir/trajectory.json")
  [ -n "$summary" ] && sargs+=(--out "$summary")
  "$bin/armctl" summary "${sargs[@]}" || status=1
elif [ "$interrupted" = 1 ]; then
  echo "launch.sh: stopped before the run started"
else
  echo "launch.sh: no controller summary (see $outdir/controller.log)" >&2
  status=1
fi
echo "logs: $outdir"
[ "$interrupted" = 1 ] && [ $status = 0 ] && exit 0
exit $status

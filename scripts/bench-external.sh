#!/usr/bin/env bash
# The external law's bench rows (docs/benchmarks.md, "The external law"):
# one realtime system at 1 kHz per wait mode of the law process, in which
# the daemon alternates every 5 s between `external` (python/examples/ct.py,
# served by run_law) and the same law in Rust (`ct-nominal`), reading every
# tick's telemetry (python -m arm_control.bench_external). Prints the rows
# and writes them as JSON into --out-dir (default: a temp dir).
#   scripts/bench-external.sh [--seconds S] [--spin-seconds S] [--out-dir DIR] [--no-build]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
seconds=60 spin_seconds=20 out="" build=1
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --spin-seconds) spin_seconds=$2; shift 2 ;;
    --out-dir) out=$2; shift 2 ;;
    --no-build) build=0; shift ;;
    -h|--help) sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "bench-external.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
[ "$build" = 1 ] && cargo build --release --quiet --bins
target="${CARGO_TARGET_DIR:-$root/target}"
bin="$target/release"
py=$(scripts/python-venv.sh)
[ -n "$out" ] || out=$(mktemp -d)
mkdir -p "$out"
pids=()
cleanup() { for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT INT TERM

one() { # one MODE SECONDS
  local mode=$1 secs=$2 ns="bench-ext-$1-$$"
  "$py" -m arm_control.run_law python/examples/ct.py --namespace "$ns" --wait "$mode" \
    --stats-json "$out/law-$mode.json" > "$out/law-$mode.log" 2>&1 &
  local law=$!; pids+=("$law")
  local total
  total=$(awk -v s="$secs" 'BEGIN { print s + 8 }')
  "$bin/arm-launch" --bin-dir "$bin" --namespace "$ns" --duration "$total" --controller ct-nominal \
    --summary-json "$out/system-$mode.json" > "$out/system-$mode.log" 2>&1 &
  local sys=$!; pids+=("$sys")
  sleep 2
  "$py" -m arm_control.bench_external --namespace "$ns" --seconds "$secs" --label "$mode" \
    --json "$out/rows-$mode.json"
  wait "$sys" || { echo "bench-external.sh: the system failed: $out/system-$mode.log" >&2; exit 1; }
  # the swaps' torque steps, from the daemon's summary
  "$py" - "$out/system-$mode.json" <<'PY'
import json, sys
sw = json.load(open(sys.argv[1]))["swaps"]
for to in ("external", "ct-nominal"):
    st = [max(w["torque_step"]) for w in sw if w["to"] == to and w["from"] != to]
    if st:
        print(f"swaps to {to}: {len(st)}, largest torque step {max(st):.3f} N·m, median {sorted(st)[len(st) // 2]:.3f}")
PY
  kill -TERM "$law" 2>/dev/null || true; wait "$law" || true
}
echo "== law process waits blocking on its input's event (${seconds} s) =="
one blocking "$seconds"
echo "== law process spins on its input (${spin_seconds} s; it takes a whole core) =="
one spin "$spin_seconds"
echo "rows and logs: $out"

#!/usr/bin/env bash
# Starts many short lockstep runs in a row, each beside a CPU hog pinned to one
# CPU in turn, and counts the ones that do not complete. A lockstep run has no
# clock to fall back on: a torque answer that is rejected or lost would stop
# it, so this is the test that the start-up handshake and the stamp checks
# cannot deadlock on a loaded machine.
#
#   scripts/lockstep-starts.sh [--runs N] [--duration S] [--no-hog]
#
# Prints one line per failure and a last line "N passed, M failed".
# Exit status: 0 if every run completed.
set -u -o pipefail
trap 'echo "lockstep-starts: interrupted" >&2; exit 130' INT TERM
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
runs=300; duration=0.05; hog=1
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) runs=$2; shift 2 ;;
    --duration) duration=$2; shift 2 ;;
    --no-hog) hog=0; shift ;;
    -h|--help) sed -n 2,13p "$0"; exit 0 ;;
    *) echo "lockstep-starts: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[[ "$runs" =~ ^[0-9]+$ ]] && [ "$runs" -ge 1 ] || { echo "lockstep-starts: --runs '$runs': want a positive integer" >&2; exit 2; }
for b in plant-sim trajectory-gen controller-daemon armctl; do
  [ -x "$root/target/release/$b" ] || { echo "lockstep-starts: target/release/$b missing: cargo build --release --bins" >&2; exit 1; }
done
ticks=$(python3 -c "print(round($duration * 1000))")
work=$(mktemp -d "${TMPDIR:-/tmp}/lockstep-starts.XXXXXX")
hog_pid=""
stop_hog() { [ -n "$hog_pid" ] && kill "$hog_pid" 2>/dev/null && wait "$hog_pid" 2>/dev/null; hog_pid=""; }
trap 'stop_hog; rm -rf "$work"; echo "lockstep-starts: interrupted" >&2; exit 130' INT TERM
ok=0; bad=0; t0=$(date +%s)
for i in $(seq 1 "$runs"); do
  if [ "$hog" = 1 ]; then
    cpu=$(( i % $(nproc) ))
    taskset -c "$cpu" yes >/dev/null &
    hog_pid=$!
  fi
  out="$work/run$i"
  if timeout 60 "$root/scripts/launch.sh" --no-build --mode lockstep --duration "$duration" \
       --namespace "lss-$$-$i" --out-dir "$out" --summary-json "$out/s.json" >"$out.log" 2>&1 \
     && python3 - "$out/s.json" "$ticks" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
want = int(sys.argv[2])
bad = []
if s.get("ticks") != want: bad.append(f"ticks {s.get('ticks')} != {want}")
if s.get("exit") != "completed": bad.append(f"exit {s.get('exit')!r}")
if s.get("safe_states"): bad.append(f"safe states {s['safe_states']}")
p = s.get("plant", {})
if p.get("exit") != "completed": bad.append(f"plant exit {p.get('exit')!r}")
if bad:
    print("; ".join(bad)); sys.exit(1)
PY
  then
    ok=$((ok + 1))
  else
    bad=$((bad + 1))
    echo "run $i (hog on CPU ${cpu:-none}) failed: $(tail -n 3 "$out.log" | tr '\n' ' ')"
    cp -r "$out" "$work/../lockstep-starts-failed-$$-$i" 2>/dev/null && echo "  kept: ${TMPDIR:-/tmp}/lockstep-starts-failed-$$-$i"
  fi
  stop_hog
  rm -rf "$out" "$out.log"
done
rm -rf "$work"
echo "lockstep-starts: $runs runs of $duration s in $(( $(date +%s) - t0 )) s, hog=$hog"
echo "$ok passed, $bad failed"
[ "$bad" = 0 ]

#!/usr/bin/env bash
# Benchmark driver: builds the `bench` crate, prints the machine header, runs
# the timing-floor rows (and the system rows, see `system_rows` below) one after
# the other, prints one table and optionally writes it all as JSON.
#
# Every row is one command that prints ONE JSON line on stdout:
#   {"name","n","p50_ns","p99_ns","p999_ns","max_ns","cpu_pct","missed"}
#   (+ "unit" when the values are not ns, + optional "note")
# Rows run strictly in sequence: two spinning runs at once would share the two
# vCPUs and measure each other.
set -u -o pipefail

usage() {
  cat <<'USAGE'
usage: scripts/bench.sh [--quick] [--json PATH] [--no-build]

  --quick      small sample counts (whole script ~30 s once built)
  --json PATH  also write {"machine": {...}, "rows": [...]} to PATH
  --no-build   use the existing target/release/bench-floor
  -h, --help   this text
USAGE
}

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
quick=0; json=""; build=1
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=1; shift ;;
    --json) [ $# -ge 2 ] || { echo "bench.sh: --json needs a path" >&2; exit 2; }; json=$2; shift 2 ;;
    --no-build) build=0; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "bench.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done

if [ "$build" = 1 ]; then
  (cd "$root" && cargo build --release -p bench) || { echo "bench.sh: build failed" >&2; exit 1; }
fi
bin="${CARGO_TARGET_DIR:-$root/target}/release/bench-floor"   # where cargo just built it
[ -x "$bin" ] || { echo "bench.sh: $bin missing (run without --no-build)" >&2; exit 1; }

# ------------------------------------------------------------------ sizes
if [ "$quick" = 1 ]; then
  N_PP=5000      # busy-polled round trips per ping-pong row
  N_EV=2000      # event-notified round trips (each ~10 us)
  T=0.5          # seconds per timer row (after 0.2 s warm-up)
else
  N_PP=200000
  N_EV=50000
  T=5
fi

# ------------------------------------------------------------------ machine header
cpu=$(grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')
cores=$(nproc)
kernel=$(uname -r)
date=$(date -u +%Y-%m-%dT%H:%M:%SZ)
echo "machine: $cpu, $cores cores, kernel $kernel"
echo "date:    $date"
echo "load:    $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min, at start: others' jobs share these cores)"
echo "command: scripts/bench.sh $([ "$quick" = 1 ] && echo --quick)"
echo

rows_file=$(mktemp "${TMPDIR:-/tmp}/bench-rows.XXXXXX")
trap 'rm -f "$rows_file"' EXIT
failed=0

# row CMD ARGS...: runs one row command, keeps its JSON line for the table.
# A failing row is reported and skipped; the script then exits non-zero.
row() {
  local out line
  echo "  running: ${*##*/}" >&2
  out=$("$@")
  local rc=$?
  line=$(printf '%s\n' "$out" | grep '^{' | tail -n 1)
  if [ $rc -ne 0 ] || [ -z "$line" ]; then
    echo "bench.sh: row failed (exit $rc): $*" >&2
    failed=1
    return 0
  fi
  printf '%s\n' "$line" >>"$rows_file"
}

# floor ARGS...: a row of this crate's bench-floor binary.
floor() { row "$bin" "$@"; }

# ------------------------------------------------------------------ system rows
# HOOK for the lead: the system rows (end-to-end figures of the real processes:
# plant-sim / trajectory-gen / controller-daemon) go here. Add one `row CMD ...`
# per row; CMD must print one JSON line of the shape above on stdout (use
# "unit" for anything that is not ns). Those rows land in the same table and
# JSON as the floors. Use $quick (1 under --quick) to keep them short. The
# floors they are compared against run right before this function and again
# right after it (the `--tag after` rows), so a machine that changed during the
# run shows up as a before/after difference instead of being blamed on the system.
system_rows() {
  :   # empty for now
}

# ------------------------------------------------------------------ the run, in order
run_all() {
  floor crossbeam-pingpong --n "$N_PP"
  floor iceoryx2-pingpong --mode spin --n "$N_PP"
  floor iceoryx2-pingpong --mode event --n "$N_EV"
  floor udp-pingpong --n "$N_PP"
  floor uds-pingpong --n "$N_PP"
  floor bare-timer --rate-hz 1000 --wait sleep --seconds "$T"
  floor bare-timer --rate-hz 1000 --wait hybrid --seconds "$T"
  floor bare-timer --rate-hz 1000 --wait spin --seconds "$T"
  floor bare-timer --rate-hz 10000 --wait sleep --seconds "$T"
  floor bare-timer --rate-hz 10000 --wait hybrid --seconds "$T"
  system_rows
  # the floors the system rows are read against, once more after them
  floor bare-timer --rate-hz 1000 --wait sleep --seconds "$T" --tag after
  floor iceoryx2-pingpong --mode event --n "$N_EV" --tag after
}

run_all
echo >&2

# ------------------------------------------------------------------ table and JSON
BENCH_CPU="$cpu" BENCH_CORES="$cores" BENCH_KERNEL="$kernel" BENCH_DATE="$date" \
python3 - "$rows_file" "$json" <<'PY'
import json, os, sys

rows_path, json_path = sys.argv[1], sys.argv[2]
rows = []
with open(rows_path) as f:
    for line in f:
        line = line.strip()
        if line:
            rows.append(json.loads(line))

def cell(r, key):
    v = r.get(key)
    if v is None:
        return "-"
    unit = r.get("unit", "ns")
    if unit == "ns":
        return f"{v / 1000:.2f}"
    return f"{v:g} {unit}"

head = ["name", "n", "p50", "p99", "p99.9", "max", "cpu %", "missed"]
body = [[r["name"], str(r["n"]), cell(r, "p50_ns"), cell(r, "p99_ns"), cell(r, "p999_ns"),
         cell(r, "max_ns"), f'{r.get("cpu_pct", 0):.1f}', str(r.get("missed", 0))] for r in rows]
w = [max(len(x) for x in col) for col in zip(head, *body)] if body else [len(h) for h in head]
fmt = lambda cells: "  ".join(c.ljust(w[0]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(cells))
print("latencies in us (unless a unit is shown)")
print(fmt(head))
print(fmt(["-" * x for x in w]))
for b in body:
    print(fmt(b))
notes = [(r["name"], r["note"]) for r in rows if r.get("note")]
if notes:
    print()
    for name, note in notes:
        print(f"  {name}: {note}")

if json_path:
    doc = {
        "machine": {
            "cpu": os.environ["BENCH_CPU"],
            "cores": int(os.environ["BENCH_CORES"]),
            "kernel": os.environ["BENCH_KERNEL"],
            "date": os.environ["BENCH_DATE"],
        },
        "rows": rows,
    }
    with open(json_path, "w") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")
    print(f"\nwrote {json_path}")
PY
py_rc=$?
[ $py_rc -eq 0 ] || { echo "bench.sh: could not assemble the table" >&2; exit 1; }
exit $failed

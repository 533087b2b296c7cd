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

  --quick      small sample counts (whole script under a minute once built)
  --json PATH  also write {"machine": {...}, "rows": [...], "ratios": {...}} to PATH
  --no-build   use the existing binaries in ${CARGO_TARGET_DIR:-target}/release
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

# The floors (bench-floor) and the system rows (the three processes + armctl)
# need these; cargo honours CARGO_TARGET_DIR, and so does the path below.
if [ "$build" = 1 ]; then
  (cd "$root" && cargo build --release -p bench -p plant-sim -p trajectory-gen \
      -p controller-daemon -p armctl) || { echo "bench.sh: build failed" >&2; exit 1; }
fi
bindir="${CARGO_TARGET_DIR:-$root/target}/release"   # where cargo just built them
case "$bindir" in /*) ;; *) bindir="$root/$bindir" ;; esac   # a relative CARGO_TARGET_DIR is relative to the workspace
bin="$bindir/bench-floor"
for b in bench-floor bench-dynamics plant-sim trajectory-gen controller-daemon armctl; do
  [ -x "$bindir/$b" ] || { echo "bench.sh: $bindir/$b missing (run without --no-build)" >&2; exit 1; }
done

# ------------------------------------------------------------------ sizes
if [ "$quick" = 1 ]; then
  N_PP=5000      # busy-polled round trips per ping-pong row
  N_EV=2000      # event-notified round trips (each ~10 us)
  T=0.5          # seconds per timer row (after 0.2 s warm-up)
  SYS_T=1        # seconds per realtime system row (plus ~0.8 s start-up)
  LAW_T=1        # seconds per law row
  LAWS_MAX=3     # only the first laws of `armctl list`
  LOCK_SIM=5     # simulated seconds per lockstep run
  LOCK_REP=3     # lockstep runs per row (median reported)
  LOCK_LAWS=0    # lockstep row per law: no
  PAIRS=5        # floor/system alternations per interleaved ratio
  PAIR_T=1       # seconds per system row of a pair
  PAIR_TIMER_T=0.5   # seconds per bare-timer row of a pair
  N_PACED=1000   # round trips of the 1 kHz-paced ping-pong (one second)
else
  N_PP=200000
  N_EV=50000
  T=5
  SYS_T=5
  LAW_T=3
  LAWS_MAX=100
  LOCK_SIM=20
  LOCK_REP=5
  LOCK_LAWS=1
  PAIRS=5
  PAIR_T=3
  PAIR_TIMER_T=3
  N_PACED=3000
fi

# ------------------------------------------------------------------ machine header
cpu=$(grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')
cores=$(nproc)
kernel=$(uname -r)
date=$(date -u +%Y-%m-%dT%H:%M:%SZ)
echo "machine: $cpu, $cores cores, kernel $kernel"
echo "date:    $date"
echo "load:    $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min, at start: others' jobs share these cores)"
echo "command: scripts/bench.sh $([ "$quick" = 1 ] && echo --quick) (binaries: $bindir)"
echo

rows_file=$(mktemp "${TMPDIR:-/tmp}/bench-rows.XXXXXX")
dyn_ratios=$(mktemp "${TMPDIR:-/tmp}/bench-dynamics.XXXXXX")
trap 'rm -f "$rows_file" "$dyn_ratios"' EXIT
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
# The real three processes, started by `bench-floor system --row NAME`: it
# spawns plant-sim, trajectory-gen and controller-daemon from $bindir with a
# fresh namespace and a shared start instant, waits (bounded), reads their
# summary JSONs, kills and reaps them on any error, and prints one row. Row
# names and what they measure: docs/benchmarks.md.
sys() { row "$bin" system --bin-dir "$bindir" "$@"; }

# Laws, as `armctl list` prints them: the unindented lines start with a law's
# name (indented lines are its parameters; the last line is the shared gains).
# Not `external`: it needs a law process (its rows: scripts/bench-external.sh).
laws() {
  "$bindir/armctl" list 2>/dev/null | grep -E '^[a-z][a-z0-9-]* ' | grep -v -E '^(shared|external) ' \
    | awk '{print $1}' | head -n "$LAWS_MAX"
}

# pair_tag I [PREFIX]: no tag for the first pair (its rows keep the names of
# the single rows they replace), else --tag [PREFIX-]pairI.
pair_tag() {
  if [ "$1" = 1 ] && [ -z "${2:-}" ]; then return; fi
  if [ "$1" = 1 ]; then echo "--tag $2"; return; fi
  echo "--tag ${2:+$2-}pair$1"
}

system_rows() {
  # Interleaved pairs, floor then system, A B A B ...: each ratio is the median
  # of the per-pair ratios, so a floor that drifts during the run moves both
  # sides of a pair together (docs/benchmarks.md, "Interleaved ratios").
  # Wake lateness of the daemon's clock-paced loop against the bare timer of
  # the same wait mode:
  local m i
  for m in sleep hybrid spin; do
    for i in $(seq 1 "$PAIRS"); do
      # shellcheck disable=SC2046
      floor bare-timer --rate-hz 1000 --wait "$m" --seconds "$PAIR_TIMER_T" $(pair_tag "$i")
      # shellcheck disable=SC2046
      sys --row "wake-lateness-1khz-$m" --seconds "$PAIR_T" $(pair_tag "$i")
    done
  done
  # e2e spin against the iceoryx2 spin ping-pong, for ct-nominal (the default
  # law) and pd (the cheapest): e2e - floor - compute is the loop's overhead.
  # Each pair also runs the same ping-pong paced at the system's rate (one
  # round trip per 1 ms, busy-waiting in between): at 1 kHz the publish path
  # runs on cold caches, and this is the floor at the rate the loop runs at
  # (docs/benchmarks.md, "Cold at 1 kHz").
  for i in $(seq 1 "$PAIRS"); do
    # shellcheck disable=SC2046
    floor iceoryx2-pingpong --mode spin --n "$N_PP" $(pair_tag "$i")
    # shellcheck disable=SC2046
    floor iceoryx2-pingpong --mode spin --interval-us 1000 --warmup 100 --n "$N_PACED" $(pair_tag "$i")
    # shellcheck disable=SC2046
    sys --row e2e-1khz-spin --seconds "$PAIR_T" $(pair_tag "$i")
    # shellcheck disable=SC2046
    floor iceoryx2-pingpong --mode spin --n "$N_PP" $(pair_tag "$i" for-pd)
    # shellcheck disable=SC2046
    sys --row e2e-1khz-spin-pd --seconds "$PAIR_T" $(pair_tag "$i")
  done
  # End to end: plant publishes state k -> plant holds the torque for k.
  sys --row e2e-1khz-sleep --seconds "$SYS_T"
  sys --row e2e-1khz-hybrid --seconds "$SYS_T"
  sys --row e2e-10khz-spin --seconds "$SYS_T"
  sys --row e2e-100hz-sleep --seconds "$SYS_T"
  local law
  for law in $(laws); do
    sys --row "e2e-1khz-sleep-$law" --seconds "$LAW_T"
  done
  # Lockstep throughput, the paper scenario (the compiled-in canonical one),
  # with the launcher's default hand-over on 2+ CPUs (hybrid, plant on CPU 0
  # and daemon on CPU 1), then the event hand-over it replaced, placed as it was
  # (plant and daemon on CPU 0, trajectory-gen on CPU 1): docs/benchmarks.md
  sys --row lockstep-sim-seconds-per-second --seconds "$LOCK_SIM" --repeats "$LOCK_REP" --pin 0,1 \
    --handshake hybrid
  sys --row lockstep-sim-seconds-per-second --seconds "$LOCK_SIM" --repeats "$LOCK_REP" --pin 0,0 \
    --handshake event --tag event-handshake
  if [ "$LOCK_LAWS" = 1 ]; then
    for law in $(laws); do
      sys --row "lockstep-sim-seconds-per-second-$law" --seconds "$LOCK_SIM" --repeats 1 --pin 0,1 \
        --handshake hybrid
    done
  fi
}

# ------------------------------------------------------------------ the run, in order
run_all() {
  floor crossbeam-pingpong --n "$N_PP"
  # (iceoryx2-pingpong-spin runs in system_rows, interleaved with e2e-1khz-spin)
  floor iceoryx2-pingpong --mode event --n "$N_EV"
  floor udp-pingpong --n "$N_PP"
  floor uds-pingpong --n "$N_PP"
  floor bare-timer --rate-hz 10000 --wait sleep --seconds "$T"
  floor bare-timer --rate-hz 10000 --wait hybrid --seconds "$T"
  system_rows   # runs the 1 kHz bare-timer rows, interleaved with the daemon's
  # the floors the system rows are read against, once more after them
  floor bare-timer --rate-hz 1000 --wait sleep --seconds "$T" --tag after
  floor iceoryx2-pingpong --mode spin --n "$N_PP" --tag after
  floor iceoryx2-pingpong --mode event --n "$N_EV" --tag after
  # remote rows (docs/remote.md): a system + read-only zenoh gateway on
  # loopback TCP, measured from a zenoh client session (bench/src/remote.rs)
  row "$bindir/bench-remote" --row remote-status-rtt --bin-dir "$bindir" --n "${N_REMOTE:-500}"
  row "$bindir/bench-remote" --row remote-telemetry-latency --bin-dir "$bindir" --n "${N_REMOTE:-500}"
  # dynamics vs Pinocchio's C++ (built once: scripts/pinocchio-bench.sh); the
  # timing, interleaving and ratios are bench-dynamics' (bench/src/dynamics.rs)
  echo "  running: bench-dynamics" >&2
  pin_bin=$("$root/scripts/pinocchio-bench.sh") && "$bindir/bench-dynamics" $([ "$quick" = 1 ] && echo --quick) \
    --pinocchio "$pin_bin" --robots "$root/robots" --rows-out "$rows_file" --ratios-out "$dyn_ratios" \
    || { echo "bench.sh: bench-dynamics failed" >&2; failed=1; }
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
    return f"{v:g} {unit}" if key == "p50_ns" else f"{v:g}"   # the unit once per row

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

# Ratios system / floor, both measured in this run.
by = {r["name"]: r for r in rows}
ratios = {}
def ratio(key, num, den, field, target, ok):
    a, b = by.get(num), by.get(den)
    if not a or not b or not b.get(field):
        return
    v = a[field] / b[field]
    ratios[key] = {"value": round(v, 3), "system_ns": a[field], "floor_ns": b[field],
                   "target": target, "met": bool(ok(v, a[field], b[field]))}
ratio("e2e-1khz-spin / iceoryx2-pingpong-spin p50", "e2e-1khz-spin", "iceoryx2-pingpong-spin",
      "p50_ns", "<= 1.5", lambda v, a, b: v <= 1.5)
for m in ("sleep", "hybrid", "spin"):
    w, t = f"wake-lateness-1khz-{m}", f"bare-timer-1khz-{m}"
    ratio(f"{w} / {t} p50", w, t, "p50_ns", "<= 1.1 or within 2 us",
          lambda v, a, b: v <= 1.1 or a - b <= 2000)
    ratio(f"{w} / {t} p99", w, t, "p99_ns", "<= 1.5", lambda v, a, b: v <= 1.5)
    a, b = by.get(w), by.get(t)
    if a and b and a["n"] and b["n"]:
        fa, fb = a["missed"] / a["n"], b["missed"] / b["n"]
        ratios[f"{w} / {t} missed"] = {"system_frac": round(fa, 5), "floor_frac": round(fb, 5),
                                      "target": "system <= floor + 0.01",
                                      "met": fa <= fb + 0.01}
# Interleaved ratios: each system row is paired with the floor row run just
# before it (A B A B ...); the ratio is the median of the per-pair ratios,
# with its spread. The rows' order in the file is the order of the run.
import re, statistics
def quartiles(v):
    s = sorted(v)
    if len(s) < 2:
        return s[0], s[0]
    q = statistics.quantiles(s, n=4, method="inclusive")
    return q[0], q[2]

def pairs(sys_re, floor_re):
    out, floor = [], None
    for r in rows:
        if re.fullmatch(floor_re, r["name"]):
            floor = r
        elif re.fullmatch(sys_re, r["name"]) and floor is not None:
            out.append((r, floor))
            floor = None
    return out

def spread(vals, digits=3):
    q1, q3 = quartiles(vals)
    return {"median": round(statistics.median(vals), digits), "min": round(min(vals), digits),
            "max": round(max(vals), digits), "iqr": [round(q1, digits), round(q3, digits)],
            "pairs": [round(v, digits) for v in vals], "n_pairs": len(vals)}

def paired_ratio(key, sys_re, floor_re, field, target, ok):
    ps = [(a, b) for a, b in pairs(sys_re, floor_re) if b.get(field)]
    if not ps:
        return
    vals = [a[field] / b[field] for a, b in ps]
    d = spread(vals)
    d.update({"value": d["median"], "method": "median of per-pair ratios, floor run just before system",
              "system_ns": [a[field] for a, _ in ps], "floor_ns": [b[field] for _, b in ps],
              "target": target,
              "met": bool(ok(d["median"], statistics.median([a[field] for a, _ in ps]),
                             statistics.median([b[field] for _, b in ps])))})
    ratios[key] = d

paired_ratio("e2e_spin_over_floor", r"e2e-1khz-spin(-pair\d+)?", r"iceoryx2-pingpong-spin(-pair\d+)?",
             "p50_ns", "<= 1.5", lambda v, a, b: v <= 1.5)
# The same e2e against the ping-pong paced at 1 kHz (the rate of the row):
# what the loop adds to iceoryx2 at the rate it runs.
PACED = r"iceoryx2-pingpong-spin-every-1000us(-pair\d+)?"
paired_ratio("e2e_spin_over_paced_floor", r"e2e-1khz-spin(-pair\d+)?", PACED,
             "p50_ns", "<= 1.5", lambda v, a, b: v <= 1.5)
for m in ("sleep", "hybrid", "spin"):
    sre, fre = rf"wake-lateness-1khz-{m}(-pair\d+)?", rf"bare-timer-1khz-{m}(-pair\d+)?"
    paired_ratio(f"wake_lateness_{m}_p50_over_floor", sre, fre, "p50_ns", "<= 1.1 or within 2 us",
                 lambda v, a, b: v <= 1.1 or a - b <= 2000)
    paired_ratio(f"wake_lateness_{m}_p99_over_floor", sre, fre, "p99_ns", "<= 1.5",
                 lambda v, a, b: v <= 1.5)

# The loop's own overhead: e2e - floor round trip - the law's compute, per pair.
overhead = {}
for law, sre, fre in (("ct-nominal", r"e2e-1khz-spin(-pair\d+)?", r"iceoryx2-pingpong-spin(-pair\d+)?"),
                      ("pd", r"e2e-1khz-spin-pd(-pair\d+)?", r"iceoryx2-pingpong-spin-for-pd(-pair\d+)?")):
    ps = [(a, b) for a, b in pairs(sre, fre) if a.get("compute_p50_ns") is not None]
    if ps:
        vals = [a["p50_ns"] - b["p50_ns"] - a["compute_p50_ns"] for a, b in ps]
        d = spread(vals, 0)
        d.update({"value": d["median"], "target": "<= 200",
                  "met": d["median"] <= 200,
                  "e2e_p50_ns": [a["p50_ns"] for a, _ in ps],
                  "floor_p50_ns": [b["p50_ns"] for _, b in ps],
                  "compute_p50_ns": [a["compute_p50_ns"] for a, _ in ps],
                  "method": "e2e p50 - floor round-trip p50 (run just before) - the law's compute_ns p50, per pair; median"})
        overhead[law] = d
# ct-nominal's overhead over the paced floor (the pd pairs have none of their own).
ps = [(a, b) for a, b in pairs(r"e2e-1khz-spin(-pair\d+)?", PACED) if a.get("compute_p50_ns") is not None]
if ps:
    vals = [a["p50_ns"] - b["p50_ns"] - a["compute_p50_ns"] for a, b in ps]
    d = spread(vals, 0)
    d.update({"value": d["median"], "target": "<= 200", "met": d["median"] <= 200,
              "e2e_p50_ns": [a["p50_ns"] for a, _ in ps],
              "floor_p50_ns": [b["p50_ns"] for _, b in ps],
              "compute_p50_ns": [a["compute_p50_ns"] for a, _ in ps],
              "method": "e2e p50 - 1 kHz-paced ping-pong p50 (same pair) - the law's compute_ns p50, per pair; median"})
    overhead["ct-nominal-vs-paced-floor"] = d

if ratios:
    print()
    print("ratios (system / floor, same run)")
    kw = max(len(k) for k in ratios)
    for k, r in ratios.items():
        if "pairs" in r:
            val = (f'{r["value"]:.2f}x  median of {r["n_pairs"]} interleaved pairs, '
                   f'min {r["min"]:.2f} / IQR {r["iqr"][0]:.2f}-{r["iqr"][1]:.2f} / max {r["max"]:.2f}')
        elif "value" in r:
            val = f'{r["value"]:.2f}x  ({r["system_ns"] / 1000:.2f} / {r["floor_ns"] / 1000:.2f} us)'
        else:
            val = f'{100 * r["system_frac"]:.2f} % vs {100 * r["floor_frac"]:.2f} % of periods'
        print(f'  {k.ljust(kw)}  {val}  target {r["target"]}: {"met" if r["met"] else "NOT met"}')

if overhead:
    print()
    print("loop overhead (e2e-1khz-spin[-law] p50 - iceoryx2-pingpong-spin[-every-1000us] p50 - law compute p50, per pair)")
    for law, d in overhead.items():
        print(f'  {law.ljust(26)} {d["value"] / 1000:.2f} us  median of {d["n_pairs"]} pairs, '
              f'min {d["min"] / 1000:.2f} / IQR {d["iqr"][0] / 1000:.2f}-{d["iqr"][1] / 1000:.2f} / max {d["max"] / 1000:.2f} us; '
              f'compute p50 {statistics.median(d["compute_p50_ns"]) / 1000:.2f} us  '
              f'target {d["target"]} ns: {"met" if d["met"] else "NOT met"}')

if json_path:
    doc = {
        "machine": {
            "cpu": os.environ["BENCH_CPU"],
            "cores": int(os.environ["BENCH_CORES"]),
            "kernel": os.environ["BENCH_KERNEL"],
            "date": os.environ["BENCH_DATE"],
        },
        "rows": rows,
        "ratios": ratios,
        "overhead_ns": overhead,
    }
    with open(json_path, "w") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")
    print(f"\nwrote {json_path}")
PY
py_rc=$?
[ $py_rc -eq 0 ] || { echo "bench.sh: could not assemble the table" >&2; exit 1; }
if [ -n "$json" ] && [ -s "$dyn_ratios" ]; then
  "$bindir/bench-dynamics" merge --json "$json" --ratios "$dyn_ratios" || failed=1
fi
exit $failed

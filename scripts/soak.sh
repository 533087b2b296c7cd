#!/usr/bin/env bash
# A long realtime run on the default configuration with an observer that
# attaches and leaves every second (armctl stats, status and a one-update
# monitor in turn), as an operator's tools would. Prints each process's RSS
# at the start, after the first minute and at the end, the /dev/shm entries
# before and after, the safe states that no fault caused, the bridged input
# gaps and the deadline misses.
#
#   scripts/soak.sh [--minutes N] [--no-observer] [--json PATH]
#
# Exit status: 0 if the run ended with no safe state but the final shutdown,
# /dev/shm unchanged, and every process grew by at most 256 kB after its
# first minute.
set -u -o pipefail
trap 'echo "soak: stopped before the run started" >&2; exit 130' INT TERM
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
minutes=10; observer=1; json=""
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) minutes=$2; shift 2 ;;
    --no-observer) observer=0; shift ;;
    --json) json=$2; shift 2 ;;
    -h|--help) sed -n 2,14p "$0"; exit 0 ;;
    *) echo "soak: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
python3 -c "import sys; m=float(sys.argv[1]); sys.exit(0 if 0 < m <= 1440 else 1)" "$minutes" 2>/dev/null \
  || { echo "soak: --minutes '$minutes': want a number in (0, 1440]" >&2; exit 2; }
bin="$root/target/release"
for b in plant-sim trajectory-gen controller-daemon armctl; do
  [ -x "$bin/$b" ] || { echo "soak: $bin/$b missing: cargo build --release --bins" >&2; exit 1; }
done
secs=$(python3 -c "print(int(float('$minutes') * 60))")
ns="soak-$$"
out=$(mktemp -d "${TMPDIR:-/tmp}/soak.XXXXXX")
ls -1 /dev/shm | sort >"$out/shm.before"

"$root/scripts/launch.sh" --no-build --duration "$secs" --namespace "$ns" --out-dir "$out/run" \
  --summary-json "$out/summary.json" >"$out/launch.log" 2>&1 &
launcher=$!
trap 'kill -TERM $launcher 2>/dev/null; wait $launcher; echo "soak: interrupted; logs in $out" >&2; exit 130' INT TERM

# The three processes of this namespace, by name (bounded wait).
declare -A pid=()
for _ in $(seq 100); do
  for p in $(pgrep -f -- "--namespace $ns " 2>/dev/null); do
    c=$(cat "/proc/$p/comm" 2>/dev/null) || continue
    case "$c" in plant-sim|trajectory-gen|controller-daem*) pid[$c]=$p ;; esac
  done
  [ ${#pid[@]} -ge 3 ] && break
  sleep 0.1
done
[ ${#pid[@]} -ge 3 ] || { echo "soak: the three processes did not start; see $out/launch.log" >&2; kill -TERM $launcher; wait $launcher; exit 1; }
rss() { awk '/^VmRSS/ {print $2}' "/proc/$1/status" 2>/dev/null || echo 0; }
# One row per process per second: t, process, RssAnon, RssFile, RssShmem (kB),
# so that growth can be told apart from the shared-memory pages that come and
# go with the observers (rss.csv in the output folder; plot it by process).
echo "t_s,process,rss_anon_kb,rss_file_kb,rss_shmem_kb" >"$out/rss.csv"
sample() {
  for c in "${!pid[@]}"; do
    awk -v t="$1" -v c="$c" '/^RssAnon/ {a=$2} /^RssFile/ {f=$2} /^RssShmem/ {s=$2}
      END { if (a != "") printf "%s,%s,%s,%s,%s\n", t, c, a, f, s }' "/proc/${pid[$c]}/status" 2>/dev/null >>"$out/rss.csv"
  done
}
declare -A rss0=() rss1=() rss2=()
sleep 5
for c in "${!pid[@]}"; do rss0[$c]=$(rss "${pid[$c]}"); done
t0=$SECONDS; t=5; k=0; first_minute_done=0
while kill -0 $launcher 2>/dev/null && [ $t -lt $((secs + 30)) ]; do
  if [ "$observer" = 1 ]; then
    case $((k % 3)) in
      0) timeout 10 "$bin/armctl" stats --namespace "$ns" >/dev/null 2>&1 ;;
      1) timeout 10 "$bin/armctl" status --namespace "$ns" >/dev/null 2>&1 ;;
      2) timeout 10 "$bin/armctl" monitor --count 1 --namespace "$ns" >/dev/null 2>&1 ;;
    esac
    k=$((k + 1))
  fi
  sleep 1; t=$((SECONDS - t0 + 5))
  sample "$t"
  if [ $first_minute_done = 0 ] && [ $t -ge 60 ]; then
    for c in "${!pid[@]}"; do rss1[$c]=$(rss "${pid[$c]}"); done
    first_minute_done=1
  fi
  # the last reading while they still run
  if [ $t -le $((secs - 2)) ]; then
    for c in "${!pid[@]}"; do r=$(rss "${pid[$c]}"); [ "$r" != 0 ] && rss2[$c]=$r; done
  fi
done
wait $launcher; lrc=$?
trap - INT TERM
ls -1 /dev/shm | sort >"$out/shm.after"

python3 - "$out" "$lrc" "$minutes" "$observer" "$json" \
  "$(for c in "${!pid[@]}"; do echo -n "$c=${rss0[$c]:-0},${rss1[$c]:-0},${rss2[$c]:-0};"; done)" <<'PY'
import json, sys
out, lrc, minutes, observer, jpath, rs = sys.argv[1:7]
ok = True
before = open(f"{out}/shm.before").read().split()
after = open(f"{out}/shm.after").read().split()
added = sorted(set(after) - set(before)); removed = sorted(set(before) - set(after))
print(f"soak: {minutes} min realtime, default config, observer attaching every second: {'yes' if observer == '1' else 'no'}")
print(f"launcher exit status {lrc}")
if lrc != "0": ok = False
rows = {}
series = {}
for line in open(f"{out}/rss.csv").read().split("\n")[1:]:
    if not line: continue
    t, c, a, f, sh = line.split(",")
    series.setdefault(c, []).append((int(t), int(a), int(f), int(sh)))
def med(v):
    v = sorted(v); return v[len(v) // 2] if v else 0
print("RSS (kB): total at 5 s / 1 min / end; growth after the first minute as the median of the")
print("last 30 s minus the median of 60-90 s, in all and of the process's own heap (RssAnon):")
for item in filter(None, rs.split(";")):
    name, vals = item.split("=")
    r0, r1, r2 = (int(x) for x in vals.split(","))
    sr = series.get(name, [])
    tmax = max((x[0] for x in sr), default=0)
    early = [x for x in sr if 60 <= x[0] < 90]
    late = [x for x in sr if x[0] > tmax - 30]
    tot = lambda x: x[1] + x[2] + x[3]
    g_total = med([tot(x) for x in late]) - med([tot(x) for x in early])
    g_anon = med([x[1] for x in late]) - med([x[1] for x in early])
    swing = (max((tot(x) for x in sr if x[0] >= 60), default=0) - min((tot(x) for x in sr if x[0] >= 60), default=0))
    rows[name] = {"rss_kb_start": r0, "rss_kb_1min": r1, "rss_kb_end": r2,
                  "growth_after_1min_kb": g_total, "anon_growth_after_1min_kb": g_anon,
                  "swing_after_1min_kb": swing}
    bad = g_total > 256 or g_anon > 256
    if bad: ok = False
    flag = "   ** more than 256 kB **" if bad else ""
    print(f"  {name:<18} {r0} / {r1} / {r2}: growth {g_total:+d} kB, heap {g_anon:+d} kB (swing after 1 min {swing} kB){flag}")
print(f"per-second RSS by kind: {out}/rss.csv")
print(f"/dev/shm: {len(before)} entries before, {len(after)} after; added {added or 'none'}, removed {removed or 'none'}")
if added: ok = False
try:
    s = json.load(open(f"{out}/summary.json"))
except Exception as e:
    print(f"no summary: {e}"); s = {}; ok = False
unc = [x for x in s.get("safe_states", []) if x.get("cause") != "shutdown"]
p = s.get("plant", {})
pf = p.get("faults", p)
print(f"safe states no fault caused: {len(unc)} {unc if unc else ''}")
if unc: ok = False
def gaps(g): 
    g = g or {}
    return f"{g.get('bridged', 0)} bridged ({g.get('over_grace', 0)} past the grace), {g.get('latched', 0)} latched, longest {g.get('max_ns', 0) / 1e6:.1f} ms"
print(f"state gaps: {gaps(s.get('state_gaps'))}")
print(f"setpoint gaps: {gaps(s.get('setpoint_gaps'))}")
print(f"plant command gaps: {gaps(p.get('command_gaps'))}; plant safe state: {pf.get('safe_state')}")
if pf.get("safe_state"): ok = False
print(f"deadline misses {s.get('deadline_misses')} of {s.get('ticks')} ticks; I1 = {s.get('i1', float('nan')):.3e}, I2 = {s.get('i2', float('nan')):.3e}")
if jpath:
    json.dump({"minutes": float(minutes), "observer": observer == "1", "launcher_exit": int(lrc), "rss": rows,
               "shm_added": added, "shm_removed": removed, "unprovoked_safe_states": unc,
               "state_gaps": s.get("state_gaps"), "setpoint_gaps": s.get("setpoint_gaps"),
               "command_gaps": p.get("command_gaps"), "deadline_misses": s.get("deadline_misses"),
               "ticks": s.get("ticks"), "i1": s.get("i1"), "i2": s.get("i2"), "pass": ok}, open(jpath, "w"), indent=1)
print("soak: PASS" if ok else "soak: FAIL")
sys.exit(0 if ok else 1)
PY
rc=$?
echo "logs: $out"
exit $rc

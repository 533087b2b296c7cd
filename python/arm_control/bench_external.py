"""The external law's cost at 1 kHz, measured in one running system
(scripts/bench-external.sh starts it): the daemon alternates between
``external`` (a Python law served by run_law) and the same law in Rust,
segment by segment, so both see the same machine at the same time; per
segment it reads every tick's telemetry.

Per law: the tick's compute time as the daemon measures it (for
``external`` the whole round trip daemon → Python → daemon), the deadline
misses and, for ``external``, the ticks another law stood in for. The
median over segment pairs of external's p50 over Rust's p50 is the ratio.
Per swap into ``external``: the ticks the Rust law stood in for before the
law process's first answer (the swap takes effect there) and the swap's
torque step (from the daemon's summary, ``swaps``).

    python -m arm_control.bench_external --namespace NS --seconds 60 --rust ct-nominal
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Dict, List

from . import messages as m
from .client import ArmClient


def pct(v: List[int], q: float) -> int:
    s = sorted(v)
    return s[min(len(s) - 1, int(q * len(s)))] if s else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m arm_control.bench_external", description=__doc__.split("\n\n")[0])
    ap.add_argument("--namespace", required=True)
    ap.add_argument("--seconds", type=float, default=60.0, help="measured time in all (default 60)")
    ap.add_argument("--segment", type=float, default=5.0, help="one law's turn, s (default 5)")
    ap.add_argument("--rust", default="ct-nominal", help="the Rust law interleaved as the floor")
    ap.add_argument("--label", default="blocking", help="how the law process waits (for the rows)")
    ap.add_argument("--json", metavar="PATH", help="write the rows here")
    a = ap.parse_args(argv)
    segs: Dict[str, List[dict]] = {"external": [], a.rust: []}
    swaps_in: List[dict] = []
    with ArmClient(a.namespace, timeout=5.0) as arm:
        tele = arm.telemetry(buffer=4096)
        n = max(2, int(round(a.seconds / a.segment)))
        for i in range(n):
            law = "external" if i % 2 == 0 else a.rust
            ans = arm.swap(law)
            # up to the swap's reply: the last segment's tail, then the ticks
            # before the law's first answer (the old law stands in for those)
            pre = tele.drain()
            if law == "external":
                before = sum(1 for r in pre if r.flags & m.TELEMETRY_STAND_IN and str(r.controller) == a.rust)
                swaps_in.append({"tick": ans.tick, "old_law_stood_in": before})
            # half a second to settle after the swap, then the segment
            time.sleep(0.5)
            tele.drain()
            recs = list(tele.iter(idle_timeout=2.0, duration=a.segment))
            # every tick of the segment: a tick the fallback stood in for
            # costs the whole budget, and counts in the figures as it did in the loop
            compute = [r.compute_ns for r in recs]
            misses = recs[-1].deadline_misses - recs[0].deadline_misses if recs else 0
            stand = sum(1 for r in recs if r.flags & m.TELEMETRY_STAND_IN)
            segs[law].append(
                {"ticks": len(recs), "p50": pct(compute, 0.5), "p99": pct(compute, 0.99), "max": max(compute, default=0),
                 "misses": misses, "stand_ins": stand}
            )
        arm.swap(a.rust)
        status = arm.status()
    rows = []
    for law, ss in segs.items():
        ticks = sum(s["ticks"] for s in ss)
        rows.append({
            "row": f"external-{a.label}" if law == "external" else f"rust-{law}",
            "law": law,
            "segments": len(ss),
            "ticks": ticks,
            "compute_p50_us": statistics.median(s["p50"] for s in ss) / 1e3,
            "compute_p99_us": statistics.median(s["p99"] for s in ss) / 1e3,
            "compute_max_us": max(s["max"] for s in ss) / 1e3,
            "deadline_misses": sum(s["misses"] for s in ss),
            "miss_rate": sum(s["misses"] for s in ss) / max(ticks, 1),
            "stand_in_ticks": sum(s["stand_ins"] for s in ss),
        })
    pairs = list(zip(segs["external"], segs[a.rust]))
    ratio = statistics.median(e["p50"] / max(r["p50"], 1) for e, r in pairs)
    out = {"python": sys.version.split()[0], "rows": rows, "external_over_rust_p50_median": ratio,
           "alarms": status.get("alarms", []), "swaps_in": swaps_in}
    print(f"{'row':<22} {'ticks':>7} {'p50 µs':>9} {'p99 µs':>9} {'max µs':>9} {'misses':>7} {'miss %':>7} {'stand-ins':>9}")
    for r in rows:
        print(f"{r['row']:<22} {r['ticks']:>7} {r['compute_p50_us']:>9.1f} {r['compute_p99_us']:>9.1f} "
              f"{r['compute_max_us']:>9.1f} {r['deadline_misses']:>7} {100 * r['miss_rate']:>7.3f} {r['stand_in_ticks']:>9}")
    print(f"external / {a.rust} compute p50, median over {len(pairs)} interleaved pairs: {ratio:.0f}x; "
          f"Python {out['python']}; alarms: {len(out['alarms'])}")
    late = [s["old_law_stood_in"] for s in swaps_in if s["old_law_stood_in"]]
    print(f"swaps into external: {len(swaps_in)}; the law process missed its first tick(s) in {len(late)} "
          f"({sum(late)} ticks, {a.rust} stood in); the steps are in the daemon's summary (swaps)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Pinocchio's answer to `armctl model` (the same arguments, the same JSON keys):
    target/oracle-venv/bin/python tests/oracle/pin_model.py --urdf robots/panda.urdf \
        --q 0.1,... [--qd ...] [--qdd ...] [--tip LINK] [--payload KG] [--armature a,...]
prints {"dof", "joints", "M", "C_qd", "g", "tau", "qdd_aba", "Y", "pi", ...}
with tau = rnea(q, qd, qdd) and qdd_aba = aba(q, qd, tau), friction left out.
With --against FILE (the output of `armctl model ... --json`), prints instead
each quantity's relative difference, max|ours - pin| / max(max|pin|, 1e-3).
"""
import argparse
import json
import pathlib
import sys

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import pinocchio_oracle as oracle  # noqa: E402


def floats(s):
    return [float(x) for x in s.split(",")]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--urdf", required=True)
    ap.add_argument("--tip")
    ap.add_argument("--payload", type=float, default=0.0)
    ap.add_argument("--armature", type=floats)
    ap.add_argument("--q", type=floats, required=True)
    ap.add_argument("--qd", type=floats)
    ap.add_argument("--qdd", type=floats)
    ap.add_argument("--against")
    a = ap.parse_args()
    probe = pin.buildModelFromUrdf(a.urdf)
    nv = probe.nv
    # the default tip, as armctl's: the last moving joint's child link = that joint's frame
    tip = a.tip or next(f.name for f in probe.frames if f.parentJoint == nv and f.type == pin.FrameType.BODY)
    payload = {"mass": a.payload, "com": [0, 0, 0], "inertia": [0] * 6} if a.payload else None
    model = oracle.build(a.urdf, tip, a.armature or [0.0] * nv, payload, [0.0, 0.0, -9.81])
    q = np.array(a.q)
    qd = np.array(a.qd) if a.qd else np.zeros(nv)
    qdd = np.array(a.qdd) if a.qdd else np.zeros(nv)
    d = model.createData()
    tau = pin.rnea(model, d, q, qd, qdd).copy()
    ans = oracle.answer(model, q, qd, qdd, tau)
    n = model.nv
    doc = {
        "library": f"pinocchio {pin.__version__}", "urdf": a.urdf, "tip": tip, "dof": n,
        "joints": [model.names[i] for i in range(1, model.njoints)],
        "q": q.tolist(), "qd": qd.tolist(), "qdd": qdd.tolist(),
        "M": np.array(ans["M"]).reshape(n, n).tolist(), "C_qd": ans["cqd"], "g": ans["g"],
        "tau": ans["tau"], "qdd_aba": ans["qdd_aba"],
        "Y": np.array(ans["Y"]).reshape(n, 10 * n).tolist(), "pi": oracle.parameters(model).tolist(),
    }
    if a.against:
        ours = json.load(open(a.against))
        assert ours["joints"] == doc["joints"], "joint names differ"
        for k in ("M", "C_qd", "g", "tau", "qdd_aba", "Y", "pi"):
            o, p = np.array(ours[k], dtype=float), np.array(doc[k], dtype=float)
            err = np.abs(o - p).max() / max(np.abs(p).max(), 1e-3)
            print(f"{k:8s} max|pin| {np.abs(p).max():10.4g}  relative difference {err:.2e}")
        return
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Generates dynamics/tests/fixtures/<arm>.json from Pinocchio (pin==4.1.0) for
every shipped arm: 200 random states within the joint limits, and for each
M, tau = RNEA, g, C*qd, ABA(q, qd, tau_in), the joint-torque regressor Y and
the Coriolis matrix C, plus kinetic and potential energy.

    python3 -m venv V && V/bin/pip install pin==4.1.0
    V/bin/python tests/oracle/make_fixtures.py

The states are drawn here (numpy, fixed seed per arm), so the fixtures are
Pinocchio's numbers only. dynamics/tests/oracle_fixtures.rs reads them.
"""
import json
import pathlib
import sys

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import pinocchio_oracle as oracle  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = ROOT / "dynamics" / "tests" / "fixtures"
N_STATES = 200

# armature and payload are set so the fixtures exercise them (URDF has no
# armature field); the paper's are canonical.toml's: J n^2 = 2.5e-4 * 50^2,
# and m_p = 2 kg at the end of link 2.
ARMS = {
    "panda": {"tip": "panda_hand", "armature": [0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05],
              "payload": {"mass": 1.2, "com": [0.01, -0.02, 0.08],
                          "inertia": [0.004, 0.0002, -0.0003, 0.005, 0.0004, 0.003]}},
    "ur5": {"tip": "tool0", "armature": [0.2, 0.2, 0.2, 0.05, 0.05, 0.05],
            "payload": {"mass": 2.0, "com": [0.0, 0.03, 0.05],
                        "inertia": [0.002, 0.0, 0.0001, 0.003, 0.0, 0.0025]}},
    "xarm7": {"tip": "link_eef", "armature": [0.0] * 7, "payload": None},
    "paper": {"tip": "tip", "armature": [0.625, 0.625],
              "payload": {"mass": 2.0, "com": [0.0, 0.0, 0.0], "inertia": [0.0] * 6}},
    # continuous joints (one angle for us, (cos, sin) for Pinocchio): the xArm7
    # with its four unlimited-range joints made continuous, written below
    "xarm7_continuous": {"tip": "link_eef", "armature": [0.05] * 7,
                         "payload": {"mass": 0.5, "com": [0.0, 0.0, 0.05], "inertia": [0.0] * 6},
                         "urdf": "dynamics/tests/fixtures/xarm7_continuous.urdf"},
}
CONTINUOUS = ["joint1", "joint3", "joint5", "joint7"]


def write_continuous_xarm():
    text = (ROOT / "robots" / "xarm7.urdf").read_text()
    for j in CONTINUOUS:
        old = f'<joint name="{j}" type="revolute">'
        assert old in text, old
        text = text.replace(old, f'<joint name="{j}" type="continuous">')
    text = text.replace("<robot ", "<!-- robots/xarm7.urdf with joint1, joint3, joint5, joint7 made "
                        "continuous by tests/oracle/make_fixtures.py -->\n<robot ", 1)
    (OUT / "xarm7_continuous.urdf").write_text(text)


def draw(model, rng):
    """One angle per joint within its limits (a continuous joint: in ±pi)."""
    lo, hi = [], []
    for j in model.joints[1:]:
        if j.nq == 2:
            lo.append(-np.pi)
            hi.append(np.pi)
        else:
            lo.append(model.lowerPositionLimit[j.idx_q])
            hi.append(model.upperPositionLimit[j.idx_q])
    vmax = np.minimum(model.velocityLimit, 10.0)
    q = rng.uniform(lo, hi)
    qd = rng.uniform(-vmax, vmax)
    qdd = rng.uniform(-10.0, 10.0, model.nv)
    # ABA's input: the torque of another random acceleration
    tau_in = pin.rnea(model, model.createData(), oracle.config(model, q), qd,
                      rng.uniform(-10.0, 10.0, model.nv))
    return q, qd, qdd, tau_in


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    write_continuous_xarm()
    for seed, (name, arm) in enumerate(ARMS.items(), start=1):
        urdf = arm.get("urdf", f"robots/{name}.urdf")
        gravity = [0.0, 0.0, -9.81]
        model = oracle.build(str(ROOT / urdf), arm["tip"], arm["armature"], arm["payload"], gravity)
        rng = np.random.default_rng(seed)
        states = []
        for _ in range(N_STATES):
            q, qd, qdd, tau_in = draw(model, rng)
            s = {"q": q.tolist(), "qd": qd.tolist(), "qdd": qdd.tolist(), "tau_in": tau_in.tolist()}
            s.update(oracle.answer(model, q, qd, qdd, tau_in))
            states.append(s)
        doc = {
            "generator": "tests/oracle/make_fixtures.py", "pinocchio": pin.__version__,
            "urdf": urdf, "tip": arm["tip"], "seed": seed, "nv": model.nv,
            "joints": [model.names[i] for i in range(1, model.njoints)],
            "armature": arm["armature"], "payload": arm["payload"], "gravity": gravity,
            "pi": oracle.parameters(model).tolist(), "states": states,
        }
        path = OUT / f"{name}.json"
        path.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
        print(f"wrote {path.relative_to(ROOT)}: {N_STATES} states, nv {model.nv}")


if __name__ == "__main__":
    main()

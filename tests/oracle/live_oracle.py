#!/usr/bin/env python3
"""The live oracle: reads one JSON request on stdin,
    {"arms": [{"urdf", "tip", "armature", "payload", "gravity",
               "states": [{"q", "qd", "qdd", "tau_in"}, ...]}, ...]}
and prints Pinocchio's answers (pinocchio_oracle.answer) for every state as
one JSON line: {"pinocchio": version, "arms": [[answer, ...], ...]}.
dynamics/tests/live_oracle.rs draws the states and compares.
"""
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import pinocchio as pin  # noqa: E402
import pinocchio_oracle as oracle  # noqa: E402


def main():
    req = json.load(sys.stdin)
    out = []
    for arm in req["arms"]:
        model = oracle.build(arm["urdf"], arm["tip"], arm["armature"], arm["payload"], arm["gravity"])
        out.append([oracle.answer(model, s["q"], s["qd"], s["qdd"], s["tau_in"]) for s in arm["states"]])
    json.dump({"pinocchio": pin.__version__, "arms": out}, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()

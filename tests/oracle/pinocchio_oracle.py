"""Pinocchio as the oracle of the `dynamics` crate: the one place that turns a
robot description + states into Pinocchio's answers. Used by
make_fixtures.py (committed fixtures) and live_oracle.py (the live test).

Needs only `pin` (pip install pin==4.1.0).
"""
import numpy as np
import pinocchio as pin


def build(urdf, tip, armature, payload, gravity):
    """The Pinocchio model of `urdf`, with armature, gravity and a payload held
    by frame `tip` (mass, com in the tip frame, inertia about the com as
    [ixx, ixy, ixz, iyy, iyz, izz])."""
    model = pin.buildModelFromUrdf(urdf)
    model.armature = np.asarray(armature, dtype=float)
    model.gravity.linear = np.asarray(gravity, dtype=float)
    if payload and payload["mass"] > 0.0:
        fid = model.getFrameId(tip)
        if fid >= len(model.frames):
            raise SystemExit(f"{urdf}: no frame {tip}")
        frame = model.frames[fid]
        xx, xy, xz, yy, yz, zz = payload["inertia"]
        i_c = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        body = pin.Inertia(payload["mass"], np.asarray(payload["com"], dtype=float), i_c)
        model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + frame.placement.act(body)
    return model


def parameters(model):
    return np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])


def config(model, q):
    """Our configuration (one angle per joint) as Pinocchio's: a continuous
    joint is (cos q, sin q) there."""
    out = []
    for j in model.joints[1:]:
        x = float(q[j.idx_v])
        out += [np.cos(x), np.sin(x)] if j.nq == 2 else [x]
    return np.array(out)


def answer(model, q, qd, qdd, tau_in):
    """Everything the fixtures hold for one state, as plain lists. `q` is ours
    (one number per joint)."""
    d = model.createData()
    q, qd, qdd, tau_in = (np.asarray(x, dtype=float) for x in (q, qd, qdd, tau_in))
    q = config(model, q)
    m = pin.crba(model, d, q)
    m = np.triu(m) + np.triu(m, 1).T  # older versions fill the upper triangle only
    tau = pin.rnea(model, d, q, qd, qdd).copy()
    g = pin.computeGeneralizedGravity(model, d, q).copy()
    cqd = pin.rnea(model, d, q, qd, np.zeros(model.nv)) - g
    qdd_aba = pin.aba(model, d, q, qd, tau_in).copy()
    y = pin.computeJointTorqueRegressor(model, d, q, qd, qdd).copy()
    c = pin.computeCoriolisMatrix(model, d, q, qd).copy()
    ke = pin.computeKineticEnergy(model, d, q, qd)
    pe = pin.computePotentialEnergy(model, d, q)
    return {
        "M": m.ravel().tolist(), "tau": tau.tolist(), "g": g.tolist(), "cqd": cqd.tolist(),
        "qdd_aba": qdd_aba.tolist(), "Y": y.ravel().tolist(), "C": c.ravel().tolist(),
        "kinetic": float(ke), "potential": float(pe),
    }

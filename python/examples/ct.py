"""Computed torque on the nominal model (the Rust `ct-nominal`, eq 4):
τ = J(q) (q̈_d + K_v ė + K_p e) + V(q, q̇) q̇ + G(q) + F(q̇), every term from
the model the daemon sends (no payload, no friction in the canonical
scenario's nominal arm). Takes one parameter, `gain_scale` (default 1.0),
that multiplies both gains.

    python -m arm_control.run_law python/examples/ct.py --namespace default
    armctl swap external --set gain_scale=1.5
"""

import numpy as np

from arm_control.law import Law


class ComputedTorque(Law):
    name = "computed torque (python)"

    def configure(self, params, ctx):
        params = dict(params)
        scale = float(params.pop("gain_scale", 1.0))
        if not np.isfinite(scale) or scale <= 0.0:
            raise ValueError(f"gain_scale = {scale}: want a finite number > 0")
        super().configure(params, ctx)
        self.kp, self.kv = ctx.kp * scale, ctx.kv * scale

    def update(self, inp):
        m = self.ctx.model
        v = inp.qdd_d + self.kv * inp.ed + self.kp * inp.e
        return m.inertia(inp.q) @ v + m.coriolis_torque(inp.q, inp.qd) + m.gravity(inp.q) + m.friction(inp.qd)

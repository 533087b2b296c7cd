"""The paper's PD law with gravity compensation, in Python, on the nominal
model: τ = J_d (K_p e + K_v ė) + G(q), J_d the diagonal of J(0). The Rust
`pd` is the same law on the true model (control-laws/src/pd.rs).

    python -m arm_control.run_law python/examples/pd.py --namespace default
    armctl swap external
"""

import numpy as np

from arm_control.law import Law


class Pd(Law):
    name = "pd (python)"

    def configure(self, params, ctx):
        super().configure(params, ctx)
        self.j_d = np.diag(np.diag(ctx.model.inertia(np.zeros(2))))

    def update(self, inp):
        v = self.ctx.kp * inp.e + self.ctx.kv * inp.ed
        return self.j_d @ v + self.ctx.model.gravity(inp.q)

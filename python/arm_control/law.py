"""Writing a control law in Python: the base class a law process serves
(``python -m arm_control.run_law``), mirroring the Rust ``Controller`` trait
(control-laws/src/lib.rs): ``configure`` once per swap or ``set``, then
``activate`` from the measurement of the swap's tick (bumpless), then
``update`` every tick.

A law sees what every law but ``pd``/``ct-exact`` sees: the measurement,
the setpoint, the shared gains and the *nominal* model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict

import numpy as np

from .model import PaperArm


@dataclass(frozen=True)
class LawContext:
    """What a law is configured with (the Rust ``LawContext`` without the
    true model): the nominal arm, the scenario's gains, the period."""

    model: PaperArm
    kp: np.ndarray
    kv: np.ndarray
    dt: float


class LawInput:
    """One tick's input (the Rust ``ControlInput``): time, the measurement's
    number, q, q̇, q̈ measured and q_d, q̇_d, q̈_d desired, as numpy arrays."""

    __slots__ = ("tick", "seq", "t", "dt", "q", "qd", "qdd", "q_d", "qd_d", "qdd_d")

    def __init__(self, m: Any):
        self.tick = m.tick
        self.seq = m.seq
        self.t = m.t
        self.dt = m.dt
        self.q = np.array(m.q)
        self.qd = np.array(m.qd)
        self.qdd = np.array(m.qdd)
        self.q_d = np.array(m.q_d)
        self.qd_d = np.array(m.qd_d)
        self.qdd_d = np.array(m.qdd_d)

    @property
    def e(self) -> np.ndarray:
        """Tracking error e = q_d − q (the paper's sign)."""
        return self.q_d - self.q

    @property
    def ed(self) -> np.ndarray:
        """ė = q̇_d − q̇."""
        return self.qd_d - self.qd


class Law:
    """Subclass this and override ``update`` (and ``configure``/``activate``
    if the law has parameters or state). ``update`` returns τ, two numbers,
    N·m; it must answer within the daemon's budget (``budget_us``, default
    300 µs) or the daemon's fallback answers that tick instead. An exception
    in ``update`` is reported to the daemon as the law's failure: the
    fallback takes over, with an alarm naming ``external``."""

    #: Shown in the law process's log.
    name = "python-law"

    def configure(self, params: Dict[str, Any], ctx: LawContext) -> None:
        """Takes the law's parameters (``armctl swap external --set k=v``,
        every key but ``budget_us``) and the context. Refuse a bad value by
        raising ``ValueError`` naming it."""
        if params:
            raise ValueError(f"{self.name} takes no parameters, got {', '.join(params)}")
        self.ctx = ctx

    def activate(self, inp: LawInput) -> None:
        """Seeds any state from this tick's measurement and setpoint, so the
        first torque after a swap has no kick."""

    def update(self, inp: LawInput) -> np.ndarray:
        raise NotImplementedError("a law overrides update(inp) -> tau")

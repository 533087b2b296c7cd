"""The paper's two-link arm (eqs 41-44) as a law process sees it: the
*nominal* model the daemon sends in every input (``ExternalInput.nominal``,
``arm_model::ArmParams`` order). Never the true arm: truth stays with the
plant. The same closed forms as arm-model's ``ArmModel`` (arm-model/src/lib.rs),
checked against it in python/tests/test_model.py through ``armctl``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

#: The fields of ``arm_model::ArmParams``, in the message's order.
PARAMS = ("m1", "m20", "mp", "l1", "l2", "g", "jm1", "jm2", "n1", "n2", "v1", "v2", "c1", "c2")


@dataclass(frozen=True)
class PaperArm:
    """The planar two-link arm with payload and friction; SI units."""

    m1: float
    m20: float
    mp: float
    l1: float
    l2: float
    g: float
    jm1: float
    jm2: float
    n1: float
    n2: float
    v1: float
    v2: float
    c1: float
    c2: float

    @classmethod
    def from_numbers(cls, v: Sequence[float]) -> "PaperArm":
        if len(v) != len(PARAMS):
            raise ValueError(f"a paper arm has {len(PARAMS)} numbers ({', '.join(PARAMS)}), got {len(v)}")
        return cls(*(float(x) for x in v))

    @property
    def m2(self) -> float:
        """Link 2 with its payload."""
        return self.m20 + self.mp

    def inertia(self, q) -> np.ndarray:
        """J(q), eq 41, with the rotors reflected through the gears."""
        m2, c2 = self.m2, np.cos(q[1])
        j11 = (
            self.l1 ** 2 * (self.m1 + m2)
            + m2 * self.l2 ** 2
            + 2.0 * m2 * self.l1 * self.l2 * c2
            + self.jm1 * self.n1 ** 2
        )
        j12 = m2 * self.l2 ** 2 + m2 * self.l1 * self.l2 * c2
        j22 = m2 * self.l2 ** 2 + self.jm2 * self.n2 ** 2
        return np.array([[j11, j12], [j12, j22]])

    def coriolis_torque(self, q, qd) -> np.ndarray:
        """V(q, q̇) q̇, eq 42 times q̇."""
        h = self.m2 * self.l1 * self.l2 * np.sin(q[1])
        return np.array([-h * (2.0 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])

    def gravity(self, q) -> np.ndarray:
        """G(q), eq 43 (q = 0 hangs down)."""
        m2, s12 = self.m2, np.sin(q[0] + q[1])
        return np.array(
            [
                (self.m1 + m2) * self.g * self.l1 * np.sin(q[0]) + m2 * self.g * self.l2 * s12,
                m2 * self.g * self.l2 * s12,
            ]
        )

    def friction(self, qd) -> np.ndarray:
        """Viscous plus Coulomb friction, eq 44 (sgn 0 = 0)."""
        return np.array(
            [
                self.v1 * qd[0] + self.c1 * np.sign(qd[0]),
                self.v2 * qd[1] + self.c2 * np.sign(qd[1]),
            ]
        )

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """T = J(q) q̈ + V q̇ + G + F, eqs 1-2."""
        return self.inertia(q) @ qdd + self.coriolis_torque(q, qd) + self.gravity(q) + self.friction(qd)

"""Friction compensation: the controller's feedforward of its own friction estimate (SPEC §6).

Real laboratories add to the control torque an estimate of the joint friction, so that
the feedback law only has to reject what the estimate misses. With the friction law of
the plant (SPEC §4) and the estimate's own coefficients ``b̂_j``, ``ĉ_j``, ``v̂_s``:

    τ_fc,j = b̂_j w_j + ĉ_j tanh(w_j / v̂_s)      at every active joint j,
    τ_fc,j = 0                                  at a passive joint (it has no actuator).

``w`` is the joint velocity the compensation is evaluated on, a documented choice:

* ``"desired"`` (the default): ``w = B_q(q_m) ẋ_o^d``, the joint rates that move the
  object at its desired velocity from the measured configuration (eq. 1: ``q̇ = B_q ẋ_o``).
  A pure feedforward: sensor noise does not enter it, and it vanishes at rest at both ends
  of the task, where the desired velocity is zero;
* ``"measured"``: each joint's own velocity measurement (the encoder's, filtered finite
  differences when the sensors are set so).

The commanded torque includes ``τ_fc``, so E[τ] counts it (SPEC §6).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["FrictionCompensation", "compensation_torque", "VELOCITY_SOURCES"]

VELOCITY_SOURCES = ("desired", "measured")


@dataclass(frozen=True)
class FrictionCompensation:
    """The controller's friction estimate, one coefficient per joint of the stacked joint vector.

    ``viscous`` b̂ (N m s/rad) and ``coulomb`` ĉ (N m) are (n_q,) arrays (a scalar is
    broadcast by :meth:`for_joints`); ``coulomb_velocity`` v̂_s (rad/s) of ``tanh(w / v̂_s)``;
    ``velocity`` the source of ``w`` (module docstring).
    """

    viscous: np.ndarray
    coulomb: np.ndarray
    coulomb_velocity: float = 0.01
    velocity: Literal["desired", "measured"] = "desired"

    def __post_init__(self) -> None:
        v = np.array(self.viscous, dtype=float).reshape(-1)
        c = np.array(self.coulomb, dtype=float).reshape(-1)
        if v.shape != c.shape:
            raise ValueError(f"compensation: {v.size} viscous and {c.size} Coulomb coefficients; one per joint each")
        if np.any(v < 0) or np.any(c < 0) or not (np.all(np.isfinite(v)) and np.all(np.isfinite(c))):
            raise ValueError("compensation: friction estimates must be finite and ≥ 0")
        if not self.coulomb_velocity > 0:
            raise ValueError(f"compensation.coulomb_velocity: must be > 0, got {self.coulomb_velocity}")
        if self.velocity not in VELOCITY_SOURCES:
            raise ValueError(f"compensation.velocity: {self.velocity!r} is not one of {VELOCITY_SOURCES}")
        object.__setattr__(self, "viscous", v)
        object.__setattr__(self, "coulomb", c)

    @classmethod
    def for_joints(cls, n_q: int, *, viscous, coulomb, coulomb_velocity: float = 0.01,
                   velocity: Literal["desired", "measured"] = "desired") -> "FrictionCompensation":
        """The estimate for ``n_q`` joints from one value for every joint or one per joint."""
        v = np.broadcast_to(np.asarray(viscous, float), (n_q,)).copy()
        c = np.broadcast_to(np.asarray(coulomb, float), (n_q,)).copy()
        return cls(v, c, float(coulomb_velocity), velocity)

    @property
    def active(self) -> bool:
        """Whether any coefficient is non-zero (otherwise the compensation adds nothing)."""
        return bool(np.any(self.viscous) or np.any(self.coulomb))


def compensation_torque(comp: FrictionCompensation, w, passive) -> np.ndarray:
    """``τ_fc = b̂ w + ĉ tanh(w / v̂_s)``, exactly zero at the ``passive`` joints (a boolean mask).

    >>> comp = FrictionCompensation(np.array([0.1, 0.1]), np.array([0.02, 0.02]), 0.01)
    >>> compensation_torque(comp, np.array([1.0, 1.0]), np.array([False, True])).round(6).tolist()
    [0.12, 0.0]
    """
    w = np.asarray(w, dtype=float)
    tau = comp.viscous * w + comp.coulomb * np.tanh(w / comp.coulomb_velocity)
    return np.where(np.asarray(passive, bool), 0.0, tau)

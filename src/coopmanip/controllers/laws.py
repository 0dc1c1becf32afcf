"""Position control laws in object space: each returns the commanded object acceleration.

Every law sees the nominal reduced model ``M̄ ẍ_o + C̄ ẋ_o + ḡ = τ̄_v`` (eq. 7 or 12)
at the measured state and returns ``ẍ_c``; the cooperative controller turns it into
joint torques by the full inverse dynamics (SPEC §2, eq. 6/11), whose reduction is
``τ̄_v = M̄ ẍ_c + C̄ ẋ_o + ḡ``. Errors are actual minus desired:
``x̃ = [ẋ_o − ẋ_o^d; x_o − x_o^d]`` (eq. 21).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from coopmanip.controllers.design import schedule_indices
from coopmanip.kernels.layout import (
    BASIS_AFFINE,
    BASIS_CONSTANT,
    BASIS_PAPER,
    LAW_COMPUTED_TORQUE,
    LAW_GAME,
    LAW_LPV,
    LawArrays,
)
from coopmanip.model.system import ReducedDynamics

if TYPE_CHECKING:
    from coopmanip.synthesis.game import GameTheorySolution
    from coopmanip.synthesis.lpv import LpvSynthesis

__all__ = ["ComputedTorqueLaw", "GameTheoryLaw", "LpvLaw"]


def _law_arrays(kind: int, **fields) -> LawArrays:
    """A :class:`~coopmanip.kernels.layout.LawArrays` with zeros in the fields ``kind`` does not use."""
    base = dict(kp=np.zeros(3), kd=np.zeros(3), T11=np.zeros((3, 3)), T12=np.zeros((3, 3)), R=np.zeros((3, 3)),
                basis=BASIS_PAPER, X_basis=np.zeros((1, 6, 6)))
    base.update(fields)
    return LawArrays(kind=kind, **{k: (np.array(v, dtype=float, order="C") if k != "basis" else int(v))
                                   for k, v in base.items()})


@dataclass(frozen=True)
class ComputedTorqueLaw:
    """Feedback-linearising PD: ``ẍ_c = ẍ^d − K_d ė − K_p e`` (object space)."""

    kp: np.ndarray  # (3,) diagonal gains, 1/s²
    kd: np.ndarray  # (3,) diagonal gains, 1/s

    def acceleration(self, e, de, ddx_d, dyn: ReducedDynamics, dx_o) -> np.ndarray:
        return ddx_d - self.kd * de - self.kp * e

    def pack(self) -> LawArrays:
        """The compiled closed loop's form of this law."""
        return _law_arrays(LAW_COMPUTED_TORQUE, kp=np.broadcast_to(self.kp, (3,)), kd=np.broadcast_to(self.kd, (3,)))


@dataclass(frozen=True)
class GameTheoryLaw:
    """Nonlinear H∞ control via game theory, eqs. (25) and (28) (Chen, Lee & Feng 1994).

    With ``s = Bᵀ T0 x̃ = T11 ė + T12 e`` and ``u = −R⁻¹ s`` (eq. 28):
    ``ẍ_c = ẍ^d − T11⁻¹ T12 ė − T11⁻¹ M̄⁻¹ (C̄ s − u)`` (eq. 25), which gives the
    closed loop ``M̄ ṡ = −C̄ s + u + w``, ``w = M̄ T11 M̄⁻¹ τ_d``.
    """

    solution: GameTheorySolution

    def feedback(self, e, de) -> tuple[np.ndarray, np.ndarray]:
        """``(s, u)`` of eq. (28)."""
        sol = self.solution
        s = sol.T11 @ de + sol.T12 @ e
        return s, -np.linalg.solve(sol.R, s)

    def acceleration(self, e, de, ddx_d, dyn: ReducedDynamics, dx_o) -> np.ndarray:
        sol = self.solution
        s, u = self.feedback(e, de)
        inner = np.linalg.solve(dyn.M, dyn.C @ s - u)
        return ddx_d - np.linalg.solve(sol.T11, sol.T12 @ de + inner)

    def pack(self) -> LawArrays:
        """The compiled closed loop's form of this law (T11, T12, R; the kernel solves with them)."""
        sol = self.solution
        if sol.T11.shape != (3, 3):
            raise ValueError(f"the compiled game-theory law is planar (3 × 3 weights), got T11 {sol.T11.shape}")
        return _law_arrays(LAW_GAME, T11=sol.T11, T12=sol.T12, R=sol.R)


@dataclass(frozen=True)
class LpvLaw:
    """Quasi-LPV H∞ state feedback (paper §3–4, §6.1), scheduled on the pose error.

    ``ρ`` = the scheduled coordinates of ``x_o − x_o^d`` (the synthesis's ``schedule``;
    all n when it names none), ``u = −(B2ᵀ X⁻¹(ρ) + C2) x̃`` and
    ``τ̄_v = M̄ (ẍ^d + u) + C̄ ẋ^d + ḡ`` (text after eq. 22), i.e.
    ``ẍ_c = ẍ^d + u − M̄⁻¹ C̄ ė``. Any object dimension n (B2 is 2n × n).
    """

    synthesis: LpvSynthesis

    @property
    def n(self) -> int:
        """Object dimension n (the state x̃ has 2n entries)."""
        return int(self.synthesis.B2.shape[0]) // 2

    @property
    def rho_indices(self) -> tuple[int, ...]:
        """Positions in x_o of the entries of ρ."""
        syn = self.synthesis
        if syn.schedule is None:
            k = syn.options.n_params
            if k != self.n:
                raise ValueError(f"the quasi-LPV design has {k} unnamed parameters for n = {self.n} pose "
                                 f"coordinates: name them (LpvOptions.schedule)")
            return tuple(range(k))
        return schedule_indices(syn.schedule, self.n)

    def scheduling(self, e) -> np.ndarray:
        """``ρ``: the scheduled entries of the pose error ``e = x_o − x_o^d``."""
        return np.asarray(e, dtype=float)[list(self.rho_indices)]

    def acceleration(self, e, de, ddx_d, dyn: ReducedDynamics, dx_o) -> np.ndarray:
        u = self.synthesis.gain(self.scheduling(e)) @ np.concatenate([de, e])
        return ddx_d + u - np.linalg.solve(dyn.M, dyn.C @ de)

    def pack(self) -> LawArrays:
        """The compiled closed loop's form of this law: the basis matrices ``X_j`` of ``X(ρ)``.

        Planar only (n = 3). The compiled controller evaluates the full planar basis
        (``[1, ρ_x, ρ_y, cos ρ_φ]``, or ``[1, ρ_x, ρ_y, ρ_φ]`` for the affine one); a design
        on a subset of (x, y, φ) is the same X(ρ) with zero matrices for the coordinates
        left out, and is packed so.
        """
        syn = self.synthesis
        if self.n != 3:
            raise ValueError(f"the compiled quasi-LPV law is planar (n = 3); this design has n = {self.n}: "
                             f"run it with engine='reference'")
        if not (np.array_equal(syn.B2, np.vstack([np.eye(3), np.zeros((3, 3))])) and not np.any(syn.C2)):
            raise ValueError("the compiled quasi-LPV law needs B2 = [I; 0] and C2 = 0 (paper §6.1)")
        basis = {"paper": BASIS_PAPER, "constant": BASIS_CONSTANT, "affine": BASIS_AFFINE}.get(syn.basis.name)
        if basis is None:
            raise ValueError(f"lpv basis {syn.basis.name!r}: the compiled controller supports paper, constant, affine")
        if basis == BASIS_CONSTANT:
            return _law_arrays(LAW_LPV, basis=basis, X_basis=syn.X_basis)
        idx = self.rho_indices
        if syn.X_basis.shape[0] != len(idx) + 1:
            raise ValueError(f"lpv basis {syn.basis.name!r} with {syn.X_basis.shape[0]} functions for "
                             f"{len(idx)} parameters: the compiled controller needs [1, one per parameter]")
        if basis == BASIS_PAPER:
            # the compiled paper basis is [1, ρ_x, ρ_y, cos ρ_φ]: x, y affine and φ by its cosine
            expected = tuple(("rho_x", "rho_y", "cos(rho_phi)")[i] for i in idx)
            if syn.basis.names[1:] != expected:
                raise ValueError(f"lpv basis 'paper' with functions {list(syn.basis.names)}: the compiled "
                                 f"controller's is [1, rho_x, rho_y, cos(rho_phi)]")
        X_full = np.zeros((4, 6, 6))
        X_full[0] = syn.X_basis[0]
        for j, i in enumerate(idx):
            X_full[1 + i] = syn.X_basis[1 + j]
        X_basis = syn.X_basis if idx == (0, 1, 2) else X_full
        return _law_arrays(LAW_LPV, basis=basis, X_basis=X_basis)

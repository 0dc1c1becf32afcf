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

from coopmanip.model.system import ReducedDynamics

if TYPE_CHECKING:
    from coopmanip.synthesis.game import GameTheorySolution
    from coopmanip.synthesis.lpv import LpvSynthesis

__all__ = ["ComputedTorqueLaw", "GameTheoryLaw", "LpvLaw"]


@dataclass(frozen=True)
class ComputedTorqueLaw:
    """Feedback-linearising PD: ``ẍ_c = ẍ^d − K_d ė − K_p e`` (object space)."""

    kp: np.ndarray  # (3,) diagonal gains, 1/s²
    kd: np.ndarray  # (3,) diagonal gains, 1/s

    def acceleration(self, e, de, ddx_d, dyn: ReducedDynamics, dx_o) -> np.ndarray:
        return ddx_d - self.kd * de - self.kp * e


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


@dataclass(frozen=True)
class LpvLaw:
    """Quasi-LPV H∞ state feedback (paper §3–4, §6.1), scheduled on ``ρ = x_o − x_o^d``.

    ``u = −(B2ᵀ X⁻¹(ρ) + C2) x̃`` and ``τ̄_v = M̄ (ẍ^d + u) + C̄ ẋ^d + ḡ`` (text after
    eq. 22), i.e. ``ẍ_c = ẍ^d + u − M̄⁻¹ C̄ ė``.
    """

    synthesis: LpvSynthesis

    def acceleration(self, e, de, ddx_d, dyn: ReducedDynamics, dx_o) -> np.ndarray:
        u = self.synthesis.gain(e) @ np.concatenate([de, e])
        return ddx_d + u - np.linalg.solve(dyn.M, dyn.C @ de)

"""Nonlinear H∞ control via game theory (paper §5; Chen, Lee & Feng 1994).

The tracking error x̃ = [ẋ̃_o; x̃_o] (velocity error first, eq. 21) is mapped to
z̃ = T0 x̃ with T0 = [[T11, T12], [0, I]] (eq. 23). The minimax problem (26)
with weights Q (2n×2n) and R (n×n) is solved when T0 and K > 0 satisfy the
algebraic equation (27)

    [[0, K], [K, 0]] − T0ᵀ B (R⁻¹ − γ⁻² I) Bᵀ T0 + Q = 0,   B = [I_n; 0],

and the control is u = −R⁻¹ Bᵀ T0 x̃ (eq. 28). With Chen's parametrisation
of the weight,

    Q = [[Q1ᵀQ1, Q12], [Q12ᵀ, Q2ᵀQ2]],

eq. (27) has the closed-form solution

    R1ᵀR1 = (R⁻¹ − γ⁻² I)⁻¹,  T11 = R1ᵀQ1,  T12 = R1ᵀQ2,
    K = ½(Q1ᵀQ2 + Q2ᵀQ1) − ½(Q12 + Q12ᵀ),

which exists if and only if R < γ² I and K > 0. Substituting it into (27)
leaves the off-diagonal block ½(Q2ᵀQ1 − Q1ᵀQ2) − ½(Q12 − Q12ᵀ), so the
closed form solves (27) exactly only when Q1ᵀQ2 − Q12 is symmetric (true for
the usual diagonal weights); `solve_game_theory` refuses weights for which it
is not, rather than return a T0 that does not satisfy (27).

Example (the paper's weights, §6.1):

>>> import numpy as np
>>> sol = solve_game_theory(gamma=4.0, Q1=np.eye(3), Q2=10 * np.eye(3),
...                         Q12=np.zeros((3, 3)), R=np.eye(3))
>>> round(float(sol.T11[0, 0]), 4), round(float(sol.T12[0, 0]), 3), float(sol.K[0, 0])
(1.0328, 10.328, 10.0)
>>> sol.riccati_residual < 1e-12
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmanip.synthesis.errors import SynthesisError

__all__ = [
    "GameTheorySolution",
    "chen_weight",
    "riccati_residual",
    "solve_game_theory",
]

# Relative tolerance for "R is symmetric" and "Q1ᵀQ2 − Q12 is symmetric":
# inputs are user-written weights, so anything beyond round-off is a mistake.
_SYMMETRY_RTOL = 1e-10
# Relative tolerance on the residual of eq. (27) for the closed form; the
# closed form is exact, so a larger residual means the weights are so badly
# conditioned that the computed T0 cannot be trusted.
_RESIDUAL_RTOL = 1e-8


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


def _square(name: str, value: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SynthesisError(f"{name} must be a real square matrix: {exc}") from exc
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise SynthesisError(f"{name} must be a non-empty square matrix, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise SynthesisError(f"{name} must be {n}×{n} like Q1, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SynthesisError(f"{name} has non-finite entries")
    return a


def _gamma(gamma: Any) -> float:
    if isinstance(gamma, (bool, np.bool_)):
        raise SynthesisError(f"gamma must be a finite positive number, got {gamma!r}")
    try:
        g = float(gamma)
    except (TypeError, ValueError) as exc:
        raise SynthesisError(f"gamma must be a finite positive number, got {gamma!r}") from exc
    if not math.isfinite(g) or g <= 0.0:
        raise SynthesisError(f"gamma must be a finite positive number, got {gamma!r}")
    return g


def _symmetric_pd(name: str, a: NDArray[np.float64]) -> NDArray[np.float64]:
    scale = max(1.0, float(np.max(np.abs(a))))
    asym = float(np.max(np.abs(a - a.T)))
    if asym > _SYMMETRY_RTOL * scale:
        raise SynthesisError(f"{name} must be symmetric (max |{name} − {name}ᵀ| = {asym:.3g})")
    a = 0.5 * (a + a.T)
    lmin = float(np.linalg.eigvalsh(a)[0])
    if lmin <= 0.0:
        raise SynthesisError(
            f"{name} must be positive definite (smallest eigenvalue {lmin:.6g}); "
            f"use a symmetric positive definite weight"
        )
    return a


def chen_weight(Q1: ArrayLike, Q2: ArrayLike, Q12: ArrayLike) -> NDArray[np.float64]:
    """State weight of eq. (26) in Chen's parametrisation.

    Q = [[Q1ᵀQ1, Q12], [Q12ᵀ, Q2ᵀQ2]] (2n×2n), ordered like x̃ = [ẋ̃_o; x̃_o].

    >>> chen_weight(np.eye(1), 2 * np.eye(1), np.zeros((1, 1))).tolist()
    [[1.0, 0.0], [0.0, 4.0]]
    """
    q1 = _square("Q1", Q1)
    n = q1.shape[0]
    q2 = _square("Q2", Q2, n)
    q12 = _square("Q12", Q12, n)
    return np.block([[q1.T @ q1, q12], [q12.T, q2.T @ q2]])


def riccati_residual(
    T0: ArrayLike, K: ArrayLike, Q: ArrayLike, R: ArrayLike, gamma: float
) -> float:
    """Max-abs residual of eq. (27).

    [[0, K], [K, 0]] − T0ᵀ B (R⁻¹ − γ⁻² I) Bᵀ T0 + Q with B = [I_n; 0]; R⁻¹ is
    applied with a linear solve. Zero for an exact solution.
    """
    g = _gamma(gamma)
    r = _square("R", R)
    n = r.shape[0]
    t0 = _square("T0", T0, 2 * n)
    k = _square("K", K, n)
    q = _square("Q", Q, 2 * n)
    w = np.linalg.solve(r, np.eye(n)) - np.eye(n) / g**2
    t1 = t0[:n, :]  # Bᵀ T0
    zero = np.zeros((n, n))
    lhs = np.block([[zero, k], [k, zero]]) - t1.T @ w @ t1 + q
    return float(np.max(np.abs(lhs)))


@dataclass(frozen=True, eq=False)
class GameTheorySolution:
    """Solution of eq. (27) for given weights, with its residual.

    Attributes are read-only arrays. ``T0 = [[T11, T12], [0, I]]`` (2n×2n),
    ``K`` (n×n, positive definite), ``riccati_residual`` the max-abs residual
    of eq. (27) at (T0, K).
    """

    gamma: float
    Q1: NDArray[np.float64]
    Q2: NDArray[np.float64]
    Q12: NDArray[np.float64]
    R: NDArray[np.float64]
    T11: NDArray[np.float64]
    T12: NDArray[np.float64]
    T0: NDArray[np.float64]
    K: NDArray[np.float64]
    riccati_residual: float

    @property
    def n(self) -> int:
        """Number of object coordinates (size of T11)."""
        return int(self.T11.shape[0])

    @property
    def Q(self) -> NDArray[np.float64]:
        """State weight Q = [[Q1ᵀQ1, Q12], [Q12ᵀ, Q2ᵀQ2]] of eq. (26)."""
        return chen_weight(self.Q1, self.Q2, self.Q12)

    @property
    def gain(self) -> NDArray[np.float64]:
        """State-feedback row R⁻¹ Bᵀ T0 = R⁻¹ [T11, T12] (n×2n) of eq. (28).

        The control is u = −gain @ x̃ (note the minus sign), x̃ = [ẋ̃_o; x̃_o].
        """
        return np.linalg.solve(self.R, self.T0[: self.n, :])

    def control(self, x_tilde: ArrayLike) -> NDArray[np.float64]:
        """Control input u = −R⁻¹ Bᵀ T0 x̃ of eq. (28)."""
        x = np.asarray(x_tilde, dtype=float)
        if x.shape != (2 * self.n,):
            raise ValueError(f"x_tilde must have shape ({2 * self.n},), got {x.shape}")
        return -(self.gain @ x)

    @property
    def gamma_drops_out(self) -> bool:
        """Whether γ drops out of the closed loop of eqs. (25), (28).

        ``T11⁻¹T12 = Q1⁻¹Q2`` whatever γ, and with ``s = R1ᵀ(Q1 ė + Q2 e)``, ``u = −R⁻¹ s``
        the law's last term is ``T11⁻¹M̄⁻¹(C̄ + R⁻¹) s = Q1⁻¹R1⁻ᵀ M̄⁻¹(C̄ + R⁻¹) R1ᵀ (Q1 ė + Q2 e)``.
        When R is a multiple of I, so is R1 (= r I, r² = (1/ρ − γ⁻²)⁻¹) and r cancels: the
        commanded acceleration does not depend on γ. The paper's weights (R = I, Q1 = I,
        Q2 = 10 I) are such: T11 = r I, T12 = 10 r I with r = 1.0328 at γ = 4.
        """
        R = self.R
        return bool(np.allclose(R, R[0, 0] * np.eye(R.shape[0]), rtol=1e-12, atol=0.0))

    def gamma_note(self) -> str:
        """One line saying whether γ enters the loop (for wherever γ is reported)."""
        if self.gamma_drops_out:
            r = float(self.T11[0, 0] / self.Q1[0, 0]) if self.Q1[0, 0] else float("nan")
            return (f"with scalar R, gamma drops out of the loop: T11 = R1'Q1, T12 = R1'Q2 with R1 = {r:.5g} I, and "
                    f"R1 cancels from eq. (25); the closed loop is the same for every admissible gamma")
        return "R is not a multiple of I: gamma enters the loop through R1 = (R^-1 - gamma^-2 I)^(-1/2)"

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly record (nested lists of floats)."""
        return {
            "method": "game_theory",
            "gamma": self.gamma,
            "gamma_drops_out": self.gamma_drops_out,
            "gamma_note": self.gamma_note(),
            "Q1": self.Q1.tolist(),
            "Q2": self.Q2.tolist(),
            "Q12": self.Q12.tolist(),
            "R": self.R.tolist(),
            "T11": self.T11.tolist(),
            "T12": self.T12.tolist(),
            "T0": self.T0.tolist(),
            "K": self.K.tolist(),
            "gain": self.gain.tolist(),
            "riccati_residual": self.riccati_residual,
        }


def solve_game_theory(
    *,
    gamma: float,
    Q1: ArrayLike,
    Q2: ArrayLike,
    Q12: ArrayLike,
    R: ArrayLike,
) -> GameTheorySolution:
    """Solve eq. (27) in closed form (Chen, Lee & Feng 1994).

    R1ᵀR1 = (R⁻¹ − γ⁻² I)⁻¹ (R1 upper-triangular, Cholesky), T11 = R1ᵀQ1,
    T12 = R1ᵀQ2, K = ½(Q1ᵀQ2 + Q2ᵀQ1) − ½(Q12 + Q12ᵀ).

    Raises `SynthesisError` when an input is malformed (not square n×n, not
    finite, R not symmetric positive definite, gamma not a finite positive
    number) or when no solution exists: R < γ² I fails, K > 0 fails, the
    weight Q is not positive definite, or Q1ᵀQ2 − Q12 is not symmetric.
    """
    g = _gamma(gamma)
    q1 = _square("Q1", Q1)
    n = q1.shape[0]
    q2 = _square("Q2", Q2, n)
    q12 = _square("Q12", Q12, n)
    r = _symmetric_pd("R", _square("R", R, n))

    lam, vec = np.linalg.eigh(r)
    lmax = float(lam[-1])
    if lmax >= g**2:
        raise SynthesisError(
            f"R < γ²I fails: largest eigenvalue of R is {lmax:.6g} ≥ γ² = {g**2:.6g}; "
            f"raise gamma above {math.sqrt(lmax):.6g} or reduce R"
        )
    # (R⁻¹ − γ⁻² I)⁻¹ = V diag(λγ²/(γ² − λ)) Vᵀ: exact symmetry, no inverse.
    r1tr1 = (vec * (lam * g**2 / (g**2 - lam))) @ vec.T
    r1tr1 = 0.5 * (r1tr1 + r1tr1.T)
    r1 = np.linalg.cholesky(r1tr1).T  # upper triangular, R1ᵀR1 = r1tr1

    skew = (q1.T @ q2 - q12) - (q1.T @ q2 - q12).T
    scale = max(1.0, float(np.max(np.abs(q1.T @ q2))), float(np.max(np.abs(q12))))
    skew_max = 0.5 * float(np.max(np.abs(skew)))
    if skew_max > _SYMMETRY_RTOL * scale:
        raise SynthesisError(
            "eq. (27) has no solution of the form T11 = R1ᵀQ1, T12 = R1ᵀQ2: "
            f"Q1ᵀQ2 − Q12 must be symmetric (max-abs skew part {skew_max:.3g}); "
            "give Q12 the skew part of Q1ᵀQ2 (e.g. Q1, Q2 diagonal and Q12 symmetric)"
        )

    k = 0.5 * (q1.T @ q2 + q2.T @ q1) - 0.5 * (q12 + q12.T)
    kmin = float(np.linalg.eigvalsh(k)[0])
    if kmin <= 0.0:
        raise SynthesisError(
            "K > 0 fails: smallest eigenvalue of K = ½(Q1ᵀQ2 + Q2ᵀQ1) − ½(Q12 + Q12ᵀ) "
            f"is {kmin:.6g} ≤ 0; reduce Q12 or enlarge Q1ᵀQ2"
        )

    q = chen_weight(q1, q2, q12)
    qmin = float(np.linalg.eigvalsh(q)[0])
    if qmin <= 0.0:
        raise SynthesisError(
            "Q = [[Q1ᵀQ1, Q12], [Q12ᵀ, Q2ᵀQ2]] must be positive definite "
            f"(smallest eigenvalue {qmin:.6g}); use nonsingular Q1, Q2 and a smaller Q12"
        )

    t11 = r1.T @ q1
    t12 = r1.T @ q2
    t0 = np.block([[t11, t12], [np.zeros((n, n)), np.eye(n)]])
    residual = riccati_residual(t0, k, q, r, g)
    if residual > _RESIDUAL_RTOL * max(1.0, float(np.max(np.abs(q)))):
        raise SynthesisError(
            f"eq. (27) residual {residual:.3g} is too large for the closed form: the weights "
            f"are too badly conditioned (R close to γ²I?); raise gamma or rescale Q and R"
        )
    return GameTheorySolution(
        gamma=g,
        Q1=_frozen(q1),
        Q2=_frozen(q2),
        Q12=_frozen(q12),
        R=_frozen(r),
        T11=_frozen(t11),
        T12=_frozen(t12),
        T0=_frozen(t0),
        K=_frozen(k),
        riccati_residual=residual,
    )

"""Independent checks of a design: the H∞ norm of a frozen linear closed loop.

Used to verify certificates a-posteriori (frozen-ρ closed loops of the quasi-LPV
design, the linearised game-theory loop): it shares no code with the syntheses.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hinf_norm", "sigma_max"]


def sigma_max(A, B, C, w: float) -> float:
    """Largest singular value of ``C (jωI − A)⁻¹ B``."""
    n = A.shape[0]
    G = C @ np.linalg.solve(1j * w * np.eye(n) - A, B)
    return float(np.linalg.svd(G, compute_uv=False)[0])


def _has_imaginary_eigenvalue(H: np.ndarray) -> bool:
    lam = np.linalg.eigvals(H)
    return bool(np.any(np.abs(lam.real) <= 1e-9 * (1.0 + np.abs(lam))))


def hinf_norm(A, B, C, *, rtol: float = 1e-7) -> float:
    """H∞ norm of the stable, strictly proper system ``(A, B, C, 0)``.

    Hamiltonian bisection (Boyd, Balakrishnan & Kabamba 1989): ``γ > ‖G‖∞`` iff
    ``[[A, BBᵀ/γ²], [−CᵀC, −Aᵀ]]`` has no imaginary-axis eigenvalue. Raises
    ``ValueError`` if ``A`` is not Hurwitz (the norm is then infinite).
    """
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    if np.max(np.linalg.eigvals(A).real) >= 0:
        raise ValueError("hinf_norm: A is not Hurwitz; the closed loop is unstable")
    lo = max(sigma_max(A, B, C, w) for w in np.concatenate([[0.0], np.logspace(-3, 3, 61)]))

    def above(g):  # True when g > ‖G‖∞
        return not _has_imaginary_eigenvalue(np.block([[A, B @ B.T / g**2], [-C.T @ C, -A.T]]))

    hi = 2.0 * lo + 1e-12
    while not above(hi):
        lo, hi = hi, 2.0 * hi
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if above(mid) else (mid, hi)
    return hi

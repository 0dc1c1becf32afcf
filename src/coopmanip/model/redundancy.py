"""Redundant arms: more joints than the object has coordinates (``n_i > n``).

The paper writes its reduction with square arm Jacobians (eq. 1: ``q̇_i = J_i⁻¹ J_oi ẋ_o``). For an arm
with ``n_i > n`` joints the constraint ``J_tip,i q̇_i = J_oi ẋ_o`` leaves an ``n_i − n``-dimensional self-motion,
the null space of ``J_tip,i``. The inverse used throughout is the **dynamically consistent (inertia-weighted)**
one (Khatib 1987),

    J̄ = M⁻¹ Jᵀ Λ,   Λ = (J M⁻¹ Jᵀ)⁻¹   (the tip's operational-space inertia),   N = I − J̄ J,

so that ``q̇_i = J̄_i J_oi ẋ_o + N_i ν_i`` splits each arm's motion into the part that moves the object and
the self-motion, orthogonal in the kinetic-energy metric ``M_i``: ``N_iᵀ M_i J̄_i = 0``. With it eq. (1)'s
``B`` becomes ``B_q,i = J̄_i J_oi`` and eq. (7)'s ``M̄ = Bᵀ M B = M_o + Σ J_oiᵀ Λ_i J_oi``: the object with
each arm's operational-space inertia. A joint torque ``N_iᵀ τ_0`` (equivalently ``M_i N_i ζ``: the
joint acceleration ``N_i ζ``) moves no tip: ``J̄_iᵀ M_i N_i = Λ_i J_i N_i = 0``, so the posture law acting
through it changes neither ``ẍ_o`` nor the wrenches ``h`` (``tests/test_redundant.py``).
For a square ``J`` every formula reduces to the paper's (``J̄ = J⁻¹``, ``N = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WeightedInverse", "weighted_inverse", "weighted_inverse_dot", "PostureLaw", "posture_acceleration",
           "self_motion_arrays"]


@dataclass(frozen=True)
class WeightedInverse:
    """``J̄ = M⁻¹ Jᵀ Λ`` (n_i × n), ``Λ = (J M⁻¹ Jᵀ)⁻¹`` (n × n), ``N = I − J̄ J`` (n_i × n_i) of one arm."""

    Jbar: np.ndarray
    Lam: np.ndarray
    N: np.ndarray
    Minv_JT: np.ndarray  # M⁻¹ Jᵀ, kept for the derivative


def weighted_inverse(J, M) -> WeightedInverse:
    """The dynamically consistent inverse of the tip Jacobian ``J`` (n × n_i, full row rank) in the metric ``M``."""
    J, M = np.asarray(J, float), np.asarray(M, float)
    Minv_JT = np.linalg.solve(M, J.T)
    Lam = np.linalg.inv(J @ Minv_JT)
    Lam = 0.5 * (Lam + Lam.T)
    Jbar = Minv_JT @ Lam
    return WeightedInverse(Jbar, Lam, np.eye(J.shape[1]) - Jbar @ J, Minv_JT)


def weighted_inverse_dot(w: WeightedInverse, J, Jdot, M, Mdot) -> np.ndarray:
    """``d J̄/dt`` along the motion, from ``J̇`` and ``Ṁ`` (``= C + Cᵀ`` for a Christoffel ``C``):
    ``J̄̇ = −M⁻¹Ṁ J̄ + M⁻¹J̇ᵀΛ + M⁻¹Jᵀ Λ̇``, ``Λ̇ = −Λ (J̇ M⁻¹Jᵀ + J M⁻¹J̇ᵀ − J M⁻¹ Ṁ M⁻¹ Jᵀ) Λ``."""
    J, Jdot, M, Mdot = (np.asarray(a, float) for a in (J, Jdot, M, Mdot))
    Minv_JdT = np.linalg.solve(M, Jdot.T)
    Minv_Mdot_Minv_JT = np.linalg.solve(M, Mdot @ w.Minv_JT)
    S = Jdot @ w.Minv_JT
    Lam_dot = -w.Lam @ (S + S.T - J @ Minv_Mdot_Minv_JT) @ w.Lam
    return -Minv_Mdot_Minv_JT @ w.Lam + Minv_JdT @ w.Lam + w.Minv_JT @ Lam_dot


@dataclass(frozen=True)
class PostureLaw:
    """The null-space posture law of redundant arms: the self-motion acceleration
    ``ζ = K_p (q_ref − q) − K_d q̇``, applied as ``N ζ`` (each arm's projector, module docstring).

    ``stiffness`` (K_p, 1/s²) and ``damping`` (K_d, 1/s) are per joint (stacked, arm 1's first) or one value;
    ``reference`` is the stacked posture ``q_ref`` (rad; default each arm's ``q_home``).
    """

    stiffness: np.ndarray
    damping: np.ndarray
    reference: np.ndarray

    def __post_init__(self) -> None:
        for name in ("stiffness", "damping", "reference"):
            v = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(v)):
                raise ValueError(f"controller.posture.{name}: must be finite, got {v.tolist()}")
            if name != "reference" and np.any(v < 0):
                raise ValueError(f"controller.posture.{name}: must be ≥ 0, got {v.tolist()}")
            object.__setattr__(self, name, v)


#: The posture law's default gains: ``ζ = 25 (q_ref − q) − 10 q̇``, a critically damped 5 rad/s self-motion.
DEFAULT_POSTURE_STIFFNESS = 25.0
DEFAULT_POSTURE_DAMPING = 10.0


def posture_acceleration(law: PostureLaw | None, q, dq) -> np.ndarray | None:
    """``ζ = K_p (q_ref − q) − K_d q̇`` (stacked), or ``None`` without a posture law."""
    if law is None:
        return None
    return law.stiffness * (law.reference - np.asarray(q, float)) - law.damping * np.asarray(dq, float)


def self_motion_arrays(system, q, dq, q_ref) -> dict[str, np.ndarray]:
    """A run's self-motion (a redundant system's ``trajectory.npz`` and its ``self_motion.png``):
    ``posture_error`` = ``q − q_ref`` (N, n_q) and ``dq_null`` (N, n_q), each arm's joint velocity in the null
    space of its tip Jacobian, ``(I − J_i⁺ J_i) q̇_i`` (kinematic: the same for the plant and the nominal model;
    zero for a non-redundant arm)."""
    q, dq = np.asarray(q, float), np.asarray(dq, float)
    null = np.zeros_like(dq)
    for arm, sl in zip(system.arms, system.slices):
        if arm.n <= system.n:
            continue
        for k in range(q.shape[0]):
            J = arm.tip_jacobian(q[k, sl])
            null[k, sl] = dq[k, sl] - np.linalg.pinv(J) @ (J @ dq[k, sl])
    return {"posture_error": q - np.asarray(q_ref, float), "dq_null": null}

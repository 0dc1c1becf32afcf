"""Cooperative system: m planar arms rigidly holding one object (paper §2).

Conventions (SPEC §2). The constraint of arm i is
``φ_i = grasp_i(x_o) − tip_i(q_i) = 0``, so ``J_oi = ∂φ_i/∂x_o`` is the grasp-point
Jacobian of the object and ``J_i = ∂φ_i/∂q_i = −(tip Jacobian of arm i)``.
``h_i`` is the wrench ``(f_x, f_y, m_z)`` that end-effector i applies on the object
at its grasp point, world axes; the dynamics are eq. (4):

    M(θ) θ̈ + C(θ, θ̇) θ̇ + g(θ) = [0; τ] + [J_oᵀ; Jᵀ] h.

The arms are non-redundant (3 joints each, the object has n = 3 DOF), so every
``J_i`` is square and the chain has exactly the object's 3 DOF: ``θ̇ = B(x_o) ẋ_o``
(eq. 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import block_diag

from coopmanip.model.arm import (
    Arm,
    KinematicsError,
    coriolis_matrix,
    gravity_vector,
    inverse_kinematics_3r,
    mass_matrix,
    tip_jacobian,
    tip_jacobian_dot,
    tip_pose,
)

__all__ = [
    "RigidObject",
    "CooperativeSystem",
    "SystemError_",
    "ChainTerms",
    "grasp_poses",
    "object_jacobian",
    "joint_state",
    "object_state",
    "chain_terms",
    "reduced_dynamics",
    "kinetic_energy",
    "permutation_active_passive",
]

N_OBJECT = 3  # planar object: (x, y, φ)


class SystemError_(ValueError):
    """A cooperative system the theory does not cover, or an invalid configuration."""


def _rot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class RigidObject:
    """The held object: mass (kg), inertia about its COM (kg m²), and grasp frames.

    Grasp i is ``(r_x, r_y, β)``: the grasp point in the object frame (m) and the
    end-effector angle relative to the object (rad), SPEC §4.
    """

    mass: float
    inertia: float
    grasps: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        grasps = tuple(tuple(float(v) for v in g) for g in self.grasps)
        if any(len(g) != 3 for g in grasps):
            raise SystemError_(f"object.grasps: each grasp is (r_x, r_y, beta), got {self.grasps}")
        object.__setattr__(self, "grasps", grasps)
        if not (self.mass > 0 and self.inertia > 0):
            raise SystemError_(
                f"object: mass and inertia must be > 0, got mass={self.mass}, inertia={self.inertia}"
            )


@dataclass(frozen=True)
class CooperativeSystem:
    """m arms, one rigid object, gravity (in-plane, m/s²), and each arm's elbow branch.

    ``elbows[i]`` is ``+1`` (``sin q2 > 0``) or ``−1``; the branch is then kept by
    continuity along a path.
    """

    arms: tuple[Arm, ...]
    obj: RigidObject
    gravity: tuple[float, float] = (0.0, 0.0)
    elbows: tuple[int, ...] = ()
    slices: tuple[slice, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        arms = tuple(self.arms)
        object.__setattr__(self, "arms", arms)
        m = len(arms)
        if m < 1:
            raise SystemError_("system: needs at least one arm")
        if len(self.obj.grasps) != m:
            raise SystemError_(f"object.grasps: {len(self.obj.grasps)} grasps for {m} arms; give one per arm")
        for i, arm in enumerate(arms):
            if arm.n != N_OBJECT:
                raise SystemError_(
                    f"arms[{i}]: has {arm.n} joints; the closed-chain model (paper eq. 1) needs "
                    f"non-redundant planar arms with exactly {N_OBJECT} joints so that J_i is square"
                )
        elbows = tuple(int(e) for e in self.elbows) if self.elbows else (1,) * m
        if len(elbows) != m or any(e not in (1, -1) for e in elbows):
            raise SystemError_(f"elbows: one of +1/-1 per arm expected, got {self.elbows}")
        object.__setattr__(self, "elbows", elbows)
        gravity = tuple(float(g) for g in np.ravel(self.gravity))
        if len(gravity) != 2 or not all(np.isfinite(gravity)):
            raise SystemError_(f"gravity: expected 2 finite in-plane values (g_x, g_y) in m/s², got {self.gravity}")
        object.__setattr__(self, "gravity", gravity)
        offsets = np.cumsum([0] + [a.n for a in arms])
        object.__setattr__(self, "slices", tuple(slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:])))
        if self.n_active < N_OBJECT:
            raise SystemError_(
                f"passive joints: only {self.n_active} active joints for an object with {N_OBJECT} DOF; "
                f"position control needs n_a ≥ n = {N_OBJECT} (paper §2.3); make fewer joints passive"
            )

    @property
    def m(self) -> int:
        """Number of arms."""
        return len(self.arms)

    @property
    def n(self) -> int:
        """Object degrees of freedom (3 in the plane)."""
        return N_OBJECT

    @property
    def n_q(self) -> int:
        """Total number of joints, arm 1's first."""
        return sum(a.n for a in self.arms)

    @property
    def passive(self) -> np.ndarray:
        """Boolean mask of passive joints over the stacked joint vector."""
        return np.concatenate([np.asarray(a.passive, dtype=bool) for a in self.arms])

    @property
    def n_passive(self) -> int:
        return int(self.passive.sum())

    @property
    def n_active(self) -> int:
        return self.n_q - self.n_passive

    @property
    def n_squeeze(self) -> int:
        """Dimension n(m − 1) of the squeeze subspace X_S."""
        return self.n * (self.m - 1)

    @property
    def n_e(self) -> int:
        """Independently controllable squeeze components (paper §2.3, after eq. 14).

        ``n_e = n(m − 1) − n_p`` if ``n_a > n``, else 0.
        """
        return max(self.n_squeeze - self.n_passive, 0) if self.n_active > self.n else 0


def permutation_active_passive(system: CooperativeSystem) -> np.ndarray:
    """Orthogonal permutation ``P_AP`` with ``[q_a; q_p] = P_AP q`` (paper §2.2)."""
    order = np.concatenate([np.flatnonzero(~system.passive), np.flatnonzero(system.passive)])
    return np.eye(system.n_q)[order]


def grasp_poses(system: CooperativeSystem, x_o) -> np.ndarray:
    """World poses of the grasp frames, shape (m, 3): ``[p_o + R(φ_o) r_i; φ_o + β_i]``."""
    x_o = np.asarray(x_o, dtype=float)
    R = _rot(x_o[2])
    out = np.empty((system.m, 3))
    for i, (rx, ry, beta) in enumerate(system.obj.grasps):
        out[i, :2] = x_o[:2] + R @ (rx, ry)
        out[i, 2] = x_o[2] + beta
    return out


def _grasp_lever(system: CooperativeSystem, x_o, i: int) -> np.ndarray:
    """``R(φ_o) r_i``: grasp point i relative to the object's COM, world axes."""
    return _rot(float(x_o[2])) @ system.obj.grasps[i][:2]


def object_jacobian(system: CooperativeSystem, x_o, i: int) -> np.ndarray:
    """``J_oi = ∂ grasp_i / ∂x_o`` (3 × 3), eq. (1)."""
    Rr = _grasp_lever(system, x_o, i)
    return np.array([[1.0, 0.0, -Rr[1]], [0.0, 1.0, Rr[0]], [0.0, 0.0, 1.0]])


def object_jacobian_dot(system: CooperativeSystem, x_o, dx_o, i: int) -> np.ndarray:
    """``J̇_oi``: only its rotation column moves, ``[−R r_i φ̇; 0]``."""
    Rr = _grasp_lever(system, x_o, i)
    dJ = np.zeros((3, 3))
    dJ[:2, 2] = -Rr * float(dx_o[2])
    return dJ


def object_jacobian_dot_xdot(system: CooperativeSystem, x_o, dx_o, i: int) -> np.ndarray:
    """``J̇_oi ẋ_o = [−R r_i φ̇²; 0]``: grasp-point acceleration at zero object acceleration."""
    return object_jacobian_dot(system, x_o, dx_o, i) @ np.asarray(dx_o, dtype=float)


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def joint_state(system: CooperativeSystem, x_o, dx_o=None, *, q_near=None, min_sigma: float = 0.0):
    """Joint positions (and velocities) that hold the object at ``x_o`` (eq. 1).

    ``q`` by inverse kinematics of each arm (elbow branch from the system, or kept
    nearest ``q_near`` by continuity), ``q̇ = −J⁻¹ J_o ẋ_o``. Raises
    :class:`KinematicsError` if a grasp is out of reach or an arm Jacobian's
    smallest singular value is below ``min_sigma``.
    """
    G = grasp_poses(system, x_o)
    q = np.empty(system.n_q)
    for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
        try:
            if q_near is None:
                q[sl] = inverse_kinematics_3r(arm, G[i], elbow=system.elbows[i])
            else:
                q[sl] = inverse_kinematics_3r(arm, G[i], q_near=np.asarray(q_near)[sl])
        except KinematicsError as err:
            raise KinematicsError(f"arm {i + 1}: {err}") from None
        if min_sigma > 0:
            sigma = np.linalg.svd(tip_jacobian(arm, q[sl]), compute_uv=False)[-1]
            if sigma < min_sigma:
                raise KinematicsError(
                    f"arm {i + 1}: near a singularity at object pose {np.round(x_o, 4).tolist()} "
                    f"(smallest Jacobian singular value {sigma:.3g} < {min_sigma:.3g})"
                )
    if dx_o is None:
        return q
    dq = np.empty(system.n_q)
    for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
        dq[sl] = np.linalg.solve(tip_jacobian(arm, q[sl]), object_jacobian(system, x_o, i) @ dx_o)
    return q, dq


def object_state(system: CooperativeSystem, q, dq=None, *, arm: int = 0):
    """Object pose (and velocity) from the joints of one arm (forward kinematics).

    Inverts grasp ``arm``: ``x_o`` such that ``grasp_arm(x_o) = tip_arm(q)``, and
    ``ẋ_o = J_oi⁻¹ J_tip q̇``. This is what a controller computes from encoders.
    """
    q = np.asarray(q, dtype=float)
    sl = system.slices[arm]
    tip = tip_pose(system.arms[arm], q[sl])
    rx, ry, beta = system.obj.grasps[arm]
    phi_o = float(_wrap(tip[2] - beta))
    x_o = np.array([*(tip[:2] - _rot(phi_o) @ (rx, ry)), phi_o])
    if dq is None:
        return x_o
    v_tip = tip_jacobian(system.arms[arm], q[sl]) @ np.asarray(dq, dtype=float)[sl]
    dx_o = np.linalg.solve(object_jacobian(system, x_o, arm), v_tip)
    return x_o, dx_o


@dataclass(frozen=True)
class ChainTerms:
    """Everything of paper §2 evaluated at one state of the chain (like Pinocchio's Data).

    Full coordinates ``θ = [x_o; q_1; …; q_m]`` (size 3 + n_q).
    """

    x_o: np.ndarray
    dx_o: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    J_o: np.ndarray  # (3m, 3)   stacked J_oi, eq. (1)
    J_oq: np.ndarray  # (3m, 3m) block-diag J_oi
    J: np.ndarray  # (3m, n_q) block-diag J_i = −J_tip,i
    B: np.ndarray  # (3+n_q, 3) eq. (1)
    Bdot: np.ndarray  # (3+n_q, 3)
    M: np.ndarray  # (3+n_q, 3+n_q) eq. (4)
    C: np.ndarray
    g: np.ndarray


def chain_terms(system: CooperativeSystem, x_o, dx_o, q=None, dq=None) -> ChainTerms:
    """Evaluate the constraint Jacobians, ``B``, ``Ḃ`` and the unreduced dynamics (eq. 1, 4).

    ``q, q̇`` are computed from the object state if not given (they must then be
    consistent with it: the arms hold the object).
    """
    x_o = np.asarray(x_o, dtype=float)
    dx_o = np.asarray(dx_o, dtype=float)
    if q is None or dq is None:
        q, dq = joint_state(system, x_o, dx_o, q_near=q)
    m, n = system.m, system.n
    J_oi = [object_jacobian(system, x_o, i) for i in range(m)]
    J_o = np.vstack(J_oi)
    J_oq = block_diag(*J_oi)
    Jt = [tip_jacobian(a, q[sl]) for a, sl in zip(system.arms, system.slices)]
    Jtd = [tip_jacobian_dot(a, q[sl], dq[sl]) for a, sl in zip(system.arms, system.slices)]
    J = -block_diag(*Jt)
    # q̇ = J_tip⁻¹ J_oi ẋ_o per arm; Ḃ_q = J_tip⁻¹ (J̇_oi − J̇_tip B_q)
    Bq, Bqd = [], []
    for i in range(m):
        bq = np.linalg.solve(Jt[i], J_oi[i])
        Bq.append(bq)
        Bqd.append(np.linalg.solve(Jt[i], object_jacobian_dot(system, x_o, dx_o, i) - Jtd[i] @ bq))
    B = np.vstack([np.eye(n), *Bq])
    Bdot = np.vstack([np.zeros((n, n)), *Bqd])
    M_o = np.diag([system.obj.mass, system.obj.mass, system.obj.inertia])
    M = block_diag(M_o, *[mass_matrix(a, q[sl]) for a, sl in zip(system.arms, system.slices)])
    C = block_diag(np.zeros((n, n)), *[coriolis_matrix(a, q[sl], dq[sl]) for a, sl in zip(system.arms, system.slices)])
    grav = np.asarray(system.gravity)
    g_o = np.array([-system.obj.mass * grav[0], -system.obj.mass * grav[1], 0.0])
    g = np.concatenate([g_o, *[gravity_vector(a, q[sl], grav) for a, sl in zip(system.arms, system.slices)]])
    return ChainTerms(x_o, dx_o, np.asarray(q, float), np.asarray(dq, float), J_o, J_oq, J, B, Bdot, M, C, g)


@dataclass(frozen=True)
class ReducedDynamics:
    """Dynamics reduced to the object coordinates, eq. (7) (and eq. (12), identical)."""

    M: np.ndarray  # M̄ = Bᵀ M B
    C: np.ndarray  # C̄ = Bᵀ M Ḃ + Bᵀ C B
    g: np.ndarray  # ḡ = Bᵀ g


def reduced_dynamics(terms: ChainTerms) -> ReducedDynamics:
    """``M̄ ẍ_o + C̄ ẋ_o + ḡ = Bᵀ τ_v`` (eq. 7).

    The underactuated form (eq. 12) only permutes the joint coordinates with the
    orthogonal ``P_AP``; ``B̃ᵀ M̃ B̃ = Bᵀ M B`` and so on, so one function serves both.
    ``Ṁ̄ − 2C̄`` is skew-symmetric because ``C`` is in Christoffel form.
    """
    B, M = terms.B, terms.M
    return ReducedDynamics(B.T @ M @ B, B.T @ M @ terms.Bdot + B.T @ terms.C @ B, B.T @ terms.g)


def kinetic_energy(terms: ChainTerms) -> float:
    """Kinetic energy of arms and object, ``½ θ̇ᵀ M θ̇``."""
    theta_dot = np.concatenate([terms.dx_o, terms.dq])
    return 0.5 * float(theta_dot @ terms.M @ theta_dot)

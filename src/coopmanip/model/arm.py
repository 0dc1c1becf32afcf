"""Planar serial arm with revolute joints: kinematics and rigid-body dynamics.

Every function is pure and takes the immutable :class:`Arm` first. Angles are
absolute link angles ``phi_k = base_theta + q_1 + ... + q_k``; with the constant
lower-triangular matrix ``T`` of ones (``phi = base_theta + T q``) the dynamics
take a compact form that keeps the Christoffel structure exactly:

* ``M(q) = Tᵀ (H ∘ cos(phi_a − phi_b) + diag(I)) T``,
* ``C(q, q̇) = Tᵀ (H ∘ sin(phi_a − phi_b) ω_bᵀ) T``, with ``ω = T q̇``,

where ``H_ab = Σ_k m_k L_ak L_bk`` and ``L_ak`` is the lever of link ``a`` on the
COM of link ``k`` (length ``l_a`` for ``a < k``, COM distance ``r_k`` for
``a = k``). ``Ṁ − 2C`` is then skew-symmetric by construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coopmanip.model.interface import DEFAULT_COULOMB_VELOCITY, ArmTerms, KinematicsError, friction_law

__all__ = [
    "Arm",
    "link_angles",
    "tip_pose",
    "tip_jacobian",
    "tip_jacobian_dot",
    "tip_jdot_qdot",
    "com_jacobians",
    "mass_matrix",
    "coriolis_matrix",
    "gravity_vector",
    "friction_torque",
    "kinetic_energy",
    "potential_energy",
    "inverse_kinematics_3r",
    "KinematicsError",
]


def _as_tuple(values, name: str, n: int | None = None) -> tuple[float, ...]:
    out = tuple(float(v) for v in np.atleast_1d(np.asarray(values, dtype=float)))
    if n is not None and len(out) != n:
        raise ValueError(f"{name}: expected {n} values, got {len(out)}")
    if not all(np.isfinite(out)):
        raise ValueError(f"{name}: values must be finite, got {out}")
    return out


@dataclass(frozen=True)
class Arm:
    """A planar serial arm with revolute joints (immutable).

    ``base`` is the pose ``(x, y, theta)`` of joint 1 in the world. Per link:
    ``lengths`` (m), ``masses`` (kg), ``com`` (joint → COM distance along the
    link, m), ``inertias`` (about the COM, kg m²). Per joint: ``viscous`` (N m s),
    ``coulomb`` (N m) friction and ``passive`` flags. Joint friction torque is
    ``−(viscous·q̇ + coulomb·tanh(q̇ / coulomb_velocity))`` (SPEC §4). ``deadzone`` (N m,
    per joint, default 0): the actuator delivers ``sign(τ) max(|τ| − deadzone, 0)`` of a
    commanded ``τ`` (:func:`coopmanip.plant.actuator_torque`).
    """

    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    com: tuple[float, ...]
    inertias: tuple[float, ...]
    base: tuple[float, float, float] = (0.0, 0.0, 0.0)
    passive: tuple[bool, ...] = ()
    viscous: tuple[float, ...] = ()
    coulomb: tuple[float, ...] = ()
    coulomb_velocity: float = DEFAULT_COULOMB_VELOCITY
    deadzone: tuple[float, ...] = ()
    H: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.lengths)
        if n < 1:
            raise ValueError("Arm: needs at least one link")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        set_("lengths", _as_tuple(self.lengths, "lengths"))
        for name in ("masses", "com", "inertias"):
            set_(name, _as_tuple(getattr(self, name), name, n))
        set_("base", _as_tuple(self.base, "base", 3))
        set_("passive", tuple(bool(p) for p in np.ravel(self.passive)) if np.size(self.passive) else (False,) * n)
        set_("viscous", _as_tuple(self.viscous, "viscous", n) if np.size(self.viscous) else (0.0,) * n)
        set_("coulomb", _as_tuple(self.coulomb, "coulomb", n) if np.size(self.coulomb) else (0.0,) * n)
        set_("deadzone", _as_tuple(self.deadzone, "deadzone", n) if np.size(self.deadzone) else (0.0,) * n)
        if len(self.passive) != n:
            raise ValueError(f"passive: expected {n} flags, got {len(self.passive)}")
        if min(self.lengths) <= 0:
            raise ValueError(f"lengths: must be > 0, got {self.lengths}")
        if min(self.masses) < 0 or min(self.inertias) < 0:
            raise ValueError("masses and inertias must be ≥ 0")
        if min(self.viscous) < 0 or min(self.coulomb) < 0:
            raise ValueError("friction coefficients must be ≥ 0")
        if min(self.deadzone) < 0:
            raise ValueError(f"deadzone: must be ≥ 0, got {self.deadzone}")
        if not self.coulomb_velocity > 0:
            raise ValueError(f"coulomb_velocity: must be > 0, got {self.coulomb_velocity}")
        set_("H", _lever_products(self))

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.lengths)

    # -- the arm interface (coopmanip.model.interface.ArmModel), by the functions below --

    @property
    def n_twist(self) -> int:
        """Tip twist ``(ẋ, ẏ, φ̇)``: 3 components."""
        return 3

    def tip_pose(self, q) -> np.ndarray:
        return tip_pose(self, q)

    def tip_jacobian(self, q) -> np.ndarray:
        return tip_jacobian(self, q)

    def terms(self, q, dq, gravity) -> ArmTerms:
        """``J, J̇, J̇q̇, M, C, g`` at ``(q, q̇)`` (eq. 3)."""
        Jdot = tip_jacobian_dot(self, q, dq)
        return ArmTerms(
            tip_jacobian(self, q), Jdot, Jdot @ np.asarray(dq, dtype=float), mass_matrix(self, q),
            coriolis_matrix(self, q, dq), gravity_vector(self, q, gravity),
        )

    def inverse_kinematics(self, pose, *, q_near=None, elbow: int | None = None) -> np.ndarray:
        """Closed-form 3R inverse kinematics (:func:`inverse_kinematics_3r`)."""
        if q_near is None:
            return inverse_kinematics_3r(self, pose, elbow=elbow)
        return inverse_kinematics_3r(self, pose, q_near=q_near)

    def friction(self, dq) -> np.ndarray:
        return friction_torque(self, dq)

    def kinetic_energy(self, q, dq) -> float:
        return kinetic_energy(self, q, dq)

    def potential_energy(self, q, gravity) -> float:
        return potential_energy(self, q, gravity)


def _lever_products(arm: Arm) -> np.ndarray:
    """``H_ab = Σ_k m_k L_ak L_bk`` (module docstring); constant per arm."""
    n = arm.n
    L = np.zeros((n, n))  # L[a, k]
    for k in range(n):
        L[:k, k] = arm.lengths[:k]
        L[k, k] = arm.com[k]
    H = (L * np.asarray(arm.masses)) @ L.T
    H.setflags(write=False)
    return H


def _tril_ones(n: int) -> np.ndarray:
    return np.tril(np.ones((n, n)))


def link_angles(arm: Arm, q) -> np.ndarray:
    """Absolute link angles ``phi_k = theta_base + Σ_{j≤k} q_j``."""
    return arm.base[2] + np.cumsum(q)


def tip_pose(arm: Arm, q) -> np.ndarray:
    """Forward kinematics: tip pose ``(x, y, phi)`` in the world."""
    phi = link_angles(arm, q)
    l = np.asarray(arm.lengths)
    return np.array([arm.base[0] + l @ np.cos(phi), arm.base[1] + l @ np.sin(phi), phi[-1]])


def tip_jacobian(arm: Arm, q) -> np.ndarray:
    """Tip Jacobian ``∂ tip_pose / ∂q`` (3 × n)."""
    phi = link_angles(arm, q)
    l = np.asarray(arm.lengths)
    lever = np.vstack([-l * np.sin(phi), l * np.cos(phi), np.zeros(arm.n)])
    J = np.cumsum(lever[:, ::-1], axis=1)[:, ::-1]  # column i sums the levers of links a ≥ i
    J[2, :] = 1.0
    return J


def tip_jacobian_dot(arm: Arm, q, dq) -> np.ndarray:
    """Time derivative ``J̇(q, q̇)`` of the tip Jacobian (3 × n)."""
    phi = link_angles(arm, q)
    w = np.cumsum(dq)
    l = np.asarray(arm.lengths)
    lever = np.vstack([-l * np.cos(phi) * w, -l * np.sin(phi) * w, np.zeros(arm.n)])
    return np.cumsum(lever[:, ::-1], axis=1)[:, ::-1]


def tip_jdot_qdot(arm: Arm, q, dq) -> np.ndarray:
    """``J̇(q, q̇) q̇``: the tip acceleration at zero joint acceleration."""
    phi = link_angles(arm, q)
    w = np.cumsum(dq)
    l = np.asarray(arm.lengths)
    return np.array([-(l * np.cos(phi)) @ w**2, -(l * np.sin(phi)) @ w**2, 0.0])


def com_jacobians(arm: Arm, q) -> np.ndarray:
    """Translational Jacobians of every link COM, shape (n_links, 2, n)."""
    n = arm.n
    phi = link_angles(arm, q)
    J = np.zeros((n, 2, n))
    for k in range(n):
        levers = np.array(arm.lengths[:k] + (arm.com[k],))
        cols = np.vstack([-levers * np.sin(phi[: k + 1]), levers * np.cos(phi[: k + 1])])
        J[k, :, : k + 1] = np.cumsum(cols[:, ::-1], axis=1)[:, ::-1]
    return J


def mass_matrix(arm: Arm, q) -> np.ndarray:
    """Joint-space inertia matrix ``M(q)`` of eq. (3) (symmetric positive definite)."""
    phi = link_angles(arm, q)
    T = _tril_ones(arm.n)
    N = arm.H * np.cos(phi[:, None] - phi[None, :]) + np.diag(arm.inertias)
    return T.T @ N @ T


def coriolis_matrix(arm: Arm, q, dq) -> np.ndarray:
    """Coriolis and centripetal matrix ``C(q, q̇)`` in Christoffel form (``Ṁ − 2C`` skew)."""
    phi = link_angles(arm, q)
    T = _tril_ones(arm.n)
    w = T @ np.asarray(dq, dtype=float)
    N = arm.H * np.sin(phi[:, None] - phi[None, :]) * w[None, :]
    return T.T @ N @ T


def gravity_vector(arm: Arm, q, gravity) -> np.ndarray:
    """Generalised gravity torque ``g(q) = −Σ_k m_k J_ckᵀ g`` (zero in a horizontal plane)."""
    gravity = np.asarray(gravity, dtype=float)
    if not gravity.any():
        return np.zeros(arm.n)
    Jc = com_jacobians(arm, q)
    return -np.einsum("k,kdi,d->i", np.asarray(arm.masses), Jc, gravity)


def friction_torque(arm: Arm, dq) -> np.ndarray:
    """Joint friction torque ``−(viscous·q̇ + coulomb·tanh(q̇/v_s))`` (SPEC §4)."""
    return friction_law(arm.viscous, arm.coulomb, arm.coulomb_velocity, dq)


def kinetic_energy(arm: Arm, q, dq) -> float:
    """``½ q̇ᵀ M(q) q̇``."""
    dq = np.asarray(dq, dtype=float)
    return 0.5 * float(dq @ mass_matrix(arm, q) @ dq)


def potential_energy(arm: Arm, q, gravity) -> float:
    """Gravitational potential ``−Σ m_k g·c_k`` (zero for zero gravity)."""
    phi = link_angles(arm, q)
    x, y = arm.base[0], arm.base[1]
    V = 0.0
    g = np.asarray(gravity, dtype=float)
    for k in range(arm.n):
        cx = x + arm.com[k] * np.cos(phi[k])
        cy = y + arm.com[k] * np.sin(phi[k])
        V -= arm.masses[k] * (g[0] * cx + g[1] * cy)
        x += arm.lengths[k] * np.cos(phi[k])
        y += arm.lengths[k] * np.sin(phi[k])
    return float(V)


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def inverse_kinematics_3r(arm: Arm, pose, *, elbow: int | None = None, q_near=None) -> np.ndarray:
    """Inverse kinematics of a planar 3R arm for a tip pose ``(x, y, phi)``.

    Both elbow branches exist (``elbow = +1``: ``sin q2 > 0``; ``−1``: ``sin q2 < 0``).
    Give ``elbow`` to choose one, or ``q_near`` to keep the branch (and angle
    wrapping) nearest a previous solution, which is how a path keeps its branch
    by continuity. Raises :class:`KinematicsError` when the wrist point is out of
    reach.
    """
    if arm.n != 3:
        raise KinematicsError(f"inverse_kinematics_3r needs a 3-link arm, got {arm.n} links")
    x, y, phi = (float(v) for v in pose)
    l1, l2, l3 = arm.lengths
    bx, by, bt = arm.base
    wx, wy = x - l3 * np.cos(phi) - bx, y - l3 * np.sin(phi) - by
    r2 = wx * wx + wy * wy
    c2 = (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if abs(c2) > 1.0:
        raise KinematicsError(
            f"pose ({x:.4f}, {y:.4f}, {np.degrees(phi):.2f}°) is out of reach: the wrist is "
            f"{np.sqrt(r2):.4f} m from the base, reachable range is "
            f"[{abs(l1 - l2):.4f}, {l1 + l2:.4f}] m"
        )
    s2_abs = np.sqrt(max(0.0, 1.0 - c2 * c2))
    candidates = []
    for sign in (1, -1):
        q2 = np.arctan2(sign * s2_abs, c2)
        q1 = np.arctan2(wy, wx) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2)) - bt
        q3 = phi - bt - q1 - q2
        candidates.append((sign, np.array([_wrap(q1), q2, _wrap(q3)])))
    if q_near is not None:
        q_near = np.asarray(q_near, dtype=float)
        best = None
        for _sign, q in candidates:
            q = q_near + _wrap(q - q_near)  # same revolution as the previous solution
            d = np.linalg.norm(q - q_near)
            if best is None or d < best[0]:
                best = (d, q)
        return best[1]
    chosen = elbow if elbow is not None else 1
    if chosen not in (1, -1):
        raise ValueError(f"elbow must be +1 or -1, got {elbow}")
    return candidates[0][1] if chosen == 1 else candidates[1][1]

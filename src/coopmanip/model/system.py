"""Cooperative system: m arms rigidly holding one object (paper §2), planar or spatial.

Conventions (SPEC §2, §5). The velocity constraint of arm i is
``J_oi ẋ_o + J_i q̇_i = 0``: ``J_oi = G_i W`` maps the object rates to the twist of
grasp frame i (:mod:`coopmanip.model.objects`) and ``J_i = −J_tip,i`` (the arm's tip
Jacobian, :mod:`coopmanip.model.interface`). In the plane this is
``∂φ_i/∂x_o`` and ``∂φ_i/∂q_i`` of ``φ_i = grasp_i(x_o) − tip_i(q_i)``.
``h_i`` is the wrench that end-effector i applies on the object at its grasp point,
world axes (``(f_x, f_y, m_z)`` in the plane, ``(f; m)`` in space); the dynamics are
eq. (4):

    M(θ) θ̈ + C(θ, θ̇) θ̇ + g(θ) = [0; τ] + [J_oᵀ; Jᵀ] h,

with ``J_oᵀ h = Wᵀ Σ_i G_iᵀ h_i = Wᵀ Aᵀ h_o``: ``h_o = J_oqᵀ h`` (``J_oq = blockdiag(G_i)``)
is the stack of wrenches moved to the COM, ``Wᵀ`` makes the resultant the generalised
force conjugate to ``ẋ_o`` (identity in the plane).

Non-redundant arms (n joints each for an object with n DOF) have square ``J_i`` and the chain
has exactly the object's n DOF: ``θ̇ = B(x_o) ẋ_o`` (eq. 1). A redundant arm (``n_i > n``) adds its
self-motion, ``q̇_i = J̄_i J_oi ẋ_o + N_i ν_i`` with the inertia-weighted inverse ``J̄_i``
(:mod:`coopmanip.model.redundancy`); ``B`` is then built from ``J̄_i`` and the chain's state carries the joints.
Every arm is used through the arm interface (``ArmModel``): the same equations serve the
analytic planar arm and arms loaded from URDF.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coopmanip.model.interface import ArmModel, KinematicsError, SystemError_
from coopmanip.model.objects import RigidObject, SpatialObject

__all__ = [
    "RigidObject",
    "SpatialObject",
    "CooperativeSystem",
    "SystemError_",
    "ChainTerms",
    "ReducedDynamics",
    "grasp_poses",
    "grasp_map",
    "object_jacobian",
    "object_jacobian_dot",
    "object_jacobian_dot_xdot",
    "joint_state",
    "object_state",
    "chain_terms",
    "reduced_dynamics",
    "kinetic_energy",
    "potential_energy",
    "permutation_active_passive",
    "is_analytic_planar",
    "system_constant",
    "DEFAULT_GRAVITY",
    "check_grasp_count",
    "check_arm_joints",
    "check_elbows",
    "position_controllable",
    "controllable_squeeze",
]

#: Default gravity by object dimension: a horizontal plane (SPEC §1), Earth's in space (SPEC §5).
DEFAULT_GRAVITY = {3: (0.0, 0.0), 6: (0.0, 0.0, -9.81)}


def check_grasp_count(n_grasps: int, m: int) -> None:
    """One grasp per arm: :class:`SystemError_` naming ``object.grasps`` otherwise."""
    if n_grasps != m:
        raise SystemError_(f"object.grasps: {n_grasps} grasps for {m} arms; give one per arm")


def check_arm_joints(i: int, n_joints: int, n: int, joints=(), *, analytic: bool = False) -> None:
    """Arm ``i`` (0-based) has at least ``n`` joints, the object's DOF, so that its J_i can have full row rank
    (paper eq. 1; more than ``n``: a redundant arm, :mod:`coopmanip.model.redundancy`); an ``analytic`` planar
    arm (:class:`~coopmanip.model.arm.Arm`, closed-form 3R inverse kinematics) exactly ``n``.
    :class:`SystemError_` naming the arm otherwise (``joints``: its joint names, for the message)."""
    if analytic and n_joints != n:
        raise SystemError_(
            f"arms[{i}]: has {n_joints} joints; the analytic planar arm (closed-form 3R inverse kinematics) has "
            f"exactly {n}; give it {n} links, or load a redundant planar arm from URDF (PlanarProjection)"
        )
    if n_joints < n:
        named = f" (joints = {list(joints)})" if joints else ""
        raise SystemError_(
            f"arms[{i}]: has {n_joints} joints{named}; holding an object of {n} DOF rigidly needs at least {n} "
            f"joints per arm (paper eq. 1: J_i of full row rank); give each arm {n} joints or more"
        )


def check_elbows(elbows, m: int) -> tuple[int, ...]:
    """Each planar arm's elbow branch, ``+1`` (``sin q2 > 0``) or ``−1``, one per arm (empty: ``+1`` for every
    arm); :class:`SystemError_` naming ``elbows`` otherwise."""
    out = tuple(int(e) for e in elbows) if elbows else (1,) * m
    if len(out) != m or any(e not in (1, -1) for e in out):
        raise SystemError_(f"elbows: {len(out)} values for {m} arms, got {list(out)}; give one of +1/-1 per arm")
    return out


def position_controllable(n: int, n_active: int) -> bool:
    """Whether ``n_active`` actuated joints can control an object of ``n`` DOF: ``n_a ≥ n`` (paper §2.3)."""
    return n_active >= n


def controllable_squeeze(n: int, m: int, n_active: int, n_passive: int) -> int:
    """``n_e``, the independently controllable squeeze components (paper §2.3, after eq. 14):
    ``n(m − 1) − n_p`` if ``n_a > n``, else 0 (clipped at 0).

    >>> controllable_squeeze(3, 2, 6, 0), controllable_squeeze(3, 2, 5, 1), controllable_squeeze(3, 2, 3, 3)
    (3, 2, 0)
    """
    return max(n * (m - 1) - n_passive, 0) if n_active > n else 0


@dataclass(frozen=True)
class CooperativeSystem:
    """m arms, one rigid object, gravity (m/s², world axes), and each planar arm's elbow branch.

    ``obj`` is a :class:`RigidObject` (planar, n = 3) or a :class:`SpatialObject` (n = 6);
    every arm's tip twist has the object's dimension. ``gravity`` has 2 components in
    the plane (default zero, SPEC §1) and 3 in space (default ``(0, 0, −9.81)``, SPEC §5).
    ``elbows[i]`` is ``+1`` (``sin q2 > 0``) or ``−1`` for an analytic planar arm; the
    branch is then kept by continuity along a path (arms solved by Newton's method keep
    the branch of their seed).
    """

    arms: tuple[ArmModel, ...]
    obj: RigidObject | SpatialObject
    gravity: tuple[float, ...] | None = None
    elbows: tuple[int, ...] = ()
    slices: tuple[slice, ...] = field(init=False, repr=False, compare=False)
    _n_q: int = field(init=False, repr=False, compare=False)
    #: Constant matrices derived from the system (the force split's A, Âᵀ, …), made once on first
    #: use by :func:`system_constant`; derived data, not part of the value.
    _constants: dict = field(init=False, repr=False, compare=False, default_factory=dict)

    def __post_init__(self) -> None:
        from coopmanip.model.arm import Arm

        arms = tuple(self.arms)
        object.__setattr__(self, "arms", arms)
        m, n = len(arms), self.obj.n
        if m < 1:
            raise SystemError_("system: needs at least one arm")
        check_grasp_count(len(self.obj.grasps), m)
        for i, arm in enumerate(arms):
            if arm.n_twist != n:
                fix = ("spatial arms with a SpatialObject (or PlanarProjection(arm) for an arm that moves in the "
                       "xy-plane)" if arm.n_twist == 6 else "planar arms with a RigidObject")
                raise SystemError_(
                    f"arms[{i}]: its tip twist has {arm.n_twist} components but the object has n = {n} DOF; use {fix}"
                )
            check_arm_joints(i, arm.n, n, getattr(arm, "joints", None) or (), analytic=type(arm) is Arm)
        object.__setattr__(self, "elbows", check_elbows(self.elbows, m))
        dim = self.obj.gravity_dim
        gravity = DEFAULT_GRAVITY[n] if self.gravity is None else tuple(float(g) for g in np.ravel(self.gravity))
        if len(gravity) != dim or not all(np.isfinite(gravity)):
            what = "in-plane values (g_x, g_y)" if dim == 2 else "values (g_x, g_y, g_z)"
            raise SystemError_(f"gravity: expected {dim} finite {what} in m/s², got {self.gravity}")
        object.__setattr__(self, "gravity", gravity)
        object.__setattr__(self, "_n_q", sum(a.n for a in arms))
        offsets = np.cumsum([0] + [a.n for a in arms])
        object.__setattr__(self, "slices", tuple(slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:])))
        if not position_controllable(n, self.n_active):
            raise SystemError_(
                f"passive joints: only {self.n_active} active joints for an object with {n} DOF; "
                f"position control needs n_a ≥ n = {n} (paper §2.3); make fewer joints passive"
            )

    @property
    def m(self) -> int:
        """Number of arms."""
        return len(self.arms)

    @property
    def n(self) -> int:
        """Object degrees of freedom (3 in the plane, 6 in space)."""
        return self.obj.n

    @property
    def n_q(self) -> int:
        """Total number of joints, arm 1's first."""
        return self._n_q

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
    def redundant(self) -> bool:
        """Whether an arm has more joints than the object has DOF (its self-motion is part of the state)."""
        return any(a.n > self.n for a in self.arms)

    @property
    def n_e(self) -> int:
        """Independently controllable squeeze components (paper §2.3, after eq. 14).

        ``n_e = n(m − 1) − n_p`` if ``n_a > n``, else 0.
        """
        return controllable_squeeze(self.n, self.m, self.n_active, self.n_passive)


def system_constant(system: CooperativeSystem, name: str, make) -> np.ndarray:
    """The constant array ``make(system)`` (read-only), made once per system and kept with it."""
    value = system._constants.get(name)
    if value is None:
        value = np.asarray(make(system))
        value.setflags(write=False)
        system._constants[name] = value
    return value


def is_analytic_planar(system: CooperativeSystem) -> bool:
    """Whether every arm is the analytic planar :class:`~coopmanip.model.arm.Arm` and the object planar:
    the systems the compiled kernels (:mod:`coopmanip.kernels`) model."""
    from coopmanip.model.arm import Arm

    return isinstance(system.obj, RigidObject) and all(type(a) is Arm for a in system.arms)


def spatial_chain(system: CooperativeSystem):
    """The compiled chain (:class:`~coopmanip.model.spatial_chain.SpatialChain`) of ``system`` where it
    models it (a spatial object held by six-joint URDF arms), else ``None``. The chain's module (numba
    kernels, Pinocchio) is imported only for a spatial system, so planar work does not load it."""
    if not isinstance(system.obj, SpatialObject):
        return None
    from coopmanip.model.spatial_chain import SpatialChain, has_spatial_chain

    return SpatialChain(system) if has_spatial_chain(system) else None


def permutation_active_passive(system: CooperativeSystem) -> np.ndarray:
    """Orthogonal permutation ``P_AP`` with ``[q_a; q_p] = P_AP q`` (paper §2.2)."""
    order = np.concatenate([np.flatnonzero(~system.passive), np.flatnonzero(system.passive)])
    return np.eye(system.n_q)[order]


def grasp_poses(system: CooperativeSystem, x_o) -> np.ndarray:
    """Tip poses that hold the object at ``x_o``: (m, 3) ``[p_o + R(φ_o) r_i; φ_o + β_i]`` in the
    plane, (m, 4, 4) tip transforms ``T_o T_gi`` in space."""
    return system.obj.grasp_targets(x_o)


def grasp_map(system: CooperativeSystem, x_o, i: int) -> np.ndarray:
    """``G_i``: COM twist → twist of grasp frame i; ``h_o,i = G_iᵀ h_i`` (SPEC §5)."""
    return system.obj.grasp_map(x_o, i)


def object_jacobian(system: CooperativeSystem, x_o, i: int) -> np.ndarray:
    """``J_oi = G_i W`` (n × n), eq. (1); ``∂ grasp_i / ∂x_o`` in the plane."""
    return system.obj.jacobian(x_o, i)


def object_jacobian_dot(system: CooperativeSystem, x_o, dx_o, i: int) -> np.ndarray:
    """``J̇_oi`` along ``ẋ_o``."""
    return system.obj.jacobian_dot(x_o, dx_o, i)


def object_jacobian_dot_xdot(system: CooperativeSystem, x_o, dx_o, i: int) -> np.ndarray:
    """``J̇_oi ẋ_o``: grasp-frame acceleration at zero object acceleration (``[−R r_i φ̇²; 0]`` in the plane)."""
    return object_jacobian_dot(system, x_o, dx_o, i) @ np.asarray(dx_o, dtype=float)


def joint_state(system: CooperativeSystem, x_o, dx_o=None, *, q_near=None, min_sigma: float = 0.0, dq_near=None):
    """Joint positions (and velocities) that hold the object at ``x_o`` (eq. 1).

    ``q`` by inverse kinematics of each arm (a planar arm's elbow branch from the
    system; an arm solved by Newton's method from its seed; or kept nearest ``q_near``
    by continuity), ``q̇ = −J⁻¹ J_o ẋ_o``. A redundant arm's ``q̇ = J̄ J_oi ẋ_o + N q̇_near``: the
    self-motion of ``dq_near`` (none without it), :mod:`coopmanip.model.redundancy`. Raises
    :class:`KinematicsError` if a grasp is out of reach or an arm Jacobian's smallest singular value is
    below ``min_sigma``.
    """
    G = grasp_poses(system, x_o)
    q = np.empty(system.n_q)
    for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
        try:
            if q_near is None:
                q[sl] = arm.inverse_kinematics(G[i], elbow=system.elbows[i])
            else:
                q[sl] = arm.inverse_kinematics(G[i], q_near=np.asarray(q_near)[sl])
        except KinematicsError as err:
            raise KinematicsError(f"arm {i + 1}: {err}") from None
        if min_sigma > 0:
            sigma = np.linalg.svd(arm.tip_jacobian(q[sl]), compute_uv=False)[-1]
            if sigma < min_sigma:
                raise KinematicsError(
                    f"arm {i + 1}: near a singularity at object pose {np.round(x_o, 4).tolist()} "
                    f"(smallest Jacobian singular value {sigma:.3g} < {min_sigma:.3g})"
                )
    if dx_o is None:
        return q
    if system.redundant:
        return q, _joint_rates(system, x_o, dx_o, q, dq_near)
    J_tip = np.array([arm.tip_jacobian(q[sl]) for arm, sl in zip(system.arms, system.slices)])
    v_grasp = np.array([object_jacobian(system, x_o, i) @ dx_o for i in range(system.m)])
    dq = np.linalg.solve(J_tip, v_grasp[..., None])[..., 0].reshape(system.n_q)
    return q, dq


def _joint_rates(system: CooperativeSystem, x_o, dx_o, q, dq_near=None) -> np.ndarray:
    """``q̇_i = J̄_i J_oi ẋ_o + N_i q̇_near,i`` per arm (``J_i⁻¹ J_oi ẋ_o`` for a square arm): the joint rates
    that hold the object's ``ẋ_o`` at ``q``, keeping the self-motion of ``dq_near`` (inertia-weighted split)."""
    from coopmanip.model.redundancy import weighted_inverse

    dq = np.empty(system.n_q)
    for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
        J = arm.tip_jacobian(q[sl])
        v = object_jacobian(system, x_o, i) @ np.asarray(dx_o, float)
        if arm.n == system.n:
            dq[sl] = np.linalg.solve(J, v)
            continue
        w = weighted_inverse(J, arm.terms(q[sl], np.zeros(arm.n), system.gravity).M)
        dq[sl] = w.Jbar @ v + (0.0 if dq_near is None else w.N @ np.asarray(dq_near, float)[sl])
    return dq


def object_state(system: CooperativeSystem, q, dq=None, *, arm: int = 0):
    """Object pose (and velocity) from the joints of one arm (forward kinematics).

    Inverts grasp ``arm``: ``x_o`` such that ``grasp_arm(x_o) = tip_arm(q)``, and
    ``ẋ_o = J_oi⁻¹ J_tip q̇``. This is what a controller computes from encoders.
    """
    q = np.asarray(q, dtype=float)
    sl = system.slices[arm]
    a = system.arms[arm]
    x_o = system.obj.pose_from_tip(a.tip_pose(q[sl]), arm)
    if dq is None:
        return x_o
    v_tip = a.tip_jacobian(q[sl]) @ np.asarray(dq, dtype=float)[sl]
    dx_o = np.linalg.solve(object_jacobian(system, x_o, arm), v_tip)
    return x_o, dx_o


@dataclass(frozen=True)
class ChainTerms:
    """Everything of paper §2 evaluated at one state of the chain (like Pinocchio's Data).

    Full coordinates ``θ = [x_o; q_1; …; q_m]`` (size n + n_q).
    """

    x_o: np.ndarray
    dx_o: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    J_o: np.ndarray  # (nm, n)   stacked J_oi = G_i W, eq. (1)
    J_oq: np.ndarray  # (nm, nm) block-diag G_i (= J_oi in the plane): h_o = J_oqᵀ h
    J: np.ndarray  # (nm, n_q) block-diag J_i = −J_tip,i
    B: np.ndarray | None  # (n+n_q, n) eq. (1); None: a redundant system's chain_terms(reduction=False)
    Bdot: np.ndarray | None  # (n+n_q, n)
    M: np.ndarray  # (n+n_q, n+n_q) eq. (4)
    C: np.ndarray
    g: np.ndarray
    W: np.ndarray | None = None  # (n, n) object rates → object twist (identity in the plane), SPEC §5
    Phi_dot_theta_dot: np.ndarray | None = None  # (nm,) Φ̇θ̇ = J̇_o ẋ_o − J̇_tip q̇ (constraint bias)
    # redundant arms only (None otherwise): θ̈ at ẍ_o = 0 and no self-motion acceleration,
    # [0; J̄_i (J̇_oi ẋ_o − J̇_tip,i q̇_i)] (= Ḃ ẋ_o for square arms), and the block-diagonal N_i = I − J̄_i J_tip,i
    theta_ddot_bias: np.ndarray | None = None
    N: np.ndarray | None = None


def _block_diag(blocks, rows: int, cols: int) -> np.ndarray:
    out = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        out[r : r + b.shape[0], c : c + b.shape[1]] = b
        r += b.shape[0]
        c += b.shape[1]
    return out


def chain_terms(system: CooperativeSystem, x_o, dx_o, q=None, dq=None, *, dq_near=None,
                reduction: bool = True) -> ChainTerms:
    """Evaluate the constraint Jacobians, ``B``, ``Ḃ`` and the unreduced dynamics (eq. 1, 4).

    ``q, q̇`` are computed from the object state if not both given (``q`` then seeds the inverse
    kinematics and ``dq_near`` gives a redundant arm's self-motion, :func:`joint_state`); given, they
    must be consistent with it: the arms hold the object. Each arm is evaluated once
    (``arm.terms``), the object through its model. ``reduction=False``: a redundant system's ``B``,
    ``Ḃ``, ``θ̈_bias`` and ``N`` are not formed (``None``; what the plant's constrained dynamics and the
    wrenches' transport need is the rest).
    """
    x_o = np.asarray(x_o, dtype=float)
    dx_o = np.asarray(dx_o, dtype=float)
    if q is None or dq is None:
        q, dq = joint_state(system, x_o, dx_o, q_near=q, dq_near=dq_near)
    q, dq = np.asarray(q, float), np.asarray(dq, float)
    obj, m, n, n_q = system.obj, system.m, system.n, system.n_q
    gj = obj.grasp_jacobians(x_o, dx_o)
    arm_terms = [a.terms(q[sl], dq[sl], system.gravity) for a, sl in zip(system.arms, system.slices)]
    J_o = np.vstack(gj.J_o)
    J_oq = _block_diag(gj.G, n * m, n * m)
    J = -_block_diag([t.J for t in arm_terms], n * m, n_q)
    # q̇ = J_tip⁻¹ J_oi ẋ_o per arm; Ḃ_q = J_tip⁻¹ (J̇_oi − J̇_tip B_q); one batched solve for all arms
    B = np.zeros((n + n_q, n))
    B[:n] = np.eye(n)
    Bdot = np.zeros((n + n_q, n))
    Phi_dot_theta_dot = np.concatenate([dJ @ dx_o - t.Jdot_qdot for dJ, t in zip(gj.J_o_dot, arm_terms)])
    bias = N = None
    if system.redundant and not reduction:
        B = Bdot = None
    elif system.redundant:
        bias, N = _redundant_rows(system, gj, arm_terms, B, Bdot, Phi_dot_theta_dot)
    else:
        J_tip = np.array([t.J for t in arm_terms])
        B_q = np.linalg.solve(J_tip, np.array(gj.J_o))
        Bdot_q = np.linalg.solve(J_tip, np.array([dJ - t.Jdot @ bq for dJ, t, bq in zip(gj.J_o_dot, arm_terms, B_q)]))
        B[n:] = B_q.reshape(n_q, n)
        Bdot[n:] = Bdot_q.reshape(n_q, n)
    M = _block_diag([obj.mass_matrix(x_o), *[t.M for t in arm_terms]], n + n_q, n + n_q)
    C = _block_diag([obj.coriolis_matrix(x_o, dx_o), *[t.C for t in arm_terms]], n + n_q, n + n_q)
    g = np.concatenate([obj.gravity_vector(system.gravity), *[t.g for t in arm_terms]])
    return ChainTerms(x_o, dx_o, q, dq, J_o, J_oq, J, B, Bdot, M, C, g, gj.W, Phi_dot_theta_dot, bias, N)


def _redundant_rows(system: CooperativeSystem, gj, arm_terms, B, Bdot, Phi_dot_theta_dot):
    """Fill ``B``'s and ``Ḃ``'s joint rows with ``B_q,i = J̄_i J_oi`` and ``Ḃ_q,i = J̄̇_i J_oi + J̄_i J̇_oi``
    (:mod:`coopmanip.model.redundancy`; ``J⁻¹`` for a square arm); return ``(θ̈_bias, N)`` (:class:`ChainTerms`)."""
    from coopmanip.model.redundancy import weighted_inverse, weighted_inverse_dot

    n, n_q = system.n, system.n_q
    bias = np.zeros(n + n_q)
    N = np.zeros((n_q, n_q))
    for i, (t, sl) in enumerate(zip(arm_terms, system.slices)):
        w = weighted_inverse(t.J, t.M)
        Jbar_dot = weighted_inverse_dot(w, t.J, t.Jdot, t.M, t.C + t.C.T)  # Ṁ = C + Cᵀ (Christoffel C)
        rows = slice(n + sl.start, n + sl.stop)
        B[rows] = w.Jbar @ gj.J_o[i]
        Bdot[rows] = Jbar_dot @ gj.J_o[i] + w.Jbar @ gj.J_o_dot[i]
        bias[rows] = w.Jbar @ Phi_dot_theta_dot[n * i: n * (i + 1)]
        N[sl, sl] = w.N
    return bias, N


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
    ``Ṁ̄ − 2C̄`` is skew-symmetric because ``C`` is in Christoffel form (the object's
    block included, :mod:`coopmanip.model.objects`).
    """
    B, M = terms.B, terms.M
    return ReducedDynamics(B.T @ M @ B, B.T @ M @ terms.Bdot + B.T @ terms.C @ B, B.T @ terms.g)


def kinetic_energy(terms: ChainTerms) -> float:
    """Kinetic energy of arms and object, ``½ θ̇ᵀ M θ̇``."""
    theta_dot = np.concatenate([terms.dx_o, terms.dq])
    return 0.5 * float(theta_dot @ terms.M @ theta_dot)


def potential_energy(system: CooperativeSystem, x_o, q) -> float:
    """Gravitational potential of object and arms (zero for zero gravity)."""
    q = np.asarray(q, dtype=float)
    V = system.obj.potential_energy(x_o, system.gravity)
    return V + sum(a.potential_energy(q[sl], system.gravity) for a, sl in zip(system.arms, system.slices))

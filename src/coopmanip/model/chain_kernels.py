"""Compiled (numba) algebra of the spatial closed chain, around the arms' terms.

The same equations as the numpy modules, which stay the readable oracle and are tied to
these kernels by tests (``tests/test_spatial_compiled.py``), as the planar kernels are:

* the object's kinematics and Euler-rate dynamics (:mod:`coopmanip.model.objects`,
  :class:`~coopmanip.model.objects.SpatialObject`): grasp targets, ``J_oi ẋ_o``,
  ``J̇_oi ẋ_o``, ``M_o``, ``C_o ẋ_o``, ``g_o``;
* the Newton step of the URDF arms' inverse kinematics (pose error
  ``[p* − p; log(R* Rᵀ)]``, step limit; :func:`coopmanip.model.interface.newton_inverse_kinematics`);
* the constrained dynamics of the plant (eq. 4 with the loop-closure constraint,
  :func:`coopmanip.plant.constrained_dynamics`), solved by block elimination instead of
  one generic KKT solve: with ``q̇_i = B_i ẋ_o`` (``B_i = J_tip,i⁻¹ J_oi``, eq. 1) and
  ``q̈_i = B_i ẍ_o + c_i`` (``c_i = J_tip,i⁻¹ (J̇_oi ẋ_o − J̇_tip,i q̇_i)``), the wrenches
  drop out of the object's equation (``J_oiᵀ h_i = B_iᵀ J_tip,iᵀ h_i``), leaving the
  reduced eq. (7), ``(M_o + Σ B_iᵀ M_i B_i) ẍ_o = −C_o ẋ_o − g_o + Σ B_iᵀ (f_i − M_i c_i)``
  with ``f_i = τ_i + τ_f,i − (C_i q̇_i + g_i)``; then ``q̈_i`` and, from each arm's eq. (3),
  ``h_i = J_tip,i⁻ᵀ (f_i − M_i q̈_i)``. This is the same linear system solved exactly (a
  per-arm 6 × 6 LU of ``J_tip,i``, one 6 × 6 Cholesky of ``M̄``), so ``θ̈`` and ``h``
  satisfy eq. (4) and the constraint together, to round-off.

Small dense factorisations are written out (partial-pivoting LU, Cholesky): at 6 × 6 a
call into LAPACK costs more than the arithmetic. Nothing here is rigid-body dynamics of
the arms: ``M_i``, ``C_i q̇_i + g_i``, ``J_tip,i`` and ``J̇_tip,i q̇_i`` come from the compiled
rigid-body kernels (:mod:`coopmanip.model.chain_step`) or from Pinocchio.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "lu_factor",
    "lu_solve",
    "lu_solve_transposed",
    "cholesky_solve",
    "rotation_rpy",
    "grasp_targets",
    "gather_dynamics",
    "pose_error",
    "newton_step",
    "newton_advance",
    "IK_FIRST",
    "IK_TRIAL",
    "IK_DONE",
    "sigma_below",
    "grasp_velocities",
    "joint_velocities",
    "constrained_accelerations",
    "reduced_chain",
    "rk4_stage",
    "object_from_tip",
    "object_wrenches",
    "ObjectModel",
    "ArmBlocks",
    "ReducedBlocks",
    "ArmEvaluation",
    "JointFriction",
    "ChainOutputs",
    "NewtonSettings",
    "NewtonIterate",
    "StageBase",
    "GraspFrames",
]

_OPTS = dict(cache=True, error_model="numpy")


class ObjectModel(NamedTuple):
    """The held object as the chain kernels read it (build by keyword)."""

    r_body: np.ndarray  # (m, 3) grasp points, object frame
    mass: float
    inertia: np.ndarray  # (3, 3) about the COM, object axes
    gravity: np.ndarray  # (3,) world


class ArmBlocks(NamedTuple):
    """Each arm's terms as the controller's kernels read them (stacked, arm 1 first; build by keyword)."""

    J_tip: np.ndarray  # (m, 6, 6) tip Jacobians
    Jdot_tip: np.ndarray  # (m, 6, 6)
    tip_acc: np.ndarray  # (m, 6) J̇_tip q̇
    M: np.ndarray  # (m, 6, 6)
    C: np.ndarray  # (m, 6, 6) Christoffel
    g: np.ndarray  # (m, 6)


class ReducedBlocks(NamedTuple):
    """What :func:`reduced_chain` writes (build by keyword): eq. (1)'s blocks, eq. (7), the object's terms and
    eq. (13)'s ``D`` blocks."""

    B: np.ndarray  # (m, 6, 6) B_i = J_tip,i⁻¹ J_oi
    Bdot_dx: np.ndarray  # (m, 6) Ḃ_i ẋ_o
    Mbar: np.ndarray  # (6, 6)
    Cbar: np.ndarray  # (6, 6)
    gbar: np.ndarray  # (6,)
    M_o: np.ndarray  # (6, 6)
    bias_o: np.ndarray  # (6,) C_o ẋ_o + g_o
    W: np.ndarray  # (6, 6), zero on entry
    D: np.ndarray  # (m, 6, 6) G_i⁻¹ J_tip,i


class ArmEvaluation(NamedTuple):
    """Each arm's terms as the plant's constrained dynamics reads them (stacked arrays, or tuples of per-arm
    views; build by keyword)."""

    J_tip: np.ndarray  # (m, 6, 6)
    M: np.ndarray  # (m, 6, 6)
    bias: np.ndarray  # (m, 6) C_i q̇_i + g_i
    tip_acc: np.ndarray  # (m, 6) J̇_tip,i q̇_i


class JointFriction(NamedTuple):
    """``−(viscous·q̇ + coulomb·tanh(q̇ / coulomb_velocity[i]))`` per joint (build by keyword)."""

    viscous: np.ndarray  # (6m,)
    coulomb: np.ndarray  # (6m,)
    coulomb_velocity: np.ndarray  # (m,) one per arm


class ChainOutputs(NamedTuple):
    """What :func:`constrained_accelerations` writes (build by keyword)."""

    ddx_o: np.ndarray  # (6,)
    ddq: np.ndarray  # (6m,)
    h: np.ndarray  # (m, 6) wrench of end-effector i on the object at its grasp point, world axes
    tau_f: np.ndarray  # (6m,) friction
    B: np.ndarray  # (m, 6, 6) q̈_i = B_i ẍ_o + c_i
    c: np.ndarray  # (m, 6)


class NewtonSettings(NamedTuple):
    """The inverse kinematics' step limit and tolerances (:mod:`coopmanip.model.interface`; build by keyword)."""

    max_step: float  # rad
    tolerance: float
    round_off: float
    min_sigma: np.ndarray  # (m,) per arm; 0: no singularity test


class NewtonIterate(NamedTuple):
    """The lockstep Newton iteration's state per arm (:func:`newton_advance`; build by keyword)."""

    cand: np.ndarray  # (m, 6) the point evaluated next
    q: np.ndarray  # (m, 6) the accepted point
    J: np.ndarray  # (m, 6, 6) its Jacobian
    err: np.ndarray  # (m,) its max |e|
    phase: np.ndarray  # (m,) IK_FIRST, IK_TRIAL, IK_DONE
    low: np.ndarray  # (m,) bool: the smallest singular value may be below min_sigma


class StageBase(NamedTuple):
    """The base point an RK4 stage's joints are predicted from (:func:`rk4_stage`; build by keyword)."""

    x: np.ndarray  # (6,) its object pose
    q: np.ndarray  # (6m,) its joints
    B: np.ndarray  # (m, 6, 6) q̇ = B ẋ_o there
    c: np.ndarray  # (m, 6) q̈ = B ẍ_o + c there
    s: float  # the weight of c in the prediction


class GraspFrames(NamedTuple):
    """The grasp frames in the object frame (build by keyword)."""

    r_body: np.ndarray  # (m, 3) positions
    R_grasp: np.ndarray  # (m, 3, 3) rotations


#: The small helpers are inlined into the kernels that call them (numba-level), so that the
#: compiler sees their fixed sizes: it halves the cost of a 6 × 6 factorisation and its solves.
_INLINE = dict(cache=True, error_model="numpy", inline="always")


# ---------------------------------------------------------------- small dense linear algebra


@njit(**_INLINE)
def lu_factor(A, LU, piv) -> bool:
    """``P A = L U`` with partial pivoting (LAPACK's getrf order), into ``LU``, ``piv``; False if singular."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            LU[i, j] = A[i, j]
    for k in range(n):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big = abs(LU[i, k])
                p = i
        piv[k] = p
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                t = LU[k, j]
                LU[k, j] = LU[p, j]
                LU[p, j] = t
        inv = 1.0 / LU[k, k]
        for i in range(k + 1, n):
            LU[i, k] *= inv
            f = LU[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    LU[i, j] -= f * LU[k, j]
    return True


@njit(**_INLINE)
def lu_solve(LU, piv, b, x) -> None:
    """``x = A⁻¹ b`` from :func:`lu_factor` (``x`` may be ``b``)."""
    n = LU.shape[0]
    for i in range(n):
        x[i] = b[i]
    for k in range(n):
        p = piv[k]
        if p != k:
            t = x[k]
            x[k] = x[p]
            x[p] = t
    for i in range(n):
        s = x[i]
        for j in range(i):
            s -= LU[i, j] * x[j]
        x[i] = s
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * x[j]
        x[i] = s / LU[i, i]


@njit(**_INLINE)
def lu_solve_transposed(LU, piv, b, x) -> None:
    """``x = A⁻ᵀ b`` from :func:`lu_factor` (``Aᵀ = Uᵀ Lᵀ P``)."""
    n = LU.shape[0]
    for i in range(n):
        x[i] = b[i]
    for i in range(n):  # Uᵀ y = b
        s = x[i]
        for j in range(i):
            s -= LU[j, i] * x[j]
        x[i] = s / LU[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ z = y
        s = x[i]
        for j in range(i + 1, n):
            s -= LU[j, i] * x[j]
        x[i] = s
    for k in range(n - 1, -1, -1):  # x = Pᵀ z
        p = piv[k]
        if p != k:
            t = x[k]
            x[k] = x[p]
            x[p] = t


@njit(**_INLINE)
def _cholesky(A, L) -> bool:
    """``A = L Lᵀ`` (lower) into ``L``; False if ``A`` is not positive definite."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(**_INLINE)
def cholesky_solve(A, b, x) -> bool:
    """``x = A⁻¹ b`` for symmetric positive definite ``A``; False if it is not."""
    n = A.shape[0]
    L = np.empty((n, n))
    if not _cholesky(A, L):
        return False
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return True


@njit(**_INLINE)
def sigma_below(J, sigma) -> bool:
    """Whether the smallest singular value of ``J`` may be below ``sigma``: ``JᵀJ − σ² I`` is not
    positive definite (a Cholesky test; the caller confirms a ``True`` with an SVD)."""
    n = J.shape[1]
    A = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(J.shape[0]):
                s += J[k, i] * J[k, j]
            A[i, j] = s
        A[i, i] -= sigma * sigma
    L = np.empty((n, n))
    return not _cholesky(A, L)


@njit(**_OPTS)
def gather_dynamics(M_views, bias_views, M, bias) -> None:
    """Stack each arm's ``M`` and ``C q̇ + g`` from views of its Pinocchio data (a tuple per term)."""
    for i in range(len(M_views)):
        Mi, bi = M_views[i], bias_views[i]
        for a in range(6):
            bias[i, a] = bi[a]
            for b in range(6):
                M[i, a, b] = Mi[a, b]


# ---------------------------------------------------------------- object kinematics (SPEC §5)


@njit(**_INLINE)
def rotation_rpy(roll, pitch, yaw, R) -> None:
    """``R = Rz(yaw)·Ry(pitch)·Rx(roll)`` into ``R`` (:func:`coopmanip.model.objects.rotation_rpy`)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    R[0, 0] = cy * cp
    R[0, 1] = cy * sp * sr - sy * cr
    R[0, 2] = cy * sp * cr + sy * sr
    R[1, 0] = sy * cp
    R[1, 1] = sy * sp * sr + cy * cr
    R[1, 2] = sy * sp * cr - cy * sr
    R[2, 0] = -sp
    R[2, 1] = cp * sr
    R[2, 2] = cp * cr


@njit(**_INLINE)
def grasp_targets(x_o, r_body, R_grasp, R_t, p_t) -> None:
    """Tip targets of every grasp at ``x_o``: ``R_t[i] = R R_gi``, ``p_t[i] = p + R r_i`` (``T_o T_gi``)."""
    R = np.empty((3, 3))
    rotation_rpy(x_o[3], x_o[4], x_o[5], R)
    for i in range(r_body.shape[0]):
        for a in range(3):
            s = x_o[a]
            for b in range(3):
                s += R[a, b] * r_body[i, b]
                t = 0.0
                for k in range(3):
                    t += R[a, k] * R_grasp[i, k, b]
                R_t[i, a, b] = t
            p_t[i, a] = s


@njit(**_INLINE)
def _log3(R, out) -> None:
    """Rotation vector of ``R`` (``exp([out]×) = R``), accurate at every angle up to π."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    wx = 0.5 * (R[2, 1] - R[1, 2])
    wy = 0.5 * (R[0, 2] - R[2, 0])
    wz = 0.5 * (R[1, 0] - R[0, 1])
    s = np.sqrt(wx * wx + wy * wy + wz * wz)  # sin θ
    theta = np.arctan2(s, c)
    if c > -0.5:  # θ < 120°: from the skew part; θ / sin θ by its series near 0
        if theta < 1e-4:
            f = 1.0 + theta * theta / 6.0
        else:
            f = theta / s
        out[0], out[1], out[2] = f * wx, f * wy, f * wz
        return
    # near π: the axis from the symmetric part (1 − cos θ) a aᵀ, its sign from the skew part
    d = 1.0 - c
    ax = np.sqrt(max(0.0, (R[0, 0] - c) / d))
    ay = np.sqrt(max(0.0, (R[1, 1] - c) / d))
    az = np.sqrt(max(0.0, (R[2, 2] - c) / d))
    if ax >= ay and ax >= az:
        ay = 0.5 * (R[0, 1] + R[1, 0]) / (d * ax)
        az = 0.5 * (R[0, 2] + R[2, 0]) / (d * ax)
    elif ay >= az:
        ax = 0.5 * (R[0, 1] + R[1, 0]) / (d * ay)
        az = 0.5 * (R[1, 2] + R[2, 1]) / (d * ay)
    else:
        ax = 0.5 * (R[0, 2] + R[2, 0]) / (d * az)
        ay = 0.5 * (R[1, 2] + R[2, 1]) / (d * az)
    n = np.sqrt(ax * ax + ay * ay + az * az)
    if ax * wx + ay * wy + az * wz < 0.0:
        n = -n
    out[0], out[1], out[2] = theta * ax / n, theta * ay / n, theta * az / n


@njit(**_INLINE)
def pose_error(R_t, p_t, R, p, e) -> float:
    """``e = [p* − p; log(R* Rᵀ)]`` (world axes, the tip twist's coordinates); returns ``max |e|``."""
    Re = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            Re[a, b] = R_t[a, 0] * R[b, 0] + R_t[a, 1] * R[b, 1] + R_t[a, 2] * R[b, 2]
    w = np.empty(3)
    _log3(Re, w)
    big = 0.0
    for a in range(3):
        e[a] = p_t[a] - p[a]
        e[3 + a] = w[a]
        big = max(big, abs(e[a]), abs(w[a]))
    return big


@njit(**_INLINE)
def newton_step(J, e, q, max_step, q_new) -> bool:
    """``q_new = q + s``, ``J s = e``, ``s`` scaled to ``max |s| ≤ max_step``; False if ``J`` is singular."""
    n = J.shape[0]
    LU = np.empty((n, n))
    piv = np.empty(n, np.int64)
    if not lu_factor(J, LU, piv):
        return False
    s = np.empty(n)
    lu_solve(LU, piv, e, s)
    size = 0.0
    for i in range(n):
        size = max(size, abs(s[i]))
    scale = max_step / size if size > max_step else 1.0
    for i in range(n):
        q_new[i] = q[i] + (s[i] * scale if scale != 1.0 else s[i])
    return True


#: Phases of one arm's Newton iteration in :func:`newton_advance`.
IK_FIRST, IK_TRIAL, IK_DONE = 0, 1, 2


@njit(**_OPTS)
def newton_advance(R_t, p_t, R, p, J_c, it, settings, last) -> int:
    """Advance the Newton inverse kinematics of several arms by one evaluation each (in lockstep); ``it`` the
    iteration's state (:class:`NewtonIterate`: ``cand, q, J, err, phase, low``), ``settings`` its limits
    (:class:`NewtonSettings`: ``max_step, tolerance, round_off, min_sigma``).

    Arm i, unless ``phase[i]`` is ``IK_DONE``, has been evaluated at ``cand[i]``: its tip pose is
    ``(R[i], p[i])`` (views of Pinocchio's data) and its Jacobian ``J_c[i]``. The decisions are
    those of :func:`coopmanip.model.interface.newton_inverse_kinematics`: the first point
    (``IK_FIRST``, the seed) is accepted; a trial point is accepted unless the accepted error is
    already within ``tolerance`` and the trial does not improve it (the round-off floor: keep
    ``q[i]``); an accepted point within ``round_off`` ends the iteration, otherwise ``cand[i]``
    becomes the next Newton step from it. ``q``, ``J``, ``err`` hold each arm's accepted
    point, its Jacobian and ``max |e|``; with ``last`` (the last iteration) every arm ends.
    Returns 0 while some arm goes on, −1 if a Jacobian is singular, and when every arm has ended
    1, or 2 if an arm's error is not within ``tolerance`` or ``low[i]``: whether the smallest
    singular value of ``J[i]`` may be below ``min_sigma[i]`` (:func:`sigma_below`; ``False`` where
    ``min_sigma[i]`` is 0).
    """
    cand, q, J, err, phase, low = it
    max_step, tolerance, round_off, min_sigma = settings
    m = R_t.shape[0]
    e = np.empty(6)
    status = 1
    for i in range(m):
        if phase[i] == IK_DONE:
            continue
        err_c = pose_error(R_t[i], p_t[i], R[i], p[i], e)
        if phase[i] == IK_TRIAL and err[i] <= tolerance and not err_c < err[i]:
            phase[i] = IK_DONE
            continue
        for a in range(6):
            q[i, a] = cand[i, a]
            for b in range(6):
                J[i, a, b] = J_c[i, a, b]
        err[i] = err_c
        if err_c <= round_off or last:
            phase[i] = IK_DONE
            continue
        if not newton_step(J[i], e, q[i], max_step, cand[i]):
            return -1
        phase[i] = IK_TRIAL
        status = 0
    if status == 1:
        for i in range(m):
            low[i] = min_sigma[i] > 0.0 and sigma_below(J[i], min_sigma[i])
            if low[i] or not err[i] <= tolerance:
                status = 2
    return status


@njit(**_INLINE)
def _body_rate_matrix(x_o, dx_o, Eb, Ebd) -> None:
    """``E_b(φ)`` of ``ω_b = E_b φ̇`` (the angular velocity in the object's frame, roll-pitch-yaw ``φ``)
    and its time derivative ``Ė_b`` into ``Eb`` and ``Ebd``."""
    cr, sr, cp, sp = np.cos(x_o[3]), np.sin(x_o[3]), np.cos(x_o[4]), np.sin(x_o[4])
    dr, dp = dx_o[3], dx_o[4]
    Eb[0, 0], Eb[0, 1], Eb[0, 2] = 1.0, 0.0, -sp
    Eb[1, 0], Eb[1, 1], Eb[1, 2] = 0.0, cr, sr * cp
    Eb[2, 0], Eb[2, 1], Eb[2, 2] = 0.0, -sr, cr * cp
    Ebd[0, 0], Ebd[0, 1], Ebd[0, 2] = 0.0, 0.0, -cp * dp
    Ebd[1, 0], Ebd[1, 1], Ebd[1, 2] = 0.0, -sr * dr, cr * cp * dr - sr * sp * dp
    Ebd[2, 0], Ebd[2, 1], Ebd[2, 2] = 0.0, -cr * dr, -sr * cp * dr - cr * sp * dp


@njit(**_INLINE)
def _object_frame(x_o, dx_o, R, E, Ed, w) -> None:
    """``R(φ)``, ``E(φ)``, ``Ė``, ``ω = E φ̇`` (:mod:`coopmanip.model.objects`)."""
    rotation_rpy(x_o[3], x_o[4], x_o[5], R)
    cp, sp, cy, sy = np.cos(x_o[4]), np.sin(x_o[4]), np.cos(x_o[5]), np.sin(x_o[5])
    dp, dy = dx_o[4], dx_o[5]
    E[0, 0], E[0, 1], E[0, 2] = cy * cp, -sy, 0.0
    E[1, 0], E[1, 1], E[1, 2] = sy * cp, cy, 0.0
    E[2, 0], E[2, 1], E[2, 2] = -sp, 0.0, 1.0
    Ed[0, 0], Ed[0, 1], Ed[0, 2] = -sy * cp * dy - cy * sp * dp, -cy * dy, 0.0
    Ed[1, 0], Ed[1, 1], Ed[1, 2] = cy * cp * dy - sy * sp * dp, -sy * dy, 0.0
    Ed[2, 0], Ed[2, 1], Ed[2, 2] = -cp * dp, 0.0, 0.0
    for a in range(3):
        w[a] = E[a, 0] * dx_o[3] + E[a, 1] * dx_o[4] + E[a, 2] * dx_o[5]


@njit(**_INLINE)
def _cross(a, b, out) -> None:
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(**_INLINE)
def grasp_velocities(x_o, dx_o, r_body, v_grasp) -> None:
    """``v_grasp[i] = J_oi ẋ_o = [ṗ + ω × r_i; ω]``: the twist of grasp frame i (eq. 1)."""
    R, E, Ed, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    _object_frame(x_o, dx_o, R, E, Ed, w)
    r, wr = np.empty(3), np.empty(3)
    for i in range(r_body.shape[0]):
        for a in range(3):
            r[a] = R[a, 0] * r_body[i, 0] + R[a, 1] * r_body[i, 1] + R[a, 2] * r_body[i, 2]
        _cross(w, r, wr)
        for a in range(3):
            v_grasp[i, a] = dx_o[a] + wr[a]
            v_grasp[i, 3 + a] = w[a]


@njit(**_OPTS)
def joint_velocities(x_o, dx_o, r_body, J_tip, dq) -> bool:
    """``q̇_i = J_tip,i⁻¹ J_oi ẋ_o`` for every arm (eq. 1), into ``dq`` (m · 6); False if a ``J_tip,i`` is singular."""
    m = r_body.shape[0]
    v = np.empty((m, 6))
    grasp_velocities(x_o, dx_o, r_body, v)
    LU = np.empty((6, 6))
    piv = np.empty(6, np.int64)
    for i in range(m):
        if not lu_factor(J_tip[i], LU, piv):
            return False
        lu_solve(LU, piv, v[i], dq[6 * i: 6 * i + 6])
    return True


@njit(**_INLINE)
def _object_dynamics(x_o, dx_o, mass, inertia, gravity, M_o, f_o) -> None:
    """The object's ``M_o = blockdiag(m I, E_bᵀ I E_b)`` and ``f_o = −C_o ẋ_o − g_o = [m g; −E_bᵀ (I Ė_b φ̇ +
    ω_b × I ω_b)]`` added into ``M_o``, ``f_o`` (zero on entry)."""
    Eb, Ebd = np.empty((3, 3)), np.empty((3, 3))
    _body_rate_matrix(x_o, dx_o, Eb, Ebd)
    wb, ab, Iw, Ia, wIw = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for a in range(3):
        wb[a] = Eb[a, 0] * dx_o[3] + Eb[a, 1] * dx_o[4] + Eb[a, 2] * dx_o[5]
        ab[a] = Ebd[a, 0] * dx_o[3] + Ebd[a, 1] * dx_o[4] + Ebd[a, 2] * dx_o[5]
    for a in range(3):
        Iw[a] = inertia[a, 0] * wb[0] + inertia[a, 1] * wb[1] + inertia[a, 2] * wb[2]
        Ia[a] = inertia[a, 0] * ab[0] + inertia[a, 1] * ab[1] + inertia[a, 2] * ab[2]
    _cross(wb, Iw, wIw)
    IEb = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            IEb[a, b] = inertia[a, 0] * Eb[0, b] + inertia[a, 1] * Eb[1, b] + inertia[a, 2] * Eb[2, b]
    for a in range(3):
        M_o[a, a] = mass
        f_o[a] = mass * gravity[a]
        s = 0.0
        for k in range(3):
            s -= Eb[k, a] * (Ia[k] + wIw[k])
        f_o[3 + a] = s
        for b in range(3):
            M_o[3 + a, 3 + b] = Eb[0, a] * IEb[0, b] + Eb[1, a] * IEb[1, b] + Eb[2, a] * IEb[2, b]


@njit(**_INLINE)
def _grasp_jacobian(R, E, w, alpha, r_i, Jo, jdx) -> None:
    """Grasp ``i``'s ``J_oi = [[I, −[r]× E], [0, E]]`` into ``Jo`` and ``J̇_oi ẋ_o = [ω × (ω × r) + (Ė φ̇) × r;
    Ė φ̇]`` into ``jdx`` (``r = R r_i``; ``R, E, ω`` from :func:`_object_frame`, ``alpha = Ė φ̇``)."""
    r, wr, wwr, ar, rE = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3))
    for a in range(3):
        r[a] = R[a, 0] * r_i[0] + R[a, 1] * r_i[1] + R[a, 2] * r_i[2]
    for b in range(3):
        ex, ey, ez = E[0, b], E[1, b], E[2, b]
        rE[0, b] = -(r[1] * ez - r[2] * ey)
        rE[1, b] = -(r[2] * ex - r[0] * ez)
        rE[2, b] = -(r[0] * ey - r[1] * ex)
    for a in range(6):
        for b in range(6):
            Jo[a, b] = 0.0
    for a in range(3):
        Jo[a, a] = 1.0
        for b in range(3):
            Jo[a, 3 + b] = rE[a, b]
            Jo[3 + a, 3 + b] = E[a, b]
    _cross(w, r, wr)
    _cross(w, wr, wwr)
    _cross(alpha, r, ar)
    for a in range(3):
        jdx[a] = wwr[a] + ar[a]
        jdx[3 + a] = alpha[a]


@njit(**_OPTS)
def constrained_accelerations(x_o, dx_o, dq, arms, tau, friction, obj, out) -> bool:
    """The plant's constrained dynamics at one state (module docstring); False if a matrix is singular.

    Inputs per arm i (:class:`ArmEvaluation`, stacked, arm 1 first): ``J_tip[i]`` (6 × 6), ``M[i]``,
    ``bias[i] = C_i q̇_i + g_i``, ``tip_acc[i] = J̇_tip,i q̇_i``; ``tau`` the applied joint torques before
    friction (commanded + disturbance), ``friction`` (:class:`JointFriction`). The object (:class:`ObjectModel`):
    ``mass``, ``inertia`` (3 × 3 about the COM, object axes), grasp points ``r_body`` (m × 3, object frame),
    world ``gravity``. Outputs (:class:`ChainOutputs`): ``ddx_o``, ``ddq``, ``h`` (m × 6, wrench of
    end-effector i on the object at its grasp point, world axes), ``tau_f``, and ``B[i]``, ``c[i]``
    (``q̈_i = B_i ẍ_o + c_i``). ``M`` and ``bias`` are stacked arrays or tuples of per-arm arrays
    (views of each arm's Pinocchio data).
    """
    J_tip, M, bias, tip_acc = arms
    viscous, coulomb, coulomb_velocity = friction
    r_body, mass, inertia, gravity = obj
    ddx_o, ddq, h, tau_f, B, c = out
    m = r_body.shape[0]
    R, E, Ed, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    _object_frame(x_o, dx_o, R, E, Ed, w)
    Mbar = np.zeros((6, 6))
    rhs = np.zeros(6)
    _object_dynamics(x_o, dx_o, mass, inertia, gravity, Mbar, rhs)
    # arms: B_i = J_tip⁻¹ J_oi, c_i = J_tip⁻¹ (J̇_oi ẋ_o − J̇_tip q̇_i), f_i = τ_i + τ_f,i − b_i
    alpha = np.empty(3)  # Ė φ̇
    for a in range(3):
        alpha[a] = Ed[a, 0] * dx_o[3] + Ed[a, 1] * dx_o[4] + Ed[a, 2] * dx_o[5]
    LUs = np.empty((m, 6, 6))
    pivs = np.empty((m, 6), np.int64)
    f = np.empty((m, 6))
    Jo, jdx = np.empty((6, 6)), np.empty(6)
    col, MB, fMc = np.empty(6), np.empty((6, 6)), np.empty(6)
    for i in range(m):
        _grasp_jacobian(R, E, w, alpha, r_body[i], Jo, jdx)
        if not lu_factor(J_tip[i], LUs[i], pivs[i]):
            return False
        for a in range(6):
            col[a] = jdx[a] - tip_acc[i, a]
        lu_solve(LUs[i], pivs[i], col, c[i])
        for b in range(6):
            for a in range(6):
                col[a] = Jo[a, b]
            lu_solve(LUs[i], pivs[i], col, col)
            for a in range(6):
                B[i, a, b] = col[a]
        base = 6 * i
        M_i, bias_i = M[i], bias[i]
        for j in range(6):
            qd = dq[base + j]
            tf = -(viscous[base + j] * qd + coulomb[base + j] * np.tanh(qd / coulomb_velocity[i]))
            tau_f[base + j] = tf
            f[i, j] = tau[base + j] + tf - bias_i[j]
        # M̄ += B_iᵀ M_i B_i, rhs += B_iᵀ (f_i − M_i c_i)
        for a in range(6):
            s = f[i, a]
            for k in range(6):
                s -= M_i[a, k] * c[i, k]
            fMc[a] = s
            for b in range(6):
                t = 0.0
                for k in range(6):
                    t += M_i[a, k] * B[i, k, b]
                MB[a, b] = t
        for a in range(6):
            s = 0.0
            for k in range(6):
                s += B[i, k, a] * fMc[k]
            rhs[a] += s
            for b in range(a, 6):
                t = 0.0
                for k in range(6):
                    t += B[i, k, a] * MB[k, b]
                Mbar[a, b] += t
    for a in range(6):
        for b in range(a):
            Mbar[a, b] = Mbar[b, a]
    if not cholesky_solve(Mbar, rhs, ddx_o):
        return False
    # q̈_i = B_i ẍ_o + c_i; h_i = J_tip,i⁻ᵀ (f_i − M_i q̈_i)
    for i in range(m):
        base = 6 * i
        M_i = M[i]
        for a in range(6):
            s = c[i, a]
            for k in range(6):
                s += B[i, a, k] * ddx_o[k]
            ddq[base + a] = s
        for a in range(6):
            s = f[i, a]
            for k in range(6):
                s -= M_i[a, k] * ddq[base + k]
            col[a] = s
        lu_solve_transposed(LUs[i], pivs[i], col, h[i])
    return True


@njit(**_OPTS)
def rk4_stage(k, h, rk, base, grasps, cand, R_t, p_t) -> bool:
    """The object state of RK4 stage ``k`` (2, 3, 4; 5: the step's end) and the inverse kinematics' start.

    ``rk`` rows: ``x, v`` at the step's start, ``a1 … a4`` (the stages' ``ẍ_o``), then the stage's
    ``x_k, v_k`` (written here; ``x_2, x_3, x_4`` also kept in rows 8, 9, 10):
    ``x2 = x + h/2 v, v2 = v + h/2 a1``; ``x3 = x + h/2 v2,
    v3 = v + h/2 a2``; ``x4 = x + h v3, v4 = v + h a3``; the end ``x + h/6 (v + 2 v2 + 2 v3 + v4)``,
    ``v + h/6 (a1 + 2 a2 + 2 a3 + a4)`` (the expressions of :meth:`coopmanip.plant.Plant.step`,
    in the same order). The seed ``cand`` of the inverse kinematics is the prediction
    ``q_b + B_b (x_k − x_b) + s_b c_b`` from a base point ``base`` (:class:`StageBase`: ``x_b``, whose joints
    ``q_b`` and ``B_b`` (``q̇ = B ẋ_o``), ``c_b`` (``q̈ = B ẍ_o + c``) are known); ``R_t``, ``p_t`` are the grasp
    targets at ``x_k`` (``grasps``: :class:`GraspFrames`). Returns whether ``x_k`` and ``v_k`` are finite.
    """
    x_b, q_b, B_b, c_b, s_b = base
    r_body, R_grasp = grasps
    x, v, a1, a2, a3, a4, xk, vk = rk[0], rk[1], rk[2], rk[3], rk[4], rk[5], rk[6], rk[7]
    finite = True
    for j in range(6):
        if k == 2:
            xk[j] = x[j] + h / 2 * v[j]
            vk[j] = v[j] + h / 2 * a1[j]
        elif k == 3:
            v2 = v[j] + h / 2 * a1[j]
            xk[j] = x[j] + h / 2 * v2
            vk[j] = v[j] + h / 2 * a2[j]
        elif k == 4:
            v3 = v[j] + h / 2 * a2[j]
            xk[j] = x[j] + h * v3
            vk[j] = v[j] + h * a3[j]
        else:
            v2 = v[j] + h / 2 * a1[j]
            v3 = v[j] + h / 2 * a2[j]
            v4 = v[j] + h * a3[j]
            xk[j] = x[j] + h / 6 * (v[j] + 2 * v2 + 2 * v3 + v4)
            vk[j] = v[j] + h / 6 * (a1[j] + 2 * a2[j] + 2 * a3[j] + a4[j])
        finite = finite and np.isfinite(xk[j]) and np.isfinite(vk[j])
        if k <= 4:
            rk[6 + k, j] = xk[j]
    m = r_body.shape[0]
    for i in range(m):
        for a in range(6):
            s = q_b[6 * i + a]
            for b in range(6):
                s += B_b[i, a, b] * (xk[b] - x_b[b])
            cand[i, a] = s + s_b * c_b[i, a]
    grasp_targets(xk, r_body, R_grasp, R_t, p_t)
    return finite


# ---------------------------------------------------------------- the object from the encoders, wrenches at the COM,
# ---------------------------------------------------------------- the controller's reduced chain (eqs. 1, 7)


@njit(**_OPTS)
def object_from_tip(R_tip, p_tip, J_tip, dq, r_i, R_g, x_o, dx_o) -> bool:
    """The object state from one arm's tip (encoders): ``T_o = T_tip T_gi⁻¹`` and ``ẋ_o = J_oi⁻¹ J_tip q̇``.

    :meth:`coopmanip.model.objects.SpatialObject.pose_from_tip` and
    :func:`coopmanip.model.system.object_state`; roll and yaw in (−π, π], pitch in [−π/2, π/2].
    False if ``J_oi`` is singular (pitch ±90°).
    """
    Ro = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            Ro[a, b] = R_tip[a, 0] * R_g[b, 0] + R_tip[a, 1] * R_g[b, 1] + R_tip[a, 2] * R_g[b, 2]
    for a in range(3):
        x_o[a] = p_tip[a] - (Ro[a, 0] * r_i[0] + Ro[a, 1] * r_i[1] + Ro[a, 2] * r_i[2])
    x_o[3] = np.arctan2(Ro[2, 1], Ro[2, 2])
    x_o[4] = np.arctan2(-Ro[2, 0], np.hypot(Ro[0, 0], Ro[1, 0]))
    x_o[5] = np.arctan2(Ro[1, 0], Ro[0, 0])
    v = np.empty(6)
    for a in range(6):
        s = 0.0
        for k in range(J_tip.shape[1]):
            s += J_tip[a, k] * dq[k]
        v[a] = s
    # J_oi = [[I, −[r]× E], [0, E]] at x_o, r = R_o r_i
    R, E, Ed, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    _object_frame(x_o, v, R, E, Ed, w)  # (only R and E are used)
    r = np.empty(3)
    for a in range(3):
        r[a] = R[a, 0] * r_i[0] + R[a, 1] * r_i[1] + R[a, 2] * r_i[2]
    Jo = np.zeros((6, 6))
    for b in range(3):
        ex, ey, ez = E[0, b], E[1, b], E[2, b]
        Jo[0, 3 + b] = -(r[1] * ez - r[2] * ey)
        Jo[1, 3 + b] = -(r[2] * ex - r[0] * ez)
        Jo[2, 3 + b] = -(r[0] * ey - r[1] * ex)
    for a in range(3):
        Jo[a, a] = 1.0
        for b in range(3):
            Jo[3 + a, 3 + b] = E[a, b]
    LU, piv = np.empty((6, 6)), np.empty(6, np.int64)
    if not lu_factor(Jo, LU, piv):
        return False
    lu_solve(LU, piv, v, dx_o)
    return True


@njit(**_OPTS)
def object_wrenches(x_o, r_body, h, h_o) -> None:
    """``h_o,i = G_iᵀ h_i = [f_i; m_i + r_i × f_i]``: each end-effector wrench moved to the COM (SPEC §5)."""
    R = np.empty((3, 3))
    rotation_rpy(x_o[3], x_o[4], x_o[5], R)
    r, rf = np.empty(3), np.empty(3)
    for i in range(r_body.shape[0]):
        for a in range(3):
            r[a] = R[a, 0] * r_body[i, 0] + R[a, 1] * r_body[i, 1] + R[a, 2] * r_body[i, 2]
        _cross(r, h[i, :3], rf)
        for a in range(3):
            h_o[6 * i + a] = h[i, a]
            h_o[6 * i + 3 + a] = h[i, 3 + a] + rf[a]


@njit(**_OPTS)
def reduced_chain(x_o, dx_o, obj, arms, out) -> bool:
    """The reduced model (eq. 7) and what the controller's torques need, without the full matrices, of the
    object ``obj`` (:class:`ObjectModel`) held by ``arms`` (:class:`ArmBlocks`) into ``out``
    (:class:`ReducedBlocks`).

    With ``J_oi = G_i W = [[I, −[r_i]× E], [0, E]]``, ``J̇_oi = [[0, −[ω × r_i]× E − [r_i]× Ė], [0, Ė]]``
    (:meth:`coopmanip.model.objects.SpatialObject.grasp_jacobians`), ``B_i = J_tip,i⁻¹ J_oi`` and
    ``Ḃ_i = J_tip,i⁻¹ (J̇_oi − J̇_tip,i B_i)`` (:func:`coopmanip.model.system.chain_terms`):
    ``M̄ = M_o + Σ B_iᵀ M_i B_i``, ``C̄ = C_o + Σ B_iᵀ (M_i Ḃ_i + C_i B_i)``, ``ḡ = g_o + Σ B_iᵀ g_i``
    (:func:`coopmanip.model.system.reduced_dynamics`: ``BᵀMB``, ``BᵀMḂ + BᵀCB``, ``Bᵀg`` of the
    block-diagonal M, C); ``B[i]``, ``Bdot_dx[i] = Ḃ_i ẋ_o``, the object's ``M_o`` and
    ``bias_o = C_o ẋ_o + g_o``, ``W`` and ``D[i] = G_i⁻¹ J_tip,i`` (the blocks of ``D = J_oq⁻¹ J_tip``,
    eq. 13, :func:`coopmanip.forces.squeeze_matrix`; ``G_i⁻¹ = [[I, [r_i]×], [0, I]]``). ``W`` zero on entry.
    False if a tip Jacobian is singular.
    """
    r_body, mass, inertia, gravity = obj
    J_tip, Jdot_tip, tip_acc, M_arm, C_arm, g_arm = arms
    B, Bdot_dx, Mbar, Cbar, gbar, M_o, bias_o, W, D = out
    m = r_body.shape[0]
    R, E, Ed, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    _object_frame(x_o, dx_o, R, E, Ed, w)
    for a in range(3):
        W[a, a] = 1.0
        for b in range(3):
            W[3 + a, 3 + b] = E[a, b]
    Eb, Ebd = np.empty((3, 3)), np.empty((3, 3))
    _body_rate_matrix(x_o, dx_o, Eb, Ebd)
    Iw = np.empty(3)
    for a in range(3):
        s = 0.0
        for k in range(3):
            s += inertia[a, k] * (Eb[k, 0] * dx_o[3] + Eb[k, 1] * dx_o[4] + Eb[k, 2] * dx_o[5])
        Iw[a] = s
    IEb, IEbd, SEb = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            IEb[a, b] = inertia[a, 0] * Eb[0, b] + inertia[a, 1] * Eb[1, b] + inertia[a, 2] * Eb[2, b]
            IEbd[a, b] = inertia[a, 0] * Ebd[0, b] + inertia[a, 1] * Ebd[1, b] + inertia[a, 2] * Ebd[2, b]
    for b in range(3):
        SEb[0, b] = -Iw[2] * Eb[1, b] + Iw[1] * Eb[2, b]
        SEb[1, b] = Iw[2] * Eb[0, b] - Iw[0] * Eb[2, b]
        SEb[2, b] = -Iw[1] * Eb[0, b] + Iw[0] * Eb[1, b]
    C_o = np.zeros((6, 6))
    for a in range(6):
        for b in range(6):
            M_o[a, b] = 0.0
    for a in range(3):
        M_o[a, a] = mass
        for b in range(3):
            M_o[3 + a, 3 + b] = Eb[0, a] * IEb[0, b] + Eb[1, a] * IEb[1, b] + Eb[2, a] * IEb[2, b]
            C_o[3 + a, 3 + b] = (Eb[0, a] * (IEbd[0, b] - SEb[0, b]) + Eb[1, a] * (IEbd[1, b] - SEb[1, b])
                                 + Eb[2, a] * (IEbd[2, b] - SEb[2, b]))
    for a in range(6):
        s = -mass * gravity[a] if a < 3 else 0.0
        for b in range(6):
            s += C_o[a, b] * dx_o[b]
        bias_o[a] = s
        gbar[a] = -mass * gravity[a] if a < 3 else 0.0
        for b in range(6):
            Mbar[a, b] = M_o[a, b]
            Cbar[a, b] = C_o[a, b]
    alpha = np.empty(3)
    for a in range(3):
        alpha[a] = Ed[a, 0] * dx_o[3] + Ed[a, 1] * dx_o[4] + Ed[a, 2] * dx_o[5]
    LU, piv = np.empty((6, 6)), np.empty(6, np.int64)
    r, wr = np.empty(3), np.empty(3)
    Jo, dJo, col, Bd = np.empty((6, 6)), np.empty((6, 6)), np.empty(6), np.empty((6, 6))
    MB, MBd = np.empty((6, 6)), np.empty((6, 6))
    for i in range(m):
        for a in range(3):
            r[a] = R[a, 0] * r_body[i, 0] + R[a, 1] * r_body[i, 1] + R[a, 2] * r_body[i, 2]
        _cross(w, r, wr)
        for a in range(6):
            for b in range(6):
                Jo[a, b] = 0.0
                dJo[a, b] = 0.0
        for b in range(3):
            ex, ey, ez = E[0, b], E[1, b], E[2, b]
            fx, fy, fz = Ed[0, b], Ed[1, b], Ed[2, b]
            Jo[0, 3 + b] = -(r[1] * ez - r[2] * ey)
            Jo[1, 3 + b] = -(r[2] * ex - r[0] * ez)
            Jo[2, 3 + b] = -(r[0] * ey - r[1] * ex)
            dJo[0, 3 + b] = -(wr[1] * ez - wr[2] * ey) - (r[1] * fz - r[2] * fy)
            dJo[1, 3 + b] = -(wr[2] * ex - wr[0] * ez) - (r[2] * fx - r[0] * fz)
            dJo[2, 3 + b] = -(wr[0] * ey - wr[1] * ex) - (r[0] * fy - r[1] * fx)
        for a in range(3):
            Jo[a, a] = 1.0
            for b in range(3):
                Jo[3 + a, 3 + b] = E[a, b]
                dJo[3 + a, 3 + b] = Ed[a, b]
        for b in range(6):
            wx, wy, wz = J_tip[i, 3, b], J_tip[i, 4, b], J_tip[i, 5, b]
            D[i, 0, b] = J_tip[i, 0, b] + (r[1] * wz - r[2] * wy)
            D[i, 1, b] = J_tip[i, 1, b] + (r[2] * wx - r[0] * wz)
            D[i, 2, b] = J_tip[i, 2, b] + (r[0] * wy - r[1] * wx)
            D[i, 3, b], D[i, 4, b], D[i, 5, b] = wx, wy, wz
        if not lu_factor(J_tip[i], LU, piv):
            return False
        for b in range(6):
            for a in range(6):
                col[a] = Jo[a, b]
            lu_solve(LU, piv, col, col)
            for a in range(6):
                B[i, a, b] = col[a]
        for b in range(6):
            for a in range(6):
                s = dJo[a, b]
                for k in range(6):
                    s -= Jdot_tip[i, a, k] * B[i, k, b]
                col[a] = s
            lu_solve(LU, piv, col, col)
            for a in range(6):
                Bd[a, b] = col[a]
        for a in range(6):
            s = 0.0
            for k in range(6):
                s += Bd[a, k] * dx_o[k]
            Bdot_dx[i, a] = s
        for a in range(6):
            for b in range(6):
                s, t = 0.0, 0.0
                for k in range(6):
                    s += M_arm[i, a, k] * B[i, k, b]
                    t += M_arm[i, a, k] * Bd[k, b] + C_arm[i, a, k] * B[i, k, b]
                MB[a, b], MBd[a, b] = s, t
        for a in range(6):
            s = 0.0
            for k in range(6):
                s += B[i, k, a] * g_arm[i, k]
            gbar[a] += s
            for b in range(6):
                s, t = 0.0, 0.0
                for k in range(6):
                    s += B[i, k, a] * MB[k, b]
                    t += B[i, k, a] * MBd[k, b]
                Mbar[a, b] += s
                Cbar[a, b] += t
    return True

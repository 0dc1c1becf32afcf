"""Compiled plant of systems with redundant arms (:mod:`coopmanip.model.redundancy`): every RK4 substep of
one control period in one call, the arms on the compiled rigid-body kernels (:mod:`coopmanip.model.rigid_body`).

The same method as the numpy oracle :meth:`coopmanip.plant.Plant._step_redundant_reference`, which words this
kernel's refusals and is tied to it by ``tests/test_redundant.py``:

* the state is ``(x_o, q, ẋ_o, q̇)`` (the self-motion is part of it); each stage's accelerations solve eq. (4)
  with ``Φ θ̈ + Φ̇ θ̇ = 0`` by block elimination: per arm ``M_i q̈_i = f_i − J_iᵀ h_i`` (``f_i = τ_i + τ_f,i −
  C_i q̇_i − g_i``, ``J_i`` the tip Jacobian) and ``J_i q̈_i + J̇_i q̇_i = J_oi ẍ_o + J̇_oi ẋ_o`` give
  ``h_i = Λ_i (u_i − J_oi ẍ_o)`` with ``Λ_i = (J_i M_i⁻¹ J_iᵀ)⁻¹``, ``u_i = J_i M_i⁻¹ f_i + J̇_i q̇_i − J̇_oi ẋ_o``;
  the object's ``(M_o + Σ J_oiᵀ Λ_i J_oi) ẍ_o = f_o + Σ J_oiᵀ Λ_i u_i``; then ``q̈_i = M_i⁻¹ (f_i − J_iᵀ h_i)``;
* after each substep every arm's joints go back onto the loop closure at the integrated object pose (Newton's
  least-norm steps ``J⁺ e``, the tolerances and step limit of
  :func:`~coopmanip.model.interface.newton_inverse_kinematics`), and ``q̇_i ← q̇_i + J̄_i (J_oi ẋ_o − J_i q̇_i)``
  with the inertia-weighted ``J̄_i`` (its self-motion kept).

Arms may have different joint counts: each arm's arrays are its own (tuples), its joints a slice of the stack.
No library offers these closed-chain dynamics callable from compiled code; the arms' rigid-body terms are the
project's own kernels, tested against Pinocchio.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from coopmanip.model.chain_kernels import (
    ObjectModel,
    _grasp_jacobian,
    _object_dynamics,
    _object_frame,
    cholesky_solve,
    grasp_targets,
    pose_error,
)
from coopmanip.model.chain_pack import pack_arm
from coopmanip.model.interface import IK_MAX_ITERATIONS, IK_MAX_STEP, IK_ROUND_OFF, IK_TOLERANCE
from coopmanip.model.rigid_body import arm_terms, chain_work, mass_matrix, tip_jacobian

__all__ = ["RedundantModel", "RedundantWork", "redundant_model", "redundant_work", "redundant_period",
           "redundant_rate", "REDUNDANT_OK", "REDUNDANT_NOT_FINITE", "REDUNDANT_UNREACHED", "REDUNDANT_SINGULAR"]

#: :func:`redundant_period`'s status: done; the state not finite; a loop closure not reached (or an arm too near
#: a singularity); a matrix singular. The caller words a refusal through the numpy oracle.
REDUNDANT_OK, REDUNDANT_NOT_FINITE, REDUNDANT_UNREACHED, REDUNDANT_SINGULAR = 0, 1, 2, 3


class RedundantModel(NamedTuple):
    """A spatial system of URDF arms of any joint counts, as :func:`redundant_period` reads it (by keyword)."""

    chains: tuple  # m ChainArrays (coopmanip.model.chain_pack.pack_arm)
    start: np.ndarray  # (m + 1,) int64: arm i's joints are q[start[i]:start[i + 1]]
    obj: ObjectModel
    R_grasp: np.ndarray  # (m, 3, 3)
    viscous: np.ndarray  # (n_q,) friction −(viscous q̇ + coulomb tanh(q̇ / coulomb_velocity))
    coulomb: np.ndarray  # (n_q,)
    coulomb_velocity: np.ndarray  # (m,)
    min_sigma: np.ndarray  # (m,) each arm's ik_min_sigma


class RedundantWork(NamedTuple):
    """The scratch of :func:`redundant_period` (per-arm arrays in tuples); ``y`` the state on entry and return."""

    arms: tuple  # m ChainWork
    M: tuple  # m (n_i, n_i)
    bias: tuple  # m (n_i,) C q̇ + g
    g: tuple  # m (n_i,)
    J: tuple  # m (6, n_i)
    tip_acc: np.ndarray  # (m, 6) J̇ q̇
    h: np.ndarray  # (m, 6) the last rate's end-effector wrenches (on the object at the grasp, world axes)
    tau_f: np.ndarray  # (n_q,) and its friction torques
    y: np.ndarray  # (12 + 2 n_q,) [x_o, q, ẋ_o, q̇]
    k: np.ndarray  # (4, 12 + 2 n_q) the stages' rates
    z: np.ndarray  # (12 + 2 n_q,) a stage's point
    R_t: np.ndarray  # (m, 3, 3) grasp targets
    p_t: np.ndarray  # (m, 3)


def redundant_model(system) -> RedundantModel:
    """The :class:`RedundantModel` of a spatial system of URDF arms."""
    obj, arms = system.obj, system.arms
    return RedundantModel(
        chains=tuple(pack_arm(a) for a in arms),
        start=np.array([sl.start for sl in system.slices] + [system.n_q], dtype=np.int64),
        obj=ObjectModel(r_body=np.ascontiguousarray(obj.grasp_positions, dtype=float), mass=float(obj.mass),
                        inertia=np.ascontiguousarray(obj.inertia_tensor, dtype=float),
                        gravity=np.array(system.gravity, dtype=float)),
        R_grasp=np.ascontiguousarray(obj.grasp_rotations, dtype=float),
        viscous=np.array([v for a in arms for v in a.viscous], dtype=float),
        coulomb=np.array([c for a in arms for c in a.coulomb], dtype=float),
        coulomb_velocity=np.array([a.coulomb_velocity for a in arms], dtype=float),
        min_sigma=np.array([a.ik_min_sigma for a in arms], dtype=float),
    )


def redundant_work(system) -> RedundantWork:
    """A fresh :class:`RedundantWork` for ``system``."""
    m, size = system.m, 12 + 2 * system.n_q
    ns = [a.n for a in system.arms]
    return RedundantWork(
        arms=tuple(chain_work(n) for n in ns), M=tuple(np.zeros((n, n)) for n in ns),
        bias=tuple(np.zeros(n) for n in ns), g=tuple(np.zeros(n) for n in ns), J=tuple(np.zeros((6, n)) for n in ns),
        tip_acc=np.zeros((m, 6)), h=np.zeros((m, 6)), tau_f=np.zeros(system.n_q), y=np.zeros(size),
        k=np.zeros((4, size)), z=np.zeros(size),
        R_t=np.zeros((m, 3, 3)), p_t=np.zeros((m, 3)))


_OPTS = dict(cache=True, error_model="numpy")
_INLINE = dict(cache=True, error_model="numpy", inline="always")


@njit(**_INLINE)
def _product(A, B, out) -> None:
    """``out = A B``."""
    for a in range(A.shape[0]):
        for b in range(B.shape[1]):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[a, k] * B[k, b]
            out[a, b] = s


@njit(**_INLINE)
def _inverse_times_transpose(M, J, Y) -> bool:
    """``Y = M⁻¹ Jᵀ`` (n × 6), column by column (Cholesky); False if ``M`` is not positive definite."""
    col = np.empty(M.shape[0])
    for b in range(J.shape[0]):
        for j in range(M.shape[0]):
            col[j] = J[b, j]
        if not cholesky_solve(M, col, Y[:, b]):
            return False
    return True


@njit(**_OPTS)
def redundant_rate(model, work, z, tau, out) -> bool:
    """``out = [ẋ_o, q̇, ẍ_o, q̈]`` at the point ``z = [x_o, q, ẋ_o, q̇]`` under the applied ``tau`` (module
    docstring), the wrenches into ``work.h`` and the friction into ``work.tau_f``; False if a matrix is
    singular."""
    r_body, mass, inertia, gravity = model.obj
    m, n_q = r_body.shape[0], model.viscous.shape[0]
    x, v = z[0:6], z[6 + n_q: 12 + n_q]
    q, dq = z[6: 6 + n_q], z[12 + n_q:]
    R, E, Ed, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    _object_frame(x, v, R, E, Ed, w)
    A = np.zeros((6, 6))
    rhs = np.zeros(6)
    _object_dynamics(x, v, mass, inertia, gravity, A, rhs)
    alpha = np.empty(3)
    for a in range(3):
        alpha[a] = Ed[a, 0] * v[3] + Ed[a, 1] * v[4] + Ed[a, 2] * v[5]
    Jos, jdx = np.empty((m, 6, 6)), np.empty(6)
    Lams = np.empty((m, 6, 6))
    us = np.empty((m, 6))
    ddx = out[6 + n_q: 12 + n_q]
    for i in range(m):
        s0, s1 = model.start[i], model.start[i + 1]
        n = s1 - s0
        arm_terms(model.chains[i], q[s0:s1], dq[s0:s1], gravity, work.arms[i], work.M[i], work.bias[i], work.g[i],
                  work.J[i], work.tip_acc[i])
        M_i, J_i = work.M[i], work.J[i]
        f = np.empty(n)
        for j in range(n):
            qd = dq[s0 + j]
            work.tau_f[s0 + j] = -(model.viscous[s0 + j] * qd + model.coulomb[s0 + j] *
                                   np.tanh(qd / model.coulomb_velocity[i]))
            f[j] = tau[s0 + j] + work.tau_f[s0 + j] - work.bias[i][j]
        y_f, Yc = np.empty(n), np.empty((n, 6))
        if not (cholesky_solve(M_i, f, y_f) and _inverse_times_transpose(M_i, J_i, Yc)):
            return False
        Ainv = np.empty((6, 6))  # J M⁻¹ Jᵀ
        _product(J_i, Yc, Ainv)
        e6, c6 = np.zeros(6), np.empty(6)
        for b in range(6):
            e6[b] = 1.0
            if not cholesky_solve(Ainv, e6, c6):
                return False
            e6[b] = 0.0
            for a in range(6):
                Lams[i, a, b] = c6[a]
        Jo = Jos[i]
        _grasp_jacobian(R, E, w, alpha, r_body[i], Jo, jdx)
        u = us[i]
        for a in range(6):
            s = work.tip_acc[i, a] - jdx[a]
            for j in range(n):
                s += J_i[a, j] * y_f[j]
            u[a] = s
        # A += J_oᵀ Λ J_o, rhs += J_oᵀ Λ u
        LJ, Lu = np.empty((6, 6)), np.empty(6)
        for a in range(6):
            s = 0.0
            for k in range(6):
                s += Lams[i, a, k] * u[k]
            Lu[a] = s
            for b in range(6):
                t = 0.0
                for k in range(6):
                    t += Lams[i, a, k] * Jo[k, b]
                LJ[a, b] = t
        for a in range(6):
            s = 0.0
            for k in range(6):
                s += Jo[k, a] * Lu[k]
            rhs[a] += s
            for b in range(6):
                t = 0.0
                for k in range(6):
                    t += Jo[k, a] * LJ[k, b]
                A[a, b] += t
    for a in range(6):
        for b in range(a):
            A[a, b] = 0.5 * (A[a, b] + A[b, a])
            A[b, a] = A[a, b]
    if not cholesky_solve(A, rhs, ddx):
        return False
    for i in range(m):
        s0, s1 = model.start[i], model.start[i + 1]
        n = s1 - s0
        Jo = Jos[i]  # the grasp Jacobian of the first pass
        hv = np.empty(6)
        for a in range(6):
            s = us[i, a]
            for k in range(6):
                s -= Jo[a, k] * ddx[k]
            hv[a] = s
        hi = work.h[i]
        for a in range(6):
            s = 0.0
            for k in range(6):
                s += Lams[i, a, k] * hv[k]
            hi[a] = s
        f = np.empty(n)
        for j in range(n):
            s = tau[s0 + j] + work.tau_f[s0 + j] - work.bias[i][j]
            for a in range(6):
                s -= work.J[i][a, j] * hi[a]
            f[j] = s
        if not cholesky_solve(work.M[i], f, out[12 + n_q + s0: 12 + n_q + s1]):
            return False
    for a in range(6):
        out[a] = v[a]
    for j in range(n_q):
        out[6 + j] = dq[j]
    return True


@njit(**_OPTS)
def _close_loop(model, work, y) -> int:
    """Every arm's joints in ``y`` back onto the loop closure at its object pose (Newton, least-norm steps) and
    ``q̇`` onto the velocity constraint, its self-motion kept (module docstring)."""
    r_body = model.obj.r_body
    m, n_q = r_body.shape[0], model.viscous.shape[0]
    x, v = y[0:6], y[6 + n_q: 12 + n_q]
    grasp_targets(x, r_body, model.R_grasp, work.R_t, work.p_t)
    R, E, Ed, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    _object_frame(x, v, R, E, Ed, w)
    e, e_new, JJt, lam6 = np.empty(6), np.empty(6), np.empty((6, 6)), np.empty(6)
    for i in range(m):
        s0, s1 = model.start[i], model.start[i + 1]
        n = s1 - s0
        chain, aw, J = model.chains[i], work.arms[i], work.J[i]
        q = y[6 + s0: 6 + s1]
        tip_jacobian(chain, q, aw, J)
        err = pose_error(work.R_t[i], work.p_t[i], aw.tip_R, aw.tip_p, e)
        q_new = np.empty(n)
        for _ in range(IK_MAX_ITERATIONS):
            if err <= IK_ROUND_OFF:
                break
            _product(J, J.T, JJt)  # J Jᵀ λ = e, step = Jᵀ λ
            if not cholesky_solve(JJt, e, lam6):
                return REDUNDANT_SINGULAR
            size = 0.0
            for j in range(n):
                s = 0.0
                for a in range(6):
                    s += J[a, j] * lam6[a]
                q_new[j] = s
                size = max(size, abs(s))
            scale = IK_MAX_STEP / size if size > IK_MAX_STEP else 1.0
            for j in range(n):
                q_new[j] = q[j] + q_new[j] * scale
            tip_jacobian(chain, q_new, aw, J)
            err_new = pose_error(work.R_t[i], work.p_t[i], aw.tip_R, aw.tip_p, e_new)
            if err <= IK_TOLERANCE and not err_new < err:
                tip_jacobian(chain, q, aw, J)  # at the round-off floor: keep q (and its Jacobian)
                break
            for j in range(n):
                q[j] = q_new[j]
            for a in range(6):
                e[a] = e_new[a]
            err = err_new
        if not err <= IK_TOLERANCE:
            return REDUNDANT_UNREACHED
        _product(J, J.T, JJt)  # the smallest singular value of J against min_sigma: J Jᵀ − σ² I positive definite
        sig = model.min_sigma[i]
        if sig > 0.0:
            for a in range(6):
                JJt[a, a] -= sig * sig
            if not cholesky_solve(JJt, e, lam6):
                return REDUNDANT_UNREACHED
        # q̇ ← q̇ + J̄ (J_o ẋ_o − J q̇), J̄ = M⁻¹ Jᵀ (J M⁻¹ Jᵀ)⁻¹, M at the closed q
        mass_matrix(chain, q, aw, work.M[i])
        dq = y[12 + n_q + s0: 12 + n_q + s1]
        Jo, jdx = np.empty((6, 6)), np.empty(6)
        _grasp_jacobian(R, E, w, np.zeros(3), r_body[i], Jo, jdx)
        res = np.empty(6)
        for a in range(6):
            s = 0.0
            for b in range(6):
                s += Jo[a, b] * v[b]
            for j in range(n):
                s -= J[a, j] * dq[j]
            res[a] = s
        Yc = np.empty((n, 6))
        if not _inverse_times_transpose(work.M[i], J, Yc):
            return REDUNDANT_SINGULAR
        _product(J, Yc, JJt)
        if not cholesky_solve(JJt, res, lam6):
            return REDUNDANT_SINGULAR
        for j in range(n):
            s = 0.0
            for a in range(6):
                s += Yc[j, a] * lam6[a]
            dq[j] += s
    return REDUNDANT_OK


@njit(**_OPTS)
def redundant_period(model, work, tau, h) -> int:
    """``(tau.shape[0] − 1) // 2`` RK4 substeps of ``h`` from the state ``work.y`` (module docstring), into
    ``work.y``. ``tau`` (2N + 1, n_q): the applied torque (commanded + disturbance) at the stage times
    ``t + j h / 2``. Returns :data:`REDUNDANT_OK` or what stopped the period (the caller words it)."""
    y, k, z = work.y, work.k, work.z
    size = y.shape[0]
    for s in range(tau.shape[0] // 2):
        if not redundant_rate(model, work, y, tau[2 * s], k[0]):
            return REDUNDANT_SINGULAR
        for j in range(size):
            z[j] = y[j] + h / 2 * k[0, j]
        if not redundant_rate(model, work, z, tau[2 * s + 1], k[1]):
            return REDUNDANT_SINGULAR
        for j in range(size):
            z[j] = y[j] + h / 2 * k[1, j]
        if not redundant_rate(model, work, z, tau[2 * s + 1], k[2]):
            return REDUNDANT_SINGULAR
        for j in range(size):
            z[j] = y[j] + h * k[2, j]
        if not redundant_rate(model, work, z, tau[2 * s + 2], k[3]):
            return REDUNDANT_SINGULAR
        finite = True
        for j in range(size):
            y[j] = y[j] + h / 6 * (k[0, j] + 2 * k[1, j] + 2 * k[2, j] + k[3, j])
            finite = finite and np.isfinite(y[j])
        if not finite:
            return REDUNDANT_NOT_FINITE
        status = _close_loop(model, work, y)
        if status != REDUNDANT_OK:
            return status
    return REDUNDANT_OK

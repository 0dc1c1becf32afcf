"""Kinematics and dynamics of one serial arm, compiled (numba): FK, tip Jacobian, J̇q̇, M, bias, g, RNEA.

Why written here: no library offers rigid-body dynamics callable from numba-compiled
code. Pinocchio (the project's oracle, :mod:`coopmanip.model.urdf`) is C++ behind Python
bindings, as are RBDL, Drake and MuJoCo; a compiled closed loop cannot call them per step
without returning to Python. So the two classical algorithms are written out, short:

* the recursive Newton–Euler algorithm (RNEA; Featherstone, *Rigid Body Dynamics
  Algorithms*, 2008, Table 5.1; Lynch & Park, *Modern Robotics*, §8.3) for the inverse
  dynamics ``τ = M(q) q̈ + C(q, q̇) q̇ + g(q)``, the bias ``C q̇ + g`` (q̈ = 0) and, from
  its velocities and accelerations, the tip's ``J̇ q̇``;
* the composite-rigid-body algorithm (CRBA; Featherstone 2008, Table 6.2) for ``M(q)``,
  whose composite inertias also give ``g(q)`` (the gravity wrench of every subtree).

Conventions (Pinocchio's, so that the results compare entry by entry):

* Spatial vectors are 6-vectors, **linear part first**: a motion ``(v, ω)``, a force
  ``(f, n)``. Inside the recursions they are in world axes about the world origin
  (Featherstone's "absolute coordinates"): ``v`` is the velocity of the body point at
  the origin, ``n`` the moment about the origin. A body's inertia is then ``(m, h, J_o)``
  with ``h = m c`` (c the world COM) and ``J_o`` its rotational inertia about the origin,
  acting as ``f = m v − h × ω``, ``n = J_o ω + h × v``; inertias of bodies add.
* Joint i (i = 0 … n−1, root first) is a revolute (``REVOLUTE``) or prismatic
  (``PRISMATIC``) joint about the unit ``axis[i]`` of its own frame; its frame sits at
  ``placement`` (R, p) in its parent joint's frame at ``q_i = 0`` (joint 0: in the world,
  the arm's base folded in, as :class:`coopmanip.model.urdf.UrdfArm` does). Body i (the
  link moved by joint i, fixed links merged) has its mass, COM and rotational inertia
  about the COM in joint i's frame. An ``armature`` (rotor inertia) adds to ``M``'s
  diagonal and ``armature · q̈`` to τ, as in Pinocchio.
* The tip frame is fixed in body n−1 at ``tip_R, tip_p``. Its Jacobian is that of the
  twist ``(v, ω)`` of the tip frame's origin in world axes (Pinocchio's
  ``LOCAL_WORLD_ALIGNED``, :meth:`~coopmanip.model.urdf.UrdfArm.tip_jacobian`), and
  ``J̇ q̇`` is the tip origin's **classical** acceleration at ``q̈ = 0`` in the same axes
  (``getFrameClassicalAcceleration(…, LOCAL_WORLD_ALIGNED)``, as
  :meth:`~coopmanip.model.urdf.UrdfArm.terms`), gravity excluded: ``ẍ_tip = J q̈ + J̇ q̇``.
* ``gravity`` is the world's acceleration of gravity (3,), an argument of each call.

Every function writes its results into arrays it is given and allocates nothing (compiled
without numba's reference counting; each public kernel has its steps inlined, so that the
chain's and the work's arrays are not passed through a call per step): the scratch of one
evaluation is a :class:`ChainWork` (:func:`chain_work`), the model a
:class:`ChainArrays` (``coopmanip.model.chain_pack.pack_chain`` builds it from a
Pinocchio model). The ``*_lanes`` forms evaluate a batch of states ``(B, n)``, one after
the other, in one compiled call. A work value must not be used from two threads at once.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "REVOLUTE",
    "PRISMATIC",
    "ChainArrays",
    "ChainWork",
    "chain_work",
    "forward_kinematics",
    "tip_jacobian",
    "tip_acceleration_bias",
    "mass_matrix",
    "inverse_dynamics",
    "bias_torque",
    "gravity_torque",
    "arm_terms",
    "coriolis_matrix",
    "tip_jacobian_derivative",
    "controller_terms",
    "forward_kinematics_lanes",
    "inverse_dynamics_lanes",
    "arm_terms_lanes",
    "controller_terms_lanes",
]

REVOLUTE, PRISMATIC = 0, 1


class ChainArrays(NamedTuple):
    """One serial chain of n joints (module docstring), plain float64/int64 arrays. Build by keyword."""

    kind: np.ndarray  # (n,) int64: REVOLUTE or PRISMATIC
    axis: np.ndarray  # (n, 3) unit joint axis, joint frame
    placement_R: np.ndarray  # (n, 3, 3) joint frame in the parent joint's frame at q = 0 (joint 0: in the world)
    placement_p: np.ndarray  # (n, 3)
    mass: np.ndarray  # (n,) kg, body i
    com: np.ndarray  # (n, 3) m, body i's COM in joint i's frame
    inertia: np.ndarray  # (n, 3, 3) kg m², about the COM, joint i's axes
    armature: np.ndarray  # (n,) kg m² (or kg), rotor inertia on M's diagonal
    tip_R: np.ndarray  # (3, 3) tip frame in joint n−1's frame
    tip_p: np.ndarray  # (3,)


class ChainWork(NamedTuple):
    """The scratch of one evaluation; after any call, the joints' and the tip's world placements at its q."""

    R: np.ndarray  # (n, 3, 3) joint i's frame in the world
    p: np.ndarray  # (n, 3)
    tip_R: np.ndarray  # (3, 3) tip frame in the world
    tip_p: np.ndarray  # (3,)
    S: np.ndarray  # (n, 6) joint i's motion axis, world axes about the origin
    h: np.ndarray  # (n, 3) body i's first moment m c (world)
    J_o: np.ndarray  # (n, 3, 3) body i's rotational inertia about the world origin
    V: np.ndarray  # (n, 6) body velocities
    A: np.ndarray  # (n, 6) body accelerations (gravity excluded)
    F: np.ndarray  # (n, 6) subtree forces
    P: np.ndarray  # (n, 6) body momenta I_i V_i (world, about the origin)
    c_m: np.ndarray  # (n,) composite inertia of bodies i … n−1: mass
    c_h: np.ndarray  # (n, 3) first moment
    c_J: np.ndarray  # (n, 3, 3) rotational inertia about the origin
    X: np.ndarray  # (3, 3) scratch rotation
    zero: np.ndarray  # (n,) zeros (q̈ = 0), never written


def chain_work(n: int) -> ChainWork:
    """A fresh :class:`ChainWork` for a chain of ``n`` joints."""
    return ChainWork(R=np.zeros((n, 3, 3)), p=np.zeros((n, 3)), tip_R=np.zeros((3, 3)), tip_p=np.zeros(3),
                     S=np.zeros((n, 6)), h=np.zeros((n, 3)), J_o=np.zeros((n, 3, 3)), V=np.zeros((n, 6)),
                     A=np.zeros((n, 6)), F=np.zeros((n, 6)), P=np.zeros((n, 6)), c_m=np.zeros(n),
                     c_h=np.zeros((n, 3)), c_J=np.zeros((n, 3, 3)), X=np.zeros((3, 3)), zero=np.zeros(n))


_kernel = njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
_inline = njit(cache=True, nogil=True, _nrt=False, inline="always", error_model="numpy")


@_inline
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@_inline
def _inertia_times(m, h, J, v0, v1, v2, w0, w1, w2):
    """The force ``(f, n)`` of inertia ``(m, h, J)`` (world, about the origin) on motion ``(v, ω)``."""
    a0, a1, a2 = _cross(h[0], h[1], h[2], w0, w1, w2)
    b0, b1, b2 = _cross(h[0], h[1], h[2], v0, v1, v2)
    return (m * v0 - a0, m * v1 - a1, m * v2 - a2,
            J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2 + b0,
            J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2 + b1,
            J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2 + b2)


@_inline
def _placements(chain, q, work):
    """World placements of every joint frame (``work.R``, ``work.p``) and of the tip frame
    (``work.tip_R``, ``work.tip_p``) at ``q``; also the joints' motion axes ``work.S`` (world, about
    the origin: ``(p_i × a_i, a_i)`` revolute, ``(a_i, 0)`` prismatic, ``a_i`` the axis in world axes).

    ``ᵒM_i = ᵒM_{i−1} · placement_i · M_J(q_i)``, ``M_J`` the rotation ``c I + s [a]× + (1 − c) a aᵀ``
    about the axis (revolute) or the translation ``a q_i`` (prismatic).
    """
    n = q.shape[0]
    R, p, S = work.R, work.p, work.S
    # the parent's world placement, carried in registers (the world for joint 0)
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    o0, o1, o2 = 0.0, 0.0, 0.0
    for i in range(n):
        a0, a1, a2 = chain.axis[i, 0], chain.axis[i, 1], chain.axis[i, 2]
        P, t = chain.placement_R[i], chain.placement_p[i]
        # the parent's world rotation times the placement: G = B P, and the joint origin o + B t
        g00 = b00 * P[0, 0] + b01 * P[1, 0] + b02 * P[2, 0]
        g01 = b00 * P[0, 1] + b01 * P[1, 1] + b02 * P[2, 1]
        g02 = b00 * P[0, 2] + b01 * P[1, 2] + b02 * P[2, 2]
        g10 = b10 * P[0, 0] + b11 * P[1, 0] + b12 * P[2, 0]
        g11 = b10 * P[0, 1] + b11 * P[1, 1] + b12 * P[2, 1]
        g12 = b10 * P[0, 2] + b11 * P[1, 2] + b12 * P[2, 2]
        g20 = b20 * P[0, 0] + b21 * P[1, 0] + b22 * P[2, 0]
        g21 = b20 * P[0, 1] + b21 * P[1, 1] + b22 * P[2, 1]
        g22 = b20 * P[0, 2] + b21 * P[1, 2] + b22 * P[2, 2]
        o0 += b00 * t[0] + b01 * t[1] + b02 * t[2]
        o1 += b10 * t[0] + b11 * t[1] + b12 * t[2]
        o2 += b20 * t[0] + b21 * t[1] + b22 * t[2]
        # the axis in world axes (the joint's own motion leaves it unchanged)
        w0 = g00 * a0 + g01 * a1 + g02 * a2
        w1 = g10 * a0 + g11 * a1 + g12 * a2
        w2 = g20 * a0 + g21 * a1 + g22 * a2
        if chain.kind[i] == REVOLUTE:
            c, s = np.cos(q[i]), np.sin(q[i])
            u = 1.0 - c
            r00, r01, r02 = c + u * a0 * a0, u * a0 * a1 - s * a2, u * a0 * a2 + s * a1
            r10, r11, r12 = u * a1 * a0 + s * a2, c + u * a1 * a1, u * a1 * a2 - s * a0
            r20, r21, r22 = u * a2 * a0 - s * a1, u * a2 * a1 + s * a0, c + u * a2 * a2
            b00 = g00 * r00 + g01 * r10 + g02 * r20
            b01 = g00 * r01 + g01 * r11 + g02 * r21
            b02 = g00 * r02 + g01 * r12 + g02 * r22
            b10 = g10 * r00 + g11 * r10 + g12 * r20
            b11 = g10 * r01 + g11 * r11 + g12 * r21
            b12 = g10 * r02 + g11 * r12 + g12 * r22
            b20 = g20 * r00 + g21 * r10 + g22 * r20
            b21 = g20 * r01 + g21 * r11 + g22 * r21
            b22 = g20 * r02 + g21 * r12 + g22 * r22
            v0, v1, v2 = _cross(o0, o1, o2, w0, w1, w2)
            S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5] = v0, v1, v2, w0, w1, w2
        else:
            b00, b01, b02, b10, b11, b12, b20, b21, b22 = g00, g01, g02, g10, g11, g12, g20, g21, g22
            o0 += w0 * q[i]
            o1 += w1 * q[i]
            o2 += w2 * q[i]
            S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5] = w0, w1, w2, 0.0, 0.0, 0.0
        R[i, 0, 0], R[i, 0, 1], R[i, 0, 2] = b00, b01, b02
        R[i, 1, 0], R[i, 1, 1], R[i, 1, 2] = b10, b11, b12
        R[i, 2, 0], R[i, 2, 1], R[i, 2, 2] = b20, b21, b22
        p[i, 0], p[i, 1], p[i, 2] = o0, o1, o2
    last, T, e = n - 1, chain.tip_R, chain.tip_p
    for r in range(3):
        for k in range(3):
            work.tip_R[r, k] = R[last, r, 0] * T[0, k] + R[last, r, 1] * T[1, k] + R[last, r, 2] * T[2, k]
        work.tip_p[r] = p[last, r] + R[last, r, 0] * e[0] + R[last, r, 1] * e[1] + R[last, r, 2] * e[2]


@_kernel
def forward_kinematics(chain, q, work):
    """World placements of every joint frame (``work.R``, ``work.p``) and of the tip frame
    (``work.tip_R``, ``work.tip_p``) at ``q``, and the joints' motion axes ``work.S`` (:func:`_placements`)."""
    _placements(chain, q, work)


@_inline
def _jacobian(work, J):
    """The tip Jacobian from the motion axes: column j = ``(S_v + S_ω × p_tip, S_ω)``."""
    S, x = work.S, work.tip_p
    for j in range(S.shape[0]):
        c0, c1, c2 = _cross(S[j, 3], S[j, 4], S[j, 5], x[0], x[1], x[2])
        J[0, j], J[1, j], J[2, j] = S[j, 0] + c0, S[j, 1] + c1, S[j, 2] + c2
        J[3, j], J[4, j], J[5, j] = S[j, 3], S[j, 4], S[j, 5]


@_kernel
def tip_jacobian(chain, q, work, J):
    """``J`` (6, n): the tip twist's Jacobian, linear part first, world axes at the tip (LOCAL_WORLD_ALIGNED)."""
    _placements(chain, q, work)
    _jacobian(work, J)


@_inline
def _world_inertias(chain, work):
    """Each body's inertia in world axes about the origin: ``h = m c``, ``J_o = R Ī Rᵀ + m(|c|² 1 − c cᵀ)``."""
    R, p = work.R, work.p
    for i in range(chain.mass.shape[0]):
        m, com, I = chain.mass[i], chain.com[i], chain.inertia[i]
        c0 = p[i, 0] + R[i, 0, 0] * com[0] + R[i, 0, 1] * com[1] + R[i, 0, 2] * com[2]
        c1 = p[i, 1] + R[i, 1, 0] * com[0] + R[i, 1, 1] * com[1] + R[i, 1, 2] * com[2]
        c2 = p[i, 2] + R[i, 2, 0] * com[0] + R[i, 2, 1] * com[1] + R[i, 2, 2] * com[2]
        work.h[i, 0], work.h[i, 1], work.h[i, 2] = m * c0, m * c1, m * c2
        cc = c0 * c0 + c1 * c1 + c2 * c2
        X = work.X  # R Ī
        for r in range(3):
            for k in range(3):
                X[r, k] = R[i, r, 0] * I[0, k] + R[i, r, 1] * I[1, k] + R[i, r, 2] * I[2, k]
        c = (c0, c1, c2)
        for r in range(3):
            for k in range(3):
                shift = m * ((cc if r == k else 0.0) - c[r] * c[k])
                work.J_o[i, r, k] = X[r, 0] * R[i, k, 0] + X[r, 1] * R[i, k, 1] + X[r, 2] * R[i, k, 2] + shift


@_inline
def _composite(chain, work):
    """Composite inertias ``I^c_i = Σ_{k ≥ i} I_k`` (CRBA's backward pass on a serial chain)."""
    n = chain.mass.shape[0]
    for i in range(n - 1, -1, -1):
        work.c_m[i] = chain.mass[i]
        for r in range(3):
            work.c_h[i, r] = work.h[i, r]
            for k in range(3):
                work.c_J[i, r, k] = work.J_o[i, r, k]
        if i < n - 1:
            work.c_m[i] += work.c_m[i + 1]
            for r in range(3):
                work.c_h[i, r] += work.c_h[i + 1, r]
                for k in range(3):
                    work.c_J[i, r, k] += work.c_J[i + 1, r, k]


@_inline
def _mass_matrix(chain, work, M):
    """CRBA after the composite inertias: ``M_ij = S_iᵀ I^c_j S_j`` (i ≤ j), plus the armature."""
    S = work.S
    n = S.shape[0]
    for j in range(n):
        f0, f1, f2, n0, n1, n2 = _inertia_times(work.c_m[j], work.c_h[j], work.c_J[j],
                                                S[j, 0], S[j, 1], S[j, 2], S[j, 3], S[j, 4], S[j, 5])
        for i in range(j + 1):
            M[i, j] = S[i, 0] * f0 + S[i, 1] * f1 + S[i, 2] * f2 + S[i, 3] * n0 + S[i, 4] * n1 + S[i, 5] * n2
            M[j, i] = M[i, j]
        M[j, j] += chain.armature[j]


@_inline
def _gravity(work, gravity, g):
    """``g_i = S_iᵀ I^c_i (0 − a_g)``: each joint holds the gravity wrench of the bodies beyond it."""
    S = work.S
    for i in range(S.shape[0]):
        f0, f1, f2, n0, n1, n2 = _inertia_times(work.c_m[i], work.c_h[i], work.c_J[i],
                                                -gravity[0], -gravity[1], -gravity[2], 0.0, 0.0, 0.0)
        g[i] = S[i, 0] * f0 + S[i, 1] * f1 + S[i, 2] * f2 + S[i, 3] * n0 + S[i, 4] * n1 + S[i, 5] * n2


@_inline
def _motion(dq, ddq, work):
    """RNEA's forward pass: ``V_i = V_{i−1} + S_i q̇_i``, ``A_i = A_{i−1} + S_i q̈_i + V_i × S_i q̇_i``."""
    S, V, A = work.S, work.V, work.A
    for i in range(dq.shape[0]):
        u0, u1, u2 = S[i, 0] * dq[i], S[i, 1] * dq[i], S[i, 2] * dq[i]
        w0, w1, w2 = S[i, 3] * dq[i], S[i, 4] * dq[i], S[i, 5] * dq[i]
        for k in range(6):
            V[i, k] = S[i, k] * dq[i] + (V[i - 1, k] if i > 0 else 0.0)
            A[i, k] = S[i, k] * ddq[i] + (A[i - 1, k] if i > 0 else 0.0)
        # motion cross product (v, ω) × (u, w) = (ω × u + v × w, ω × w)
        a0, a1, a2 = _cross(V[i, 3], V[i, 4], V[i, 5], u0, u1, u2)
        b0, b1, b2 = _cross(V[i, 0], V[i, 1], V[i, 2], w0, w1, w2)
        c0, c1, c2 = _cross(V[i, 3], V[i, 4], V[i, 5], w0, w1, w2)
        A[i, 0] += a0 + b0
        A[i, 1] += a1 + b1
        A[i, 2] += a2 + b2
        A[i, 3] += c0
        A[i, 4] += c1
        A[i, 5] += c2


@_inline
def _torques(chain, ddq, gravity, work, tau):
    """RNEA's backward pass: ``f_i = I_i (A_i − a_g) + V_i ×* I_i V_i``, ``F_i = f_i + F_{i+1}``,
    ``τ_i = S_iᵀ F_i + armature_i q̈_i`` (``a_g = (gravity, 0)``)."""
    S, V, A, F = work.S, work.V, work.A, work.F
    n = ddq.shape[0]
    for i in range(n - 1, -1, -1):
        m, h, J = chain.mass[i], work.h[i], work.J_o[i]
        f0, f1, f2, n0, n1, n2 = _inertia_times(m, h, J, A[i, 0] - gravity[0], A[i, 1] - gravity[1],
                                                A[i, 2] - gravity[2], A[i, 3], A[i, 4], A[i, 5])
        p0, p1, p2, l0, l1, l2 = _inertia_times(m, h, J, V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5])
        # force cross product (v, ω) ×* (p, l) = (ω × p, ω × l + v × p)
        a0, a1, a2 = _cross(V[i, 3], V[i, 4], V[i, 5], p0, p1, p2)
        b0, b1, b2 = _cross(V[i, 3], V[i, 4], V[i, 5], l0, l1, l2)
        d0, d1, d2 = _cross(V[i, 0], V[i, 1], V[i, 2], p0, p1, p2)
        F[i, 0], F[i, 1], F[i, 2] = f0 + a0, f1 + a1, f2 + a2
        F[i, 3], F[i, 4], F[i, 5] = n0 + b0 + d0, n1 + b1 + d1, n2 + b2 + d2
        if i < n - 1:
            for k in range(6):
                F[i, k] += F[i + 1, k]
        tau[i] = (S[i, 0] * F[i, 0] + S[i, 1] * F[i, 1] + S[i, 2] * F[i, 2] + S[i, 3] * F[i, 3]
                  + S[i, 4] * F[i, 4] + S[i, 5] * F[i, 5] + chain.armature[i] * ddq[i])


@_inline
def _tip_bias(work, out):
    """The tip origin's classical acceleration from the last body's ``V``, ``A`` (q̈ = 0): with
    ``v_x = v + ω × x``, ``a_x = a + α × x`` at the tip ``x``, ``ẍ = a_x + ω × v_x``, angular ``α``."""
    n = work.V.shape[0] - 1
    V, A, x = work.V[n], work.A[n], work.tip_p
    e0, e1, e2 = _cross(V[3], V[4], V[5], x[0], x[1], x[2])
    v0, v1, v2 = V[0] + e0, V[1] + e1, V[2] + e2
    k0, k1, k2 = _cross(A[3], A[4], A[5], x[0], x[1], x[2])
    c0, c1, c2 = _cross(V[3], V[4], V[5], v0, v1, v2)
    out[0], out[1], out[2] = A[0] + k0 + c0, A[1] + k1 + c1, A[2] + k2 + c2
    out[3], out[4], out[5] = A[3], A[4], A[5]


@_kernel
def tip_acceleration_bias(chain, q, dq, work, out):
    """``out`` (6,): ``J̇ q̇``, the tip origin's classical acceleration at ``q̈ = 0``, world axes, linear first."""
    _placements(chain, q, work)
    _motion(dq, work.zero, work)
    _tip_bias(work, out)


@_kernel
def mass_matrix(chain, q, work, M):
    """``M`` (n, n): the joint-space inertia matrix (CRBA)."""
    _placements(chain, q, work)
    _world_inertias(chain, work)
    _composite(chain, work)
    _mass_matrix(chain, work, M)


@_kernel
def inverse_dynamics(chain, q, dq, ddq, gravity, work, tau):
    """``tau`` (n,): ``M(q) q̈ + C(q, q̇) q̇ + g(q)`` (RNEA)."""
    _placements(chain, q, work)
    _world_inertias(chain, work)
    _motion(dq, ddq, work)
    _torques(chain, ddq, gravity, work, tau)


@_kernel
def bias_torque(chain, q, dq, gravity, work, bias):
    """``bias`` (n,): ``C(q, q̇) q̇ + g(q)``, the RNEA at ``q̈ = 0`` (Pinocchio's nonlinear effects)."""
    inverse_dynamics(chain, q, dq, work.zero, gravity, work, bias)


@_kernel
def gravity_torque(chain, q, gravity, work, g):
    """``g`` (n,): the generalised gravity ``g(q)`` (the RNEA at ``q̇ = q̈ = 0``), from the composite inertias."""
    _placements(chain, q, work)
    _world_inertias(chain, work)
    _composite(chain, work)
    _gravity(work, gravity, g)


@_kernel
def arm_terms(chain, q, dq, gravity, work, M, bias, g, J, Jdot_qdot):
    """Everything the cooperative model needs of one arm, on one forward kinematics: ``M`` (n, n),
    ``bias = C q̇ + g`` (n,), ``g`` (n,), the tip Jacobian ``J`` (6, n) and ``J̇ q̇`` (6,)."""
    _placements(chain, q, work)
    _jacobian(work, J)
    _world_inertias(chain, work)
    _composite(chain, work)
    _mass_matrix(chain, work, M)
    _gravity(work, gravity, g)
    _motion(dq, work.zero, work)
    _torques(chain, work.zero, gravity, work, bias)
    _tip_bias(work, Jdot_qdot)


@_inline
def _coriolis(chain, work, C):
    """``C`` (n, n): the Christoffel-consistent Coriolis matrix ``C(q, q̇)`` (Pinocchio's
    ``computeCoriolisMatrix``), from the velocities ``work.V`` (after :func:`_motion`).

    The identity: ``b(u) = C(q, u) u``, the RNEA at ``q̈ = 0`` without gravity, is a quadratic form in
    ``u``, and the Christoffel ``C`` is symmetric in its two velocities, ``C(q, u) w = C(q, w) u``; so
    column j is the polarisation ``C(q, q̇) e_j = b(q̇, e_j) = ¼ [b(q̇ + e_j) − b(q̇ − e_j)]`` of the
    RNEA's bilinear form. That form, written out (``V_i = Σ_{k≤i} S_k q̇_k``, ``A_i(u) = Σ_{l≤k≤i} S_l u_l
    × S_k u_k``, ``f_i(u) = I_i A_i + V_i ×* I_i V_i``) at ``w = e_j``, where ``V_i(e_j) = S_j`` for i ≥ j and
    0 before: for the bodies i ≥ j the acceleration ``a_i = (V_{j−1} − ½ V_i) × S_j``, the force
    ``f_i = I_i a_i + ½ (V_i ×* I_i S_j + S_j ×* I_i V_i)``, and ``C_ij = S_iᵀ Σ_{k ≥ max(i, j)} f_k``.
    One backward sweep per column, no difference taken: O(n²), round-off as the RNEA's. The body
    momenta ``I_i V_i`` go to ``work.P``.
    """
    S, V, P = work.S, work.V, work.P
    n = S.shape[0]
    for i in range(n):
        P[i, 0], P[i, 1], P[i, 2], P[i, 3], P[i, 4], P[i, 5] = _inertia_times(
            chain.mass[i], work.h[i], work.J_o[i], V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5])
    for j in range(n):
        s0, s1, s2, s3, s4, s5 = S[j, 0], S[j, 1], S[j, 2], S[j, 3], S[j, 4], S[j, 5]
        u0, u1, u2, u3, u4, u5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0  # V_{j−1}
        if j > 0:
            u0, u1, u2, u3, u4, u5 = V[j - 1, 0], V[j - 1, 1], V[j - 1, 2], V[j - 1, 3], V[j - 1, 4], V[j - 1, 5]
        F0, F1, F2, F3, F4, F5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0  # Σ_{k ≥ i} f_k
        for i in range(n - 1, j - 1, -1):
            m, h, Jo = chain.mass[i], work.h[i], work.J_o[i]
            v0, v1, v2, w0, w1, w2 = V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5]
            d0, d1, d2 = u0 - 0.5 * v0, u1 - 0.5 * v1, u2 - 0.5 * v2
            d3, d4, d5 = u3 - 0.5 * w0, u4 - 0.5 * w1, u5 - 0.5 * w2
            # a = d × S_j (motion cross product, as in _motion)
            x0, x1, x2 = _cross(d3, d4, d5, s0, s1, s2)
            y0, y1, y2 = _cross(d0, d1, d2, s3, s4, s5)
            z0, z1, z2 = _cross(d3, d4, d5, s3, s4, s5)
            f0, f1, f2, n0, n1, n2 = _inertia_times(m, h, Jo, x0 + y0, x1 + y1, x2 + y2, z0, z1, z2)
            # V_i ×* (I_i S_j) and S_j ×* P_i (force cross product, as in _torques)
            k0, k1, k2, l0, l1, l2 = _inertia_times(m, h, Jo, s0, s1, s2, s3, s4, s5)
            a0, a1, a2 = _cross(w0, w1, w2, k0, k1, k2)
            b0, b1, b2 = _cross(w0, w1, w2, l0, l1, l2)
            c0, c1, c2 = _cross(v0, v1, v2, k0, k1, k2)
            e0, e1, e2 = _cross(s3, s4, s5, P[i, 0], P[i, 1], P[i, 2])
            g0, g1, g2 = _cross(s3, s4, s5, P[i, 3], P[i, 4], P[i, 5])
            t0, t1, t2 = _cross(s0, s1, s2, P[i, 0], P[i, 1], P[i, 2])
            F0 += f0 + 0.5 * (a0 + e0)
            F1 += f1 + 0.5 * (a1 + e1)
            F2 += f2 + 0.5 * (a2 + e2)
            F3 += n0 + 0.5 * (b0 + c0 + g0 + t0)
            F4 += n1 + 0.5 * (b1 + c1 + g1 + t1)
            F5 += n2 + 0.5 * (b2 + c2 + g2 + t2)
            C[i, j] = S[i, 0] * F0 + S[i, 1] * F1 + S[i, 2] * F2 + S[i, 3] * F3 + S[i, 4] * F4 + S[i, 5] * F5
        for i in range(j):
            C[i, j] = S[i, 0] * F0 + S[i, 1] * F1 + S[i, 2] * F2 + S[i, 3] * F3 + S[i, 4] * F4 + S[i, 5] * F5


@_inline
def _jacobian_derivative(work, Jdot):
    """``J̇`` (6, n), the time derivative of :func:`_jacobian`'s tip Jacobian, from ``work.V`` (after
    :func:`_motion`): a body-fixed axis in world coordinates moves as ``Ṡ_j = V_j × S_j`` (motion cross
    product) and the tip point as ``ẋ = v_N + ω_N × x`` (N the last body), so the column
    ``(S_v + S_ω × x, S_ω)`` has the derivative ``(Ṡ_v + Ṡ_ω × x + S_ω × ẋ, Ṡ_ω)``. For a revolute joint
    (axis z_j through p_j) that is ``[(ω_j × z_j) × (x − p_j) + z_j × (ẋ − ṗ_j); ω_j × z_j]``, for a
    prismatic one ``[ω_j × z_j; 0]``: Pinocchio's ``getFrameJacobianTimeVariation(LOCAL_WORLD_ALIGNED)``.
    """
    S, V, x = work.S, work.V, work.tip_p
    N = S.shape[0] - 1
    e0, e1, e2 = _cross(V[N, 3], V[N, 4], V[N, 5], x[0], x[1], x[2])
    r0, r1, r2 = V[N, 0] + e0, V[N, 1] + e1, V[N, 2] + e2  # ẋ
    for j in range(N + 1):
        a0, a1, a2 = _cross(V[j, 3], V[j, 4], V[j, 5], S[j, 0], S[j, 1], S[j, 2])
        b0, b1, b2 = _cross(V[j, 0], V[j, 1], V[j, 2], S[j, 3], S[j, 4], S[j, 5])
        w0, w1, w2 = _cross(V[j, 3], V[j, 4], V[j, 5], S[j, 3], S[j, 4], S[j, 5])  # Ṡ_ω
        c0, c1, c2 = _cross(w0, w1, w2, x[0], x[1], x[2])
        d0, d1, d2 = _cross(S[j, 3], S[j, 4], S[j, 5], r0, r1, r2)
        Jdot[0, j], Jdot[1, j], Jdot[2, j] = a0 + b0 + c0 + d0, a1 + b1 + c1 + d1, a2 + b2 + c2 + d2
        Jdot[3, j], Jdot[4, j], Jdot[5, j] = w0, w1, w2


@_kernel
def coriolis_matrix(chain, q, dq, work, C):
    """``C`` (n, n): the Christoffel-consistent Coriolis matrix ``C(q, q̇)``, ``C q̇`` the RNEA's velocity
    terms and ``Ṁ − 2C`` skew (:func:`_coriolis`: column j is ``¼ [b(q̇ + e_j) − b(q̇ − e_j)]``)."""
    _placements(chain, q, work)
    _world_inertias(chain, work)
    _motion(dq, work.zero, work)
    _coriolis(chain, work, C)


@_kernel
def tip_jacobian_derivative(chain, q, dq, work, Jdot):
    """``Jdot`` (6, n): the time derivative of the tip Jacobian along ``q̇`` (LOCAL_WORLD_ALIGNED,
    :func:`_jacobian_derivative`); ``Jdot @ dq`` is :func:`tip_acceleration_bias`'s ``J̇ q̇``."""
    _placements(chain, q, work)
    _motion(dq, work.zero, work)
    _jacobian_derivative(work, Jdot)


@_kernel
def controller_terms(chain, q, dq, gravity, work, M, C, g, J, Jdot, tip_acc):
    """Everything the controller needs of one arm, on one forward kinematics and one velocity pass:
    ``M`` (n, n) by CRBA, the Christoffel ``C`` (n, n) (:func:`coriolis_matrix`), ``g`` (n,), the tip
    Jacobian ``J`` (6, n), its derivative ``Jdot`` (6, n) (:func:`tip_jacobian_derivative`) and
    ``tip_acc = J̇ q̇`` (6,) (:func:`tip_acceleration_bias`)."""
    _placements(chain, q, work)
    _jacobian(work, J)
    _world_inertias(chain, work)
    _composite(chain, work)
    _mass_matrix(chain, work, M)
    _gravity(work, gravity, g)
    _motion(dq, work.zero, work)
    _tip_bias(work, tip_acc)
    _coriolis(chain, work, C)
    _jacobian_derivative(work, Jdot)


@_kernel
def forward_kinematics_lanes(chain, q, work, R, p, tip_R, tip_p):
    """:func:`forward_kinematics` for each state ``q[b]`` (B, n): ``R`` (B, n, 3, 3), ``p`` (B, n, 3),
    ``tip_R`` (B, 3, 3), ``tip_p`` (B, 3)."""
    for b in range(q.shape[0]):
        _placements(chain, q[b], work)
        for r in range(3):
            for i in range(q.shape[1]):
                p[b, i, r] = work.p[i, r]
                for k in range(3):
                    R[b, i, r, k] = work.R[i, r, k]
            tip_p[b, r] = work.tip_p[r]
            for k in range(3):
                tip_R[b, r, k] = work.tip_R[r, k]


@_kernel
def inverse_dynamics_lanes(chain, q, dq, ddq, gravity, work, tau):
    """:func:`inverse_dynamics` for each state ``(q[b], dq[b], ddq[b])`` (B, n): ``tau`` (B, n)."""
    for b in range(q.shape[0]):
        inverse_dynamics(chain, q[b], dq[b], ddq[b], gravity, work, tau[b])


@_kernel
def arm_terms_lanes(chain, q, dq, gravity, work, M, bias, g, J, Jdot_qdot):
    """:func:`arm_terms` for each state ``(q[b], dq[b])`` (B, n): ``M`` (B, n, n), ``bias``, ``g`` (B, n),
    ``J`` (B, 6, n), ``Jdot_qdot`` (B, 6)."""
    for b in range(q.shape[0]):
        arm_terms(chain, q[b], dq[b], gravity, work, M[b], bias[b], g[b], J[b], Jdot_qdot[b])


@_kernel
def controller_terms_lanes(chain, q, dq, gravity, work, M, C, g, J, Jdot, tip_acc):
    """:func:`controller_terms` for each state ``(q[b], dq[b])`` (B, n): ``M``, ``C`` (B, n, n), ``g`` (B, n),
    ``J``, ``Jdot`` (B, 6, n), ``tip_acc`` (B, 6)."""
    for b in range(q.shape[0]):
        controller_terms(chain, q[b], dq[b], gravity, work, M[b], C[b], g[b], J[b], Jdot[b], tip_acc[b])

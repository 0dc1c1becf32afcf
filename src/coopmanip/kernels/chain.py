"""Compiled closed-chain kinematics and dynamics for m planar 3R arms (numba).

The same equations as :mod:`coopmanip.model` and :mod:`coopmanip.plant`, written as
scalar loops over preallocated work arrays so that one evaluation costs about a
microsecond. The numpy modules stay the readable reference; tests check that both
agree to round-off.

A system is packed into one float vector ``P`` (see :mod:`coopmanip.kernels.pack`):
per arm ``ARM_STRIDE`` values (base, lengths, COM distances, masses, inertias,
viscous and Coulomb friction, grasp, lever products ``H``, cos β and sin β of the
grasp), then the Coulomb velocity, object mass and inertia, and gravity.

Speed comes from geometry rather than trigonometry: with the object pose known,
each arm's link directions follow from the closed-form 3R inverse kinematics as
cosines and sines directly (one square root per arm, one sine/cosine pair for the
object), and joint angles are only formed (two arctangents per arm) where they
are recorded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

ARM_STRIDE = 35
O_BASE, O_LEN, O_COM, O_MASS, O_INERTIA, O_VISC, O_COUL, O_GRASP, O_H, O_GRASP_CS = 0, 3, 6, 9, 12, 15, 18, 21, 24, 33
TWO_PI = 2.0 * np.pi

STATUS_OK, STATUS_UNREACHABLE, STATUS_NONFINITE, STATUS_SPEED = 0, 1, 2, 3


def global_offset(m: int) -> int:
    return ARM_STRIDE * m


@njit(cache=True, inline="always", error_model="numpy")
def wrap(a):
    """Angle in [−π, π) (floor instead of fmod: one instruction)."""
    return a - TWO_PI * np.floor((a + np.pi) / TWO_PI)


@njit(cache=True, error_model="numpy")
def solve_inplace(A, b, n):
    """Solve ``A x = b`` (n × n, leading block) by Gaussian elimination with partial pivoting.

    Overwrites ``A`` and ``b``; the solution is left in ``b``. Returns False if singular.
    """
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            b[k], b[p] = b[p], b[k]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            f = A[i, k] * inv
            if f != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= f * A[k, j]
                b[i] -= f * b[k]
    for k in range(n - 1, -1, -1):
        s = b[k]
        for j in range(k + 1, n):
            s -= A[k, j] * b[j]
        b[k] = s / A[k, k]
    return True


@njit(cache=True, error_model="numpy")
def inv3(A, out):
    """Inverse of a 3 × 3 matrix by cofactors; returns the determinant."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, i = A[2, 0], A[2, 1], A[2, 2]
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    r = 1.0 / det
    out[0, 0], out[0, 1], out[0, 2] = co0 * r, (c * h - b * i) * r, (b * f - c * e) * r
    out[1, 0], out[1, 1], out[1, 2] = co1 * r, (a * i - c * g) * r, (c * d - a * f) * r
    out[2, 0], out[2, 1], out[2, 2] = co2 * r, (b * g - a * h) * r, (a * e - b * d) * r
    return det


@njit(cache=True, error_model="numpy")
def tip_pose3(P, i, q, o, out):
    a = ARM_STRIDE * i
    phi = P[a + O_BASE + 2]
    x, y = P[a + O_BASE], P[a + O_BASE + 1]
    for k in range(3):
        phi += q[o + k]
        x += P[a + O_LEN + k] * np.cos(phi)
        y += P[a + O_LEN + k] * np.sin(phi)
    out[0], out[1], out[2] = x, y, phi


@njit(cache=True, error_model="numpy")
def tip_jacobian3(P, i, q, o, Jt):
    """Tip Jacobian of arm ``i`` (3 × 3)."""
    a = ARM_STRIDE * i
    phi = P[a + O_BASE + 2]
    for k in range(3):
        phi += q[o + k]
        Jt[0, k] = -P[a + O_LEN + k] * np.sin(phi)
        Jt[1, k] = P[a + O_LEN + k] * np.cos(phi)
        Jt[2, k] = 1.0
    for k in range(1, -1, -1):
        Jt[0, k] += Jt[0, k + 1]
        Jt[1, k] += Jt[1, k + 1]


@njit(cache=True, error_model="numpy")
def arm_terms(P, i, dq, o, T, Jt, Jtd, M, C, gvec, grav_x, grav_y):
    """``J̇_tip``, ``M``, Christoffel ``C`` and ``g`` of arm ``i`` (module docstring of arm.py).

    ``T`` holds the cosines (row 0) and sines (row 1) of the absolute link angles;
    row 2 receives the absolute link rates. ``Jt`` must already hold the tip Jacobian.
    """
    a = ARM_STRIDE * i
    acc_w = 0.0
    for k in range(3):
        acc_w += dq[o + k]
        T[2, k] = acc_w
    dx = 0.0
    dy = 0.0
    for k in range(2, -1, -1):
        lk = P[a + O_LEN + k]
        dx -= lk * T[0, k] * T[2, k]
        dy -= lk * T[1, k] * T[2, k]
        Jtd[0, k], Jtd[1, k], Jtd[2, k] = dx, dy, 0.0
    # N_ab = H_ab cos(φa − φb) + δ_ab I_a ; N'_ab = H_ab sin(φa − φb) ω_b ; M = Tᵀ N T, C = Tᵀ N' T
    for p in range(3):
        for r in range(3):
            Hpr = P[a + O_H + 3 * p + r]
            M[p, r] = Hpr * (T[0, p] * T[0, r] + T[1, p] * T[1, r])
            C[p, r] = Hpr * (T[1, p] * T[0, r] - T[0, p] * T[1, r]) * T[2, r]
        M[p, p] += P[a + O_INERTIA + p]
    # suffix sums in place: (TᵀXT)_jk = Σ_{p≥j} Σ_{r≥k} X_pr
    for p in range(3):
        M[p, 1] += M[p, 2]
        M[p, 0] += M[p, 1]
        C[p, 1] += C[p, 2]
        C[p, 0] += C[p, 1]
    for r in range(3):
        M[1, r] += M[2, r]
        M[0, r] += M[1, r]
        C[1, r] += C[2, r]
        C[0, r] += C[1, r]
    # gravity: g_j = −Σ_{k≥j} W_k (u⊥(φ_k)·g), W_k = m_k r_k + l_k Σ_{p>k} m_p
    acc = 0.0
    tail_mass = 0.0
    for k in range(2, -1, -1):
        Wk = P[a + O_MASS + k] * P[a + O_COM + k] + P[a + O_LEN + k] * tail_mass
        tail_mass += P[a + O_MASS + k]
        acc -= Wk * (-T[1, k] * grav_x + T[0, k] * grav_y)
        gvec[k] = acc


@njit(cache=True, error_model="numpy")
def link_directions(P, i, c0, s0, x0, x1, x2, q_near, o, T, q_out, with_q):
    """Closed-form 3R inverse kinematics for the grasp of arm ``i`` at object pose ``x``.

    Fills ``T[0:2]`` with the cosines and sines of the absolute link angles, the
    elbow branch being the one of ``q_near`` (sign of sin q2, kept by continuity);
    with ``with_q`` also the joint angles, each in the revolution of ``q_near``.
    Returns False if the wrist point is out of reach.
    """
    a = ARM_STRIDE * i
    rx, ry = P[a + O_GRASP], P[a + O_GRASP + 1]
    cb, sb = P[a + O_GRASP_CS], P[a + O_GRASP_CS + 1]
    l1, l2, l3 = P[a + O_LEN], P[a + O_LEN + 1], P[a + O_LEN + 2]
    c3 = c0 * cb - s0 * sb
    s3 = s0 * cb + c0 * sb
    wx = x0 + c0 * rx - s0 * ry - l3 * c3 - P[a + O_BASE]
    wy = x1 + s0 * rx + c0 * ry - l3 * s3 - P[a + O_BASE + 1]
    r2 = wx * wx + wy * wy
    c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not abs(c2) <= 1.0 or r2 == 0.0:
        return False
    s2 = np.sqrt(1.0 - c2 * c2)
    if wrap(q_near[o + 1]) < 0.0:
        s2 = -s2
    k1 = l1 + l2 * c2
    k2 = l2 * s2
    c1 = (wx * k1 + wy * k2) / r2
    s1 = (wy * k1 - wx * k2) / r2
    T[0, 0], T[1, 0] = c1, s1
    T[0, 1], T[1, 1] = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2
    T[0, 2], T[1, 2] = c3, s3
    if with_q:
        bt = P[a + O_BASE + 2]
        q1 = np.arctan2(s1, c1) - bt
        q2 = np.arctan2(s2, c2)
        q3 = x2 + P[a + O_GRASP + 2] - bt - q1 - q2
        q_out[o] = q_near[o] + wrap(q1 - q_near[o])
        q_out[o + 1] = q_near[o + 1] + wrap(q2 - q_near[o + 1])
        q_out[o + 2] = q_near[o + 2] + wrap(q3 - q_near[o + 2])
    return True


@njit(cache=True, error_model="numpy")
def grasp_lever(P, i, x2):
    """``R(φ_o) r_i``: the grasp point of arm ``i`` relative to the object's COM."""
    a = ARM_STRIDE * i
    rx, ry = P[a + O_GRASP], P[a + O_GRASP + 1]
    c, s = np.cos(x2), np.sin(x2)
    return c * rx - s * ry, s * rx + c * ry


@njit(cache=True, error_model="numpy")
def make_work(m):
    """Preallocated work arrays for one chain evaluation of an m-arm system."""
    nq = 3 * m
    return (
        np.zeros(nq),  # 0 q
        np.zeros(nq),  # 1 dq
        np.zeros((m, 3, 3)),  # 2 Jt
        np.zeros((m, 3, 3)),  # 3 Jtd
        np.zeros((m, 3, 3)),  # 4 M_i
        np.zeros((m, 3, 3)),  # 5 C_i
        np.zeros((m, 3)),  # 6 g_i
        np.zeros((m, 3, 3)),  # 7 Jt⁻¹
        np.zeros((m, 2)),  # 8 grasp levers R r_i
        np.zeros((nq, nq)),  # 9 Schur complement
        np.zeros(nq),  # 10 rhs / h
        np.zeros((m, 3, 3)),  # 11 M_i⁻¹
        np.zeros(3),  # 12 tmp3
        np.zeros((3, 3)),  # 13 link trig scratch
    )


@njit(cache=True, error_model="numpy")
def chain_state(P, m, x, v, q_near, W, with_q=True):
    """Joint state holding the object at ``(x, v)`` (eq. 1) and every arm's terms.

    Fills the work arrays (joint angles only ``with_q``); returns False if a grasp
    is out of reach or an arm is singular.
    """
    q, dq, Jt, Jtd, Mi, Ci, gi, Jti, lev, T = W[0], W[1], W[2], W[3], W[4], W[5], W[6], W[7], W[8], W[13]
    g0 = ARM_STRIDE * m
    grav_x, grav_y = P[g0 + 3], P[g0 + 4]
    c0, s0 = np.cos(x[2]), np.sin(x[2])
    for i in range(m):
        a = ARM_STRIDE * i
        rx, ry = P[a + O_GRASP], P[a + O_GRASP + 1]
        rx, ry = c0 * rx - s0 * ry, s0 * rx + c0 * ry
        lev[i, 0], lev[i, 1] = rx, ry
        if not link_directions(P, i, c0, s0, x[0], x[1], x[2], q_near, 3 * i, T, q, with_q):
            return False
        # tip Jacobian: column j sums the levers of links k ≥ j
        sx = 0.0
        sy = 0.0
        for k in range(2, -1, -1):
            lk = P[a + O_LEN + k]
            sx -= lk * T[1, k]
            sy += lk * T[0, k]
            Jt[i, 0, k], Jt[i, 1, k], Jt[i, 2, k] = sx, sy, 1.0
        det = inv3(Jt[i], Jti[i])
        if not np.isfinite(det) or abs(det) < 1e-12:
            return False
        # q̇_i = J_tip⁻¹ J_oi ẋ_o, with J_oi ẋ_o = [v0 − ry v2, v1 + rx v2, v2]
        u0, u1, u2 = v[0] - ry * v[2], v[1] + rx * v[2], v[2]
        for r in range(3):
            dq[3 * i + r] = Jti[i, r, 0] * u0 + Jti[i, r, 1] * u1 + Jti[i, r, 2] * u2
        arm_terms(P, i, dq, 3 * i, T, Jt[i], Jtd[i], Mi[i], Ci[i], gi[i], grav_x, grav_y)
    return True


@njit(cache=True, error_model="numpy")
def friction(P, m, dq, out):
    """Joint friction ``−(viscous·q̇ + coulomb·tanh(q̇/v_s))`` (SPEC §4)."""
    vs = P[ARM_STRIDE * m]
    for i in range(m):
        a = ARM_STRIDE * i
        for k in range(3):
            w = dq[3 * i + k]
            out[3 * i + k] = -(P[a + O_VISC + k] * w + P[a + O_COUL + k] * np.tanh(w / vs))


@njit(cache=True, error_model="numpy")
def constrained_accel(P, m, x, v, tau_total, W, ddx, h_out):
    """Constrained dynamics (plant.py docstring) at the state already in ``W``.

    ``tau_total`` = commanded + disturbance + friction torques. Solves for ``ẍ_o``
    and the wrenches ``h`` by the Schur complement of the block-diagonal ``M``:
    ``(Φ M⁻¹ Φᵀ) h = −Φ̇θ̇ − Φ M⁻¹ f``.
    """
    dq, Jt, Jtd, Mi, Ci, gi, lev, S, rhs, Minv, tmp = W[1], W[2], W[3], W[4], W[5], W[6], W[8], W[9], W[10], W[11], W[12]
    g0 = ARM_STRIDE * m
    mo, Io = P[g0 + 1], P[g0 + 2]
    grav_x, grav_y = P[g0 + 3], P[g0 + 4]
    nq = 3 * m
    # object part: M_o⁻¹ f_o with f_o = −g_o = m_o g, i.e. (g_x, g_y, 0)
    fo0, fo1 = grav_x, grav_y
    for i in range(m):
        inv3(Mi[i], Minv[i])
    for r in range(nq):
        for c in range(nq):
            S[r, c] = 0.0
    # J_o M_o⁻¹ J_oᵀ couples every pair of arms: J_oi = [[1,0,−ry],[0,1,rx],[0,0,1]]
    for i in range(m):
        rxi, ryi = lev[i, 0], lev[i, 1]
        for j in range(m):
            rxj, ryj = lev[j, 0], lev[j, 1]
            S[3 * i + 0, 3 * j + 0] += 1.0 / mo + ryi * ryj / Io
            S[3 * i + 0, 3 * j + 1] += -ryi * rxj / Io
            S[3 * i + 0, 3 * j + 2] += -ryi / Io
            S[3 * i + 1, 3 * j + 0] += -rxi * ryj / Io
            S[3 * i + 1, 3 * j + 1] += 1.0 / mo + rxi * rxj / Io
            S[3 * i + 1, 3 * j + 2] += rxi / Io
            S[3 * i + 2, 3 * j + 0] += -ryj / Io
            S[3 * i + 2, 3 * j + 1] += rxj / Io
            S[3 * i + 2, 3 * j + 2] += 1.0 / Io
    w2 = v[2] * v[2]
    for i in range(m):
        # arm block: J_tip M_i⁻¹ J_tipᵀ
        for r in range(3):
            for c in range(3):
                acc = 0.0
                for p in range(3):
                    for s_ in range(3):
                        acc += Jt[i, r, p] * Minv[i, p, s_] * Jt[i, c, s_]
                S[3 * i + r, 3 * i + c] += acc
        # f_i = τ − C_i q̇_i − g_i ; a_i = M_i⁻¹ f_i
        for r in range(3):
            acc = tau_total[3 * i + r] - gi[i, r]
            for c in range(3):
                acc -= Ci[i, r, c] * dq[3 * i + c]
            tmp[r] = acc
        # Φ_i θ̈ = J_oi ẍ_o − J_tip q̈_i ; rhs = −Φ̇θ̇ − Φ M⁻¹ f
        rx, ry = lev[i, 0], lev[i, 1]
        for r in range(3):
            # J̇_oi ẋ_o − J̇_tip q̇_i
            pd = -Jtd[i, r, 0] * dq[3 * i] - Jtd[i, r, 1] * dq[3 * i + 1] - Jtd[i, r, 2] * dq[3 * i + 2]
            if r == 0:
                pd += -rx * w2
            elif r == 1:
                pd += -ry * w2
            # J_oi M_o⁻¹ f_o
            jo = fo0 if r == 0 else (fo1 if r == 1 else 0.0)
            ja = 0.0
            for c in range(3):
                mf = 0.0
                for p in range(3):
                    mf += Minv[i, c, p] * tmp[p]
                ja += Jt[i, r, c] * mf
            rhs[3 * i + r] = -pd - (jo - ja)
    if not solve_inplace(S, rhs, nq):
        return False
    # ẍ_o = M_o⁻¹ (f_o + J_oᵀ h)
    f0, f1, f2 = mo * grav_x, mo * grav_y, 0.0
    for i in range(m):
        h0, h1, h2 = rhs[3 * i], rhs[3 * i + 1], rhs[3 * i + 2]
        f0 += h0
        f1 += h1
        f2 += -lev[i, 1] * h0 + lev[i, 0] * h1 + h2
        h_out[3 * i], h_out[3 * i + 1], h_out[3 * i + 2] = h0, h1, h2
    ddx[0], ddx[1], ddx[2] = f0 / mo, f1 / mo, f2 / Io
    return True

"""Compiled digital cooperative controller over lanes: sensors in, torques out.

The controller of :class:`coopmanip.controllers.cooperative.CooperativeController`, on
the nominal model (:class:`~coopmanip.kernels.layout.SystemArrays`, the same in every
lane) and the law, task and squeeze constants of
:class:`~coopmanip.kernels.layout.ControllerArrays`:

1. the object state from arm 1's encoders (forward kinematics), the chain state at it;
2. the reduced model ``M̄ = Σ B_qᵀ M B_q + M_o``, ``C̄ = Σ B_qᵀ (M Ḃ_q + C B_q)``,
   ``ḡ = Σ B_qᵀ g + g_o`` with ``B_q = J_tip⁻¹ J_oi``, ``Ḃ_q = J_tip⁻¹ (J̇_oi − J̇_tip B_q)``
   (eqs. 1, 7);
3. the position law's ``ẍ_c``: computed torque, game theory (eqs. 25, 28, solved with
   the LU factors of T11 and R) or quasi-LPV (``u = −B2ᵀ X⁻¹(ρ) x̃``, ``X(ρ)`` positive
   definite);
4. the full inverse dynamics at ``θ̈_c = B ẍ_c + Ḃ ẋ_o`` (SPEC §2) and the motion force of
   eq. (6), or the minimum-norm eq. (11) with passive joints;
5. the squeeze-force integral law (eqs. 13–16), with ``λ_Sn`` from eq. (14);
6. the friction compensation of :mod:`coopmanip.controllers.compensation` at the active joints.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from coopmanip.kernels.lanes import (
    lane_kernel,
    lu3,
    lu3_solve,
    sincos,
    solve_small,
    spd_factor,
    spd_substitute,
    tanh,
    wrap,
)
from coopmanip.kernels.layout import BASIS_PAPER, LAW_COMPUTED_TORQUE, LAW_GAME
from coopmanip.kernels.plant import ChainWork, chain, chain_work

__all__ = ["ControlWork", "control_work", "reference", "control"]


class ControlWork(NamedTuple):
    """The controller's work arrays and its per-run constants (allocated by :func:`control_work`)."""

    chain: ChainWork
    x: np.ndarray  # (3, L) object pose from the encoders
    v: np.ndarray  # (3, L)
    Bq: np.ndarray  # (m, 3, 3, L)
    Bqd: np.ndarray  # (m, 3, 3, L)
    G: np.ndarray  # (m, 3, 3, L) J_tipᵀ J_oi⁻ᵀ = D_iᵀ
    Mbar: np.ndarray  # (3, 3, L)
    Cbar: np.ndarray  # (3, 3, L)
    gbar: np.ndarray  # (3, L)
    ddxc: np.ndarray  # (3, L) commanded object acceleration
    tv1: np.ndarray  # (3, L) object part of τ_v
    X: np.ndarray  # (6, 6, L) X(ρ)
    y: np.ndarray  # (6, L)
    fb: np.ndarray  # (4, L) basis functions f_j(ρ)
    Lm: np.ndarray  # (3 + n_p, n_q, L) [Aᵀ; J_pᵀ J_oq⁻ᵀ] of eq. (11)
    LLt: np.ndarray  # (3 + n_p, 3 + n_p, L)
    rl: np.ndarray  # (3 + n_p, L)
    ho: np.ndarray  # (n_q, L) h_oM, then the measured h_o
    DtAt: np.ndarray  # (n_q, n_s, L) Dᵀ Âᵀ
    lamS: np.ndarray  # (n_s, L) commanded λ_S
    Dn: np.ndarray  # (n_p, n_p) eq. (14) system of one lane
    rn: np.ndarray  # (n_p,)
    AAinv: np.ndarray  # (n_s, n_s) (Â Âᵀ)⁻¹, constant
    T11_lu: np.ndarray  # (3, 3) LU factors of T11 (game theory)
    T11_perm: np.ndarray  # (3,)
    R_lu: np.ndarray  # (3, 3)
    R_perm: np.ndarray  # (3,)
    ref: np.ndarray  # (3, 3) x^d, ẋ^d, ẍ^d at the current instant
    bad: np.ndarray  # (L,)


def control_work(m, L, ctrl):
    """Work arrays for ``m`` arms and ``L`` lanes, and the constants derived from ``ctrl`` (in Python:
    allocated once per run, and a compiled allocator would add its own compile).

    ``(Â Âᵀ)⁻¹`` is formed column by column by solving (Â Âᵀ is the constant second-difference
    matrix of the consecutive-difference basis); T11 and R are LU-factorised once.
    """
    nq, ns = 3 * m, 3 * (m - 1)
    n_pas = ctrl.passive.shape[0]
    nr = 3 + n_pas
    AAinv = np.zeros((ns, ns))
    for c in range(ns):
        AA = 2.0 * np.eye(ns) - np.eye(ns, k=3) - np.eye(ns, k=-3)
        col = np.zeros(ns)
        col[c] = 1.0
        solve_small(AA, col, ns)
        AAinv[:, c] = col
    T11_lu, T11_perm = lu3(ctrl.law.T11)
    R_lu, R_perm = lu3(ctrl.law.R)
    return ControlWork(
        chain=chain_work(m, L), x=np.zeros((3, L)), v=np.zeros((3, L)), Bq=np.zeros((m, 3, 3, L)),
        Bqd=np.zeros((m, 3, 3, L)), G=np.zeros((m, 3, 3, L)), Mbar=np.zeros((3, 3, L)), Cbar=np.zeros((3, 3, L)),
        gbar=np.zeros((3, L)), ddxc=np.zeros((3, L)), tv1=np.zeros((3, L)), X=np.zeros((6, 6, L)),
        y=np.zeros((6, L)), fb=np.zeros((4, L)), Lm=np.zeros((nr, nq, L)), LLt=np.zeros((nr, nr, L)),
        rl=np.zeros((nr, L)), ho=np.zeros((nq, L)), DtAt=np.zeros((nq, ns, L)), lamS=np.zeros((ns, L)),
        Dn=np.zeros((n_pas, n_pas)), rn=np.zeros(n_pas), AAinv=AAinv, T11_lu=T11_lu, T11_perm=T11_perm,
        R_lu=R_lu, R_perm=R_perm, ref=np.zeros((3, 3)), bad=np.zeros(L),
    )


@njit(cache=True, inline="always", error_model="numpy")
def reference(ctrl, t, out):
    """Quintic straight-line reference of :class:`coopmanip.task.QuinticTask` into rows of ``out``."""
    T = ctrl.duration
    tau = min(max(t / T, 0.0), 1.0)
    s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    inside = 1.0 if t < T else 0.0
    ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / T * inside
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T) * inside
    for k in range(3):
        d = ctrl.x_end[k] - ctrl.x_start[k]
        out[0, k] = ctrl.x_start[k] + s * d
        out[1, k] = ds * d
        out[2, k] = dds * d


@njit(cache=True, inline="always", error_model="numpy")
def _object_from_encoders_lane(S, q, dq, l, x, v):
    """Object pose and velocity from arm 1's encoders (forward kinematics of the nominal arm)."""
    phi = S.base[0, 2, l] + q[0, l]
    s, c = sincos(phi)
    phi1 = phi + q[1, l]
    s1, c1 = sincos(phi1)
    phi2 = phi1 + q[2, l]
    s2, c2 = sincos(phi2)
    l0, l1, l2 = S.lengths[0, 0, l], S.lengths[0, 1, l], S.lengths[0, 2, l]
    j02, j12 = -l2 * s2, l2 * c2
    j01, j11 = j02 - l1 * s1, j12 + l1 * c1
    j00, j10 = j01 - l0 * s, j11 + l0 * c
    px = S.base[0, 0, l] + l0 * c + l1 * c1 + l2 * c2
    py = S.base[0, 1, l] + l0 * s + l1 * s1 + l2 * s2
    po = wrap(phi2 - S.grasp[0, 2, l])
    so, co = sincos(po)
    rx = co * S.grasp[0, 0, l] - so * S.grasp[0, 1, l]
    ry = so * S.grasp[0, 0, l] + co * S.grasp[0, 1, l]
    x[0, l], x[1, l], x[2, l] = px - rx, py - ry, po
    vt0 = j00 * dq[0, l] + j01 * dq[1, l] + j02 * dq[2, l]
    vt1 = j10 * dq[0, l] + j11 * dq[1, l] + j12 * dq[2, l]
    vt2 = dq[0, l] + dq[1, l] + dq[2, l]
    v[0, l], v[1, l], v[2, l] = vt0 + ry * vt2, vt1 - rx * vt2, vt2


@njit(cache=True, inline="always", error_model="numpy")
def _reduced_lane(W, K, i, l):
    """``B_q,i``, ``Ḃ_q,i`` (eq. 1) and arm i's terms of ``M̄, C̄, ḡ`` (eq. 7), lane ``l``."""
    rx, ry, w = W.lever[i, 0, l], W.lever[i, 1, l], K.v[2, l]
    Bq, Bqd = K.Bq, K.Bqd
    for r in range(3):  # B_q = J_tip⁻¹ J_oi, J_oi = [[1, 0, −r_y], [0, 1, r_x], [0, 0, 1]]
        a0, a1, a2 = W.Jti[i, r, 0, l], W.Jti[i, r, 1, l], W.Jti[i, r, 2, l]
        Bq[i, r, 0, l], Bq[i, r, 1, l], Bq[i, r, 2, l] = a0, a1, -ry * a0 + rx * a1 + a2
    # T = J̇_oi − J̇_tip B_q with J̇_oi = [[0, 0, −r_x φ̇], [0, 0, −r_y φ̇], 0]; Ḃ_q = J_tip⁻¹ T
    t00 = -(W.Jtd[i, 0, 0, l] * Bq[i, 0, 0, l] + W.Jtd[i, 0, 1, l] * Bq[i, 1, 0, l] + W.Jtd[i, 0, 2, l] * Bq[i, 2, 0, l])
    t01 = -(W.Jtd[i, 0, 0, l] * Bq[i, 0, 1, l] + W.Jtd[i, 0, 1, l] * Bq[i, 1, 1, l] + W.Jtd[i, 0, 2, l] * Bq[i, 2, 1, l])
    t02 = -(W.Jtd[i, 0, 0, l] * Bq[i, 0, 2, l] + W.Jtd[i, 0, 1, l] * Bq[i, 1, 2, l]
            + W.Jtd[i, 0, 2, l] * Bq[i, 2, 2, l]) - rx * w
    t10 = -(W.Jtd[i, 1, 0, l] * Bq[i, 0, 0, l] + W.Jtd[i, 1, 1, l] * Bq[i, 1, 0, l] + W.Jtd[i, 1, 2, l] * Bq[i, 2, 0, l])
    t11 = -(W.Jtd[i, 1, 0, l] * Bq[i, 0, 1, l] + W.Jtd[i, 1, 1, l] * Bq[i, 1, 1, l] + W.Jtd[i, 1, 2, l] * Bq[i, 2, 1, l])
    t12 = -(W.Jtd[i, 1, 0, l] * Bq[i, 0, 2, l] + W.Jtd[i, 1, 1, l] * Bq[i, 1, 2, l]
            + W.Jtd[i, 1, 2, l] * Bq[i, 2, 2, l]) - ry * w
    for r in range(3):
        a0, a1 = W.Jti[i, r, 0, l], W.Jti[i, r, 1, l]
        Bqd[i, r, 0, l] = a0 * t00 + a1 * t10
        Bqd[i, r, 1, l] = a0 * t01 + a1 * t11
        Bqd[i, r, 2, l] = a0 * t02 + a1 * t12
    for r in range(3):  # rows of B_qᵀ M and B_qᵀ C
        bm0 = Bq[i, 0, r, l] * W.M[i, 0, 0, l] + Bq[i, 1, r, l] * W.M[i, 1, 0, l] + Bq[i, 2, r, l] * W.M[i, 2, 0, l]
        bm1 = Bq[i, 0, r, l] * W.M[i, 0, 1, l] + Bq[i, 1, r, l] * W.M[i, 1, 1, l] + Bq[i, 2, r, l] * W.M[i, 2, 1, l]
        bm2 = Bq[i, 0, r, l] * W.M[i, 0, 2, l] + Bq[i, 1, r, l] * W.M[i, 1, 2, l] + Bq[i, 2, r, l] * W.M[i, 2, 2, l]
        bc0 = Bq[i, 0, r, l] * W.C[i, 0, 0, l] + Bq[i, 1, r, l] * W.C[i, 1, 0, l] + Bq[i, 2, r, l] * W.C[i, 2, 0, l]
        bc1 = Bq[i, 0, r, l] * W.C[i, 0, 1, l] + Bq[i, 1, r, l] * W.C[i, 1, 1, l] + Bq[i, 2, r, l] * W.C[i, 2, 1, l]
        bc2 = Bq[i, 0, r, l] * W.C[i, 0, 2, l] + Bq[i, 1, r, l] * W.C[i, 1, 2, l] + Bq[i, 2, r, l] * W.C[i, 2, 2, l]
        for c in range(3):
            b0, b1, b2 = Bq[i, 0, c, l], Bq[i, 1, c, l], Bq[i, 2, c, l]
            d0, d1, d2 = Bqd[i, 0, c, l], Bqd[i, 1, c, l], Bqd[i, 2, c, l]
            K.Mbar[r, c, l] += bm0 * b0 + bm1 * b1 + bm2 * b2
            K.Cbar[r, c, l] += bm0 * d0 + bm1 * d1 + bm2 * d2 + bc0 * b0 + bc1 * b1 + bc2 * b2
        K.gbar[r, l] += Bq[i, 0, r, l] * W.g[i, 0, l] + Bq[i, 1, r, l] * W.g[i, 1, l] + Bq[i, 2, r, l] * W.g[i, 2, l]


@njit(cache=True, inline="always", error_model="numpy")
def _mbar_solve_lane(K, l, b0, b1, b2):
    """``M̄⁻¹ b`` (Cramer's rule; M̄ is 3 × 3 positive definite)."""
    M = K.Mbar
    a, b, c = M[0, 0, l], M[0, 1, l], M[0, 2, l]
    d, e, f = M[1, 0, l], M[1, 1, l], M[1, 2, l]
    g, h, k = M[2, 0, l], M[2, 1, l], M[2, 2, l]
    co0, co1, co2 = e * k - f * h, f * g - d * k, d * h - e * g
    r = 1.0 / (a * co0 + b * co1 + c * co2)
    y0 = (co0 * b0 + (c * h - b * k) * b1 + (b * f - c * e) * b2) * r
    y1 = (co1 * b0 + (a * k - c * g) * b1 + (c * d - a * f) * b2) * r
    y2 = (co2 * b0 + (b * g - a * h) * b1 + (a * e - b * d) * b2) * r
    return y0, y1, y2


@njit(cache=True, inline="always", error_model="numpy")
def _cbar_times_lane(K, l, a0, a1, a2):
    C = K.Cbar
    return (C[0, 0, l] * a0 + C[0, 1, l] * a1 + C[0, 2, l] * a2,
            C[1, 0, l] * a0 + C[1, 1, l] * a1 + C[1, 2, l] * a2,
            C[2, 0, l] * a0 + C[2, 1, l] * a1 + C[2, 2, l] * a2)


@njit(cache=True, inline="always", error_model="numpy")
def _game_lane(law, K, l, e0, e1, e2, d0, d1, d2):
    """Eqs. (28), (25): ``s = T11 ė + T12 e``, ``u = −R⁻¹ s``,
    ``ẍ_c = ẍ^d − T11⁻¹ (T12 ė + M̄⁻¹ (C̄ s − u))``."""
    T11, T12 = law.T11, law.T12
    s0 = T11[0, 0] * d0 + T11[0, 1] * d1 + T11[0, 2] * d2 + T12[0, 0] * e0 + T12[0, 1] * e1 + T12[0, 2] * e2
    s1 = T11[1, 0] * d0 + T11[1, 1] * d1 + T11[1, 2] * d2 + T12[1, 0] * e0 + T12[1, 1] * e1 + T12[1, 2] * e2
    s2 = T11[2, 0] * d0 + T11[2, 1] * d1 + T11[2, 2] * d2 + T12[2, 0] * e0 + T12[2, 1] * e1 + T12[2, 2] * e2
    u0, u1, u2 = lu3_solve(K.R_lu, K.R_perm, s0, s1, s2)
    c0, c1, c2 = _cbar_times_lane(K, l, s0, s1, s2)
    r0, r1, r2 = _mbar_solve_lane(K, l, c0 + u0, c1 + u1, c2 + u2)  # C̄ s − u with u = −R⁻¹ s
    t0 = T12[0, 0] * d0 + T12[0, 1] * d1 + T12[0, 2] * d2 + r0
    t1 = T12[1, 0] * d0 + T12[1, 1] * d1 + T12[1, 2] * d2 + r1
    t2 = T12[2, 0] * d0 + T12[2, 1] * d1 + T12[2, 2] * d2 + r2
    return lu3_solve(K.T11_lu, K.T11_perm, t0, t1, t2)


@lane_kernel
def _lpv(law, K):
    """``u = −B2ᵀ X⁻¹(ρ) x̃``, ``X(ρ) = Σ_j f_j(ρ) X_j``, ``ρ = x_o − x_o^d`` (paper §6.1), into ``K.y[:3]``."""
    L = K.x.shape[1]
    nb = law.X_basis.shape[0]
    for l in range(L):
        e2 = K.x[2, l] - K.ref[0, 2]
        K.fb[0, l] = 1.0
        K.fb[1, l] = K.x[0, l] - K.ref[0, 0]
        K.fb[2, l] = K.x[1, l] - K.ref[0, 1]
        K.fb[3, l] = sincos(e2)[1] if law.basis == BASIS_PAPER else e2
    for r in range(6):
        for c in range(6):
            for l in range(L):
                K.X[r, c, l] = 0.0
            for j in range(nb):
                xj = law.X_basis[j, r, c]
                for l in range(L):
                    K.X[r, c, l] += K.fb[j, l] * xj
    for k in range(3):
        for l in range(L):
            K.y[k, l] = K.v[k, l] - K.ref[1, k]
            K.y[3 + k, l] = K.x[k, l] - K.ref[0, k]
    spd_factor(K.X, 6, K.bad)
    spd_substitute(K.X, K.y, 6)


@njit(cache=True, inline="always", error_model="numpy")
def _inverse_dynamics_lane(S, W, K, i, l, tau):
    """``τ_v`` of arm ``i`` at ``θ̈_c = B ẍ_c + Ḃ ẋ_o`` (SPEC §2) and ``G_i = J_tipᵀ J_oi⁻ᵀ``."""
    o = 3 * i
    dd0, dd1, dd2 = K.ddxc[0, l], K.ddxc[1, l], K.ddxc[2, l]
    v0, v1, v2 = K.v[0, l], K.v[1, l], K.v[2, l]
    Bq, Bqd = K.Bq, K.Bqd
    a0 = Bq[i, 0, 0, l] * dd0 + Bq[i, 0, 1, l] * dd1 + Bq[i, 0, 2, l] * dd2 \
        + Bqd[i, 0, 0, l] * v0 + Bqd[i, 0, 1, l] * v1 + Bqd[i, 0, 2, l] * v2
    a1 = Bq[i, 1, 0, l] * dd0 + Bq[i, 1, 1, l] * dd1 + Bq[i, 1, 2, l] * dd2 \
        + Bqd[i, 1, 0, l] * v0 + Bqd[i, 1, 1, l] * v1 + Bqd[i, 1, 2, l] * v2
    a2 = Bq[i, 2, 0, l] * dd0 + Bq[i, 2, 1, l] * dd1 + Bq[i, 2, 2, l] * dd2 \
        + Bqd[i, 2, 0, l] * v0 + Bqd[i, 2, 1, l] * v1 + Bqd[i, 2, 2, l] * v2
    for r in range(3):
        tau[o + r, l] = W.bias[i, r, l] + W.M[i, r, 0, l] * a0 + W.M[i, r, 1, l] * a1 + W.M[i, r, 2, l] * a2
    rx, ry = W.lever[i, 0, l], W.lever[i, 1, l]
    for r in range(3):  # J_oi⁻¹ = [[1, 0, r_y], [0, 1, −r_x], [0, 0, 1]]
        K.G[i, r, 0, l] = W.Jt[i, 0, r, l] + ry * W.Jt[i, 2, r, l]
        K.G[i, r, 1, l] = W.Jt[i, 1, r, l] - rx * W.Jt[i, 2, r, l]
        K.G[i, r, 2, l] = W.Jt[i, 2, r, l]


@njit(cache=True, inline="always", error_model="numpy")
def _motion_force(tv1, ho):
    """Eq. (6): ``h_oM = (Aᵀ)⁺ τ_v1``, the object's wrench shared equally by the m arms."""
    nq, L = ho.shape[0], ho.shape[1]
    m = nq // 3
    for i in range(m):
        for k in range(3):
            for l in range(L):
                ho[3 * i + k, l] = tv1[k, l] / m


@lane_kernel
def _min_norm_motion_force(passive, G, tv1, tau, Lm, LLt, rl, ho, bad):
    """Eq. (11): ``h_oM = Lᵀ (L Lᵀ)⁻¹ [τ_v1; τ_v3]`` with ``L = [Aᵀ; J_pᵀ J_oq⁻ᵀ]`` (rows of ``G`` at the
    passive joints; ``L Lᵀ`` is positive definite when the passive set is admissible)."""
    nq, L = ho.shape[0], ho.shape[1]
    m = nq // 3
    n_pas = passive.shape[0]
    nr = 3 + n_pas
    for r in range(nr):
        for j in range(nq):
            for l in range(L):
                Lm[r, j, l] = 0.0
    for i in range(m):
        for k in range(3):
            for l in range(L):
                Lm[k, 3 * i + k, l] = 1.0
    for p in range(n_pas):
        jj = passive[p]
        i, k = jj // 3, jj % 3
        for c in range(3):
            for l in range(L):
                Lm[3 + p, 3 * i + c, l] = -G[i, k, c, l]
        for l in range(L):
            rl[3 + p, l] = tau[jj, l]
    for k in range(3):
        for l in range(L):
            rl[k, l] = tv1[k, l]
    for r in range(nr):
        for c in range(nr):
            for l in range(L):
                LLt[r, c, l] = 0.0
            for j in range(nq):
                for l in range(L):
                    LLt[r, c, l] += Lm[r, j, l] * Lm[c, j, l]
    spd_factor(LLt, nr, bad)
    spd_substitute(LLt, rl, nr)
    for j in range(nq):
        for l in range(L):
            ho[j, l] = 0.0
        for r in range(nr):
            for l in range(L):
                ho[j, l] += Lm[r, j, l] * rl[r, l]


@lane_kernel
def _squeeze(ctrl, K, hm, integral, lam, tau):
    """Eqs. (13), (15), (16): measured ``λ = (ÂÂᵀ)⁻¹ Â h_oS`` from the wrench sensors, commanded
    ``λ_c = λ^d + K_i ∫ (λ^d − λ)``, ``λ_Sn`` from ``D_pᵀ Âᵀ λ_S = 0`` (eq. 14), ``τ_S = Dᵀ Âᵀ λ_S``."""
    W = K.chain
    nq, L = K.ho.shape[0], K.ho.shape[1]
    m = nq // 3
    ns = 3 * (m - 1)
    nc, nu = ctrl.controlled.shape[0], ctrl.uncontrolled.shape[0]
    for i in range(m):  # h_o,i = J_oiᵀ h_i
        for l in range(L):
            h0, h1, h2 = hm[3 * i, l], hm[3 * i + 1, l], hm[3 * i + 2, l]
            K.ho[3 * i, l], K.ho[3 * i + 1, l] = h0, h1
            K.ho[3 * i + 2, l] = -W.lever[i, 1, l] * h0 + W.lever[i, 0, l] * h1 + h2
    for c in range(nc):  # Â h_oS = consecutive differences (the mean cancels)
        cc = ctrl.controlled[c]
        for l in range(L):
            lam[c, l] = 0.0
        for j in range(m - 1):
            for k in range(3):
                wgt = K.AAinv[cc, 3 * j + k]
                if wgt != 0.0:
                    for l in range(L):
                        lam[c, l] += wgt * (K.ho[3 * j + k, l] - K.ho[3 * (j + 1) + k, l])
    for c in range(ns):
        for l in range(L):
            K.lamS[c, l] = 0.0
    for c in range(nc):
        for l in range(L):
            K.lamS[ctrl.controlled[c], l] = ctrl.squeeze_desired[c] + ctrl.squeeze_gain[c] * integral[c, l]
    # Dᵀ Âᵀ: block (i, i) = G_i, block (i, i − 1) = −G_i
    for j in range(nq):
        for c in range(ns):
            for l in range(L):
                K.DtAt[j, c, l] = 0.0
    for i in range(m):
        for r in range(3):
            for c in range(3):
                for l in range(L):
                    gv = K.G[i, r, c, l]
                    if i < m - 1:
                        K.DtAt[3 * i + r, 3 * i + c, l] += gv
                    if i > 0:
                        K.DtAt[3 * i + r, 3 * (i - 1) + c, l] -= gv
    if nu > 0:  # a small general system per lane, solved with pivoting
        for l in range(L):
            for p in range(nu):
                acc = 0.0
                for c in range(nu):
                    K.Dn[p, c] = K.DtAt[ctrl.passive[p], ctrl.uncontrolled[c], l]
                for c in range(nc):
                    acc -= K.DtAt[ctrl.passive[p], ctrl.controlled[c], l] * K.lamS[ctrl.controlled[c], l]
                K.rn[p] = acc
            if not solve_small(K.Dn, K.rn, nu):
                K.bad[l] = 1.0
            for c in range(nu):
                K.lamS[ctrl.uncontrolled[c], l] = K.rn[c]
    for j in range(nq):
        for c in range(ns):
            for l in range(L):
                tau[j, l] += K.DtAt[j, c, l] * K.lamS[c, l]
    for c in range(nc):
        for l in range(L):
            integral[c, l] += ctrl.dt * (ctrl.squeeze_desired[c] - lam[c, l])


@lane_kernel
def _friction_compensation(ctrl, K, dqm, tau):
    """``τ_fc = b̂ w + ĉ tanh(w / v̂_s)`` added to ``tau`` (zero at passive joints, whose b̂ and ĉ are
    zero and whose torque is zeroed after): ``w`` the measured joint velocity or ``B_q ẋ_o^d``."""
    nq, L = tau.shape[0], tau.shape[1]
    ivs = 1.0 / ctrl.fc_velocity
    d0, d1, d2 = K.ref[1, 0], K.ref[1, 1], K.ref[1, 2]
    for j in range(nq):
        b, c = ctrl.fc_viscous[j], ctrl.fc_coulomb[j]
        if b == 0.0 and c == 0.0:
            continue
        i, r = j // 3, j % 3
        for l in range(L):
            w = dqm[j, l] if ctrl.fc_measured else K.Bq[i, r, 0, l] * d0 + K.Bq[i, r, 1, l] * d1 + K.Bq[i, r, 2, l] * d2
            tau[j, l] += b * w + c * tanh(w * ivs)


@lane_kernel
def control(Sn, ctrl, K, t, qm, dqm, hm, integral, tau, lam, bad):
    """One control instant for every lane: measured ``q, q̇, h`` (n_q, L) in, ``tau`` (n_q, L) out.

    Updates the squeeze ``integral`` (n_c, L) in place and writes the measured controlled
    squeeze ``lam`` and the estimated object state ``K.x, K.v``. ``bad[l]`` becomes 1
    where the measured pose is out of the nominal model's reach or a solve fails.
    """
    W = K.chain
    m, L = Sn.base.shape[0], Sn.base.shape[2]
    law = ctrl.law
    for l in range(L):
        _object_from_encoders_lane(Sn, qm, dqm, l, K.x, K.v)
    chain(Sn, W, K.x, K.v, qm, bad)
    for r in range(3):
        for c in range(3):
            for l in range(L):
                K.Mbar[r, c, l] = 0.0
                K.Cbar[r, c, l] = 0.0
    for l in range(L):
        mo = Sn.object_mass[l]
        K.Mbar[0, 0, l], K.Mbar[1, 1, l], K.Mbar[2, 2, l] = mo, mo, Sn.object_inertia[l]
        K.gbar[0, l], K.gbar[1, l], K.gbar[2, l] = -mo * Sn.gravity[0, l], -mo * Sn.gravity[1, l], 0.0
        K.bad[l] = 0.0
    for i in range(m):
        for l in range(L):
            _reduced_lane(W, K, i, l)
    reference(ctrl, t, K.ref)
    xd, dxd, ddxd = K.ref[0], K.ref[1], K.ref[2]
    if law.kind == LAW_COMPUTED_TORQUE:
        for l in range(L):
            for k in range(3):
                K.ddxc[k, l] = ddxd[k] - law.kd[k] * (K.v[k, l] - dxd[k]) - law.kp[k] * (K.x[k, l] - xd[k])
    elif law.kind == LAW_GAME:
        for l in range(L):
            a0, a1, a2 = _game_lane(law, K, l, K.x[0, l] - xd[0], K.x[1, l] - xd[1], K.x[2, l] - xd[2],
                                    K.v[0, l] - dxd[0], K.v[1, l] - dxd[1], K.v[2, l] - dxd[2])
            K.ddxc[0, l], K.ddxc[1, l], K.ddxc[2, l] = ddxd[0] - a0, ddxd[1] - a1, ddxd[2] - a2
    else:  # ẍ_c = ẍ^d + u − M̄⁻¹ C̄ ė
        _lpv(law, K)
        for l in range(L):
            c0, c1, c2 = _cbar_times_lane(K, l, K.v[0, l] - dxd[0], K.v[1, l] - dxd[1], K.v[2, l] - dxd[2])
            r0, r1, r2 = _mbar_solve_lane(K, l, c0, c1, c2)
            K.ddxc[0, l] = ddxd[0] - K.y[0, l] - r0
            K.ddxc[1, l] = ddxd[1] - K.y[1, l] - r1
            K.ddxc[2, l] = ddxd[2] - K.y[2, l] - r2
    for l in range(L):  # object part of τ_v: M_o ẍ_c + g_o
        mo = Sn.object_mass[l]
        K.tv1[0, l] = mo * K.ddxc[0, l] - mo * Sn.gravity[0, l]
        K.tv1[1, l] = mo * K.ddxc[1, l] - mo * Sn.gravity[1, l]
        K.tv1[2, l] = Sn.object_inertia[l] * K.ddxc[2, l]
    for i in range(m):
        for l in range(L):
            _inverse_dynamics_lane(Sn, W, K, i, l, tau)
    if ctrl.passive.shape[0] == 0:
        _motion_force(K.tv1, K.ho)
    else:
        _min_norm_motion_force(ctrl.passive, K.G, K.tv1, tau, K.Lm, K.LLt, K.rl, K.ho, K.bad)
    for i in range(m):
        for r in range(3):
            for l in range(L):
                tau[3 * i + r, l] += (K.G[i, r, 0, l] * K.ho[3 * i, l] + K.G[i, r, 1, l] * K.ho[3 * i + 1, l]
                                      + K.G[i, r, 2, l] * K.ho[3 * i + 2, l])
    if ctrl.squeeze_on:
        _squeeze(ctrl, K, hm, integral, lam, tau)
    _friction_compensation(ctrl, K, dqm, tau)
    for p in range(ctrl.passive.shape[0]):
        for l in range(L):
            tau[ctrl.passive[p], l] = 0.0
    for l in range(L):
        bad[l] = max(bad[l], K.bad[l])


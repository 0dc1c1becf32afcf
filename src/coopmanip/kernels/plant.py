"""Compiled closed-chain kinematics and dynamics of m planar 3R arms, over lanes.

The equations of :mod:`coopmanip.model` and :mod:`coopmanip.plant` (the numpy oracle,
tied to this module by tests), written per sample as scalar code and looped over the
lane axis (see :mod:`coopmanip.kernels.lanes`):

* chain state (eq. 1): with the object pose known, each arm's link directions follow
  from the closed-form 3R inverse kinematics as cosines and sines (one square root per
  arm), then the tip Jacobian ``J_tip``, ``q̇ = J_tip⁻¹ J_oi ẋ_o``, ``J̇_tip`` and the
  arm terms ``M = Tᵀ(H ∘ cos Δφ + diag I)T``, Christoffel ``C``, ``g``
  (:mod:`coopmanip.model.arm`); joint angles (two arctangents per arm) only where
  they are needed;
* constrained dynamics: ``(Φ M⁻¹ Φᵀ) h = −Φ̇θ̇ − Φ M⁻¹ f`` (Schur complement of the
  block-diagonal ``M``, positive definite, eliminated without pivoting), then
  ``ẍ_o = M_o⁻¹ (f_o + J_oᵀ h)``. The factorisation depends on the state only, so the
  wrench under a new torque at the same state costs one substitution.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from coopmanip.kernels.lanes import lane_kernel, sincos, spd_factor, spd_substitute, tanh, wrap

__all__ = ["ChainWork", "chain_work", "chain", "joint_angles", "dynamics_factor", "dynamics_solve", "disturbance"]


class ChainWork(NamedTuple):
    """Per-arm terms of one chain evaluation, lanes last (allocated once by :func:`chain_work`)."""

    q: np.ndarray  # (n_q, L) joint angles (when asked for)
    dq: np.ndarray  # (n_q, L)
    trig: np.ndarray  # (m, 4, L) cos q1-link, sin, cos q2, sin q2 (for the joint angles)
    lever: np.ndarray  # (m, 2, L) R(φ_o) r_i
    Jt: np.ndarray  # (m, 3, 3, L) tip Jacobian (third row ones)
    Jti: np.ndarray  # (m, 3, 3, L) its inverse
    Jtd: np.ndarray  # (m, 2, 3, L) J̇_tip (third row zero)
    M: np.ndarray  # (m, 3, 3, L)
    C: np.ndarray  # (m, 3, 3, L)
    g: np.ndarray  # (m, 3, L)
    bias: np.ndarray  # (m, 3, L) C q̇ + g
    Minv: np.ndarray  # (m, 3, 3, L)
    JMJ: np.ndarray  # (m, 3, 3, L) J_tip M⁻¹ J_tipᵀ
    vel_product: np.ndarray  # (m, 3, L) J̇_oi ẋ_o − J̇_tip q̇ (Φ̇θ̇ of arm i)
    friction: np.ndarray  # (m, 3, L) −(viscous q̇ + coulomb tanh(q̇/v_s))
    bad: np.ndarray  # (m, L) 1 where the grasp is out of reach or the arm singular
    schur: np.ndarray  # (n_q, n_q, L) Φ M⁻¹ Φᵀ, factorised in place
    rhs: np.ndarray  # (n_q, L) right-hand side, then h


def chain_work(m, L):
    """Work arrays of :class:`ChainWork` for ``m`` arms and ``L`` lanes."""
    nq = 3 * m
    return ChainWork(
        q=np.zeros((nq, L)), dq=np.zeros((nq, L)), trig=np.zeros((m, 4, L)), lever=np.zeros((m, 2, L)),
        Jt=np.zeros((m, 3, 3, L)), Jti=np.zeros((m, 3, 3, L)), Jtd=np.zeros((m, 2, 3, L)), M=np.zeros((m, 3, 3, L)),
        C=np.zeros((m, 3, 3, L)), g=np.zeros((m, 3, L)), bias=np.zeros((m, 3, L)), Minv=np.zeros((m, 3, 3, L)),
        JMJ=np.zeros((m, 3, 3, L)), vel_product=np.zeros((m, 3, L)), friction=np.zeros((m, 3, L)),
        bad=np.zeros((m, L)), schur=np.zeros((nq, nq, L)), rhs=np.zeros((nq, L)),
    )


@njit(cache=True, inline="always", error_model="numpy")
def _arm_lane(S, W, i, l, x0, x1, s0, c0, v0, v1, v2, qn1):
    """Arm ``i``, lane ``l``: link directions (closed-form IK on ``q_near``'s elbow branch), J_tip,
    its inverse, q̇, J̇_tip, M, C, g, M⁻¹, J M⁻¹ Jᵀ, Φ̇θ̇ and friction."""
    o = 3 * i
    rx0, ry0 = S.grasp[i, 0, l], S.grasp[i, 1, l]
    rx = c0 * rx0 - s0 * ry0
    ry = s0 * rx0 + c0 * ry0
    W.lever[i, 0, l] = rx
    W.lever[i, 1, l] = ry
    # link directions: the last link is the grasp's direction, the wrist point follows
    cb, sb = S.grasp_cos_sin[i, 0, l], S.grasp_cos_sin[i, 1, l]
    l1, l2, l3 = S.lengths[i, 0, l], S.lengths[i, 1, l], S.lengths[i, 2, l]
    cc2 = c0 * cb - s0 * sb
    ss2 = s0 * cb + c0 * sb
    wx = x0 + rx - l3 * cc2 - S.base[i, 0, l]
    wy = x1 + ry - l3 * ss2 - S.base[i, 1, l]
    r2 = wx * wx + wy * wy
    c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    bad = not (abs(c2) <= 1.0) or r2 == 0.0
    s2 = np.sqrt(max(1.0 - c2 * c2, 0.0))
    s2 = -s2 if wrap(qn1) < 0.0 else s2
    k1 = l1 + l2 * c2
    k2 = l2 * s2
    ir2 = 1.0 / r2
    cc0 = (wx * k1 + wy * k2) * ir2
    ss0 = (wy * k1 - wx * k2) * ir2
    cc1, ss1 = cc0 * c2 - ss0 * s2, ss0 * c2 + cc0 * s2
    W.trig[i, 0, l], W.trig[i, 1, l], W.trig[i, 2, l], W.trig[i, 3, l] = cc0, ss0, c2, s2
    # tip Jacobian: column j sums the levers of links k ≥ j
    j02, j12 = -l3 * ss2, l3 * cc2
    j01, j11 = j02 - l2 * ss1, j12 + l2 * cc1
    j00, j10 = j01 - l1 * ss0, j11 + l1 * cc0
    # inverse by cofactors (third row of J_tip is [1, 1, 1])
    co0, co1, co2 = j11 - j12, j12 - j10, j10 - j11
    det = j00 * co0 + j01 * co1 + j02 * co2
    bad = bad or not (abs(det) >= 1e-12) or not np.isfinite(det)
    rd = 1.0 / det
    i00, i01, i02 = co0 * rd, (j02 - j01) * rd, (j01 * j12 - j02 * j11) * rd
    i10, i11, i12 = co1 * rd, (j00 - j02) * rd, (j02 * j10 - j00 * j12) * rd
    i20, i21, i22 = co2 * rd, (j01 - j00) * rd, (j00 * j11 - j01 * j10) * rd
    W.bad[i, l] = 1.0 if bad else 0.0
    Jt, Ji = W.Jt, W.Jti
    Jt[i, 0, 0, l], Jt[i, 0, 1, l], Jt[i, 0, 2, l] = j00, j01, j02
    Jt[i, 1, 0, l], Jt[i, 1, 1, l], Jt[i, 1, 2, l] = j10, j11, j12
    Jt[i, 2, 0, l], Jt[i, 2, 1, l], Jt[i, 2, 2, l] = 1.0, 1.0, 1.0
    Ji[i, 0, 0, l], Ji[i, 0, 1, l], Ji[i, 0, 2, l] = i00, i01, i02
    Ji[i, 1, 0, l], Ji[i, 1, 1, l], Ji[i, 1, 2, l] = i10, i11, i12
    Ji[i, 2, 0, l], Ji[i, 2, 1, l], Ji[i, 2, 2, l] = i20, i21, i22
    # q̇_i = J_tip⁻¹ J_oi ẋ_o, J_oi ẋ_o = [v0 − ry v2, v1 + rx v2, v2]
    u0, u1 = v0 - ry * v2, v1 + rx * v2
    dq0 = i00 * u0 + i01 * u1 + i02 * v2
    dq1 = i10 * u0 + i11 * u1 + i12 * v2
    dq2 = i20 * u0 + i21 * u1 + i22 * v2
    W.dq[o, l], W.dq[o + 1, l], W.dq[o + 2, l] = dq0, dq1, dq2
    # absolute link rates and J̇_tip
    w0 = dq0
    w1 = w0 + dq1
    w2 = w1 + dq2
    d2x, d2y = -l3 * cc2 * w2, -l3 * ss2 * w2
    d1x, d1y = d2x - l2 * cc1 * w1, d2y - l2 * ss1 * w1
    d0x, d0y = d1x - l1 * cc0 * w0, d1y - l1 * ss0 * w0
    W.Jtd[i, 0, 0, l], W.Jtd[i, 0, 1, l], W.Jtd[i, 0, 2, l] = d0x, d1x, d2x
    W.Jtd[i, 1, 0, l], W.Jtd[i, 1, 1, l], W.Jtd[i, 1, 2, l] = d0y, d1y, d2y
    # M = Tᵀ N T, C = Tᵀ N' T with N_ab = H_ab cos(φa − φb) + δ_ab I_a, N'_ab = H_ab sin(φa − φb) ω_b
    H = S.lever_products
    k01, k02, k12 = cc0 * cc1 + ss0 * ss1, cc0 * cc2 + ss0 * ss2, cc1 * cc2 + ss1 * ss2
    n01, n02, n12 = ss0 * cc1 - cc0 * ss1, ss0 * cc2 - cc0 * ss2, ss1 * cc2 - cc1 * ss2
    N00 = H[i, 0, 0, l] + S.inertias[i, 0, l]
    N11 = H[i, 1, 1, l] + S.inertias[i, 1, l]
    N22 = H[i, 2, 2, l] + S.inertias[i, 2, l]
    N01, N02, N12 = H[i, 0, 1, l] * k01, H[i, 0, 2, l] * k02, H[i, 1, 2, l] * k12
    N10, N20, N21 = H[i, 1, 0, l] * k01, H[i, 2, 0, l] * k02, H[i, 2, 1, l] * k12
    Q01, Q02, Q12 = H[i, 0, 1, l] * n01 * w1, H[i, 0, 2, l] * n02 * w2, H[i, 1, 2, l] * n12 * w2
    Q10, Q20, Q21 = -H[i, 1, 0, l] * n01 * w0, -H[i, 2, 0, l] * n02 * w0, -H[i, 2, 1, l] * n12 * w1
    # suffix sums: (TᵀXT)_jk = Σ_{p≥j} Σ_{r≥k} X_pr
    M22 = N22
    M21 = N21 + N22
    M20 = N20 + M21
    M12 = N12 + N22
    M11 = N11 + N12 + M21
    M10 = N10 + N11 + N12 + M20
    M02 = N02 + M12
    M01 = N01 + N02 + M11
    M00 = N00 + N01 + N02 + M10
    C21 = Q21
    C20 = Q20 + Q21
    C12 = Q12
    C11 = Q12 + C21
    C10 = Q10 + Q12 + C20
    C02 = Q02 + C12
    C01 = Q01 + Q02 + C11
    C00 = Q01 + Q02 + C10
    Mi, Ci = W.M, W.C
    Mi[i, 0, 0, l], Mi[i, 0, 1, l], Mi[i, 0, 2, l] = M00, M01, M02
    Mi[i, 1, 0, l], Mi[i, 1, 1, l], Mi[i, 1, 2, l] = M10, M11, M12
    Mi[i, 2, 0, l], Mi[i, 2, 1, l], Mi[i, 2, 2, l] = M20, M21, M22
    Ci[i, 0, 0, l], Ci[i, 0, 1, l], Ci[i, 0, 2, l] = C00, C01, C02
    Ci[i, 1, 0, l], Ci[i, 1, 1, l], Ci[i, 1, 2, l] = C10, C11, C12
    Ci[i, 2, 0, l], Ci[i, 2, 1, l], Ci[i, 2, 2, l] = C20, C21, 0.0
    # gravity: g_j = −Σ_{k≥j} W_k (u⊥(φ_k)·g), W_k = m_k r_k + l_k Σ_{p>k} m_p
    gx, gy = S.gravity[0, l], S.gravity[1, l]
    m0, m1, m2 = S.masses[i, 0, l], S.masses[i, 1, l], S.masses[i, 2, l]
    W2 = m2 * S.com[i, 2, l]
    W1 = m1 * S.com[i, 1, l] + l2 * m2
    W0 = m0 * S.com[i, 0, l] + l1 * (m1 + m2)
    g2 = -W2 * (-ss2 * gx + cc2 * gy)
    g1 = g2 - W1 * (-ss1 * gx + cc1 * gy)
    g0 = g1 - W0 * (-ss0 * gx + cc0 * gy)
    W.g[i, 0, l], W.g[i, 1, l], W.g[i, 2, l] = g0, g1, g2
    W.bias[i, 0, l] = C00 * dq0 + C01 * dq1 + C02 * dq2 + g0
    W.bias[i, 1, l] = C10 * dq0 + C11 * dq1 + C12 * dq2 + g1
    W.bias[i, 2, l] = C20 * dq0 + C21 * dq1 + g2
    # M⁻¹ by cofactors (M symmetric)
    e00 = M11 * M22 - M12 * M21
    e01 = M02 * M21 - M01 * M22
    e02 = M01 * M12 - M02 * M11
    e11 = M00 * M22 - M02 * M20
    e12 = M02 * M10 - M00 * M12
    e22 = M00 * M11 - M01 * M10
    rm = 1.0 / (M00 * e00 + M01 * (M12 * M20 - M10 * M22) + M02 * (M10 * M21 - M11 * M20))
    e00, e01, e02, e11, e12, e22 = e00 * rm, e01 * rm, e02 * rm, e11 * rm, e12 * rm, e22 * rm
    Mv = W.Minv
    Mv[i, 0, 0, l], Mv[i, 0, 1, l], Mv[i, 0, 2, l] = e00, e01, e02
    Mv[i, 1, 0, l], Mv[i, 1, 1, l], Mv[i, 1, 2, l] = e01, e11, e12
    Mv[i, 2, 0, l], Mv[i, 2, 1, l], Mv[i, 2, 2, l] = e02, e12, e22
    # J M⁻¹ Jᵀ (symmetric); rows of J: (j00 j01 j02), (j10 j11 j12), (1 1 1)
    p00 = e00 * j00 + e01 * j01 + e02 * j02
    p10 = e01 * j00 + e11 * j01 + e12 * j02
    p20 = e02 * j00 + e12 * j01 + e22 * j02
    p01 = e00 * j10 + e01 * j11 + e02 * j12
    p11 = e01 * j10 + e11 * j11 + e12 * j12
    p21 = e02 * j10 + e12 * j11 + e22 * j12
    p02 = e00 + e01 + e02
    p12 = e01 + e11 + e12
    p22 = e02 + e12 + e22
    sa00 = j00 * p00 + j01 * p10 + j02 * p20
    sa01 = j00 * p01 + j01 * p11 + j02 * p21
    sa02 = j00 * p02 + j01 * p12 + j02 * p22
    sa11 = j10 * p01 + j11 * p11 + j12 * p21
    sa12 = j10 * p02 + j11 * p12 + j12 * p22
    sa22 = p02 + p12 + p22
    JM = W.JMJ
    JM[i, 0, 0, l], JM[i, 0, 1, l], JM[i, 0, 2, l] = sa00, sa01, sa02
    JM[i, 1, 0, l], JM[i, 1, 1, l], JM[i, 1, 2, l] = sa01, sa11, sa12
    JM[i, 2, 0, l], JM[i, 2, 1, l], JM[i, 2, 2, l] = sa02, sa12, sa22
    # Φ̇θ̇ of arm i: J̇_oi ẋ_o − J̇_tip q̇_i, J̇_oi ẋ_o = [−R r_i φ̇²; 0]
    wo2 = v2 * v2
    W.vel_product[i, 0, l] = -(d0x * dq0 + d1x * dq1 + d2x * dq2) - rx * wo2
    W.vel_product[i, 1, l] = -(d0y * dq0 + d1y * dq1 + d2y * dq2) - ry * wo2
    W.vel_product[i, 2, l] = 0.0
    # friction −(viscous q̇ + coulomb tanh(q̇/v_s)) (SPEC §4)
    ivs = 1.0 / S.coulomb_velocity[i, l]
    W.friction[i, 0, l] = -(S.viscous[i, 0, l] * dq0 + S.coulomb[i, 0, l] * tanh(dq0 * ivs))
    W.friction[i, 1, l] = -(S.viscous[i, 1, l] * dq1 + S.coulomb[i, 1, l] * tanh(dq1 * ivs))
    W.friction[i, 2, l] = -(S.viscous[i, 2, l] * dq2 + S.coulomb[i, 2, l] * tanh(dq2 * ivs))


@njit(cache=True, inline="always", error_model="numpy")
def _joint_angles_lane(S, W, i, l, x2, q_near, q_out):
    """Joint angles of arm ``i`` from its link directions, each in the revolution of ``q_near``."""
    o = 3 * i
    bt = S.base[i, 2, l]
    q1 = np.arctan2(W.trig[i, 1, l], W.trig[i, 0, l]) - bt
    q2 = np.arctan2(W.trig[i, 3, l], W.trig[i, 2, l])
    q3 = x2 + S.grasp[i, 2, l] - bt - q1 - q2
    q_out[o, l] = q_near[o, l] + wrap(q1 - q_near[o, l])
    q_out[o + 1, l] = q_near[o + 1, l] + wrap(q2 - q_near[o + 1, l])
    q_out[o + 2, l] = q_near[o + 2, l] + wrap(q3 - q_near[o + 2, l])


@lane_kernel
def chain(S, W, x, v, q_near, bad):
    """Joint state holding the object at ``(x, v)`` (eq. 1) and every arm's terms, for every lane.

    ``q_near`` (n_q, L) gives each arm's elbow branch. ``bad[l]`` becomes 1 where a grasp
    is out of reach or an arm singular. The joint angles themselves: :func:`joint_angles`.
    """
    m, L = S.base.shape[0], S.base.shape[2]
    for i in range(m):
        for l in range(L):
            s0, c0 = sincos(x[2, l])
            _arm_lane(S, W, i, l, x[0, l], x[1, l], s0, c0, v[0, l], v[1, l], v[2, l], q_near[3 * i + 1, l])
    for l in range(L):
        b = 0.0
        for i in range(m):
            b = max(b, W.bad[i, l])
        bad[l] = b


@lane_kernel
def joint_angles(S, W, x, q_near):
    """The joint angles of the chain state in ``W`` into ``W.q``, each in the revolution of ``q_near``."""
    m, L = S.base.shape[0], S.base.shape[2]
    for i in range(m):
        for l in range(L):
            _joint_angles_lane(S, W, i, l, x[2, l], q_near, W.q)


@lane_kernel
def dynamics_factor(S, W, bad):
    """Assemble and factorise ``Φ M⁻¹ Φᵀ`` at the chain state in ``W`` (``bad[l]`` = 1 if singular).

    Block (i, j): the object coupling ``J_oi M_o⁻¹ J_ojᵀ``, ``J_oi = [[1, 0, −r_y], [0, 1, r_x],
    [0, 0, 1]]``, plus ``J_tip M_i⁻¹ J_tipᵀ`` on the diagonal.
    """
    m, L = S.base.shape[0], S.base.shape[2]
    Sc = W.schur
    for i in range(m):
        for j in range(m):
            oi, oj = 3 * i, 3 * j
            same = 1.0 if i == j else 0.0
            for l in range(L):
                imo, iIo = 1.0 / S.object_mass[l], 1.0 / S.object_inertia[l]
                rxi, ryi = W.lever[i, 0, l], W.lever[i, 1, l]
                rxj, ryj = W.lever[j, 0, l], W.lever[j, 1, l]
                Sc[oi, oj, l] = imo + ryi * ryj * iIo + same * W.JMJ[i, 0, 0, l]
                Sc[oi, oj + 1, l] = -ryi * rxj * iIo + same * W.JMJ[i, 0, 1, l]
                Sc[oi, oj + 2, l] = -ryi * iIo + same * W.JMJ[i, 0, 2, l]
                Sc[oi + 1, oj, l] = -rxi * ryj * iIo + same * W.JMJ[i, 1, 0, l]
                Sc[oi + 1, oj + 1, l] = imo + rxi * rxj * iIo + same * W.JMJ[i, 1, 1, l]
                Sc[oi + 1, oj + 2, l] = rxi * iIo + same * W.JMJ[i, 1, 2, l]
                Sc[oi + 2, oj, l] = -ryj * iIo + same * W.JMJ[i, 2, 0, l]
                Sc[oi + 2, oj + 1, l] = rxj * iIo + same * W.JMJ[i, 2, 1, l]
                Sc[oi + 2, oj + 2, l] = iIo + same * W.JMJ[i, 2, 2, l]
    for l in range(L):
        bad[l] = 0.0
    spd_factor(Sc, 3 * m, bad)


@njit(cache=True, inline="always", error_model="numpy")
def actuator(tau, dead):
    """The torque an actuator with deadzone ``dead`` delivers for ``tau``: ``sign(τ) max(|τ| − d, 0)``
    (exactly ``tau`` when ``dead`` is 0; :func:`coopmanip.plant.actuator_torque`)."""
    return np.copysign(max(abs(tau) - dead, 0.0), tau)


@lane_kernel
def dynamics_solve(S, W, tau, td, ddx, h):
    """``ẍ_o`` and the wrenches ``h`` under the commanded ``tau`` (through each actuator's deadzone)
    ``+ τ_d`` (+ friction) at the factorised state in ``W``.

    ``f_i = τ_a + τ_d + τ_f − C q̇ − g``; ``rhs_i = −Φ̇θ̇_i − (J_oi M_o⁻¹ f_o − J_tip M_i⁻¹ f_i)`` with
    ``f_o = m_o g``; then ``ẍ_o = M_o⁻¹ (f_o + Σ J_oiᵀ h_i)``.
    """
    m, L = S.base.shape[0], S.base.shape[2]
    r = W.rhs
    for i in range(m):
        o = 3 * i
        for l in range(L):
            f0 = actuator(tau[o, l], S.deadzone[i, 0, l]) + td[o, l] + W.friction[i, 0, l] - W.bias[i, 0, l]
            f1 = actuator(tau[o + 1, l], S.deadzone[i, 1, l]) + td[o + 1, l] + W.friction[i, 1, l] - W.bias[i, 1, l]
            f2 = actuator(tau[o + 2, l], S.deadzone[i, 2, l]) + td[o + 2, l] + W.friction[i, 2, l] - W.bias[i, 2, l]
            a0 = W.Minv[i, 0, 0, l] * f0 + W.Minv[i, 0, 1, l] * f1 + W.Minv[i, 0, 2, l] * f2
            a1 = W.Minv[i, 1, 0, l] * f0 + W.Minv[i, 1, 1, l] * f1 + W.Minv[i, 1, 2, l] * f2
            a2 = W.Minv[i, 2, 0, l] * f0 + W.Minv[i, 2, 1, l] * f1 + W.Minv[i, 2, 2, l] * f2
            ja0 = W.Jt[i, 0, 0, l] * a0 + W.Jt[i, 0, 1, l] * a1 + W.Jt[i, 0, 2, l] * a2
            ja1 = W.Jt[i, 1, 0, l] * a0 + W.Jt[i, 1, 1, l] * a1 + W.Jt[i, 1, 2, l] * a2
            r[o, l] = -W.vel_product[i, 0, l] - (S.gravity[0, l] - ja0)
            r[o + 1, l] = -W.vel_product[i, 1, l] - (S.gravity[1, l] - ja1)
            r[o + 2, l] = -W.vel_product[i, 2, l] + (a0 + a1 + a2)
    spd_substitute(W.schur, r, 3 * m)
    for l in range(L):
        mo = S.object_mass[l]
        f0, f1, f2 = mo * S.gravity[0, l], mo * S.gravity[1, l], 0.0
        for i in range(m):
            h0, h1, h2 = r[3 * i, l], r[3 * i + 1, l], r[3 * i + 2, l]
            f0 += h0
            f1 += h1
            f2 += -W.lever[i, 1, l] * h0 + W.lever[i, 0, l] * h1 + h2
            h[3 * i, l], h[3 * i + 1, l], h[3 * i + 2, l] = h0, h1, h2
        ddx[0, l] = f0 / mo
        ddx[1, l] = f1 / mo
        ddx[2, l] = f2 / S.object_inertia[l]


@lane_kernel
def disturbance(D, shared, t, td):
    """``τ_d(t)`` for every lane: ``a_j e(t) (sin ω_j t cos φ_j + cos ω_j t sin φ_j)``.

    With ``shared`` (every lane has the same ω_j, t_c and w) the time functions are formed
    once; the arithmetic is the same either way, so a lane's value does not depend on it.
    """
    nq, L = D.amplitude.shape[0], D.amplitude.shape[1]
    if shared:
        env = np.exp(-((t - D.center[0]) ** 2) / D.width[0])
        for j in range(nq):
            wt = D.frequency[j, 0] * t
            st, ct = np.sin(wt), np.cos(wt)
            for l in range(L):
                td[j, l] = D.amplitude[j, l] * env * (st * D.cos_phase[j, l] + ct * D.sin_phase[j, l])
    else:
        for l in range(L):
            env = np.exp(-((t - D.center[l]) ** 2) / D.width[l])
            for j in range(nq):
                wt = D.frequency[j, l] * t
                td[j, l] = D.amplitude[j, l] * env * (np.sin(wt) * D.cos_phase[j, l] + np.cos(wt) * D.sin_phase[j, l])

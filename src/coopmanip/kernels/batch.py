"""Batched closed loop in structure-of-arrays form: blocks of samples advanced in lock-step.

The same closed loop as :func:`coopmanip.kernels.loop.run_batch` (plant RK4, digital
controller, indexes of SPEC §2), reorganised for throughput. Samples are taken in
blocks of ``NB``; every per-sample scalar of :mod:`coopmanip.kernels.chain` and
:mod:`coopmanip.kernels.control` becomes a row of ``NB`` lanes, and every statement
a loop over the lanes (innermost, contiguous, branch-free), which LLVM turns into
AVX2 code. Blocks run in parallel (``numba.prange``). No fast-math flags: the lane loops
vectorise without them, and with them a freshly compiled kernel and the same kernel
loaded from numba's cache rounded differently (a campaign's results must not depend on
which process compiled the kernel).

Equations are those of the scalar kernels:

* chain state (eq. 1) by the closed-form 3R inverse kinematics, arm terms ``M, C, g``;
* constrained dynamics by the Schur complement ``(Φ M⁻¹ Φᵀ) h = −Φ̇θ̇ − Φ M⁻¹ f``,
  which is symmetric positive definite, so it is eliminated without pivoting;
* the controller of :func:`coopmanip.kernels.control.control_step`: reduced model
  ``M̄, C̄, ḡ``, computed-torque / game-theory (eqs. 25, 28) / quasi-LPV law, motion
  force (eq. 6 or the minimum-norm eq. 11) and the squeeze integral law (eqs. 13–16).
  ``X(ρ)`` and ``L Lᵀ`` are positive definite and eliminated without pivoting; the
  small general system for ``λ_Sn`` (eq. 14) is solved per sample with pivoting;
* the disturbance ``a_j exp(−(t − t_c)²/w) sin(ω_j t + φ_j)`` (paper §6), evaluated as
  ``a_j e(t) (sin ω_j t cos φ_j + cos ω_j t sin φ_j)`` with the time functions formed
  once per block when every sample shares ``ω_j, t_c, w``.

Sine, cosine and tanh are evaluated by polynomial kernels (fdlibm's minimax sine and
cosine after a reduction by π/2; tanh from a Taylor exponential with exact power-of-two
scaling) so that they vectorise; each is accurate to a few ulps. A sample that fails
(grasp out of reach, non-finite state, joint speed limit) gets the status and step of
the scalar kernel, its indexes stop accumulating, and its lanes are reset to the initial
state so that they stay finite while the rest of its block runs on.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from coopmanip.kernels.chain import (
    ARM_STRIDE, O_BASE, O_COM, O_COUL, O_GRASP, O_GRASP_CS, O_H, O_INERTIA, O_LEN, O_MASS, O_VISC,
    STATUS_NONFINITE, STATUS_OK, STATUS_SPEED, STATUS_UNREACHABLE, TWO_PI, solve_inplace,
)
from coopmanip.kernels.control import (
    BASIS_PAPER, CF_DT, CF_KD, CF_KP, CF_RINV, CF_SQ, CF_T11INV, CF_T12, CI_BASIS, CI_LAW,
    CI_LISTS, CI_NC, CI_NP, CI_NU, CI_SQ, LAW_COMPUTED_TORQUE, LAW_GAME, quintic,
)
from coopmanip.kernels.loop import IX_EHOS, IX_ETAU, IX_FINAL_ERR, IX_L2SQ, IX_RATE, IX_RHO, N_INDEX, sensor_noise

__all__ = ["NB", "run_batch_simd"]

#: lanes per block (4 AVX2 vectors of doubles)
NB = 32

# per-arm slots of a chain work array A[i, slot, lane]
S_Q, S_DQ, S_JT, S_JTD, S_M, S_C, S_G, S_JTI, S_LEV = 0, 3, 6, 15, 24, 33, 42, 45, 54
S_MINV, S_SA, S_PD, S_BIAS, S_TF, S_BAD, S_TRIG, S_RHS = 56, 65, 74, 77, 80, 83, 84, 88
S_BQ, S_BQD, S_GG, S_TAU, S_HO = 91, 100, 109, 118, 121
NS_ARM = 124

# global slots of the controller array CG[slot, lane]
G_MBAR, G_CBAR, G_GBAR, G_DDXC, G_TV1, G_U, G_BAD = 0, 9, 18, 21, 24, 27, 30
NS_G = 31

PIO2_1 = 1.57079632673412561417e00  # fdlibm: first 33 bits of π/2
PIO2_1T = 6.07710050650619224932e-11  # π/2 − PIO2_1
INV_PIO2 = 6.36619772367581382433e-01
LN2 = 0.6931471805599453


@njit(cache=True, inline="always", error_model="numpy")
def _wrap(a):
    return a - TWO_PI * np.floor((a + np.pi) / TWO_PI)


@njit(cache=True, inline="always", error_model="numpy")
def _sincos(x):
    """``(sin x, cos x)``: reduction by π/2 (Cody–Waite, two parts) and fdlibm's kernels on [−π/4, π/4]."""
    k = np.floor(x * INV_PIO2 + 0.5)
    r = (x - k * PIO2_1) - k * PIO2_1T
    z = r * r
    s = r + r * z * (-1.66666666666666324348e-01 + z * (8.33333333332248946124e-03 + z * (
        -1.98412698298579493134e-04 + z * (2.75573137070700676789e-06 + z * (
            -2.50507602534068634195e-08 + z * 1.58969099521155010221e-10)))))
    c = 1.0 - 0.5 * z + z * z * (4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03 + z * (
        2.48015872894767294178e-05 + z * (-2.75573143513906633035e-07 + z * (
            2.08757232129817482790e-09 + z * -1.13596475577881948265e-11)))))
    n = k - 4.0 * np.floor(0.25 * k)  # quadrant 0..3
    sn = s if n == 0.0 else (c if n == 1.0 else (-s if n == 2.0 else -c))
    cn = c if n == 0.0 else (-s if n == 1.0 else (-c if n == 2.0 else s))
    return sn, cn


@njit(cache=True, inline="always", error_model="numpy")
def _tanh(x):
    """``tanh x = sign(x) (1 − e)/(1 + e)``, ``e = exp(−2|x|)`` (|x| clipped at 20, where tanh = 1 in double)."""
    y = min(2.0 * abs(x), 40.0)
    kf = np.floor(y * (1.0 / LN2) + 0.5)
    r = kf * LN2 - y  # e = 2^−k e^r, |r| ≤ ln2/2
    p = 1.0 / 6227020800.0  # Taylor series of e^r to r^13, Horner form
    p = 1.0 / 479001600.0 + r * p
    p = 1.0 / 39916800.0 + r * p
    p = 1.0 / 3628800.0 + r * p
    p = 1.0 / 362880.0 + r * p
    p = 1.0 / 40320.0 + r * p
    p = 1.0 / 5040.0 + r * p
    p = 1.0 / 720.0 + r * p
    p = 1.0 / 120.0 + r * p
    p = 1.0 / 24.0 + r * p
    p = 1.0 / 6.0 + r * p
    p = 0.5 + r * p
    p = 1.0 + r * p
    p = 1.0 + r * p
    k = np.int32(kf)
    p = p * (0.5 if (k & 1) != 0 else 1.0)
    p = p * (0.25 if (k & 2) != 0 else 1.0)
    p = p * (0.0625 if (k & 4) != 0 else 1.0)
    p = p * (0.00390625 if (k & 8) != 0 else 1.0)
    p = p * (1.52587890625e-05 if (k & 16) != 0 else 1.0)
    p = p * (2.3283064365386963e-10 if (k & 32) != 0 else 1.0)
    t = (1.0 - p) / (1.0 + p)
    return t if x >= 0.0 else -t


@njit(cache=True, error_model="numpy")
def _chain_arm(P, A, i, m, x, v, qn, with_q):
    """Arm ``i`` of :func:`coopmanip.kernels.chain.chain_state` for every lane, plus what the
    constrained dynamics needs of it: ``M⁻¹``, ``J M⁻¹ Jᵀ``, ``J̇_oi ẋ_o − J̇_tip q̇``, ``C q̇ + g``, friction."""
    a = ARM_STRIDE * i
    g0 = ARM_STRIDE * m
    o = 3 * i
    for l in range(NB):
        x0, x1, v0, v1, v2 = x[0, l], x[1, l], v[0, l], v[1, l], v[2, l]
        s0, c0 = _sincos(x[2, l])
        gx, gy, vs = P[g0 + 3, l], P[g0 + 4, l], P[g0, l]
        rx0, ry0 = P[a + O_GRASP, l], P[a + O_GRASP + 1, l]
        rx = c0 * rx0 - s0 * ry0
        ry = s0 * rx0 + c0 * ry0
        A[i, S_LEV, l] = rx
        A[i, S_LEV + 1, l] = ry
        # link directions (closed-form IK)
        cb, sb = P[a + O_GRASP_CS, l], P[a + O_GRASP_CS + 1, l]
        l1, l2, l3 = P[a + O_LEN, l], P[a + O_LEN + 1, l], P[a + O_LEN + 2, l]
        c3 = c0 * cb - s0 * sb
        s3 = s0 * cb + c0 * sb
        wx = x0 + c0 * rx0 - s0 * ry0 - l3 * c3 - P[a + O_BASE, l]
        wy = x1 + s0 * rx0 + c0 * ry0 - l3 * s3 - P[a + O_BASE + 1, l]
        r2 = wx * wx + wy * wy
        c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        bad = not (abs(c2) <= 1.0) or r2 == 0.0
        s2 = np.sqrt(max(1.0 - c2 * c2, 0.0))
        if _wrap(qn[o + 1, l]) < 0.0:
            s2 = -s2
        k1 = l1 + l2 * c2
        k2 = l2 * s2
        ir2 = 1.0 / r2
        c1 = (wx * k1 + wy * k2) * ir2
        s1 = (wy * k1 - wx * k2) * ir2
        cc0, ss0 = c1, s1
        cc1, ss1 = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2
        cc2, ss2 = c3, s3
        A[i, S_TRIG, l] = c1
        A[i, S_TRIG + 1, l] = s1
        A[i, S_TRIG + 2, l] = c2
        A[i, S_TRIG + 3, l] = s2
        # tip Jacobian: column j sums the levers of links k ≥ j
        j02 = -l3 * ss2
        j12 = l3 * cc2
        j01 = j02 - l2 * ss1
        j11 = j12 + l2 * cc1
        j00 = j01 - l1 * ss0
        j10 = j11 + l1 * cc0
        # inverse by cofactors (third row of J is [1, 1, 1])
        co0 = j11 - j12
        co1 = j12 - j10
        co2 = j10 - j11
        det = j00 * co0 + j01 * co1 + j02 * co2
        bad = bad or not (abs(det) >= 1e-12) or not np.isfinite(det)
        rd = 1.0 / det
        i00, i01, i02 = co0 * rd, (j02 - j01) * rd, (j01 * j12 - j02 * j11) * rd
        i10, i11, i12 = co1 * rd, (j00 - j02) * rd, (j02 * j10 - j00 * j12) * rd
        i20, i21, i22 = co2 * rd, (j01 - j00) * rd, (j00 * j11 - j01 * j10) * rd
        A[i, S_BAD, l] = 1.0 if bad else 0.0
        A[i, S_JT + 0, l], A[i, S_JT + 1, l], A[i, S_JT + 2, l] = j00, j01, j02
        A[i, S_JT + 3, l], A[i, S_JT + 4, l], A[i, S_JT + 5, l] = j10, j11, j12
        A[i, S_JT + 6, l], A[i, S_JT + 7, l], A[i, S_JT + 8, l] = 1.0, 1.0, 1.0
        A[i, S_JTI + 0, l], A[i, S_JTI + 1, l], A[i, S_JTI + 2, l] = i00, i01, i02
        A[i, S_JTI + 3, l], A[i, S_JTI + 4, l], A[i, S_JTI + 5, l] = i10, i11, i12
        A[i, S_JTI + 6, l], A[i, S_JTI + 7, l], A[i, S_JTI + 8, l] = i20, i21, i22
        # q̇_i = J_tip⁻¹ J_oi ẋ_o
        u0, u1, u2 = v0 - ry * v2, v1 + rx * v2, v2
        dq0 = i00 * u0 + i01 * u1 + i02 * u2
        dq1 = i10 * u0 + i11 * u1 + i12 * u2
        dq2 = i20 * u0 + i21 * u1 + i22 * u2
        A[i, S_DQ, l], A[i, S_DQ + 1, l], A[i, S_DQ + 2, l] = dq0, dq1, dq2
        # arm terms: absolute rates, J̇_tip, M = Tᵀ N T, C = Tᵀ N' T, g
        w0 = dq0
        w1 = w0 + dq1
        w2 = w1 + dq2
        d2x = -l3 * cc2 * w2
        d2y = -l3 * ss2 * w2
        d1x = d2x - l2 * cc1 * w1
        d1y = d2y - l2 * ss1 * w1
        d0x = d1x - l1 * cc0 * w0
        d0y = d1y - l1 * ss0 * w0
        A[i, S_JTD + 0, l], A[i, S_JTD + 1, l], A[i, S_JTD + 2, l] = d0x, d1x, d2x
        A[i, S_JTD + 3, l], A[i, S_JTD + 4, l], A[i, S_JTD + 5, l] = d0y, d1y, d2y
        A[i, S_JTD + 6, l], A[i, S_JTD + 7, l], A[i, S_JTD + 8, l] = 0.0, 0.0, 0.0
        H00, H01, H02 = P[a + O_H, l], P[a + O_H + 1, l], P[a + O_H + 2, l]
        H10, H11, H12 = P[a + O_H + 3, l], P[a + O_H + 4, l], P[a + O_H + 5, l]
        H20, H21, H22 = P[a + O_H + 6, l], P[a + O_H + 7, l], P[a + O_H + 8, l]
        # cos and sin of link-angle differences
        k01 = cc0 * cc1 + ss0 * ss1
        k02 = cc0 * cc2 + ss0 * ss2
        k12 = cc1 * cc2 + ss1 * ss2
        n01 = ss0 * cc1 - cc0 * ss1  # sin(φ0 − φ1)
        n02 = ss0 * cc2 - cc0 * ss2
        n12 = ss1 * cc2 - cc1 * ss2
        N00 = H00 + P[a + O_INERTIA, l]
        N11 = H11 + P[a + O_INERTIA + 1, l]
        N22 = H22 + P[a + O_INERTIA + 2, l]
        N01, N02, N12 = H01 * k01, H02 * k02, H12 * k12
        N10, N20, N21 = H10 * k01, H20 * k02, H21 * k12
        # N'_pr = H_pr sin(φp − φr) ω_r (diagonal zero)
        Q01, Q02, Q12 = H01 * n01 * w1, H02 * n02 * w2, H12 * n12 * w2
        Q10, Q20, Q21 = -H10 * n01 * w0, -H20 * n02 * w0, -H21 * n12 * w1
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
        C22 = 0.0
        C21 = Q21
        C20 = Q20 + Q21
        C12 = Q12
        C11 = Q12 + C21
        C10 = Q10 + Q12 + C20
        C02 = Q02 + C12
        C01 = Q01 + Q02 + C11
        C00 = Q01 + Q02 + C10
        A[i, S_M + 0, l], A[i, S_M + 1, l], A[i, S_M + 2, l] = M00, M01, M02
        A[i, S_M + 3, l], A[i, S_M + 4, l], A[i, S_M + 5, l] = M10, M11, M12
        A[i, S_M + 6, l], A[i, S_M + 7, l], A[i, S_M + 8, l] = M20, M21, M22
        A[i, S_C + 0, l], A[i, S_C + 1, l], A[i, S_C + 2, l] = C00, C01, C02
        A[i, S_C + 3, l], A[i, S_C + 4, l], A[i, S_C + 5, l] = C10, C11, C12
        A[i, S_C + 6, l], A[i, S_C + 7, l], A[i, S_C + 8, l] = C20, C21, C22
        # gravity
        m0, m1, m2 = P[a + O_MASS, l], P[a + O_MASS + 1, l], P[a + O_MASS + 2, l]
        W2 = m2 * P[a + O_COM + 2, l]
        W1 = m1 * P[a + O_COM + 1, l] + l2 * m2
        W0 = m0 * P[a + O_COM, l] + l1 * (m1 + m2)
        g2 = -W2 * (-ss2 * gx + cc2 * gy)
        g1 = g2 - W1 * (-ss1 * gx + cc1 * gy)
        g0_ = g1 - W0 * (-ss0 * gx + cc0 * gy)
        A[i, S_G, l], A[i, S_G + 1, l], A[i, S_G + 2, l] = g0_, g1, g2
        A[i, S_BIAS, l] = C00 * dq0 + C01 * dq1 + C02 * dq2 + g0_
        A[i, S_BIAS + 1, l] = C10 * dq0 + C11 * dq1 + C12 * dq2 + g1
        A[i, S_BIAS + 2, l] = C20 * dq0 + C21 * dq1 + C22 * dq2 + g2
        # M⁻¹ by cofactors (M symmetric)
        e00 = M11 * M22 - M12 * M21
        e01 = M02 * M21 - M01 * M22
        e02 = M01 * M12 - M02 * M11
        e11 = M00 * M22 - M02 * M20
        e12 = M02 * M10 - M00 * M12
        e22 = M00 * M11 - M01 * M10
        rm = 1.0 / (M00 * e00 + M01 * (M12 * M20 - M10 * M22) + M02 * (M10 * M21 - M11 * M20))
        e00, e01, e02, e11, e12, e22 = e00 * rm, e01 * rm, e02 * rm, e11 * rm, e12 * rm, e22 * rm
        A[i, S_MINV + 0, l], A[i, S_MINV + 1, l], A[i, S_MINV + 2, l] = e00, e01, e02
        A[i, S_MINV + 3, l], A[i, S_MINV + 4, l], A[i, S_MINV + 5, l] = e01, e11, e12
        A[i, S_MINV + 6, l], A[i, S_MINV + 7, l], A[i, S_MINV + 8, l] = e02, e12, e22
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
        A[i, S_SA + 0, l], A[i, S_SA + 1, l], A[i, S_SA + 2, l] = sa00, sa01, sa02
        A[i, S_SA + 3, l], A[i, S_SA + 4, l], A[i, S_SA + 5, l] = sa01, sa11, sa12
        A[i, S_SA + 6, l], A[i, S_SA + 7, l], A[i, S_SA + 8, l] = sa02, sa12, sa22
        # J̇_oi ẋ_o − J̇_tip q̇_i
        wo2 = v2 * v2
        A[i, S_PD, l] = -(d0x * dq0 + d1x * dq1 + d2x * dq2) - rx * wo2
        A[i, S_PD + 1, l] = -(d0y * dq0 + d1y * dq1 + d2y * dq2) - ry * wo2
        A[i, S_PD + 2, l] = 0.0
        # friction −(viscous q̇ + coulomb tanh(q̇/v_s)) (SPEC §4)
        ivs = 1.0 / vs
        A[i, S_TF, l] = -(P[a + O_VISC, l] * dq0 + P[a + O_COUL, l] * _tanh(dq0 * ivs))
        A[i, S_TF + 1, l] = -(P[a + O_VISC + 1, l] * dq1 + P[a + O_COUL + 1, l] * _tanh(dq1 * ivs))
        A[i, S_TF + 2, l] = -(P[a + O_VISC + 2, l] * dq2 + P[a + O_COUL + 2, l] * _tanh(dq2 * ivs))


@njit(cache=True, error_model="numpy")
def _joint_angles(P, A, i, qn, q_out):
    """Joint angles q1, q2 of arm ``i`` from the link directions (``_joint_wrap`` puts them in ``q_near``'s revolution)."""
    a = ARM_STRIDE * i
    for l in range(NB):
        c1, s1, c2, s2 = A[i, S_TRIG, l], A[i, S_TRIG + 1, l], A[i, S_TRIG + 2, l], A[i, S_TRIG + 3, l]
        bt = P[a + O_BASE + 2, l]
        q1 = np.arctan2(s1, c1) - bt
        q2 = np.arctan2(s2, c2)
        A[i, S_Q, l] = q1
        A[i, S_Q + 1, l] = q2


@njit(cache=True, error_model="numpy")
def _joint_wrap(P, A, i, x, qn, q_out):
    a = ARM_STRIDE * i
    o = 3 * i
    for l in range(NB):
        q1, q2 = A[i, S_Q, l], A[i, S_Q + 1, l]
        q3 = x[2, l] + P[a + O_GRASP + 2, l] - P[a + O_BASE + 2, l] - q1 - q2
        q_out[o, l] = qn[o, l] + _wrap(q1 - qn[o, l])
        q_out[o + 1, l] = qn[o + 1, l] + _wrap(q2 - qn[o + 1, l])
        q_out[o + 2, l] = qn[o + 2, l] + _wrap(q3 - qn[o + 2, l])


@njit(cache=True, error_model="numpy")
def _chain(P, A, m, x, v, qn, with_q, q_out, bad):
    """:func:`coopmanip.kernels.chain.chain_state` for every lane; ``bad[l]`` = 1 where it fails."""
    for l in range(NB):
        bad[l] = 0.0
    for i in range(m):
        _chain_arm(P, A, i, m, x, v, qn, with_q)
        for l in range(NB):
            bad[l] = max(bad[l], A[i, S_BAD, l])
    if with_q:
        for i in range(m):
            _joint_angles(P, A, i, qn, q_out)
            _joint_wrap(P, A, i, x, qn, q_out)


@njit(cache=True, error_model="numpy")
def _spd_solve(S, r, n, piv, bad):
    """``S y = r`` (n × n leading block per lane) by elimination without pivoting (S positive definite).

    ``y`` is left in ``r``; ``bad[l]`` becomes 1 where a pivot is zero.
    """
    for k in range(n):
        for l in range(NB):
            d = S[k, k, l]
            if d == 0.0:
                bad[l] = 1.0
            piv[l] = 1.0 / d
        for i in range(k + 1, n):
            for l in range(NB):
                f = S[i, k, l] * piv[l]
                S[i, k, l] = f
                r[i, l] -= f * r[k, l]
            for j in range(k + 1, n):
                for l in range(NB):
                    S[i, j, l] -= S[i, k, l] * S[k, j, l]
    for k in range(n - 1, -1, -1):
        for j in range(k + 1, n):
            for l in range(NB):
                r[k, l] -= S[k, j, l] * r[j, l]
        for l in range(NB):
            r[k, l] = r[k, l] / S[k, k, l]


@njit(cache=True, error_model="numpy")
def _rhs_arm(P, A, i, m, tau, td):
    """``−Φ̇θ̇ − Φ M⁻¹ f`` for arm ``i`` with ``f = τ + τ_d + τ_f − C q̇ − g``."""
    g0 = ARM_STRIDE * m
    o = 3 * i
    for l in range(NB):
        f0 = tau[o, l] + td[o, l] + A[i, S_TF, l] - A[i, S_BIAS, l]
        f1 = tau[o + 1, l] + td[o + 1, l] + A[i, S_TF + 1, l] - A[i, S_BIAS + 1, l]
        f2 = tau[o + 2, l] + td[o + 2, l] + A[i, S_TF + 2, l] - A[i, S_BIAS + 2, l]
        a0 = A[i, S_MINV, l] * f0 + A[i, S_MINV + 1, l] * f1 + A[i, S_MINV + 2, l] * f2
        a1 = A[i, S_MINV + 3, l] * f0 + A[i, S_MINV + 4, l] * f1 + A[i, S_MINV + 5, l] * f2
        a2 = A[i, S_MINV + 6, l] * f0 + A[i, S_MINV + 7, l] * f1 + A[i, S_MINV + 8, l] * f2
        ja0 = A[i, S_JT, l] * a0 + A[i, S_JT + 1, l] * a1 + A[i, S_JT + 2, l] * a2
        ja1 = A[i, S_JT + 3, l] * a0 + A[i, S_JT + 4, l] * a1 + A[i, S_JT + 5, l] * a2
        ja2 = a0 + a1 + a2
        A[i, S_RHS, l] = -A[i, S_PD, l] - (P[g0 + 3, l] - ja0)
        A[i, S_RHS + 1, l] = -A[i, S_PD + 1, l] - (P[g0 + 4, l] - ja1)
        A[i, S_RHS + 2, l] = -A[i, S_PD + 2, l] + ja2


@njit(cache=True, error_model="numpy")
def _schur_block(P, A, i, j, m, S):
    """Block (i, j) of ``Φ M⁻¹ Φᵀ``: object coupling ``J_oi M_o⁻¹ J_ojᵀ`` plus, for i = j, ``J M_i⁻¹ Jᵀ``."""
    g0 = ARM_STRIDE * m
    oi, oj = 3 * i, 3 * j
    same = 1.0 if i == j else 0.0
    for l in range(NB):
        imo, iIo = 1.0 / P[g0 + 1, l], 1.0 / P[g0 + 2, l]
        rxi, ryi = A[i, S_LEV, l], A[i, S_LEV + 1, l]
        rxj, ryj = A[j, S_LEV, l], A[j, S_LEV + 1, l]
        S[oi, oj, l] = imo + ryi * ryj * iIo + same * A[i, S_SA, l]
        S[oi, oj + 1, l] = -ryi * rxj * iIo + same * A[i, S_SA + 1, l]
        S[oi, oj + 2, l] = -ryi * iIo + same * A[i, S_SA + 2, l]
        S[oi + 1, oj, l] = -rxi * ryj * iIo + same * A[i, S_SA + 3, l]
        S[oi + 1, oj + 1, l] = imo + rxi * rxj * iIo + same * A[i, S_SA + 4, l]
        S[oi + 1, oj + 2, l] = rxi * iIo + same * A[i, S_SA + 5, l]
        S[oi + 2, oj, l] = -ryj * iIo + same * A[i, S_SA + 6, l]
        S[oi + 2, oj + 1, l] = rxj * iIo + same * A[i, S_SA + 7, l]
        S[oi + 2, oj + 2, l] = iIo + same * A[i, S_SA + 8, l]


@njit(cache=True, error_model="numpy")
def _accel(P, A, m, tau, td, S, r, piv, ddx, h, bad):
    """:func:`coopmanip.kernels.chain.constrained_accel` at the chain state in ``A``: ``ẍ_o`` and ``h``."""
    nq = 3 * m
    g0 = ARM_STRIDE * m
    for i in range(m):
        _rhs_arm(P, A, i, m, tau, td)
        for j in range(m):
            _schur_block(P, A, i, j, m, S)
        for k in range(3):
            for l in range(NB):
                r[3 * i + k, l] = A[i, S_RHS + k, l]
    for l in range(NB):
        bad[l] = 0.0
    _spd_solve(S, r, nq, piv, bad)
    for l in range(NB):
        mo = P[g0 + 1, l]
        ddx[0, l] = mo * P[g0 + 3, l]
        ddx[1, l] = mo * P[g0 + 4, l]
        ddx[2, l] = 0.0
    for i in range(m):
        for l in range(NB):
            h0, h1, h2 = r[3 * i, l], r[3 * i + 1, l], r[3 * i + 2, l]
            ddx[0, l] += h0
            ddx[1, l] += h1
            ddx[2, l] += -A[i, S_LEV + 1, l] * h0 + A[i, S_LEV, l] * h1 + h2
            h[3 * i, l], h[3 * i + 1, l], h[3 * i + 2, l] = h0, h1, h2
    for l in range(NB):
        ddx[0, l] /= P[g0 + 1, l]
        ddx[1, l] /= P[g0 + 1, l]
        ddx[2, l] /= P[g0 + 2, l]


@njit(cache=True, error_model="numpy")
def _disturbance(D, shared, nq, t, td):
    """``τ_d`` at ``t`` for every lane; ``D`` rows: amplitude (nq), cos φ (nq), sin φ (nq), ω (nq), t_c, w."""
    if shared:
        tc, w = D[4 * nq, 0], D[4 * nq + 1, 0]
        env = np.exp(-((t - tc) ** 2) / w)
        for j in range(nq):
            st, ct = np.sin(D[3 * nq + j, 0] * t), np.cos(D[3 * nq + j, 0] * t)
            for l in range(NB):
                td[j, l] = D[j, l] * env * (st * D[nq + j, l] + ct * D[2 * nq + j, l])
    else:
        for l in range(NB):
            tc, w = D[4 * nq, l], D[4 * nq + 1, l]
            env = np.exp(-((t - tc) ** 2) / w)
            for j in range(nq):
                wt = D[3 * nq + j, l] * t
                td[j, l] = D[j, l] * env * (np.sin(wt) * D[nq + j, l] + np.cos(wt) * D[2 * nq + j, l])


@njit(cache=True, error_model="numpy")
def _fail(alive, st_out, step_out, bad, code, step):
    """Record the first failure of each live lane."""
    for l in range(NB):
        if alive[l] and bad[l] != 0.0:
            alive[l] = False
            st_out[l] = code
            step_out[l] = step


@njit(cache=True, error_model="numpy")
def _control_reduced(A, i, XV, CG):
    """``B_q,i``, ``Ḃ_q,i`` (eq. 1) and arm i's part of ``M̄, C̄, ḡ``."""
    for l in range(NB):
        rx, ry, v2 = A[i, S_LEV, l], A[i, S_LEV + 1, l], XV[5, l]
        # B_q = J_tip⁻¹ J_oi, J_oi = [[1,0,−ry],[0,1,rx],[0,0,1]]
        for r_ in range(3):
            a0, a1, a2 = A[i, S_JTI + 3 * r_, l], A[i, S_JTI + 3 * r_ + 1, l], A[i, S_JTI + 3 * r_ + 2, l]
            A[i, S_BQ + 3 * r_, l] = a0
            A[i, S_BQ + 3 * r_ + 1, l] = a1
            A[i, S_BQ + 3 * r_ + 2, l] = -ry * a0 + rx * a1 + a2
        # tmp = −J̇_tip B_q + corrections; Ḃ_q = J_tip⁻¹ tmp
        for r_ in range(3):
            t0 = -(A[i, S_JTD + 3 * r_, l] * A[i, S_BQ, l] + A[i, S_JTD + 3 * r_ + 1, l] * A[i, S_BQ + 3, l]
                   + A[i, S_JTD + 3 * r_ + 2, l] * A[i, S_BQ + 6, l])
            t1 = -(A[i, S_JTD + 3 * r_, l] * A[i, S_BQ + 1, l] + A[i, S_JTD + 3 * r_ + 1, l] * A[i, S_BQ + 4, l]
                   + A[i, S_JTD + 3 * r_ + 2, l] * A[i, S_BQ + 7, l])
            t2 = -(A[i, S_JTD + 3 * r_, l] * A[i, S_BQ + 2, l] + A[i, S_JTD + 3 * r_ + 1, l] * A[i, S_BQ + 5, l]
                   + A[i, S_JTD + 3 * r_ + 2, l] * A[i, S_BQ + 8, l])
            if r_ == 0:
                t2 += -rx * v2
            elif r_ == 1:
                t2 += -ry * v2
            # row r_ of tmp, held in S_BQD until Ḃ_q is formed
            A[i, S_BQD + 3 * r_, l] = t0
            A[i, S_BQD + 3 * r_ + 1, l] = t1
            A[i, S_BQD + 3 * r_ + 2, l] = t2
        for c in range(3):
            t0, t1, t2 = A[i, S_BQD + c, l], A[i, S_BQD + 3 + c, l], A[i, S_BQD + 6 + c, l]
            for r_ in range(3):
                A[i, S_GG + 3 * r_ + c, l] = (A[i, S_JTI + 3 * r_, l] * t0 + A[i, S_JTI + 3 * r_ + 1, l] * t1
                                              + A[i, S_JTI + 3 * r_ + 2, l] * t2)
        for k in range(9):
            A[i, S_BQD + k, l] = A[i, S_GG + k, l]
        # BtM = B_qᵀ M ; M̄ += BtM B_q ; C̄ += BtM Ḃ_q + B_qᵀ C B_q ; ḡ += B_qᵀ g
        for r_ in range(3):
            bm0 = A[i, S_BQ + r_, l] * A[i, S_M, l] + A[i, S_BQ + 3 + r_, l] * A[i, S_M + 3, l] \
                + A[i, S_BQ + 6 + r_, l] * A[i, S_M + 6, l]
            bm1 = A[i, S_BQ + r_, l] * A[i, S_M + 1, l] + A[i, S_BQ + 3 + r_, l] * A[i, S_M + 4, l] \
                + A[i, S_BQ + 6 + r_, l] * A[i, S_M + 7, l]
            bm2 = A[i, S_BQ + r_, l] * A[i, S_M + 2, l] + A[i, S_BQ + 3 + r_, l] * A[i, S_M + 5, l] \
                + A[i, S_BQ + 6 + r_, l] * A[i, S_M + 8, l]
            bc0 = A[i, S_BQ + r_, l] * A[i, S_C, l] + A[i, S_BQ + 3 + r_, l] * A[i, S_C + 3, l] \
                + A[i, S_BQ + 6 + r_, l] * A[i, S_C + 6, l]
            bc1 = A[i, S_BQ + r_, l] * A[i, S_C + 1, l] + A[i, S_BQ + 3 + r_, l] * A[i, S_C + 4, l] \
                + A[i, S_BQ + 6 + r_, l] * A[i, S_C + 7, l]
            bc2 = A[i, S_BQ + r_, l] * A[i, S_C + 2, l] + A[i, S_BQ + 3 + r_, l] * A[i, S_C + 5, l] \
                + A[i, S_BQ + 6 + r_, l] * A[i, S_C + 8, l]
            for c in range(3):
                b0, b1, b2 = A[i, S_BQ + c, l], A[i, S_BQ + 3 + c, l], A[i, S_BQ + 6 + c, l]
                d0, d1, d2 = A[i, S_BQD + c, l], A[i, S_BQD + 3 + c, l], A[i, S_BQD + 6 + c, l]
                CG[G_MBAR + 3 * r_ + c, l] += bm0 * b0 + bm1 * b1 + bm2 * b2
                CG[G_CBAR + 3 * r_ + c, l] += bm0 * d0 + bm1 * d1 + bm2 * d2 + bc0 * b0 + bc1 * b1 + bc2 * b2
            CG[G_GBAR + r_, l] += (A[i, S_BQ + r_, l] * A[i, S_G, l] + A[i, S_BQ + 3 + r_, l] * A[i, S_G + 1, l]
                                   + A[i, S_BQ + 6 + r_, l] * A[i, S_G + 2, l])


@njit(cache=True, inline="always", error_model="numpy")
def _solve3(M, o, l, b0, b1, b2):
    """``M⁻¹ b`` for the 3 × 3 matrix in rows ``o..o+8`` of lane ``l`` (Cramer's rule)."""
    a, b, c = M[o, l], M[o + 1, l], M[o + 2, l]
    d, e, f = M[o + 3, l], M[o + 4, l], M[o + 5, l]
    g, h, k = M[o + 6, l], M[o + 7, l], M[o + 8, l]
    co0, co1, co2 = e * k - f * h, f * g - d * k, d * h - e * g
    r = 1.0 / (a * co0 + b * co1 + c * co2)
    y0 = (co0 * b0 + (c * h - b * k) * b1 + (b * f - c * e) * b2) * r
    y1 = (co1 * b0 + (a * k - c * g) * b1 + (c * d - a * f) * b2) * r
    y2 = (co2 * b0 + (b * g - a * h) * b1 + (a * e - b * d) * b2) * r
    return y0, y1, y2


@njit(cache=True, error_model="numpy")
def _object_from_encoders(Pn, qm, dqm, XV):
    """Object pose and velocity from arm 1's encoders (forward kinematics of the nominal arm)."""
    for l in range(NB):
        phi = Pn[O_BASE + 2, l]
        x, y = Pn[O_BASE, l], Pn[O_BASE + 1, l]
        phi += qm[0, l]
        s, c = _sincos(phi)
        j00, j10 = -Pn[O_LEN, l] * s, Pn[O_LEN, l] * c
        phi += qm[1, l]
        s1, c1 = _sincos(phi)
        j01, j11 = -Pn[O_LEN + 1, l] * s1, Pn[O_LEN + 1, l] * c1
        phi += qm[2, l]
        s2, c2 = _sincos(phi)
        j02, j12 = -Pn[O_LEN + 2, l] * s2, Pn[O_LEN + 2, l] * c2
        x += Pn[O_LEN, l] * c + Pn[O_LEN + 1, l] * c1 + Pn[O_LEN + 2, l] * c2
        y += Pn[O_LEN, l] * s + Pn[O_LEN + 1, l] * s1 + Pn[O_LEN + 2, l] * s2
        j01 += j02
        j11 += j12
        j00 += j01
        j10 += j11
        po = _wrap(phi - Pn[O_GRASP + 2, l])
        so, co = _sincos(po)
        rx = co * Pn[O_GRASP, l] - so * Pn[O_GRASP + 1, l]
        ry = so * Pn[O_GRASP, l] + co * Pn[O_GRASP + 1, l]
        XV[0, l], XV[1, l], XV[2, l] = x - rx, y - ry, po
        vt0 = j00 * dqm[0, l] + j01 * dqm[1, l] + j02 * dqm[2, l]
        vt1 = j10 * dqm[0, l] + j11 * dqm[1, l] + j12 * dqm[2, l]
        vt2 = dqm[0, l] + dqm[1, l] + dqm[2, l]
        XV[3, l], XV[4, l], XV[5, l] = vt0 + ry * vt2, vt1 - rx * vt2, vt2


@njit(cache=True, error_model="numpy")
def _inverse_dynamics_arm(A, i, CG, tau):
    """``τ_v`` of arm ``i`` at ``θ̈_c = B ẍ_c + Ḃ ẋ_o`` (SPEC §2) and ``G_i = J_tipᵀ J_oi⁻ᵀ``."""
    o = 3 * i
    for l in range(NB):
        dd0, dd1, dd2 = CG[G_DDXC, l], CG[G_DDXC + 1, l], CG[G_DDXC + 2, l]
        v0, v1, v2 = CG[G_U, l], CG[G_U + 1, l], CG[G_U + 2, l]
        for r_ in range(3):
            A[i, S_HO + r_, l] = (A[i, S_BQ + 3 * r_, l] * dd0 + A[i, S_BQ + 3 * r_ + 1, l] * dd1
                                  + A[i, S_BQ + 3 * r_ + 2, l] * dd2 + A[i, S_BQD + 3 * r_, l] * v0
                                  + A[i, S_BQD + 3 * r_ + 1, l] * v1 + A[i, S_BQD + 3 * r_ + 2, l] * v2)
        q0, q1, q2 = A[i, S_HO, l], A[i, S_HO + 1, l], A[i, S_HO + 2, l]
        for r_ in range(3):
            tau[o + r_, l] = (A[i, S_BIAS + r_, l] + A[i, S_M + 3 * r_, l] * q0 + A[i, S_M + 3 * r_ + 1, l] * q1
                              + A[i, S_M + 3 * r_ + 2, l] * q2)
        rx, ry = A[i, S_LEV, l], A[i, S_LEV + 1, l]
        for r_ in range(3):
            A[i, S_GG + 3 * r_, l] = A[i, S_JT + r_, l] + ry * A[i, S_JT + 6 + r_, l]
            A[i, S_GG + 3 * r_ + 1, l] = A[i, S_JT + 3 + r_, l] - rx * A[i, S_JT + 6 + r_, l]
            A[i, S_GG + 3 * r_ + 2, l] = A[i, S_JT + 6 + r_, l]


@njit(cache=True, error_model="numpy")
def _control(Pn, m, ci, cf, Xb, t, qm, dqm, hm, integral, Ac, CG, XV, X6, y6, L, LLt, rl, DtAt, lamS, Dn1, rn1,
             AAinv, T11, piv, bad, cbad, tau, lam_out, fb, xd, dxd, ddxd):
    """:func:`coopmanip.kernels.control.control_step` for every lane (``cbad[l]`` = 1 where it fails)."""
    nq = 3 * m
    ns = 3 * (m - 1)
    g0 = ARM_STRIDE * m
    _object_from_encoders(Pn, qm, dqm, XV)
    _chain(Pn, Ac, m, XV[0:3], XV[3:6], qm, False, qm, cbad)
    for k in range(NS_G):
        for l in range(NB):
            CG[k, l] = 0.0
    for l in range(NB):
        mo, Io = Pn[g0 + 1, l], Pn[g0 + 2, l]
        CG[G_MBAR, l], CG[G_MBAR + 4, l], CG[G_MBAR + 8, l] = mo, mo, Io
        CG[G_GBAR, l], CG[G_GBAR + 1, l] = -mo * Pn[g0 + 3, l], -mo * Pn[g0 + 4, l]
    for i in range(m):
        _control_reduced(Ac, i, XV, CG)
    # reference (the same for every lane) and errors (eq. 21)
    quintic(cf, t, xd, dxd, ddxd)
    law = ci[CI_LAW]
    if law == LAW_COMPUTED_TORQUE:
        for l in range(NB):
            for k in range(3):
                CG[G_DDXC + k, l] = ddxd[k] - cf[CF_KD + k] * (XV[3 + k, l] - dxd[k]) - cf[CF_KP + k] * (XV[k, l] - xd[k])
    elif law == LAW_GAME:
        for l in range(NB):
            e0, e1, e2 = XV[0, l] - xd[0], XV[1, l] - xd[1], XV[2, l] - xd[2]
            d0, d1, d2 = XV[3, l] - dxd[0], XV[4, l] - dxd[1], XV[5, l] - dxd[2]
            # s = T11 ė + T12 e ; u = −R⁻¹ s (eq. 28)
            s0 = T11[0] * d0 + T11[1] * d1 + T11[2] * d2 + cf[CF_T12] * e0 + cf[CF_T12 + 1] * e1 + cf[CF_T12 + 2] * e2
            s1 = T11[3] * d0 + T11[4] * d1 + T11[5] * d2 + cf[CF_T12 + 3] * e0 + cf[CF_T12 + 4] * e1 + cf[CF_T12 + 5] * e2
            s2 = T11[6] * d0 + T11[7] * d1 + T11[8] * d2 + cf[CF_T12 + 6] * e0 + cf[CF_T12 + 7] * e1 + cf[CF_T12 + 8] * e2
            u0 = -(cf[CF_RINV] * s0 + cf[CF_RINV + 1] * s1 + cf[CF_RINV + 2] * s2)
            u1 = -(cf[CF_RINV + 3] * s0 + cf[CF_RINV + 4] * s1 + cf[CF_RINV + 5] * s2)
            u2 = -(cf[CF_RINV + 6] * s0 + cf[CF_RINV + 7] * s1 + cf[CF_RINV + 8] * s2)
            rv0 = CG[G_CBAR, l] * s0 + CG[G_CBAR + 1, l] * s1 + CG[G_CBAR + 2, l] * s2 - u0
            rv1 = CG[G_CBAR + 3, l] * s0 + CG[G_CBAR + 4, l] * s1 + CG[G_CBAR + 5, l] * s2 - u1
            rv2 = CG[G_CBAR + 6, l] * s0 + CG[G_CBAR + 7, l] * s1 + CG[G_CBAR + 8, l] * s2 - u2
            rv0, rv1, rv2 = _solve3(CG, G_MBAR, l, rv0, rv1, rv2)  # M̄⁻¹ (C̄ s − u)
            t0 = cf[CF_T12] * d0 + cf[CF_T12 + 1] * d1 + cf[CF_T12 + 2] * d2 + rv0
            t1 = cf[CF_T12 + 3] * d0 + cf[CF_T12 + 4] * d1 + cf[CF_T12 + 5] * d2 + rv1
            t2 = cf[CF_T12 + 6] * d0 + cf[CF_T12 + 7] * d1 + cf[CF_T12 + 8] * d2 + rv2
            # eq. (25)
            CG[G_DDXC, l] = ddxd[0] - (cf[CF_T11INV] * t0 + cf[CF_T11INV + 1] * t1 + cf[CF_T11INV + 2] * t2)
            CG[G_DDXC + 1, l] = ddxd[1] - (cf[CF_T11INV + 3] * t0 + cf[CF_T11INV + 4] * t1 + cf[CF_T11INV + 5] * t2)
            CG[G_DDXC + 2, l] = ddxd[2] - (cf[CF_T11INV + 6] * t0 + cf[CF_T11INV + 7] * t1 + cf[CF_T11INV + 8] * t2)
    else:
        # u = −B2ᵀ X⁻¹(ρ) x̃, X(ρ) = Σ_j f_j(ρ) X_j (paper §6.1)
        nb = Xb.shape[0]
        basis = ci[CI_BASIS]
        for l in range(NB):
            e2 = XV[2, l] - xd[2]
            fb[0, l] = 1.0
            if nb > 1:
                fb[1, l] = XV[0, l] - xd[0]
                fb[2, l] = XV[1, l] - xd[1]
                fb[3, l] = _sincos(e2)[1] if basis == BASIS_PAPER else e2
        for r_ in range(6):
            for c in range(6):
                for l in range(NB):
                    X6[r_, c, l] = 0.0
                for j in range(nb):
                    xj = Xb[j, r_, c]
                    for l in range(NB):
                        X6[r_, c, l] += fb[j, l] * xj
        for k in range(3):
            for l in range(NB):
                y6[k, l] = XV[3 + k, l] - dxd[k]
                y6[3 + k, l] = XV[k, l] - xd[k]
        for l in range(NB):
            bad[l] = 0.0
        _spd_solve(X6, y6, 6, piv, bad)
        for l in range(NB):
            cbad[l] = max(cbad[l], bad[l])
            d0, d1, d2 = XV[3, l] - dxd[0], XV[4, l] - dxd[1], XV[5, l] - dxd[2]
            rv0 = CG[G_CBAR, l] * d0 + CG[G_CBAR + 1, l] * d1 + CG[G_CBAR + 2, l] * d2
            rv1 = CG[G_CBAR + 3, l] * d0 + CG[G_CBAR + 4, l] * d1 + CG[G_CBAR + 5, l] * d2
            rv2 = CG[G_CBAR + 6, l] * d0 + CG[G_CBAR + 7, l] * d1 + CG[G_CBAR + 8, l] * d2
            rv0, rv1, rv2 = _solve3(CG, G_MBAR, l, rv0, rv1, rv2)
            CG[G_DDXC, l] = ddxd[0] - y6[0, l] - rv0
            CG[G_DDXC + 1, l] = ddxd[1] - y6[1, l] - rv1
            CG[G_DDXC + 2, l] = ddxd[2] - y6[2, l] - rv2
    # full inverse dynamics and G_i
    for l in range(NB):
        mo, Io = Pn[g0 + 1, l], Pn[g0 + 2, l]
        CG[G_TV1, l] = mo * CG[G_DDXC, l] - mo * Pn[g0 + 3, l]
        CG[G_TV1 + 1, l] = mo * CG[G_DDXC + 1, l] - mo * Pn[g0 + 4, l]
        CG[G_TV1 + 2, l] = Io * CG[G_DDXC + 2, l]
        CG[G_U, l], CG[G_U + 1, l], CG[G_U + 2, l] = XV[3, l], XV[4, l], XV[5, l]
    for i in range(m):
        _inverse_dynamics_arm(Ac, i, CG, tau)
    # motion force h_oM: eq. (6) or, with passive joints, the minimum-norm eq. (11)
    n_ctrl, n_unc, n_pas = ci[CI_NC], ci[CI_NU], ci[CI_NP]
    pas = ci[CI_LISTS + n_ctrl + n_unc : CI_LISTS + n_ctrl + n_unc + n_pas]
    if n_pas == 0:
        for i in range(m):
            for k in range(3):
                for l in range(NB):
                    Ac[i, S_HO + k, l] = CG[G_TV1 + k, l] / m
    else:
        nr = 3 + n_pas
        # L = [[I I … I], [−G_i row k for each passive joint (i, k)]]; LLᵀ entries in closed form
        for r_ in range(nr):
            for j in range(nq):
                for l in range(NB):
                    L[r_, j, l] = 0.0
        for i in range(m):
            for k in range(3):
                for l in range(NB):
                    L[k, 3 * i + k, l] = 1.0
        for p in range(n_pas):
            jj = pas[p]
            i, k = jj // 3, jj % 3
            for c in range(3):
                for l in range(NB):
                    L[3 + p, 3 * i + c, l] = -Ac[i, S_GG + 3 * k + c, l]
            for l in range(NB):
                rl[3 + p, l] = tau[jj, l]
        for k in range(3):
            for l in range(NB):
                rl[k, l] = CG[G_TV1 + k, l]
        for r_ in range(nr):
            for c in range(nr):
                for l in range(NB):
                    LLt[r_, c, l] = 0.0
                for j in range(nq):
                    for l in range(NB):
                        LLt[r_, c, l] += L[r_, j, l] * L[c, j, l]
        for l in range(NB):
            bad[l] = 0.0
        _spd_solve(LLt, rl, nr, piv, bad)
        for l in range(NB):
            cbad[l] = max(cbad[l], bad[l])
        for i in range(m):
            for k in range(3):
                for l in range(NB):
                    Ac[i, S_HO + k, l] = 0.0
                for r_ in range(nr):
                    for l in range(NB):
                        Ac[i, S_HO + k, l] += L[r_, 3 * i + k, l] * rl[r_, l]
    for i in range(m):
        for l in range(NB):
            h0, h1, h2 = Ac[i, S_HO, l], Ac[i, S_HO + 1, l], Ac[i, S_HO + 2, l]
            for r_ in range(3):
                tau[3 * i + r_, l] += (Ac[i, S_GG + 3 * r_, l] * h0 + Ac[i, S_GG + 3 * r_ + 1, l] * h1
                                       + Ac[i, S_GG + 3 * r_ + 2, l] * h2)
    # squeeze-force integral law (eqs. 13, 15, 16)
    if ci[CI_SQ] == 1:
        ctrl = ci[CI_LISTS : CI_LISTS + n_ctrl]
        unc = ci[CI_LISTS + n_ctrl : CI_LISTS + n_ctrl + n_unc]
        # measured λ = (ÂÂᵀ)⁻¹ Â h_oS with h_o,i = J_oiᵀ h_i (ÂÂᵀ is constant: its inverse is AAinv)
        for i in range(m):
            for l in range(NB):
                h0, h1, h2 = hm[3 * i, l], hm[3 * i + 1, l], hm[3 * i + 2, l]
                Ac[i, S_HO, l], Ac[i, S_HO + 1, l] = h0, h1
                Ac[i, S_HO + 2, l] = -Ac[i, S_LEV + 1, l] * h0 + Ac[i, S_LEV, l] * h1 + h2
        for c in range(n_ctrl):
            cc = ctrl[c]
            for l in range(NB):
                lam_out[c, l] = 0.0
            for j in range(m - 1):
                for k in range(3):
                    wgt = AAinv[cc, 3 * j + k]
                    if wgt != 0.0:
                        for l in range(NB):
                            lam_out[c, l] += wgt * (Ac[j, S_HO + k, l] - Ac[j + 1, S_HO + k, l])
        gain = cf[CF_SQ : CF_SQ + n_ctrl]
        des = cf[CF_SQ + n_ctrl : CF_SQ + 2 * n_ctrl]
        for c in range(ns):
            for l in range(NB):
                lamS[c, l] = 0.0
        for c in range(n_ctrl):
            for l in range(NB):
                lamS[ctrl[c], l] = des[c] + gain[c] * integral[c, l]
        # Dᵀ Âᵀ: block (i, i) = G_i, block (i, i − 1) = −G_i
        for j in range(nq):
            for c in range(ns):
                for l in range(NB):
                    DtAt[j, c, l] = 0.0
        for i in range(m):
            for r_ in range(3):
                for c in range(3):
                    for l in range(NB):
                        gv = Ac[i, S_GG + 3 * r_ + c, l]
                        if i < m - 1:
                            DtAt[3 * i + r_, 3 * i + c, l] += gv
                        if i > 0:
                            DtAt[3 * i + r_, 3 * (i - 1) + c, l] -= gv
        if n_unc > 0:
            # λ_Sn from D_pᵀ Âᵀ λ_S = 0 (eq. 14): a small general system, solved per lane with pivoting
            for l in range(NB):
                for p in range(n_pas):
                    acc = 0.0
                    for c in range(n_unc):
                        Dn1[p, c] = DtAt[pas[p], unc[c], l]
                    for c in range(n_ctrl):
                        acc -= DtAt[pas[p], ctrl[c], l] * lamS[ctrl[c], l]
                    rn1[p] = acc
                if not solve_inplace(Dn1, rn1, n_unc):
                    cbad[l] = 1.0
                for c in range(n_unc):
                    lamS[unc[c], l] = rn1[c]
        for j in range(nq):
            for c in range(ns):
                for l in range(NB):
                    tau[j, l] += DtAt[j, c, l] * lamS[c, l]
        dt = cf[CF_DT]
        for c in range(n_ctrl):
            for l in range(NB):
                integral[c, l] += dt * (des[c] - lam_out[c, l])
    for p in range(n_pas):
        for l in range(NB):
            tau[pas[p], l] = 0.0


@njit(cache=True, error_model="numpy")
def _run_block(Pt, Pn, m, ci, cf, Xb, dist, shared, x0, q0, dt, steps, substeps, r_steps, max_speed, rho_bound,
               rate_bound, noise_scale, seeds, b0, index, status, fail_step):
    """Closed loop of :func:`coopmanip.kernels.loop.run_one` for samples ``b0 … b0 + NB − 1`` in lock-step."""
    B = Pt.shape[0]
    nq = 3 * m
    ns = 3 * (m - 1)
    nP = Pt.shape[1]
    nv = min(NB, B - b0)
    # per-lane constants (padding lanes repeat the last sample; their results are dropped)
    P = np.empty((nP, NB))
    Pnb = np.empty((nP, NB))
    D = np.empty((4 * nq + 2, NB))
    for l in range(NB):
        b = b0 + min(l, nv - 1)
        for k in range(nP):
            P[k, l] = Pt[b, k]
            Pnb[k, l] = Pn[k]
        for j in range(nq):
            D[j, l] = dist[b, j]
            D[nq + j, l] = np.cos(dist[b, 2 * nq + j])
            D[2 * nq + j, l] = np.sin(dist[b, 2 * nq + j])
            D[3 * nq + j, l] = dist[b, nq + j]
        D[4 * nq, l], D[4 * nq + 1, l] = dist[b, 3 * nq], dist[b, 3 * nq + 1]
    # sensor noise, lane-last
    NQ = np.zeros((steps + 1, nq, NB))
    NDQ = np.zeros((steps + 1, nq, NB))
    NH = np.zeros((steps + 1, nq, NB))
    for l in range(nv):
        n_q, n_dq, n_h = sensor_noise(seeds[b0 + l], steps, nq, noise_scale)
        for k in range(steps + 1):
            for j in range(nq):
                NQ[k, j, l] = n_q[k, j]
                NDQ[k, j, l] = n_dq[k, j]
                NH[k, j, l] = n_h[k, j]
    # controller constants
    n_ctrl, n_pas = ci[CI_NC], ci[CI_NP]
    T11 = np.zeros(9)
    Ti = np.empty((3, 3))
    col = np.empty(3)
    for c in range(3):
        for r_ in range(3):
            for s_ in range(3):
                Ti[r_, s_] = cf[CF_T11INV + 3 * r_ + s_]
            col[r_] = 1.0 if r_ == c else 0.0
        if ci[CI_LAW] == LAW_GAME:
            solve_inplace(Ti, col, 3)
        for r_ in range(3):
            T11[3 * r_ + c] = col[r_]
    AAinv = np.zeros((max(ns, 1), max(ns, 1)))
    AA = np.empty((max(ns, 1), max(ns, 1)))
    colN = np.empty(max(ns, 1))
    for c in range(ns):
        AA[:] = 0.0
        for j in range(m - 1):
            for k in range(3):
                AA[3 * j + k, 3 * j + k] = 2.0
                if j > 0:
                    AA[3 * j + k, 3 * (j - 1) + k] = -1.0
                if j < m - 2:
                    AA[3 * j + k, 3 * (j + 1) + k] = -1.0
        colN[:] = 0.0
        colN[c] = 1.0
        solve_inplace(AA, colN, ns)
        AAinv[:, c] = colN
    # state and work arrays (allocated once)
    x = np.empty((3, NB))
    v = np.zeros((3, NB))
    q = np.empty((nq, NB))
    tau = np.zeros((nq, NB))
    integral = np.zeros((max(n_ctrl, 1), NB))
    lam_out = np.zeros((max(n_ctrl, 1), NB))
    for l in range(NB):
        for k in range(3):
            x[k, l] = x0[k]
        for j in range(nq):
            q[j, l] = q0[j]
    A = np.zeros((m, NS_ARM, NB))
    Ac = np.zeros((m, NS_ARM, NB))
    S = np.zeros((nq, nq, NB))
    r = np.zeros((nq, NB))
    piv = np.zeros(NB)
    bad = np.zeros(NB)
    cbad = np.zeros(NB)
    ddx = np.zeros((3, NB))
    h = np.zeros((nq, NB))
    td = np.zeros((nq, NB))
    qm, dqm, hm = np.zeros((nq, NB)), np.zeros((nq, NB)), np.zeros((nq, NB))
    qtmp = np.zeros((nq, NB))
    CG = np.zeros((NS_G, NB))
    XV = np.zeros((6, NB))
    X6 = np.zeros((6, 6, NB))
    y6 = np.zeros((6, NB))
    fb = np.zeros((4, NB))
    nr = 3 + n_pas
    L = np.zeros((nr, nq, NB))
    LLt = np.zeros((nr, nr, NB))
    rl = np.zeros((nr, NB))
    DtAt = np.zeros((nq, max(ns, 1), NB))
    lamS = np.zeros((max(ns, 1), NB))
    Dn1 = np.zeros((max(n_pas, 1), max(n_pas, 1)))
    rn1 = np.zeros(max(n_pas, 1))
    a1, a2, a3, a4 = np.zeros((3, NB)), np.zeros((3, NB)), np.zeros((3, NB)), np.zeros((3, NB))
    xs, vs, v2, v3 = np.zeros((3, NB)), np.zeros((3, NB)), np.zeros((3, NB)), np.zeros((3, NB))
    idx = np.zeros((N_INDEX, NB))
    prev_l2, prev_hs = np.zeros(NB), np.zeros(NB)
    alive = np.ones(NB, dtype=np.bool_)
    st_out = np.zeros(NB, dtype=np.int64)
    step_out = np.full(NB, steps, dtype=np.int64)
    xd, dxd, ddxd = np.empty(3), np.empty(3), np.empty(3)
    hstep = dt / substeps
    for k in range(steps + 1):
        t = k * dt
        # wrench sensors see the wrench under the torque held so far
        _chain(P, A, m, x, v, q, True, qtmp, bad)
        _fail(alive, st_out, step_out, bad, STATUS_UNREACHABLE, k)
        _disturbance(D, shared, nq, t, td)
        _accel(P, A, m, tau, td, S, r, piv, ddx, h, bad)
        _fail(alive, st_out, step_out, bad, STATUS_NONFINITE, k)
        for j in range(nq):
            for l in range(NB):
                q[j, l] = qtmp[j, l]
                qm[j, l] = qtmp[j, l] + NQ[k, j, l]
                dqm[j, l] = A[j // 3, S_DQ + j % 3, l] + NDQ[k, j, l]
                hm[j, l] = h[j, l] + NH[k, j, l]
        _control(Pnb, m, ci, cf, Xb, t, qm, dqm, hm, integral, Ac, CG, XV, X6, y6, L, LLt, rl, DtAt, lamS, Dn1,
                 rn1, AAinv, T11, piv, bad, cbad, tau, lam_out, fb, xd, dxd, ddxd)
        _fail(alive, st_out, step_out, cbad, STATUS_UNREACHABLE, k)
        # the true wrench under the new torque (same chain state)
        _accel(P, A, m, tau, td, S, r, piv, ddx, h, bad)
        _fail(alive, st_out, step_out, bad, STATUS_NONFINITE, k)
        # indexes: squeeze part of h at the object's COM, errors (trapezoid), |τ| (zero-order hold)
        quintic(cf, t, xd, dxd, ddxd)
        for l in range(NB):
            CG[0, l] = 0.0
            CG[1, l] = 0.0
            CG[2, l] = 0.0
            CG[3, l] = 0.0
        for i in range(m):
            for l in range(NB):
                CG[0, l] += h[3 * i, l] / m
                CG[1, l] += h[3 * i + 1, l] / m
                CG[2, l] += (-A[i, S_LEV + 1, l] * h[3 * i, l] + A[i, S_LEV, l] * h[3 * i + 1, l] + h[3 * i + 2, l]) / m
        for i in range(m):
            for l in range(NB):
                s0 = h[3 * i, l] - CG[0, l]
                s1 = h[3 * i + 1, l] - CG[1, l]
                s2 = (-A[i, S_LEV + 1, l] * h[3 * i, l] + A[i, S_LEV, l] * h[3 * i + 1, l] + h[3 * i + 2, l]) - CG[2, l]
                CG[3, l] += abs(s0) + abs(s1) + abs(s2)
        for l in range(NB):
            if alive[l]:
                l2 = 0.0
                for j in range(3):
                    l2 += (x[j, l] - xd[j]) ** 2 + (v[j, l] - dxd[j]) ** 2
                    idx[IX_RHO + j, l] = max(idx[IX_RHO + j, l], abs(x[j, l] - xd[j]) / rho_bound[j])
                    idx[IX_RATE + j, l] = max(idx[IX_RATE + j, l], abs(v[j, l] - dxd[j]) / rate_bound[j])
                hs_sum = CG[3, l]
                if k <= r_steps:
                    if k > 0:
                        idx[IX_L2SQ, l] += 0.5 * dt * (l2 + prev_l2[l])
                        idx[IX_EHOS, l] += 0.5 * dt * (hs_sum + prev_hs[l])
                    if k < r_steps:
                        for j in range(nq):
                            idx[IX_ETAU, l] += abs(tau[j, l]) * dt
                prev_l2[l], prev_hs[l] = l2, hs_sum
                if k == steps:
                    e2 = 0.0
                    for j in range(3):
                        e2 += (x[j, l] - xd[j]) ** 2
                    idx[IX_FINAL_ERR, l] = np.sqrt(e2)
        if k == steps:
            break
        # RK4 over dt with τ held (plant_step)
        for kk in range(3):
            for l in range(NB):
                a1[kk, l] = ddx[kk, l]
        ts = t
        for sub in range(substeps):
            if sub > 0:
                _chain(P, A, m, x, v, q, True, qtmp, bad)
                _fail(alive, st_out, step_out, bad, STATUS_UNREACHABLE, k + 1)
                _disturbance(D, shared, nq, ts, td)
                _accel(P, A, m, tau, td, S, r, piv, a1, h, bad)
                _fail(alive, st_out, step_out, bad, STATUS_NONFINITE, k + 1)
                for j in range(nq):
                    for l in range(NB):
                        q[j, l] = qtmp[j, l]
            for kk in range(3):
                for l in range(NB):
                    xs[kk, l] = x[kk, l] + 0.5 * hstep * v[kk, l]
                    vs[kk, l] = v[kk, l] + 0.5 * hstep * a1[kk, l]
            _chain(P, A, m, xs, vs, q, False, qtmp, bad)
            _fail(alive, st_out, step_out, bad, STATUS_UNREACHABLE, k + 1)
            _disturbance(D, shared, nq, ts + 0.5 * hstep, td)
            _accel(P, A, m, tau, td, S, r, piv, a2, h, bad)
            _fail(alive, st_out, step_out, bad, STATUS_NONFINITE, k + 1)
            for kk in range(3):
                for l in range(NB):
                    v2[kk, l] = vs[kk, l]
                    xs[kk, l] = x[kk, l] + 0.5 * hstep * v2[kk, l]
                    vs[kk, l] = v[kk, l] + 0.5 * hstep * a2[kk, l]
            _chain(P, A, m, xs, vs, q, False, qtmp, bad)
            _fail(alive, st_out, step_out, bad, STATUS_UNREACHABLE, k + 1)
            _accel(P, A, m, tau, td, S, r, piv, a3, h, bad)
            _fail(alive, st_out, step_out, bad, STATUS_NONFINITE, k + 1)
            for kk in range(3):
                for l in range(NB):
                    v3[kk, l] = vs[kk, l]
                    xs[kk, l] = x[kk, l] + hstep * v3[kk, l]
                    vs[kk, l] = v[kk, l] + hstep * a3[kk, l]
            _chain(P, A, m, xs, vs, q, False, qtmp, bad)
            _fail(alive, st_out, step_out, bad, STATUS_UNREACHABLE, k + 1)
            _disturbance(D, shared, nq, ts + hstep, td)
            _accel(P, A, m, tau, td, S, r, piv, a4, h, bad)
            _fail(alive, st_out, step_out, bad, STATUS_NONFINITE, k + 1)
            for kk in range(3):
                for l in range(NB):
                    x[kk, l] += hstep / 6.0 * (v[kk, l] + 2.0 * v2[kk, l] + 2.0 * v3[kk, l] + vs[kk, l])
                    v[kk, l] += hstep / 6.0 * (a1[kk, l] + 2.0 * a2[kk, l] + 2.0 * a3[kk, l] + a4[kk, l])
            ts += hstep
        for l in range(NB):
            bad[l] = 0.0
            for kk in range(3):
                if not (np.isfinite(x[kk, l]) and np.isfinite(v[kk, l])):
                    bad[l] = 1.0
        _fail(alive, st_out, step_out, bad, STATUS_NONFINITE, k + 1)
        for l in range(NB):
            bad[l] = 0.0
            for j in range(nq):
                if abs(A[j // 3, S_DQ + j % 3, l]) > max_speed:
                    bad[l] = 1.0
        _fail(alive, st_out, step_out, bad, STATUS_SPEED, k + 1)
        # failed lanes restart from the initial state so that they stay finite (results already recorded)
        n_alive = 0
        for l in range(NB):
            if alive[l]:
                if l < nv:
                    n_alive += 1
            else:
                for kk in range(3):
                    x[kk, l] = x0[kk]
                    v[kk, l] = 0.0
                for j in range(nq):
                    q[j, l] = q0[j]
                    tau[j, l] = 0.0
                for c in range(integral.shape[0]):
                    integral[c, l] = 0.0
        if n_alive == 0:
            break
    for l in range(nv):
        for j in range(N_INDEX):
            index[b0 + l, j] = idx[j, l]
        status[b0 + l] = st_out[l]
        fail_step[b0 + l] = step_out[l] if st_out[l] != STATUS_OK else steps


@njit(cache=True, parallel=True, error_model="numpy")
def run_batch_simd(Pt, Pn, m, ci, cf, Xb, dist, x0, q0, dt, steps, substeps, r_steps, max_speed, rho_bound,
                   rate_bound, noise_scale, seeds, index, status, fail_step):
    """:func:`coopmanip.kernels.loop.run_batch` (same arguments, same results) in blocks of ``NB`` samples.

    The disturbance's time functions are shared by a block when every row of ``dist``
    has the same frequencies, ``t_c`` and ``w`` (the usual case); otherwise each lane
    evaluates its own.
    """
    B = Pt.shape[0]
    nq = 3 * m
    shared = True
    for b in range(1, B):
        for j in range(nq, 2 * nq):
            if dist[b, j] != dist[0, j]:
                shared = False
        if dist[b, 3 * nq] != dist[0, 3 * nq] or dist[b, 3 * nq + 1] != dist[0, 3 * nq + 1]:
            shared = False
    nblk = (B + NB - 1) // NB
    for blk in prange(nblk):
        _run_block(Pt, Pn, m, ci, cf, Xb, dist, shared, x0, q0, dt, steps, substeps, r_steps, max_speed, rho_bound,
                   rate_bound, noise_scale, seeds, blk * NB, index, status, fail_step)

"""Compiled (numba) torques of the cooperative controller for spatial systems of URDF arms.

The equations of :mod:`coopmanip.forces`, which stays the readable oracle (tied to these
kernels by ``tests/test_spatial_compiled.py``), on the per-arm blocks of
:class:`~coopmanip.model.spatial_chain.ReducedChain` instead of the chain's full matrices:

* :func:`position_torques` — eq. (6), or eq. (11) with passive joints
  (:func:`coopmanip.forces.position_torques`): the full inverse dynamics
  ``τ_v = M θ̈_c + C θ̇ + g`` at ``θ̈_c = B ẍ_c + Ḃ ẋ_o``, the motion force ``h_oM`` and
  ``τ = τ_q + Dᵀ h_oM`` (``Dᵀ = −Jᵀ J_oq⁻ᵀ``); the minimum-norm ``h_oM`` of eq. (11) from the
  normal equations of its full-row-rank system;
* :func:`squeeze` — the measured squeeze (:func:`coopmanip.forces.split_wrench`,
  :func:`coopmanip.forces.squeeze_coordinates`) and the squeeze torques of eqs. (13)–(16)
  (:func:`coopmanip.forces.squeeze_torques`), ``λ_Sn`` from eq. (14).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coopmanip.model.chain_kernels import cholesky_solve, lu_factor, lu_solve, rotation_rpy

__all__ = ["position_torques", "squeeze"]

_OPTS = dict(cache=True, error_model="numpy")


@njit(**_OPTS)
def position_torques(ddx_c, dx_o, dq, arms, red, passive, tau) -> bool:
    """Joint torques of eq. (6) / (11) into ``tau`` (zero at the ``passive`` joints, a boolean mask), from the
    arms' ``M``, ``C``, ``g`` (:class:`~coopmanip.model.chain_kernels.ArmBlocks`) and the chain's ``B``, ``Ḃ ẋ_o``,
    ``M_o``, ``C_o ẋ_o + g_o``, ``W``, ``D`` (:class:`~coopmanip.model.chain_kernels.ReducedBlocks`).

    False if ``W`` or the system of eq. (11) is singular.
    """
    M, C, g = arms.M, arms.C, arms.g
    B, Bdot_dx, M_o, bias_o, W, D = red.B, red.Bdot_dx, red.M_o, red.bias_o, red.W, red.D
    m = B.shape[0]
    n_q = 6 * m
    # τ_v1 = M_o ẍ_c + C_o ẋ_o + g_o, and the resultant wrench W⁻ᵀ τ_v1 at the COM
    tv1, res = np.empty(6), np.empty(6)
    for a in range(6):
        s = bias_o[a]
        for b in range(6):
            s += M_o[a, b] * ddx_c[b]
        tv1[a] = s
    Wt = np.empty((6, 6))
    for a in range(6):
        for b in range(6):
            Wt[a, b] = W[b, a]
    LU, piv = np.empty((6, 6)), np.empty(6, np.int64)
    if not lu_factor(Wt, LU, piv):
        return False
    lu_solve(LU, piv, tv1, res)
    # τ_q,i = M_i (B_i ẍ_c + Ḃ_i ẋ_o) + C_i q̇_i + g_i
    tq, th = np.empty(n_q), np.empty(6)
    for i in range(m):
        for a in range(6):
            s = Bdot_dx[i, a]
            for b in range(6):
                s += B[i, a, b] * ddx_c[b]
            th[a] = s
        for a in range(6):
            s = g[i, a]
            for b in range(6):
                s += M[i, a, b] * th[b] + C[i, a, b] * dq[6 * i + b]
            tq[6 * i + a] = s
    n_p = 0
    for j in range(n_q):
        if passive[j]:
            n_p += 1
    hM = np.empty(6 * m)
    if n_p == 0:  # eq. (6): h_oM = A (AᵀA)⁻¹ W⁻ᵀ τ_v1, every block the resultant over m
        for i in range(m):
            for a in range(6):
                hM[6 * i + a] = res[a] / m
    else:  # eq. (11): the minimum-norm h_oM of [Aᵀ; J_pᵀ J_oq⁻ᵀ] h_oM = [W⁻ᵀ τ_v1; τ_v3]
        nr = 6 + n_p
        L = np.zeros((nr, 6 * m))
        rhs = np.empty(nr)
        for a in range(6):
            rhs[a] = res[a]
            for i in range(m):
                L[a, 6 * i + a] = 1.0
        r = 6
        for j in range(n_q):
            if passive[j]:
                i, col = j // 6, j % 6
                for a in range(6):  # row j of Jᵀ J_oq⁻ᵀ = −(column j of D)ᵀ, only arm i's block
                    L[r, 6 * i + a] = -D[i, a, col]
                rhs[r] = tq[j]
                r += 1
        LLt = np.empty((nr, nr))
        for a in range(nr):
            for b in range(nr):
                s = 0.0
                for k in range(6 * m):
                    s += L[a, k] * L[b, k]
                LLt[a, b] = s
        y = np.empty(nr)
        if not cholesky_solve(LLt, rhs, y):
            return False
        for k in range(6 * m):
            s = 0.0
            for a in range(nr):
                s += L[a, k] * y[a]
            hM[k] = s
    # τ = τ_q − Jᵀ J_oq⁻ᵀ h_oM = τ_q + Dᵀ h_oM
    for i in range(m):
        for b in range(6):
            s = tq[6 * i + b]
            for a in range(6):
                s += D[i, a, b] * hM[6 * i + a]
            tau[6 * i + b] = 0.0 if passive[6 * i + b] else s
    return True


@njit(**_OPTS)
def squeeze(x_o, r_body, h, D, P, controlled, uncontrolled, passive, lam_c, tau_S, lam_S, lam) -> float:
    """The measured squeeze and the squeeze torques (module docstring).

    ``h`` (m × 6) the measured end-effector wrenches; ``P`` the constant ``(Â Âᵀ)⁻¹ Â``; ``lam`` ←
    the measured ``λ_S`` at ``controlled``; ``lam_S`` ← the commanded ``λ_S`` (``lam_c`` at
    ``controlled``, eq. 14 at ``uncontrolled`` when there are passive joints); ``tau_S`` ←
    ``Dᵀ Âᵀ λ_S``, zero at the passive joints. With Âᵀ's consecutive differences
    (:func:`coopmanip.forces.squeeze_basis`), ``Âᵀ λ_S`` has block ``λ_j − λ_{j−1}``. Returns
    the condition number of eq. (14)'s system (0 without passive joints; the caller refuses
    a large one).
    """
    m = r_body.shape[0]
    ns = 6 * (m - 1)
    # measured: h_o,i = [f_i; m_i + r_i × f_i], h_oS = h_o − A mean, λ = P h_oS
    R = np.empty((3, 3))
    rotation_rpy(x_o[3], x_o[4], x_o[5], R)
    h_o, mean = np.empty(6 * m), np.zeros(6)
    for i in range(m):
        rx = R[0, 0] * r_body[i, 0] + R[0, 1] * r_body[i, 1] + R[0, 2] * r_body[i, 2]
        ry = R[1, 0] * r_body[i, 0] + R[1, 1] * r_body[i, 1] + R[1, 2] * r_body[i, 2]
        rz = R[2, 0] * r_body[i, 0] + R[2, 1] * r_body[i, 1] + R[2, 2] * r_body[i, 2]
        fx, fy, fz = h[i, 0], h[i, 1], h[i, 2]
        h_o[6 * i + 0], h_o[6 * i + 1], h_o[6 * i + 2] = fx, fy, fz
        h_o[6 * i + 3] = h[i, 3] + (ry * fz - rz * fy)
        h_o[6 * i + 4] = h[i, 4] + (rz * fx - rx * fz)
        h_o[6 * i + 5] = h[i, 5] + (rx * fy - ry * fx)
        for a in range(6):
            mean[a] += h_o[6 * i + a]
    for a in range(6):
        mean[a] /= m
    for i in range(m):
        for a in range(6):
            h_o[6 * i + a] -= mean[a]
    for k in range(controlled.shape[0]):
        s = 0.0
        for b in range(6 * m):
            s += P[controlled[k], b] * h_o[b]
        lam[k] = s
    # DT_At = Dᵀ Âᵀ: column block j of Âᵀ is e_j − e_{j+1}, so DT_At[:, 6j + a] = D_jᵀ[:, a] − D_{j+1}ᵀ[:, a]
    n_q = 6 * m
    DtA = np.zeros((n_q, ns))
    for j in range(m - 1):
        for a in range(6):
            for b in range(6):
                DtA[6 * j + b, 6 * j + a] = D[j, a, b]
                DtA[6 * (j + 1) + b, 6 * j + a] = -D[j + 1, a, b]
    for k in range(ns):
        lam_S[k] = 0.0
    for k in range(controlled.shape[0]):
        lam_S[controlled[k]] = lam_c[k]
    cond = 0.0
    n_u = uncontrolled.shape[0]
    if n_u > 0:  # eq. (14): D_pᵀ Âᵀ λ_S = 0 for λ_Sn
        Dn = np.empty((n_u, n_u))
        rn = np.zeros(n_u)
        p = 0
        for j in range(n_q):
            if passive[j]:
                for c in range(n_u):
                    Dn[p, c] = DtA[j, uncontrolled[c]]
                s = 0.0
                for k in range(controlled.shape[0]):
                    s -= DtA[j, controlled[k]] * lam_c[k]
                rn[p] = s
                p += 1
        sv = np.linalg.svd(Dn)[1]
        cond = sv[0] / sv[n_u - 1] if sv[n_u - 1] > 0.0 else np.inf
        LU, piv = np.empty((n_u, n_u)), np.empty(n_u, np.int64)
        x = np.empty(n_u)
        if lu_factor(Dn, LU, piv):
            lu_solve(LU, piv, rn, x)
            for c in range(n_u):
                lam_S[uncontrolled[c]] = x[c]
    for j in range(n_q):
        s = 0.0
        for k in range(ns):
            s += DtA[j, k] * lam_S[k]
        tau_S[j] = 0.0 if passive[j] else s
    return cond

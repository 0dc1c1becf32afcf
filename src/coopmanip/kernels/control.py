"""Compiled controller step: sensors in, torques out (same laws as :mod:`coopmanip.controllers`).

Controller constants are packed by :func:`coopmanip.kernels.pack.pack_controller` into
``(ci, cf, Xb)``: integers (law, basis, squeeze flags, index lists), floats (gains,
task, squeeze gain and set-point) and the LPV basis matrices ``X_j``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coopmanip.kernels.chain import ARM_STRIDE, O_GRASP, chain_state, grasp_lever, inv3, solve_inplace, tip_jacobian3, tip_pose3, wrap

LAW_COMPUTED_TORQUE, LAW_GAME, LAW_LPV = 0, 1, 2
BASIS_PAPER, BASIS_CONSTANT, BASIS_AFFINE = 0, 1, 2

# integer layout: [law, basis, squeeze_on, n_ctrl, n_unc, n_passive, ctrl idx..., unc idx..., passive joint idx...]
CI_LAW, CI_BASIS, CI_SQ, CI_NC, CI_NU, CI_NP, CI_LISTS = 0, 1, 2, 3, 4, 5, 6
# float layout
CF_KP, CF_KD = 0, 3  # computed torque
CF_T11INV, CF_T12, CF_RINV = 0, 9, 18  # game theory (row-major 3 × 3 each)
CF_TASK = 27  # x_start (3), x_end (3), duration
CF_DT = 34
CF_SQ = 35  # squeeze gain (n_ctrl) then desired (n_ctrl)


@njit(cache=True, inline="always", error_model="numpy")
def mm(A, B, out, transpose_a=False):
    """``out = A B`` (or ``Aᵀ B``) for 3 × 3 matrices, without BLAS call overhead."""
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for k in range(3):
                acc += (A[k, r] if transpose_a else A[r, k]) * B[k, c]
            out[r, c] = acc


@njit(cache=True, inline="always", error_model="numpy")
def mv(A, x, out, transpose_a=False):
    """``out = A x`` (or ``Aᵀ x``) for a 3 × 3 matrix."""
    for r in range(3):
        acc = 0.0
        for k in range(3):
            acc += (A[k, r] if transpose_a else A[r, k]) * x[k]
        out[r] = acc


@njit(cache=True, error_model="numpy")
def quintic(cf, t, xd, dxd, ddxd):
    """Reference of :class:`coopmanip.task.QuinticTask`."""
    T = cf[CF_TASK + 6]
    tau = min(max(t / T, 0.0), 1.0)
    s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    inside = 1.0 if t < T else 0.0
    ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / T * inside
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T) * inside
    for k in range(3):
        d = cf[CF_TASK + 3 + k] - cf[CF_TASK + k]
        xd[k] = cf[CF_TASK + k] + s * d
        dxd[k] = ds * d
        ddxd[k] = dds * d


@njit(cache=True, error_model="numpy")
def object_from_encoders(P, q, dq, x, v, tip, Jt, vt):
    """Object pose and velocity from arm 1's encoders (forward kinematics); ``tip, Jt, vt`` are scratch."""
    tip_pose3(P, 0, q, 0, tip)
    phi = wrap(tip[2] - P[O_GRASP + 2])
    rx, ry = grasp_lever(P, 0, phi)
    x[0], x[1], x[2] = tip[0] - rx, tip[1] - ry, phi
    tip_jacobian3(P, 0, q, 0, Jt)
    vt[:] = 0.0
    for r in range(3):
        for c in range(3):
            vt[r] += Jt[r, c] * dq[c]
    v[0], v[1], v[2] = vt[0] + ry * vt[2], vt[1] - rx * vt[2], vt[2]


@njit(cache=True, error_model="numpy")
def lpv_input(ci, Xb, e, de, u, f, X, y):
    """``u = −B2ᵀ X⁻¹(ρ) x̃`` with ``X(ρ) = Σ_j f_j(ρ) X_j``, ``ρ = e`` (paper §6.1); ``f, X, y`` are scratch."""
    nb = Xb.shape[0]
    basis = ci[CI_BASIS]
    f[0] = 1.0
    if basis == BASIS_PAPER:
        f[1], f[2], f[3] = e[0], e[1], np.cos(e[2])
    elif basis == BASIS_AFFINE:
        f[1], f[2], f[3] = e[0], e[1], e[2]
    X[:] = 0.0
    for j in range(nb):
        for r in range(6):
            for c in range(6):
                X[r, c] += f[j] * Xb[j, r, c]
    y[:3] = de
    y[3:] = e
    if not solve_inplace(X, y, 6):
        return False
    for k in range(3):
        u[k] = -y[k]
    return True


@njit(cache=True, error_model="numpy")
def control_scratch_size(m):
    """Length of the float scratch buffer :func:`control_step` carves its work arrays from."""
    nq, ns = 3 * m, 3 * (m - 1)
    return 9 * (3 * m + 8) + 3 * 16 + 2 * nq + 6 + 36 + 6 + (3 + nq) * (nq + 1) + (3 + nq) ** 2 + 2 * ns * ns + 2 * ns \
        + nq * ns + nq + 16


@njit(cache=True, inline="always", error_model="numpy")
def _carve(Z, off, n):
    return Z[off : off + n], off + n


@njit(cache=True, error_model="numpy")
def control_step(Pn, m, ci, cf, Xb, t, q_meas, dq_meas, h_meas, integral, W, Z, tau_out, x, v, lam_out):
    """One control instant of :class:`coopmanip.controllers.cooperative.CooperativeController`.

    Writes the torques, the estimated object state and the measured controlled squeeze;
    updates ``integral`` in place. ``Z`` is a float scratch buffer of
    :func:`control_scratch_size` (no allocation per step). Returns False if the
    measured pose is out of reach.
    """
    nq = 3 * m
    ns = 3 * (m - 1)
    o = 0
    a, o = _carve(Z, o, 9 * m)
    Bq = a.reshape((m, 3, 3))
    a, o = _carve(Z, o, 9 * m)
    Bqd = a.reshape((m, 3, 3))
    a, o = _carve(Z, o, 9 * m)
    G = a.reshape((m, 3, 3))
    a, o = _carve(Z, o, 9)
    Mbar = a.reshape((3, 3))
    a, o = _carve(Z, o, 9)
    Cbar = a.reshape((3, 3))
    a, o = _carve(Z, o, 9)
    Jo = a.reshape((3, 3))
    a, o = _carve(Z, o, 9)
    tmp = a.reshape((3, 3))
    a, o = _carve(Z, o, 9)
    tmp2 = a.reshape((3, 3))
    a, o = _carve(Z, o, 9)
    BtM = a.reshape((3, 3))
    a, o = _carve(Z, o, 9)
    Jt0 = a.reshape((3, 3))
    gbar, o = _carve(Z, o, 3)
    t3, o = _carve(Z, o, 3)
    xd, o = _carve(Z, o, 3)
    dxd, o = _carve(Z, o, 3)
    ddxd, o = _carve(Z, o, 3)
    ddxc, o = _carve(Z, o, 3)
    s, o = _carve(Z, o, 3)
    u, o = _carve(Z, o, 3)
    rv, o = _carve(Z, o, 3)
    tv1, o = _carve(Z, o, 3)
    qdd, o = _carve(Z, o, 3)
    e, o = _carve(Z, o, 3)
    de, o = _carve(Z, o, 3)
    mean, o = _carve(Z, o, 3)
    tip, o = _carve(Z, o, 3)
    vt, o = _carve(Z, o, 3)
    hoM, o = _carve(Z, o, nq)
    ho, o = _carve(Z, o, nq)
    fb, o = _carve(Z, o, 6)
    a, o = _carve(Z, o, 36)
    X6 = a.reshape((6, 6))
    y6, o = _carve(Z, o, 6)
    nr = 3 + nq
    a, o = _carve(Z, o, nr * nq)
    L = a.reshape((nr, nq))
    rhs, o = _carve(Z, o, nr)
    a, o = _carve(Z, o, nr * nr)
    LLt = a.reshape((nr, nr))
    a, o = _carve(Z, o, ns * ns)
    AA = a.reshape((ns, ns))
    a, o = _carve(Z, o, ns * ns)
    Dn = a.reshape((ns, ns))
    lam, o = _carve(Z, o, ns)
    lamS, o = _carve(Z, o, ns)
    a, o = _carve(Z, o, nq * ns)
    DtAt = a.reshape((nq, ns))
    rn, o = _carve(Z, o, nq)
    object_from_encoders(Pn, q_meas, dq_meas, x, v, tip, Jt0, vt)
    if not chain_state(Pn, m, x, v, q_meas, W, False):
        return False
    dq, Jt, Jtd, Mi, Ci, gi, Jti, lev = W[1], W[2], W[3], W[4], W[5], W[6], W[7], W[8]
    g0 = ARM_STRIDE * m
    mo, Io, gx, gy = Pn[g0 + 1], Pn[g0 + 2], Pn[g0 + 3], Pn[g0 + 4]
    # B_q,i = J_tip⁻¹ J_oi ; Ḃ_q,i = J_tip⁻¹ (J̇_oi − J̇_tip B_q,i)      (eq. 1)
    Mbar[:] = 0.0
    Cbar[:] = 0.0
    Mbar[0, 0], Mbar[1, 1], Mbar[2, 2] = mo, mo, Io
    gbar[0], gbar[1], gbar[2] = -mo * gx, -mo * gy, 0.0
    for i in range(m):
        rx, ry = lev[i, 0], lev[i, 1]
        Jo[0, 0], Jo[0, 1], Jo[0, 2] = 1.0, 0.0, -ry
        Jo[1, 0], Jo[1, 1], Jo[1, 2] = 0.0, 1.0, rx
        Jo[2, 0], Jo[2, 1], Jo[2, 2] = 0.0, 0.0, 1.0
        mm(Jti[i], Jo, Bq[i])
        mm(Jtd[i], Bq[i], tmp)
        for r in range(3):
            for c in range(3):
                tmp[r, c] = -tmp[r, c]
        tmp[0, 2] += -rx * v[2]
        tmp[1, 2] += -ry * v[2]
        mm(Jti[i], tmp, Bqd[i])
        mm(Bq[i], Mi[i], BtM, True)
        mm(BtM, Bq[i], tmp)
        mm(BtM, Bqd[i], tmp2)
        for r in range(3):
            for c in range(3):
                Mbar[r, c] += tmp[r, c]
                Cbar[r, c] += tmp2[r, c]
        mm(Ci[i], Bq[i], tmp)
        mm(Bq[i], tmp, tmp2, True)
        for r in range(3):
            for c in range(3):
                Cbar[r, c] += tmp2[r, c]
        mv(Bq[i], gi[i], t3, True)
        for r in range(3):
            gbar[r] += t3[r]
    # reference and errors (eq. 21)
    quintic(cf, t, xd, dxd, ddxd)
    for k in range(3):
        e[k] = x[k] - xd[k]
        de[k] = v[k] - dxd[k]
    # position law → commanded object acceleration
    law = ci[CI_LAW]
    if law == LAW_COMPUTED_TORQUE:
        for k in range(3):
            ddxc[k] = ddxd[k] - cf[CF_KD + k] * de[k] - cf[CF_KP + k] * e[k]
    elif law == LAW_GAME:
        T11i = cf[CF_T11INV : CF_T11INV + 9].reshape((3, 3))
        T12 = cf[CF_T12 : CF_T12 + 9].reshape((3, 3))
        Ri = cf[CF_RINV : CF_RINV + 9].reshape((3, 3))
        T11 = tmp
        inv3(T11i, T11)
        mv(T11, de, s)
        mv(T12, e, t3)
        for k in range(3):
            s[k] += t3[k]  # s = T11 ė + T12 e
        mv(Ri, s, u)
        mv(Cbar, s, rv)
        for k in range(3):
            u[k] = -u[k]  # u = −R⁻¹ s (eq. 28)
            rv[k] -= u[k]
        BtM[:] = Mbar
        solve_inplace(BtM, rv, 3)  # r ← M̄⁻¹ (C̄ s − u)
        mv(T12, de, t3)
        for k in range(3):
            t3[k] += rv[k]
        mv(T11i, t3, rv)
        for k in range(3):
            ddxc[k] = ddxd[k] - rv[k]  # eq. (25)
    else:
        if not lpv_input(ci, Xb, e, de, u, fb, X6, y6):
            return False
        mv(Cbar, de, rv)
        BtM[:] = Mbar
        solve_inplace(BtM, rv, 3)
        for k in range(3):
            ddxc[k] = ddxd[k] + u[k] - rv[k]
    # full inverse dynamics τ_v at θ̈_c = B ẍ_c + Ḃ ẋ_o (SPEC §2), and G_i = J_tipᵀ J_oi⁻ᵀ
    tv1[0], tv1[1], tv1[2] = mo * ddxc[0] - mo * gx, mo * ddxc[1] - mo * gy, Io * ddxc[2]
    for i in range(m):
        mv(Bq[i], ddxc, qdd)
        mv(Bqd[i], v, t3)
        for k in range(3):
            qdd[k] += t3[k]
        for r_ in range(3):
            acc = gi[i, r_]
            for c in range(3):
                acc += Mi[i, r_, c] * qdd[c] + Ci[i, r_, c] * dq[3 * i + c]
            tau_out[3 * i + r_] = acc
        rx, ry = lev[i, 0], lev[i, 1]
        # G_i = J_tipᵀ J_oi⁻ᵀ, J_oi⁻¹ = [[1, 0, ry], [0, 1, −rx], [0, 0, 1]]
        for r_ in range(3):
            G[i, r_, 0] = Jt[i, 0, r_] + ry * Jt[i, 2, r_]
            G[i, r_, 1] = Jt[i, 1, r_] - rx * Jt[i, 2, r_]
            G[i, r_, 2] = Jt[i, 2, r_]
    # motion force h_oM: eq. (6) or, with passive joints, eq. (11)
    n_ctrl, n_unc, n_pas = ci[CI_NC], ci[CI_NU], ci[CI_NP]
    pas = ci[CI_LISTS + n_ctrl + n_unc : CI_LISTS + n_ctrl + n_unc + n_pas]
    if n_pas == 0:
        for i in range(m):
            hoM[3 * i : 3 * i + 3] = tv1 / m
    else:
        nr = 3 + n_pas
        L[:] = 0.0
        for i in range(m):
            for k in range(3):
                L[k, 3 * i + k] = 1.0
        rhs[:3] = tv1
        for p in range(n_pas):
            j = pas[p]
            i, k = j // 3, j % 3
            for c in range(3):
                L[3 + p, 3 * i + c] = -G[i, k, c]
            rhs[3 + p] = tau_out[j]
        for r_ in range(nr):
            for c in range(nr):
                acc = 0.0
                for j in range(nq):
                    acc += L[r_, j] * L[c, j]
                LLt[r_, c] = acc
        if not solve_inplace(LLt, rhs, nr):
            return False
        for j in range(nq):  # minimum-norm solution (pseudo-inverse)
            acc = 0.0
            for r_ in range(nr):
                acc += L[r_, j] * rhs[r_]
            hoM[j] = acc
    for i in range(m):
        for r_ in range(3):
            tau_out[3 * i + r_] += G[i, r_, 0] * hoM[3 * i] + G[i, r_, 1] * hoM[3 * i + 1] + G[i, r_, 2] * hoM[3 * i + 2]
    # squeeze-force integral law (eqs. 13, 15, 16)
    if ci[CI_SQ] == 1:
        ctrl = ci[CI_LISTS : CI_LISTS + n_ctrl]
        unc = ci[CI_LISTS + n_ctrl : CI_LISTS + n_ctrl + n_unc]
        # measured λ_S from the wrench sensors: h_o,i = J_oiᵀ h_i, h_oS = h_o − mean, λ = (ÂÂᵀ)⁻¹Â h_oS
        mean[:] = 0.0
        for i in range(m):
            rx, ry = lev[i, 0], lev[i, 1]
            h0, h1, h2 = h_meas[3 * i], h_meas[3 * i + 1], h_meas[3 * i + 2]
            ho[3 * i], ho[3 * i + 1], ho[3 * i + 2] = h0, h1, -ry * h0 + rx * h1 + h2
            for k in range(3):
                mean[k] += ho[3 * i + k] / m
        AA[:] = 0.0
        for j in range(m - 1):
            for k in range(3):
                lam[3 * j + k] = ho[3 * j + k] - ho[3 * (j + 1) + k]  # Â h_oS (the mean cancels)
                AA[3 * j + k, 3 * j + k] = 2.0
                if j > 0:
                    AA[3 * j + k, 3 * (j - 1) + k] = -1.0
                if j < m - 2:
                    AA[3 * j + k, 3 * (j + 1) + k] = -1.0
        solve_inplace(AA, lam, ns)
        gain = cf[CF_SQ : CF_SQ + n_ctrl]
        des = cf[CF_SQ + n_ctrl : CF_SQ + 2 * n_ctrl]
        lamS[:] = 0.0
        for c in range(n_ctrl):
            lam_out[c] = lam[ctrl[c]]
            lamS[ctrl[c]] = des[c] + gain[c] * integral[c]
        # Dᵀ Âᵀ (n_q × ns): D_i = J_oi⁻¹ J_tip,i, block (i, i) = D_iᵀ, block (i, i−1) = −D_iᵀ
        # D_iᵀ = (J_oi⁻¹ J_tip,i)ᵀ = G_i
        DtAt[:] = 0.0
        for i in range(m):
            for r_ in range(3):
                for c in range(3):
                    if i < m - 1:
                        DtAt[3 * i + r_, 3 * i + c] += G[i, r_, c]
                    if i > 0:
                        DtAt[3 * i + r_, 3 * (i - 1) + c] -= G[i, r_, c]
        if n_unc > 0:
            # λ_Sn from D_pᵀ Âᵀ λ_S = 0 (eq. 14)
            for p in range(n_pas):
                rn[p] = 0.0
                for c in range(n_unc):
                    Dn[p, c] = DtAt[pas[p], unc[c]]
                for c in range(n_ctrl):
                    rn[p] -= DtAt[pas[p], ctrl[c]] * lamS[ctrl[c]]
            if not solve_inplace(Dn, rn, n_unc):
                return False
            for c in range(n_unc):
                lamS[unc[c]] = rn[c]
        for j in range(nq):
            acc = 0.0
            for c in range(ns):
                acc += DtAt[j, c] * lamS[c]
            tau_out[j] += acc
        dt = cf[CF_DT]
        for c in range(n_ctrl):
            integral[c] += dt * (des[c] - lam_out[c])
    for p in range(n_pas):
        tau_out[pas[p]] = 0.0
    return True

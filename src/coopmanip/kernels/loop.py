"""Compiled closed loop: plant RK4 + digital controller, one sample or a batch in parallel.

``run_one`` is the single-run path (it records the trajectory); ``run_batch`` runs
many plants at once over all cores (``numba.prange``), keeping only the indexes so
that memory does not grow with the horizon. Both call the same per-step code, and
the indexes follow SPEC §2 with the rules of :mod:`coopmanip.experiments.indexes`
(trapezoid for ``x̃`` and ``h_oS``, exact zero-order-hold sum for ``τ``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from coopmanip.kernels.chain import (
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_SPEED,
    STATUS_UNREACHABLE,
    chain_state,
    constrained_accel,
    friction,
    make_work,
)
from coopmanip.kernels.control import control_scratch_size, control_step, quintic

# index vector layout
IX_L2SQ, IX_ETAU, IX_EHOS = 0, 1, 2
IX_RHO = 3  # max |ρ_i| / bound_i (3 values)
IX_RATE = 6  # max |ρ̇_i| / ν_i (3 values)
IX_FINAL_ERR = 9  # ‖x_o − x_o^d‖ at the end
N_INDEX = 10


@njit(cache=True, error_model="numpy")
def disturbance(dist, nq, t, out):
    """Windowed sines ``a_j exp(−(t − t_c)²/w) sin(ω_j t + φ_j)`` (paper §6 form).

    ``dist`` = [amplitudes (nq), frequencies (nq), phases (nq), t_c, w].
    """
    tc, w = dist[3 * nq], dist[3 * nq + 1]
    env = np.exp(-((t - tc) ** 2) / w)
    for j in range(nq):
        out[j] = dist[j] * env * np.sin(dist[nq + j] * t + dist[2 * nq + j])


@njit(cache=True, error_model="numpy")
def _rate(P, m, t, x, v, q_near, tau, dist, W, tf, td, tot, ddx, h, with_q=False):
    if not chain_state(P, m, x, v, q_near, W, with_q):
        return STATUS_UNREACHABLE
    return _accel(P, m, t, x, v, tau, dist, W, tf, td, tot, ddx, h)


@njit(cache=True, error_model="numpy")
def _accel(P, m, t, x, v, tau, dist, W, tf, td, tot, ddx, h):
    """Accelerations and wrenches at the chain state already in ``W``."""
    nq = 3 * m
    friction(P, m, W[1], tf)
    disturbance(dist, nq, t, td)
    for j in range(nq):
        tot[j] = tau[j] + td[j] + tf[j]
    if not constrained_accel(P, m, x, v, tot, W, ddx, h):
        return STATUS_NONFINITE
    return STATUS_OK


@njit(cache=True, error_model="numpy")
def plant_step(P, m, t, x, v, q, tau, dist, dt, substeps, W, scratch, a_start):
    """RK4 over ``dt`` with ``tau`` held; updates ``x, v, q`` in place. Returns a status.

    ``a_start`` is the acceleration already known at the start state (first stage).
    """
    tf, td, tot, h, R = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    a1, a2, a3, a4, xs, vs, v2, v3 = R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7]
    a1[:] = a_start
    hstep = dt / substeps
    for sub in range(substeps):
        if sub > 0:
            st = _rate(P, m, t, x, v, q, tau, dist, W, tf, td, tot, a1, h, True)
            if st != STATUS_OK:
                return st
            q[:] = W[0]
        for k in range(3):
            xs[k] = x[k] + 0.5 * hstep * v[k]
            vs[k] = v[k] + 0.5 * hstep * a1[k]
        st = _rate(P, m, t + 0.5 * hstep, xs, vs, q, tau, dist, W, tf, td, tot, a2, h)
        if st != STATUS_OK:
            return st
        v2[:] = vs
        for k in range(3):
            xs[k] = x[k] + 0.5 * hstep * v2[k]
            vs[k] = v[k] + 0.5 * hstep * a2[k]
        st = _rate(P, m, t + 0.5 * hstep, xs, vs, q, tau, dist, W, tf, td, tot, a3, h)
        if st != STATUS_OK:
            return st
        v3[:] = vs
        for k in range(3):
            xs[k] = x[k] + hstep * v3[k]
            vs[k] = v[k] + hstep * a3[k]
        st = _rate(P, m, t + hstep, xs, vs, q, tau, dist, W, tf, td, tot, a4, h)
        if st != STATUS_OK:
            return st
        v4 = vs
        for k in range(3):
            x[k] += hstep / 6.0 * (v[k] + 2.0 * v2[k] + 2.0 * v3[k] + v4[k])
            v[k] += hstep / 6.0 * (a1[k] + 2.0 * a2[k] + 2.0 * a3[k] + a4[k])
        t += hstep
    for k in range(3):
        if not (np.isfinite(x[k]) and np.isfinite(v[k])):
            return STATUS_NONFINITE
    return STATUS_OK


@njit(cache=True, error_model="numpy")
def run_one(Pt, Pn, m, ci, cf, Xb, dist, x0, q0, dt, steps, substeps, r_steps, max_speed, rho_bound, rate_bound,
            noise_q, noise_dq, noise_h, record, rec_x, rec_v, rec_q, rec_dq, rec_tau, rec_td, rec_h, rec_hoS,
            rec_lam, index):
    """Closed loop of :func:`coopmanip.simulation.simulate` for one plant.

    Returns ``(status, k)``: status 0 if the run finished, else the control step ``k``
    where it stopped. ``index`` receives the indexes (layout ``IX_*``).
    """
    nq = 3 * m
    W = make_work(m)
    Wc = make_work(m)
    scratch = (np.zeros(nq), np.zeros(nq), np.zeros(nq), np.zeros(nq), np.zeros((8, 3)))
    Zc = np.zeros(control_scratch_size(m))
    x, v = x0.copy(), np.zeros(3)
    q = q0.copy()
    tau = np.zeros(nq)
    integral = np.zeros(max(ci[3], 1))
    xe, ve = np.empty(3), np.empty(3)
    lam = np.zeros(max(ci[3], 1))
    xd, dxd, ddxd = np.empty(3), np.empty(3), np.empty(3)
    h = np.zeros(nq)
    hm, qm, dqm = np.zeros(nq), np.zeros(nq), np.zeros(nq)
    ddx = np.empty(3)
    tf, td, tot = scratch[0], scratch[1], scratch[2]
    index[:] = 0.0
    prev_l2 = 0.0
    prev_hs = 0.0
    for k in range(steps + 1):
        t = k * dt
        # wrench sensors see the wrench under the torque held so far
        st = _rate(Pt, m, t, x, v, q, tau, dist, W, tf, td, tot, ddx, h, True)
        if st != STATUS_OK:
            return st, k
        q[:] = W[0]
        for j in range(nq):
            qm[j] = W[0][j] + noise_q[k, j]
            dqm[j] = W[1][j] + noise_dq[k, j]
            hm[j] = h[j] + noise_h[k, j]
        if not control_step(Pn, m, ci, cf, Xb, t, qm, dqm, hm, integral, Wc, Zc, tau, xe, ve, lam):
            return STATUS_UNREACHABLE, k
        # the true wrench under the new torque (same chain state), and its squeeze part at the object's COM
        st = _accel(Pt, m, t, x, v, tau, dist, W, tf, td, tot, ddx, h)
        if st != STATUS_OK:
            return st, k
        lev = W[8]
        mean0, mean1, mean2 = 0.0, 0.0, 0.0
        for i in range(m):
            mean0 += h[3 * i] / m
            mean1 += h[3 * i + 1] / m
            mean2 += (-lev[i, 1] * h[3 * i] + lev[i, 0] * h[3 * i + 1] + h[3 * i + 2]) / m
        hs_sum = 0.0
        for i in range(m):
            s0 = h[3 * i] - mean0
            s1 = h[3 * i + 1] - mean1
            s2 = (-lev[i, 1] * h[3 * i] + lev[i, 0] * h[3 * i + 1] + h[3 * i + 2]) - mean2
            hs_sum += abs(s0) + abs(s1) + abs(s2)
            if record:
                rec_hoS[k, 3 * i], rec_hoS[k, 3 * i + 1], rec_hoS[k, 3 * i + 2] = s0, s1, s2
        quintic(cf, t, xd, dxd, ddxd)
        l2 = 0.0
        for j in range(3):
            l2 += (x[j] - xd[j]) ** 2 + (v[j] - dxd[j]) ** 2
            index[IX_RHO + j] = max(index[IX_RHO + j], abs(x[j] - xd[j]) / rho_bound[j])
            index[IX_RATE + j] = max(index[IX_RATE + j], abs(v[j] - dxd[j]) / rate_bound[j])
        if k <= r_steps:
            if k > 0:
                index[IX_L2SQ] += 0.5 * dt * (l2 + prev_l2)
                index[IX_EHOS] += 0.5 * dt * (hs_sum + prev_hs)
            if k < r_steps:
                for j in range(nq):
                    index[IX_ETAU] += abs(tau[j]) * dt
        prev_l2, prev_hs = l2, hs_sum
        if record:
            rec_x[k], rec_v[k], rec_q[k], rec_dq[k] = x, v, q, W[1]
            rec_tau[k], rec_td[k], rec_h[k] = tau, td, h
            rec_lam[k, : lam.shape[0]] = lam
        if k == steps:
            e2 = 0.0
            for j in range(3):
                e2 += (x[j] - xd[j]) ** 2
            index[IX_FINAL_ERR] = np.sqrt(e2)
            break
        st = plant_step(Pt, m, t, x, v, q, tau, dist, dt, substeps, W, scratch, ddx)
        if st != STATUS_OK:
            return st, k + 1
        for j in range(nq):
            if abs(W[1][j]) > max_speed:
                return STATUS_SPEED, k + 1
    return STATUS_OK, steps


@njit(cache=True, error_model="numpy")
def sensor_noise(seed, steps, nq, scale):
    """Seeded Gaussian sensor noise for every control instant: (σ_q, σ_dq, σ_h) · N(0, 1)."""
    np.random.seed(seed)
    n_q = np.zeros((steps + 1, nq))
    n_dq = np.zeros((steps + 1, nq))
    n_h = np.zeros((steps + 1, nq))
    if scale[0] != 0.0 or scale[1] != 0.0 or scale[2] != 0.0:
        for k in range(steps + 1):
            for j in range(nq):
                n_q[k, j] = scale[0] * np.random.standard_normal()
                n_dq[k, j] = scale[1] * np.random.standard_normal()
                n_h[k, j] = scale[2] * np.random.standard_normal()
    return n_q, n_dq, n_h


@njit(cache=True, parallel=True, error_model="numpy")
def run_batch(Pt, Pn, m, ci, cf, Xb, dist, x0, q0, dt, steps, substeps, r_steps, max_speed, rho_bound, rate_bound,
              noise_scale, seeds, index, status, fail_step):
    """``run_one`` for every row of ``Pt`` (true plants) and ``dist`` (disturbances), in parallel.

    Sensor noise is drawn per sample from its own seed (``noise_scale`` = σ_q, σ_dq, σ_h).
    """
    B = Pt.shape[0]
    nq = 3 * m
    for b in prange(B):
        n_q, n_dq, n_h = sensor_noise(seeds[b], steps, nq, noise_scale)
        d1 = np.zeros((1, 3))
        d2 = np.zeros((1, nq))
        dl = np.zeros((1, 1))
        idx = np.zeros(N_INDEX)
        st, k = run_one(Pt[b], Pn, m, ci, cf, Xb, dist[b], x0, q0, dt, steps, substeps, r_steps, max_speed,
                        rho_bound, rate_bound, n_q, n_dq, n_h, False, d1, d1, d2, d2, d2, d2, d2, d2, dl, idx)
        index[b] = idx
        status[b] = st
        fail_step[b] = k

"""The compiled closed loop: exact plant (RK4, zero-order hold), sensors, digital controller, indexes.

One loop for every use. :func:`run_lanes` advances ``L`` lanes (samples) in lock-step: a
single run (:func:`coopmanip.simulation.simulate`) is one lane with recording on; a
campaign runs blocks of :data:`BLOCK` lanes on parallel threads (:func:`run_blocks`; the
compiled loop releases the GIL). Lanes do not
interact and every lane executes the same instructions, so a campaign sample equals the
single run of the same plant, seed and controller bit for bit.

At each control instant ``t_k = k·dt``: the chain state of the true plant; the wrench
sensors see the wrench under the torque held so far; the sensors of
:class:`coopmanip.simulation.SensorModel` (:func:`_measure`: encoder quantisation, velocity by
filtered finite differences, wrench low-pass, their states held here) and their noise
(:func:`coopmanip.kernels.lanes.normal_pair`, keyed by seed, step and channel); the
controller computes ``τ_k``; the true wrench under ``τ_k`` (same
factorisation) gives ``h`` and ``ẍ_o`` for the indexes and the first RK4 stage; then RK4
over ``[t_k, t_k + dt)`` with ``τ_k`` held, ``τ_d`` and friction at every stage.

Indexes follow SPEC §2 with the rules of :mod:`coopmanip.experiments.indexes`: trapezoid
for ``x̃`` and ``h_oS``, exact zero-order-hold sum for ``τ``; from the plant's signals, or
(``Horizon.measured_indexes``) from the measured ones: the object state from the encoders
and the squeeze part of the measured wrenches at that pose. A lane that fails (a grasp
out of reach, a non-finite state, a joint speed beyond the limit) gets its status and step,
its indexes stop, and it restarts from the initial state so that it stays finite while
the rest of its block runs on.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
from numba import njit

from coopmanip.jit import compile_beside, first_compile
from coopmanip.kernels.control import ControlWork, control, control_work, reference
from coopmanip.kernels.lanes import lane_kernel, normal_pair
from coopmanip.kernels.layout import (
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_SPEED,
    STATUS_UNREACHABLE,
    FaultArrays,
    FaultRecovery,
    IndexArrays,
    Recording,
    SensorArrays,
)
from coopmanip.kernels.plant import (
    ChainWork,
    chain,
    chain_work,
    disturbance,
    dynamics_factor,
    dynamics_solve,
    joint_angles,
)

__all__ = ["BLOCK", "run_lanes", "run_blocks", "no_recording", "noise_table", "shared_disturbance"]

#: Lanes per campaign block (8 AVX2 vectors of doubles).
BLOCK = 32


@njit(cache=True, inline="always", error_model="numpy")
def _fail(alive, out, bad, code, step):
    """Record the first failure of each live lane."""
    for l in range(alive.shape[0]):
        if alive[l] and bad[l] != 0.0:
            alive[l] = False
            out.status[l] = code
            out.fail_step[l] = step


@lane_kernel
def _noise(sensors, k, nq, Z):
    """Standard normal noise of control step ``k`` into ``Z`` (3 n_q, L): rows q, q̇, h.

    Channel ``j`` is pair ``j // 2`` of :func:`normal_pair`; kinds whose σ is zero in every
    lane are left at zero (their values would be multiplied by zero).
    """
    L = Z.shape[1]
    on_q, on_dq, on_h = False, False, False
    for l in range(L):
        on_q = on_q or sensors.sigma_q[l] != 0.0
        on_dq = on_dq or sensors.sigma_dq[l] != 0.0
        on_h = on_h or sensors.sigma_h[l] != 0.0
    for p in range((3 * nq + 1) // 2):
        j0, j1 = 2 * p, 2 * p + 1
        k0 = 0 if j0 < nq else (1 if j0 < 2 * nq else 2)
        k1 = 0 if j1 < nq else (1 if j1 < 2 * nq else 2)
        need = ((k0 == 0 and on_q) or (k0 == 1 and on_dq) or (k0 == 2 and on_h)
                or (k1 == 0 and on_q) or (k1 == 1 and on_dq) or (k1 == 2 and on_h))
        if need:
            for l in range(L):
                z0, z1 = normal_pair(sensors.seed[l], k, p)
                Z[j0, l] = z0
                if j1 < 3 * nq:
                    Z[j1, l] = z1


@njit(cache=True, error_model="numpy")
def noise_table(seed, steps, nq):
    """The standard normal sensor noise of one seed: (steps + 1, 3 n_q), rows q, q̇, h of each step."""
    one, zero = np.ones(1), np.zeros(1)
    sensors = SensorArrays(one, one, one, np.full(1, seed, dtype=np.int64), zero, zero, zero)
    Z = np.zeros((3 * nq, 1))
    out = np.zeros((steps + 1, 3 * nq))
    for k in range(steps + 1):
        _noise(sensors, k, nq, Z)
        out[k] = Z[:, 0]
    return out


class SensorWork(NamedTuple):
    """The sensors' states (lanes last): the loop holds them, not the controller."""

    q_prev: np.ndarray  # (n_q, L) measured q of the previous instant (finite differences)
    dq_f: np.ndarray  # (n_q, L) velocity filter state
    h_f: np.ndarray  # (n_q, L) wrench filter state
    hs: np.ndarray  # (4, L) measured squeeze: mean object wrench, Σ|h_oS| (measured indexes)


@lane_kernel
def _measure(sensors, Sw, k, dt, W, h, Z, alive, qm, dqm, hm):
    """What the sensors give at step ``k`` (:class:`coopmanip.simulation.SensorModel`, same arithmetic):

    ``q_m = round(q / Δ) Δ + σ_q z`` (Δ = 2π / counts; ``q`` itself without an encoder step);
    ``q̇_m`` = the low-pass ``y ← y + α_v ((q_m − q_m,prev)/dt − y)`` of the backward difference
    (0 at the first instant), or the true ``q̇`` without a velocity filter, ``+ σ_q̇ z``;
    ``h_m`` = the low-pass ``y ← y + α_h (h + σ_h z − y)`` started at the first sample, or the raw
    noisy wrench. A lane that failed (restarted at rest) starts its filters afresh.
    """
    nq, L = qm.shape[0], qm.shape[1]
    for j in range(nq):
        for l in range(L):
            first = k == 0 or not alive[l]
            step, av, ah = sensors.encoder_step[l], sensors.velocity_alpha[l], sensors.wrench_alpha[l]
            qt = W.q[j, l]
            qq = np.floor(qt / step + 0.5) * step if step > 0.0 else qt
            qv = qq + sensors.sigma_q[l] * Z[j, l]
            u = 0.0 if first else (qv - Sw.q_prev[j, l]) / dt
            yv = 0.0 if first else Sw.dq_f[j, l] + av * (u - Sw.dq_f[j, l])
            Sw.dq_f[j, l] = yv
            Sw.q_prev[j, l] = qv
            qm[j, l] = qv
            dqm[j, l] = (yv if av > 0.0 else W.dq[j, l]) + sensors.sigma_dq[l] * Z[nq + j, l]
            hr = h[j, l] + sensors.sigma_h[l] * Z[2 * nq + j, l]
            yh = hr if first else Sw.h_f[j, l] + ah * (hr - Sw.h_f[j, l])
            Sw.h_f[j, l] = yh
            hm[j, l] = yh if ah > 0.0 else hr


@lane_kernel
def _object_squeeze(lever, h, hs, h_oS, k, record):
    """The squeeze part of the wrenches ``h`` (n_q, L) at the object's COM (``lever``: grasp levers of a
    chain): the mean object wrench into ``hs[0:3]``, ``Σ|h_oS|`` into ``hs[3]`` and, when recording,
    ``h_oS`` into ``h_oS[k]``. The plant's true squeeze and the measured one at the measured pose."""
    nq, L = h.shape[0], h.shape[1]
    m = nq // 3
    for r in range(4):
        for l in range(L):
            hs[r, l] = 0.0
    for i in range(m):
        for l in range(L):
            hs[0, l] += h[3 * i, l] / m
            hs[1, l] += h[3 * i + 1, l] / m
            hs[2, l] += (-lever[i, 1, l] * h[3 * i, l] + lever[i, 0, l] * h[3 * i + 1, l] + h[3 * i + 2, l]) / m
    for i in range(m):
        for l in range(L):
            s0 = h[3 * i, l] - hs[0, l]
            s1 = h[3 * i + 1, l] - hs[1, l]
            s2 = (-lever[i, 1, l] * h[3 * i, l] + lever[i, 0, l] * h[3 * i + 1, l] + h[3 * i + 2, l]) - hs[2, l]
            hs[3, l] += abs(s0) + abs(s1) + abs(s2)
            if record:
                h_oS[k, 3 * i, l], h_oS[k, 3 * i + 1, l], h_oS[k, 3 * i + 2, l] = s0, s1, s2


@njit(cache=True, inline="always", error_model="numpy")
def _finite_check(x, v, bad):
    for l in range(x.shape[1]):
        b = 0.0
        for k in range(3):
            if not (np.isfinite(x[k, l]) and np.isfinite(v[k, l])):
                b = 1.0
        bad[l] = b


@njit(cache=True, inline="always", error_model="numpy")
def _speed_check(W, max_speed, bad):
    nq, L = W.dq.shape[0], W.dq.shape[1]
    for l in range(L):
        b = 0.0
        for j in range(nq):
            if abs(W.dq[j, l]) > max_speed:
                b = 1.0
        bad[l] = b


@njit(cache=True, inline="always", error_model="numpy")
def _stage(St, W, D, shared, T, t, x, v, with_q, acc, out, step):
    """One evaluation of the plant's rate at ``(x, v)``: chain state (joints from ``T.q``'s branches),
    disturbance at ``t``, factorisation, and ``acc`` = ẍ_o, ``T.h`` under the held ``T.tau``."""
    bad = T.flags[0]
    chain(St, W, x, v, T.q, bad)
    if with_q:
        joint_angles(St, W, x, T.q)
    _fail(T.alive, out, bad, STATUS_UNREACHABLE, step)
    disturbance(D, shared, t, T.td)
    dynamics_factor(St, W, bad)
    _fail(T.alive, out, bad, STATUS_NONFINITE, step)
    dynamics_solve(St, W, T.tau_applied, T.td, acc, T.h)


class LoopWork(NamedTuple):
    """The closed loop's state and scratch arrays (lanes last), allocated by :func:`run_lanes`."""

    x: np.ndarray  # (3, L) object pose
    v: np.ndarray  # (3, L) object velocity
    q: np.ndarray  # (n_q, L) joint angles (the elbow branches held by continuity)
    tau: np.ndarray  # (n_q, L) commanded torque
    tau_applied: np.ndarray  # (n_q, L) delivered (held) torque: tau but at a failed joint
    tau_after: np.ndarray  # (n_q, L) the recovery law's torque
    td: np.ndarray  # (n_q, L) disturbance
    h: np.ndarray  # (n_q, L) wrenches
    qm: np.ndarray  # (n_q, L) measured q
    dqm: np.ndarray  # (n_q, L) measured q̇
    hm: np.ndarray  # (n_q, L) measured h
    Z: np.ndarray  # (3 n_q, L) standard normal noise of the step
    integral: np.ndarray  # (n_c, L) squeeze integral
    lam: np.ndarray  # (n_c, L) measured controlled squeeze
    integral_after: np.ndarray  # (n_c after, L) the recovery law's squeeze integral
    lam_after: np.ndarray  # (n_c after, L)
    rk: np.ndarray  # (8, 3, L) RK4 stages: a1, a2, a3, a4, x_s, v_s, v2, v3
    flags: np.ndarray  # (5, L) bad, cbad, prev ‖x̃‖², prev Σ|h_oS|, cbad of the recovery law
    hs: np.ndarray  # (4, L) mean object wrench, Σ|h_oS|
    ref: np.ndarray  # (2, 3) x^d, ẋ^d
    alive: np.ndarray  # (L,) bool


class Outputs(NamedTuple):
    """What the closed loop reports (build by keyword)."""

    indexes: IndexArrays  # each lane's indexes and status
    recording: Recording  # the trajectories (no rows: not recorded)


class FaultResponse(NamedTuple):
    """Each lane's actuator fault and the law that takes over when it is detected (build by keyword)."""

    faults: FaultArrays
    recovery: FaultRecovery


class Work(NamedTuple):
    """Everything the closed loop writes besides its outputs (allocated by :func:`run_lanes`)."""

    chain: ChainWork  # the true plant's chain terms
    control: ControlWork  # the controller's (before a fault is detected)
    control_after: ControlWork  # the recovery law's
    loop: LoopWork
    sensors: SensorWork  # the sensors' filter states


def run_lanes(St, Sn, ctrl, D, shared, sensors, hz, nv, out, rec, faults, recovery):
    """The closed loop of ``L`` lanes (``St``: true plants, ``D``: disturbances, ``sensors``: noise).

    ``Sn`` is the controller's nominal model in every lane, ``ctrl`` its constants, ``hz`` the
    horizon, ``faults`` each lane's actuator fault and ``recovery`` the law that takes over
    when it is detected (SPEC §7). Only the first ``nv`` lanes count (the others pad a
    block). Writes ``out`` (:class:`~coopmanip.kernels.layout.IndexArrays`) and, if
    ``rec.x_o`` has ``steps + 1`` rows, the trajectories into ``rec``. Allocates the work
    arrays here, in Python (a compiled allocator would re-compile the whole loop it calls),
    then runs :func:`_closed_loop`, which needs no reference counting. No two arrays passed
    may overlap (the loop is compiled with ``noalias`` arguments).
    """
    m, L = St.base.shape[0], St.base.shape[2]
    nq = 3 * m
    nc, nb = max(ctrl.controlled.shape[0], 1), max(recovery.after.controlled.shape[0], 1)
    T = LoopWork(
        x=np.empty((3, L)), v=np.zeros((3, L)), q=np.empty((nq, L)), tau=np.zeros((nq, L)),
        tau_applied=np.zeros((nq, L)), tau_after=np.zeros((nq, L)), td=np.zeros((nq, L)), h=np.zeros((nq, L)),
        qm=np.zeros((nq, L)), dqm=np.zeros((nq, L)), hm=np.zeros((nq, L)), Z=np.zeros((3 * nq, L)),
        integral=np.zeros((nc, L)), lam=np.zeros((nc, L)), integral_after=np.zeros((nb, L)),
        lam_after=np.zeros((nb, L)), rk=np.zeros((8, 3, L)), flags=np.zeros((5, L)), hs=np.zeros((4, L)),
        ref=np.zeros((2, 3)), alive=np.ones(L, dtype=np.bool_))
    Sw = SensorWork(q_prev=np.zeros((nq, L)), dq_f=np.zeros((nq, L)), h_f=np.zeros((nq, L)), hs=np.zeros((4, L)))
    work = Work(chain=chain_work(m, L), control=control_work(m, L, ctrl),
                control_after=control_work(m, L, recovery.after), loop=T, sensors=Sw)
    args = (St, Sn, ctrl, D, shared, sensors, hz, nv, Outputs(indexes=out, recording=rec),
            FaultResponse(faults=faults, recovery=recovery), work)
    if first_compile(_closed_loop, args):
        # the controller is half the loop's compile: compile it on the second core meanwhile (the
        # argument lists of the two calls in _digital_controller; another list only costs time)
        compile_beside(control, [
            (Sn, ctrl, work.control, 0.0, T.qm, T.dqm, T.hm, T.integral, T.tau, T.lam, T.flags[1]),
            (Sn, recovery.after, work.control_after, 0.0, T.qm, T.dqm, T.hm, T.integral_after, T.tau_after,
             T.lam_after, T.flags[4])])
    _closed_loop(*args)


@njit(cache=True, inline="always", error_model="numpy")
def _apply_faults(F, k, tau, applied):
    """What the actuators deliver at step ``k``: ``tau`` but zero at a lane's failed joint (SPEC §7)."""
    nq, L = tau.shape[0], tau.shape[1]
    for j in range(nq):
        for l in range(L):
            applied[j, l] = 0.0 if (j == F.joint[l] and k >= F.fault_step[l]) else tau[j, l]


@njit(cache=True, inline="always", error_model="numpy")
def _digital_controller(Sn, ctrl, recovery, F, K, Kb, T, t, k):
    """The controller of each lane at step ``k``: its law until the lane's switch step, then the
    recovery law, whose squeeze integral starts from the carried-over components. A law is
    evaluated only while some lane uses it: without faults this is one law, no extra cost.
    Returns whether the first law was evaluated (its work then holds the measured object state;
    otherwise the recovery law's does: both come from the same encoders and nominal model)."""
    L = T.tau.shape[1]
    cbad, cbad_after = T.flags[1], T.flags[4]
    n_before = 0
    for l in range(L):
        n_before += 1 if k < F.switch_step[l] else 0
    if n_before < L:  # carry the integral of the lanes switching now, before the old law updates it
        nb = T.integral_after.shape[0]
        for l in range(L):
            if k == F.switch_step[l]:
                for c in range(nb):
                    src = recovery.carry[c] if c < recovery.carry.shape[0] else -1
                    T.integral_after[c, l] = T.integral[src, l] if src >= 0 else 0.0
    if n_before > 0:
        control(Sn, ctrl, K, t, T.qm, T.dqm, T.hm, T.integral, T.tau, T.lam, cbad)
    if n_before < L:
        control(Sn, recovery.after, Kb, t, T.qm, T.dqm, T.hm, T.integral_after, T.tau_after, T.lam_after,
                cbad_after)
        nq = T.tau.shape[0]
        for l in range(L):
            if k >= F.switch_step[l]:
                cbad[l] = cbad_after[l]
                for j in range(nq):
                    T.tau[j, l] = T.tau_after[j, l]
    return n_before > 0


@lane_kernel
def _closed_loop(St, Sn, ctrl, D, shared, sensors, hz, nv, outputs, response, work):
    """The body of :func:`run_lanes` on preallocated ``work``, into ``outputs`` (:class:`Outputs`), each lane's
    fault and recovery law in ``response`` (:class:`FaultResponse`).

    Compiled without the runtime's reference counting (it allocates nothing): every array
    it touches is owned by the caller, and the inlined helpers' tuple arguments would
    otherwise cost two atomic operations per array per call.
    """
    W, K, Kb, T, Sw = work.chain, work.control, work.control_after, work.loop, work.sensors
    out, rec = outputs.indexes, outputs.recording
    F, recovery = response.faults, response.recovery
    m, L = St.base.shape[0], St.base.shape[2]
    nq = 3 * m
    nc = ctrl.controlled.shape[0] if ctrl.squeeze_on else 0
    nc_after = recovery.after.controlled.shape[0] if recovery.after.squeeze_on else 0
    record = rec.x_o.shape[0] > 0
    steps, dt = hz.steps, hz.dt
    x, v, q, tau, td, h = T.x, T.v, T.q, T.tau, T.td, T.h
    applied = T.tau_applied
    qm, dqm, hm, Z, integral, lam, alive = T.qm, T.dqm, T.hm, T.Z, T.integral, T.lam, T.alive
    a1, a2, a3, a4, xs, vs, v2, v3 = T.rk[0], T.rk[1], T.rk[2], T.rk[3], T.rk[4], T.rk[5], T.rk[6], T.rk[7]
    ddx = a1
    bad, cbad, prev_l2, prev_hs = T.flags[0], T.flags[1], T.flags[2], T.flags[3]
    hs, xd, dxd = T.hs, T.ref[0], T.ref[1]
    for l in range(L):
        for k in range(3):
            x[k, l] = hz.x0[k]
        for j in range(nq):
            q[j, l] = hz.q0[j]
    for l in range(L):
        out.l2_sq[l], out.e_tau[l], out.e_h_oS[l], out.final_error[l] = 0.0, 0.0, 0.0, 0.0
        out.status[l], out.fail_step[l] = STATUS_OK, steps
        for j in range(3):
            out.rho_ratio[j, l], out.rate_ratio[j, l] = 0.0, 0.0
    hstep = dt / hz.substeps
    for k in range(steps + 1):
        t = k * dt
        # the plant's state; the wrench sensors see the wrench under the torque held so far
        _stage(St, W, D, shared, T, t, x, v, True, ddx, out, k)
        _noise(sensors, k, nq, Z)
        for j in range(nq):
            for l in range(L):
                q[j, l] = W.q[j, l]
        _measure(sensors, Sw, k, dt, W, h, Z, alive, qm, dqm, hm)
        first_law = _digital_controller(Sn, ctrl, recovery, F, K, Kb, T, t, k)
        Km = K if first_law else Kb  # the controller's work holding the measured object state
        _fail(alive, out, cbad, STATUS_UNREACHABLE, k)
        if record or hz.measured_indexes:
            _object_squeeze(Km.chain.lever, hm, Sw.hs, rec.h_oS_m, k, record)
        _apply_faults(F, k, tau, applied)
        # the true wrench under the delivered torque (same state, same factorisation)
        dynamics_solve(St, W, applied, td, ddx, h)
        # indexes: squeeze part of h at the object's COM, errors (trapezoid), |τ| (zero-order hold)
        _object_squeeze(W.lever, h, hs, rec.h_oS, k, record)
        reference(ctrl, t, K.ref)
        for j in range(3):
            xd[j], dxd[j] = K.ref[0, j], K.ref[1, j]
        ex, ev, hsum = (Km.x, Km.v, Sw.hs[3]) if hz.measured_indexes else (x, v, hs[3])
        for l in range(L):
            if alive[l]:
                l2 = 0.0
                for j in range(3):
                    l2 += (ex[j, l] - xd[j]) ** 2 + (ev[j, l] - dxd[j]) ** 2
                    out.rho_ratio[j, l] = max(out.rho_ratio[j, l], abs(x[j, l] - xd[j]) / hz.rho_bound[j])
                    out.rate_ratio[j, l] = max(out.rate_ratio[j, l], abs(v[j, l] - dxd[j]) / hz.rate_bound[j])
                if k <= hz.r_steps:
                    if k > 0:
                        out.l2_sq[l] += 0.5 * dt * (l2 + prev_l2[l])
                        out.e_h_oS[l] += 0.5 * dt * (hsum[l] + prev_hs[l])
                    if k < hz.r_steps:
                        for j in range(nq):
                            out.e_tau[l] += abs(applied[j, l]) * dt
                prev_l2[l], prev_hs[l] = l2, hsum[l]
                if k == steps:
                    e2 = 0.0
                    for j in range(3):
                        e2 += (x[j, l] - xd[j]) ** 2
                    out.final_error[l] = np.sqrt(e2)
        if record:
            for l in range(L):
                for j in range(3):
                    rec.x_o[k, j, l], rec.dx_o[k, j, l] = x[j, l], v[j, l]
                    rec.x_m[k, j, l], rec.dx_m[k, j, l] = Km.x[j, l], Km.v[j, l]
                for j in range(nq):
                    rec.q[k, j, l], rec.dq[k, j, l] = q[j, l], W.dq[j, l]
                    rec.tau[k, j, l], rec.tau_d[k, j, l], rec.h[k, j, l] = tau[j, l], td[j, l], h[j, l]
                    rec.tau_applied[k, j, l] = applied[j, l]
                if k < F.switch_step[l]:
                    for c in range(nc):
                        rec.lam[k, c, l] = lam[c, l]
                else:
                    for c in range(nc_after):
                        rec.lam[k, c, l] = T.lam_after[c, l]
        if k == steps:
            break
        # RK4 over dt with τ held; the first stage's rate is the one just solved (ddx is a1)
        ts = t
        for sub in range(hz.substeps):
            if sub > 0:
                _stage(St, W, D, shared, T, ts, x, v, True, a1, out, k + 1)
                for j in range(nq):
                    for l in range(L):
                        q[j, l] = W.q[j, l]
            for j in range(3):
                for l in range(L):
                    xs[j, l] = x[j, l] + 0.5 * hstep * v[j, l]
                    vs[j, l] = v[j, l] + 0.5 * hstep * a1[j, l]
            _stage(St, W, D, shared, T, ts + 0.5 * hstep, xs, vs, False, a2, out, k + 1)
            for j in range(3):
                for l in range(L):
                    v2[j, l] = vs[j, l]
                    xs[j, l] = x[j, l] + 0.5 * hstep * v2[j, l]
                    vs[j, l] = v[j, l] + 0.5 * hstep * a2[j, l]
            _stage(St, W, D, shared, T, ts + 0.5 * hstep, xs, vs, False, a3, out, k + 1)
            for j in range(3):
                for l in range(L):
                    v3[j, l] = vs[j, l]
                    xs[j, l] = x[j, l] + hstep * v3[j, l]
                    vs[j, l] = v[j, l] + hstep * a3[j, l]
            _stage(St, W, D, shared, T, ts + hstep, xs, vs, False, a4, out, k + 1)
            for j in range(3):
                for l in range(L):
                    x[j, l] += hstep / 6.0 * (v[j, l] + 2.0 * v2[j, l] + 2.0 * v3[j, l] + vs[j, l])
                    v[j, l] += hstep / 6.0 * (a1[j, l] + 2.0 * a2[j, l] + 2.0 * a3[j, l] + a4[j, l])
            ts += hstep
        _finite_check(x, v, bad)
        _fail(alive, out, bad, STATUS_NONFINITE, k + 1)
        _speed_check(W, hz.max_speed, bad)
        _fail(alive, out, bad, STATUS_SPEED, k + 1)
        # failed lanes restart from the initial state so that they stay finite (results already kept)
        n_alive = 0
        for l in range(L):
            if alive[l]:
                if l < nv:
                    n_alive += 1
            else:
                for j in range(3):
                    x[j, l], v[j, l] = hz.x0[j], 0.0
                for j in range(nq):
                    q[j, l], tau[j, l], applied[j, l] = hz.q0[j], 0.0, 0.0
                for c in range(integral.shape[0]):
                    integral[c, l] = 0.0
        if n_alive == 0:
            break


@njit(cache=True, error_model="numpy")
def shared_disturbance(D):
    """Whether every lane has the same frequencies, t_c and w (the time functions are then formed once)."""
    nq, L = D.frequency.shape[0], D.frequency.shape[-1]
    for l in range(1, L):
        if D.center[l] != D.center[0] or D.width[l] != D.width[0]:
            return False
        for j in range(nq):
            if D.frequency[j, l] != D.frequency[j, 0]:
                return False
    return True


def _block(values, b):
    """Block ``b`` of a blocked NamedTuple (every field's leading axis), as C-contiguous views."""
    return type(values)(*(v[b] for v in values))


def no_recording(n_q: int) -> Recording:
    """A :class:`Recording` with no rows: the loop keeps the indexes only."""
    return Recording(*(np.zeros((0, 3, 1)) for _ in range(2)), *(np.zeros((0, n_q, 1)) for _ in range(7)),
                     np.zeros((0, 1, 1)), np.zeros((0, 3, 1)), np.zeros((0, 3, 1)), np.zeros((0, n_q, 1)))


def run_blocks(St, Sn, ctrl, D, sensors, hz, nv, out, faults, recovery, *, threads: int | None = None) -> None:
    """:func:`run_lanes` for every block (leading axis of every lane array), blocks in parallel.

    ``nv[b]`` is the number of real samples in block ``b``; ``faults`` has a block axis too,
    ``recovery`` is shared. The compiled loop releases the GIL, so blocks run on
    ``threads`` threads (default: the CPU count). The disturbance's time functions are
    shared within a block when all its lanes agree on them.
    """
    nblk = St.base.shape[0]
    m = St.base.shape[1]
    rec = no_recording(3 * m)

    def one(b: int) -> None:
        Db = _block(D, b)
        run_lanes(_block(St, b), Sn, ctrl, Db, shared_disturbance(Db), _block(sensors, b), hz, int(nv[b]),
                  _block(out, b), rec, _block(faults, b), recovery)

    workers = max(1, min(nblk, threads or os.cpu_count() or 1))
    if workers == 1:
        for b in range(nblk):
            one(b)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for future in [pool.submit(one, b) for b in range(nblk)]:
            future.result()

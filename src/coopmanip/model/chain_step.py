"""The spatial plant's control period in one compiled call, the arms on the compiled rigid-body kernels.

:func:`plant_period` takes every RK4 substep of one control period (the torque held) of a
spatial system of URDF arms without returning to Python: per stage, the object's state
(:func:`~coopmanip.model.chain_kernels.rk4_stage`), each arm's Newton inverse kinematics in
lockstep from the same seed as :class:`~coopmanip.model.spatial_chain.SpatialChain`'s path
(:func:`~coopmanip.model.chain_kernels.newton_advance`, the candidate's tip pose and Jacobian
by :func:`~coopmanip.model.rigid_body.tip_jacobian`), ``q̇ = J_tip⁻¹ J_o ẋ_o``, each arm's
``M``, ``C q̇ + g`` and ``J̇ q̇`` by :func:`~coopmanip.model.rigid_body.arm_terms`, and the
constrained dynamics (:func:`~coopmanip.model.chain_kernels.constrained_accelerations`).
The equations, the order of the operations and the seeds are those of
:meth:`coopmanip.plant.Plant._step_spatial_reference` (Pinocchio per arm), which stays the
oracle and the path that words a refusal: this kernel only reports which one (a status code).
:func:`arm_controller_terms` gives the controller every arm's ``M``, ``C``, ``g``, ``J``, ``J̇`` and
``J̇ q̇`` in one compiled call (:func:`~coopmanip.model.rigid_body.controller_terms`).

The model is a :class:`PlantModel` and the scratch a :class:`PlantWork` (both NamedTuples,
built by keyword: :func:`plant_model`, :func:`plant_work`). A work value must not be used
from two threads at once.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from coopmanip.model.chain_pack import pack_arm
from coopmanip.model.rigid_body import arm_terms, chain_work, controller_terms, tip_jacobian
from coopmanip.model.chain_kernels import (
    IK_DONE,
    IK_FIRST,
    ArmEvaluation,
    ChainOutputs,
    GraspFrames,
    JointFriction,
    NewtonIterate,
    NewtonSettings,
    ObjectModel,
    StageBase,
    constrained_accelerations,
    joint_velocities,
    newton_advance,
    rk4_stage,
)
from coopmanip.model.interface import IK_MAX_ITERATIONS, IK_MAX_STEP, IK_ROUND_OFF, IK_TOLERANCE

__all__ = ["PlantModel", "PlantWork", "plant_model", "plant_work", "plant_period", "arm_evaluation",
           "arm_controller_terms", "solve_tips",
           "PERIOD_OK", "PERIOD_NOT_FINITE", "PERIOD_UNREACHED", "PERIOD_SINGULAR", "PERIOD_PITCH"]

#: :func:`plant_period`'s status: the period done; a stage's state not finite; an arm's inverse kinematics
#: refused (pose not reached, or too near a singularity); a matrix singular; the object's pitch past its margin.
PERIOD_OK, PERIOD_NOT_FINITE, PERIOD_UNREACHED, PERIOD_SINGULAR, PERIOD_PITCH = 0, 1, 2, 3, 4


class PlantModel(NamedTuple):
    """One spatial system of m six-joint URDF arms, as :func:`plant_period` reads it. Build by keyword."""

    chains: tuple  # m ChainArrays (coopmanip.model.chain_pack.pack_arm)
    r_body: np.ndarray  # (m, 3) grasp points, object frame
    R_grasp: np.ndarray  # (m, 3, 3) grasp rotations
    mass: float  # the object's, kg
    inertia: np.ndarray  # (3, 3) about the COM, object axes
    gravity: np.ndarray  # (3,) world
    viscous: np.ndarray  # (6m,) friction: −(viscous q̇ + coulomb tanh(q̇ / coulomb_velocity))
    coulomb: np.ndarray  # (6m,)
    coulomb_velocity: np.ndarray  # (m,)
    min_sigma: np.ndarray  # (m,) each arm's ik_min_sigma
    pitch_limit: float  # |pitch| ≤ π/2 − PITCH_MARGIN


class PlantWork(NamedTuple):
    """The scratch of :func:`plant_period`; ``q``, ``dq``, ``J`` hold the period's start joints on entry and its
    end joints on return (the tip Jacobians of the last inverse kinematics)."""

    arms: tuple  # m ChainWork
    rk: np.ndarray  # (11, 6) rk4_stage's rows
    x_b: np.ndarray  # (6,) the substep's start pose
    cand: np.ndarray  # (m, 6) the inverse kinematics' candidates
    R_t: np.ndarray  # (m, 3, 3) grasp targets
    p_t: np.ndarray  # (m, 3)
    R_c: np.ndarray  # (m, 3, 3) the candidates' tip poses
    p_c: np.ndarray  # (m, 3)
    J_c: np.ndarray  # (m, 6, 6) the candidates' tip Jacobians
    q_ik: np.ndarray  # (m, 6) accepted points
    J_ik: np.ndarray  # (m, 6, 6)
    err: np.ndarray  # (m,)
    phase: np.ndarray  # (m,) int64
    low: np.ndarray  # (m,) bool
    q_s: np.ndarray  # (6m,) a stage's joints
    dq_s: np.ndarray  # (6m,)
    M: np.ndarray  # (m, 6, 6) arm terms at a stage
    bias: np.ndarray  # (m, 6)
    g: np.ndarray  # (m, 6)
    J_terms: np.ndarray  # (m, 6, 6)
    tip_acc: np.ndarray  # (m, 6)
    ddq: np.ndarray  # (6m,) constrained dynamics' outputs
    h: np.ndarray  # (m, 6)
    tau_f: np.ndarray  # (6m,)
    B: np.ndarray  # (m, 6, 6) q̇ = B ẋ_o at the last stage
    c: np.ndarray  # (m, 6)    q̈ = B ẍ_o + c
    B1: np.ndarray  # (m, 6, 6) the same at the substep's first stage
    c1: np.ndarray  # (m, 6)
    q: np.ndarray  # (6m,) joints at the period's start (in) and end (out)
    dq: np.ndarray  # (6m,)
    J: np.ndarray  # (m, 6, 6) tip Jacobians there


def plant_model(system) -> PlantModel:
    """The :class:`PlantModel` of a spatial system of six-joint URDF arms (``has_spatial_chain``)."""
    from coopmanip.model.objects import PITCH_MARGIN, pitch_limit

    obj, arms = system.obj, system.arms
    return PlantModel(
        chains=tuple(pack_arm(a) for a in arms),
        r_body=np.ascontiguousarray(obj.grasp_positions, dtype=float),
        R_grasp=np.ascontiguousarray(obj.grasp_rotations, dtype=float),
        mass=float(obj.mass),
        inertia=np.ascontiguousarray(obj.inertia_tensor, dtype=float),
        gravity=np.array(system.gravity, dtype=float),
        viscous=np.array([v for a in arms for v in a.viscous], dtype=float),
        coulomb=np.array([c for a in arms for c in a.coulomb], dtype=float),
        coulomb_velocity=np.array([a.coulomb_velocity for a in arms], dtype=float),
        min_sigma=np.array([a.ik_min_sigma for a in arms], dtype=float),
        pitch_limit=float(pitch_limit(PITCH_MARGIN)),
    )


def plant_work(m: int) -> PlantWork:
    """A fresh :class:`PlantWork` for ``m`` six-joint arms."""
    return PlantWork(
        arms=tuple(chain_work(6) for _ in range(m)), rk=np.zeros((11, 6)), x_b=np.zeros(6),
        cand=np.zeros((m, 6)), R_t=np.zeros((m, 3, 3)), p_t=np.zeros((m, 3)), R_c=np.zeros((m, 3, 3)),
        p_c=np.zeros((m, 3)), J_c=np.zeros((m, 6, 6)), q_ik=np.zeros((m, 6)), J_ik=np.zeros((m, 6, 6)),
        err=np.zeros(m), phase=np.zeros(m, dtype=np.int64), low=np.zeros(m, dtype=np.bool_),
        q_s=np.zeros(6 * m), dq_s=np.zeros(6 * m), M=np.zeros((m, 6, 6)), bias=np.zeros((m, 6)),
        g=np.zeros((m, 6)), J_terms=np.zeros((m, 6, 6)), tip_acc=np.zeros((m, 6)), ddq=np.zeros(6 * m),
        h=np.zeros((m, 6)), tau_f=np.zeros(6 * m), B=np.zeros((m, 6, 6)), c=np.zeros((m, 6)),
        B1=np.zeros((m, 6, 6)), c1=np.zeros((m, 6)), q=np.zeros(6 * m), dq=np.zeros(6 * m),
        J=np.zeros((m, 6, 6)),
    )


_OPTS = dict(cache=True, error_model="numpy")


@njit(**_OPTS)
def arm_evaluation(model, arms, q, dq, M, bias, g, J, tip_acc) -> None:
    """Every arm's ``M``, ``C q̇ + g``, ``g``, tip Jacobian and ``J̇ q̇`` at ``(q, q̇)`` (6m each), stacked arm 1
    first (:func:`~coopmanip.model.rigid_body.arm_terms`)."""
    for i in range(len(model.chains)):
        arm_terms(model.chains[i], q[6 * i: 6 * i + 6], dq[6 * i: 6 * i + 6], model.gravity, arms[i], M[i],
                  bias[i], g[i], J[i], tip_acc[i])


@njit(**_OPTS)
def arm_controller_terms(model, arms, q, dq, M, C, g, J, Jdot, tip_acc) -> None:
    """Every arm's ``M``, Christoffel ``C``, ``g``, tip Jacobian, its derivative ``J̇`` and ``J̇ q̇`` at
    ``(q, q̇)`` (6m each), stacked arm 1 first (:func:`~coopmanip.model.rigid_body.controller_terms`)."""
    for i in range(len(model.chains)):
        controller_terms(model.chains[i], q[6 * i: 6 * i + 6], dq[6 * i: 6 * i + 6], model.gravity, arms[i],
                         M[i], C[i], g[i], J[i], Jdot[i], tip_acc[i])


@njit(**_OPTS)
def _solve_tips(model, work) -> int:
    """The lockstep Newton inverse kinematics of :class:`~coopmanip.model.urdf.TipSolver` from ``work.cand`` to the
    targets ``work.R_t``, ``work.p_t``, each candidate's tip by the compiled kernels; the joints into
    ``work.q_ik``, the Jacobians into ``work.J_ik``. Returns :data:`PERIOD_OK`, :data:`PERIOD_UNREACHED` or
    :data:`PERIOD_SINGULAR`."""
    m = work.cand.shape[0]
    for i in range(m):
        work.phase[i] = IK_FIRST
    for k in range(IK_MAX_ITERATIONS + 1):
        for i in range(m):
            if work.phase[i] != IK_DONE:
                arm = work.arms[i]
                tip_jacobian(model.chains[i], work.cand[i], arm, work.J_c[i])
                for a in range(3):
                    work.p_c[i, a] = arm.tip_p[a]
                    for b in range(3):
                        work.R_c[i, a, b] = arm.tip_R[a, b]
        it = NewtonIterate(cand=work.cand, q=work.q_ik, J=work.J_ik, err=work.err, phase=work.phase, low=work.low)
        settings = NewtonSettings(max_step=IK_MAX_STEP, tolerance=IK_TOLERANCE, round_off=IK_ROUND_OFF,
                                  min_sigma=model.min_sigma)
        status = newton_advance(work.R_t, work.p_t, work.R_c, work.p_c, work.J_c, it, settings, k == IK_MAX_ITERATIONS)
        if status > 0:
            return PERIOD_OK if status == 1 else PERIOD_UNREACHED
        if status < 0:
            return PERIOD_SINGULAR
    return PERIOD_UNREACHED


@njit(**_OPTS)
def solve_tips(model, work, R_t, p_t, q_seed) -> int:
    """Every arm's tip to ``(R_t[i], p_t[i])`` by the lockstep Newton inverse kinematics from ``q_seed`` (6m),
    as :class:`~coopmanip.model.urdf.TipSolver` (the tips by the compiled kernels): the joints into
    ``work.q_ik``, the Jacobians into ``work.J_ik``. Returns :data:`PERIOD_OK`, :data:`PERIOD_UNREACHED` or
    :data:`PERIOD_SINGULAR` (the caller words a refusal)."""
    for i in range(work.cand.shape[0]):
        for a in range(3):
            work.p_t[i, a] = p_t[i, a]
            for b in range(3):
                work.R_t[i, a, b] = R_t[i, a, b]
        for a in range(6):
            work.cand[i, a] = q_seed[6 * i + a]
    return _solve_tips(model, work)


@njit(**_OPTS)
def _stage_joints(model, work, k, h, base, q_out, dq_out, J_out) -> int:
    """Stage ``k``'s state into ``work.rk`` and its joints, ``q̇`` and tip Jacobians into the outputs, predicted
    from ``base`` (:class:`~coopmanip.model.chain_kernels.StageBase`;
    :meth:`~coopmanip.model.spatial_chain.SpatialChain.stage_joints`)."""
    rk, m = work.rk, work.cand.shape[0]
    grasps = GraspFrames(r_body=model.r_body, R_grasp=model.R_grasp)
    if not rk4_stage(k, h, rk, base, grasps, work.cand, work.R_t, work.p_t):
        return PERIOD_NOT_FINITE
    if not abs(rk[6, 4]) <= model.pitch_limit:
        return PERIOD_PITCH
    status = _solve_tips(model, work)
    if status != PERIOD_OK:
        return status
    for i in range(m):
        for a in range(6):
            q_out[6 * i + a] = work.q_ik[i, a]
            for b in range(6):
                J_out[i, a, b] = work.J_ik[i, a, b]
    if not joint_velocities(rk[6], rk[7], model.r_body, J_out, dq_out):
        return PERIOD_SINGULAR
    return PERIOD_OK


@njit(**_OPTS)
def _stage_rate(model, work, x, v, q, dq, J, tau, ddx_o, B, c) -> bool:
    """``ẍ_o`` into ``ddx_o`` and ``B``, ``c`` at the point ``(x, v, q, q̇)`` with tip Jacobians ``J`` under the
    applied torque ``tau``: the arms' terms, then the constrained dynamics. False if a matrix is singular."""
    arm_evaluation(model, work.arms, q, dq, work.M, work.bias, work.g, work.J_terms, work.tip_acc)
    arms = ArmEvaluation(J_tip=J, M=work.M, bias=work.bias, tip_acc=work.tip_acc)
    friction = JointFriction(viscous=model.viscous, coulomb=model.coulomb, coulomb_velocity=model.coulomb_velocity)
    obj = ObjectModel(r_body=model.r_body, mass=model.mass, inertia=model.inertia, gravity=model.gravity)
    out = ChainOutputs(ddx_o=ddx_o, ddq=work.ddq, h=work.h, tau_f=work.tau_f, B=B, c=c)
    return constrained_accelerations(x, v, dq, arms, tau, friction, obj, out)


@njit(**_OPTS)
def plant_period(model, work, x_o, dx_o, tau, h, known_jacobians) -> int:
    """``len(tau) // 2`` RK4 substeps of ``h`` from ``(x_o, ẋ_o)`` and the joints ``work.q``, ``work.dq``.

    ``tau`` (2N + 1, 6m): the applied torque (commanded + disturbance) at the stage times
    ``t + j h / 2``. With ``known_jacobians`` the tip Jacobians at ``work.q`` are ``work.J`` (the
    last inverse kinematics'); otherwise they are computed here. On :data:`PERIOD_OK` the end state is
    ``work.rk[0]``, ``work.rk[1]`` and the joints ``work.q``, ``work.dq``, ``work.J``; otherwise the status
    says what stopped the period (the caller words it).
    """
    rk, m = work.rk, work.cand.shape[0]
    for a in range(6):
        rk[0, a], rk[1, a] = x_o[a], dx_o[a]
    if not known_jacobians:
        for i in range(m):
            tip_jacobian(model.chains[i], work.q[6 * i: 6 * i + 6], work.arms[i], work.J[i])
    hh = h * h / 8
    for k in range((tau.shape[0] - 1) // 2):
        if not abs(rk[0, 4]) <= model.pitch_limit:
            return PERIOD_PITCH
        if not _stage_rate(model, work, rk[0], rk[1], work.q, work.dq, work.J, tau[2 * k], rk[2], work.B1, work.c1):
            return PERIOD_SINGULAR
        for a in range(6):
            work.x_b[a] = rk[0, a]
        # stage 2 from the substep's start, 3 from 2, 4 from 3, the end from 4 (Plant._step_spatial_reference);
        # the stage as np.int64, not a literal: one compiled _stage_joints for the four, not one each (≈ 18 s)
        status = _stage_joints(model, work, np.int64(2), h, StageBase(x=work.x_b, q=work.q, B=work.B1, c=work.c1, s=hh),
                               work.q_s, work.dq_s, work.J)
        if status != PERIOD_OK:
            return status
        if not _stage_rate(model, work, rk[6], rk[7], work.q_s, work.dq_s, work.J, tau[2 * k + 1], rk[3], work.B,
                           work.c):
            return PERIOD_SINGULAR
        status = _stage_joints(model, work, np.int64(3), h, StageBase(x=rk[8], q=work.q_s, B=work.B, c=work.c1, s=0.0),
                               work.q_s, work.dq_s, work.J)
        if status != PERIOD_OK:
            return status
        if not _stage_rate(model, work, rk[6], rk[7], work.q_s, work.dq_s, work.J, tau[2 * k + 1], rk[4], work.B,
                           work.c):
            return PERIOD_SINGULAR
        status = _stage_joints(model, work, np.int64(4), h, StageBase(x=rk[9], q=work.q_s, B=work.B, c=work.c, s=hh),
                               work.q_s, work.dq_s, work.J)
        if status != PERIOD_OK:
            return status
        if not _stage_rate(model, work, rk[6], rk[7], work.q_s, work.dq_s, work.J, tau[2 * k + 2], rk[5], work.B,
                           work.c):
            return PERIOD_SINGULAR
        status = _stage_joints(model, work, np.int64(5), h, StageBase(x=rk[10], q=work.q_s, B=work.B, c=work.c1, s=0.0),
                               work.q, work.dq, work.J)
        if status != PERIOD_OK:
            return status
        for a in range(6):
            rk[0, a], rk[1, a] = rk[6, a], rk[7, a]
    return PERIOD_OK

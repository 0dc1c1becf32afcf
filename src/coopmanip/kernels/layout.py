"""Named array layouts read by the compiled closed loop (plain NamedTuples of numpy arrays).

Every per-sample quantity has a trailing **lane** axis of length ``L``: lane ``l`` is one
sample (one plant, one disturbance, one noise seed). A single run is one lane; a campaign
runs blocks of :data:`coopmanip.kernels.loop.BLOCK` lanes. Controller constants (the law,
the task, the squeeze law) are shared by every lane and carry no lane axis.

Shapes use ``m`` arms of 3 joints (``n_q = 3m``), ``L`` lanes, ``N`` recorded instants.
Angles are radians, everything SI.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from coopmanip.plant import STATUS_NONFINITE, STATUS_OK, STATUS_SPEED, STATUS_UNREACHABLE  # SimulationError.status

__all__ = [
    "SystemArrays",
    "LawArrays",
    "ControllerArrays",
    "DisturbanceArrays",
    "SensorArrays",
    "FaultArrays",
    "FaultRecovery",
    "Horizon",
    "IndexArrays",
    "Recording",
    "LAW_COMPUTED_TORQUE",
    "LAW_GAME",
    "LAW_LPV",
    "BASIS_PAPER",
    "BASIS_CONSTANT",
    "BASIS_AFFINE",
    "STATUS_OK",
    "STATUS_UNREACHABLE",
    "STATUS_NONFINITE",
    "STATUS_SPEED",
    "STATUS_TEXT",
]

LAW_COMPUTED_TORQUE, LAW_GAME, LAW_LPV = 0, 1, 2
BASIS_PAPER, BASIS_CONSTANT, BASIS_AFFINE = 0, 1, 2

#: What each failure status means, for error messages and campaign tables.
STATUS_TEXT = {
    STATUS_UNREACHABLE: "a grasp left the workspace (or an arm became singular)",
    STATUS_NONFINITE: "the state became non-finite",
    STATUS_SPEED: "a joint speed exceeded the divergence limit",
}


class SystemArrays(NamedTuple):
    """m planar 3R arms holding one object (:class:`coopmanip.model.system.CooperativeSystem`)."""

    base: np.ndarray  # (m, 3, L) x, y, θ of joint 1 in the world
    lengths: np.ndarray  # (m, 3, L)
    com: np.ndarray  # (m, 3, L) joint → COM distance along each link
    masses: np.ndarray  # (m, 3, L)
    inertias: np.ndarray  # (m, 3, L) about each link's COM
    lever_products: np.ndarray  # (m, 3, 3, L) H_ab of coopmanip.model.arm
    viscous: np.ndarray  # (m, 3, L) N m s/rad
    coulomb: np.ndarray  # (m, 3, L) N m
    coulomb_velocity: np.ndarray  # (m, L) v_s of tanh(q̇ / v_s)
    grasp: np.ndarray  # (m, 3, L) r_x, r_y, β of grasp i in the object frame
    grasp_cos_sin: np.ndarray  # (m, 2, L) cos β, sin β
    object_mass: np.ndarray  # (L,)
    object_inertia: np.ndarray  # (L,)
    gravity: np.ndarray  # (2, L) in-plane gravity
    deadzone: np.ndarray  # (m, 3, L) N m, actuator deadzone: applied = sign(τ) max(|τ| − d, 0)


class LawArrays(NamedTuple):
    """A position law (:mod:`coopmanip.controllers.laws`); unused fields are zero-sized or zero."""

    kind: int  # LAW_*
    kp: np.ndarray  # (3,) computed torque: ẍ_c = ẍ^d − K_d ė − K_p e
    kd: np.ndarray  # (3,)
    T11: np.ndarray  # (3, 3) game theory, eqs. (25), (28)
    T12: np.ndarray  # (3, 3)
    R: np.ndarray  # (3, 3)
    basis: int  # BASIS_*, quasi-LPV X(ρ) = Σ_j f_j(ρ) X_j
    X_basis: np.ndarray  # (n_basis, 6, 6)


class ControllerArrays(NamedTuple):
    """The digital cooperative controller (:class:`coopmanip.controllers.cooperative.CooperativeController`)."""

    law: LawArrays
    x_start: np.ndarray  # (3,) quintic task
    x_end: np.ndarray  # (3,)
    duration: float
    dt: float  # sampling period
    squeeze_on: bool
    controlled: np.ndarray  # (n_c,) int64, indices of λ_S under the integral law
    uncontrolled: np.ndarray  # (n_p,) int64, indices of λ_Sn (eq. 14); empty when fully actuated
    passive: np.ndarray  # (n_p,) int64, passive joints in the stacked joint vector
    squeeze_gain: np.ndarray  # (n_c,) diagonal of K_i
    squeeze_desired: np.ndarray  # (n_c,) λ^d
    fc_viscous: np.ndarray  # (n_q,) friction compensation b̂ (zero at passive joints)
    fc_coulomb: np.ndarray  # (n_q,) ĉ
    fc_velocity: float  # v̂_s of tanh(w / v̂_s)
    fc_measured: bool  # w: measured joint velocity (True) or B_q ẋ_o^d (False)


class DisturbanceArrays(NamedTuple):
    """``τ_d,j = a_j exp(−(t − t_c)²/w) sin(ω_j t + φ_j)`` per lane (paper §6 form)."""

    amplitude: np.ndarray  # (n_q, L)
    frequency: np.ndarray  # (n_q, L) rad/s
    cos_phase: np.ndarray  # (n_q, L)
    sin_phase: np.ndarray  # (n_q, L)
    center: np.ndarray  # (L,) t_c
    width: np.ndarray  # (L,) w


class SensorArrays(NamedTuple):
    """Sensors per lane: Gaussian noise (standard deviations, the counter-based generator's seed),
    encoder resolution and the filters of :class:`coopmanip.simulation.SensorModel`."""

    sigma_q: np.ndarray  # (L,) rad, encoders
    sigma_dq: np.ndarray  # (L,) rad/s, joint-velocity estimate
    sigma_h: np.ndarray  # (L,) N or N m, wrench sensors
    seed: np.ndarray  # (L,) int64
    encoder_step: np.ndarray  # (L,) rad per count (0: continuous angle)
    velocity_alpha: np.ndarray  # (L,) low-pass coefficient of the finite-difference velocity (0: velocity sensor)
    wrench_alpha: np.ndarray  # (L,) low-pass coefficient of the wrench sensors (0: unfiltered)


class FaultArrays(NamedTuple):
    """An actuator fault per lane (SPEC §7): the joint, the control step from which it delivers no
    torque, and the step from which the controller's recovery law acts (never: a huge step)."""

    joint: np.ndarray  # (L,) int64, stacked joint index; −1: no fault
    fault_step: np.ndarray  # (L,) int64
    switch_step: np.ndarray  # (L,) int64


class FaultRecovery(NamedTuple):
    """The controller after the fault is detected, shared by the lanes of a block."""

    after: ControllerArrays  # the law for the new passive set (eq. 11, squeeze on λ_Sc)
    carry: np.ndarray  # (n_c after,) int64: each controlled component's index in the integral before (−1: 0)


class Horizon(NamedTuple):
    """How long to run and what to check, shared by every lane."""

    dt: float
    steps: int  # control instants after t = 0
    r_steps: int  # index horizon t_r = r_steps · dt
    substeps: int  # RK4 steps per control period
    max_speed: float  # divergence limit on joint speeds (rad/s)
    rho_bound: np.ndarray  # (3,) quasi-LPV set P (half-widths), for the ρ check
    rate_bound: np.ndarray  # (3,) ν
    x0: np.ndarray  # (3,) start pose (at rest)
    q0: np.ndarray  # (n_q,) joints at the start pose (elbow branches)
    measured_indexes: bool  # indexes from the measured signals (as a laboratory must) instead of the plant's


class IndexArrays(NamedTuple):
    """Per-lane results: the indexes of paper §6 over [0, t_r] and how the run ended."""

    l2_sq: np.ndarray  # (L,) ∫ ‖x̃‖² dt (trapezoid); L2[x̃] = sqrt(l2_sq / t_r)
    e_tau: np.ndarray  # (L,) Σ_j ∫ |τ_j| dt (zero-order hold, exact)
    e_h_oS: np.ndarray  # (L,) Σ_i ∫ |h_oS,i| dt (trapezoid)
    rho_ratio: np.ndarray  # (3, L) max |x_o − x_o^d| / rho_bound
    rate_ratio: np.ndarray  # (3, L) max |ẋ_o − ẋ_o^d| / rate_bound
    final_error: np.ndarray  # (L,) ‖x_o − x_o^d‖ at the last instant
    status: np.ndarray  # (L,) int64, STATUS_*
    fail_step: np.ndarray  # (L,) int64, control step where a failed lane stopped (steps if none)


class Recording(NamedTuple):
    """Trajectories at the control instants (first axis ``N = steps + 1``, or 0 for none)."""

    x_o: np.ndarray  # (N, 3, L)
    dx_o: np.ndarray  # (N, 3, L)
    q: np.ndarray  # (N, n_q, L)
    dq: np.ndarray  # (N, n_q, L)
    tau: np.ndarray  # (N, n_q, L) commanded, held on [t_k, t_k+1)
    tau_applied: np.ndarray  # (N, n_q, L) delivered by the actuators (tau but at a failed joint)
    tau_d: np.ndarray  # (N, n_q, L)
    h: np.ndarray  # (N, n_q, L) true wrenches under tau
    h_oS: np.ndarray  # (N, n_q, L) true squeeze at the object's COM
    lam: np.ndarray  # (N, n_c, L) measured controlled squeeze components of the law in force
    x_m: np.ndarray  # (N, 3, L) object pose from the encoders (the controller's estimate)
    dx_m: np.ndarray  # (N, 3, L)
    h_oS_m: np.ndarray  # (N, n_q, L) squeeze part of the measured wrenches at the measured pose

"""The closed loop of a spatial system of URDF arms in one compiled call: sensors, controller, plant, outputs.

:func:`closed_loop` runs every control instant of a run without returning to Python, with the
equations, the order of the operations and the seeds of the reference engine
(:func:`coopmanip.simulation.simulate` with ``engine="reference"``), which stays the oracle
(``tests/test_spatial_loop.py`` ties them):

1. the plant's wrenches under the held torque, the sensors (:func:`coopmanip.simulation.measure`:
   encoder quantisation, the filters, the seeded noise tables);
2. the controller (:meth:`coopmanip.controllers.cooperative.CooperativeController.step` for spatial
   systems): the object state from arm 1's encoders (:func:`~coopmanip.model.chain_kernels.object_from_tip`),
   every arm's joints by the lockstep Newton inverse kinematics from the encoders
   (:func:`~coopmanip.model.chain_step.solve_tips`), each arm's ``M``, ``C``, ``g``, ``J̇`` on the compiled
   rigid-body kernels (:func:`~coopmanip.model.rigid_body.controller_terms`), the reduced model (eq. 7,
   :func:`~coopmanip.model.chain_kernels.reduced_chain`), the position law (:func:`law_acceleration`: computed
   torque, game theory eqs. 25 and 28, quasi-LPV), the torques of eq. (6) / (11) and the squeeze law of
   eqs. (13)–(16) (:mod:`coopmanip.controllers.spatial_kernels`), the friction compensation;
3. the actuators (a failed joint, the effort limits, the deadzone) and the plant's control period
   (:func:`~coopmanip.model.chain_step.plant_period`: RK4 substeps, the windowed-sine disturbance at the
   stage times);
4. the recorded trajectory (SPEC §4).

The controller's constants are a :class:`LoopLaw` (:func:`loop_law`), the run's a :class:`LoopRun`; both
NamedTuples built by keyword. A failure stops the run with a status (``STOP_*``) and the control step;
the caller words it with the reference engine's own step at the recorded state.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from coopmanip.controllers.spatial_kernels import position_torques, squeeze
from coopmanip.forces import MAX_PARTITION_CONDITION
from coopmanip.jit import compile_beside, first_compile
# the laws and X(ρ)'s bases as the planar kernels name them: [1, ρ_i or cos ρ_i] (paper; ``angular[i]`` picks the
# cosine), [1] (constant), [1, ρ_1 … ρ_k] (affine)
from coopmanip.kernels.layout import BASIS_AFFINE, BASIS_CONSTANT, BASIS_PAPER, LAW_COMPUTED_TORQUE, LAW_GAME, LAW_LPV
from coopmanip.model.chain_kernels import (
    ArmBlocks,
    ArmEvaluation,
    ChainOutputs,
    JointFriction,
    ObjectModel,
    ReducedBlocks,
    cholesky_solve,
    constrained_accelerations,
    grasp_targets,
    joint_velocities,
    lu_factor,
    lu_solve,
    object_from_tip,
    object_wrenches,
    reduced_chain,
)
from coopmanip.model.chain_step import PERIOD_OK, arm_evaluation, plant_period, solve_tips
from coopmanip.model.rigid_body import controller_terms, tip_jacobian

__all__ = ["LoopLaw", "LoopRun", "LoopWork", "loop_law", "loop_law_refusal", "loop_work", "closed_loop",
           "run_closed_loop", "STOP_OK", "STOP_PLANT", "STOP_SPEED", "STOP_CONTROLLER", "STOP_PARTITION"]

#: :func:`closed_loop`'s status: the run done; the plant's period stopped (its ``PERIOD_*`` status in the
#: detail); a joint or object speed past ``max_speed``; the controller's model failed (inverse kinematics,
#: a singular matrix, the pitch margin); eq. (14)'s system ill-conditioned.
STOP_OK, STOP_PLANT, STOP_SPEED, STOP_CONTROLLER, STOP_PARTITION = 0, 1, 2, 3, 4



class LoopLaw(NamedTuple):
    """One spatial controller's constants (:func:`loop_law`). Build by keyword."""

    law: int  # LAW_*
    kp: np.ndarray  # (6,) computed torque
    kd: np.ndarray  # (6,)
    T11: np.ndarray  # (6, 6) game theory
    T12: np.ndarray
    R: np.ndarray
    basis: int  # BASIS_*, quasi-LPV
    rho: np.ndarray  # (k,) int64: positions in x_o of ρ's entries
    angular: np.ndarray  # (k,) bool: the paper basis's cosines
    X_basis: np.ndarray  # (nb, 12, 12)
    B2: np.ndarray  # (12, 6)
    C2: np.ndarray  # (6, 12)
    passive: np.ndarray  # (6m,) bool
    squeeze_on: bool
    P: np.ndarray  # (6(m−1), 6m) (Â Âᵀ)⁻¹ Â
    controlled: np.ndarray  # int64
    uncontrolled: np.ndarray  # int64
    squeeze_gain: np.ndarray
    squeeze_desired: np.ndarray
    fc_on: bool
    fc_viscous: np.ndarray  # (6m,) zero at the passive joints
    fc_coulomb: np.ndarray
    fc_velocity: float
    fc_measured: bool
    dt: float


class LoopRun(NamedTuple):
    """A run's constants beside the two models and the laws. Build by keyword."""

    steps: int
    substeps: int
    max_speed: float
    x_d: np.ndarray  # (steps + 1, 6) the task at every control instant
    dx_d: np.ndarray
    ddx_d: np.ndarray
    noise_q: np.ndarray  # (steps + 1, 6m) the sensors' noise (coopmanip.simulation.sensor_noise_arrays)
    noise_dq: np.ndarray
    noise_h: np.ndarray
    encoder_step: float  # Δ (rad), 0: exact
    alpha_v: float  # the filters' α, 0: off
    alpha_h: float
    dist: np.ndarray  # (4, 6m) amplitude, frequency, phase, on (1.0) of the windowed sines; zeros: none
    dist_center: float
    dist_width: float
    limit: np.ndarray  # (6m,) effort limits (inf: none)
    deadzone: np.ndarray  # (6m,)
    fault_joint: int  # −1: none
    fault_step: int
    switch_step: int  # the control step at which the second law acts (a large number: never)
    carry: np.ndarray  # (k_after,) int64: the second law's integral from the first's (−1: zero)
    x0: np.ndarray  # (6,) the start pose (at rest)
    q0: np.ndarray  # (6m,) the joints there, and their rates
    dq0: np.ndarray


class LoopWork(NamedTuple):
    """The controller's scratch and the state handed back on a stop (:func:`loop_work`)."""

    q: np.ndarray  # (6m,) the controller's joints (inverse kinematics)
    dq: np.ndarray
    J: np.ndarray  # (m, 6, 6)
    M: np.ndarray  # (m, 6, 6)
    C: np.ndarray
    g: np.ndarray  # (m, 6)
    Jdot: np.ndarray  # (m, 6, 6)
    tip_acc: np.ndarray  # (m, 6)
    J_terms: np.ndarray  # (m, 6, 6)
    B: np.ndarray
    Bdot_dx: np.ndarray  # (m, 6)
    D: np.ndarray  # (m, 6, 6)
    Mbar: np.ndarray  # (6, 6)
    Cbar: np.ndarray
    gbar: np.ndarray  # (6,)
    M_o: np.ndarray
    bias_o: np.ndarray
    W: np.ndarray
    q_m: np.ndarray  # (6m,) the last measurement
    dq_m: np.ndarray
    h_m: np.ndarray  # (m, 6)
    x_m: np.ndarray  # (6,) the object state estimated from the encoders
    dx_m: np.ndarray
    tau: np.ndarray  # (6m,) the commanded torque
    lam: np.ndarray  # the measured controlled squeeze components
    integral: np.ndarray  # the squeeze integral in force (before the step that stopped)
    tau_held: np.ndarray  # (6m,) the torque held when the run stopped
    clock: np.ndarray  # (1,) the plant's time when the run stopped (its substeps' sum, as the plant keeps it)


def loop_work(m: int, n_integral: int) -> LoopWork:
    """A fresh :class:`LoopWork` for ``m`` six-joint arms and a squeeze integral of ``n_integral`` entries."""
    z = np.zeros
    return LoopWork(q=z(6 * m), dq=z(6 * m), J=z((m, 6, 6)), M=z((m, 6, 6)), C=z((m, 6, 6)), g=z((m, 6)),
                    Jdot=z((m, 6, 6)), tip_acc=z((m, 6)), J_terms=z((m, 6, 6)), B=z((m, 6, 6)), Bdot_dx=z((m, 6)),
                    D=z((m, 6, 6)), Mbar=z((6, 6)), Cbar=z((6, 6)), gbar=z(6), M_o=z((6, 6)), bias_o=z(6),
                    W=z((6, 6)), q_m=z(6 * m), dq_m=z(6 * m), h_m=z((m, 6)), x_m=z(6), dx_m=z(6), tau=z(6 * m),
                    lam=z(max(n_integral, 1)), integral=z(max(n_integral, 1)),
                    tau_held=z(6 * m), clock=z(1))


def loop_law_refusal(controller) -> str | None:
    """Why :func:`loop_law` cannot pack ``controller``'s law, or ``None``: the laws it compiles are computed
    torque, game theory and quasi-LPV on the paper, affine or constant basis."""
    from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw, LpvLaw

    law = controller.law
    if isinstance(law, (ComputedTorqueLaw, GameTheoryLaw)):
        return None
    if isinstance(law, LpvLaw):
        if law.synthesis.basis.name not in ("paper", "affine", "constant"):
            return f"the compiled quasi-LPV law has the paper, affine and constant bases, not {law.synthesis.basis.name!r}"
        return None
    return f"the compiled controller has the computed-torque, game-theory and quasi-LPV laws, not {type(law).__name__}"


def loop_law(controller) -> LoopLaw:
    """The :class:`LoopLaw` of a spatial ``controller`` (:class:`~coopmanip.controllers.cooperative.CooperativeController`)."""
    from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw
    from coopmanip.forces import squeeze_pseudo_inverse

    refusal = loop_law_refusal(controller)
    if refusal is not None:
        raise ValueError(refusal)
    system, law, sq, fc = controller.system, controller.law, controller.squeeze, controller.compensation
    n_q, n = system.n_q, system.n
    f64 = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
    fields = dict(law=LAW_LPV, kp=np.zeros(n), kd=np.zeros(n), T11=np.eye(n), T12=np.zeros((n, n)), R=np.eye(n),
                  basis=BASIS_CONSTANT, rho=np.zeros(0, np.int64), angular=np.zeros(0, np.bool_),
                  X_basis=np.eye(2 * n)[None], B2=np.zeros((2 * n, n)), C2=np.zeros((n, 2 * n)))
    if isinstance(law, ComputedTorqueLaw):
        fields.update(law=LAW_COMPUTED_TORQUE, kp=f64(np.broadcast_to(law.kp, (n,))),
                      kd=f64(np.broadcast_to(law.kd, (n,))))
    elif isinstance(law, GameTheoryLaw):
        s = law.solution
        fields.update(law=LAW_GAME, T11=f64(s.T11), T12=f64(s.T12), R=f64(s.R))
    else:
        syn = law.synthesis
        basis = {"paper": BASIS_PAPER, "affine": BASIS_AFFINE, "constant": BASIS_CONSTANT}[syn.basis.name]
        rho = np.array(law.rho_indices if basis != BASIS_CONSTANT else (), dtype=np.int64)
        angular = np.array(["cos(" in f for f in syn.basis.names[1:]] if basis == BASIS_PAPER else [False] * rho.size,
                           dtype=np.bool_)
        fields.update(basis=basis, rho=rho, angular=angular, X_basis=f64(syn.X_basis), B2=f64(syn.B2), C2=f64(syn.C2))
    passive = np.array(system.passive, dtype=np.bool_)
    unc = () if sq is None or sq.partition is None else sq.partition.uncontrolled
    return LoopLaw(
        **fields, passive=passive, squeeze_on=sq is not None, P=f64(squeeze_pseudo_inverse(system)),
        controlled=np.array(controller.controlled, dtype=np.int64), uncontrolled=np.array(unc, dtype=np.int64),
        squeeze_gain=f64(np.zeros(0) if sq is None else sq.gain), squeeze_desired=f64(np.zeros(0) if sq is None else sq.desired),
        fc_on=fc is not None, fc_viscous=f64(np.zeros(n_q) if fc is None else fc.viscous),
        fc_coulomb=f64(np.zeros(n_q) if fc is None else fc.coulomb),
        fc_velocity=1.0 if fc is None else float(fc.coulomb_velocity),
        fc_measured=fc is not None and fc.velocity == "measured", dt=float(controller.dt))


_OPTS = dict(cache=True, error_model="numpy")


@njit(**_OPTS)
def law_acceleration(law, e, de, ddx_d, Mbar, Cbar, ddx_c) -> bool:
    """The position law's ``ẍ_c`` (:meth:`~coopmanip.controllers.laws.ComputedTorqueLaw.acceleration`,
    :class:`~coopmanip.controllers.laws.GameTheoryLaw`: eqs. 25, 28, :class:`~coopmanip.controllers.laws.LpvLaw`:
    ``u = −(B2ᵀ X⁻¹(ρ) + C2) x̃``, ``ẍ_c = ẍ^d + u − M̄⁻¹ C̄ ė``). False if a matrix is singular."""
    n = e.shape[0]
    if law.law == LAW_COMPUTED_TORQUE:
        for a in range(n):
            ddx_c[a] = ddx_d[a] - law.kd[a] * de[a] - law.kp[a] * e[a]
        return True
    LU, piv, r = np.empty((n, n)), np.empty(n, np.int64), np.empty(n)
    if law.law == LAW_GAME:
        s, u = np.empty(n), np.empty(n)
        for a in range(n):
            t = 0.0
            for b in range(n):
                t += law.T11[a, b] * de[b] + law.T12[a, b] * e[b]
            s[a] = t
        if not lu_factor(law.R, LU, piv):
            return False
        lu_solve(LU, piv, s, u)  # u = −R⁻¹ s
        for a in range(n):
            t = u[a]  # C̄ s − u
            for b in range(n):
                t += Cbar[a, b] * s[b]
            r[a] = t
        if not lu_factor(Mbar, LU, piv):
            return False
        lu_solve(LU, piv, r, r)
        for a in range(n):
            t = r[a]
            for b in range(n):
                t += law.T12[a, b] * de[b]
            r[a] = t
        if not lu_factor(law.T11, LU, piv):
            return False
        lu_solve(LU, piv, r, r)
        for a in range(n):
            ddx_c[a] = ddx_d[a] - r[a]
        return True
    # quasi-LPV: X(ρ) = Σ f_j(ρ) X_j, z = X⁻¹ x̃, u = −(B2ᵀ z + C2 x̃), x̃ = [ė; e]
    nx = 2 * n
    X = np.zeros((nx, nx))
    for j in range(law.X_basis.shape[0]):
        if j == 0:
            f = 1.0
        else:
            v = e[law.rho[j - 1]]
            f = np.cos(v) if law.basis == BASIS_PAPER and law.angular[j - 1] else v
        for a in range(nx):
            for b in range(nx):
                X[a, b] += f * law.X_basis[j, a, b]
    xt, z = np.empty(nx), np.empty(nx)
    for a in range(n):
        xt[a], xt[n + a] = de[a], e[a]
    if not cholesky_solve(X, xt, z):
        return False
    for a in range(n):
        r[a] = 0.0
        for b in range(n):
            r[a] += Cbar[a, b] * de[b]
    if not lu_factor(Mbar, LU, piv):
        return False
    lu_solve(LU, piv, r, r)
    for a in range(n):
        u = 0.0
        for b in range(nx):
            u -= law.B2[b, a] * z[b] + law.C2[a, b] * xt[b]
        ddx_c[a] = ddx_d[a] + u - r[a]
    return True


@njit(**_OPTS)
def control_step(model, pw, law, w, x_d, dx_d, ddx_d, integral) -> int:
    """One control instant of ``law`` on the nominal ``model`` (a :class:`~coopmanip.model.chain_step.PlantModel`,
    scratch ``pw``) from the measurement ``w.q_m``, ``w.dq_m``, ``w.h_m``: the torque into ``w.tau``, the
    integral advanced in place, the measured squeeze into ``w.lam``, the estimated object state into ``w.x_m``,
    ``w.dx_m``. Returns :data:`STOP_OK`, :data:`STOP_CONTROLLER` or :data:`STOP_PARTITION`."""
    m = model.r_body.shape[0]
    q_m, dq_m, h_m, tau, lam, x_o, dx_o = w.q_m, w.dq_m, w.h_m, w.tau, w.lam, w.x_m, w.dx_m
    arm0 = pw.arms[0]
    tip_jacobian(model.chains[0], q_m[0:6], arm0, w.J[0])
    if not object_from_tip(arm0.tip_R, arm0.tip_p, w.J[0], dq_m[0:6], model.r_body[0], model.R_grasp[0], x_o, dx_o):
        return STOP_CONTROLLER
    if not abs(x_o[4]) <= model.pitch_limit:
        return STOP_CONTROLLER
    grasp_targets(x_o, model.r_body, model.R_grasp, pw.R_t, pw.p_t)
    if solve_tips(model, pw, pw.R_t, pw.p_t, q_m) != PERIOD_OK:
        return STOP_CONTROLLER
    for i in range(m):
        for a in range(6):
            w.q[6 * i + a] = pw.q_ik[i, a]
            for b in range(6):
                w.J[i, a, b] = pw.J_ik[i, a, b]
    if not joint_velocities(x_o, dx_o, model.r_body, w.J, w.dq):
        return STOP_CONTROLLER
    for i in range(m):
        controller_terms(model.chains[i], w.q[6 * i: 6 * i + 6], w.dq[6 * i: 6 * i + 6], model.gravity, pw.arms[i],
                         w.M[i], w.C[i], w.g[i], w.J_terms[i], w.Jdot[i], w.tip_acc[i])
    for a in range(6):
        for b in range(6):
            w.W[a, b] = 0.0
    arms = ArmBlocks(J_tip=w.J, Jdot_tip=w.Jdot, tip_acc=w.tip_acc, M=w.M, C=w.C, g=w.g)
    red = ReducedBlocks(B=w.B, Bdot_dx=w.Bdot_dx, Mbar=w.Mbar, Cbar=w.Cbar, gbar=w.gbar, M_o=w.M_o, bias_o=w.bias_o,
                        W=w.W, D=w.D)
    obj = ObjectModel(r_body=model.r_body, mass=model.mass, inertia=model.inertia, gravity=model.gravity)
    if not reduced_chain(x_o, dx_o, obj, arms, red):
        return STOP_CONTROLLER
    e, de, ddx_c = np.empty(6), np.empty(6), np.empty(6)
    for a in range(6):
        e[a], de[a] = x_o[a] - x_d[a], dx_o[a] - dx_d[a]
    if not law_acceleration(law, e, de, ddx_d, w.Mbar, w.Cbar, ddx_c):
        return STOP_CONTROLLER
    if not position_torques(ddx_c, dx_o, w.dq, arms, red, law.passive, tau):
        return STOP_CONTROLLER
    n_q = 6 * m
    if law.squeeze_on:
        nc = law.controlled.shape[0]
        lam_c, tau_S, lam_S = np.empty(nc), np.empty(n_q), np.empty(law.P.shape[0])
        for a in range(nc):
            lam_c[a] = law.squeeze_desired[a] + law.squeeze_gain[a] * integral[a]
        cond = squeeze(x_o, model.r_body, h_m, w.D, law.P, law.controlled, law.uncontrolled, law.passive, lam_c,
                       tau_S, lam_S, lam)
        if not cond < MAX_PARTITION_CONDITION:
            return STOP_PARTITION
        for j in range(n_q):
            tau[j] = tau[j] + tau_S[j]
        for a in range(nc):
            integral[a] = integral[a] + law.dt * (law.squeeze_desired[a] - lam[a])
    if law.fc_on:
        for i in range(m):
            for a in range(6):
                j = 6 * i + a
                if law.fc_measured:
                    v = dq_m[j]
                else:
                    v = 0.0
                    for b in range(6):
                        v += w.B[i, a, b] * dx_d[b]
                c = 0.0 if law.passive[j] else law.fc_viscous[j] * v + law.fc_coulomb[j] * np.tanh(v / law.fc_velocity)
                tau[j] = tau[j] + c
    return STOP_OK


class LoopRecording(NamedTuple):
    """What :func:`closed_loop` records at every control instant (SPEC §4; ``N = steps + 1`` rows)."""

    x_o: np.ndarray  # (N, 6)
    dx_o: np.ndarray
    q: np.ndarray  # (N, 6m)
    dq: np.ndarray
    tau: np.ndarray
    tau_applied: np.ndarray
    tau_d: np.ndarray
    h: np.ndarray  # (N, m, 6)
    h_oS: np.ndarray  # (N, 6m)
    lam: np.ndarray  # (N, the widest law's controlled components)
    x_o_meas: np.ndarray  # (N, 6)
    dx_o_meas: np.ndarray
    h_oS_meas: np.ndarray  # (N, 6m)


def loop_recording(steps: int, m: int, lam_columns: int) -> LoopRecording:
    """Zeroed :class:`LoopRecording` arrays for a run of ``steps`` control steps."""
    N, z = steps + 1, np.zeros
    return LoopRecording(x_o=z((N, 6)), dx_o=z((N, 6)), q=z((N, 6 * m)), dq=z((N, 6 * m)), tau=z((N, 6 * m)),
                         tau_applied=z((N, 6 * m)), tau_d=z((N, 6 * m)), h=z((N, m, 6)), h_oS=z((N, 6 * m)),
                         lam=z((N, lam_columns)), x_o_meas=z((N, 6)), dx_o_meas=z((N, 6)), h_oS_meas=z((N, 6 * m)))


@njit(**_OPTS)
def _disturbance(run, t, out) -> None:
    """``τ_d(t)`` (:class:`coopmanip.plant.WindowedSineDisturbance`) into ``out``; zero without one."""
    env = np.exp(-((t - run.dist_center) ** 2) / run.dist_width)
    for j in range(out.shape[0]):
        out[j] = run.dist[0, j] * env * np.sin(run.dist[1, j] * t + run.dist[2, j]) if run.dist[3, j] != 0.0 else 0.0


@njit(**_OPTS)
def _delivered(run, tau, out) -> None:
    """The actuators' torque for the held ``tau`` (:func:`coopmanip.plant.actuator_torque`): saturated, then the
    deadzone ``sign(τ) max(|τ| − d, 0)``."""
    for j in range(tau.shape[0]):
        v = min(max(tau[j], -run.limit[j]), run.limit[j])
        d = run.deadzone[j]
        out[j] = np.copysign(max(abs(v) - d, 0.0), v) if d != 0.0 else v


@njit(**_OPTS)
def _wrenches(pm, pw, x, v, dq, J, tau, h) -> bool:
    """The end-effector wrenches ``h`` at the plant's state under the applied ``tau``
    (:meth:`coopmanip.plant.Plant.outputs`), the arms' terms there in ``pw`` (``arm_evaluation``, once per
    state: both torques of a control instant share them, as the plant's held evaluation does). False if a
    matrix is singular."""
    arms = ArmEvaluation(J_tip=J, M=pw.M, bias=pw.bias, tip_acc=pw.tip_acc)
    friction = JointFriction(viscous=pm.viscous, coulomb=pm.coulomb, coulomb_velocity=pm.coulomb_velocity)
    obj = ObjectModel(r_body=pm.r_body, mass=pm.mass, inertia=pm.inertia, gravity=pm.gravity)
    out = ChainOutputs(ddx_o=np.empty(6), ddq=pw.ddq, h=h, tau_f=pw.tau_f, B=pw.B, c=pw.c)
    return constrained_accelerations(x, v, dq, arms, tau, friction, obj, out)


@njit(**_OPTS)
def _squeeze_part(x, r_body, h, out) -> None:
    """``h_oS = h_o − A (AᵀA)⁻¹ Aᵀ h_o`` of ``h_o = J_oqᵀ h`` (:func:`coopmanip.forces.split_wrench`)."""
    m = r_body.shape[0]
    object_wrenches(x, r_body, h, out)
    for a in range(6):
        s = 0.0
        for i in range(m):
            s += out[6 * i + a]
        mean = s / m
        for i in range(m):
            out[6 * i + a] = out[6 * i + a] - mean


@njit(**_OPTS, nogil=True)
def closed_loop(pm, pw, cm, cw, first, second, w, run, rec, stop) -> None:
    """The run (module docstring) from ``run.x0`` at rest with the joints ``run.q0``, ``run.dq0``: the true system ``pm``
    (scratch ``pw``), the nominal ``cm`` (``cw``), the laws ``first`` and, from ``run.switch_step``, ``second``.

    ``stop`` (3,) int64 ← the status (``STOP_*``), the control step and the plant's ``PERIOD_*`` status. On a
    stop, ``rec`` holds the run up to that step's state and ``w`` the last measurement and the held torque."""
    m, n_q = pm.r_body.shape[0], pm.r_body.shape[0] * 6
    S = run.substeps
    dt = first.dt
    hs = dt / S
    x, v = run.x0.copy(), np.zeros(6)
    for j in range(n_q):
        pw.q[j], pw.dq[j] = run.q0[j], run.dq0[j]
    known = False
    t_state = 0.0
    tau_held, applied, tau_cmd, lam, x_m, dx_m = np.zeros(n_q), np.zeros(n_q), w.tau, w.lam, w.x_m, w.dx_m
    dist, h_prev, h_now = np.zeros(n_q), np.zeros((m, 6)), np.zeros((m, 6))
    stage_tau = np.zeros((2 * S + 1, n_q))
    q_prev, dq_f, h_f = np.zeros(n_q), np.zeros(n_q), np.zeros(n_q)
    int1 = np.zeros(max(first.controlled.shape[0], 1))
    int2 = np.zeros(max(second.controlled.shape[0], 1))
    hs_buf = np.zeros(n_q)
    stop[0], stop[1], stop[2] = STOP_OK, 0, 0
    step_q, av, ah = run.encoder_step, run.alpha_v, run.alpha_h
    for k in range(run.steps + 1):
        if not known:
            for i in range(m):
                tip_jacobian(pm.chains[i], pw.q[6 * i: 6 * i + 6], pw.arms[i], pw.J[i])
            known = True
        # the sensors read the wrenches under the torque held over the last period
        _delivered(run, tau_held, applied)
        _disturbance(run, t_state, dist)
        for j in range(n_q):
            applied[j] += dist[j]
        w.clock[0] = t_state
        if not abs(x[4]) <= pm.pitch_limit:
            stop[0], stop[1], stop[2] = STOP_PLANT, k, -1
            return
        arm_evaluation(pm, pw.arms, pw.q, pw.dq, pw.M, pw.bias, pw.g, pw.J_terms, pw.tip_acc)
        if not _wrenches(pm, pw, x, v, pw.dq, pw.J, applied, h_prev):
            stop[0], stop[1], stop[2] = STOP_PLANT, k, -1
            return
        for j in range(n_q):
            qv = pw.q[j]
            qm = (np.floor(qv / step_q + 0.5) * step_q if step_q > 0 else qv) + run.noise_q[k, j]
            if k == 0:
                y_v = 0.0
            else:
                y_v = dq_f[j] + av * ((qm - q_prev[j]) / dt - dq_f[j])
            w.q_m[j] = qm
            w.dq_m[j] = (y_v if av > 0 else pw.dq[j]) + run.noise_dq[k, j]
            h_raw = h_prev[j // 6, j % 6] + run.noise_h[k, j]
            y_h = h_raw if k == 0 else h_f[j] + ah * (h_raw - h_f[j])
            w.h_m[j // 6, j % 6] = y_h if ah > 0 else h_raw
            q_prev[j], dq_f[j], h_f[j] = qm, y_v, y_h
        if k == run.switch_step:  # the fault detected: the second law, the squeeze integral carried over
            for a in range(second.controlled.shape[0]):
                c = run.carry[a]
                int2[a] = int1[c] if c >= 0 else 0.0
        after = k >= run.switch_step
        law = second if after else first
        integral = int2 if after else int1
        for a in range(integral.shape[0]):
            w.integral[a] = integral[a]
        status = control_step(cm, cw, law, w, run.x_d[k], run.dx_d[k], run.ddx_d[k], integral)
        if status != STOP_OK:
            stop[0], stop[1] = status, k
            return
        # the actuators: a failed joint delivers nothing, the drives saturate
        for j in range(n_q):
            v_j = 0.0 if (j == run.fault_joint and k >= run.fault_step) else tau_cmd[j]
            tau_held[j] = min(max(v_j, -run.limit[j]), run.limit[j])
            w.tau_held[j] = tau_held[j]
        _delivered(run, tau_held, applied)
        for j in range(n_q):
            applied[j] += dist[j]
        if not _wrenches(pm, pw, x, v, pw.dq, pw.J, applied, h_now):
            stop[0], stop[1], stop[2] = STOP_PLANT, k, -1
            return
        for a in range(6):
            rec.x_o[k, a], rec.dx_o[k, a] = x[a], v[a]
            rec.x_o_meas[k, a], rec.dx_o_meas[k, a] = x_m[a], dx_m[a]
        _disturbance(run, k * dt, dist)
        for j in range(n_q):
            rec.q[k, j], rec.dq[k, j], rec.tau[k, j] = pw.q[j], pw.dq[j], tau_cmd[j]
            rec.tau_d[k, j], rec.tau_applied[k, j] = dist[j], tau_held[j]
        for i in range(m):
            for a in range(6):
                rec.h[k, i, a] = h_now[i, a]
        _squeeze_part(x, pm.r_body, h_now, hs_buf)
        for j in range(n_q):
            rec.h_oS[k, j] = hs_buf[j]
        _squeeze_part(x_m, cm.r_body, w.h_m, hs_buf)
        for j in range(n_q):
            rec.h_oS_meas[k, j] = hs_buf[j]
        for a in range(law.controlled.shape[0]):
            rec.lam[k, a] = lam[a]
        if k == run.steps:
            break
        # the plant's period: the delivered torque plus the disturbance at the stage times
        _delivered(run, tau_held, applied)
        t = t_state
        for s in range(S):
            _disturbance(run, t, dist)
            for j in range(n_q):
                stage_tau[2 * s, j] = applied[j] + dist[j]
            _disturbance(run, t + hs / 2, dist)
            for j in range(n_q):
                stage_tau[2 * s + 1, j] = applied[j] + dist[j]
            t = t + hs
        _disturbance(run, t, dist)
        for j in range(n_q):
            stage_tau[2 * S, j] = applied[j] + dist[j]
        period = plant_period(pm, pw, x, v, stage_tau, hs, True)
        if period != PERIOD_OK:
            stop[0], stop[1], stop[2] = STOP_PLANT, k, period
            return
        t_state = t
        w.clock[0] = t_state
        top = 0.0
        for a in range(6):
            x[a], v[a] = pw.rk[0, a], pw.rk[1, a]
            top = max(top, abs(v[a]))
        for j in range(n_q):
            top = max(top, abs(pw.dq[j]))
        if not top <= run.max_speed:
            stop[0], stop[1] = STOP_SPEED, k + 1
            return


def run_closed_loop(pm, pw, cm, cw, first, second, w, run, rec, stop) -> None:
    """:func:`closed_loop`; on its first compile (a numba disk-cache miss) the controller, :func:`control_step`
    (about 40 % of the loop's compile), compiles in a second process meanwhile
    (:func:`coopmanip.jit.compile_beside`, with the argument types of its call in the loop; another list would
    only cost time)."""
    args = (pm, pw, cm, cw, first, second, w, run, rec, stop)
    if first_compile(closed_loop, args):
        compile_beside(control_step, [(cm, cw, first, w, run.x_d[0], run.dx_d[0], run.ddx_d[0], np.zeros(1))])
    closed_loop(*args)

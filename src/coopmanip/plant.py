"""The plant: exact closed-chain rigid-body dynamics with the true parameters.

Given joint torques, the object and joint accelerations and the end-effector
wrenches ``h`` are solved together from the constrained equations (eq. 4 with
``Φ θ̈ + Φ̇ θ̇ = 0``, ``Φ = [J_o J]``):

    [M  −Φᵀ] [θ̈]   [[0; τ_a + τ_d + τ_f] − C θ̇ − g]
    [Φ    0] [h ] = [−Φ̇ θ̇                       ].

``τ_a`` is the torque the actuators deliver for the commanded ``τ`` (saturated at each
joint's effort limit, a URDF's ``<limit effort>``, then an optional deadzone per joint,
:func:`actuator_torque`). The chain of non-redundant arms has the object's n DOF (3 in
the plane, 6 in space),
so the integrated state is ``(x_o, ẋ_o)``; the joints follow from inverse kinematics
on the branch held by continuity (closed form for the analytic planar arm, Newton's
method seeded by the last ``q`` for URDF arms), and the loop closure is exact to
round-off at every instant. Redundant arms (more joints than the object has DOF) add their
self-motion, so their state is ``(x_o, q, ẋ_o, q̇)``, its joints put back on the loop closure
after every substep (:meth:`Plant._step_redundant`; compiled for URDF arms,
:mod:`coopmanip.model.redundant_step`). Every arm enters through the arm interface, so this one
plant serves planar and spatial systems. The
state is advanced with classical RK4 between control instants (zero-order-hold
torques; the physical disturbance ``τ_d(t)`` and friction are evaluated at every
stage), in an integer number of substeps per control period.

**The plant's step.** The substeps are decided by one rule (:func:`choose_plant_step`,
used by every engine: this module's numpy oracle, the spatial chain's path and the
compiled lane loop of :mod:`coopmanip.kernels`). The stiffest mode of the chain is its
joint friction at rest: in the Coulomb band (|q̇| ≪ v_s) the friction torque
``−(b q̇ + c tanh(q̇/v_s))`` has the velocity Jacobian ``−D``, ``D = diag(b + c/v_s)``,
which damps the object's velocity at the rates ``λ`` of ``M̄⁻¹ B_qᵀ D B_q``
(:func:`friction_stiffness`; ``M̄ = Bᵀ M B`` the reduced inertia, eq. 7). RK4 is stable
for ``h λ ≤ 2.785`` (:data:`RK4_STABILITY_LIMIT`); the plant takes the fewest substeps
``h = dt / N`` with ``h λ_max ≤ 2.785 / 2`` (:data:`STEP_SAFETY`), ``λ_max`` the largest
over poses along the task, decided once per run (so a campaign's lanes stay in lockstep).
The constraint adds no stiffness of its own: the loop closure is exact (inverse
kinematics), not stabilised by a spring. ``substeps = N`` overrides the rule.

For a spatial object held by six-joint URDF arms the plant evaluates the chain through
:class:`~coopmanip.model.spatial_chain.SpatialChain`: the same equations, state and integrator,
θ̈ and h from the same constrained system by block elimination, each RK4 stage's joints by
Newton's method from a prediction of them, every substep of a control period in one compiled
call (:func:`~coopmanip.model.chain_step.plant_period`, the arms on the compiled rigid-body
kernels of :mod:`coopmanip.model.rigid_body`). The same stages with Pinocchio per arm
(:meth:`Plant._step_spatial_reference`) are its oracle and word its refusals;
:func:`constrained_dynamics` and :func:`~coopmanip.model.system.joint_state` are the oracle of
both (``tests/test_spatial_compiled.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Callable

import numpy as np

from coopmanip.model.interface import KinematicsError
from coopmanip.model.system import CooperativeSystem, chain_terms, joint_state, spatial_chain, system_constant

if TYPE_CHECKING:
    from coopmanip.model.spatial_chain import SpatialChain

__all__ = ["SimulationError", "STATUS_OK", "STATUS_UNREACHABLE", "STATUS_NONFINITE", "STATUS_SPEED", "ActuatorFault",
           "first_control_step", "NEVER", "PlantState", "Accelerations", "constrained_dynamics", "actuator_torque",
           "effort_limits", "saturated_torque", "deadzones", "check_speed",
           "Plant", "WindowedSineDisturbance", "PlantStep", "friction_stiffness", "choose_plant_step",
           "substeps_for", "check_substeps", "RK4_STABILITY_LIMIT", "STEP_SAFETY", "MAX_SUBSTEPS", "task_poses"]


#: Why a run stopped (:attr:`SimulationError.status`, the ``status`` column of a campaign's results): finished, a
#: grasp out of reach or a singular arm, a non-finite state, a joint speed beyond the divergence limit.
STATUS_OK, STATUS_UNREACHABLE, STATUS_NONFINITE, STATUS_SPEED = 0, 1, 2, 3


class SimulationError(RuntimeError):
    """The simulation cannot go on: a non-finite or diverging state, or a pose out of reach.

    ``status`` is why (:data:`STATUS_UNREACHABLE`, :data:`STATUS_NONFINITE`, :data:`STATUS_SPEED`; ``None`` for
    a run refused before it starts) and ``time`` the simulated time it stopped at (s; ``None`` likewise); both
    survive pickling (a campaign's worker processes).
    """

    def __init__(self, message: str, *, status: int | None = None, time: float | None = None):
        super().__init__(message)
        self.status = None if status is None else int(status)
        self.time = None if time is None else float(time)

    def __reduce__(self):
        return _simulation_error, (str(self), self.status, self.time)


def _simulation_error(message: str, status: int | None, time: float | None) -> SimulationError:
    return SimulationError(message, status=status, time=time)


@dataclass(frozen=True)
class WindowedSineDisturbance:
    """Joint disturbance ``τ_d,j(t) = a_j exp(−(t − t_c)²/w) sin(ω_j t + φ_j)`` (the form of paper §6).

    One entry per joint (arm 1's first); passive joints receive theirs too.
    """

    amplitude: tuple[float, ...]
    frequency: tuple[float, ...]  # rad/s
    phase: tuple[float, ...] = ()
    center: float = 2.5
    width: float = 8.0

    def __post_init__(self) -> None:
        n = len(self.amplitude)
        object.__setattr__(self, "amplitude", tuple(float(a) for a in self.amplitude))
        object.__setattr__(self, "frequency", tuple(float(a) for a in self.frequency))
        object.__setattr__(self, "phase", tuple(float(a) for a in self.phase) if self.phase else (0.0,) * n)
        if len(self.frequency) != n or len(self.phase) != n:
            raise ValueError("disturbance: amplitude, frequency and phase need one value per joint")
        if not self.width > 0:
            raise ValueError(f"disturbance.width: must be > 0, got {self.width}")

    def __call__(self, t: float) -> np.ndarray:
        return self.at(np.array([t], dtype=float))[0]

    def at(self, times) -> np.ndarray:
        """``τ_d`` at each of ``times`` (k,): (k, n), one row per time."""
        t = np.asarray(times, dtype=float)[:, None]
        env = np.exp(-((t - self.center) ** 2) / self.width)
        return np.asarray(self.amplitude) * env * np.sin(np.asarray(self.frequency) * t + np.asarray(self.phase))

    def vector(self) -> np.ndarray:
        """Packed form for the compiled plant: amplitudes, frequencies, phases, t_c, w."""
        return np.array([*self.amplitude, *self.frequency, *self.phase, self.center, self.width])

    def scaled(self, factor: float) -> "WindowedSineDisturbance":
        return WindowedSineDisturbance(tuple(factor * a for a in self.amplitude), self.frequency, self.phase,
                                       self.center, self.width)


@dataclass(frozen=True)
class PlantState:
    """Time, object state and the joint state that holds it.

    A plant may keep its evaluation of the chain at this state in ``evaluation`` (derived
    data, like a cache: the arm terms that :meth:`Plant.outputs` and :meth:`Plant.step` at
    this state share); it is not part of the state's value.
    """

    t: float
    x_o: np.ndarray
    dx_o: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    evaluation: object = field(default=None, repr=False, compare=False)

    def __getstate__(self) -> dict:
        """Pickled without the plant's evaluation (derived data of one process)."""
        return {k: (None if k == "evaluation" else v) for k, v in self.__dict__.items()}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)


@dataclass(frozen=True)
class Accelerations:
    """Solution of the constrained dynamics at one state."""

    ddx_o: np.ndarray
    ddq: np.ndarray
    h: np.ndarray  # (m, n) wrench of end-effector i on the object, at its grasp point, world axes
    tau_friction: np.ndarray


def joint_friction(system: CooperativeSystem, dq) -> np.ndarray:
    """Friction torques of all joints (SPEC §4)."""
    return np.concatenate([a.friction(dq[sl]) for a, sl in zip(system.arms, system.slices)])


def effort_limits(system: CooperativeSystem) -> np.ndarray:
    """Each joint's effort limit (N m, stacked, arm 1's first): an arm's ``effort_limit`` (a URDF's ``<limit
    effort>``), ``inf`` where it gives none or zero and for arms without limits (the planar analytic arms).
    Read-only, made once per system (:func:`~coopmanip.model.system.system_constant`)."""
    return system_constant(system, "effort_limits", lambda s: np.concatenate(
        [np.asarray(getattr(a, "effort_limit", np.full(a.n, np.inf)), float).reshape(a.n) for a in s.arms]))


def saturated_torque(system: CooperativeSystem, tau) -> np.ndarray:
    """``tau`` clipped to ``±`` each joint's :func:`effort_limits`: what a drive delivers of a command beyond
    its limit (``tau`` itself where every joint is unlimited). The one saturation rule: the plant applies it
    in :func:`actuator_torque` and records it in :meth:`Plant.applied_torque` (``tau_applied``)."""
    tau = np.asarray(tau, dtype=float)
    limit = effort_limits(system)
    if not np.any(np.isfinite(limit)):
        return tau
    return np.clip(tau, -limit, limit)


def actuator_torque(system: CooperativeSystem, tau, *, saturate: bool = True) -> np.ndarray:
    """The torque the actuators deliver for the commanded ``tau``: saturated at each joint's effort limit
    (:func:`saturated_torque`; not with ``saturate=False``), then ``sign(τ) max(|τ| − d, 0)`` with each
    joint's deadzone ``d`` (an arm's ``deadzone``; ``τ`` itself where ``d = 0``)."""
    tau = saturated_torque(system, tau) if saturate else np.asarray(tau, dtype=float)
    d = deadzones(system)
    if not np.any(d):
        return tau
    return np.copysign(np.maximum(np.abs(tau) - d, 0.0), tau)


def deadzones(system: CooperativeSystem) -> np.ndarray:
    """Each joint's actuator deadzone (stacked, arm 1's first): an arm's ``deadzone``, zero for arms without one.
    Read-only, made once per system (:func:`~coopmanip.model.system.system_constant`)."""
    return system_constant(system, "deadzones", lambda s: np.concatenate(
        [np.zeros(a.n) if getattr(a, "deadzone", None) is None else np.asarray(a.deadzone, float) for a in s.arms]))


def check_speed(t: float, dq, dx_o, max_speed: float) -> None:
    """:class:`SimulationError` (``STATUS_SPEED``, naming the time) if a joint or object speed is past ``max_speed``:
    the plant's divergence check at the end of a control period, for every engine."""
    top = np.abs(dq).max()
    if top > max_speed or np.abs(dx_o).max() > max_speed:
        raise SimulationError(f"t = {t:.4f} s: joint speed {top:.3g} exceeds {max_speed:g}; the run diverged",
                              status=STATUS_SPEED, time=t)


def constrained_dynamics(system: CooperativeSystem, x_o, dx_o, q, dq, tau) -> Accelerations:
    """Solve eq. (4) with the loop-closure constraint for ``θ̈`` and ``h`` together.

    ``tau`` is the total applied joint torque before friction (commanded + disturbance).
    """
    terms = chain_terms(system, x_o, dx_o, q, dq, reduction=False)
    n = system.n
    tau_f = joint_friction(system, dq)
    theta_dot = np.concatenate([dx_o, dq])
    f = -terms.C @ theta_dot - terms.g
    f[n:] += tau + tau_f
    Phi = np.hstack([terms.J_o, terms.J])
    Phi_dot_theta_dot = terms.Phi_dot_theta_dot
    Minv_f = np.linalg.solve(terms.M, f)
    Minv_PhiT = np.linalg.solve(terms.M, Phi.T)
    h = np.linalg.solve(Phi @ Minv_PhiT, -Phi_dot_theta_dot - Phi @ Minv_f)
    theta_ddot = Minv_f + Minv_PhiT @ h
    return Accelerations(theta_ddot[:n], theta_ddot[n:], h.reshape(system.m, n), tau_f)


#: A control step no run reaches ("never").
NEVER = 2**62


def first_control_step(time: float, dt: float) -> int:
    """The first control instant ``k·dt ≥ time`` (round-off of ``time/dt`` forgiven); NEVER for inf."""
    if not np.isfinite(time):
        return NEVER
    return max(0, int(np.ceil(time / dt - 1e-9)))


@dataclass(frozen=True)
class ActuatorFault:
    """From ``time`` (t_f) the actuator of ``joint`` (stacked index, arm 1's first) delivers no torque
    (SPEC §7): the joint is free, its encoder still reads. Torques are held between control
    instants, so the fault takes effect at the first instant at or after ``time``."""

    joint: int
    time: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.time) and self.time >= 0):
            raise ValueError(f"fault.time: must be a finite time ≥ 0 s, got {self.time}")
        if int(self.joint) != self.joint or self.joint < 0:
            raise ValueError(f"fault.joint: must be a joint index ≥ 0, got {self.joint}")

    def applied(self, tau, k: int, dt: float) -> np.ndarray:
        """The torque the actuators deliver at control step ``k`` when ``tau`` is commanded."""
        tau = np.array(tau, dtype=float)
        if k >= first_control_step(self.time, dt):
            tau[self.joint] = 0.0
        return tau


#: RK4's stability interval on the negative real axis: ``|R(z)| ≤ 1`` for ``−2.7853 ≤ z ≤ 0``,
#: ``R(z) = 1 + z + z²/2 + z³/6 + z⁴/24`` (the real root of ``R(z) = 1``, ``z ≠ 0``).
RK4_STABILITY_LIMIT = 2.785293563
#: The safety factor of the plant's step against :data:`RK4_STABILITY_LIMIT`: ``h λ_max ≤ 2.785 / 2``.
#: At ``h λ = 1.39`` RK4 damps the stiffest mode by 0.28 per step (exactly: 0.25), so the friction
#: band relaxes as it should instead of ringing; the bundled spatial runs' indexes then change by
#: less than 1e-5 relative when the step is halved (``tests/test_convergence.py``).
STEP_SAFETY = 2.0
#: The most RK4 substeps per control period: beyond it a run would take hours (the spatial plant's
#: substep costs ≈ 0.07–0.09 ms in motion: 256 substeps over a 5 s run at 1 ms are ≈ 1.5–2 min).
MAX_SUBSTEPS = 256
#: Poses along the task at which :func:`choose_plant_step` evaluates the stiffness (evenly in time).
STIFFNESS_POSES = 11


def check_substeps(substeps, field: str | None = "substeps") -> int | str:
    """``substeps`` as the plant takes it: ``"auto"`` or an integer 1 … :data:`MAX_SUBSTEPS`;
    ``ValueError`` naming ``field`` otherwise (``None``: the message without it, for a schema that names it)."""
    if isinstance(substeps, str) and substeps == "auto":
        return substeps
    if isinstance(substeps, (int, np.integer)) and not isinstance(substeps, bool) and 1 <= substeps <= MAX_SUBSTEPS:
        return int(substeps)
    what = (f"must be \"auto\" or a whole number of RK4 substeps per control period, 1 … {MAX_SUBSTEPS}, "
            f"got {substeps!r}")
    raise ValueError(what if field is None else f"{field}: {what}")


def friction_stiffness(system: CooperativeSystem, x_o, q=None) -> tuple[float, np.ndarray]:
    """``(λ_max, q)``: the fastest rate (s⁻¹) at which joint friction damps the object's velocity at
    pose ``x_o``, and the joints holding it (``q`` seeds their inverse kinematics).

    ``λ_max`` is the largest eigenvalue of ``M̄⁻¹ B_qᵀ D B_q`` (module docstring): ``D = diag(b_j + c_j/v_s)``
    the friction's velocity Jacobian where it is steepest (``|q̇| ≪ v_s``), ``B_q`` the joint rows of
    ``B`` (``q̇ = B_q ẋ_o``, eq. 1) and ``M̄ = Bᵀ M B`` (eq. 7), solved through the Cholesky factor of ``M̄``.
    Passive joints count (their friction acts); the Coriolis terms' velocity dependence and the
    position modes (gravity, slow) do not.

    Tested against the plant's own ``∂ẍ_o/∂ẋ_o`` at rest (numerical, through :func:`constrained_dynamics`)
    and, with friction at one joint only (``K`` of rank one), the closed form ``d bᵀ M̄⁻¹ b``
    (``tests/test_convergence.py``).
    """
    n = system.n
    x_o = np.asarray(x_o, dtype=float)
    q, dq = joint_state(system, x_o, np.zeros(n), q_near=q)
    terms = chain_terms(system, x_o, np.zeros(n), q, dq)
    B_q = terms.B[n:]
    d = np.concatenate([np.asarray(a.viscous, float) + np.asarray(a.coulomb, float) / a.coulomb_velocity
                        for a in system.arms])
    if system.redundant:  # the admissible velocities include the self-motion: T = [B, [0; null(J_tip,i)]]
        Z = _self_motion_basis(system, terms)
        T = np.zeros((n + system.n_q, n + Z.shape[1]))
        T[:, :n], T[n:, n:] = terms.B, Z
        B_q = T[n:]
        M_bar = T.T @ terms.M @ T
        M_bar = 0.5 * (M_bar + M_bar.T)
    else:
        M_bar = terms.B.T @ terms.M @ terms.B
    L = np.linalg.cholesky(M_bar)
    S = np.linalg.solve(L, np.linalg.solve(L, (B_q.T * d) @ B_q).T)  # L⁻¹ K L⁻ᵀ (K symmetric)
    return float(np.linalg.eigvalsh(0.5 * (S + S.T))[-1]), q


def _self_motion_basis(system: CooperativeSystem, terms) -> np.ndarray:
    """``(n_q, Σ(n_i − n))``: an orthonormal basis of each redundant arm's null space of ``J_tip,i``, block-diagonal."""
    n, blocks = system.n, []
    for i, sl in enumerate(system.slices):
        _, sv, Vt = np.linalg.svd(terms.J[n * i: n * (i + 1), sl])
        blocks.append((sl, Vt[len(sv):].T))
    Z = np.zeros((system.n_q, sum(b.shape[1] for _, b in blocks)))
    c = 0
    for sl, b in blocks:
        Z[sl, c: c + b.shape[1]] = b
        c += b.shape[1]
    return Z


def _full_state(state, out) -> np.ndarray:
    """``out = [x_o, q, ẋ_o, q̇]``: the redundant plant's state vector (:mod:`coopmanip.model.redundant_step`)."""
    n, n_q = state.x_o.shape[0], state.q.shape[0]
    out[:n], out[n: n + n_q], out[n + n_q: 2 * n + n_q], out[2 * n + n_q:] = state.x_o, state.q, state.dx_o, state.dq
    return out


def _compiled_redundant(system: CooperativeSystem):
    """``(model, work)`` of the compiled redundant plant (:mod:`coopmanip.model.redundant_step`) for a spatial
    system with a redundant arm, every arm from URDF; ``None`` otherwise (the numpy path serves it)."""
    from coopmanip.model.objects import SpatialObject

    if not (system.redundant and isinstance(system.obj, SpatialObject)):
        return None
    from coopmanip.model.urdf import UrdfArm

    if not all(type(a) is UrdfArm for a in system.arms):
        return None
    from coopmanip.model.redundant_step import redundant_model, redundant_work

    return redundant_model(system), redundant_work(system)


def substeps_for(stiffness: float, dt: float) -> int:
    """The fewest RK4 substeps ``N`` of ``dt`` with ``(dt/N) λ ≤`` :data:`RK4_STABILITY_LIMIT` / :data:`STEP_SAFETY`."""
    return max(1, math.ceil(dt * stiffness * STEP_SAFETY / RK4_STABILITY_LIMIT - 1e-12))


@dataclass(frozen=True)
class PlantStep:
    """How the plant integrates one control period ``dt``: ``substeps`` RK4 steps of ``step = dt / substeps``.

    ``rule`` is ``"auto"`` (the friction-stiffness rule, module docstring) or ``"fixed"`` (``substeps`` given);
    ``stiffness`` the largest friction rate ``λ_max`` (s⁻¹) over the poses it was decided on, so
    ``step · stiffness`` is the stiffest mode's ``h λ`` (RK4 is stable up to 2.785).
    """

    substeps: int
    step: float
    rule: str
    stiffness: float

    def to_dict(self) -> dict:
        """summary.json's record of the step (``plant_step`` s, ``plant_substeps``, the rule)."""
        return {
            "plant_step": self.step,
            "plant_substeps": self.substeps,
            "plant_step_rule": {
                "rule": self.rule,
                "stiffness_per_s": self.stiffness,
                "h_times_stiffness": self.step * self.stiffness,
                "auto_bound": RK4_STABILITY_LIMIT / STEP_SAFETY,
                "description": ("fewest RK4 substeps per control period with h·λ_max ≤ 2.785/2, λ_max the "
                                "largest eigenvalue of M̄⁻¹ B_qᵀ diag(b + c/v_s) B_q along the task"
                                if self.rule == "auto" else "simulation.plant_substeps as given"),
            },
        }


def choose_plant_step(system: CooperativeSystem, dt: float, poses, substeps: int | str = "auto") -> PlantStep:
    """The plant's step over a control period ``dt``: the one rule every engine uses (module docstring).

    ``poses`` are object poses along the task (the joints of each seed the next one's inverse
    kinematics); ``λ_max`` is the largest :func:`friction_stiffness` over them. ``substeps`` an integer:
    taken as given (the stiffness still recorded). :class:`SimulationError` if the rule needs more than
    :data:`MAX_SUBSTEPS` substeps or a pose is out of reach.
    """
    substeps = check_substeps(substeps)
    stiffness, q = 0.0, None
    for x_o in np.atleast_2d(np.asarray(poses, dtype=float)):
        try:
            lam, q = friction_stiffness(system, x_o, q)
        except KinematicsError as err:
            raise SimulationError(f"plant step: the stiffness along the task: {err}") from None
        stiffness = max(stiffness, lam)
    if substeps == "auto":
        substeps, rule = substeps_for(stiffness, dt), "auto"
        if substeps > MAX_SUBSTEPS:
            raise SimulationError(
                f"simulation.dt: the plant's friction stiffness λ_max = {stiffness:.4g} s⁻¹ needs {substeps} RK4 "
                f"substeps per control period of {dt:g} s, more than the {MAX_SUBSTEPS} a plant takes "
                f"(simulation.plant_substeps); shorten simulation.dt or widen the Coulomb band (coulomb_velocity)")
    else:
        rule = "fixed"
    return PlantStep(substeps, dt / substeps, rule, stiffness)


def task_poses(task, duration: float) -> np.ndarray:
    """The task's reference poses at :data:`STIFFNESS_POSES` instants evenly over ``[0, duration]``: where
    :func:`choose_plant_step` evaluates the stiffness for a run of ``duration`` s."""
    return np.asarray(task.sample(float(duration), STIFFNESS_POSES), dtype=float)


class _Held:
    """A plant's derived data kept with a :class:`PlantState` (its ``evaluation``)."""

    __slots__ = ("chain", "J_tip", "ev", "tau", "acc")

    def __init__(self, chain, J_tip) -> None:
        self.chain, self.J_tip, self.ev, self.tau, self.acc = chain, J_tip, None, None, None


@dataclass(frozen=True)
class Plant:
    """The true system and how it is integrated.

    ``disturbance(t) -> τ_d`` (n_q) is added to the joint torques, passive joints
    included (a :class:`WindowedSineDisturbance` for the compiled engine). ``substeps``
    RK4 steps are taken per control period: ``"auto"`` (default) by :func:`choose_plant_step`'s
    rule, which :func:`coopmanip.simulation.simulate` applies once along the task
    (:meth:`resolved`); a plant stepped directly with ``"auto"`` decides at the state it steps from.
    """

    system: CooperativeSystem
    disturbance: WindowedSineDisturbance | Callable[[float], np.ndarray] | None = None
    substeps: int | str = "auto"
    max_speed: float = 50.0  # rad/s or m/s; beyond this the run has diverged
    fault: ActuatorFault | None = None  # an actuator that stops delivering torque (SPEC §7)
    saturate: bool = True  # the drives saturate at the joints' effort limits (SPEC §8; saturated_torque)
    _chain: SpatialChain | None = field(init=False, repr=False, compare=False)
    _redundant: tuple | None = field(init=False, repr=False, compare=False)  # the compiled redundant plant's

    def __post_init__(self) -> None:
        object.__setattr__(self, "substeps", check_substeps(self.substeps))
        if self.fault is not None and not self.fault.joint < self.system.n_q:
            raise ValueError(f"fault.joint: {self.fault.joint} is not a joint of this system (0 … "
                             f"{self.system.n_q - 1})")
        # spatial systems of URDF arms: the same equations through Pinocchio and compiled algebra
        object.__setattr__(self, "_chain", spatial_chain(self.system))
        object.__setattr__(self, "_redundant", _compiled_redundant(self.system))

    def __getstate__(self) -> dict:
        """Pickled without the chain's workspace (rebuilt on unpickling)."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_chain", "_redundant")}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)
        self.__post_init__()

    def plant_step(self, dt: float, poses) -> PlantStep:
        """This plant's step over a control period ``dt`` along ``poses`` (:func:`choose_plant_step`)."""
        return choose_plant_step(self.system, dt, poses, self.substeps)

    def resolved(self, dt: float, poses) -> tuple["Plant", PlantStep]:
        """``(plant, step)``: this plant with the substeps :meth:`plant_step` decides (itself if it has them)."""
        step = self.plant_step(dt, poses)
        return (self if step.substeps == self.substeps else replace(self, substeps=step.substeps)), step

    def _substeps(self, state: PlantState, dt: float) -> int:
        """The substeps of a step of ``dt`` from ``state``: the plant's, or ``"auto"``'s at the state's pose."""
        if self.substeps != "auto":
            return self.substeps
        return choose_plant_step(self.system, dt, state.x_o[None]).substeps

    def applied_torque(self, tau, k: int, dt: float) -> np.ndarray:
        """What the actuators deliver at control step ``k`` (``dt`` apart) when ``tau`` is commanded: ``tau``
        but at a failed joint (:class:`ActuatorFault`), saturated at the effort limits (:func:`saturated_torque`,
        with :attr:`saturate`); the trajectory's ``tau_applied``. The deadzone acts inside the plant's step."""
        tau = np.asarray(tau, float) if self.fault is None else self.fault.applied(tau, k, dt)
        return saturated_torque(self.system, tau) if self.saturate else tau

    def _delivered(self, tau) -> np.ndarray:
        """The actuators' torque for the held command ``tau`` (:func:`actuator_torque`)."""
        return actuator_torque(self.system, tau, saturate=self.saturate)

    def initial_state(self, x_o, dx_o=None, t: float = 0.0) -> PlantState:
        dx_o = np.zeros(self.system.n) if dx_o is None else np.asarray(dx_o, dtype=float)
        q, dq = joint_state(self.system, x_o, dx_o)
        return PlantState(t, np.asarray(x_o, dtype=float), dx_o, q, dq)

    def tau_d(self, t: float) -> np.ndarray:
        return np.zeros(self.system.n_q) if self.disturbance is None else np.asarray(self.disturbance(t), float)

    def _joints(self, t, x_o, dx_o, q_near, dq_near=None):
        try:
            return joint_state(self.system, x_o, dx_o, q_near=q_near, dq_near=dq_near)
        except KinematicsError as err:
            raise SimulationError(f"t = {t:.4f} s: {err}", status=STATUS_UNREACHABLE, time=t) from None

    def _rate(self, t, x_o, dx_o, q_near, tau, joints=None):
        q, dq = self._joints(t, x_o, dx_o, q_near) if joints is None else joints
        acc = constrained_dynamics(self.system, x_o, dx_o, q, dq, self._delivered(tau) + self.tau_d(t))
        return acc.ddx_o, q

    def outputs(self, state: PlantState, tau) -> Accelerations:
        """Accelerations, wrenches ``h`` and friction at a state under the commanded torque ``tau`` (+ ``τ_d``)."""
        if self._chain is not None:
            acc = self._accelerations(state, self._delivered(tau) + self.tau_d(state.t))
            return Accelerations(acc.ddx_o, acc.ddq, acc.h, acc.tau_friction)
        if self._redundant is not None:
            acc = self._redundant_outputs(state, self._delivered(tau) + self.tau_d(state.t))
            if acc is not None:
                return acc
        return constrained_dynamics(
            self.system, state.x_o, state.dx_o, state.q, state.dq,
            self._delivered(tau) + self.tau_d(state.t)
        )

    def _redundant_outputs(self, state: PlantState, tau) -> Accelerations | None:
        """:meth:`outputs` through the compiled redundant plant (:func:`~coopmanip.model.redundant_step.
        redundant_rate`); ``None`` where it stops (a singular matrix: :func:`constrained_dynamics` words it)."""
        from coopmanip.model.redundant_step import redundant_rate

        model, work = self._redundant
        n, n_q = self.system.n, self.system.n_q
        z, out = _full_state(state, work.z), np.empty(2 * (n + n_q))
        if not redundant_rate(model, work, z, np.asarray(tau, dtype=float), out):
            return None
        return Accelerations(out[n + n_q: 2 * n + n_q].copy(), out[2 * n + n_q:].copy(), work.h.copy(),
                             work.tau_f.copy())

    def object_wrenches(self, state: PlantState, h) -> np.ndarray:
        """``h_o = J_oqᵀ h``: end-effector wrenches ``h`` (m × n) moved to the object's COM at ``state``."""
        if self._chain is not None:
            return self._chain.object_wrenches(state.x_o, h)
        from coopmanip.forces import object_wrenches_at

        return object_wrenches_at(self.system, state.x_o, h)

    def _held(self, state: PlantState) -> "_Held":
        """What this plant keeps with ``state``: its chain evaluation there (made once) and the last torque's
        accelerations (the sensors' wrench under the new torque and the step's first stage share them)."""
        chain, held = self._chain, state.evaluation
        if held is None or held.chain is not chain:
            held = _Held(chain, None)
            object.__setattr__(state, "evaluation", held)  # derived data, not the state's value
        if held.ev is None:
            if held.J_tip is not None:  # the inverse kinematics' tip Jacobians
                held.ev = chain.evaluate(state.x_o, state.dx_o, state.q, state.dq, held.J_tip)
            else:
                held.ev = chain.evaluate_state(state.x_o, state.dx_o, state.q, state.dq)
        return held

    def _evaluation(self, state: PlantState):
        return self._held(state).ev

    def _accelerations(self, state: PlantState, tau):
        """The chain's accelerations at ``state`` under the applied torque ``tau`` (commanded + disturbance)."""
        held = self._held(state)
        if held.tau is not None and np.array_equal(held.tau, tau):
            return held.acc
        acc = self._chain.accelerations(held.ev, tau)
        for a in (acc.ddx_o, acc.ddq, acc.h, acc.tau_friction):
            a.setflags(write=False)  # shared by the calls at this state and torque
        held.tau, held.acc = tau, acc
        return acc

    def _stage_torques(self, t: float, tau, h: float, substeps: int) -> np.ndarray:
        """The applied torque (``tau`` + the disturbance) at the stage times ``t + j h / 2``, j = 0 … 2N, the
        times formed as :meth:`_step_spatial_reference` forms them."""
        if self.disturbance is None:
            return np.repeat(np.asarray(tau, dtype=float)[None], 2 * substeps + 1, axis=0)
        times = np.empty(2 * substeps + 1)
        for k in range(substeps):
            times[2 * k], times[2 * k + 1] = t, t + h / 2
            t = t + h
        times[2 * substeps] = t
        if isinstance(self.disturbance, WindowedSineDisturbance):
            return tau + self.disturbance.at(times)
        return tau + np.array([self.tau_d(s) for s in times])

    def _step_spatial(self, state: PlantState, tau, dt: float) -> PlantState:
        """:meth:`step` through :class:`~coopmanip.model.spatial_chain.SpatialChain`: every substep of the period
        in one compiled call (:func:`~coopmanip.model.chain_step.plant_period`), the arms on the compiled
        rigid-body kernels; the same stages, seeds and equations as :meth:`_step_spatial_reference`, which
        takes the period over where the compiled call stops (a refusal: it words it)."""
        chain, substeps = self._chain, self._substeps(state, dt)
        h = dt / substeps
        held = state.evaluation
        J = held.J_tip if held is not None and held.chain is chain else None
        status, x, v, q, dq, J = chain.period(state.x_o, state.dx_o, state.q, state.dq, J,
                                              self._stage_torques(state.t, tau, h, substeps), h)
        from coopmanip.model.chain_step import PERIOD_OK

        if status != PERIOD_OK:
            return self._step_spatial_reference(state, tau, dt)
        t = state.t
        for _ in range(substeps):
            t = t + h
        check_speed(t, dq, v, self.max_speed)
        return PlantState(t, x, v, q, dq, _Held(chain, J))

    def _step_spatial_reference(self, state: PlantState, tau, dt: float) -> PlantState:
        """:meth:`step` through :class:`~coopmanip.model.spatial_chain.SpatialChain` stage by stage, Pinocchio per
        arm: the oracle of :meth:`_step_spatial`, and the path that words its refusals.

        The stages' states and accelerations live in one array (``x, v, a1 … a4, x_k, v_k``,
        :func:`~coopmanip.model.chain_kernels.rk4_stage`, the same expressions as the generic
        path). Each stage's inverse kinematics starts from a prediction of its joints from an
        earlier point, so that Newton's method reaches the same round-off floor in one iteration or
        none: stage 2 from the step's start and stage 4 from stage 3, ``q_b + B_b Δx_o + ½ δt² c_b``
        (``q̇ = B ẋ_o``, ``q̈ = B ẍ_o + c``; error O(δt³), δt = h/2); stage 3 from stage 2 and the
        step's end from stage 4, ``q_b + B_b Δx_o``, their poses being O(h²) and O(h³) apart.
        """
        chain, substeps = self._chain, self._substeps(state, dt)
        h = dt / substeps
        held = state.evaluation
        t, q, dq = state.t, state.q, state.dq
        J = held.J_tip if held is not None and held.chain is chain else None
        if J is None:
            J = np.array([arm.tip_jacobian(q[6 * i: 6 * i + 6]) for i, arm in enumerate(chain.arms)])
        rk = chain.rk4_start(state.x_o, state.dx_o)
        for k in range(substeps):
            a1 = chain.accelerations(chain.evaluate_reference(rk[0], rk[1], q, dq, J), tau + self.tau_d(t))
            rk[2] = a1.ddx_o
            x, B, c = rk[0].copy(), a1.B, a1.c
            tau_mid = tau + self.tau_d(t + h / 2)
            t_k = t + h / 2  # the stage's time, for a refusal's message
            try:
                stages = chain.stage(2, h, rk, x, q, B, c, h * h / 8, tau_mid)
                if stages is not None:
                    q2, B2, _ = stages
                    stages = chain.stage(3, h, rk, rk[8], q2, B2, c, 0.0, tau_mid)
                if stages is not None:
                    q3, B3, c3 = stages
                    t_k = t + h
                    stages = chain.stage(4, h, rk, rk[9], q3, B3, c3, h * h / 8, tau + self.tau_d(t + h))
                if stages is not None:
                    q4, B4, _ = stages
                    stages = chain.stage_joints(5, h, rk, rk[10], q4, B4, c, 0.0)
            except KinematicsError as err:
                raise SimulationError(f"t = {t_k:.4f} s: {err}", status=STATUS_UNREACHABLE, time=t_k) from None
            t = t + h
            if stages is None:
                raise SimulationError(f"t = {t_k:.4f} s: the state is not finite; the run diverged", status=STATUS_NONFINITE,
                                      time=t_k)
            q, dq, J = stages
            rk[0], rk[1] = rk[6], rk[7]
        x, v = rk[0].copy(), rk[1].copy()
        check_speed(t, dq, v, self.max_speed)
        return PlantState(t, x, v, q, dq, _Held(chain, J))

    def _step_redundant(self, state: PlantState, tau, dt: float) -> PlantState:
        """:meth:`step` for a system with redundant arms: every substep of the period in one compiled call
        (:func:`~coopmanip.model.redundant_step.redundant_period`, the arms on the compiled rigid-body kernels)
        for URDF arms, the same method as :meth:`_step_redundant_reference`, which takes the period over where the
        compiled call stops (it words the refusal) and serves other arms."""
        if self._redundant is None:
            return self._step_redundant_reference(state, tau, dt)
        from coopmanip.model.redundant_step import REDUNDANT_OK, redundant_period

        model, work = self._redundant
        n, n_q = self.system.n, self.system.n_q
        substeps = self._substeps(state, dt)
        h = dt / substeps
        y = _full_state(state, work.y)
        status = redundant_period(model, work, self._stage_torques(state.t, self._delivered(tau), h, substeps), h)
        if status != REDUNDANT_OK:
            return self._step_redundant_reference(state, tau, dt)
        t = state.t
        for _ in range(substeps):
            t = t + h
        x, q, v, dq = np.split(y.copy(), [n, n + n_q, 2 * n + n_q])
        check_speed(t, dq, v, self.max_speed)
        return PlantState(t, x, v, q, dq)

    def _step_redundant_reference(self, state: PlantState, tau, dt: float) -> PlantState:
        """:meth:`step` for a system with redundant arms, in numpy (the oracle): RK4 on the full state
        ``(x_o, q, ẋ_o, q̇)`` with the accelerations of :func:`constrained_dynamics` (eq. 4 with ``Φ θ̈ + Φ̇ θ̇ = 0``), the self-motion being
        part of the state; after each substep the joints are put back on the loop closure at the integrated
        object pose (Newton's least-norm steps from the integrated ``q``, to 1e-12) and ``q̇`` onto the
        velocity constraint, its self-motion kept (:func:`~coopmanip.model.system.joint_state`): the
        corrections are of the integrator's local error, O(h⁵)."""
        system = self.system
        n = system.n
        t, x, v, q, dq = state.t, state.x_o, state.dx_o, state.q, state.dq
        substeps = self._substeps(state, dt)
        h = dt / substeps

        def rate(s, x, q, v, dq):
            acc = constrained_dynamics(system, x, v, q, dq, self._delivered(tau) + self.tau_d(s))
            return np.concatenate([v, dq, acc.ddx_o, acc.ddq])

        y = np.concatenate([x, q, v, dq])
        parts = np.cumsum([n, system.n_q, n])
        for _ in range(substeps):
            k1 = rate(t, *np.split(y, parts))
            k2 = rate(t + h / 2, *np.split(y + h / 2 * k1, parts))
            k3 = rate(t + h / 2, *np.split(y + h / 2 * k2, parts))
            k4 = rate(t + h, *np.split(y + h * k3, parts))
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t = t + h
            if not np.all(np.isfinite(y)):
                raise SimulationError(f"t = {t:.4f} s: the state is not finite; the run diverged",
                                      status=STATUS_NONFINITE, time=t)
            x, q, v, dq = np.split(y, parts)
            q, dq = self._joints(t, x, v, q, dq)
            y = np.concatenate([x, q, v, dq])
        check_speed(t, dq, v, self.max_speed)
        return PlantState(t, x, v, q, dq)

    def step(self, state: PlantState, tau, dt: float) -> PlantState:
        """Advance by ``dt`` with the torque ``tau`` held (zero-order hold), RK4 in :attr:`substeps` substeps."""
        tau = np.asarray(tau, dtype=float)
        if self._chain is not None:
            return self._step_spatial(state, self._delivered(tau), dt)
        if self.system.redundant:
            return self._step_redundant(state, tau, dt)
        t, x, v, q = state.t, state.x_o, state.dx_o, state.q
        substeps = self._substeps(state, dt)
        h = dt / substeps
        joints = (state.q, state.dq)  # the state's joints hold its object pose: no IK at the first stage
        for _ in range(substeps):
            a1, q = self._rate(t, x, v, q, tau, joints)
            joints = None
            a2, _ = self._rate(t + h / 2, x + h / 2 * v, v + h / 2 * a1, q, tau)
            v2 = v + h / 2 * a1
            v3 = v + h / 2 * a2
            a3, _ = self._rate(t + h / 2, x + h / 2 * v2, v3, q, tau)
            v4 = v + h * a3
            a4, _ = self._rate(t + h, x + h * v3, v4, q, tau)
            x = x + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
            v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            t = t + h
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            raise SimulationError(f"t = {t:.4f} s: the state is not finite; the run diverged", status=STATUS_NONFINITE,
                                  time=t)
        q, dq = self._joints(t, x, v, q)
        check_speed(t, dq, v, self.max_speed)
        return PlantState(t, x, v, q, dq)

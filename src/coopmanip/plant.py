"""The plant: exact closed-chain rigid-body dynamics with the true parameters.

Given joint torques, the object and joint accelerations and the end-effector
wrenches ``h`` are solved together from the constrained equations (eq. 4 with
``Φ θ̈ + Φ̇ θ̇ = 0``, ``Φ = [J_o J]``):

    [M  −Φᵀ] [θ̈]   [[0; τ_a + τ_d + τ_f] − C θ̇ − g]
    [Φ    0] [h ] = [−Φ̇ θ̇                       ].

``τ_a`` is the torque the actuators deliver for the commanded ``τ`` (an optional
deadzone per joint, :func:`actuator_torque`). The chain of non-redundant arms has the
object's n DOF (3 in the plane, 6 in space),
so the integrated state is ``(x_o, ẋ_o)``; the joints follow from inverse kinematics
on the branch held by continuity (closed form for the analytic planar arm, Newton's
method seeded by the last ``q`` for URDF arms), and the loop closure is exact to
round-off at every instant. Every arm enters through the arm interface, so this one
plant serves planar and spatial systems. The
state is advanced with classical RK4 between control instants (zero-order-hold
torques; the physical disturbance ``τ_d(t)`` and friction are evaluated at every
stage).

For a spatial object held by six-joint URDF arms the plant evaluates the chain through
:class:`~coopmanip.model.spatial_chain.SpatialChain` (Pinocchio per arm, the cooperative
algebra compiled): the same equations, state and integrator, θ̈ and h from the same
constrained system by block elimination, each RK4 stage's joints by Newton's method from
a prediction of them; :func:`constrained_dynamics` and :func:`~coopmanip.model.system.joint_state`
are its oracle (``tests/test_spatial_compiled.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from coopmanip.model.interface import KinematicsError
from coopmanip.model.spatial_chain import SpatialChain, has_spatial_chain
from coopmanip.model.system import CooperativeSystem, chain_terms, joint_state

__all__ = ["SimulationError", "STATUS_OK", "STATUS_UNREACHABLE", "STATUS_NONFINITE", "STATUS_SPEED", "ActuatorFault", "first_control_step", "NEVER", "PlantState", "Accelerations",
           "constrained_dynamics", "actuator_torque", "Plant", "WindowedSineDisturbance"]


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


def actuator_torque(system: CooperativeSystem, tau) -> np.ndarray:
    """The torque the actuators deliver for the commanded ``tau``: ``sign(τ) max(|τ| − d, 0)``
    with each joint's deadzone ``d`` (an arm's ``deadzone``; ``τ`` itself where ``d = 0``)."""
    tau = np.asarray(tau, dtype=float)
    dead = [getattr(a, "deadzone", None) for a in system.arms]
    if not any(d is not None and any(d) for d in dead):
        return tau
    d = np.concatenate([np.zeros(a.n) if dz is None else np.asarray(dz, float) for a, dz in zip(system.arms, dead)])
    return np.copysign(np.maximum(np.abs(tau) - d, 0.0), tau)


def constrained_dynamics(system: CooperativeSystem, x_o, dx_o, q, dq, tau) -> Accelerations:
    """Solve eq. (4) with the loop-closure constraint for ``θ̈`` and ``h`` together.

    ``tau`` is the total applied joint torque before friction (commanded + disturbance).
    """
    terms = chain_terms(system, x_o, dx_o, q, dq)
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
    RK4 steps are taken per control period.
    """

    system: CooperativeSystem
    disturbance: WindowedSineDisturbance | Callable[[float], np.ndarray] | None = None
    substeps: int = 1
    max_speed: float = 50.0  # rad/s or m/s; beyond this the run has diverged
    fault: ActuatorFault | None = None  # an actuator that stops delivering torque (SPEC §7)
    _chain: SpatialChain | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.fault is not None and not self.fault.joint < self.system.n_q:
            raise ValueError(f"fault.joint: {self.fault.joint} is not a joint of this system (0 … "
                             f"{self.system.n_q - 1})")
        # spatial systems of URDF arms: the same equations through Pinocchio and compiled algebra
        object.__setattr__(self, "_chain", SpatialChain(self.system) if has_spatial_chain(self.system) else None)

    def __getstate__(self) -> dict:
        """Pickled without the chain's workspace (rebuilt on unpickling)."""
        return {k: v for k, v in self.__dict__.items() if k != "_chain"}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)
        self.__post_init__()

    def applied_torque(self, tau, k: int, dt: float) -> np.ndarray:
        """What the actuators deliver at control step ``k`` (``dt`` apart) when ``tau`` is commanded."""
        return np.asarray(tau, float) if self.fault is None else self.fault.applied(tau, k, dt)

    def initial_state(self, x_o, dx_o=None, t: float = 0.0) -> PlantState:
        dx_o = np.zeros(self.system.n) if dx_o is None else np.asarray(dx_o, dtype=float)
        q, dq = joint_state(self.system, x_o, dx_o)
        return PlantState(t, np.asarray(x_o, dtype=float), dx_o, q, dq)

    def tau_d(self, t: float) -> np.ndarray:
        return np.zeros(self.system.n_q) if self.disturbance is None else np.asarray(self.disturbance(t), float)

    def _joints(self, t, x_o, dx_o, q_near):
        try:
            return joint_state(self.system, x_o, dx_o, q_near=q_near)
        except KinematicsError as err:
            raise SimulationError(f"t = {t:.4f} s: {err}", status=STATUS_UNREACHABLE, time=t) from None

    def _rate(self, t, x_o, dx_o, q_near, tau, joints=None):
        q, dq = self._joints(t, x_o, dx_o, q_near) if joints is None else joints
        acc = constrained_dynamics(self.system, x_o, dx_o, q, dq, actuator_torque(self.system, tau) + self.tau_d(t))
        return acc.ddx_o, q

    def outputs(self, state: PlantState, tau) -> Accelerations:
        """Accelerations, wrenches ``h`` and friction at a state under the commanded torque ``tau`` (+ ``τ_d``)."""
        if self._chain is not None:
            acc = self._accelerations(state, actuator_torque(self.system, tau) + self.tau_d(state.t))
            return Accelerations(acc.ddx_o, acc.ddq, acc.h, acc.tau_friction)
        return constrained_dynamics(
            self.system, state.x_o, state.dx_o, state.q, state.dq,
            actuator_torque(self.system, tau) + self.tau_d(state.t)
        )

    def object_wrenches(self, state: PlantState, h) -> np.ndarray:
        """``h_o = J_oqᵀ h``: end-effector wrenches ``h`` (m × n) moved to the object's COM at ``state``."""
        if self._chain is not None:
            return self._chain.object_wrenches(state.x_o, h)
        terms = chain_terms(self.system, state.x_o, state.dx_o, state.q, state.dq)
        return terms.J_oq.T @ np.ravel(h)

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

    def _step_spatial(self, state: PlantState, tau, dt: float) -> PlantState:
        """:meth:`step` through :class:`~coopmanip.model.spatial_chain.SpatialChain`: the same RK4 stages.

        The stages' states and accelerations live in one array (``x, v, a1 … a4, x_k, v_k``,
        :func:`~coopmanip.model.chain_kernels.rk4_stage`, the same expressions as the generic
        path). Each stage's inverse kinematics starts from a prediction of its joints from an
        earlier point, so that Newton's method reaches the same round-off floor in one iteration or
        none: stage 2 from the step's start and stage 4 from stage 3, ``q_b + B_b Δx_o + ½ δt² c_b``
        (``q̇ = B ẋ_o``, ``q̈ = B ẍ_o + c``; error O(δt³), δt = h/2); stage 3 from stage 2 and the
        step's end from stage 4, ``q_b + B_b Δx_o``, their poses being O(h²) and O(h³) apart.
        """
        chain = self._chain
        h = dt / self.substeps
        t, q, dq, J = state.t, state.q, state.dq, None
        rk = chain.rk4_start(state.x_o, state.dx_o)
        for k in range(self.substeps):
            if k:
                a1 = chain.accelerations(chain.evaluate(rk[0], rk[1], q, dq, J), tau + self.tau_d(t))
            else:
                a1 = self._accelerations(state, tau + self.tau_d(t))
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
        if np.abs(dq).max() > self.max_speed or np.abs(v).max() > self.max_speed:
            raise SimulationError(
                f"t = {t:.4f} s: joint speed {np.abs(dq).max():.3g} exceeds {self.max_speed:g}; the run diverged",
                status=STATUS_SPEED, time=t,
            )
        return PlantState(t, x, v, q, dq, _Held(chain, J))

    def step(self, state: PlantState, tau, dt: float) -> PlantState:
        """Advance by ``dt`` with the torque ``tau`` held (zero-order hold), RK4."""
        tau = np.asarray(tau, dtype=float)
        if self._chain is not None:
            return self._step_spatial(state, actuator_torque(self.system, tau), dt)
        t, x, v, q = state.t, state.x_o, state.dx_o, state.q
        h = dt / self.substeps
        joints = (state.q, state.dq)  # the state's joints hold its object pose: no IK at the first stage
        for _ in range(self.substeps):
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
        if np.abs(dq).max() > self.max_speed or np.abs(v).max() > self.max_speed:
            raise SimulationError(
                f"t = {t:.4f} s: joint speed {np.abs(dq).max():.3g} exceeds {self.max_speed:g}; the run diverged",
                status=STATUS_SPEED, time=t,
            )
        return PlantState(t, x, v, q, dq)

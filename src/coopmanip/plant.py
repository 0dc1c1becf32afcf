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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from coopmanip.model.interface import KinematicsError
from coopmanip.model.system import CooperativeSystem, chain_terms, joint_state

__all__ = ["SimulationError", "PlantState", "Accelerations", "constrained_dynamics", "actuator_torque", "Plant",
           "WindowedSineDisturbance"]


class SimulationError(RuntimeError):
    """The simulation cannot go on: a non-finite or diverging state, or a pose out of reach."""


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
    """Time, object state and the joint state that holds it."""

    t: float
    x_o: np.ndarray
    dx_o: np.ndarray
    q: np.ndarray
    dq: np.ndarray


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
            raise SimulationError(f"t = {t:.4f} s: {err}") from None

    def _rate(self, t, x_o, dx_o, q_near, tau, joints=None):
        q, dq = self._joints(t, x_o, dx_o, q_near) if joints is None else joints
        acc = constrained_dynamics(self.system, x_o, dx_o, q, dq, actuator_torque(self.system, tau) + self.tau_d(t))
        return acc.ddx_o, q

    def outputs(self, state: PlantState, tau) -> Accelerations:
        """Accelerations, wrenches ``h`` and friction at a state under the commanded torque ``tau`` (+ ``τ_d``)."""
        return constrained_dynamics(
            self.system, state.x_o, state.dx_o, state.q, state.dq,
            actuator_torque(self.system, tau) + self.tau_d(state.t)
        )

    def step(self, state: PlantState, tau, dt: float) -> PlantState:
        """Advance by ``dt`` with the torque ``tau`` held (zero-order hold), RK4."""
        tau = np.asarray(tau, dtype=float)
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
            raise SimulationError(f"t = {t:.4f} s: the state is not finite; the run diverged")
        q, dq = self._joints(t, x, v, q)
        if np.abs(dq).max() > self.max_speed or np.abs(v).max() > self.max_speed:
            raise SimulationError(
                f"t = {t:.4f} s: joint speed {np.abs(dq).max():.3g} exceeds {self.max_speed:g}; the run diverged"
            )
        return PlantState(t, x, v, q, dq)

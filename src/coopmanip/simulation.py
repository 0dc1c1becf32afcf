"""Closed-loop simulation: digital controller, sensors and the exact plant.

The simulator owns all time-varying state: the plant state, the controller's
squeeze integral and the held torque. At each control instant ``t_k = k·dt`` the
sensors read the plant (joint encoders; wrench sensors see the wrench under the
torque held so far), the controller computes ``τ_k``, and the plant integrates the
exact closed-chain dynamics over ``[t_k, t_k + dt)`` with ``τ_k`` held.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from coopmanip.controllers.cooperative import CooperativeController, Measurement
from coopmanip.forces import object_wrenches, split_wrench
from coopmanip.model.system import chain_terms
from coopmanip.plant import Plant, SimulationError

__all__ = ["SensorNoise", "Trajectory", "simulate"]


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of zero-mean Gaussian sensor noise (0: ideal sensors)."""

    q: float = 0.0  # rad, encoders
    dq: float = 0.0  # rad/s, joint-velocity estimate
    h: float = 0.0  # N or N m, wrench sensors

    def read(self, rng: np.random.Generator, q, dq, h) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.q == self.dq == self.h == 0.0:
            return q, dq, h
        return (
            q + self.q * rng.standard_normal(q.shape),
            dq + self.dq * rng.standard_normal(dq.shape),
            h + self.h * rng.standard_normal(h.shape),
        )


@dataclass(frozen=True)
class Trajectory:
    """A run sampled at the control instants (SPEC §4 names and shapes)."""

    t: np.ndarray  # (N,)
    x_o: np.ndarray  # (N, 3)
    x_o_des: np.ndarray
    dx_o: np.ndarray
    dx_o_des: np.ndarray
    q: np.ndarray  # (N, n_q)
    dq: np.ndarray
    tau: np.ndarray  # (N, n_q) commanded, held on [t_k, t_k+1)
    tau_d: np.ndarray  # (N, n_q) disturbance at t_k
    h: np.ndarray  # (N, m, 3) true wrenches under tau_k
    h_oS: np.ndarray  # (N, 3m) true squeeze at the object's COM
    lam: np.ndarray  # (N, k) measured controlled squeeze components seen by the controller

    def arrays(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


def simulate(
    plant: Plant,
    controller: CooperativeController,
    duration: float,
    *,
    sensors: SensorNoise = SensorNoise(),
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Run the closed loop from the task's start at rest for ``duration`` seconds.

    Raises :class:`SimulationError` (naming the time) if the run diverges.
    """
    dt = controller.dt
    steps = int(round(duration / dt))
    if steps < 1:
        raise ValueError(f"duration {duration} s is shorter than one control period {dt} s")
    rng = np.random.default_rng(seed)
    system = plant.system
    x0 = controller.task.reference(0.0)[0]
    state = plant.initial_state(x0)
    integral = controller.initial_integral()
    N = steps + 1
    n_q, m = system.n_q, system.m
    rec = {k: np.zeros((N, 3)) for k in ("x_o", "x_o_des", "dx_o", "dx_o_des")}
    rec.update(q=np.zeros((N, n_q)), dq=np.zeros((N, n_q)), tau=np.zeros((N, n_q)), tau_d=np.zeros((N, n_q)))
    rec.update(h=np.zeros((N, m, 3)), h_oS=np.zeros((N, 3 * m)), lam=np.zeros((N, len(integral))))
    tau_held = np.zeros(n_q)
    for k in range(N):
        t = k * dt
        h_prev = plant.outputs(state, tau_held).h
        q_m, dq_m, h_m = sensors.read(rng, state.q, state.dq, h_prev)
        out = controller.step(Measurement(t, q_m, dq_m, h_m), integral)
        integral = out.integral
        tau_held = out.tau
        acc = plant.outputs(state, tau_held)
        terms = chain_terms(system, state.x_o, state.dx_o, state.q, state.dq)
        x_d, dx_d, _ = controller.task.reference(t)
        rec["x_o"][k], rec["dx_o"][k], rec["x_o_des"][k], rec["dx_o_des"][k] = state.x_o, state.dx_o, x_d, dx_d
        rec["q"][k], rec["dq"][k], rec["tau"][k], rec["tau_d"][k] = state.q, state.dq, tau_held, plant.tau_d(t)
        rec["h"][k] = acc.h
        rec["h_oS"][k] = split_wrench(system, object_wrenches(terms, acc.h))[0]
        rec["lam"][k] = out.lam
        if k < steps:
            state = plant.step(state, tau_held, dt)
        if progress is not None:
            progress(t)
    return Trajectory(t=np.arange(N) * dt, **rec)


__all__ += ["SimulationError"]

"""Closed-loop simulation: digital controller, sensors and the exact plant.

The simulator owns all time-varying state: the plant state, the controller's
squeeze integral and the held torque. At each control instant ``t_k = k·dt`` the
sensors read the plant (joint encoders; wrench sensors see the wrench under the
torque held so far), the controller computes ``τ_k``, and the plant integrates the
exact closed-chain dynamics over ``[t_k, t_k + dt)`` with ``τ_k`` held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from coopmanip.controllers.cooperative import CooperativeController, Measurement
from coopmanip.controllers.faults import ControllerSwitch
from coopmanip.forces import object_wrenches, split_wrench
from coopmanip.model.system import chain_terms, is_analytic_planar
from coopmanip.plant import Plant, SimulationError

__all__ = ["SensorNoise", "Trajectory", "simulate", "SimulationError", "MAX_RECORDING_BYTES", "recording_bytes",
           "control_steps"]


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of zero-mean Gaussian sensor noise (0: ideal sensors)."""

    q: float = 0.0  # rad, encoders
    dq: float = 0.0  # rad/s, joint-velocity estimate
    h: float = 0.0  # N or N m, wrench sensors


@dataclass(frozen=True)
class Trajectory:
    """A run sampled at the control instants (SPEC §4 names and shapes)."""

    t: np.ndarray  # (N,)
    x_o: np.ndarray  # (N, n)
    x_o_des: np.ndarray
    dx_o: np.ndarray
    dx_o_des: np.ndarray
    q: np.ndarray  # (N, n_q)
    dq: np.ndarray
    tau: np.ndarray  # (N, n_q) commanded, held on [t_k, t_k+1)
    tau_applied: np.ndarray  # (N, n_q) delivered by the actuators (tau but at a failed joint, SPEC §7)
    tau_d: np.ndarray  # (N, n_q) disturbance at t_k
    h: np.ndarray  # (N, m, n) true wrenches under tau_k
    h_oS: np.ndarray  # (N, n m) true squeeze at the object's COM
    lam: np.ndarray  # (N, k) measured controlled squeeze components seen by the controller

    def arrays(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


ENGINES = ("compiled", "reference")


def simulate(
    plant: Plant,
    controller: CooperativeController,
    duration: float,
    *,
    sensors: SensorNoise = SensorNoise(),
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    engine: str = "compiled",
    switch: ControllerSwitch | None = None,
) -> Trajectory:
    """Run the closed loop from the task's start at rest for ``duration`` seconds.

    ``engine="compiled"`` (default) runs plant and controller in compiled code
    (:mod:`coopmanip.kernels`); ``"reference"`` runs the numpy modules step by step
    (slow, the readable oracle). Both give the same trajectory to round-off for the
    same seed. Raises :class:`SimulationError` (naming the time) if the run diverges.

    An actuator fault is the plant's (``plant.fault``); ``switch`` is the controller's response
    to it (SPEC §7: from the switch instant the ``switch.after`` law acts, the squeeze
    integral carried over). Without ``switch`` the controller never changes.
    """
    dt = controller.dt
    system = plant.system
    steps = control_steps(duration, dt, n=system.n, n_q=system.n_q, m=system.m)
    if engine == "compiled":
        if not (is_analytic_planar(plant.system) and is_analytic_planar(controller.system)):
            raise ValueError(
                "engine='compiled': the compiled kernels model planar analytic arms (coopmanip.model.arm.Arm) "
                "only; use engine='reference' for URDF arms or spatial systems"
            )
        return _simulate_compiled(plant, controller, steps, sensors, seed, progress, switch)
    if engine != "reference":
        raise ValueError(f"engine: {engine!r} is not one of {ENGINES}")
    return _simulate_reference(plant, controller, steps, sensors, seed, progress, switch)


#: The most memory (bytes) the arrays a run records may take: a run that needs more is refused before it starts
#: (:func:`control_steps`). 1 GiB: ≈ 1.7 million control steps of the planar pair (28 min at 1 ms), ≈ 0.85
#: million of two six-joint arms.
MAX_RECORDING_BYTES = 2**30


def recording_bytes(steps: int, *, n: int, n_q: int, m: int) -> int:
    """Bytes of what a run of ``steps`` control steps holds per sample instant: the trajectory of SPEC §4
    (t, x_o, x_o_des, dx_o, dx_o_des, q, dq, tau, tau_d, h, h_oS), the squeeze integral, the reference and
    the sensor-noise table, float64."""
    per_instant = 1 + 6 * n + 7 * n_q + 3 * m * n
    return 8 * (int(steps) + 1) * per_instant


def control_steps(duration: float, dt: float, *, n: int, n_q: int, m: int) -> int:
    """The number of control steps of a run of ``duration`` s at ``dt``; :class:`SimulationError` naming the
    duration if it is not finite, shorter than one period, or would need more than
    :data:`MAX_RECORDING_BYTES` (a memory error later, after minutes of work)."""
    if not (math.isfinite(duration) and math.isfinite(dt) and dt > 0):
        raise SimulationError(f"duration: {duration!r} s at dt = {dt!r} s; both must be finite and positive")
    steps = duration / dt  # may overflow to inf for a dt near zero: then beyond the memory limit below
    if math.isfinite(steps) and round(steps) < 1:
        raise SimulationError(f"duration: {duration:g} s is shorter than one control period {dt:g} s")
    need = recording_bytes(min(steps, 2**62), n=n, n_q=n_q, m=m)
    if need > MAX_RECORDING_BYTES:
        longest = (MAX_RECORDING_BYTES // recording_bytes(0, n=n, n_q=n_q, m=m) - 1) * dt
        raise SimulationError(
            f"duration: {duration:g} s at dt = {dt:g} s is {steps:.3g} control steps, whose recorded arrays need "
            f"{need / 2**30:.3g} GiB, beyond the {MAX_RECORDING_BYTES / 2**30:g} GiB limit; at this dt run at most "
            f"{longest:.4g} s, or use a longer dt"
        )
    return int(round(steps))


def sensor_noise_arrays(sensors: SensorNoise, seed: int, steps: int, n_q: int):
    """The seeded noise both engines add to the sensors (q, dq, h), each (steps+1, n_q).

    Counter-based (Philox4x32-10, :func:`coopmanip.kernels.lanes.normal_pair`): the value at
    a control step depends only on the seed, the step and the channel.
    """
    from coopmanip.kernels.loop import noise_table

    Z = noise_table(int(seed), int(steps), int(n_q))
    return sensors.q * Z[:, :n_q], sensors.dq * Z[:, n_q: 2 * n_q], sensors.h * Z[:, 2 * n_q:]


def _simulate_compiled(plant, controller, steps, sensors, seed, progress, switch) -> Trajectory:
    from coopmanip.kernels.layout import STATUS_TEXT, IndexArrays, Recording
    from coopmanip.kernels.loop import run_lanes
    from coopmanip.controllers.faults import pack_recovery
    from coopmanip.kernels.pack import make_horizon, pack_disturbances, pack_fault_lanes, pack_sensors, pack_systems

    system, dt = plant.system, controller.dt
    n_q, m, N = system.n_q, system.m, steps + 1
    ctrl = controller.pack()
    x0 = np.asarray(controller.task.reference(0.0)[0], float)
    horizon = make_horizon(dt=dt, steps=steps, r_steps=steps, substeps=plant.substeps, max_speed=plant.max_speed,
                           rho_bound=np.ones(3), rate_bound=np.ones(3), x0=x0, q0=plant.initial_state(x0).q)
    nc = len(controller.controlled)
    rec = Recording(*(np.zeros((N, 3, 1)) for _ in range(2)), *(np.zeros((N, n_q, 1)) for _ in range(7)),
                    np.zeros((N, max(nc, 1, len(switch.after.controlled) if switch else 0), 1)))
    out = IndexArrays(*(np.zeros(1) for _ in range(3)), np.zeros((3, 1)), np.zeros((3, 1)), np.zeros(1),
                      np.zeros(1, np.int64), np.zeros(1, np.int64))
    faults = pack_fault_lanes([plant.fault], [np.inf if switch is None else switch.time], dt)
    recovery = pack_recovery(controller, switch)
    run_lanes(pack_systems([system]), pack_systems([controller.system]), ctrl,
              pack_disturbances([plant.disturbance], n_q), True,
              pack_sensors([[sensors.q, sensors.dq, sensors.h]], [seed]), horizon, 1, out, rec, faults, recovery)
    status, k = int(out.status[0]), int(out.fail_step[0])
    if status != 0:
        raise SimulationError(f"t = {k * dt:.4f} s: {STATUS_TEXT.get(status, 'unknown failure')}; the run diverged")
    if progress is not None:
        progress(steps * dt)
    t = np.arange(N) * dt
    x_d, dx_d, _ = controller.task.reference(t)
    arrays = {name: a[..., 0] for name, a in rec._asdict().items()}
    arrays["h"] = arrays["h"].reshape(N, m, 3)
    arrays["lam"] = arrays["lam"][:, :_lam_columns(controller, switch)]
    return Trajectory(t=t, x_o_des=x_d, dx_o_des=dx_d, **arrays)


def _lam_columns(controller: CooperativeController, switch: ControllerSwitch | None) -> int:
    """Columns of the recorded ``lam``: the controlled squeeze components of the law in force (after a
    switch, ``after``'s in its first columns; the widest of the two)."""
    return max(len(controller.controlled), len(switch.after.controlled) if switch is not None else 0)


def _simulate_reference(plant, controller, steps, sensors, seed, progress, switch) -> Trajectory:
    dt = controller.dt
    system = plant.system
    x0 = controller.task.reference(0.0)[0]
    state = plant.initial_state(x0)
    integral = controller.initial_integral()
    N = steps + 1
    n_q, m, n = system.n_q, system.m, system.n
    rec = {k: np.zeros((N, n)) for k in ("x_o", "x_o_des", "dx_o", "dx_o_des")}
    rec.update(q=np.zeros((N, n_q)), dq=np.zeros((N, n_q)), tau=np.zeros((N, n_q)), tau_d=np.zeros((N, n_q)))
    rec.update(tau_applied=np.zeros((N, n_q)), h=np.zeros((N, m, n)), h_oS=np.zeros((N, n * m)),
               lam=np.zeros((N, _lam_columns(controller, switch))))
    tau_held = np.zeros(n_q)  # what the actuators deliver over [t_k, t_k+1)
    law, k_switch = controller, (switch.step(dt) if switch is not None else -1)
    nz_q, nz_dq, nz_h = sensor_noise_arrays(sensors, seed, steps, n_q)
    for k in range(N):
        t = k * dt
        h_prev = plant.outputs(state, tau_held).h
        q_m, dq_m, h_m = state.q + nz_q[k], state.dq + nz_dq[k], h_prev + nz_h[k].reshape(m, n)
        if k == k_switch:  # the fault detected: the underactuated law, the squeeze integral carried over
            law, integral = switch.after, switch.carry(controller, integral)
        out = law.step(Measurement(t, q_m, dq_m, h_m), integral)
        integral = out.integral
        tau_held = plant.applied_torque(out.tau, k, dt)
        acc = plant.outputs(state, tau_held)
        terms = chain_terms(system, state.x_o, state.dx_o, state.q, state.dq)
        x_d, dx_d, _ = controller.task.reference(t)
        rec["x_o"][k], rec["dx_o"][k], rec["x_o_des"][k], rec["dx_o_des"][k] = state.x_o, state.dx_o, x_d, dx_d
        rec["q"][k], rec["dq"][k], rec["tau"][k], rec["tau_d"][k] = state.q, state.dq, out.tau, plant.tau_d(t)
        rec["tau_applied"][k] = tau_held
        rec["h"][k] = acc.h
        rec["h_oS"][k] = split_wrench(system, object_wrenches(terms, acc.h))[0]
        rec["lam"][k, : out.lam.size] = out.lam
        if k < steps:
            state = plant.step(state, tau_held, dt)
        if progress is not None:
            progress(t)
    return Trajectory(t=np.arange(N) * dt, **rec)


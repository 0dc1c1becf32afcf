"""Closed-loop simulation: digital controller, sensors and the exact plant.

The simulator owns all time-varying state: the plant state, the controller's
squeeze integral, the held torque and the sensors' filter states. At each control
instant ``t_k = k·dt`` the sensors read the plant (joint encoders; wrench sensors see
the wrench under the torque held so far), the controller computes ``τ_k``, and the
plant integrates the exact closed-chain dynamics over ``[t_k, t_k + dt)`` with ``τ_k``
held.

**Sensors** (:class:`SensorModel`, :class:`SensorNoise`; ideal by default). Encoders of
``encoder_counts`` counts per revolution give ``q_m = round(q / Δ) Δ``, ``Δ = 2π / counts``
(:func:`quantize`, error at most half a count). Joint velocities come from the velocity
sensor (the true ``q̇``) or, with ``velocity_cutoff`` f_v, from filtered finite differences
of the encoder angles: ``u_k = (q_m,k − q_m,k−1) / dt`` (0 at the first instant) through
the first-order low-pass ``y_k = y_{k−1} + α (u_k − y_{k−1})``, ``α = 1 − exp(−2π f dt)``
(the pole of ``1 / (1 + s / 2πf)`` mapped exactly, DC gain 1; :func:`low_pass_alpha`,
transfer functions :func:`low_pass_response`, :func:`velocity_response`). The wrench
sensors' low-pass (``wrench_cutoff``) is the same filter started at the first sample.
Gaussian noise (:class:`SensorNoise`) is added to the quantised angle, to the velocity
estimate and to the wrench before its filter. Both engines run this arithmetic
(:func:`measure`; the compiled loop's :func:`coopmanip.kernels.loop._measure`).

Each run records, beside the plant's signals, what the laboratory measures: the object
state the controller estimates from the encoders (``x_o_meas``, ``dx_o_meas``) and the
squeeze part of the measured wrenches at that pose (``h_oS_meas``), from which
:func:`measured_arrays` gives the indexes "as a laboratory must" compute them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from coopmanip.controllers.cooperative import CooperativeController, Measurement
from coopmanip.controllers.faults import ControllerSwitch
from coopmanip.forces import split_wrench
from coopmanip.model.system import is_analytic_planar
from coopmanip.plant import Plant, SimulationError, task_poses

__all__ = ["SensorNoise", "SensorModel", "SensorState", "Trajectory", "simulate", "SimulationError", "quantize",
           "low_pass_alpha", "low_pass_response", "velocity_response", "measure", "measured_arrays",
           "MAX_RECORDING_BYTES", "recording_bytes", "control_steps"]


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of zero-mean Gaussian sensor noise (0: ideal sensors)."""

    q: float = 0.0  # rad, encoders
    dq: float = 0.0  # rad/s, joint-velocity estimate
    h: float = 0.0  # N or N m, wrench sensors


@dataclass(frozen=True)
class SensorModel:
    """Encoder resolution and sensor filters (module docstring); the defaults are ideal sensors."""

    encoder_counts: int = 0  # counts per revolution; 0: the exact angle
    velocity_cutoff: float | None = None  # Hz: q̇ by filtered finite differences; None: the velocity sensor
    wrench_cutoff: float | None = None  # Hz: low-pass on the wrench sensors; None: unfiltered

    def __post_init__(self) -> None:
        if int(self.encoder_counts) != self.encoder_counts or self.encoder_counts < 0:
            raise ValueError(f"sensors.encoder_counts: must be an integer ≥ 0, got {self.encoder_counts}")
        for name in ("velocity_cutoff", "wrench_cutoff"):
            f = getattr(self, name)
            if f is not None and not (f > 0 and np.isfinite(f)):
                raise ValueError(f"sensors.{name}: must be a frequency > 0 (Hz), got {f}")

    @property
    def encoder_step(self) -> float:
        """Δ = 2π / counts (rad), 0 for the exact angle."""
        return 2 * np.pi / self.encoder_counts if self.encoder_counts else 0.0

    def coefficients(self, dt: float) -> tuple[float, float, float]:
        """``(Δ, α_v, α_h)`` at sampling period ``dt``; a filter that is off has α = 0."""
        a = lambda f: 0.0 if f is None else low_pass_alpha(f, dt)  # noqa: E731
        return self.encoder_step, a(self.velocity_cutoff), a(self.wrench_cutoff)


def quantize(q, step: float):
    """The encoder reading of angle ``q``: ``round(q / Δ) Δ`` (halves up), ``q`` itself for ``Δ = 0``.

    >>> float(quantize(0.0104, 0.001)), float(quantize(-0.0105, 0.001))
    (0.01, -0.01)
    """
    q = np.asarray(q, dtype=float)
    return np.floor(q / step + 0.5) * step if step > 0 else q


def low_pass_alpha(cutoff: float, dt: float) -> float:
    """``α = 1 − exp(−2π f_c dt)``: the discrete first-order low-pass ``y_k = y_{k−1} + α (u_k − y_{k−1})``
    whose pole is that of ``1 / (1 + s / (2π f_c))`` sampled every ``dt`` (DC gain 1)."""
    return float(-np.expm1(-2 * np.pi * cutoff * dt))


def low_pass_response(alpha: float, f, dt: float):
    """Frequency response of the low-pass at ``f`` (Hz): ``α / (1 − (1 − α) z⁻¹)``, ``z = e^{j2πf dt}``."""
    zi = np.exp(-2j * np.pi * np.asarray(f, dtype=float) * dt)
    return alpha / (1 - (1 - alpha) * zi)


def velocity_response(alpha: float, f, dt: float):
    """Response of the velocity estimate to the angle at ``f`` (Hz): ``(1 − z⁻¹)/dt · α/(1 − (1 − α) z⁻¹)``;
    divided by ``j2πf`` it tends to 1 as ``f → 0`` (an exact differentiator at low frequency)."""
    zi = np.exp(-2j * np.pi * np.asarray(f, dtype=float) * dt)
    return (1 - zi) / dt * low_pass_response(alpha, f, dt)


@dataclass(frozen=True)
class SensorState:
    """The sensors' filter states between two instants (held by the simulator)."""

    q_prev: np.ndarray  # measured angle of the previous instant
    dq_f: np.ndarray  # velocity filter
    h_f: np.ndarray  # wrench filter


def measure(coefficients, state: SensorState | None, dt: float, q, dq, h, noise=(0.0, 0.0, 0.0)):
    """One instant of the sensors (module docstring): ``(q_m, q̇_m, h_m, next state)``.

    ``coefficients`` = :meth:`SensorModel.coefficients`; ``state`` ``None`` at the first instant;
    ``noise`` the Gaussian terms added to the angle, the velocity and the wrench (scalars or arrays).
    """
    step, av, ah = coefficients
    nz_q, nz_dq, nz_h = noise
    q_m = quantize(q, step) + nz_q
    first = state is None
    u = np.zeros_like(q_m) if first else (q_m - state.q_prev) / dt
    y_v = np.zeros_like(q_m) if first else state.dq_f + av * (u - state.dq_f)
    dq_m = (y_v if av > 0 else np.asarray(dq, float)) + nz_dq
    h_raw = np.asarray(h, float) + nz_h
    y_h = h_raw if first else state.h_f + ah * (h_raw - state.h_f)
    return q_m, dq_m, (y_h if ah > 0 else h_raw), SensorState(q_m, y_v, y_h)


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
    x_o_meas: np.ndarray | None = None  # (N, n) object state estimated from the encoders
    dx_o_meas: np.ndarray | None = None
    h_oS_meas: np.ndarray | None = None  # (N, n m) squeeze part of the measured wrenches at that pose

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: v for k, v in self.__dict__.items() if v is not None}


def measured_arrays(arrays) -> dict[str, np.ndarray]:
    """The arrays a laboratory computes its indexes from: ``x_o``, ``dx_o`` and ``h_oS`` replaced by
    the measured ones (encoder estimate, measured wrenches); the commanded ``tau`` as recorded."""
    missing = [k for k in ("x_o_meas", "dx_o_meas", "h_oS_meas") if k not in arrays]
    if missing:
        raise ValueError(f"trajectory: no measured signals ({', '.join(missing)}) to compute the indexes from")
    out = dict(arrays)
    out.update(x_o=arrays["x_o_meas"], dx_o=arrays["dx_o_meas"], h_oS=arrays["h_oS_meas"])
    return out


ENGINES = ("compiled", "reference")


def compiled_engine_refusal(plant_system, controller, *, disturbance=None, switch=None) -> str | None:
    """Why the compiled kernels cannot run this closed loop, or ``None`` when they can.

    The one rule every caller uses (:func:`simulate`, the scenario build, campaigns). Two compiled loops
    exist: the lane kernels (:mod:`coopmanip.kernels`) for planar analytic arms
    (:class:`coopmanip.model.arm.Arm`) tracking a straight line with quintic timing
    (:class:`coopmanip.task.QuinticTask`), and :func:`coopmanip.controllers.spatial_loop.closed_loop` for a
    spatial object held by six-joint URDF arms (any task: its reference is tabulated), the computed-torque,
    game-theory and quasi-LPV laws and a windowed-sine disturbance. Anything else runs on the reference
    engine. ``disturbance`` and ``switch`` (the plant's and the fault response, where known) are checked too.
    """
    from coopmanip.plant import WindowedSineDisturbance
    from coopmanip.task import QuinticTask

    if disturbance is not None and not isinstance(disturbance, WindowedSineDisturbance):
        return "the compiled kernels model a windowed-sine disturbance (WindowedSineDisturbance) only"
    if not (is_analytic_planar(plant_system) and is_analytic_planar(controller.system)):
        from coopmanip.model.spatial_chain import has_spatial_chain  # (spatial modules for spatial systems only)

        if not (has_spatial_chain(plant_system) and has_spatial_chain(controller.system)):
            return ("the compiled kernels model planar analytic arms (coopmanip.model.arm.Arm) and spatial objects "
                    "held by six-joint URDF arms only")
        from coopmanip.controllers.spatial_loop import loop_law_refusal

        for law in (controller,) + (() if switch is None else (switch.after,)):
            refusal = loop_law_refusal(law)
            if refusal is not None:
                return refusal
        return None
    if not isinstance(controller.task, QuinticTask):
        return (f"the compiled kernels track a straight line with quintic timing (QuinticTask) only, "
                f"not a {type(controller.task).__name__}")
    return None


def choose_engine(plant_system, controller, *, disturbance=None, switch=None) -> str:
    """``"compiled"`` where the kernels model the closed loop (:func:`compiled_engine_refusal`), else
    ``"reference"``."""
    refusal = compiled_engine_refusal(plant_system, controller, disturbance=disturbance, switch=switch)
    return "reference" if refusal else "compiled"


def simulate(
    plant: Plant,
    controller: CooperativeController,
    duration: float,
    *,
    sensors: SensorNoise = SensorNoise(),
    sensor_model: SensorModel = SensorModel(),
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    engine: str | None = None,
    switch: ControllerSwitch | None = None,
) -> Trajectory:
    """Run the closed loop from the task's start at rest for ``duration`` seconds.

    ``engine=None`` (default) picks the engine by :func:`choose_engine`. ``"compiled"`` runs plant
    and controller in compiled code (:mod:`coopmanip.kernels`: planar analytic arms on a
    straight-line task; :mod:`coopmanip.controllers.spatial_loop`: a spatial object held by six-joint URDF
    arms, any task; anything else is refused, naming why); ``"reference"`` runs the plant and
    the controller step by step: the numpy modules (slow, the readable oracle), or, for a
    spatial object held by URDF arms, the same equations through Pinocchio and the
    compiled chain algebra of :mod:`coopmanip.model.spatial_chain` (tested against the
    numpy modules). Both engines give the same trajectory to round-off for the same seed.
    ``sensors`` is the noise, ``sensor_model`` the encoder resolution and filters (module
    docstring). A plant with ``substeps="auto"`` takes the substeps
    :func:`coopmanip.plant.choose_plant_step` decides along the task (both engines alike). Raises :class:`SimulationError` (naming the time) if the run diverges.

    An actuator fault is the plant's (``plant.fault``); ``switch`` is the controller's response
    to it (SPEC §7: from the switch instant the ``switch.after`` law acts, the squeeze
    integral carried over). Without ``switch`` the controller never changes.
    """
    dt = controller.dt
    system = plant.system
    steps = control_steps(duration, dt, n=system.n, n_q=system.n_q, m=system.m)
    if plant.substeps == "auto":  # the plant's step decided once, along the task (coopmanip.plant.choose_plant_step)
        plant, _ = plant.resolved(dt, task_poses(controller.task, duration))
    if engine is None:
        engine = choose_engine(system, controller, disturbance=plant.disturbance, switch=switch)
    if engine == "compiled":
        refusal = compiled_engine_refusal(system, controller, disturbance=plant.disturbance, switch=switch)
        if refusal is not None:
            raise ValueError(f"engine='compiled': {refusal}; use engine='reference' (or leave engine out)")
        if not is_analytic_planar(system):
            return _simulate_spatial_compiled(plant, controller, steps, sensors, sensor_model, seed, progress, switch)
        return _simulate_compiled(plant, controller, steps, sensors, sensor_model, seed, progress, switch)
    if engine != "reference":
        raise ValueError(f"engine: {engine!r} is not one of {ENGINES}")
    return _simulate_reference(plant, controller, steps, sensors, sensor_model, seed, progress, switch)


#: The most memory (bytes) the arrays a run records may take: a run that needs more is refused before it starts
#: (:func:`control_steps`). 1 GiB: ≈ 1.7 million control steps of the planar pair (28 min at 1 ms), ≈ 0.85
#: million of two six-joint arms.
MAX_RECORDING_BYTES = 2**30


def recording_bytes(steps: int, *, n: int, n_q: int, m: int) -> int:
    """Bytes of what a run of ``steps`` control steps holds per sample instant: the trajectory of SPEC §4
    (t, x_o, x_o_des, dx_o, dx_o_des, q, dq, tau, tau_applied, tau_d, h, h_oS), the measured object state
    and squeeze, the squeeze integral, the reference and the sensor-noise table, float64."""
    per_instant = 1 + 9 * n + 8 * n_q + 4 * m * n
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


def sensor_noise_arrays(sensors: SensorNoise, seed: int, steps: int, n_q: int, n_h: int | None = None):
    """The seeded noise both engines add to the sensors (q, dq, h): (steps+1, n_q) each for q and q̇,
    (steps+1, n_h) for the wrenches (``n_h = n m ≤ n_q``, default ``n_q``: non-redundant arms).

    Counter-based (Philox4x32-10, :func:`coopmanip.kernels.lanes.normal_pair`): the value at
    a control step depends only on the seed, the step and the channel (the wrenches' channels are the
    first ``n_h`` of their block of ``n_q``).
    """
    n_h = int(n_q if n_h is None else n_h)
    if not (sensors.q or sensors.dq or sensors.h):  # ideal sensors: no kernel to load (or compile)
        zero = np.zeros((int(steps) + 1, int(n_q)))
        return zero, zero, zero[:, :n_h]
    from coopmanip.kernels.loop import noise_table

    Z = noise_table(int(seed), int(steps), int(n_q))
    return sensors.q * Z[:, :n_q], sensors.dq * Z[:, n_q: 2 * n_q], sensors.h * Z[:, 2 * n_q: 2 * n_q + n_h]


def _simulate_compiled(plant, controller, steps, sensors, sensor_model, seed, progress, switch) -> Trajectory:
    from coopmanip.controllers.faults import pack_recovery
    from coopmanip.kernels.layout import STATUS_TEXT, IndexArrays, Recording
    from coopmanip.kernels.loop import run_lanes
    from coopmanip.kernels.pack import make_horizon, pack_disturbances, pack_fault_lanes, pack_sensors, pack_systems

    system, dt = plant.system, controller.dt
    n_q, m, N = system.n_q, system.m, steps + 1
    ctrl = controller.pack()
    x0 = np.asarray(controller.task.reference(0.0)[0], float)
    horizon = make_horizon(dt=dt, steps=steps, r_steps=steps, substeps=plant.substeps, max_speed=plant.max_speed,
                           rho_bound=np.ones(3), rate_bound=np.ones(3), x0=x0, q0=plant.initial_state(x0).q)
    nc = len(controller.controlled)
    rec = Recording(*(np.zeros((N, 3, 1)) for _ in range(2)), *(np.zeros((N, n_q, 1)) for _ in range(7)),
                    np.zeros((N, max(nc, 1, len(switch.after.controlled) if switch else 0), 1)),
                    np.zeros((N, 3, 1)), np.zeros((N, 3, 1)), np.zeros((N, n_q, 1)))
    out = IndexArrays(*(np.zeros(1) for _ in range(3)), np.zeros((3, 1)), np.zeros((3, 1)), np.zeros(1),
                      np.zeros(1, np.int64), np.zeros(1, np.int64))
    faults = pack_fault_lanes([plant.fault], [np.inf if switch is None else switch.time], dt)
    recovery = pack_recovery(controller, switch)
    run_lanes(pack_systems([system]), pack_systems([controller.system]), ctrl,
              pack_disturbances([plant.disturbance], n_q), True,
              pack_sensors([[sensors.q, sensors.dq, sensors.h]], [seed], sensor_model.coefficients(dt)), horizon, 1,
              out, rec, faults, recovery)
    status, k = int(out.status[0]), int(out.fail_step[0])
    if status != 0:
        raise SimulationError(f"t = {k * dt:.4f} s: {STATUS_TEXT.get(status, 'unknown failure')}; the run diverged",
                              status=status, time=k * dt)
    if progress is not None:
        progress(steps * dt)
    t = np.arange(N) * dt
    x_d, dx_d, _ = controller.task.reference(t)
    arrays = {name: a[..., 0] for name, a in rec._asdict().items()}
    arrays["h"] = arrays["h"].reshape(N, m, 3)
    arrays["lam"] = arrays["lam"][:, :_lam_columns(controller, switch)]
    meas = {"x_o_meas": arrays.pop("x_m"), "dx_o_meas": arrays.pop("dx_m"), "h_oS_meas": arrays.pop("h_oS_m")}
    return Trajectory(t=t, x_o_des=x_d, dx_o_des=dx_d, **arrays, **meas)


def _simulate_spatial_compiled(plant, controller, steps, sensors, sensor_model, seed, progress, switch) -> Trajectory:
    """:func:`simulate` of a spatial system of URDF arms in one compiled call
    (:func:`coopmanip.controllers.spatial_loop.closed_loop`); a stop is worded by the reference engine's own
    step at the recorded state (the same equations), else by its status."""
    from coopmanip.controllers.spatial_loop import (
        STOP_OK,
        LoopRun,
        loop_law,
        loop_recording,
        loop_work,
        run_closed_loop,
    )
    from coopmanip.model.chain_step import plant_model, plant_work
    from coopmanip.plant import NEVER, deadzones, effort_limits, first_control_step

    system, dt = plant.system, controller.dt
    m, n_q, N = system.m, system.n_q, steps + 1
    first = loop_law(controller)
    second = first if switch is None else loop_law(switch.after)
    t_grid = np.arange(N) * dt
    x_d, dx_d, ddx_d = (np.ascontiguousarray(a, dtype=float) for a in controller.task.reference(t_grid))
    nz_q, nz_dq, nz_h = (np.ascontiguousarray(a, dtype=float) for a in sensor_noise_arrays(sensors, seed, steps, n_q))
    step_q, alpha_v, alpha_h = sensor_model.coefficients(dt)
    dist, center, width = np.zeros((4, n_q)), 0.0, 1.0
    if plant.disturbance is not None:
        d = plant.disturbance
        dist[0], dist[1], dist[2], dist[3] = d.amplitude, d.frequency, d.phase, 1.0
        center, width = float(d.center), float(d.width)
    deadzone = np.array(deadzones(system))  # writable copies: the kernel's arrays are of one (writable) type
    limit = np.array(effort_limits(system)) if plant.saturate else np.full(n_q, np.inf)
    fault = plant.fault
    carry = np.zeros(0, np.int64)
    if switch is not None:
        from coopmanip.controllers.faults import carry_map

        carry = carry_map(controller, switch.after)
    x0 = np.ascontiguousarray(x_d[0])
    start = plant.initial_state(x0)
    run = LoopRun(
        steps=int(steps), substeps=int(plant.substeps), max_speed=float(plant.max_speed), x_d=x_d, dx_d=dx_d,
        ddx_d=ddx_d, noise_q=nz_q, noise_dq=nz_dq, noise_h=nz_h, encoder_step=float(step_q), alpha_v=float(alpha_v),
        alpha_h=float(alpha_h), dist=dist, dist_center=center, dist_width=width,
        limit=np.ascontiguousarray(limit, dtype=float), deadzone=np.ascontiguousarray(deadzone, dtype=float),
        fault_joint=-1 if fault is None else int(fault.joint),
        fault_step=NEVER if fault is None else first_control_step(fault.time, dt),
        switch_step=NEVER if switch is None else switch.step(dt), carry=carry, x0=x0,
        q0=np.ascontiguousarray(start.q, dtype=float), dq0=np.ascontiguousarray(start.dq, dtype=float))
    lam_columns = _lam_columns(controller, switch)
    rec = loop_recording(steps, m, lam_columns)
    w = loop_work(m, max(len(controller.controlled), len(switch.after.controlled) if switch else 0))
    stop, pw = np.zeros(3, np.int64), plant_work(m)
    run_closed_loop(plant_model(system), pw, plant_model(controller.system), plant_work(m), first, second, w, run, rec,
                    stop)
    status, k = int(stop[0]), int(stop[1])
    if status != STOP_OK:
        _word_stop(plant, controller, switch, rec, w, pw, stop, (x_d[k], dx_d[k], ddx_d[k]))
    if progress is not None:
        progress(steps * dt)
    arrays = rec._asdict()
    return Trajectory(t=t_grid, x_o_des=x_d, dx_o_des=dx_d, **arrays)


def _word_stop(plant, controller, switch, rec, w, pw, stop, reference) -> None:
    """Raise the error the reference engine raises where the compiled spatial loop stopped: its own step at the
    recorded state (the controller's from the last measurement, or the plant's period), else the status."""
    from coopmanip.controllers.spatial_loop import STOP_CONTROLLER, STOP_PARTITION, STOP_SPEED
    from coopmanip.plant import STATUS_NONFINITE, PlantState, check_speed

    status, k, period = (int(v) for v in stop)
    dt = controller.dt
    t = float(w.clock[0])  # the plant's time (the sum of its substeps)
    if status in (STOP_CONTROLLER, STOP_PARTITION):
        law = switch.after if switch is not None and k >= switch.step(dt) else controller
        m = controller.system.m
        law.step(Measurement(t, w.q_m.copy(), w.dq_m.copy(), w.h_m.reshape(m, -1).copy()),
                 w.integral[:len(law.controlled)].copy(), reference=reference)
        raise SimulationError(f"t = {t:.4f} s: the controller's model failed (a singular matrix or an unreachable "
                              f"pose); the run diverged", status=STATUS_NONFINITE, time=t)
    if status == STOP_SPEED:  # past the limit, or not a number
        check_speed(t, pw.dq, pw.rk[1], plant.max_speed)
        raise SimulationError(f"t = {t:.4f} s: the state is not finite; the run diverged", status=STATUS_NONFINITE,
                              time=t)
    if period < 0:  # the wrenches at a state the last period reached
        raise SimulationError(f"t = {t:.4f} s: the plant's constrained dynamics are singular (or the object's pitch "
                              f"passed its margin); the run diverged", status=STATUS_NONFINITE, time=t)
    state = PlantState(t, rec.x_o[k].copy(), rec.dx_o[k].copy(), rec.q[k].copy(), rec.dq[k].copy())
    plant._step_spatial_reference(state, plant._delivered(rec.tau_applied[k]), dt)
    raise SimulationError(f"t = {t:.4f} s: the plant's step failed (status {period}); the run diverged",
                          status=STATUS_NONFINITE, time=t)


def _lam_columns(controller: CooperativeController, switch: ControllerSwitch | None) -> int:
    """Columns of the recorded ``lam``: the controlled squeeze components of the law in force (after a
    switch, ``after``'s in its first columns; the widest of the two)."""
    return max(len(controller.controlled), len(switch.after.controlled) if switch is not None else 0)


def _simulate_reference(plant, controller, steps, sensors, sensor_model, seed, progress, switch) -> Trajectory:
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
    rec.update(x_o_meas=np.zeros((N, n)), dx_o_meas=np.zeros((N, n)), h_oS_meas=np.zeros((N, n * m)))
    tau_held = np.zeros(n_q)  # what the actuators deliver over [t_k, t_k+1)
    law, k_switch = controller, (switch.step(dt) if switch is not None else -1)
    nz_q, nz_dq, nz_h = sensor_noise_arrays(sensors, seed, steps, n_q, m * n)
    coefficients, sensor_state = sensor_model.coefficients(dt), None
    t_grid = np.arange(N) * dt
    x_d, dx_d, ddx_d = controller.task.reference(t_grid)  # the task at every control instant, at once
    for k in range(N):
        t = k * dt
        h_prev = plant.outputs(state, tau_held).h
        q_m, dq_m, h_m, sensor_state = measure(coefficients, sensor_state, dt, state.q, state.dq, h_prev.reshape(-1),
                                               (nz_q[k], nz_dq[k], nz_h[k]))
        h_m = h_m.reshape(m, n)
        if k == k_switch:  # the fault detected: the underactuated law, the squeeze integral carried over
            law, integral = switch.after, switch.carry(controller, integral)
        out = law.step(Measurement(t, q_m, dq_m, h_m), integral, reference=(x_d[k], dx_d[k], ddx_d[k]))
        integral = out.integral
        tau_held = plant.applied_torque(out.tau, k, dt)
        acc = plant.outputs(state, tau_held)
        rec["x_o"][k], rec["dx_o"][k] = state.x_o, state.dx_o
        rec["q"][k], rec["dq"][k], rec["tau"][k], rec["tau_d"][k] = state.q, state.dq, out.tau, plant.tau_d(t)
        rec["tau_applied"][k] = tau_held
        rec["h"][k] = acc.h
        rec["h_oS"][k] = split_wrench(system, plant.object_wrenches(state, acc.h))[0]
        rec["lam"][k, : out.lam.size] = out.lam
        rec["x_o_meas"][k], rec["dx_o_meas"][k] = out.x_o, out.dx_o
        rec["h_oS_meas"][k] = split_wrench(law.system, law.object_wrenches(out.x_o, q_m, h_m))[0]
        if k < steps:
            state = plant.step(state, tau_held, dt)
        if progress is not None:
            progress(t)
    rec["x_o_des"][:], rec["dx_o_des"][:] = x_d, dx_d
    return Trajectory(t=t_grid, **rec)


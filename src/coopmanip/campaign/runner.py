"""Robustness campaigns: many perturbed plants under one controller, in chunks, on Dask.

A campaign draws ``samples`` true plants from an uncertainty model
(:mod:`coopmanip.campaign.uncertainty`), runs the closed loop of each with the
compiled closed loop in blocks of lanes (:func:`coopmanip.kernels.loop.run_blocks`), and keeps the
indexes of paper §6 per sample. Samples are cut into chunks of ``chunk_size``; each
chunk is one task (draw its rows, pack, run, return a table), and its table is
written to disk as soon as it arrives, so memory does not grow with the campaign.

Output folder (a public format; plain data, never pickle):

``campaign.json``
    the manifest: format, name, seed, samples, chunk size, the uncertainty model, a
    fingerprint of the packed plant and controller, the horizon, the resolved scenario
    (when built from one) and software versions.
``chunks/chunk-NNNNNN.parquet``
    one file per finished chunk (samples ``NNNNNN·chunk_size …``), written atomically.
``results.parquet``
    one row per sample, sorted by ``sample``: ``sample``, ``noise_seed``, the drawn
    parameters (:func:`coopmanip.campaign.uncertainty.columns`), the sensor σ used
    (``sensor_q``, ``sensor_dq``, ``sensor_h``), ``status`` (0 finished, 1 a grasp out
    of reach or a singular arm, 2 non-finite state, 3 a joint speed beyond the
    divergence limit), ``fail_time`` (s, NaN if finished), and the indexes over
    ``[0, t_r]`` (NaN where the run diverged): ``L2_x``, ``E_tau``, ``E_h_oS``,
    ``final_error`` (‖x_o − x_o^d‖ at the end, m and rad mixed), ``rho_ratio_{x,y,phi}``
    (max |ρ_i| / P's half-width), ``rate_ratio_{x,y,phi}`` (max |ρ̇_i| / ν_i), their
    maxima ``rho_ratio_max``, ``rate_ratio_max`` and ``lpv_valid`` (both ≤ 1).
``summary.json``, ``summary.md``, ``figures/*.png``
    see :mod:`coopmanip.campaign.report`.

**Resume.** Re-running a campaign into the same folder with the same manifest skips
every chunk whose file is complete (it is never recomputed, never lost); a folder
holding a different campaign is refused. **Determinism.** Sample ``i`` depends only on
``(seed, i)``: results do not depend on the chunk size, the number of workers or the
order chunks finish in.

**Two paths.** Planar analytic arms on a straight-line task run on the batched compiled
kernel above (in blocks of lanes); every other system (arms from URDF, spatial systems, waypoint paths) runs
one sample at a time (:mod:`coopmanip.campaign.spatial`, :func:`uses_batched_kernel`) on the engine
:func:`coopmanip.simulation.choose_engine` picks for it (the compiled spatial loop for URDF arms), with the
same folder, chunks, manifest, resume and determinism.

**Where it runs.** By default (no ``scheduler``, or ``scheduler="inline"``) a campaign on a compiled engine
(:func:`runs_compiled`) runs in this process: chunks on a pool of threads (``workers`` of them, default every
core), since the compiled loops release the GIL; nothing to set up, nothing to start. Samples on the reference
engine hold the GIL: they start a
local Dask cluster of ``workers`` worker processes (default one per core; one thread each), spawned
ignoring SIGINT (the command ends them), with their scratch folders in a temporary folder removed at the
end and the scheduler's HTTP server on a free port. ``"tcp://host:port"`` uses a running Dask cluster
(:func:`scheduler_address`); a ``distributed.Client`` is used as given. Chunks go to Dask a window at a
time (two per worker thread). A failing chunk is retried ``retries`` times. Local worker processes are
spawned: a script that starts a local cluster needs the usual ``if __name__ == "__main__":`` guard. A
remote cluster's workers need coopmanip installed (tasks are plain values and the module's functions).
**Chunks.** Without a ``chunk_size`` a campaign takes its folder's (when it resumes one) or
:func:`default_chunk_size`: every worker a share.
Only one process may write to a campaign folder at a time.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import os
import platform
import secrets
import tempfile
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import coopmanip
from coopmanip.campaign.uncertainty import (
    FAULT_FIELDS,
    SENSOR_FIELDS,
    UncertaintyError,
    UncertaintySpec,
    Uniform,
    apply,
    clipped,
    columns,
    draw,
    fault_values,
    sensor_sigmas,
)
from coopmanip.controllers.cooperative import CooperativeController
from coopmanip.files import (
    OUTPUT_RECORD,
    Busy,
    atomic_file,
    claimed,
    foreign_entry,
    plain_name,
    record_output,
    remove_stale_files,
)
from coopmanip.kernels.layout import (
    STATUS_OK,
    ControllerArrays,
    DisturbanceArrays,
    FaultArrays,
    FaultRecovery,
    Horizon,
    IndexArrays,
    SensorArrays,
    SystemArrays,
)
from coopmanip.kernels.loop import BLOCK, run_blocks
from coopmanip.kernels.pack import (
    from_blocks,
    make_horizon,
    no_faults,
    no_recovery,
    pack_disturbances,
    pack_fault_lanes,
    pack_sensors,
    pack_systems,
    to_blocks,
)
from coopmanip.model.system import CooperativeSystem, SystemError_
from coopmanip.plant import ActuatorFault, Plant, WindowedSineDisturbance
from coopmanip.presets import PAPER_RATE_BOUND, PAPER_RHO_BOUND
from coopmanip.simulation import SensorModel, SensorNoise

__all__ = [
    "CampaignError",
    "CampaignInputs",
    "CampaignResult",
    "ComparisonResult",
    "SampleCase",
    "ChunkJob",
    "FORMAT",
    "MANIFEST_FILE",
    "RESULTS_FILE",
    "SUMMARY_FILE",
    "CHUNKS_DIR",
    "INDEX_COLUMNS",
    "CONNECT_TIMEOUT_S",
    "MAX_SAMPLES",
    "MAX_CHUNK_SIZE",
    "MAX_CHUNKS",
    "BATCH_CHUNK",
    "default_chunk_size",
    "scheduler_address",
    "campaign_inputs",
    "check_options",
    "chunk_job",
    "pack_rows",
    "simulate_rows",
    "run_chunk",
    "run_campaign",
    "run_comparison",
    "sample_case",
    "fault_recoveries",
    "base_fault",
    "read_results",
    "uses_batched_kernel",
    "runs_compiled",
    "horizon_steps",
]

FORMAT = "coopmanip-campaign/1"
MANIFEST_FILE, RESULTS_FILE, SUMMARY_FILE, CHUNKS_DIR = "campaign.json", "results.parquet", "summary.json", "chunks"
#: Seconds to wait for a remote scheduler before giving up.
CONNECT_TIMEOUT_S = 5.0
#: The largest campaign (samples), chunk (samples per task) and number of chunk files accepted: the summary
#: reads every row's indexes into memory (10⁶ rows ≈ 0.1 GB), a chunk's lanes are packed at once, and the chunk
#: files share one folder.
MAX_SAMPLES, MAX_CHUNK_SIZE, MAX_CHUNKS = 10**6, 10**4, 10**5

#: Index columns of ``results.parquet`` (NaN where a run diverged).
INDEX_COLUMNS = ("L2_x", "E_tau", "E_h_oS", "final_error", "rho_ratio_x", "rho_ratio_y", "rho_ratio_phi",
                 "rate_ratio_x", "rate_ratio_y", "rate_ratio_phi", "rho_ratio_max", "rate_ratio_max")



class CampaignError(ValueError):
    """A campaign that cannot run: bad options, an unreachable cluster, another campaign's folder."""


# --- inputs -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class CampaignInputs:
    """What a campaign perturbs and runs: the nominal controller and the base truth.

    ``system`` is the base true system (the scenario's plant: its parameter error and
    friction), ``disturbance`` the base joint disturbance (``None``: none), ``t_r`` the
    index horizon (a multiple of ``dt``), ``sensors`` the base sensor noise.
    ``rho_bound`` / ``rate_bound`` are the quasi-LPV validity set P, ν (SI) the ρ/ν
    check is made against (default the paper's, §6.1: a controller that is not
    quasi-LPV has no set of its own).
    """

    controller: CooperativeController
    system: CooperativeSystem
    disturbance: WindowedSineDisturbance | None
    dt: float
    duration: float
    t_r: float
    sensors: SensorNoise = SensorNoise()
    name: str = "campaign"
    rho_bound: tuple[float, float, float] = PAPER_RHO_BOUND
    rate_bound: tuple[float, float, float] = PAPER_RATE_BOUND
    substeps: int = 1
    max_speed: float = 50.0
    scenario: dict | None = field(default=None, compare=False)
    #: the scenario's actuator fault (SPEC §7), its detection delay and whether the controller
    #: switches; the ``fault_*`` draws of ``[uncertainty]`` replace time, delay and joint
    fault: ActuatorFault | None = None
    detection_delay: float = 0.0
    switch: bool = True
    sensor_model: SensorModel = SensorModel()  # encoder resolution and filters, the same in every sample
    measured_indexes: bool = False  # indexes from the measured signals (sensors.indexes_from = "measured")


def campaign_inputs(scenario) -> CampaignInputs:
    """Build the campaign inputs of a scenario (:mod:`coopmanip.experiments.scenario`).

    The scenario is built as for a single run
    (:func:`coopmanip.experiments.build.build_experiment`: the same checks, the task path
    over the same horizon): the nominal controller, designed once on the nominal model,
    and the base truth, the scenario's plant. Raises the builder's errors
    (``TaskPathError``, ``SynthesisError``, ``ScenarioError``) with their messages.
    """
    from coopmanip.controllers.design import schedule_indices
    from coopmanip.experiments.build import build_experiment, build_sensor_model
    from coopmanip.experiments.synthesis import lpv_bounds, lpv_schedule

    experiment = build_experiment(scenario)
    n = experiment.nominal.n
    bounds = lpv_bounds(scenario, n=n)
    if bounds is None:  # the paper's P and ν (per axis for a spatial object: campaign.spatial)
        rho, rate = PAPER_RHO_BOUND, PAPER_RATE_BOUND
    else:  # the scheduled coordinates' bounds; an unscheduled one has no bound (its ratio reads 0)
        rho, rate = np.full(n, np.inf), np.full(n, np.inf)
        cols = schedule_indices(lpv_schedule(scenario.controller, n), n)
        rho[list(cols)], rate[list(cols)] = bounds[0], bounds[1]
    s = scenario.sensors
    return CampaignInputs(
        controller=experiment.controller, system=experiment.truth, disturbance=experiment.plant.disturbance,
        dt=scenario.simulation.dt, duration=scenario.duration, t_r=scenario.t_r,
        sensors=SensorNoise(q=s.q, dq=s.dq, h=s.h), name=scenario.name or "campaign",
        rho_bound=tuple(map(float, rho)), rate_bound=tuple(map(float, rate)), scenario=scenario.resolved(),
        fault=experiment.plant.fault,
        detection_delay=scenario.faults[0].detection_delay if scenario.faults else 0.0,
        switch=scenario.faults[0].switch if scenario.faults else True,
        sensor_model=build_sensor_model(scenario), measured_indexes=s.indexes_from == "measured",
        substeps=experiment.plant.substeps,  # decided once by the build, the same in every lane
    )


def uses_batched_kernel(inputs: CampaignInputs) -> bool:
    """Whether the batched lane kernels model the campaign: the compiled engine
    (:func:`coopmanip.simulation.choose_engine`) for planar analytic arms; else the per-sample path
    (:mod:`coopmanip.campaign.spatial`, each sample by :func:`~coopmanip.simulation.simulate` on the engine the
    same rule picks: the compiled spatial loop for URDF arms)."""
    from coopmanip.model.system import is_analytic_planar

    return is_analytic_planar(inputs.system) and runs_compiled(inputs)


def runs_compiled(inputs: CampaignInputs) -> bool:
    """Whether the campaign's samples run on a compiled engine (:func:`coopmanip.simulation.choose_engine`): the
    batched lanes (:func:`uses_batched_kernel`) or, sample by sample, the compiled spatial loop. Both release
    the GIL, so they run on threads in this process; the reference engine holds it and runs on processes."""
    from coopmanip.simulation import choose_engine

    return choose_engine(inputs.system, inputs.controller) == "compiled"


def _job(inputs: CampaignInputs, uncertainty: UncertaintySpec, seed: int):
    """The batched job (:func:`chunk_job`) or the per-sample one (:func:`coopmanip.campaign.spatial.sample_job`)."""
    if uses_batched_kernel(inputs):
        return chunk_job(inputs, uncertainty, seed)
    from coopmanip.campaign.spatial import sample_job

    return sample_job(inputs, uncertainty, seed)


def _chunk_function(job) -> Callable:
    """The function that runs one chunk of ``job``: :func:`run_chunk`, or the per-sample path's."""
    if isinstance(job, ChunkJob):
        return run_chunk
    from coopmanip.campaign.spatial import run_sample_chunk

    return run_sample_chunk


def _zero_disturbance(n_q: int) -> WindowedSineDisturbance:
    return WindowedSineDisturbance((0.0,) * n_q, (0.0,) * n_q, (0.0,) * n_q, center=0.0, width=1.0)


# --- one chunk --------------------------------------------------------------------------------


@dataclass(frozen=True)
class ChunkJob:
    """Everything a chunk task needs, as plain values (sent once to every worker)."""

    uncertainty: UncertaintySpec
    seed: int
    base_system: CooperativeSystem
    base_disturbance: WindowedSineDisturbance
    base_sensors: tuple[float, float, float]
    nominal: SystemArrays  # the controller's model, one block of lanes
    controller: ControllerArrays
    horizon: Horizon
    threads: int | None = None  # threads for the blocks of a chunk; None: the CPU count
    #: the base fault ``(t_f, t_detect, joint)`` and switch (``None``: no fault), and the recovery
    #: law of every joint that may fail (``None`` where a failure is not admissible)
    fault: tuple[float, float, int] | None = None
    switch: bool = True
    recoveries: tuple[FaultRecovery | None, ...] = ()
    sensor_model: tuple[float, float, float] = (0.0, 0.0, 0.0)  # SensorModel.coefficients(dt)

    @property
    def m(self) -> int:
        return self.base_system.m

    @property
    def dt(self) -> float:
        return self.horizon.dt

    @property
    def steps(self) -> int:
        return self.horizon.steps

    @property
    def t_r(self) -> float:
        return self.horizon.r_steps * self.horizon.dt

    def fingerprint(self) -> str:
        """SHA-256 of the packed plant, controller, horizon and base noise (resume check)."""
        h = hashlib.sha256()
        arrays = [*_leaves(self.nominal), *_leaves(self.controller), *_leaves(self.horizon),
                  np.asarray(self.fault if self.fault is not None else (), float), np.asarray([self.switch]),
                  *(a for r in self.recoveries if r is not None for a in _leaves(r)),
                  *_leaves(pack_systems([self.base_system])),
                  *_leaves(pack_disturbances([self.base_disturbance], self.base_system.n_q)),
                  np.asarray(self.base_sensors, float), np.asarray(self.sensor_model, float)]
        for a in arrays:
            a = np.ascontiguousarray(a)
            h.update(str((a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
        return h.hexdigest()


def _leaves(values) -> list[np.ndarray]:
    """Every array (and number) of a nested NamedTuple, in field order."""
    out: list[np.ndarray] = []
    for v in values:
        if isinstance(v, tuple):
            out.extend(_leaves(v))
        else:
            out.append(np.asarray(v))
    return out


def _own(values):
    """A copy of a nested NamedTuple whose arrays are writable and C-contiguous.

    Dask hands read-only buffers to workers; numba compiles one specialisation per array
    type, so the kernel always receives the same types.
    """
    fields = []
    for v in values:
        if isinstance(v, tuple):
            fields.append(_own(v))
        elif isinstance(v, np.ndarray):
            fields.append(np.require(v, requirements=("C", "W", "O")))
        else:
            fields.append(v)
    return type(values)(*fields)


def horizon_steps(inputs: CampaignInputs) -> tuple[float, int, int]:
    """``(dt, steps, r_steps)`` of a campaign's run and index horizon; :class:`CampaignError` unless ``dt`` is
    the controller's sampling period, the run at least one period and ``t_r`` a multiple of ``dt`` within it."""
    dt = float(inputs.dt)
    if not math.isclose(dt, inputs.controller.dt, rel_tol=1e-12):
        raise CampaignError(f"dt: {dt:g} s differs from the controller's sampling period {inputs.controller.dt:g} s")
    steps, r_steps = int(round(inputs.duration / dt)), int(round(inputs.t_r / dt))
    if steps < 1:
        raise CampaignError(f"duration: {inputs.duration:g} s is shorter than one control period {dt:g} s")
    if not 1 <= r_steps <= steps or not math.isclose(r_steps * dt, inputs.t_r, rel_tol=1e-9):
        raise CampaignError(f"t_r: {inputs.t_r:g} s must be a multiple of dt = {dt:g} s within the run "
                            f"(0, {inputs.duration:g} s]")
    return dt, steps, r_steps


def chunk_job(inputs: CampaignInputs, uncertainty: UncertaintySpec, seed: int, *,
              threads: int | None = None) -> ChunkJob:
    """Pack ``inputs`` once for :func:`run_chunk` (checks the horizon against ``dt``)."""
    ctrl = inputs.controller
    dt, steps, r_steps = horizon_steps(inputs)
    system = inputs.system
    dist = inputs.disturbance if inputs.disturbance is not None else _zero_disturbance(system.n_q)
    if not isinstance(dist, WindowedSineDisturbance):
        raise CampaignError(f"disturbance: the batched kernel needs a WindowedSineDisturbance, got "
                            f"{type(dist).__name__}")
    if ctrl.system.m != system.m or ctrl.system.n_q != system.n_q:
        raise CampaignError("system: the true system and the controller's model have different arms")
    pack_systems([system])  # refuses what the compiled plant cannot take, before any task starts
    x0 = np.asarray(ctrl.task.reference(0.0)[0], dtype=float)
    q0 = Plant(system).initial_state(x0).q  # elbow-branch hint; each plant solves its own joints
    horizon = make_horizon(dt=dt, steps=steps, r_steps=r_steps, substeps=int(inputs.substeps),
                           max_speed=float(inputs.max_speed), rho_bound=inputs.rho_bound,
                           rate_bound=inputs.rate_bound, x0=x0, q0=q0, measured_indexes=inputs.measured_indexes)
    s = inputs.sensors
    fault, recoveries = _fault_plan(inputs, uncertainty)
    return ChunkJob(
        uncertainty=uncertainty, seed=int(seed), base_system=system, base_disturbance=dist,
        base_sensors=(float(s.q), float(s.dq), float(s.h)), nominal=pack_systems([ctrl.system] * BLOCK),
        controller=ctrl.pack(), horizon=horizon, threads=threads, fault=fault, switch=bool(inputs.switch),
        recoveries=recoveries, sensor_model=tuple(float(c) for c in inputs.sensor_model.coefficients(dt)),
    )


def _fault_joints(d, n_q: int) -> list[int]:
    """The 0-based joints a ``fault_joint`` distribution can draw (its support, rounded down)."""
    lo, hi = d.support()
    top = int(np.floor(hi)) - (1 if isinstance(d, Uniform) and float(hi).is_integer() and hi > lo else 0)
    return list(range(int(np.floor(lo)) - 1, top))


def fault_recoveries(inputs: CampaignInputs, uncertainty: UncertaintySpec) -> dict[int, CooperativeController]:
    """The recovery controller of every joint (0-based) a campaign's samples may fail, each checked
    (:func:`coopmanip.controllers.faults.recovery_controller`); empty without a ``[[faults]]`` table.

    Refuses ``fault_*`` draws without a ``[[faults]]`` table, and a ``fault_joint`` support
    that reaches a joint whose failure the theory does not allow (naming the field). Both campaign paths
    use it: the batched one packs the laws, the per-sample one simulates with them.
    """
    drawn = [k for k in FAULT_FIELDS if getattr(uncertainty, k) is not None]
    if inputs.fault is None:
        if drawn:
            raise CampaignError(f"uncertainty.{drawn[0]}: the scenario has no [[faults]] table; add one (the "
                                f"draws replace its time, detection delay and joint)")
        return {}
    from coopmanip.controllers.faults import recovery_controller

    n_q = inputs.system.n_q
    joints = [inputs.fault.joint]
    if uncertainty.fault_joint is not None:
        joints = _fault_joints(uncertainty.fault_joint, n_q)
        if not joints or min(joints) < 0 or max(joints) >= n_q:
            drawn = f"joints {joints[0] + 1} … {joints[-1] + 1}" if joints else "no joint"
            raise CampaignError(f"uncertainty.fault_joint: draws {drawn}, but the system has joints 1 … {n_q} "
                                f"(1-based, arm 1's first; a uniform draw's high is excluded)")
    recoveries = {}
    for j in joints:
        try:
            recoveries[j] = recovery_controller(inputs.controller, j)
        except SystemError_ as err:
            raise CampaignError(f"uncertainty.fault_joint: joint {j + 1} may be drawn, but {err}") from None
    return recoveries


def base_fault(inputs: CampaignInputs) -> tuple[float, float, int] | None:
    """The scenario's fault as ``(t_f, t_detect, joint)`` (the values :func:`uncertainty.fault_values` replaces
    with a sample's draws), ``None`` without one."""
    if inputs.fault is None:
        return None
    return float(inputs.fault.time), float(inputs.detection_delay), int(inputs.fault.joint)


def _fault_plan(inputs: CampaignInputs, uncertainty: UncertaintySpec):
    """The base fault ``(t_f, t_detect, joint)`` and the packed recovery law of each joint that may fail
    (:func:`fault_recoveries`; ``None`` where a joint cannot be drawn)."""
    recoveries = fault_recoveries(inputs, uncertainty)
    if inputs.fault is None:
        return None, ()
    from coopmanip.controllers.faults import ControllerSwitch, pack_recovery

    packed = [None if j not in recoveries else
              _own(pack_recovery(inputs.controller, ControllerSwitch(recoveries[j], 0.0)))
              for j in range(inputs.system.n_q)]
    return base_fault(inputs), tuple(packed)


def simulate_rows(job: ChunkJob, systems: SystemArrays, disturbances: DisturbanceArrays,
                  sensors: SensorArrays, faults: FaultArrays | None = None) -> IndexArrays:
    """The compiled closed loop over the lanes (one per row), in blocks of ``BLOCK`` run in parallel.

    With ``faults`` the lanes are grouped by failing joint (each group has its own recovery
    law); a lane's results do not depend on its group or block.
    """
    B = systems.base.shape[-1]
    if faults is None:
        return _simulate_lanes(job, systems, disturbances, sensors, no_faults(B), no_recovery(_own(job.controller)))
    out = None
    for joint in np.unique(faults.joint):
        lanes = np.flatnonzero(faults.joint == joint)
        pick = lambda values: type(values)(*(np.ascontiguousarray(v[..., lanes]) for v in values))  # noqa: E731
        part = _simulate_lanes(job, pick(systems), pick(disturbances), pick(sensors), pick(faults),
                               job.recoveries[joint])
        if out is None:
            out = type(part)(*(np.zeros(v.shape[:-1] + (B,), v.dtype) for v in part))
        for whole, piece in zip(out, part):
            whole[..., lanes] = piece
    return out


def _simulate_lanes(job: ChunkJob, systems, disturbances, sensors, faults, recovery) -> IndexArrays:
    B = systems.base.shape[-1]
    St, counts = to_blocks(systems, BLOCK)
    D, _ = to_blocks(disturbances, BLOCK)
    N, _ = to_blocks(sensors, BLOCK)
    F, _ = to_blocks(faults, BLOCK)
    nblk = counts.size
    out = IndexArrays(*(np.zeros((nblk, BLOCK)) for _ in range(3)), np.zeros((nblk, 3, BLOCK)),
                      np.zeros((nblk, 3, BLOCK)), np.zeros((nblk, BLOCK)), np.zeros((nblk, BLOCK), np.int64),
                      np.zeros((nblk, BLOCK), np.int64))
    run_blocks(St, _own(job.nominal), _own(job.controller), D, N, _own(job.horizon), counts, out, F, recovery,
               threads=job.threads)
    return from_blocks(out, B)


def _index_columns(job: ChunkJob, out: IndexArrays) -> dict:
    ok = out.status == STATUS_OK
    nan = np.where(ok, 1.0, np.nan)
    rho = out.rho_ratio.T * nan[:, None]
    rate = out.rate_ratio.T * nan[:, None]
    rho_max, rate_max = rho.max(axis=1), rate.max(axis=1)
    valid = pa.array(np.where(ok, (rho_max <= 1.0) & (rate_max <= 1.0), False), mask=~ok)
    return {
        "status": out.status.astype(np.int64),
        "fail_time": np.where(ok, np.nan, out.fail_step * job.dt),
        "L2_x": np.sqrt(out.l2_sq / job.t_r) * nan,
        "E_tau": out.e_tau * nan,
        "E_h_oS": out.e_h_oS * nan,
        "final_error": out.final_error * nan,
        "rho_ratio_x": rho[:, 0], "rho_ratio_y": rho[:, 1], "rho_ratio_phi": rho[:, 2],
        "rate_ratio_x": rate[:, 0], "rate_ratio_y": rate[:, 1], "rate_ratio_phi": rate[:, 2],
        "rho_ratio_max": rho_max, "rate_ratio_max": rate_max,
        "lpv_valid": valid,
    }


def pack_rows(job: ChunkJob, table: pa.Table) -> tuple[SystemArrays, DisturbanceArrays, SensorArrays,
                                                      FaultArrays | None]:
    """Kernel inputs of drawn rows, one lane each: true plants, disturbances, sensor σ and noise
    seeds, and each lane's actuator fault (``None`` without one)."""
    systems, disturbances, sigmas, faults, switches = [], [], [], [], []
    for row in table.to_pylist():
        system, disturbance = apply(row, job.base_system, job.base_disturbance)
        systems.append(system)
        disturbances.append(disturbance)
        sigmas.append(sensor_sigmas(row, job.base_sensors))
        if job.fault is not None:
            t_f, delay, joint = fault_values(row, job.fault)
            faults.append(ActuatorFault(joint, t_f))
            switches.append(t_f + delay if job.switch else np.inf)
    lanes = pack_fault_lanes(faults, switches, job.dt) if job.fault is not None else None
    return (pack_systems(systems), pack_disturbances(disturbances, job.base_system.n_q),
            pack_sensors(sigmas, table.column("noise_seed").to_numpy(), job.sensor_model), lanes)


def run_chunk(job: ChunkJob, start: int, stop: int) -> pa.Table:
    """Samples ``start … stop − 1``: draw, perturb, pack, run the blocks; one table row each."""
    table = draw(job.uncertainty, stop - start, job.seed, start, arms=job.m)
    systems, disturbances, sensors, faults = pack_rows(job, table)
    out = simulate_rows(job, systems, disturbances, sensors, faults=faults)
    sigmas = np.stack([sensors.sigma_q, sensors.sigma_dq, sensors.sigma_h], axis=1)
    for j, name in enumerate(SENSOR_FIELDS):
        if name not in table.column_names:
            table = table.append_column(name, pa.array(sigmas[:, j]))
    for name, values in _index_columns(job, out).items():
        table = table.append_column(name, values if isinstance(values, pa.Array) else pa.array(values))
    return table


# --- replaying one sample ---------------------------------------------------------------------


@dataclass(frozen=True)
class SampleCase:
    """One campaign sample as a single run: ``simulate(plant, controller, duration,
    sensors=sensors, sensor_model=sensor_model, seed=noise_seed, switch=switch)`` reproduces its row."""

    plant: Plant
    sensors: SensorNoise
    noise_seed: int
    row: dict
    switch: Any = None  # the controller's response to the sample's actuator fault, if any
    sensor_model: SensorModel = SensorModel()


def sample_case(inputs: CampaignInputs, uncertainty: UncertaintySpec, seed: int, sample: int) -> SampleCase:
    """The plant, sensors and noise seed of sample ``sample`` of the campaign ``seed``."""
    if not uses_batched_kernel(inputs):
        from coopmanip.campaign.spatial import perturbed_plant, sample_job, sample_switch

        job = sample_job(inputs, uncertainty, seed)
        row = draw(uncertainty, 1, seed, sample, arms=job.m, joints=job.joints_per_arm).to_pylist()[0]
        q, dq, h = sensor_sigmas(row, job.base_sensors)
        return SampleCase(perturbed_plant(job, row), SensorNoise(q=q, dq=dq, h=h), int(row["noise_seed"]), row,
                          switch=sample_switch(job, row, {}), sensor_model=job.sensor_model)
    row = draw(uncertainty, 1, seed, sample, arms=inputs.system.m).to_pylist()[0]
    base = inputs.disturbance if inputs.disturbance is not None else _zero_disturbance(inputs.system.n_q)
    system, disturbance = apply(row, inputs.system, base)
    s = inputs.sensors
    q, dq, h = sensor_sigmas(row, (s.q, s.dq, s.h))
    fault, switch = None, None
    if inputs.fault is not None:
        from coopmanip.controllers.faults import ControllerSwitch, recovery_controller

        t_f, delay, joint = fault_values(row, (inputs.fault.time, inputs.detection_delay, inputs.fault.joint))
        fault = ActuatorFault(joint, t_f)
        after = recovery_controller(inputs.controller, joint)
        switch = ControllerSwitch(after, t_f + delay if inputs.switch else np.inf)
    plant = Plant(system, disturbance=disturbance, substeps=inputs.substeps, max_speed=inputs.max_speed, fault=fault)
    return SampleCase(plant, SensorNoise(q=q, dq=dq, h=h), int(row["noise_seed"]), row, switch, inputs.sensor_model)


# --- files ------------------------------------------------------------------------------------


def _write_json(path: Path, data: Any) -> None:
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _chunk_path(out_dir: Path, c: int) -> Path:
    return out_dir / CHUNKS_DIR / f"chunk-{c:06d}.parquet"


def _complete(path: Path, rows: int) -> bool:
    try:
        return pq.read_metadata(path).num_rows == rows
    except (OSError, pa.ArrowException):
        return False


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version(), "coopmanip": coopmanip.__version__}
    for name in ("numpy", "scipy", "numba", "dask", "distributed", "pyarrow", "pydantic"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


_MANIFEST_KEYS = ("format", "seed", "samples", "chunk_size", "uncertainty", "inputs")


def _manifest(inputs: CampaignInputs, job: ChunkJob, uncertainty: UncertaintySpec, samples: int,
              chunk_size: int) -> dict:
    return {
        "format": FORMAT,
        "name": inputs.name,
        "seed": job.seed,
        "samples": samples,
        "chunk_size": chunk_size,
        "uncertainty": uncertainty.model_dump(mode="json", exclude_none=True),
        "inputs": {
            "fingerprint": job.fingerprint(),
            "controller": inputs.controller.name,
            "law": type(inputs.controller.law).__name__,
            "dt": job.dt,
            "duration": job.steps * job.dt,
            "t_r": job.t_r,
            "sensors": list(job.base_sensors),
            "rho_bound": job.horizon.rho_bound.tolist(),
            "rate_bound": job.horizon.rate_bound.tolist(),
            "substeps": job.horizon.substeps,
            "max_speed": job.horizon.max_speed,
        },
        "columns": columns(uncertainty, arms=job.m, joints=getattr(job, "joints_per_arm", 3)),
        "scenario": inputs.scenario,
        "versions": _versions(),
    }


def _check_manifest(path: Path, new: dict) -> None:
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise CampaignError(f"{path}: cannot read the manifest ({err}); use another --out or delete the folder")
    diffs = [k for k in _MANIFEST_KEYS if _jsonable(old.get(k)) != _jsonable(new.get(k))]
    if diffs:
        detail = "; ".join(
            f"{k}: here {json.dumps(_jsonable(old.get(k)))[:80]}, asked {json.dumps(_jsonable(new.get(k)))[:80]}"
            if k != "inputs" else "inputs: another plant, controller or horizon" for k in diffs)
        raise CampaignError(f"{path.parent}: holds another campaign ({detail}); use another output folder, "
                            f"or delete this one to start again")


def read_results(out_dir: Path | str, columns: Sequence[str] | None = None) -> pa.Table:
    """``results.parquet`` of a finished campaign (optionally only some columns)."""
    path = Path(out_dir) / RESULTS_FILE
    if not path.is_file():
        raise CampaignError(f"{path}: no such file; is the campaign finished?")
    return pq.read_table(path, columns=list(columns) if columns is not None else None)


def _assemble(out_dir: Path, n_chunks: int) -> Path:
    """Concatenate the chunk files in order (each holds consecutive samples) into results.parquet."""
    final = out_dir / RESULTS_FILE
    with atomic_file(final) as tmp:
        writer = None
        try:
            for c in range(n_chunks):
                table = pq.read_table(_chunk_path(out_dir, c))
                table = table.sort_by("sample")
                if writer is None:
                    writer = pq.ParquetWriter(tmp, table.schema)
                writer.write_table(table)
        finally:
            if writer is not None:
                writer.close()
    return final


# --- execution --------------------------------------------------------------------------------


@contextlib.contextmanager
def _backend(workers: int | None, scheduler, *, in_process: bool = True) -> Iterator[Any]:
    """``"inline"``, or a ``distributed.Client`` (a local cluster, an address, or the one given).

    Without a ``scheduler``, the compiled path (``in_process``) runs in this process, on ``workers`` threads
    (default every core): its loop releases the GIL, so worker processes would only add their start-up (a
    Python, the imports, the compiled kernels loaded from the cache: seconds each, on the cores the campaign
    needs). The per-sample numpy path holds the GIL, so its parallelism is processes: a local cluster of
    ``workers`` (default one per core).
    """
    if (isinstance(scheduler, str) and scheduler == "inline") or (scheduler is None and in_process):
        yield "inline"
        return
    from distributed import Client

    if isinstance(scheduler, Client):
        yield scheduler
        return
    with _quiet_dask():
        yield from _own_backend(workers, scheduler)


@contextlib.contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's own log lines (a lost connection's traceback, worker restarts) held back while a campaign runs:
    what goes wrong reaches the caller as one :class:`CampaignError`."""
    loggers = [logging.getLogger(name) for name in list(logging.root.manager.loggerDict)
               if name == "distributed" or name.startswith("distributed.")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _own_backend(workers: int | None, scheduler) -> Iterator[Any]:
    """The local cluster or the client of an address that :func:`_backend` starts and closes."""
    from distributed import Client, LocalCluster

    if scheduler is None:
        n = workers or os.cpu_count() or 1
        # The workers' scratch folders (their lock files) in a temporary folder of this campaign's, removed when it
        # ends however it ends (not dask-scratch-space in the shared temporary folder); the scheduler's HTTP
        # server on a free port (its default, 8787, may be taken: a warning), with no dashboard.
        import dask

        scratch = tempfile.TemporaryDirectory(prefix="coopmanip-dask-", ignore_cleanup_errors=True)
        try:
            try:
                with _children_ignore_sigint(), dask.config.set({"temporary-directory": scratch.name}):
                    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                                           scheduler_kwargs={"dashboard": False}, local_directory=scratch.name,
                                           silence_logs=logging.ERROR)
            except RuntimeError as err:
                raise CampaignError(
                    f"local Dask cluster: cannot start {n} worker processes ({err}); a script must call "
                    f"run_campaign under `if __name__ == \"__main__\":` (workers are spawned), or use "
                    f"scheduler='inline'"
                ) from None
            with dask.config.set({"temporary-directory": scratch.name}), cluster, \
                    Client(cluster, set_as_default=False) as client:
                yield client
        finally:
            scratch.cleanup()
        return
    if not isinstance(scheduler, str):
        raise CampaignError(f"scheduler: expected 'tcp://host:port', 'inline' or a distributed.Client, got "
                            f"{type(scheduler).__name__}")
    client = _connect(scheduler)
    try:
        yield client
    finally:
        with contextlib.suppress(*_dask_losses()):  # a lost scheduler cannot be told goodbye
            client.close(timeout=CONNECT_TIMEOUT_S)


@contextlib.contextmanager
def _children_ignore_sigint() -> Iterator[None]:
    """While the local workers are spawned, SIGINT ignored: they inherit it (a Python process keeps an ignored
    SIGINT), so a Ctrl-C at the terminal, sent to every process of its group, reaches this process alone, which
    ends the campaign and closes the cluster, instead of a traceback from each worker."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _connect(scheduler: str):
    """A ``distributed.Client`` of the scheduler at ``scheduler`` (:func:`scheduler_address`), or
    :class:`CampaignError`: the address is tried with a plain socket first, so a refused connection or an unknown
    host is told at once; a failed Client is closed here (no traceback later from its ``__del__``)."""
    import socket
    import sys

    from distributed import Client

    host, port = scheduler_address(scheduler)
    where = f"scheduler {_quoted(scheduler)}"

    def refused(reason: str) -> CampaignError:
        return CampaignError(f"{where}: cannot connect within {CONNECT_TIMEOUT_S:g} s ({reason}); is a Dask "
                             f"scheduler running there? (or leave --scheduler out to run on this machine)")

    try:  # a Dask scheduler speaks first (its handshake): a port that stays silent is something else
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S) as probe:
            if not probe.recv(1):
                raise refused("the connection was closed at once: no Dask scheduler listens there")
    except socket.gaierror as err:
        raise refused(f"unknown host {host!r}: {err.strerror or err}") from None
    except TimeoutError:
        raise refused("nothing answered there as a Dask scheduler does") from None
    except OSError as err:
        raise refused(err.strerror or type(err).__name__) from None
    hook = sys.unraisablehook  # a Client whose start failed closes itself in __del__ (a traceback): not printed

    def quiet(info) -> None:
        if "Client.__del__" not in repr(getattr(info, "object", None)):
            hook(info)

    sys.unraisablehook = quiet
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        reason = str(err).splitlines()[0][:200] if str(err) else type(err).__name__
        raise refused(reason) from None
    finally:
        import gc

        gc.collect()
        sys.unraisablehook = hook


def _chunk_failed(c: int, a: int, b: int, retries: int, err: BaseException) -> CampaignError:
    if type(err).__name__ == "KilledWorker":  # the chunk's process died every time it ran it (memory, a crash)
        return CampaignError(f"chunk {c} (samples {a}–{b - 1}): every worker that ran it died (KilledWorker: out of "
                             "memory or a crash in that process); give the workers more memory or a smaller "
                             "--chunk-size")
    return CampaignError(f"chunk {c} (samples {a}–{b - 1}) failed after {retries + 1} attempts: "
                         f"{type(err).__name__}: {err}")


def _run_chunk_retried(run_one: Callable, job, c: int, a: int, b: int, retries: int) -> pa.Table:
    for attempt in range(retries + 1):
        try:
            return run_one(job, a, b)
        except Exception as err:  # noqa: BLE001  (retried, then reported with its cause)
            if attempt == retries:
                raise _chunk_failed(c, a, b, retries, err) from err
    raise AssertionError("unreachable")


def _execute_in_process(job, todo: list[tuple[int, int, int]], retries: int,
                        on_done: Callable[[int, int, int, pa.Table], None], run_one: Callable,
                        threads: int | None = None) -> None:
    """Chunks on a pool of threads in this process (the compiled loop releases the GIL).

    Up to one chunk per core at a time, each running its blocks on its share of the cores;
    a chunk's table is handed to ``on_done`` (written) in this thread as soon as it is done.
    Per-sample chunks (the compiled spatial loop) run one per thread, on ``threads`` threads (default every core).
    """
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    if isinstance(job, ChunkJob):
        cores = job.threads or os.cpu_count() or 1
        width = max(1, min(cores, len(todo)))
        job = dataclasses.replace(job, threads=max(1, cores // width))
    else:  # samples on the compiled spatial loop: one chunk per thread
        width = max(1, min(threads or os.cpu_count() or 1, len(todo)))
    pending = list(todo)
    with ThreadPoolExecutor(max_workers=width) as pool:
        running = {}
        try:
            while pending or running:
                while pending and len(running) < width:
                    c, a, b = pending.pop(0)
                    running[pool.submit(_run_chunk_retried, run_one, job, c, a, b, retries)] = (c, a, b)
                done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for fut in done:
                    c, a, b = running.pop(fut)
                    on_done(c, a, b, fut.result())
        finally:
            for fut in running:
                fut.cancel()


def _execute(backend, job: ChunkJob, todo: list[tuple[int, int, int]], retries: int,
             on_done: Callable[[int, int, int, pa.Table], None], threads: int | None = None) -> None:
    run_one = _chunk_function(job)
    if backend == "inline":
        _execute_in_process(job, todo, retries, on_done, run_one, threads)
        return
    from distributed import as_completed

    client = backend
    job = dataclasses.replace(job, threads=1)  # one task per worker thread: no oversubscription
    token = secrets.token_hex(4)
    # The job goes by value in every task (a few tens of kB): no scattered copy whose loss with its worker
    # would cancel every chunk; a chunk whose worker dies is run again by the scheduler from its own task.
    # Chunks are submitted a window at a time (two per worker thread), so a campaign of many chunks holds few
    # tasks in memory and in the scheduler, and an interrupted one cancels them at once.
    window = 2 * _parallelism(None, client)
    queue = list(reversed(todo))
    futures: dict = {}
    finished = as_completed(loop=client.loop)

    def submit(k: int) -> None:
        for _ in range(min(k, len(queue))):
            c, a, b = queue.pop()
            fut = client.submit(run_one, job, a, b, key=f"coopmanip-chunk-{token}-{c}", retries=retries, pure=False)
            futures[fut] = (c, a, b)
            finished.add(fut)

    try:
        submit(window)
        while True:
            try:  # only the cluster's part: a chunk's own error, or the loss of the scheduler
                fut = next(finished)
                c, a, b = futures.pop(fut)
                if fut.status == "error":
                    raise _chunk_failed(c, a, b, retries, fut.exception())
                if fut.status != "finished":  # cancelled: the scheduler, or the connection to it, is gone
                    raise _LostCluster(f"chunk {c} was {fut.status}")
                table = fut.result()
            except StopIteration:
                break
            except _dask_losses() as err:
                raise _LostCluster(type(err).__name__) from None
            fut.release()
            on_done(c, a, b, table)
            submit(1)
    finally:
        with contextlib.suppress(*_dask_losses()):
            left = [f for f in futures if not f.done()]
            if left:
                client.cancel(left)  # one message, however many


class _LostCluster(Exception):
    """The Dask scheduler, or the connection to it, was lost while chunks were running."""


def _dask_losses() -> tuple[type[BaseException], ...]:
    """What a lost scheduler or connection raises in the client (not a chunk's own error)."""
    from distributed.client import FutureCancelledError
    from distributed.comm.core import CommClosedError

    return FutureCancelledError, CommClosedError, TimeoutError, OSError


# --- campaigns --------------------------------------------------------------------------------


@dataclass(frozen=True)
class CampaignResult:
    """A finished campaign: its folder, summary and which chunks this call computed."""

    out_dir: Path
    results: Path
    summary: dict
    computed: tuple[int, ...]
    skipped: tuple[int, ...]
    elapsed_s: float


#: Samples per chunk of the batched path at most (two blocks of lanes): few, large tasks for a large campaign.
BATCH_CHUNK = 2 * BLOCK


def default_chunk_size(samples: int, *, batched: bool, parallel: int) -> int:
    """The chunk size of a campaign that sets none: every one of ``parallel`` workers (or threads) has a share.

    The per-sample path (seconds per sample) runs one sample per chunk (a task, a file, a step of the progress
    bar; more only beyond :data:`MAX_CHUNKS` files). The batched path cuts the samples into at least
    ``parallel`` chunks (when there are as many samples), whole blocks of ``BLOCK`` lanes (a block costs the
    same however full) once a share reaches one, at most :data:`BATCH_CHUNK`. Results do not depend on it
    (module docstring).
    """
    samples, parallel = max(1, int(samples)), max(1, int(parallel))
    if not batched:
        return -(-samples // MAX_CHUNKS)
    share = max(1, samples // parallel)
    if share > BLOCK:
        share = BLOCK * -(-share // BLOCK)
    return max(1, min(share, BATCH_CHUNK))


def check_options(samples, chunk_size, seed, workers, scheduler=None) -> None:
    """The campaign's size and options in range (:data:`MAX_SAMPLES`, :data:`MAX_CHUNK_SIZE`, :data:`MAX_CHUNKS`,
    4 workers per core, the scheduler's address); :class:`CampaignError` naming the option. ``chunk_size``
    ``None``: chosen by the campaign (:func:`default_chunk_size`)."""
    def whole(v):
        return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

    if not whole(samples) or samples < 1:
        raise CampaignError(f"samples: must be a whole number ≥ 1, got {samples!r}")
    if samples > MAX_SAMPLES:
        raise CampaignError(f"samples: {samples} is more than {MAX_SAMPLES:.0e} (the summary reads every row into "
                            "memory); split the campaign into several with different seeds")
    if chunk_size is not None and (not whole(chunk_size) or not 1 <= chunk_size <= MAX_CHUNK_SIZE):
        raise CampaignError(f"chunk_size: must be a whole number in 1 … {MAX_CHUNK_SIZE}, got {chunk_size!r}")
    if chunk_size is not None and -(-samples // chunk_size) > MAX_CHUNKS:
        raise CampaignError(f"chunk_size: {samples} samples in chunks of {chunk_size} make "
                            f"{-(-samples // chunk_size)} chunk files, more than {MAX_CHUNKS}; use a chunk size of "
                            f"at least {-(-samples // MAX_CHUNKS)}")
    if not whole(seed) or not 0 <= seed < 2**63:
        raise CampaignError(f"seed: must be a whole number in 0 … 2⁶³ − 1, got {seed!r}")
    cores = os.cpu_count() or 1
    if workers is not None and (not whole(workers) or not 1 <= workers <= 4 * cores):
        raise CampaignError(f"workers: must be a whole number in 1 … {4 * cores} (4 per core: each is a process of "
                            f"a few hundred MB), got {workers!r}")
    if workers is not None and scheduler is not None:
        raise CampaignError("workers: sets the size of a local cluster; leave it out with a scheduler")
    if isinstance(scheduler, str):
        scheduler_address(scheduler)


#: Longest piece of a user's value quoted in an error line.
_QUOTE = 60


def _quoted(value: str) -> str:
    """A user's text as an error line quotes it: as typed if printable (else its ``repr``), cut to :data:`_QUOTE`
    characters (the line stays one short line)."""
    return clipped(value if value.isprintable() and value.strip() == value and value else repr(value), _QUOTE)


def scheduler_address(scheduler: str) -> tuple[str, int] | None:
    """``(host, port)`` of a ``--scheduler`` address ``tcp://HOST:PORT`` (or ``HOST:PORT``); ``None`` for
    ``"inline"``. :class:`CampaignError` naming the address and what is wrong, before anything connects: the
    command line reaches a Dask scheduler over plain TCP (a ``tls://`` cluster needs its certificates, given
    through a ``distributed.Client`` made with its ``Security``, passed as ``scheduler``)."""
    if scheduler == "inline":
        return None
    where = f"scheduler {_quoted(scheduler)}"
    scheme, sep, rest = scheduler.partition("://")
    if not sep:
        scheme, rest = "tcp", scheduler
    if scheme != "tcp":
        extra = (" needs TLS certificates: from Python, pass run_campaign a distributed.Client made with the "
                 "cluster's Security" if scheme == "tls" else "")
        raise CampaignError(f"{where}: the {scheme!r} protocol{extra or ' is not supported'}; give "
                            f"tcp://HOST:PORT (or 'inline')")
    from urllib.parse import urlsplit

    try:
        parts = urlsplit("tcp://" + rest)
        host, port = parts.hostname, parts.port
    except ValueError as err:
        raise CampaignError(f"{where}: {err}; give tcp://HOST:PORT with a port in 1 … 65535") from None
    if not host or port is None or not 1 <= port <= 65535 or parts.path or parts.query or parts.fragment \
            or parts.username is not None:
        raise CampaignError(f"{where}: not an address tcp://HOST:PORT (a host and a port in 1 … 65535), "
                            f"e.g. tcp://127.0.0.1:8786, or 'inline'")
    return host, port


def run_campaign(
    inputs: CampaignInputs,
    uncertainty: UncertaintySpec,
    *,
    samples: int,
    seed: int,
    out_dir: Path | str,
    chunk_size: int | None = None,
    workers: int | None = None,
    scheduler=None,
    progress: Callable[[int, int], None] | None = None,
    retries: int = 2,
    report: bool = True,
) -> CampaignResult:
    """Run (or resume) a campaign into ``out_dir``; see the module docstring.

    ``chunk_size`` ``None``: the folder's own when it resumes a campaign, else :func:`default_chunk_size` for
    the workers at hand. ``progress(done, total)`` is called with sample counts as chunks finish. With
    ``report`` the figures and ``summary.md`` are written too
    (:func:`coopmanip.campaign.report.write_report`). Raises :class:`CampaignError`.
    """
    from coopmanip.campaign import report as report_mod

    start_time = time.perf_counter()
    check_options(samples, chunk_size, seed, workers, scheduler)
    if not isinstance(uncertainty, UncertaintySpec):
        raise UncertaintyError("uncertainty: expected an UncertaintySpec (parse_uncertainty)")
    _check_name(inputs.name)
    job = _job(inputs, uncertainty, seed)
    with _claim(Path(out_dir)) as out_dir:
        if chunk_size is None:
            chunk_size = _resumed_chunk_size(out_dir) or default_chunk_size(
                samples, batched=isinstance(job, ChunkJob), parallel=_parallelism(workers, scheduler))
        manifest = _manifest(inputs, job, uncertainty, int(samples), int(chunk_size))
        chunks = [(c, a, min(a + chunk_size, samples)) for c, a in enumerate(range(0, samples, chunk_size))]
        fresh = _check_folder(out_dir, manifest)
        _check_writable(out_dir)
        manifest_path, chunk_dir = out_dir / MANIFEST_FILE, out_dir / CHUNKS_DIR
        skipped = () if fresh else tuple(c for c, a, b in chunks if _complete(_chunk_path(out_dir, c), b - a))
        todo = [ch for ch in chunks if ch[0] not in set(skipped)]
        done = sum(b - a for c, a, b in chunks if c in set(skipped))
        computed: list[int] = []
        if progress is not None:
            progress(done, samples)

        def on_done(c: int, a: int, b: int, table: pa.Table) -> None:
            nonlocal done
            if not manifest_path.exists():  # nothing is written before the first chunk is done
                chunk_dir.mkdir(parents=True, exist_ok=True)
                _write_json(manifest_path, manifest)
            with atomic_file(_chunk_path(out_dir, c)) as tmp:
                pq.write_table(table, tmp)
            computed.append(c)
            done += b - a
            if progress is not None:
                progress(done, samples)

        if todo:
            try:
                with _backend(workers, scheduler, in_process=runs_compiled(inputs)) as backend:
                    if backend == "inline" and workers is not None and isinstance(job, ChunkJob):
                        job = dataclasses.replace(job, threads=int(workers))
                    _execute(backend, job, todo, int(retries), on_done, None if workers is None else int(workers))
            except _LostCluster as err:
                kept = len(chunks) - len(todo) + len(computed)
                where = f"scheduler {scheduler}" if isinstance(scheduler, str) else "the Dask scheduler"
                raise CampaignError(
                    f"{where}: lost while the campaign ran ({err}); {kept} of {len(chunks)} chunks are finished and "
                    f"kept in {out_dir}: run the same command again (with a running scheduler) to resume"
                ) from None
        results = _assemble(out_dir, len(chunks))
        summary = report_mod.summarize(pq.read_table(results, columns=list(report_mod.SUMMARY_COLUMNS)),
                                       law=manifest["inputs"]["law"])
        summary = {"name": inputs.name, "format": FORMAT, "seed": job.seed, "samples": samples, "t_r": job.t_r,
                   "controller": manifest["inputs"]["law"], "uncertainty": manifest["uncertainty"], **summary,
                   "versions": manifest["versions"]}
        _write_json(out_dir / SUMMARY_FILE, summary)
        if report:
            report_mod.write_report(out_dir, summary, title=inputs.name)
    return CampaignResult(out_dir, results, summary, tuple(sorted(computed)), skipped,
                          time.perf_counter() - start_time)


def _check_writable(out_dir: Path) -> None:
    """:class:`CampaignError` unless files can be written in ``out_dir`` (or, before it exists, beside it), told
    before any sample runs: a probe file is made and removed at once (nothing else is written before the first
    chunk is done)."""
    where = out_dir if out_dir.is_dir() else out_dir.parent
    try:
        with tempfile.TemporaryFile(dir=where, prefix=".coopmanip-probe-"):
            pass
    except OSError as err:
        raise CampaignError(f"{out_dir}: cannot write there ({err.strerror or type(err).__name__}); choose "
                            f"another --out") from None


def _parallelism(workers: int | None, scheduler) -> int:
    """How many chunks run at once: the local workers, a given client's worker threads, else this machine's
    cores (in this process, or a remote cluster whose size is not known before it is reached)."""
    if workers is not None:
        return int(workers)
    if scheduler is not None and not isinstance(scheduler, str):
        with contextlib.suppress(Exception):  # a client that cannot say: the cores here
            return max(1, sum(scheduler.nthreads().values()))
    return os.cpu_count() or 1


def _resumed_chunk_size(out_dir: Path) -> int | None:
    """The chunk size recorded by the campaign ``out_dir`` holds (``None``: none or unreadable; the folder's
    check says why), so that resuming does not depend on the workers it resumes with."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        size = json.loads((out_dir / MANIFEST_FILE).read_text(encoding="utf-8")).get("chunk_size")
        if isinstance(size, int) and not isinstance(size, bool) and 1 <= size <= MAX_CHUNK_SIZE:
            return size
    return None


def _check_name(name: str) -> None:
    if not plain_name(name):
        raise CampaignError(f"name: {name!r} is not a plain name (letters, digits, '_', '.', '+', '-', inner spaces; "
                            "not starting with '.'): it names the campaign's folders")


@contextlib.contextmanager
def _claim(out_dir: Path) -> Iterator[Path]:
    """Hold ``out_dir`` for this process (:func:`coopmanip.files.claimed`): one campaign writes a folder at a time;
    a killed one's temporaries are removed. Yields the absolute path."""
    stack = contextlib.ExitStack()
    try:
        held = stack.enter_context(claimed(out_dir))
    except Busy as err:
        raise CampaignError(f"{err}; two campaigns in one folder would overwrite each other's chunks") from None
    except OSError as err:
        raise CampaignError(f"{out_dir}: cannot create: {err}") from None
    with stack:
        yield held


def _check_folder(out_dir: Path, manifest: dict) -> bool:
    """Whether ``out_dir`` holds nothing yet (``True``) or this campaign, unfinished or not (``False``); any
    other content (another campaign, files that are not a campaign) is refused. The caller holds the folder."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CampaignError(f"{out_dir}: exists and is not a folder; choose another --out")
    remove_stale_files(out_dir)  # a killed writer's atomic temporaries
    remove_stale_files(out_dir / CHUNKS_DIR)
    if not out_dir.is_dir() or not any(out_dir.iterdir()):
        return True
    manifest_path = out_dir / MANIFEST_FILE
    if not manifest_path.is_file():
        raise CampaignError(f"{out_dir}: is not empty and holds no campaign (no {MANIFEST_FILE}); choose another "
                            "--out (a campaign writes into an empty or new folder, or resumes its own)")
    _check_manifest(manifest_path, manifest)
    return False


@dataclass(frozen=True)
class ComparisonResult:
    """Several controllers on the same draws: one campaign each, and the paired comparison."""

    out_dir: Path
    campaigns: dict[str, CampaignResult]
    comparison: dict


def run_comparison(
    inputs: Sequence[CampaignInputs],
    uncertainty: UncertaintySpec,
    *,
    samples: int,
    seed: int,
    out_dir: Path | str,
    chunk_size: int | None = None,
    workers: int | None = None,
    scheduler=None,
    progress: Callable[[str, int, int], None] | None = None,
    retries: int = 2,
) -> ComparisonResult:
    """One campaign per inputs (``out_dir/NAME``) on identical draws, then the paired table.

    Every campaign uses the same ``uncertainty`` and ``seed``, so sample ``i`` is the
    same perturbation for every controller (paired samples); the first inputs are the
    baseline of the differences (:func:`coopmanip.campaign.report.compare`).
    """
    from coopmanip.campaign import report as report_mod

    inputs = list(inputs)
    if len(inputs) < 2:
        raise CampaignError("compare: needs at least two scenarios")
    arms = {i.system.m for i in inputs}
    if len(arms) != 1:
        raise CampaignError(f"compare: the scenarios have different numbers of arms ({sorted(arms)}); "
                            f"paired draws need the same system shape")
    names: list[str] = []
    for i in inputs:
        name, k = i.name, 2
        while name in names:
            name, k = f"{i.name}-{k}", k + 1
        names.append(name)
    check_options(samples, chunk_size, seed, workers, scheduler)
    for inp in inputs:  # every campaign's inputs are good before any of them writes
        _check_name(inp.name)
        _job(inp, uncertainty, seed)
    results: dict[str, CampaignResult] = {}
    with _claim(Path(out_dir)) as out_dir:
        _check_comparison_folder(out_dir, names)
        with _backend(workers, scheduler, in_process=all(runs_compiled(i) for i in inputs)) as backend:
            own = {"workers": workers, "scheduler": None} if backend == "inline" and scheduler is None else \
                {"workers": None, "scheduler": backend}  # in this process: each campaign on its workers' threads
            for name, inp in zip(names, inputs):
                cb = None if progress is None else (lambda d, t, _n=name: progress(_n, d, t))
                results[name] = run_campaign(inp, uncertainty, samples=samples, seed=seed, out_dir=out_dir / name,
                                             chunk_size=chunk_size, progress=cb, retries=retries, **own)
        comparison = report_mod.write_comparison(out_dir, {n: r.results for n, r in results.items()},
                                                 {n: r.summary["controller"] for n, r in results.items()})
        record_output(out_dir, only=_comparison_files())  # proves them coopmanip's when the comparison is rerun
    return ComparisonResult(out_dir, results, comparison)


def _comparison_files() -> tuple[str, ...]:
    """What a comparison writes beside its campaigns' folders (:func:`coopmanip.campaign.report.write_comparison`)."""
    from coopmanip.campaign.report import COMPARISON_JSON, COMPARISON_MD, FIGURES_DIR

    return (COMPARISON_JSON, COMPARISON_MD, FIGURES_DIR)


def _check_comparison_folder(out_dir: Path, names: Sequence[str]) -> None:
    """A comparison folder holds nothing yet, or only what a comparison of these campaigns writes (their folders,
    the comparison files, their figures); the caller holds it."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CampaignError(f"{out_dir}: exists and is not a folder; choose another --out")
    remove_stale_files(out_dir)
    allowed = {*names, *(f".{n}.lock" for n in names), *_comparison_files(), OUTPUT_RECORD}
    other = sorted(p.name for p in out_dir.iterdir() if p.name not in allowed) if out_dir.is_dir() else []
    if other:
        raise CampaignError(f"{out_dir}: holds {', '.join(other[:3])}{' …' if len(other) > 3 else ''}, which a "
                            f"comparison of {', '.join(names)} does not write; choose another --out")
    foreign = foreign_entry(out_dir, only=_comparison_files()) if out_dir.is_dir() else None
    if foreign is not None:  # a file of a comparison's name that this comparison did not write is never replaced
        raise CampaignError(f"{out_dir}: holds {foreign}; choose another --out")

"""The per-sample campaign path: systems the batched compiled kernel does not model.

The batched closed loop (:func:`coopmanip.campaign.runner.chunk_job`, :mod:`coopmanip.kernels`)
models planar analytic arms on a straight-line task. Everything else (arms from URDF and
spatial systems, SPEC §5; waypoint paths) runs here, one sample after the other inside a
chunk, each by :func:`coopmanip.simulation.simulate` on the engine its rule picks (the compiled
spatial loop, :mod:`coopmanip.controllers.spatial_loop`, for six-joint URDF arms), with the
same chunks, manifest, resume and determinism as the batched path (the runner executes
both): sample ``i`` depends only on ``(seed, i)``.

**What a draw changes** (the fields of :data:`coopmanip.campaign.uncertainty.FIELDS`):

* ``link_mass``, ``link_inertia``: factors on the links moved by each joint (the joint's
  child link and every link fixed to it), written into the arm's URDF text
  (:func:`scale_link_inertials`), on top of the scenario's parameter error;
* ``object_mass``, ``object_inertia``: the object's mass and 3×3 inertia tensor;
* ``viscous``, ``coulomb``: each joint's friction;
* ``disturbance_scale``, ``disturbance_phase``, ``sensor_*``: as in the planar path.

The grasp offsets ``grasp_rx``, ``grasp_ry``, ``grasp_beta`` are the planar grasp
``(r_x, r_y, β)``: a spatial campaign refuses them (:func:`check_spatial_uncertainty`).
Planar systems on this path (a waypoint task) take every field, through
:func:`coopmanip.campaign.uncertainty.apply`.

**ρ/ν columns.** ``rho_ratio_*``, ``rate_ratio_*`` hold ``max |ρ_i| / P_i`` and
``max |ρ̇_i| / ν_i`` per error coordinate: ``x, y, phi`` planar, ``x, y, z, roll, pitch,
yaw`` spatial, against the campaign's bounds: a spatial quasi-LPV design's own on the
coordinates it schedules (NaN on the others), else :data:`SPATIAL_RHO_BOUND`,
:data:`SPATIAL_RATE_BOUND`: the paper's P and ν of §6.1 taken per axis, ±0.1 m and ±9°,
0.06 m/s and 6°/s.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np
import pyarrow as pa

from coopmanip.campaign.uncertainty import (
    SENSOR_FIELDS,
    UncertaintyError,
    UncertaintySpec,
    apply,
    draw,
    fault_values,
    sensor_sigmas,
)
from coopmanip.experiments.indexes import performance_indexes, tracking_error
from coopmanip.model.objects import SpatialObject
from coopmanip.model.system import CooperativeSystem
from coopmanip.plant import ActuatorFault, Plant, SimulationError, WindowedSineDisturbance
from coopmanip.simulation import SensorModel, SensorNoise, measured_arrays, simulate

__all__ = [
    "SampleJob",
    "SpatialPerturbed",
    "SPATIAL_RHO_BOUND",
    "SPATIAL_RATE_BOUND",
    "PLANAR_ONLY_FIELDS",
    "RATIO_NAMES",
    "check_spatial_uncertainty",
    "scale_link_inertials",
    "apply_spatial",
    "sample_job",
    "perturbed_plant",
    "sample_switch",
    "run_sample_chunk",
]

#: The paper's P (§6.1, ±0.1 m, ±9°) per axis of the spatial error coordinates (m, m, m, rad, rad, rad).
SPATIAL_RHO_BOUND = (0.1, 0.1, 0.1, math.radians(9.0), math.radians(9.0), math.radians(9.0))
#: The paper's ν (§6.1, 0.06 m/s, 6°/s) per axis (m/s, rad/s).
SPATIAL_RATE_BOUND = (0.06, 0.06, 0.06, math.radians(6.0), math.radians(6.0), math.radians(6.0))
#: Uncertain quantities that only a planar system has (the planar grasp r_x, r_y, β).
PLANAR_ONLY_FIELDS = ("grasp_rx", "grasp_ry", "grasp_beta")
#: Names of the error coordinates in the ρ/ν columns, by object DOF.
RATIO_NAMES = {3: ("x", "y", "phi"), 6: ("x", "y", "z", "roll", "pitch", "yaw")}



def check_spatial_uncertainty(spec: UncertaintySpec, *, source: str = "uncertainty") -> None:
    """Refuse the quantities a spatial system does not have (one line per field)."""
    bad = [name for name in PLANAR_ONLY_FIELDS if getattr(spec, name) is not None]
    if bad:
        raise UncertaintyError([
            f"{source}.{name}: grasp offsets (r_x, r_y, β) are planar; a spatial campaign (arms from URDF) does not "
            f"take them: remove {name}" for name in bad
        ])


# --- the URDF links moved by each joint ---------------------------------------------------------


def _moving_joint(root: ET.Element, joints: Sequence[str]) -> dict[str, int]:
    """``{link: index of the named joint that moves it}``: a joint's child link and the links fixed below it."""
    parent_of = {}  # child link → (joint name, parent link)
    for j in root.iter("joint"):
        child, parent = j.find("child"), j.find("parent")
        if child is not None and parent is not None:
            parent_of[child.get("link")] = (j.get("name"), parent.get("link"))
    index = {name: k for k, name in enumerate(joints)}
    out = {}
    for link in (el.get("name") for el in root.iter("link")):
        here = link
        while here in parent_of:
            joint, up = parent_of[here]
            if joint in index:
                out[link] = index[joint]
                break
            here = up
    return out


def scale_link_inertials(urdf: str, joints: Sequence[str], *, mass: Sequence[float],
                         inertia: Sequence[float]) -> str:
    """The URDF text with the links moved by joint k scaled: ``<mass>`` × ``mass[k]``, ``<inertia>`` ×
    ``inertia[k]`` (COM positions kept; links no named joint moves are unchanged).

    The text before ``<robot>`` and the comments are kept and a comment records the factors, like
    :func:`coopmanip.model.urdf.scale_inertials` (the uniform case).
    """
    mass, inertia = np.asarray(mass, dtype=float), np.asarray(inertia, dtype=float)
    if mass.shape != (len(joints),) or inertia.shape != (len(joints),):
        raise ValueError(f"scale_link_inertials: one mass and one inertia factor per joint ({len(joints)})")
    if not (np.all(np.isfinite(mass)) and np.all(mass > 0) and np.all(np.isfinite(inertia)) and np.all(inertia > 0)):
        raise ValueError("scale_link_inertials: factors must be finite and > 0")
    start = re.search(r"<robot[\s>]", urdf)
    prolog = urdf[: start.start()] if start else ""
    root = ET.fromstring(urdf, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    note = ET.Comment(f" link inertials scaled by coopmanip per joint {list(joints)}: mass x {mass.tolist()}, "
                      f"inertia tensor x {inertia.tolist()} ")
    note.tail = "\n  "
    root.insert(0, note)
    moved = _moving_joint(root, joints)
    for link in root.iter("link"):
        k = moved.get(link.get("name"))
        inertial = link.find("inertial")
        if k is None or inertial is None:
            continue
        m = inertial.find("mass")
        if m is not None:
            m.set("value", repr(float(m.get("value")) * float(mass[k])))
        tensor = inertial.find("inertia")
        if tensor is not None:
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if tensor.get(key) is not None:
                    tensor.set(key, repr(float(tensor.get(key)) * float(inertia[k])))
    return prolog + ET.tostring(root, encoding="unicode") + "\n"


# --- one draw on a spatial system ---------------------------------------------------------------


class SpatialPerturbed(NamedTuple):
    """The true system and the disturbance of one sample."""

    system: CooperativeSystem
    disturbance: WindowedSineDisturbance | None


def _values(row: Mapping[str, Any], name: str, n: int) -> np.ndarray | None:
    """The drawn values of ``name`` (columns ``name`` or ``name_…`` in order) broadcast to ``n``."""
    if name in row:
        return np.full(n, float(row[name]))
    keys = sorted((k for k in row if k.startswith(name + "_")),
                  key=lambda k: tuple(int(d) for d in re.findall(r"\d+", k.rsplit("_", 1)[-1])))
    if not keys:
        return None
    v = np.array([float(row[k]) for k in keys])
    return v if v.size == n else np.repeat(v, n // v.size)


def apply_spatial(row: Mapping[str, Any], base_system: CooperativeSystem,
                  base_disturbance: WindowedSineDisturbance | None) -> SpatialPerturbed:
    """The true spatial system and disturbance of one drawn sample (module docstring)."""
    nq = base_system.n_q
    f = {k: _values(row, k, nq) for k in ("link_mass", "link_inertia", "viscous", "coulomb")}
    arms = []
    for arm, sl in zip(base_system.arms, base_system.slices):
        changes: dict[str, Any] = {}
        if f["link_mass"] is not None or f["link_inertia"] is not None:
            ones = np.ones(arm.n)
            changes["urdf"] = scale_link_inertials(
                arm.urdf, arm.joints, mass=ones if f["link_mass"] is None else f["link_mass"][sl],
                inertia=ones if f["link_inertia"] is None else f["link_inertia"][sl])
        for key in ("viscous", "coulomb"):
            if f[key] is not None:
                changes[key] = tuple(np.asarray(getattr(arm, key)) * f[key][sl])
        arms.append(dataclasses.replace(arm, **changes) if changes else arm)
    o = base_system.obj
    om, oi = _values(row, "object_mass", 1), _values(row, "object_inertia", 1)
    obj = SpatialObject(o.mass * (1.0 if om is None else om[0]),
                        np.asarray(o.inertia) * (1.0 if oi is None else oi[0]), o.grasps)
    system = CooperativeSystem(arms=tuple(arms), obj=obj, gravity=base_system.gravity)
    dist = base_disturbance
    scale, phase = _values(row, "disturbance_scale", nq), _values(row, "disturbance_phase", nq)
    if dist is not None and (scale is not None or phase is not None):
        amp = np.asarray(dist.amplitude) * (1.0 if scale is None else scale)
        ph = np.asarray(dist.phase) + (0.0 if phase is None else np.radians(phase))
        dist = WindowedSineDisturbance(tuple(amp), dist.frequency, tuple(ph), dist.center, dist.width)
    return SpatialPerturbed(system, dist)


# --- the job and its chunks ---------------------------------------------------------------------


class _Bounds(NamedTuple):
    """What the manifest reads of a job's horizon (the batched job's is :class:`kernels.layout.Horizon`)."""

    rho_bound: np.ndarray
    rate_bound: np.ndarray
    substeps: int
    max_speed: float


@dataclass(frozen=True)
class SampleJob:
    """Everything a per-sample chunk needs, as plain values (sent once to every worker)."""

    uncertainty: UncertaintySpec
    seed: int
    controller: Any  # CooperativeController (nominal model, task, law, squeeze)
    base_system: CooperativeSystem
    base_disturbance: WindowedSineDisturbance | None
    base_sensors: tuple[float, float, float]
    steps: int
    r_steps: int
    horizon: _Bounds
    threads: int | None = None  # unused: one sample runs on one core
    sensor_model: SensorModel = SensorModel()  # encoder resolution and filters, the same in every sample
    measured_indexes: bool = False  # indexes from the measured signals (sensors.indexes_from = "measured")
    #: the scenario's actuator fault ``(t_f, t_detect, joint)`` (``None``: none) and whether the controller
    #: switches to the recovery law; the ``fault_*`` draws replace its values per sample
    fault: tuple[float, float, int] | None = None
    switch: bool = True

    @property
    def m(self) -> int:
        return self.base_system.m

    @property
    def joints_per_arm(self) -> int:
        return self.base_system.arms[0].n

    @property
    def dt(self) -> float:
        return float(self.controller.dt)

    @property
    def t_r(self) -> float:
        return self.r_steps * self.dt

    @property
    def spatial(self) -> bool:
        return isinstance(self.base_system.obj, SpatialObject)

    def fingerprint(self) -> str:
        """SHA-256 of the controller (law, task, squeeze, nominal model), the base plant, the horizon and
        the base noise (resume check): every dataclass field that takes part in equality, recursively."""
        h = hashlib.sha256()
        _digest(h, (self.controller, self.base_system, self.base_disturbance, self.base_sensors, self.steps,
                    self.r_steps, tuple(self.horizon), self.fault, self.switch))
        return h.hexdigest()


def _digest(h, obj) -> None:
    """Feed a value into ``h``: arrays by bytes, dataclasses by their compared fields, in order."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(type(obj).__qualname__.encode())
        for f in dataclasses.fields(obj):
            if f.compare:
                _digest(h, getattr(obj, f.name))
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    elif isinstance(obj, (list, tuple)):
        h.update(f"[{len(obj)}".encode())
        for v in obj:
            _digest(h, v)
    elif isinstance(obj, dict):
        _digest(h, sorted(obj.items()))
    elif obj is None or isinstance(obj, (bool, int, float, str, np.generic)):
        h.update(repr(obj).encode())
    elif callable(obj):
        h.update(getattr(obj, "__qualname__", type(obj).__qualname__).encode())
    elif hasattr(obj, "__dict__"):
        h.update(type(obj).__qualname__.encode())
        _digest(h, {k: v for k, v in vars(obj).items() if not k.startswith("_")})
    else:
        h.update(json.dumps(repr(type(obj))).encode())


def sample_job(inputs, uncertainty: UncertaintySpec, seed: int) -> SampleJob:
    """The per-sample job of campaign inputs (:class:`coopmanip.campaign.runner.CampaignInputs`)."""
    from coopmanip.campaign.runner import base_fault, fault_recoveries, horizon_steps

    fault_recoveries(inputs, uncertainty)  # every joint that may fail is one whose failure the theory allows
    ctrl = inputs.controller
    _, steps, r_steps = horizon_steps(inputs)
    system = inputs.system
    if isinstance(system.obj, SpatialObject):
        check_spatial_uncertainty(uncertainty)
    rho, rate = _ratio_bounds(inputs, system.n)
    s = inputs.sensors
    return SampleJob(uncertainty=uncertainty, seed=int(seed), controller=ctrl, base_system=system,
                     base_disturbance=inputs.disturbance, base_sensors=(float(s.q), float(s.dq), float(s.h)),
                     steps=steps, r_steps=r_steps, sensor_model=inputs.sensor_model,
                     measured_indexes=inputs.measured_indexes,
                     horizon=_Bounds(rho, rate, int(inputs.substeps), float(inputs.max_speed)),
                     fault=base_fault(inputs), switch=bool(inputs.switch))


def _ratio_bounds(inputs, n: int) -> tuple[np.ndarray, np.ndarray]:
    """P and ν per error coordinate for the ρ/ν columns (module docstring): the inputs' own when they
    cover every coordinate; a quasi-LPV design scheduled on a subset (``controller.schedule`` of the
    resolved scenario) gives its bounds there and NaN (not scheduled, no ratio) elsewhere; otherwise
    the paper's P and ν per axis."""
    rho, rate = np.asarray(inputs.rho_bound, float), np.asarray(inputs.rate_bound, float)
    if rho.size == n:
        return rho, rate
    if n != 6:
        raise ValueError(f"rho_bound: {rho.size} values for an object with n = {n} DOF")
    controller = (inputs.scenario or {}).get("controller") or {}
    schedule = controller.get("schedule") if controller.get("kind") == "lpv" else None
    if schedule and len(schedule) == rho.size:
        full_rho, full_rate = np.full(n, np.nan), np.full(n, np.nan)
        where = [RATIO_NAMES[n].index(name) for name in schedule]
        full_rho[where], full_rate[where] = rho, rate
        return full_rho, full_rate
    return np.asarray(SPATIAL_RHO_BOUND), np.asarray(SPATIAL_RATE_BOUND)


def perturbed_plant(job: SampleJob, row: Mapping[str, Any]) -> Plant:
    """The true plant of one drawn row."""
    if job.spatial:
        system, disturbance = apply_spatial(row, job.base_system, job.base_disturbance)
    else:
        from coopmanip.campaign.runner import _zero_disturbance

        base = job.base_disturbance if job.base_disturbance is not None else _zero_disturbance(job.base_system.n_q)
        system, disturbance = apply(row, job.base_system, base)
    fault = None
    if job.fault is not None:
        t_f, _, joint = fault_values(row, job.fault)
        fault = ActuatorFault(joint, t_f)
    return Plant(system, disturbance=disturbance, substeps=job.horizon.substeps, max_speed=job.horizon.max_speed,
                 fault=fault)


def sample_switch(job: SampleJob, row: Mapping[str, Any], recoveries: dict):
    """The controller's response to the actuator fault of one drawn row (SPEC §7): the recovery law of the
    failing joint from ``t_f + t_detect`` (never, without a switch); ``None`` without a fault. ``recoveries``
    caches the recovery controllers by joint (one per chunk: each is a new nominal model)."""
    if job.fault is None:
        return None
    from coopmanip.controllers.faults import ControllerSwitch, recovery_controller

    t_f, delay, joint = fault_values(row, job.fault)
    if joint not in recoveries:
        recoveries[joint] = recovery_controller(job.controller, joint)
    return ControllerSwitch(recoveries[joint], t_f + delay if job.switch else math.inf)


def _failure(err: SimulationError) -> tuple[int, float]:
    """The ``status`` and ``fail_time`` columns of a sample whose run stopped (:class:`SimulationError`'s fields);
    an error without a status (a run refused before it starts) is not a sample's outcome: raised again."""
    if err.status is None:
        raise err
    return err.status, math.nan if err.time is None else err.time


def _row_indexes(job: SampleJob, arrays: Mapping[str, np.ndarray]) -> dict[str, float]:
    ix = performance_indexes(measured_arrays(arrays) if job.measured_indexes else arrays, t_r=job.t_r)
    k = job.r_steps + 1  # samples t_0 … t_r
    err = tracking_error(arrays["x_o"][:k], arrays["x_o_des"][:k], arrays["dx_o"][:k], arrays["dx_o_des"][:k])
    n = arrays["x_o"].shape[1]
    rate, rho = np.abs(err[:, :n]).max(axis=0), np.abs(err[:, n:]).max(axis=0)
    final = tracking_error(arrays["x_o"][-1:], arrays["x_o_des"][-1:], arrays["dx_o"][-1:], arrays["dx_o_des"][-1:])
    out = {"L2_x": ix.L2_x, "E_tau": ix.E_tau, "E_h_oS": ix.E_h_oS,
           "final_error": float(np.linalg.norm(final[0, n:]))}
    rho_r, rate_r = rho / job.horizon.rho_bound, rate / job.horizon.rate_bound
    for name, a, b in zip(RATIO_NAMES[n], rho_r, rate_r):
        out[f"rho_ratio_{name}"], out[f"rate_ratio_{name}"] = float(a), float(b)
    out["rho_ratio_max"], out["rate_ratio_max"] = float(np.nanmax(rho_r)), float(np.nanmax(rate_r))
    return out


def _rebuilt(system: CooperativeSystem) -> CooperativeSystem:
    """The same system with every arm made afresh from its value (for an arm from URDF, its Pinocchio
    model and data rebuilt from the URDF text: they are a scratch area, like Pinocchio's Data, and a
    copy that crossed a process boundary is not trusted)."""
    arms = tuple(dataclasses.replace(a) for a in system.arms)
    return CooperativeSystem(arms=arms, obj=system.obj, gravity=system.gravity, elbows=system.elbows)


#: The last job's rebuilt controller and base plant in this thread (their Pinocchio data are scratch areas,
#: one thread's each), by the job's fingerprint: a worker runs chunk after chunk of one campaign (one sample
#: each, by default), and rebuilds them once.
_ARRIVED = threading.local()


def _arrived(job: SampleJob) -> SampleJob:
    """``job`` with its controller's model and its base plant rebuilt where it runs (:func:`_rebuilt`), once per
    campaign in a thread (:data:`_ARRIVED`)."""
    key = job.fingerprint()
    if getattr(_ARRIVED, "key", None) != key:
        _ARRIVED.built = (dataclasses.replace(job.controller, system=_rebuilt(job.controller.system)),
                          _rebuilt(job.base_system))
        _ARRIVED.key = key
    controller, base_system = _ARRIVED.built
    return dataclasses.replace(job, controller=controller, base_system=base_system)


def run_sample_chunk(job: SampleJob, start: int, stop: int) -> pa.Table:
    """Samples ``start … stop − 1``: draw, perturb, simulate each (:func:`coopmanip.simulation.simulate`); one row each.

    Columns as the batched path's (:mod:`coopmanip.campaign.runner`), the ρ/ν ratios per error
    coordinate of the system (module docstring).
    """
    job = _arrived(job)
    table = draw(job.uncertainty, stop - start, job.seed, start, arms=job.m, joints=job.joints_per_arm)
    names = RATIO_NAMES[job.base_system.n]
    index_names = ("L2_x", "E_tau", "E_h_oS", "final_error", *(f"rho_ratio_{k}" for k in names),
                   *(f"rate_ratio_{k}" for k in names), "rho_ratio_max", "rate_ratio_max")
    cols: dict[str, list] = {k: [] for k in (*SENSOR_FIELDS, "status", "fail_time", *index_names, "lpv_valid")}
    recoveries: dict = {}
    for row in table.to_pylist():
        q, dq, h = sensor_sigmas(row, job.base_sensors)
        for key, value in zip(SENSOR_FIELDS, (q, dq, h)):
            cols[key].append(value)
        try:
            traj = simulate(perturbed_plant(job, row), job.controller, job.steps * job.dt,
                            sensors=SensorNoise(q=q, dq=dq, h=h), sensor_model=job.sensor_model,
                            seed=int(row["noise_seed"]), switch=sample_switch(job, row, recoveries))
        except SimulationError as err:
            status, t_fail = _failure(err)
            cols["status"].append(status)
            cols["fail_time"].append(t_fail)
            for key in index_names:
                cols[key].append(math.nan)
            cols["lpv_valid"].append(None)
            continue
        values = _row_indexes(job, traj.arrays())
        cols["status"].append(0)
        cols["fail_time"].append(math.nan)
        for key in index_names:
            cols[key].append(values[key])
        cols["lpv_valid"].append(bool(values["rho_ratio_max"] <= 1.0 and values["rate_ratio_max"] <= 1.0))
    for key, values in cols.items():
        if key in SENSOR_FIELDS and key in table.column_names:
            continue
        if key == "status":
            arr = pa.array(values, type=pa.int64())
        elif key == "lpv_valid":
            arr = pa.array(values, type=pa.bool_())
        else:
            arr = pa.array(values, type=pa.float64())
        table = table.append_column(key, arr)
    return table

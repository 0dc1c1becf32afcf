"""The whole scenario, :class:`Scenario`: its tables and the checks that span several of them
(sizes per joint and per DOF, the actuation the theory allows, faults, the run's length)."""

from __future__ import annotations

import copy
import math
from typing import Any

from pydantic import Field, field_validator, model_validator

from coopmanip.experiments.scenario_controller import ControllerSpec, PostureSpec, SqueezeSpec
from coopmanip.experiments.scenario_friction import SPATIAL_COULOMB, SPATIAL_VISCOUS
from coopmanip.experiments.scenario_plant import CompensationSpec, DisturbanceSpec, PlantSpec, SensorSpec
from coopmanip.experiments.scenario_system import SystemSpec
from coopmanip.experiments.scenario_task import FaultSpec, SimulationSpec, TaskSpec
from coopmanip.experiments.scenario_values import _Spec, _set
from coopmanip.files import plain_name
from coopmanip.model.objects import pitch_limit
from coopmanip.model.system import controllable_squeeze, position_controllable
from coopmanip.presets import PAPER_TASK_END, PAPER_TASK_START

def _spatial(data: Any) -> bool:
    """Whether raw scenario data describes arms from URDF (before validation)."""
    system = data.get("system") if isinstance(data, dict) else None
    arms = system.get("arms") if isinstance(system, dict) else None
    return isinstance(arms, list) and any(isinstance(a, dict) and "urdf" in a for a in arms)


def _weight_size(value) -> int | None:
    """The n of a design weight (``None``: a number, any n)."""
    if isinstance(value, tuple):
        return len(value)
    return None


class Scenario(_Spec):
    """One experiment: system, plant truth, task, disturbance, sensors, controller, run."""

    name: str | None = None
    description: str = ""
    seed: int = Field(0, ge=0, lt=2**63)
    system: SystemSpec = SystemSpec()
    plant: PlantSpec = PlantSpec()
    task: TaskSpec = TaskSpec()
    disturbance: DisturbanceSpec = DisturbanceSpec()
    sensors: SensorSpec = SensorSpec()
    compensation: CompensationSpec = CompensationSpec()
    controller: ControllerSpec
    squeeze: SqueezeSpec = SqueezeSpec()
    posture: PostureSpec = PostureSpec()
    simulation: SimulationSpec = SimulationSpec()
    #: ``[[faults]]``: actuator failures during the run (:class:`FaultSpec`; one per run).
    faults: list[FaultSpec] = Field(default_factory=list)
    #: ``[uncertainty]`` of robustness campaigns, carried as the raw table: a single run ignores it, and
    #: ``coopmanip campaign`` validates it (:func:`coopmanip.campaign.uncertainty.parse_uncertainty`,
    #: errors naming the field, e.g. ``uncertainty.link_mass.low``).
    uncertainty: dict[str, Any] | None = None

    @field_validator("name", mode="after")
    @classmethod
    def _plain_name(cls, name):
        if name is not None and not plain_name(name):
            raise ValueError(f"must be a plain name (letters, digits, '_', '.', '+', '-' and inner spaces, at most 100 "
                             f"characters, not starting with '.'): it names output files and folders; got {name!r}")
        return name

    @model_validator(mode="before")
    @classmethod
    def _spatial_defaults(cls, data):
        """Arms from URDF change four defaults: friction (:data:`SPATIAL_VISCOUS`, :data:`SPATIAL_COULOMB`),
        the disturbance kind ("effort") and friction compensation (off: that friction is an assumption,
        not a calibration); gravity is :class:`SystemSpec`'s."""
        if not _spatial(data):
            return data
        data = copy.deepcopy(data)
        for table, defaults in (("plant", {"viscous": SPATIAL_VISCOUS, "coulomb": SPATIAL_COULOMB}),
                                ("disturbance", {"kind": "effort"}), ("compensation", {"enabled": False})):
            part = data.setdefault(table, {})
            if isinstance(part, dict):
                for key, value in defaults.items():
                    part.setdefault(key, value)
        return data

    @model_validator(mode="after")
    def _consistent(self):
        n_q, n = self.system.n_q, self.system.n
        self._task_matches(n)
        for table, key in (("plant", "viscous"), ("plant", "coulomb"), ("plant", "deadzone"),
                           ("compensation", "viscous"), ("compensation", "coulomb")):
            v = getattr(getattr(self, table), key)
            if isinstance(v, tuple) and len(v) != n_q:
                raise ValueError(f"{table}.{key}: {len(v)} values for {n_q} joints; give one, or one per joint")
        nyquist = 0.5 / self.simulation.dt
        for key in ("velocity_filter", "wrench_filter"):
            f = getattr(self.sensors, key)
            if f is not None and f > nyquist:
                raise ValueError(f"sensors.{key}: {f:g} Hz is above the Nyquist frequency {nyquist:g} Hz of "
                                 f"simulation.dt = {self.simulation.dt:g} s; give a cutoff in (0, {nyquist:g}]")
        if self.simulation.t_r is not None and self.simulation.t_r > self.duration * (1 + 1e-12):
            raise ValueError(
                f"simulation.t_r: {self.simulation.t_r:g} s is beyond the simulated duration {self.duration:g} s"
            )
        at = getattr(self.controller, "evaluation_time", None)
        if at is not None and at > self.task.duration:
            raise ValueError(
                f"controller.evaluation_time: {at:g} s is beyond the task ({self.task.duration:g} s); "
                f"give a time in [0, {self.task.duration:g}]"
            )
        if self.simulation.dt > self.duration:
            key = "simulation.duration" if self.simulation.duration is not None else "task.duration"
            raise ValueError(f"simulation.dt: {self.simulation.dt:g} s is longer than the run ({key} = "
                             f"{self.duration:g} s)")
        self._fits_in_memory()
        if self.controller.kind == "hybrid" and not self.squeeze.enabled:
            raise ValueError(
                "controller.kind: 'hybrid' is computed torque plus squeeze control and needs squeeze.enabled = true; "
                "use kind = 'computed-torque' for position control alone"
            )
        self._controller_matches(n)
        self._faults_allowed(n)
        if self.disturbance.kind == "paper" and self.system.spatial:
            raise ValueError("disturbance.kind: 'paper' is τ_d1, τ_d2 of paper §6 for two 3-joint arms; with arms "
                             "from URDF use 'effort' (scaled to each joint's effort limit) or 'none'")
        if self.disturbance.kind == "effort" and not self.system.spatial:
            raise ValueError("disturbance.kind: 'effort' scales by the URDF effort limits of arms from URDF; planar "
                             "arms have none, use 'paper' or 'none'")
        n_p = sum(self.system.passive_mask)
        m = len(self.system.joints_per_arm)
        if not position_controllable(n, n_q - n_p):
            raise ValueError(
                f"system.passive: {n_p} passive joints leave {n_q - n_p} active for an object with {n} DOF; position "
                f"control needs at least {n} active joints (paper §2.3): make fewer joints passive"
            )
        if self.squeeze.enabled:
            n_e = controllable_squeeze(n, m, n_q - n_p, n_p)
            if n_e == 0:
                raise ValueError(
                    f"squeeze.enabled: no squeeze component can be controlled (n_e = 0 with {n_q - n_p} active "
                    f"joints, {n_p} passive, {m} arms); set squeeze.enabled = false"
                )
            for key in ("gain", "desired"):
                v = getattr(self.squeeze, key)
                if isinstance(v, tuple) and len(v) != n_e:
                    raise ValueError(
                        f"squeeze.{key}: {len(v)} values, but {n_e} squeeze components are controlled; "
                        f"give one, or {n_e}"
                    )
        return self

    def fault_joint(self) -> int | None:
        """The stacked index (arm 1's joints first) of the failing joint, or ``None``."""
        if not self.faults:
            return None
        f = self.faults[0]
        return sum(self.system.joints_per_arm[: f.arm - 1]) + f.joint - 1

    def _faults_allowed(self, n: int) -> None:
        """One fault, on an existing actuated joint, leaving a passive set the theory allows (n_a ≥ n;
        with squeeze control and a switch, n_e > 0: paper §2.3), within the scenario: at or before its end
        (the longer of the task and ``simulation.duration``), and detected by then where the controller
        switches. A fault after the end of a shortened run has no effect (a shortened run of a fault
        scenario runs without it)."""
        if not self.faults:
            return
        if len(self.faults) > 1:
            raise ValueError(f"faults: {len(self.faults)} tables; one actuator fault per run is supported")
        f, per_arm = self.faults[0], self.system.joints_per_arm
        end = max(self.task.duration, self.duration)
        if f.time > end:
            raise ValueError(f"faults[0].time: {f.time:g} s is after the end of the scenario ({end:g} s, the longer of "
                             f"task.duration and simulation.duration); give a time in [0, {end:g}]")
        if f.switch and f.time + f.detection_delay > end:
            raise ValueError(f"faults[0].detection_delay: {f.detection_delay:g} s puts the switch at "
                             f"{f.time + f.detection_delay:g} s, after the end of the scenario ({end:g} s); give a "
                             f"delay ≤ {end - f.time:g} s, or switch = false for a fault the controller never detects")
        if f.arm > len(per_arm):
            raise ValueError(f"faults[0].arm: {f.arm}, but the system has {len(per_arm)} arms (1-based)")
        if f.joint > per_arm[f.arm - 1]:
            raise ValueError(f"faults[0].joint: {f.joint}, but arm {f.arm} has {per_arm[f.arm - 1]} joints (1-based)")
        mask = list(self.system.passive_mask)
        j = self.fault_joint()
        if mask[j]:
            raise ValueError(f"faults[0]: joint {f.joint} of arm {f.arm} is already passive; a fault needs an "
                             f"actuated joint")
        mask[j] = True
        n_q, n_p, m = len(mask), sum(mask), len(per_arm)
        if not position_controllable(n, n_q - n_p):
            raise ValueError(f"faults[0]: after it only {n_q - n_p} joints are active for an object with {n} DOF; "
                             f"position control needs at least {n} (paper §2.3)")
        if self.squeeze.enabled and f.switch and controllable_squeeze(n, m, n_q - n_p, n_p) == 0:
            raise ValueError(f"faults[0]: after it no squeeze component can be controlled (n_e = 0 with {n_q - n_p} "
                             f"active joints); set squeeze.enabled = false or faults[0].switch = false")

    def _fits_in_memory(self) -> None:
        """The run's recorded arrays fit :data:`coopmanip.simulation.MAX_RECORDING_BYTES` (refused before any
        work, naming the fields that set the run's length)."""
        from coopmanip.simulation import SimulationError, control_steps

        key = "simulation.duration" if self.simulation.duration is not None else "task.duration"
        try:
            control_steps(self.duration, self.simulation.dt, n=self.system.n, n_q=self.system.n_q,
                          m=len(self.system.joints_per_arm))
        except SimulationError as err:
            raise ValueError(f"{key}, simulation.dt: {str(err).removeprefix('duration: ')}") from None

    def _task_matches(self, n: int) -> None:
        """The task's poses have the system's size and keep clear of the Euler singularity; planar
        defaults filled in."""
        t = self.task
        if t.waypoints is None and not self.system.spatial:
            _set(self, task=t.model_copy(update={"x_start": t.x_start or PAPER_TASK_START,
                                                 "x_end": t.x_end or PAPER_TASK_END}))
            t = self.task
        what = "x, y m, φ deg (planar arms)" if n == 3 else "x, y, z m, roll, pitch, yaw deg (arms from URDF)"
        if t.waypoints is None:
            for key in ("x_start", "x_end"):
                pose = getattr(t, key)
                if pose is None:
                    raise ValueError(f"task.{key}: required with arms from URDF ({what}), or give task.waypoints")
                if len(pose) != n:
                    raise ValueError(f"task.{key}: expected {n} numbers ({what}), got {len(pose)}")
        elif len(t.waypoints[0]) != n:
            raise ValueError(f"task.waypoints: expected poses of {n} numbers ({what}), got {len(t.waypoints[0])}")
        if n == 6:
            limit = 90.0 - t.pitch_margin  # the message's; the rule is the model's, in radians
            names = ["x_start", "x_end"] if t.waypoints is None else [f"waypoints[{i}]" for i in range(len(t.poses()))]
            for name, pose in zip(names, t.poses()):
                if abs(math.radians(pose[4])) > pitch_limit(math.radians(t.pitch_margin)):
                    raise ValueError(
                        f"task.{name}: pitch {pose[4]:g}° is within {t.pitch_margin:g}° of ±90°, where the "
                        f"Euler-rate map E(φ) is singular (SPEC §5); keep |pitch| ≤ {limit:g}° (or turn the object "
                        "frame)"
                    )

    def _controller_matches(self, n: int) -> None:
        c = self.controller
        keys = ("Q1", "Q2", "Q12", "R") if c.kind == "game" else ("kp", "kd") if c.kind in ("computed-torque",
                                                                                              "hybrid") else ()
        for key in keys:
            size = _weight_size(getattr(c, key))
            if size is not None and size != n:
                form = "a number, n numbers (the diagonal) or an n×n list" if c.kind == "game" else \
                    "a number or one per axis"
                raise ValueError(f"controller.{key}: {size} entries for an object with n = {n} DOF; give "
                                 f"{form.replace('n numbers', f'{n} numbers').replace('n×n', f'{n}×{n}')}")

    @property
    def duration(self) -> float:
        """Simulated duration (s): ``simulation.duration``, else the task's."""
        return self.simulation.duration if self.simulation.duration is not None else self.task.duration

    @property
    def t_r(self) -> float:
        """Index horizon (s): ``simulation.t_r``, else the task duration clipped to the run."""
        return self.simulation.t_r if self.simulation.t_r is not None else min(self.task.duration, self.duration)

    @property
    def underactuated(self) -> bool:
        return any(self.system.passive_mask)

    def resolved(self) -> dict:
        """The scenario as plain data with the defaulted duration and t_r filled in."""
        data = self.model_dump(mode="json")
        data["simulation"]["duration"] = self.duration
        data["simulation"]["t_r"] = self.t_r
        return data

"""When things happen in a scenario: the ``[task]`` path, the ``[simulation]`` run and its ``[[faults]]``."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from coopmanip.experiments.scenario_values import Pose, _Spec, _set
from coopmanip.model.objects import PITCH_MARGIN
from coopmanip.presets import PAPER_TASK_DURATION

#: The longest task (s). The build checks the whole path, one pose every 5 ms, however short the run
#: (:func:`coopmanip.experiments.build.check_task_path`): 120 001 poses at 600 s, under a minute of inverse
#: kinematics for the planar arms; at 10⁶ s (the range of other numbers) it would run for a day.
MAX_TASK_DURATION = 600.0
#: The shortest task (s): far shorter, the quintic's derivatives (∝ 1/T²) overflow.
MIN_TASK_DURATION = 1e-6


class TaskSpec(_Spec):
    """The desired object path; poses in m and degrees.

    A straight line ``x_start`` → ``x_end`` with quintic timing over ``duration`` (paper §6;
    planar default the paper's), or ``waypoints`` (the first is the start) reached at
    ``times`` (default evenly spaced over ``duration``; the last is ``duration``), one quintic
    segment each, passing the interior waypoints (``timing = "through"``) or stopping at
    them (``"stop"``): :class:`coopmanip.task.WaypointTask`. ``min_sigma``: the smallest
    arm-Jacobian singular value accepted along the path; ``pitch_margin`` (deg): how close
    the object's pitch may come to ±90°, where the Euler-rate map is singular (SPEC §5).
    """

    x_start: Pose | None = None
    x_end: Pose | None = None
    waypoints: list[Pose] | None = None
    times: list[float] | None = None
    timing: Literal["through", "stop"] = "through"
    duration: float = Field(PAPER_TASK_DURATION, ge=MIN_TASK_DURATION, le=MAX_TASK_DURATION)
    min_sigma: float = Field(0.03, ge=0)
    pitch_margin: float = Field(math.degrees(PITCH_MARGIN), gt=0, lt=90)

    @model_validator(mode="after")
    def _line_or_waypoints(self):
        if self.waypoints is None:
            if self.times is not None:
                raise ValueError("times: only with waypoints (a straight line takes duration)")
            return self
        if self.x_start is not None or self.x_end is not None:
            raise ValueError("waypoints: give either x_start and x_end (a straight line) or waypoints, not both")
        k = len(self.waypoints)
        if k < 2:
            raise ValueError(f"waypoints: need at least 2 poses (the first is the start), got {k}")
        if any(len(p) != len(self.waypoints[0]) for p in self.waypoints):
            raise ValueError(f"waypoints: every pose needs the same size, got {[len(p) for p in self.waypoints]}")
        if self.times is None:
            _set(self, times=[self.duration * i / (k - 1) for i in range(k)])
            return self
        t = self.times
        if len(t) != k:
            raise ValueError(f"times: {len(t)} times for {k} waypoints; give one per waypoint")
        if t[0] != 0 or any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"times: must start at 0 and increase strictly, got {t}")
        if not math.isclose(t[-1], self.duration, rel_tol=1e-12):
            raise ValueError(f"times: the last waypoint's time {t[-1]:g} s must be the task's duration "
                             f"{self.duration:g} s; set duration = {t[-1]:g}")
        return self

    def poses(self) -> list[tuple[float, ...]]:
        """The path's given poses: the line's two ends or the waypoints."""
        return list(self.waypoints) if self.waypoints is not None else [p for p in (self.x_start, self.x_end) if p]


class SimulationSpec(_Spec):
    """Sampling period, simulated duration, index horizon (defaults: the task's) and the plant's RK4
    substeps per period (``"auto"``: :func:`coopmanip.plant.choose_plant_step`'s rule)."""

    dt: float = Field(0.001, gt=0, le=0.1)
    duration: float | None = Field(None, gt=0)
    t_r: float | None = Field(None, gt=0)
    plant_substeps: Any = "auto"

    @field_validator("plant_substeps", mode="before")
    @classmethod
    def _substeps(cls, value):
        from coopmanip.plant import check_substeps

        return check_substeps(value, field=None)


class FaultSpec(_Spec):
    """An actuator failure while the arms hold the object (SPEC §7), one ``[[faults]]`` table.

    From ``time`` the actuator of ``joint`` of ``arm`` (both 1-based) delivers no torque (the
    joint is free, its encoder still reads; torques are held between control instants, so
    the fault acts from the first instant at or after ``time``). The controller detects it
    ``detection_delay`` later and switches to the underactuated law for the new passive set
    (eq. 11, the squeeze law on λ_Sc); ``switch = false``: it never does.
    """

    time: float = Field(ge=0.0)
    arm: int = Field(ge=1)
    joint: int = Field(ge=1)
    detection_delay: float = Field(0.02, ge=0.0)
    switch: bool = True

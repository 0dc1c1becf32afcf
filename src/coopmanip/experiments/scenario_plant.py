"""The plant truth of a scenario and what the controllers measure and estimate: the ``[plant]``,
``[disturbance]``, ``[sensors]`` and ``[compensation]`` tables."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from coopmanip.experiments.scenario_friction import (
    DEFAULT_COMPENSATION_COULOMB,
    DEFAULT_COMPENSATION_VISCOUS,
    DEFAULT_COULOMB,
    DEFAULT_VISCOUS,
)
from coopmanip.experiments.scenario_values import PerJoint, _Spec
from coopmanip.model.interface import DEFAULT_COULOMB_VELOCITY


class PlantSpec(_Spec):
    """The simulated robot ("the truth"): friction, actuator deadzone and parameter error (SPEC §1, §6).

    ``passive_viscous`` / ``passive_coulomb`` replace the friction of the passive joints
    (unset: the joint's value of ``viscous`` / ``coulomb``). Friction defaults: the planar
    calibration (:data:`DEFAULT_COULOMB`), or for arms from URDF :data:`SPATIAL_VISCOUS` and
    :data:`SPATIAL_COULOMB`. With arms from URDF the scale factors multiply every link's mass
    and inertia tensor in the URDF text.
    """

    viscous: PerJoint = DEFAULT_VISCOUS
    coulomb: PerJoint = DEFAULT_COULOMB
    passive_viscous: float | None = Field(None, ge=0)
    passive_coulomb: float | None = Field(None, ge=0)
    coulomb_velocity: float = Field(DEFAULT_COULOMB_VELOCITY, gt=0)
    deadzone: PerJoint = 0.0
    mass_scale: float = Field(1.1, gt=0, le=10)
    inertia_scale: float = Field(1.1, gt=0, le=10)
    object_mass_scale: float = Field(1.2, gt=0, le=10)


class DisturbanceSpec(_Spec):
    """Joint torque disturbance, windowed sines on every joint (passive ones too).

    ``"paper"``: τ_d1, τ_d2 of paper §6 (two 3-joint arms); ``"effort"``: the same windowed
    sines scaled to the robot, amplitudes 1 % of each joint's URDF effort limit
    (:func:`coopmanip.experiments.build.effort_disturbance`; the default with arms from URDF);
    ``"none"``. ``scale`` multiplies the amplitudes.
    """

    kind: Literal["paper", "effort", "none"] = "paper"
    scale: float = Field(1.0, ge=0)


class SensorSpec(_Spec):
    """Sensor noise (standard deviations, 0: none), encoder resolution, sensor filters and
    where the indexes come from (:class:`coopmanip.simulation.SensorModel`; unset: ideal)."""

    q: float = Field(0.0, ge=0)
    dq: float = Field(0.0, ge=0)
    h: float = Field(0.0, ge=0)
    encoder_counts: int | None = Field(None, ge=16, le=2**30)
    velocity_filter: float | None = Field(None, gt=0)
    wrench_filter: float | None = Field(None, gt=0)
    indexes_from: Literal["plant", "measured"] = "plant"


class CompensationSpec(_Spec):
    """The controller's friction feedforward (:mod:`coopmanip.controllers.compensation`): the estimate
    of each joint's Coulomb (N m) and viscous (N m s/rad) friction, on the desired or the measured joint
    velocity; zero at passive joints. Defaults: the calibrated compensated level (SPEC §6)."""

    enabled: bool = True
    coulomb: PerJoint = DEFAULT_COMPENSATION_COULOMB
    viscous: PerJoint = DEFAULT_COMPENSATION_VISCOUS
    coulomb_velocity: float = Field(DEFAULT_COULOMB_VELOCITY, gt=0)
    velocity: Literal["desired", "measured"] = "desired"

"""A scenario refuses by the model's rules, not by copies of them: the pitch margin, the squeeze components
n_e and the n_a ≥ n rule (paper §2.3), one joint per object DOF, one grasp per arm, the elbow branches, the
box inertia and the Coulomb band. Each case checks the scenario against the model function that decides it."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from coopmanip.experiments.scenario import (
    CompensationSpec,
    ObjectSpec,
    PlantSpec,
    ScenarioError,
    load_scenario,
    parse_scenario,
)
from coopmanip.model.arm import Arm
from coopmanip.model.interface import DEFAULT_COULOMB_VELOCITY, KinematicsError
from coopmanip.model.objects import RigidObject, box_inertia, check_pitch_margin
from coopmanip.model.system import CooperativeSystem, SystemError_
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.model.ur5e import BOX_MASS, BOX_SIZE, box_object
from coopmanip.model.urdf import UrdfArm


def _refusal(name: str, overrides) -> str | None:
    try:
        load_scenario(name, overrides)
    except ScenarioError as err:
        return str(err)
    return None


# --- the pitch margin (SPEC §5): coopmanip.model.objects.pitch_limit ---------------------------------------


@settings(max_examples=60, deadline=None)
@given(margin=st.integers(1, 899).map(lambda k: k / 10), side=st.sampled_from([1.0, -1.0]),
       offset=st.sampled_from([0.0, 1e-9, -1e-9, 0.05, -0.05]))
@example(margin=0.6, side=1.0, offset=0.0)  # 89.4°: beyond the limit in radians, on it in degrees
@example(margin=10.0, side=-1.0, offset=0.0)  # the default margin, on its limit
def test_the_scenario_refuses_a_pitch_exactly_where_the_model_does(margin, side, offset):
    """A waypoint's pitch on (or just beside) the margin's limit: the scenario refuses it where
    :func:`check_pitch_margin`, the rule the build and the controllers apply in radians, refuses it."""
    pitch = side * (90.0 - margin) + offset
    waypoints = [[0.55, 0.0, 0.35, 0.0, 0.0, 0.0], [0.58, 0.04, 0.4, 0.0, pitch, 0.0], [0.6, 0.06, 0.37, 0.0, 0.0, 0.0]]
    message = _refusal("ur5e-full-game", [f"task.pitch_margin={margin!r}", f"task.waypoints={waypoints!r}"])
    pose = np.radians([0.0, 0.0, 0.0, 0.0, pitch, 0.0])
    try:
        check_pitch_margin(pose, margin=math.radians(margin))
        model_refuses = False
    except KinematicsError:
        model_refuses = True
    assert (message is not None) == model_refuses, (margin, pitch, message)
    if message is not None:
        assert "task.waypoints[1]: pitch" in message and "(with --set)" in message, message


# --- n_a ≥ n and n_e (paper §2.3): coopmanip.model.system.position_controllable, controllable_squeeze -----


@pytest.mark.parametrize("passive", [p for k in range(7) for p in itertools.combinations(range(6), k)])
def test_the_scenario_controls_as_many_squeeze_components_as_the_system(passive):
    """Every passive set of the two UArm II arms: the scenario refuses it where the system has n_a < n, refuses
    squeeze control where the system's n_e is 0, and otherwise takes exactly n_e squeeze gains."""
    pairs = [[j // 3 + 1, j % 3 + 1] for j in passive]
    overrides = [f"system.passive={pairs}"]
    base = uarm2_system()
    arms = tuple(dataclasses.replace(a, passive=tuple(i * 3 + j in passive for j in range(3)))
                 for i, a in enumerate(base.arms))
    try:
        system = CooperativeSystem(arms=arms, obj=base.obj, elbows=base.elbows)
    except SystemError_:  # n_a < n: position control impossible
        message = _refusal("uarm2-full-game", overrides)
        assert message is not None and "system.passive:" in message and "at least 3 active" in message, message
        return
    n_e = system.n_e
    if n_e == 0:
        message = _refusal("uarm2-full-game", overrides)
        assert message is not None and "squeeze.enabled: no squeeze component" in message, message
        assert _refusal("uarm2-full-game", overrides + ["squeeze.enabled=false"]) is None
        return
    assert _refusal("uarm2-full-game", overrides + [f"squeeze.gain={[0.9] * n_e}"]) is None
    message = _refusal("uarm2-full-game", overrides + [f"squeeze.gain={[0.9] * (n_e + 1)}"])
    assert message is not None and f"but {n_e} squeeze components are controlled" in message, message


# --- the system's structure: coopmanip.model.system.check_arm_joints, check_grasp_count, check_elbows ----

_LINK = {"lengths": [0.2], "masses": [1.0], "com": [0.1], "inertias": [0.01]}


def _planar_arm(n: int) -> dict:
    return {k: v * n for k, v in _LINK.items()}


def _planar(arms: list[int], grasps: int, **system) -> dict:
    return {"controller": {"kind": "game"},
            "system": {"arms": [_planar_arm(n) for n in arms],
                       "object": {"mass": 1.0, "inertia": 0.01,
                                  "grasps": [[0.1 * i, 0.0, 90.0] for i in range(grasps)]}, **system}}


def _model_refusal(arms: list[int], grasps: int, elbows=()) -> str:
    planar = [Arm(**_planar_arm(n), base=(0.0, 0.0, 0.0)) for n in arms]
    obj = RigidObject(1.0, 0.01, grasps=tuple((0.1 * i, 0.0, np.pi / 2) for i in range(grasps)))
    with pytest.raises(SystemError_) as err:
        CooperativeSystem(arms=tuple(planar), obj=obj, elbows=elbows)
    return str(err.value)


@pytest.mark.parametrize("arms", [[2, 1], [3, 4], [1, 2, 3]])
def test_a_planar_arm_without_three_joints_is_refused_as_the_system_refuses_it(arms):
    """Two arms of 2 and 1 joints leave n_a = n = 3: before, the scenario loaded (and, with squeeze control,
    would have blamed squeeze.enabled); the system's joint rule refuses it, naming the arm, with its words."""
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_planar(arms, len(arms)))
    assert str(err.value) == f"scenario: system.{_model_refusal(arms, len(arms))}"
    first = next(i for i, n in enumerate(arms) if n != 3)
    assert str(err.value).startswith(f"scenario: system.arms[{first}]: has {arms[first]} joints")


@pytest.mark.parametrize("arms, grasps", [([3], 2), ([3, 3], 1), ([3, 3], 3)])
def test_a_grasp_count_is_refused_in_the_systems_words(arms, grasps):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_planar(arms, grasps))
    assert str(err.value) == f"scenario: system.{_model_refusal(arms, grasps)}"
    assert "system.object.grasps:" in str(err.value)


def test_elbows_are_refused_in_the_systems_words():
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_planar([3, 3], 2, elbows=[1]))
    assert str(err.value) == f"scenario: system.{_model_refusal([3, 3], 2, elbows=(1,))}"
    assert parse_scenario(_planar([3, 3], 2, elbows=[1, -1])).system.elbows == [1, -1]


# --- the box inertia and the Coulomb band -------------------------------------------------------------------


def test_box_inertia_is_the_integral_over_the_box():
    """Oracle: ``I_xx = ρ ∫ (y² + z²) dV`` by the midpoint rule on a 400-point grid per axis (error
    ~ (h/size)² / 12 ≈ 5e-7 relative); the scenario's ``size`` and the bundled box take that inertia."""
    mass, size = 1.5, (0.2, 0.3, 0.15)
    grids = [((np.arange(400) + 0.5) / 400 - 0.5) * s for s in size]
    second = [float(np.mean(g * g)) for g in grids]  # ∫ u² du / s = the mean of u² over the side
    expected = np.diag([mass * (second[1] + second[2]), mass * (second[0] + second[2]),
                        mass * (second[0] + second[1])])
    np.testing.assert_allclose(box_inertia(mass, size), expected, rtol=1e-5)
    spec = ObjectSpec(mass=mass, size=list(size), grasps=[[0.1, 0, 0, 0, 0, 0], [-0.1, 0, 0, 0, 0, 0]])
    assert np.array_equal(np.array(spec.inertia_tensor()), box_inertia(mass, size))
    assert np.array_equal(box_object().inertia, box_inertia(BOX_MASS, BOX_SIZE))


def test_every_friction_default_takes_the_models_coulomb_band():
    urdf_default = next(f.default for f in dataclasses.fields(UrdfArm) if f.name == "coulomb_velocity")
    arm_default = next(f.default for f in dataclasses.fields(Arm) if f.name == "coulomb_velocity")
    assert (PlantSpec().coulomb_velocity == CompensationSpec().coulomb_velocity == urdf_default == arm_default
            == DEFAULT_COULOMB_VELOCITY)

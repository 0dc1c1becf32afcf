"""One rule chooses the engine (:func:`coopmanip.simulation.choose_engine`), and every task kind runs
as given or is refused with one line; Newton IK's refusals name the pose."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.controllers.laws import ComputedTorqueLaw
from coopmanip.model.interface import KinematicsError, newton_inverse_kinematics
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import Plant
from coopmanip.presets import paper_task
from coopmanip.simulation import choose_engine, compiled_engine_refusal, simulate
from coopmanip.task import WaypointTask

#: A planar waypoint path over 0.4 s whose middle pose lies 10 mm off the straight start-to-end line
#: (inside the UArm II pair's workspace: the paper's path region, SPEC §1).
WAYPOINTS = ((0.20, 0.35, 0.0), (0.23, 0.36, 0.0), (0.24, 0.37, 0.0))
TIMES = (0.0, 0.2, 0.4)


def _controller(task):
    system = uarm2_system()
    law = ComputedTorqueLaw(np.full(3, 400.0), np.full(3, 40.0))
    return system, CooperativeController(system, task, law, SqueezeLaw(0.9, 0.0), dt=1e-3)


def test_singular_jacobian_at_a_newton_iterate_is_a_kinematics_error_naming_the_pose():
    """A Jacobian that is singular at the seed: the refusal is KinematicsError with the pose in its text
    (it was a NameError from a renamed helper)."""
    with pytest.raises(KinematicsError, match=r"tip pose \(0\.1000, 0\.2000, 17\.19°\) not reached.*singular"):
        newton_inverse_kinematics(lambda q: np.ones(3), lambda q: np.zeros((3, 3)), np.zeros(3), (0.1, 0.2, 0.3))


def test_the_engine_rule_for_each_system_and_task_kind():
    system, straight = _controller(paper_task())
    assert compiled_engine_refusal(system, straight) is None
    assert choose_engine(system, straight) == "compiled"
    _, waypoints = _controller(WaypointTask(WAYPOINTS, TIMES))
    assert "QuinticTask" in compiled_engine_refusal(system, waypoints)
    assert choose_engine(system, waypoints) == "reference"


@pytest.mark.slow
def test_a_planar_waypoint_task_runs_as_given_by_default_and_the_compiled_engine_refuses_it():
    """simulate() without an engine tracks the waypoint path it records (it tracked the straight line
    from start to end, 10 mm off at the middle waypoint here, without a word). Computed torque with
    poles at 20 s⁻¹ on the nominal plant: the tracking error stays far below the 10 mm that separates
    the two paths (measured ≈ 0.1 mm; tolerance 1 mm). Asking for the compiled engine is one line."""
    task = WaypointTask(WAYPOINTS, TIMES)
    system, ctl = _controller(task)
    traj = simulate(Plant(system), ctl, 0.4)
    expected = np.array([task.reference(t)[0] for t in traj.t])
    np.testing.assert_allclose(traj.x_o_des, expected, atol=1e-12)
    mid = np.argmin(np.abs(traj.t - 0.2))
    np.testing.assert_allclose(traj.x_o_des[mid], WAYPOINTS[1], atol=1e-12)
    assert np.abs(traj.x_o[:, :2] - traj.x_o_des[:, :2]).max() < 1e-3
    with pytest.raises(ValueError, match=r"^engine='compiled': .*QuinticTask.*WaypointTask"):
        simulate(Plant(system), ctl, 0.4, engine="compiled")

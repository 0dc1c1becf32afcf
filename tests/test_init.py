"""``coopmanip init``: a scenario for the user's own robot that runs the first time; bad input refused
in one line, exit 2, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import coopmanip
from helpers import BUG, cli, robots_dir
from coopmanip.experiments.scenario import load_scenario

UR5E = Path(coopmanip.__file__).parent / "robots" / "ur5e.urdf"



def _init_and_run(tmp_path, urdf: Path, tip: str, *extra):
    out = tmp_path / "mine.toml"
    code, stdout, err = cli(["init", "--urdf", urdf, "--tip", tip, "--out", out, *extra])
    assert code == 0, err
    assert out.is_file() and f"wrote {out}" in stdout
    scenario = load_scenario(out)
    assert scenario.controller.kind == "game" and scenario.controller.error_poles == (10.0, 50.0)
    assert scenario.disturbance.kind == "effort"
    assert all(a.q_home is not None for a in scenario.system.arms)
    run_dir = tmp_path / "run"
    code, _, err = cli(["run", out, "--out", run_dir, "-q", "--set", "simulation.duration=0.2"])
    assert code == 0, err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary  # the run's record was written
    return scenario


@pytest.mark.slow
def test_init_for_the_bundled_ur5e_runs_the_first_time(tmp_path):
    scenario = _init_and_run(tmp_path, UR5E, "tool0")
    assert len(scenario.system.arms) == 2


@pytest.mark.slow
@pytest.mark.parametrize("file, tip, arms", [("ur_description/urdf/ur5_robot.urdf", "tool0", "2"),
                                             ("ur_description/urdf/ur10_robot.urdf", "tool0", "3")])
def test_init_for_stock_universal_robots_runs_the_first_time(tmp_path, file, tip, arms):
    scenario = _init_and_run(tmp_path, robots_dir() / file, tip, "--arms", arms)
    assert len(scenario.system.arms) == int(arms)


def _refused(tmp_path, argv, field: str, out: Path | None = None):
    before = sorted(p.name for p in tmp_path.iterdir())
    code, stdout, err = cli(["init", *argv])
    assert code == 2 and not stdout, err
    assert len(err.strip().splitlines()) == 1 and field in err and BUG not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "nothing written"


@pytest.mark.parametrize("arms", ["0", "1", "100", "-2"])
def test_init_refuses_arm_counts(tmp_path, arms):
    _refused(tmp_path, ["--urdf", UR5E, "--tip", "tool0", "--arms", arms, "--out", tmp_path / "s.toml"], "--arms")


def test_init_refuses_a_missing_urdf(tmp_path):
    _refused(tmp_path, ["--urdf", tmp_path / "nope.urdf", "--tip", "tool0", "--out", tmp_path / "s.toml"], "--urdf")


def test_init_refuses_a_file_that_is_not_urdf(tmp_path):
    (tmp_path / "robot.urdf").write_text("not xml")
    _refused(tmp_path, ["--urdf", tmp_path / "robot.urdf", "--tip", "tool0", "--out", tmp_path / "s.toml"], "--urdf")


def test_init_refuses_an_unknown_frame(tmp_path):
    _refused(tmp_path, ["--urdf", UR5E, "--tip", "no_such_frame", "--out", tmp_path / "s.toml"], "--tip")


def test_init_refuses_a_frame_without_six_joints(tmp_path):
    _refused(tmp_path, ["--urdf", UR5E, "--tip", "forearm_link", "--out", tmp_path / "s.toml"], "--tip")


def test_init_refuses_an_out_path_it_cannot_write(tmp_path):
    (tmp_path / "a_file").write_text("x")
    _refused(tmp_path, ["--urdf", UR5E, "--tip", "tool0", "--out", tmp_path / "a_file" / "s.toml"], "--out")
    _refused(tmp_path, ["--urdf", UR5E, "--tip", "tool0", "--out", tmp_path / "missing" / "s.toml"], "--out")
    _refused(tmp_path, ["--urdf", UR5E, "--tip", "tool0", "--out", tmp_path], "--out")


def test_init_refuses_an_existing_file_without_force(tmp_path):
    out = tmp_path / "s.toml"
    out.write_text("mine")
    _refused(tmp_path, ["--urdf", UR5E, "--tip", "tool0", "--out", out], "--force")
    assert out.read_text() == "mine"


def test_init_refuses_a_bar_for_more_than_two_arms(tmp_path):
    _refused(tmp_path, ["--urdf", UR5E, "--tip", "tool0", "--arms", "3", "--object", "bar", "--out",
                        tmp_path / "s.toml"], "--object")


@pytest.mark.slow
def test_init_force_replaces_and_writes_a_bar_scenario(tmp_path):
    out = tmp_path / "s.toml"
    out.write_text("mine")
    code, _, err = cli(["init", "--urdf", UR5E, "--tip", "tool0", "--object", "bar", "--out", out, "--force"])
    assert code == 0, err
    scenario = load_scenario(out)
    assert scenario.system.object.size == (0.6, 0.05, 0.05) or list(scenario.system.object.size) == [0.6, 0.05, 0.05]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"], "no temporary file left"

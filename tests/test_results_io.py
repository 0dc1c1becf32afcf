"""Run directories (SPEC §4): exact layout, plain data, atomic writes, faithful round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

import coopmanip.io.results as results
from coopmanip.experiments.indexes import performance_indexes
from coopmanip.experiments.run import run_scenario
from coopmanip.experiments.scenario import load_scenario
from coopmanip.io.results import (
    TRAJECTORY_ARRAYS,
    ResultsError,
    load_run,
    model_dict,
    to_jsonable,
    write_run,
)

ARM_KEYS = {"base", "lengths", "masses", "com", "inertias", "passive", "viscous_friction", "coulomb_friction",
            "coulomb_velocity"}


@pytest.fixture(scope="module")
def result():
    return run_scenario(load_scenario("uarm2-under-game", ["simulation.duration=0.05"]))


@pytest.fixture(scope="module")
def saved(result, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    written = write_run(result, out, figures=False)
    assert written.path == out
    return out


def test_run_directory_holds_exactly_the_spec_files(saved):
    # the SPEC §4 files and the record that proves the folder coopmanip's (coopmanip.files.OUTPUT_RECORD)
    assert sorted(p.name for p in saved.iterdir()) == [".coopmanip-output.json", "model.json", "summary.json",
                                                       "trajectory.npz"]
    assert not [p for p in saved.parent.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_trajectory_is_plain_arrays_with_spec_names_and_shapes(saved, result):
    with np.load(saved / "trajectory.npz", allow_pickle=False) as npz:
        assert sorted(npz.files) == sorted(TRAJECTORY_ARRAYS)
        N = npz["t"].shape[0]
        shapes = {k: npz[k].shape for k in npz.files}
        assert all(npz[k].dtype == np.float64 for k in npz.files)
    assert N == 51
    assert shapes["x_o"] == shapes["dx_o_des"] == (N, 3)
    assert shapes["q"] == shapes["tau"] == shapes["tau_d"] == (N, 6)
    assert shapes["h"] == (N, 2, 3) and shapes["h_oS"] == (N, 6)
    back = load_run(saved).arrays
    for k in TRAJECTORY_ARRAYS:
        assert np.array_equal(back[k], result.arrays[k]), k
    assert not back["tau"][:, 0].any()  # passive joint 1 of arm 1: zero commanded torque


def test_model_json_follows_the_spec_schema(saved, result):
    model = json.loads((saved / "model.json").read_text())
    assert set(model) == {"plant", "nominal"}
    for part in model.values():
        assert set(part) == {"arms", "object", "gravity"}
        assert all(set(a) == ARM_KEYS for a in part["arms"])
        assert set(part["object"]) == {"mass", "inertia", "grasps"}
    plant, nominal = model["plant"], model["nominal"]
    assert plant["arms"][0]["passive"] == [True, False, False]
    assert plant["object"]["mass"] == pytest.approx(1.2 * nominal["object"]["mass"])  # parameter error
    assert nominal["arms"][0]["coulomb_friction"] == [0.0, 0.0, 0.0]
    assert plant["arms"][0]["coulomb_friction"] == list(result.truth.arms[0].coulomb)
    assert nominal["object"]["grasps"][0][2] == pytest.approx(np.pi / 2)  # radians in model.json
    assert model_dict(result.nominal) == nominal


def test_summary_records_what_reproduces_the_run(saved, result):
    summary = json.loads((saved / "summary.json").read_text())
    for key in ("scenario", "configuration", "controller", "synthesis", "indexes", "t_r", "lpv_validity", "seed",
                "versions", "resolved_scenario"):
        assert key in summary, key
    assert summary["scenario"] == "uarm2-under-game"
    assert summary["configuration"]["actuation"] == "underactuated"
    assert summary["configuration"]["passive_joints"] == [[1, 1]]
    assert summary["synthesis"]["T11"][0][0] == pytest.approx(1.0328, abs=1e-4)  # SPEC §2 reference value
    assert summary["versions"]["coopmanip"] and summary["versions"]["numpy"]
    assert summary["resolved_scenario"]["simulation"]["duration"] == 0.05
    assert summary["indexes"] == pytest.approx(
        {"L2_x": result.indexes.L2_x, "E_tau": result.indexes.E_tau, "E_h_oS": result.indexes.E_h_oS}, rel=0, abs=0)


def test_saved_run_can_be_re_reported(saved):
    run = load_run(saved)
    ix = performance_indexes(run.arrays, t_r=run.summary["t_r"])
    assert ix.L2_x == run.summary["indexes"]["L2_x"]
    assert ix.E_tau == run.summary["indexes"]["E_tau"]
    assert ix.E_h_oS == run.summary["indexes"]["E_h_oS"]


def test_resolved_scenario_reloads_to_the_same_scenario(saved, result, tmp_path):
    from coopmanip.experiments.scenario import parse_scenario

    resolved = load_run(saved).summary["resolved_scenario"]
    assert parse_scenario(resolved).resolved() == result.scenario.resolved()


def test_a_failure_while_writing_leaves_no_directory(result, tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(results, "write_json", boom)
    with pytest.raises(OSError, match="disk full"):
        write_run(result, tmp_path / "out", figures=False)
    assert list(tmp_path.iterdir()) == []


def test_existing_directory_is_refused_unless_forced(result, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(ResultsError, match="not empty"):
        write_run(result, out, figures=False)
    with pytest.raises(ResultsError, match="not a folder coopmanip wrote"):  # --force deletes only our own output
        write_run(result, out, figures=False, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    (out / "keep.txt").unlink()
    write_run(result, out, figures=False)
    inode = out.stat().st_ino
    write_run(result, out, figures=False, overwrite=True)  # a run directory is replaced, once the new one is complete
    assert out.stat().st_ino != inode and (out / "summary.json").exists()
    (out / "extra.txt").write_text("x")  # a file of the user's in it: the folder is no longer coopmanip's to delete
    with pytest.raises(ResultsError, match=r"extra\.txt \(coopmanip did not write it\)"):
        write_run(result, out, figures=False, overwrite=True)
    assert (out / "extra.txt").read_text() == "x"
    (out / "extra.txt").unlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    empty = tmp_path / "empty"
    empty.mkdir()
    write_run(result, empty, figures=False)  # an empty folder is fine
    assert (empty / "trajectory.npz").exists()


def test_figures_are_written_when_the_figures_module_is_there(result, tmp_path):
    written = write_run(result, tmp_path / "with-figures")
    pngs = sorted(p.name for p in (tmp_path / "with-figures" / "figures").glob("*.png"))
    if written.warnings:  # the figures module is optional for this layer
        assert "figures skipped" in written.warnings[0]
    else:
        assert pngs and len(pngs) == len(written.figures)
        assert json.loads((tmp_path / "with-figures" / "summary.json").read_text())["figures"]


def test_load_run_refuses_what_is_not_a_run(tmp_path, saved):
    with pytest.raises(ResultsError, match="no such run directory"):
        load_run(tmp_path / "absent")
    (tmp_path / "d").mkdir()
    with pytest.raises(ResultsError, match="no summary.json"):
        load_run(tmp_path / "d")
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("summary.json", "model.json", "trajectory.npz"):
        (bad / name).write_bytes((saved / name).read_bytes())
    (bad / "summary.json").write_text("{not json")
    with pytest.raises(ResultsError, match="cannot read"):
        load_run(bad)


def test_pickled_arrays_are_refused(tmp_path, saved):
    bad = tmp_path / "pickled"
    bad.mkdir()
    for name in ("summary.json", "model.json"):
        (bad / name).write_bytes((saved / name).read_bytes())
    arrays = {k: np.zeros(2) for k in TRAJECTORY_ARRAYS}
    arrays["t"] = np.array([{"evil": 1}], dtype=object)
    np.savez(bad / "trajectory.npz", **arrays)
    with pytest.raises(ResultsError, match="cannot read"):
        load_run(bad)


def test_to_jsonable_is_strict_json():
    data = to_jsonable({"a": np.float64(1.5), "b": np.arange(3), "c": (np.bool_(True), float("nan")), "d": None})
    assert data == {"a": 1.5, "b": [0, 1, 2], "c": [True, None], "d": None}
    json.dumps(data, allow_nan=False)
    with pytest.raises(TypeError):
        to_jsonable({"x": object()})

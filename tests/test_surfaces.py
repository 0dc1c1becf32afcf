"""The scenario surfaces as a user meets them: every bundled scenario through every command, indexed ``--set``
keys, bad input on the spatial object, the faults, the rig's sensors and the size of a quasi-LPV synthesis, and
what ``run --force`` may delete.

Every refusal is one line on stderr naming the field (or the time), exit status 2, nothing written. The property
tests draw whole tables (``[[faults]]``, ``[sensors]``, ``[system.object]``) and indexed keys, and predict from the
documented rules (the theory's, where there is one) whether each draw is valid.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from helpers import BUG, cli, one_error_line
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from coopmanip.experiments.calibration import CalibrationError, calibrate_friction
from coopmanip.experiments.scenario import (
    ScenarioError,
    apply_overrides,
    bundled_names,
    load_scenario,
    read_scenario_data,
)
from coopmanip.files import OUTPUT_RECORD, foreign_entry, record_output
from coopmanip.io.results import load_run
from coopmanip.model.objects import MIN_GRASP_SEPARATION
from coopmanip.synthesis.errors import SynthesisError
from coopmanip.synthesis.lpv import (
    MAX_SYNTHESIS_BYTES,
    LpvOptions,
    affine_basis,
    check_problem_size,
    lpv_problem,
    paper_basis,
    problem_size,
)

#: Short runs: what is tested is the handling of the input, not the dynamics.
SHORT = "simulation.duration=0.02"


pytestmark = pytest.mark.usefixtures("module_synthesis_cache")


def _sets(overrides) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]



def refused(argv, tmp: Path, *words: str) -> str:
    """Run ``argv`` (a ``run`` gets ``--out tmp/out``): exit 2, one line holding every word, nothing written."""
    before = sorted(p.name for p in tmp.iterdir())
    out = tmp / "out"
    full = [*argv, "--out", out, "--no-figures", "-q"] if argv[0] == "run" else list(argv)
    code, stdout, err = cli(full)
    assert code == 2, (code, err)
    line = one_error_line(err)
    for w in words:
        assert w in line, (w, line)
    assert not out.exists() and sorted(p.name for p in tmp.iterdir()) == before
    return line


# --- every bundled scenario through every command ---------------------------------------------------


def _fault_early(name: str) -> list[str]:
    """A fault scenario's fault moved into the short run (indexed keys), so that it acts and is detected."""
    return ["faults[0].time=0.005", "faults[0].detection_delay=0.005"] if read_scenario_data(name)[0].get(
        "faults") else []


#: The planar quasi-LPV laws designed on 2 points per axis (seconds, not a minute on a loaded machine); the
#: spatial ones on their own grid (ρ = x̃, 3 points: 6 LMIs). A design is solved once and cached for the rest.
PLANAR_LPV_FAST = ["controller.grid_points=2", "controller.time_limit_s=600"]


def _fast(name: str) -> list[str]:
    sc = load_scenario(name)
    return PLANAR_LPV_FAST if sc.controller.kind == "lpv" and not sc.system.spatial else []


@pytest.mark.slow
def test_every_bundled_scenario_synthesizes_runs_reports_and_compares(tmp_path):
    """synthesize, run, report and compare on every scenario ``coopmanip list`` names (spatial quasi-LPV ones
    ended in "unexpected ValueError: rho must have shape (1,), got (3,)": F(0) was sized for the plane)."""
    code, listing, _ = cli(["list"])
    names = [line.split()[0] for line in listing.splitlines()]
    assert code == 0 and names == bundled_names() and len(names) == 23
    for name in names:
        code, out, err = cli(["synthesize", name, *_sets(_fast(name)), "-q"])
        assert code == 0, (name, err)
        sc = load_scenario(name, _fast(name))
        if sc.controller.kind == "lpv":
            k = len(sc.controller.schedule or (["x", "z"] if sc.system.spatial else ["x", "y", "phi"]))
            grid = "x".join([str(sc.controller.grid_points)] * k)
            assert "F(rho = 0)" in out and f"grid {grid}," in out, (name, out)
        run_dir = tmp_path / name
        code, out, err = cli(["run", name, *_sets([SHORT, *_fast(name), *_fault_early(name)]), "--out", run_dir,
                              "--no-figures", "-q"])
        assert code == 0, (name, err)
        saved = load_run(run_dir)
        assert saved.arrays["t"].shape == (21,) and saved.summary["scenario"] == name
        if _fault_early(name):
            assert saved.summary["fault"]["fault_instant"] == pytest.approx(0.005)
        code, out, err = cli(["report", run_dir])
        assert code == 0 and name in out, (name, err)
    for group in ([n for n in names if _fast(n)], [n for n in names if not _fast(n)]):  # one table per override set
        code, out, err = cli(["compare", *group, *_sets([SHORT, *_fast(group[0])]), "-q"])
        assert code == 0, err
        rows = {line.split()[0] for line in out.splitlines() if line.split()}
        assert set(group) <= rows, out


# --- indexed --set keys ----------------------------------------------------------------------------


def test_indexed_keys_set_an_entry_of_a_list(tmp_path):
    sc = load_scenario("ur5e-full-game", ["system.arms[1].base=[1.2, 0, 0, 0, 0, 180]",
                                          "system.arms[0].q_home=[22.3, -104.1, -131.7, 55.8, 67.7, 91.0]",
                                          "system.object.grasps[0][0]=-0.099", "task.waypoints[2][2]=0.38"])
    assert sc.system.arms[1].base == [1.2, 0.0, 0.0, 0.0, 0.0, 180.0]
    default = load_scenario("ur5e-full-game").system.arms[1].q_home
    assert sc.system.arms[0].q_home[5] == 91.0 and sc.system.arms[1].q_home == default  # only arm 1's
    assert sc.system.object.grasps[0][0] == -0.099 and sc.system.object.grasps[1][0] == 0.1
    assert sc.task.waypoints[2][2] == 0.38
    fault = load_scenario("uarm2-fault-game", ["faults[0].time=1.5", "faults[0]={time=2.0, arm=2, joint=3}"])
    assert (fault.faults[0].time, fault.faults[0].arm, fault.faults[0].joint) == (2.0, 2, 3)
    code, _, err = cli(["run", "ur5e-full-game", "--set", SHORT, "--set", "system.arms[1].base=[1.1, 0, 0, 0, 0, 180]",
                        "--out", tmp_path / "run", "--no-figures", "-q"])
    assert code == 0, err


@pytest.mark.parametrize("key, words", [
    ("system.arms[2].base=[1.2, 0, 0, 0, 0, 180]", ["--set system.arms[2].base", "out of range", "0..1"]),
    ("system.arms[0].base=[0, 0, 0]", ["--set system.arms[0].base", "out of range", "0 entries"]),  # the preset
    ("faults[1].time=1", ["--set faults[1].time", "out of range", "1 entry"]),
    ("faults[0].time[0]=1", ["--set faults[0].time[0]", "faults[0].time is not a list"]),
    ("controller.gamma[0]=3", ["--set controller.gamma[0]", "controller.gamma is not a list"]),
    ("system[0].preset=uarm2", ["--set system[0].preset", "system is not a list"]),
    ("faults[0].nope=1", ["--set faults[0].nope", "unknown key 'nope' in [faults[0]]"]),
    ("faults[-1].time=1", ["expected dotted.key=value", "0-based list indexes"]),
    ("faults[x].time=1", ["expected dotted.key=value"]),
    ("faults[0]].time=1", ["expected dotted.key=value"]),
])
def test_an_index_out_of_range_or_on_a_non_list_is_one_line_naming_the_key(tmp_path, key, words):
    base = "uarm2-full-game" if key.startswith(("system.arms[0]", "controller", "system[0]")) else \
        "ur5e-full-game" if key.startswith("system.arms") else "uarm2-fault-game"
    refused(["run", base, "--set", SHORT, "--set", key], tmp_path, *words)


def _list_fields(data, prefix=""):
    """Every list in raw scenario data: ``(dotted key, the list)``; entries that are tables walked into."""
    out = []
    if isinstance(data, dict):
        for k, v in data.items():
            out += _list_fields(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(data, list):
        out.append((prefix, data))
        for i, v in enumerate(data):
            if isinstance(v, (dict, list)):
                out += _list_fields(v, f"{prefix}[{i}]")
    return out


def _scalar_fields(data, prefix=""):
    """Every number, string or boolean of raw scenario data that sits in a table (not in a list)."""
    out = []
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out += _scalar_fields(v, key)
        elif not isinstance(v, list) and k != "uncertainty":
            out.append(key)
    return out


_SCHEMA_LISTS = {"ur5e-full-game", "uarm2-fault-game", "ur5e-full-lpv", "uarm2-under-lpv"}
_LISTS = [(n, k, len(v)) for n in sorted(_SCHEMA_LISTS) for k, v in _list_fields(read_scenario_data(n)[0])
          if k.split("[")[0] not in ("description",)]
_SCALARS = [(n, k) for n in sorted(_SCHEMA_LISTS) for k in _scalar_fields(read_scenario_data(n)[0])
            if k not in ("name", "description", "seed") and not k.startswith("uncertainty")]


@settings(max_examples=200, deadline=None)
@given(entry=st.sampled_from(_LISTS), index=st.integers(0, 12), value=st.sampled_from(["0.5", "[1, 2]", "true"]))
def test_an_indexed_key_reaches_exactly_the_lists_entries(entry, index, value):
    """Any list of any bundled scenario, any index: in range, the entry (and only it) takes the value; past the
    end, one line naming the key and the list's length."""
    name, key, length = entry
    data = read_scenario_data(name)[0]
    if index < length:
        new = apply_overrides(data, [f"{key}[{index}]={value}"])
        lists = dict(_list_fields(new))
        got = lists[key]
        expected = copy.deepcopy(dict(_list_fields(data))[key])
        expected[index] = json.loads(value)
        assert got == expected
    else:
        with pytest.raises(ScenarioError) as err:
            apply_overrides(data, [f"{key}[{index}]={value}"])
        text = str(err.value)
        assert text.startswith(f"--set {key}[{index}]: index {index} is out of range") and f"has {length} " in text


@settings(max_examples=100, deadline=None)
@given(entry=st.sampled_from(_SCALARS), index=st.integers(0, 3))
def test_an_index_on_any_field_that_is_not_a_list_is_refused_naming_it(entry, index):
    name, key = entry
    data = read_scenario_data(name)[0]
    with pytest.raises(ScenarioError) as err:
        apply_overrides(data, [f"{key}[{index}]=1"])
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"--set {key}[{index}]: ")
    assert f"{key} is not a list" in text or "set controller.kind first" in text, text


# --- bad input, one line naming the field ------------------------------------------------------------


@pytest.mark.parametrize("sets, words", [
    # the spatial object
    (["system.object.grasps[1]=[-0.1, 0, 0, 0, 90, 0]"], ["system.object.grasps[1]", "grasps[0]", "one point"]),
    (["system.object.grasps[1]=[-0.1, 0.0005, 0, 0, 90, 180]"], ["system.object.grasps[1]", "under 1 mm"]),
    (["system.object.size=[0, 0.2, 0.15]"], ["system.object.size[0]", "greater than 0"]),
    (["system.object.size=[1e-9, 1e-9, 1e-9]"], ["system.object.grasps[0]", "outside", "box"]),
    (["system.object.grasps[1]=[0.3, 0, 0, 0, 90, 180]"], ["system.object.grasps[1]", "x = 0.3 m is outside"]),
    (["system.object.grasps[0]=[-0.1, 0, 0.2, 0, 90, 0]"], ["system.object.grasps[0]", "z = 0.2 m is outside"]),
    (["system.object.mass=0"], ["system.object.mass"]),
    (["system.arms[0].q_home=[0, 0, 0, 0, 0, 0]"], ["t = 0.000 s", "singular", "q_home"]),  # a singular seed
    (["task.min_sigma=0.5"], ["task path at t = 0.000 s", "arm 1: near a singularity", "task.min_sigma"]),
    (["task.waypoints[0]=[0.55, 0, 0.35, 0, 85, 0]"], ["task.waypoints[0]", "pitch 85°"]),
])
def test_bad_spatial_object_input_is_one_line_naming_the_field(tmp_path, sets, words):
    refused(["run", "ur5e-full-game", *_sets([SHORT, *sets])], tmp_path, *words)


@pytest.mark.parametrize("inertia, words", [
    ([[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.05]], ["triangle inequality"]),  # I_z > I_x + I_y: no body has it
    ([[0.01, 0.002, 0], [0, 0.01, 0], [0, 0, 0.01]], ["must be symmetric"]),
    ([[0.01, 0, 0], [0, -0.01, 0], [0, 0, 0.01]], ["positive definite"]),
    (0.0, ["must be > 0"]),
])
def test_an_inertia_no_rigid_body_has_is_refused_naming_it(tmp_path, inertia, words):
    data = read_scenario_data("ur5e-full-game")[0]
    obj = data["system"]["object"]
    del obj["size"]
    obj["inertia"] = inertia
    path = tmp_path / "case.toml"
    path.write_text(_toml_file(data), encoding="utf-8")
    refused(["run", path, "--set", SHORT], tmp_path, "system.object.inertia", *words)


@pytest.mark.parametrize("base, sets, words", [
    ("uarm2-fault-game", ["system.underactuated=true"], ["faults[0]", "already passive"]),
    ("ur5e-under-game", ["faults=[{time=1, arm=1, joint=1}]"], ["faults[0]", "already passive"]),
    ("uarm2-fault-game", ["faults[0].arm=3"], ["faults[0].arm", "2 arms"]),
    ("uarm2-fault-game", ["faults[0].joint=4"], ["faults[0].joint", "3 joints"]),
    ("ur5e-full-game", ["faults=[{time=1, arm=2, joint=7}]"], ["faults[0].joint", "6 joints"]),
    ("uarm2-fault-game", ["faults[0].time=-0.1"], ["faults[0].time"]),
    ("uarm2-fault-game", ["faults[0].time=5.5"], ["faults[0].time", "after the end of the scenario (5 s"]),
    ("uarm2-fault-game", ["faults[0].time=nan"], ["faults[0].time", "finite"]),
    ("uarm2-fault-game", ["faults[0].detection_delay=-0.01"], ["faults[0].detection_delay"]),
    ("uarm2-fault-game", ["faults[0].detection_delay=2.6"], ["faults[0].detection_delay", "switch = false"]),
    # paper §2.3: n_a ≥ n = 3 active joints, and n_e = n(m − 1) − n_p > 0 squeeze components need n_a > n
    ("uarm2-fault-game", ["system.passive=[[1, 2], [2, 1], [2, 2]]", "squeeze.enabled=false"],
     ["faults[0]", "only 2 joints are active"]),
    ("uarm2-fault-game", ["system.passive=[[2, 1], [2, 2]]"], ["faults[0]", "no squeeze component can be controlled"]),
    ("uarm2-fault-game", ["faults=[{time=1, arm=1, joint=1}, {time=2, arm=1, joint=2}]"], ["faults: 2 tables"]),
])
def test_bad_faults_are_one_line_naming_the_field(tmp_path, base, sets, words):
    refused(["run", base, *_sets([SHORT, *sets])], tmp_path, *words)


@pytest.mark.parametrize("sets, words", [
    (["sensors.q=-1e-3"], ["sensors.q", "greater than or equal to 0"]),
    (["sensors.h=-1"], ["sensors.h"]),
    (["sensors.velocity_filter=500.5"], ["sensors.velocity_filter", "Nyquist frequency 500 Hz"]),
    (["sensors.wrench_filter=60", "simulation.dt=0.01"], ["sensors.wrench_filter", "Nyquist frequency 50 Hz"]),
    (["sensors.encoder_counts=0"], ["sensors.encoder_counts", "greater than or equal to 16"]),
    (["sensors.indexes_from=both"], ["sensors.indexes_from", "'plant' or 'measured'"]),
])
def test_bad_sensors_are_one_line_naming_the_field(tmp_path, sets, words):
    refused(["run", "uarm2-full-game", *_sets([SHORT, *sets])], tmp_path, *words)


def test_calibrate_refuses_a_spatial_scenario():
    with pytest.raises(CalibrationError, match="^scenario: ur5e-full-game has arms from URDF"):
        calibrate_friction(scenario="ur5e-full-game", overrides=[SHORT])


# --- the size of a quasi-LPV synthesis -----------------------------------------------------------------

_SIX = ("x", "y", "z", "roll", "pitch", "yaw")


def _spatial_options(k: int, points: int = 3, **kw) -> LpvOptions:
    names = _SIX[:k]
    return LpvOptions(rho_lower=(-0.05,) * k, rho_upper=(0.05,) * k, rate_bounds=(0.06,) * k, grid_points=points,
                      basis=paper_basis(names, angular=[n in ("roll", "pitch", "yaw") for n in names]),
                      schedule=names, **kw)


def test_the_size_estimate_counts_what_the_solver_builds():
    """The counts against the formulation's own (README, "Speed": the paper's grid is 216 LMIs of size 15, 12
    after the Schur complement; the spatial (x, z) design 36 LMIs of size 24, ≈ 230 unknowns)."""
    paper = problem_size(LpvOptions(), n_states=6, n_z=6, n_w=3)
    assert (paper.n_lmis, paper.lmi_size, paper.n_variables) == (216, 12, 4 * 21 + 2)
    xz = problem_size(_spatial_options(2), n_states=12, n_z=12, n_w=6)
    assert (xz.n_lmis, xz.lmi_size, xz.n_variables) == (36, 24, 3 * 78 + 2)
    # upper estimates of the measured peaks (formulation._BYTES_PER_CONSTRAINT_ENTRY): 84 and 286 MB
    assert 84e6 < paper.bytes < 0.25e9 and 286e6 < xz.bytes < 0.5e9
    six = problem_size(_spatial_options(6), n_states=12, n_z=12, n_w=6)
    assert six.n_lmis == 3**6 * 2**6 and six.bytes > 100 * 2**30  # the schedule that grew to 5.5 GB and more


@settings(max_examples=60, deadline=None)
@given(k=st.integers(1, 6), points=st.integers(2, 5), factor=st.integers(2, 4))
def test_a_problem_above_the_limit_is_refused_with_a_smaller_one_that_fits(k, points, factor):
    options = _spatial_options(k, points, check_factor=factor)
    size = problem_size(options, n_states=12, n_z=12, n_w=6)
    # the estimate grows with every count it is made of
    assert size.n_lmis == points**k * 2**k and size.dense_points == ((points - 1) * factor + 1) ** k
    if size.bytes <= MAX_SYNTHESIS_BYTES:
        assert check_problem_size(options, n_states=12, n_z=12, n_w=6) == size
        return
    with pytest.raises(SynthesisError) as err:
        check_problem_size(options, n_states=12, n_z=12, n_w=6)
    text = str(err.value)
    assert "\n" not in text and f"{size.n_lmis} LMIs of size 24" in text and "4 GiB limit" in text
    assert "one that fits: " in text  # one coordinate on 2 points always fits
    offered = text.split("one that fits: ")[1]
    if offered.startswith("schedule"):
        names = json.loads(offered.split("schedule ", 1)[1].split("]")[0].replace("'", '"') + "]")
        assert list(names) == list(_SIX[: len(names)]) and len(names) < k
        smaller = _spatial_options(len(names), points, check_factor=factor)
        assert problem_size(smaller, n_states=12, n_z=12, n_w=6).bytes <= MAX_SYNTHESIS_BYTES


def test_a_schedule_too_large_is_refused_before_any_evaluation(tmp_path):
    """All six coordinates in space: refused with the estimate and a schedule that fits, in a second (the
    3⁶-point grid was built and grew to 5.5 GB before it was killed)."""
    calls = []
    with pytest.raises(SynthesisError, match=r"46656 LMIs of size 24.*one that fits: schedule \['x', 'y', 'z'\]"):
        lpv_problem(lambda rho: calls.append(rho) or np.eye(12), B1=np.eye(12)[:, :6], B2=np.eye(12)[:, :6],
                    C1=np.eye(12), C2=np.zeros((6, 12)), options=_spatial_options(6))
    assert calls == []  # A(ρ) evaluated nowhere
    line = refused(["synthesize", "ur5e-full-lpv", *_sets([
        'controller.schedule=["x", "y", "z", "roll", "pitch", "yaw"]', "controller.rho_bound=[0.05, 0.05, 0.05, 5, 5, 5]",
        "controller.rate_bound=[0.06, 0.06, 0.06, 6, 6, 6]"]), "-q"], tmp_path, "controller.schedule", "GB estimated")
    assert "schedule ['x', 'y', 'z']" in line
    planar = check_problem_size(LpvOptions(basis=affine_basis(3)), n_states=6, n_z=6, n_w=3)
    assert planar.bytes < MAX_SYNTHESIS_BYTES  # the paper's problem is far inside


# --- what --force may delete ----------------------------------------------------------------------------


def _run(out: Path, *extra: str) -> tuple[int, str]:
    code, _, err = cli(["run", "uarm2-full-game", "--set", SHORT, "--out", out, "--no-figures", "-q", *extra])
    return code, err


def test_force_never_deletes_a_folder_with_a_file_coopmanip_did_not_write(tmp_path):
    """A folder whose only coopmanip-like file was a comparison.json of any content was deleted by --force,
    a thesis.tex beside it with it."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "comparison.json").write_text("{}", encoding="utf-8")
    (mine / "thesis.tex").write_text("\\section{Results}", encoding="utf-8")
    code, err = _run(mine, "--force")
    line = one_error_line(err)
    assert code == 2 and "not a folder coopmanip wrote" in line and "nothing was deleted" in line
    assert "thesis.tex" in line and "comparison.json" in line
    assert sorted(p.name for p in mine.iterdir()) == ["comparison.json", "thesis.tex"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no temporary, no lock left beside it
    run = tmp_path / "run"
    assert _run(run)[0] == 0 and (run / OUTPUT_RECORD).is_file()
    assert _run(run, "--force")[0] == 0  # a folder of coopmanip's own files is replaced
    (run / "figures").mkdir()
    (run / "figures" / "thesis.tex").write_text("mine", encoding="utf-8")
    code, err = _run(run, "--force")
    assert code == 2 and "figures/thesis.tex (coopmanip did not write it)" in one_error_line(err)
    assert (run / "figures" / "thesis.tex").read_text() == "mine"
    (run / "figures" / "thesis.tex").unlink()
    (run / "summary.json").write_text((run / "summary.json").read_text() + " ", encoding="utf-8")
    code, err = _run(run, "--force")
    assert code == 2 and "summary.json (changed since coopmanip wrote it)" in one_error_line(err)
    (run / OUTPUT_RECORD).write_text('{"format": "coopmanip-run/1"}', encoding="utf-8")  # not the record's format
    code, err = _run(run, "--force")
    assert code == 2 and "is not coopmanip's record" in one_error_line(err)


def test_a_campaign_folder_is_not_replaced_by_force(tmp_path):
    """A campaign writes no record of its files (it resumes into its own folder instead): run --force leaves it."""
    campaign = tmp_path / "campaign"
    code, _, err = cli(["campaign", "uarm2-full-game", "--samples", "2", "--chunk-size", "2", "--scheduler", "inline",
                        "--set", SHORT, "--out", campaign, "-q"])
    assert code == 0, err
    before = sorted(str(p.relative_to(campaign)) for p in campaign.rglob("*"))
    code, err = _run(campaign, "--force")
    assert code == 2 and "campaign.json" in one_error_line(err)
    assert sorted(str(p.relative_to(campaign)) for p in campaign.rglob("*")) == before


def test_a_reproduction_and_each_case_in_it_carry_the_record(tmp_path, monkeypatch):
    """The reproduction's folder and each case's run directory in it are recorded (one case, the report's
    tables stubbed: what is tested is the folder, not the findings)."""
    import coopmanip.io.report as report_module
    from coopmanip.experiments.reproduce import CaseOutcome, Reproduction
    from coopmanip.experiments.run import run_scenario

    result = run_scenario(load_scenario("uarm2-full-game", [SHORT]))
    for name, stub in (("render_report", lambda rep, command: "report\n"), ("table_rows", lambda rep: []),
                       ("within_factor", lambda values, numbers: (0, 0, None)), ("FINDINGS", ())):
        monkeypatch.setattr(report_module, name, stub)
    rep = Reproduction(cases=(CaseOutcome("uarm2-full-game", result, None, 0.0),), ours={}, paper={}, quick=True,
                       overrides=(SHORT,))
    path, _ = report_module.write_reproduction(rep, tmp_path / "repro", figures=False)
    assert foreign_entry(path) is None and foreign_entry(path / "uarm2-full-game") is None
    assert (path / "uarm2-full-game" / OUTPUT_RECORD).is_file()
    code, err = _run(path / "uarm2-full-game", "--force")  # a case's run directory may be replaced on its own
    assert code == 0, err
    assert foreign_entry(path) == "uarm2-full-game/.coopmanip-output.json (changed since coopmanip wrote it)"
    report_module.write_reproduction(rep, tmp_path / "repro2", figures=False)
    (tmp_path / "repro2" / "notes.md").write_text("mine", encoding="utf-8")
    with pytest.raises(Exception, match=r"notes\.md \(coopmanip did not write it\)"):
        report_module.write_reproduction(rep, tmp_path / "repro2", figures=False, overwrite=True)


_NAMES = st.text(st.sampled_from("abcxyz._-"), min_size=1, max_size=6).filter(
    lambda s: not s.startswith(".") and s not in (OUTPUT_RECORD,))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tree=st.dictionaries(st.lists(_NAMES, min_size=1, max_size=3).map("/".join), st.binary(max_size=64),
                            min_size=1, max_size=6),
       change=st.sampled_from(["none", "add", "edit", "link"]), pick=st.integers(0, 100))
def test_the_record_lists_exactly_the_files_coopmanip_wrote(tree, change, pick):
    """Any tree of files, recorded: nothing foreign; then one file added, one edited or a link put in: that
    entry, and only a change, makes the folder foreign."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "out"
        folder.mkdir()
        written = []
        for rel, data in tree.items():
            path = folder / rel
            with contextlib.suppress(OSError):  # a name that is both a file and a folder in the draw: skipped
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
                written.append(rel)
        if not written:
            return
        record_output(folder)
        assert foreign_entry(folder) is None
        files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != OUTPUT_RECORD)
        target = files[pick % len(files)]
        rel = target.relative_to(folder).as_posix()
        if change == "add":
            extra = target.with_name(target.name + ".new")
            extra.write_bytes(b"user")
            assert foreign_entry(folder) == f"{rel}.new (coopmanip did not write it)"
        elif change == "edit":
            target.write_bytes(target.read_bytes() + b"!")
            assert foreign_entry(folder) == f"{rel} (changed since coopmanip wrote it)"
        elif change == "link":
            os.symlink(target, target.with_name(target.name + ".lnk"))
            assert foreign_entry(folder) == f"{rel}.lnk (a link, which coopmanip never writes)"
        else:
            assert foreign_entry(folder) is None


# --- whole tables, drawn --------------------------------------------------------------------------------


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, (int, str)):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(map(_toml, value)) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"


def _toml_file(data: dict) -> str:
    return "".join(f"{json.dumps(k)} = {_toml(v)}\n" for k, v in data.items())


def _outcome(argv, out: Path) -> tuple[int, set[str]]:
    """Run ``argv``: ``(0, set())`` for a finished run (read back), or ``(2, the fields named)``: one line per
    problem, each naming its field after the source, nothing written."""
    code, _, err = cli([*argv, "--out", out, "--no-figures", "-q"])
    if code == 0:
        assert "error" not in err and "Traceback" not in err, err
        load_run(out)
        event("valid: the run finished")
        return 0, set()
    event("refused")
    assert code == 2, (code, err)
    assert not out.exists()
    lines = err.strip().splitlines()
    assert lines and all(ln.startswith("coopmanip: error: ") for ln in lines), lines
    assert "Traceback" not in err and BUG not in err and "unexpected" not in err, err
    named = set()
    for ln in lines:
        text = ln.split("(with --set): ", 1)[1] if "(with --set): " in ln else ln.removeprefix("coopmanip: error: ")
        named.add(re.sub(r"(\.size|\.encoder_counts)\[\d+\]$", r"\1", text.split(":", 1)[0]))
    return 2, named


#: Mostly in range (a fault on one of the six joints within the task), each field sometimes out of it.
FAULTS = st.fixed_dictionaries({
    "time": st.one_of(st.floats(0.0, 4.9), st.floats(0.0, 4.9), st.floats(-1.0, 7.0),
                      st.sampled_from([0.0, 5.0, math.nan, math.inf])),
    "arm": st.one_of(st.integers(1, 2), st.integers(1, 2), st.integers(-1, 4)),
    "joint": st.one_of(st.integers(1, 3), st.integers(1, 3), st.integers(-1, 5)),
    "detection_delay": st.one_of(st.floats(0.0, 0.1), st.floats(0.0, 0.1), st.floats(-0.1, 6.0)),
    "switch": st.booleans(),
})


def _fault_problems(f: dict, underactuated: bool) -> set[str]:
    """The fields a fault on the UArm II pair (2 arms × 3 joints, a 5 s task) is refused for, by the rules of
    SPEC §7 and paper §2.3 (n_a ≥ 3 active joints and n_e > 0 controllable squeeze components hold for one failed
    joint of six, and for one more beside the underactuated case's passive joint): every field out of its range
    at once, else the first rule of the whole table that fails."""
    field = {key for key, bad in (
        ("faults[0].time", not (math.isfinite(f["time"]) and f["time"] >= 0)),
        ("faults[0].detection_delay", not (math.isfinite(f["detection_delay"]) and f["detection_delay"] >= 0)),
        ("faults[0].arm", f["arm"] < 1), ("faults[0].joint", f["joint"] < 1)) if bad}
    if field:
        return field
    for key, bad in (("faults[0].time", f["time"] > 5.0),
                     ("faults[0].detection_delay", f["switch"] and f["time"] + f["detection_delay"] > 5.0),
                     ("faults[0].arm", f["arm"] > 2), ("faults[0].joint", f["joint"] > 3),
                     ("faults[0]", underactuated and (f["arm"], f["joint"]) == (1, 1))):
        if bad:
            return {key}
    return set()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fault=FAULTS, underactuated=st.booleans())
def test_any_faults_table_runs_or_is_refused_naming_its_field(fault, underactuated):
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        code, named = _outcome(["run", "uarm2-fault-game", *_sets([SHORT, f"system.underactuated={_toml(underactuated)}",
                                                                  f"faults=[{_toml(fault)}]"])], out)
    assert named == _fault_problems(fault, underactuated) and code == (2 if named else 0), named


SENSORS = st.fixed_dictionaries({}, optional={
    "q": st.one_of(st.floats(0, 1e-4), st.floats(-1, -1e-9), st.just(math.nan)),
    "dq": st.one_of(st.floats(0, 1e-3), st.floats(-1, -1e-9)),
    "h": st.one_of(st.floats(0, 1e-2), st.floats(-1, -1e-9), st.just(math.inf)),
    "encoder_counts": st.integers(-4, 2**31),
    "velocity_filter": st.one_of(st.floats(1.0, 600.0), st.floats(-10, 0)),
    "wrench_filter": st.one_of(st.floats(1.0, 600.0), st.floats(-10, 0)),
    "indexes_from": st.sampled_from(["plant", "measured", "both", ""]),
})


def _sensor_problems(s: dict, nyquist: float) -> set[str]:
    """The fields the README's ranges refuse: noise ≥ 0 and finite, 16 ≤ encoder_counts ≤ 2³⁰, cutoffs > 0,
    indexes_from 'plant' or 'measured' (each field on its own), else the first cutoff above the Nyquist
    frequency (a rule of the whole scenario: it depends on simulation.dt)."""
    field = {f"sensors.{k}" for k in ("q", "dq", "h") if k in s and not (math.isfinite(s[k]) and s[k] >= 0)}
    field |= {"sensors.encoder_counts"} if "encoder_counts" in s and not 16 <= s["encoder_counts"] <= 2**30 else set()
    field |= {f"sensors.{k}" for k in ("velocity_filter", "wrench_filter") if k in s and not s[k] > 0}
    field |= {"sensors.indexes_from"} if s.get("indexes_from", "plant") not in ("plant", "measured") else set()
    if field:
        return field
    return next(({f"sensors.{k}"} for k in ("velocity_filter", "wrench_filter") if s.get(k, 0) > nyquist), set())


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sensors=SENSORS)
def test_any_sensors_table_runs_or_is_refused_naming_its_field(sensors):
    with tempfile.TemporaryDirectory() as tmp:
        code, named = _outcome(["run", "uarm2-full-game", *_sets([SHORT, f"sensors={_toml(sensors)}"])],
                               Path(tmp) / "out")
    assert named == _sensor_problems(sensors, nyquist=500.0) and code == (2 if named else 0), named


_BOX = (0.2, 0.2, 0.15)


def _object_draw():
    offset = st.floats(-0.004, 0.004)
    grasp_x = st.one_of(st.floats(-0.12, -0.08), st.just(-0.1))
    return st.fixed_dictionaries({
        "mass": st.one_of(st.floats(0.5, 3.0), st.sampled_from([0.0, -1.0, math.nan])),
        "size": st.one_of(st.none(), st.lists(st.one_of(st.floats(0.15, 0.3), st.sampled_from([0.0, -0.1, 1e-9])),
                                              min_size=3, max_size=3)),
        "inertia": st.one_of(st.none(), st.lists(st.floats(0.002, 0.02), min_size=3, max_size=3)),
        "x": st.tuples(grasp_x, grasp_x.map(lambda v: -v)),
        "dy": st.tuples(offset, offset),
        "same": st.booleans(),
        "short": st.sampled_from([None, None, None, 0, 1]),  # a grasp of 3 numbers, a planar one
    })


def _object_table(d: dict) -> dict:
    g0 = [d["x"][0], d["dy"][0], 0.0, 0.0, 90.0, 0.0]
    g1 = list(g0[:3]) + [0.0, 90.0, 0.0] if d["same"] else [d["x"][1], d["dy"][1], 0.0, 0.0, 90.0, 180.0]
    grasps = [g0, g1]
    if d["short"] is not None:
        grasps[d["short"]] = grasps[d["short"]][:3]
    table = {"mass": d["mass"], "grasps": grasps}
    if d["inertia"] is not None:
        table["inertia"] = [[d["inertia"][i] if i == j else 0.0 for j in range(3)] for i in range(3)]
    else:
        table["size"] = list(_BOX) if d["size"] is None else d["size"]
    return table


def _object_problems(t: dict) -> set[str]:
    """The fields the object is refused for: mass > 0 and finite, sides > 0 (each field on its own), else the
    first rule of the table that fails: an inertia whose principal moments obey the triangle inequality, six
    numbers per grasp, grasp points 1 mm apart or more, on the box where its size is given."""
    field = {"system.object.mass"} if not (math.isfinite(t["mass"]) and t["mass"] > 0) else set()
    field |= {"system.object.size"} if "size" in t and min(t["size"]) <= 0 else set()
    if field:
        return field
    if "inertia" in t:
        d = sorted(t["inertia"][i][i] for i in range(3))
        if d[2] > d[0] + d[1]:
            return {"system.object.inertia"}
    short = [i for i, g in enumerate(t["grasps"]) if len(g) != 6]
    if short:
        return {f"system.object.grasps[{short[0]}]"}
    p = [np.array(g[:3]) for g in t["grasps"]]
    if np.linalg.norm(p[1] - p[0]) < MIN_GRASP_SEPARATION:
        return {"system.object.grasps[1]"}
    for i, g in enumerate(t["grasps"]):
        if "size" in t and any(abs(g[k]) > t["size"][k] / 2 * (1 + 1e-9) for k in range(3)):
            return {f"system.object.grasps[{i}]"}
    return set()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(draw=_object_draw())
def test_any_object_table_runs_or_is_refused_naming_its_field(draw):
    """A valid object may still leave a path the arms cannot follow (its grasps moved): then the line names the
    time; an invalid one is refused by the field, before anything runs."""
    table = _object_table(draw)
    data = read_scenario_data("ur5e-full-game")[0]
    data["system"]["object"] = table
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.toml"
        path.write_text(_toml_file(data), encoding="utf-8")
        code, named = _outcome(["run", path, "--set", "simulation.duration=0.005"], Path(tmp) / "out")
    expected = _object_problems(table)
    if expected or code == 0:
        assert named == expected and code == (2 if expected else 0), (expected, named)
    else:  # valid, but the moved grasps put the path out of the arms' reach: the line names the time
        assert len(named) == 1 and next(iter(named)).startswith("task path at t = "), named

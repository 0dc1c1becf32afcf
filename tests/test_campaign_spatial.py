"""Campaigns on spatial scenarios: the per-sample path (SPEC §5 systems on the numpy reference engine).

Oracles: per-link URDF scaling reduces to the uniform scaling of the plant's parameter error and
moves Pinocchio's total mass by exactly the drawn factors; a drawn row replays as a single run to
the bit; results do not depend on the chunking, the scheduler or interruptions; the planar-only
grasp offsets are refused naming the field. Horizons are 15–20 control periods (several ms each).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pyarrow.parquet as pq
import pytest

pytest.importorskip("pinocchio")

from coopmanip.campaign.runner import campaign_inputs, run_campaign, sample_case, uses_batched_kernel  # noqa: E402
from coopmanip.campaign.spatial import (  # noqa: E402
    SPATIAL_RATE_BOUND,
    SPATIAL_RHO_BOUND,
    apply_spatial,
    sample_job,
    scale_link_inertials,
)
from coopmanip.campaign.uncertainty import (  # noqa: E402
    SPATIAL_DEFAULT_UNCERTAINTY,
    UncertaintyError,
    columns,
    draw,
    parse_uncertainty,
)
from coopmanip.experiments.indexes import performance_indexes  # noqa: E402
from coopmanip.experiments.scenario import load_scenario  # noqa: E402
from coopmanip.model.ur5e import UR5E_JOINTS  # noqa: E402
from coopmanip.model.urdf import scale_inertials  # noqa: E402
from coopmanip.robots import bundled_urdf  # noqa: E402
from coopmanip.simulation import simulate  # noqa: E402

SHORT = ["simulation.duration=0.015"]
#: Links of the bundled UR5e moved by each joint, in joint order (the URDF's child links).
UR5E_LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COOPMANIP_CACHE", str(tmp_path_factory.getbasetemp() / "synthesis-cache"))


@pytest.fixture(scope="module")
def inputs():
    return campaign_inputs(load_scenario("ur5e-under-game", SHORT))


def _same(a, b) -> bool:
    """Two results tables hold the same values bit for bit (NaN where a run finished: ``fail_time``)."""
    if a.column_names != b.column_names:
        return False
    return all(np.array_equal(np.asarray(a.column(k).to_pylist(), dtype=float),
                              np.asarray(b.column(k).to_pylist(), dtype=float), equal_nan=True)
               for k in a.column_names)


def _masses(text: str) -> dict[str, float]:
    return {link.get("name"): float(link.find("inertial/mass").get("value"))
            for link in ET.fromstring(text).iter("link") if link.find("inertial") is not None}


def test_per_link_scaling_scales_the_links_each_joint_moves():
    urdf = bundled_urdf("ur5e")
    f = np.array([1.1, 0.9, 1.2, 0.8, 1.05, 0.95])
    scaled = scale_link_inertials(urdf, UR5E_JOINTS, mass=f, inertia=2 * f)
    before, after = _masses(urdf), _masses(scaled)
    assert set(after) == set(UR5E_LINKS)
    for k, link in enumerate(UR5E_LINKS):
        assert after[link] == pytest.approx(f[k] * before[link], rel=1e-15)
    ixx = lambda t, link: float(ET.fromstring(t).find(f"link[@name='{link}']/inertial/inertia").get("izz"))  # noqa
    assert ixx(scaled, "wrist_2_link") == pytest.approx(2 * f[4] * ixx(urdf, "wrist_2_link"), rel=1e-15)
    # equal factors are the uniform scaling of the plant's parameter error (model.urdf.scale_inertials)
    same = scale_link_inertials(urdf, UR5E_JOINTS, mass=np.full(6, 1.1), inertia=np.full(6, 1.3))
    assert _masses(same) == _masses(scale_inertials(urdf, mass_scale=1.1, inertia_scale=1.3))
    import pinocchio as pin

    total = lambda text: sum(i.mass for i in pin.buildModelFromXML(text).inertias)  # noqa: E731
    assert total(scaled) == pytest.approx(sum(f[k] * before[link] for k, link in enumerate(UR5E_LINKS)), rel=1e-14)


def test_a_spatial_draw_changes_links_object_friction_and_disturbance(inputs):
    spec = parse_uncertainty(SPATIAL_DEFAULT_UNCERTAINTY)
    row = draw(spec, 1, seed=3, arms=2, joints=6).to_pylist()[0]
    assert set(columns(spec, arms=2, joints=6)) <= set(row) and "link_mass_a2l6" in row
    system, dist = apply_spatial(row, inputs.system, inputs.disturbance)
    base = inputs.system
    for i, (arm, new) in enumerate(zip(base.arms, system.arms)):
        for k, link in enumerate(UR5E_LINKS):
            assert _masses(new.urdf)[link] == pytest.approx(row[f"link_mass_a{i + 1}l{k + 1}"]
                                                            * _masses(arm.urdf)[link], rel=1e-15)
        np.testing.assert_allclose(new.coulomb, np.asarray(arm.coulomb) * [row[f"coulomb_a{i + 1}j{j + 1}"]
                                                                          for j in range(6)], rtol=1e-15)
    assert system.obj.mass == pytest.approx(base.obj.mass * row["object_mass"], rel=1e-15)
    np.testing.assert_allclose(system.obj.inertia, np.asarray(base.obj.inertia) * row["object_inertia"], rtol=1e-15)
    np.testing.assert_allclose(dist.amplitude, np.asarray(inputs.disturbance.amplitude) * row["disturbance_scale"],
                               rtol=1e-15)


@pytest.mark.slow
def test_spatial_campaign_rows_replay_as_single_runs_and_ignore_chunking(tmp_path, inputs):
    assert not uses_batched_kernel(inputs)
    spec = parse_uncertainty(SPATIAL_DEFAULT_UNCERTAINTY)
    a = run_campaign(inputs, spec, samples=3, seed=5, out_dir=tmp_path / "a", chunk_size=2, scheduler="inline")
    b = run_campaign(inputs, spec, samples=3, seed=5, out_dir=tmp_path / "b", chunk_size=1, scheduler="inline",
                     report=False)
    ta, tb = pq.read_table(a.results), pq.read_table(b.results)
    assert _same(ta, tb)  # the same rows, bit for bit, whatever the chunking
    rows = ta.to_pylist()
    assert [r["status"] for r in rows] == [0, 0, 0]
    assert {"rho_ratio_z", "rate_ratio_roll", "rho_ratio_max", "lpv_valid"} <= set(ta.column_names)
    manifest = json.loads((tmp_path / "a" / "campaign.json").read_text())
    assert manifest["inputs"]["rho_bound"] == list(SPATIAL_RHO_BOUND) and "grasp_rx" not in manifest["uncertainty"]
    case = sample_case(inputs, spec, 5, 2)
    traj = simulate(case.plant, inputs.controller, inputs.duration, sensors=case.sensors, seed=case.noise_seed)
    ix = performance_indexes(traj.arrays(), t_r=inputs.t_r)
    assert (ix.L2_x, ix.E_tau, ix.E_h_oS) == (rows[2]["L2_x"], rows[2]["E_tau"], rows[2]["E_h_oS"])


@pytest.mark.slow
def test_spatial_campaign_resumes_without_recomputing(tmp_path, inputs):
    spec = parse_uncertainty({"coulomb": {"dist": "uniform", "low": 0.5, "high": 1.5}})
    first = run_campaign(inputs, spec, samples=2, seed=1, out_dir=tmp_path, chunk_size=1, scheduler="inline")
    assert first.computed == (0, 1)
    before = pq.read_table(first.results)
    (tmp_path / "chunks" / "chunk-000001.parquet").unlink()  # an interrupted campaign
    again = run_campaign(inputs, spec, samples=2, seed=1, out_dir=tmp_path, chunk_size=1, scheduler="inline")
    assert again.computed == (1,) and again.skipped == (0,)
    assert _same(pq.read_table(again.results), before)


def test_planar_grasp_offsets_are_refused_for_a_spatial_campaign(tmp_path, inputs):
    spec = parse_uncertainty({"grasp_rx": {"dist": "uniform", "low": -0.001, "high": 0.001},
                              "grasp_beta": {"dist": "uniform", "low": -1, "high": 1}})
    with pytest.raises(UncertaintyError) as err:
        run_campaign(inputs, spec, samples=1, seed=0, out_dir=tmp_path / "x", scheduler="inline")
    assert [line.split(":")[0] for line in err.value.lines] == ["uncertainty.grasp_rx", "uncertainty.grasp_beta"]
    assert "planar" in str(err.value) and not (tmp_path / "x").exists()


@pytest.mark.slow
def test_cli_spatial_campaign_on_two_threads_matches_the_inline_one(tmp_path, capsys):
    from coopmanip.campaign.cli import main

    common = ["campaign", "ur5e-full-game", "--samples", "2", "--chunk-size", "1", "--set", "simulation.duration=0.015",
              "--set", "uncertainty.link_mass.high=1.3", "-q"]
    assert main([*common, "--workers", "2", "--out", str(tmp_path / "dask")]) == 0  # two threads, this process
    assert main([*common, "--scheduler", "inline", "--out", str(tmp_path / "inline")]) == 0
    capsys.readouterr()
    dask, inline = (pq.read_table(tmp_path / d / "results.parquet") for d in ("dask", "inline"))
    assert _same(dask, inline)
    manifest = json.loads((tmp_path / "dask" / "campaign.json").read_text())
    assert manifest["uncertainty"]["link_mass"]["high"] == 1.3 and "grasp_rx" not in manifest["uncertainty"]
    assert main([*common, "--scheduler", "inline", "--out", str(tmp_path / "bad"),
                 "--set", "uncertainty.grasp_ry={dist='uniform', low=-0.001, high=0.001}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("coopmanip: error: uncertainty.grasp_ry:")
    assert not (tmp_path / "bad").exists()


def test_rho_columns_of_a_design_scheduled_on_a_subset(inputs):
    """A quasi-LPV design scheduled on (x, y, z): its bounds there, no ratio (NaN) on the angles;
    any other controller: the paper's P and ν per axis."""
    import dataclasses

    spec = parse_uncertainty({})
    assert np.array_equal(sample_job(inputs, spec, 0).horizon.rho_bound, SPATIAL_RHO_BOUND)
    lpv = dataclasses.replace(inputs, rho_bound=(0.05, 0.04, 0.03), rate_bound=(0.06, 0.05, 0.04),
                              scenario={"controller": {"kind": "lpv", "schedule": ["x", "y", "z"]}})
    bounds = sample_job(lpv, spec, 0).horizon
    np.testing.assert_array_equal(bounds.rho_bound, [0.05, 0.04, 0.03, np.nan, np.nan, np.nan])
    np.testing.assert_array_equal(bounds.rate_bound, [0.06, 0.05, 0.04, np.nan, np.nan, np.nan])
    assert SPATIAL_RATE_BOUND[0] == 0.06  # the paper's ν for a translation (§6.1)

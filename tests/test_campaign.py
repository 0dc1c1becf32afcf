"""Robustness campaigns: reproducible draws, the batched path against the single run,
results independent of chunks and workers, resume without recomputation, reports,
the robustness trends the H∞ theory predicts, and clear errors for bad input.

Plants and controllers are built from the model modules (UArm II, paper §6) so these
tests do not depend on the scenario builder; one test goes through a bundled scenario
and the command line. Horizons are short (0.2–0.5 s): the kernel's cost is per step.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import truncnorm

from coopmanip.campaign import runner
from coopmanip.campaign.report import compare, summarize
from coopmanip.campaign.runner import (
    INDEX_COLUMNS,
    CampaignError,
    CampaignInputs,
    run_campaign,
    run_comparison,
    sample_case,
)
from coopmanip.campaign.uncertainty import (
    DEFAULT_UNCERTAINTY,
    UncertaintyError,
    apply,
    apply_uncertainty_overrides,
    columns,
    draw,
    parse_uncertainty,
)
from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.controllers.laws import GameTheoryLaw
from coopmanip.experiments.indexes import performance_indexes
from coopmanip.files import foreign_entry
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.presets import paper_disturbance, paper_task
from coopmanip.simulation import SensorNoise, simulate
from coopmanip.synthesis.game import solve_game_theory

#: Friction of the base truth (N m s/rad and N m per joint): the order of the scenarios'
#: calibrated default; any positive value serves these tests.
FRICTION = 0.03

#: Uncertainty that acts through the plant's inputs (parameter error and joint
#: disturbance), the class the H∞ design attenuates (paper eq. 24: w = M̂ T11 M̂⁻¹ τ̂_d).
INPUT_UNCERTAINTY = {
    "link_mass": {"dist": "uniform", "low": 0.8, "high": 1.2},
    "link_inertia": {"dist": "uniform", "low": 0.8, "high": 1.2},
    "object_mass": {"dist": "uniform", "low": 0.5, "high": 1.5},
    "disturbance_scale": {"dist": "uniform", "low": 2.0, "high": 10.0},
    "disturbance_phase": {"dist": "uniform", "low": -180.0, "high": 180.0},
}


def game_inputs(gamma: float = 4.0, *, R: float = 1.0, duration: float = 0.3, sensors=SensorNoise(),
                underactuated: bool = False, name: str | None = None) -> CampaignInputs:
    """Paper §6.1 game-theory controller (Q1 = I, Q2 = 10 I, Q12 = 0) on the UArm II pair."""
    nominal = uarm2_system(underactuated=underactuated)
    truth = uarm2_system(underactuated=underactuated, viscous=(FRICTION,) * 3, coulomb=(FRICTION,) * 3)
    sol = solve_game_theory(gamma=gamma, Q1=np.eye(3), Q2=10 * np.eye(3), Q12=np.zeros((3, 3)), R=R * np.eye(3))
    ctrl = CooperativeController(system=nominal, task=paper_task(), law=GameTheoryLaw(sol),
                                 squeeze=SqueezeLaw(np.asarray(0.9), np.asarray(0.0)), dt=0.001,
                                 name=name or f"game-g{gamma:g}")
    return CampaignInputs(controller=ctrl, system=truth, disturbance=paper_disturbance(), dt=0.001,
                          duration=duration, t_r=duration, sensors=sensors, name=name or f"game-g{gamma:g}")


def same_table(a, b) -> bool:
    """Equal column by column, NaN equal to NaN (``pa.Table.equals`` says NaN ≠ NaN)."""
    if a.column_names != b.column_names or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x = a.column(name).to_numpy(zero_copy_only=False)
        y = b.column(name).to_numpy(zero_copy_only=False)
        if x.dtype.kind == "f":
            if not np.array_equal(x, y, equal_nan=True):
                return False
        elif list(x) != list(y):
            return False
    return True


@pytest.fixture(scope="module")
def spec():
    """The default uncertainty plus sensor noise, so per-sample σ is exercised too."""
    return parse_uncertainty({**DEFAULT_UNCERTAINTY, "sensor_q": {"dist": "uniform", "low": 0.0, "high": 2e-4},
                              "sensor_h": {"dist": "normal", "mean": 0.01, "std": 0.005, "low": 0.0, "high": 0.02}})


@pytest.fixture(scope="module")
def inputs():
    return game_inputs(duration=0.2)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, inputs, spec):
    """12 samples, in this process, chunks of 5: the results every other way must reproduce."""
    out = tmp_path_factory.mktemp("reference")
    result = run_campaign(inputs, spec, samples=12, seed=11, out_dir=out, chunk_size=5, scheduler="inline")
    return result, pq.read_table(result.results)


# --- uncertainty model --------------------------------------------------------------------------


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), cuts=st.lists(st.integers(1, 39), max_size=4))
def test_a_sample_depends_only_on_seed_and_index(seed, cuts):
    s = parse_uncertainty(None)
    whole = draw(s, 40, seed)
    bounds = [0, *sorted(set(cuts)), 40]
    parts = [draw(s, b - a, seed, a) for a, b in zip(bounds[:-1], bounds[1:])]
    for name in whole.column_names:
        assert np.concatenate([p.column(name).to_numpy() for p in parts]).tolist() == \
            whole.column(name).to_numpy().tolist()


def test_draws_of_one_quantity_ignore_the_others():
    one = parse_uncertainty({"coulomb": DEFAULT_UNCERTAINTY["coulomb"]})
    many = parse_uncertainty(None)
    a, b = draw(one, 20, 3), draw(many, 20, 3)
    for name in columns(one):
        assert a.column(name).to_pylist() == b.column(name).to_pylist()
    assert a.column("noise_seed").to_pylist() == b.column("noise_seed").to_pylist()
    assert draw(one, 5, 4).column("coulomb_a1j1").to_pylist() != a.column("coulomb_a1j1").to_pylist()[:5]


def test_distributions_stay_in_their_support_with_the_right_moments():
    s = parse_uncertainty({
        "link_mass": {"dist": "uniform", "low": 0.9, "high": 1.3, "per": "shared"},
        "object_mass": {"dist": "normal", "mean": 1.0, "std": 0.2, "low": 0.8, "high": 1.5},
        "coulomb": {"dist": "fixed", "value": 1.7, "per": "shared"},
    })
    t = draw(s, 4000, 5)
    u = t.column("link_mass").to_numpy()
    z = t.column("object_mass").to_numpy()
    assert u.min() >= 0.9 and u.max() <= 1.3 and z.min() >= 0.8 and z.max() <= 1.5
    assert set(t.column("coulomb").to_pylist()) == {1.7}
    # moments of the uniform and of the truncated normal (scipy's truncnorm is the oracle);
    # 4 standard errors of the mean: a false failure has probability < 1e-4
    assert abs(u.mean() - 1.1) < 4 * (0.4 / np.sqrt(12)) / np.sqrt(u.size)
    tn = truncnorm((0.8 - 1.0) / 0.2, (1.5 - 1.0) / 0.2, loc=1.0, scale=0.2)
    assert abs(z.mean() - tn.mean()) < 4 * tn.std() / np.sqrt(z.size)


@pytest.mark.parametrize("table, words", [
    ({"link_mass": {"dist": "uniform", "low": 1.2, "high": 1.0}}, ["link_mass", "empty support", "low ≤ high"]),
    ({"object_mass": {"dist": "normal", "mean": 1.0, "std": -0.1, "low": 0.5, "high": 1.5}},
     ["object_mass.std", "≥ 0"]),
    ({"coulomb": {"dist": "normal", "mean": 3.0, "std": 0.0, "low": 0.5, "high": 1.5}}, ["coulomb", "empty support"]),
    ({"link_mass": {"dist": "uniform", "low": -0.1, "high": 1.0}}, ["link_mass.low", "> 0"]),
    ({"sensor_q": {"dist": "uniform", "low": -1e-3, "high": 1e-3}}, ["sensor_q.low", "≥ 0"]),
    ({"link_mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "per": "grasp"}}, ["link_mass.per", "link, arm"]),
    ({"link_mass": {"dist": "beta", "a": 1}}, ["link_mass.dist", "'uniform'"]),
    ({"link_mas": {"dist": "uniform", "low": 0.9, "high": 1.1}}, ["link_mas", "unknown key", "link_mass"]),
    ({"link_mass": {"dist": "uniform", "low": 0.9}}, ["link_mass.high", "missing"]),
    ({"link_mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "scale": 2}}, ["link_mass.scale", "allowed keys"]),
])
def test_bad_tables_name_the_field_and_the_allowed_range(table, words):
    with pytest.raises(UncertaintyError) as err:
        parse_uncertainty(table)
    assert len(err.value.lines) == 1
    for w in words:
        assert w in err.value.lines[0]


def test_overrides_change_one_key_replace_or_remove_a_distribution():
    t = apply_uncertainty_overrides(None, ["uncertainty.link_mass.high=1.4", "coulomb='none'",
                                           'uncertainty.object_mass={dist="fixed", value=2}'])
    s = parse_uncertainty(t)
    assert s.link_mass.high == 1.4 and s.link_mass.low == 0.8 and s.coulomb is None and s.object_mass.value == 2
    with pytest.raises(UncertaintyError, match="unknown quantity 'mass'"):
        apply_uncertainty_overrides(None, ["uncertainty.mass=1"])


def test_apply_multiplies_factors_and_adds_offsets():
    base = uarm2_system(viscous=(0.02, 0.03, 0.04), coulomb=(FRICTION,) * 3)
    dist = paper_disturbance()
    s = parse_uncertainty({
        "link_mass": {"dist": "fixed", "value": 1.5, "per": "arm"},
        "viscous": {"dist": "fixed", "value": 2.0, "per": "joint"},
        "object_inertia": {"dist": "fixed", "value": 0.5},
        "grasp_beta": {"dist": "fixed", "value": 3.0, "per": "grasp"},
        "grasp_rx": {"dist": "fixed", "value": 0.001, "per": "shared"},
        "disturbance_scale": {"dist": "fixed", "value": 2.0},
        "disturbance_phase": {"dist": "fixed", "value": 90.0, "per": "joint"},
    })
    row = draw(s, 1, 0).to_pylist()[0]
    system, d = apply(row, base, dist)
    for a, b in zip(system.arms, base.arms):
        np.testing.assert_allclose(a.masses, 1.5 * np.asarray(b.masses), rtol=1e-15)
        np.testing.assert_allclose(a.H, 1.5 * b.H, rtol=1e-14)  # lever products follow the masses
        np.testing.assert_allclose(a.viscous, 2.0 * np.asarray(b.viscous), rtol=1e-15)
        assert a.inertias == b.inertias and a.coulomb == b.coulomb
    assert system.obj.mass == base.obj.mass and system.obj.inertia == 0.5 * base.obj.inertia
    for g, g0 in zip(system.obj.grasps, base.obj.grasps):
        np.testing.assert_allclose(g, (g0[0] + 0.001, g0[1], g0[2] + np.radians(3.0)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(d.amplitude, 2.0 * np.asarray(dist.amplitude), rtol=1e-15)
    np.testing.assert_allclose(d.phase, np.asarray(dist.phase) + np.pi / 2, rtol=1e-15)
    assert d.frequency == dist.frequency


# --- the batched path ---------------------------------------------------------------------------


def test_batched_path_agrees_with_single_runs(reference, inputs, spec):
    """Each row against ``simulate(...)`` of the same drawn sample, indexes recomputed from the
    trajectory. Both paths run the same compiled loop and record the same bits
    (tests/test_kernels.py); the indexes differ only by the summation order of the integrals
    (step by step in the kernel, pairwise in numpy) and the rounding of the reference
    (numpy's and the kernel's quintic): 1e-12 relative."""
    _, table = reference
    rows = table.to_pylist()
    for i in (0, 7):
        case = sample_case(inputs, spec, 11, i)
        assert case.noise_seed == rows[i]["noise_seed"] and case.sensors.q == rows[i]["sensor_q"] > 0
        traj = simulate(case.plant, inputs.controller, inputs.duration, sensors=case.sensors, seed=case.noise_seed)
        arrays = traj.arrays()
        ix = performance_indexes(arrays, t_r=inputs.t_r)
        assert rows[i]["status"] == 0
        for name, value in (("L2_x", ix.L2_x), ("E_tau", ix.E_tau), ("E_h_oS", ix.E_h_oS)):
            assert rows[i][name] == pytest.approx(value, rel=1e-12), name
        rho = np.abs(arrays["x_o"] - arrays["x_o_des"]).max(axis=0) / np.asarray(inputs.rho_bound)
        rate = np.abs(arrays["dx_o"] - arrays["dx_o_des"]).max(axis=0) / np.asarray(inputs.rate_bound)
        for k, axis in enumerate(("x", "y", "phi")):
            assert rows[i][f"rho_ratio_{axis}"] == pytest.approx(rho[k], rel=1e-12)
            assert rows[i][f"rate_ratio_{axis}"] == pytest.approx(rate[k], rel=1e-12)
        assert rows[i]["lpv_valid"] == bool(rho.max() <= 1 and rate.max() <= 1)
        final = np.linalg.norm(arrays["x_o"][-1] - arrays["x_o_des"][-1])
        assert rows[i]["final_error"] == pytest.approx(final, rel=1e-12)


@pytest.mark.slow
def test_results_do_not_depend_on_chunks_or_workers(tmp_path, reference, inputs, spec):
    from distributed import LocalCluster

    _, ref = reference
    inline = run_campaign(inputs, spec, samples=12, seed=11, out_dir=tmp_path / "inline", chunk_size=12,
                          scheduler="inline", report=False)
    one = run_campaign(inputs, spec, samples=12, seed=11, out_dir=tmp_path / "one", chunk_size=4, workers=1,
                       report=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        two = run_campaign(inputs, spec, samples=12, seed=11, out_dir=tmp_path / "two", chunk_size=3,
                           scheduler=cluster.scheduler_address, report=False)
    for r in (inline, one, two):
        t = pq.read_table(r.results)
        assert t.column("sample").to_pylist() == list(range(12))
        assert same_table(t, ref)


@pytest.mark.slow
def test_resume_skips_finished_chunks_and_loses_nothing(tmp_path, reference, inputs, spec):
    _, ref = reference
    out = tmp_path / "resume"

    class Killed(Exception):
        pass

    reported = []

    def kill_after_two_chunks(done, total):  # called once before any chunk, then once per chunk
        reported.append(done)
        if len(reported) == 3:
            raise Killed

    with pytest.raises(Killed):
        run_campaign(inputs, spec, samples=12, seed=11, out_dir=out, chunk_size=5, scheduler="inline",
                     progress=kill_after_two_chunks)
    chunks = sorted((out / "chunks").glob("chunk-*.parquet"))
    kept = tuple(int(p.stem.split("-")[1]) for p in chunks)  # which two finish first depends on the threads
    assert len(kept) == 2 and set(kept) <= {0, 1, 2}
    assert not (out / "results.parquet").exists()
    stamps = {p.name: p.stat().st_mtime_ns for p in chunks}
    time.sleep(0.01)
    calls = []
    result = run_campaign(inputs, spec, samples=12, seed=11, out_dir=out, chunk_size=5, scheduler="inline",
                          progress=lambda d, t: calls.append(d))
    assert result.skipped == kept and result.computed == tuple({0, 1, 2} - set(kept))
    assert calls == [reported[-1], 12]
    assert {p.name: p.stat().st_mtime_ns for p in chunks} == stamps  # never rewritten
    assert same_table(pq.read_table(result.results), ref)
    again = run_campaign(inputs, spec, samples=12, seed=11, out_dir=out, chunk_size=5, scheduler="inline")
    assert again.computed == () and again.skipped == (0, 1, 2)
    with pytest.raises(CampaignError, match="another campaign.*seed"):
        run_campaign(inputs, spec, samples=12, seed=12, out_dir=out, chunk_size=5, scheduler="inline")
    with pytest.raises(CampaignError, match="chunk_size"):
        run_campaign(inputs, spec, samples=12, seed=11, out_dir=out, chunk_size=6, scheduler="inline")
    with pytest.raises(CampaignError, match="inputs: another plant, controller"):
        run_campaign(game_inputs(gamma=3.0, duration=0.2), spec, samples=12, seed=11, out_dir=out, chunk_size=5,
                     scheduler="inline")


def test_a_failing_chunk_is_retried_on_dask(tmp_path, monkeypatch, reference, inputs, spec):
    """A task that raises once per chunk: Dask's retries rerun it; nothing else changes."""
    from distributed import Client, LocalCluster

    _, ref = reference
    real = runner.simulate_rows
    failures: dict[int, int] = {}

    def flaky(job, systems, disturbances, sensors, **kw):
        key = int(sensors.seed[0])
        failures[key] = failures.get(key, 0) + 1
        if failures[key] == 1:
            raise RuntimeError("worker lost")
        return real(job, systems, disturbances, sensors, **kw)

    monkeypatch.setattr(runner, "simulate_rows", flaky)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster, set_as_default=False) as client:
        result = run_campaign(inputs, spec, samples=12, seed=11, out_dir=tmp_path / "retry", chunk_size=6,
                              scheduler=client, report=False)
    assert sorted(failures.values()) == [2, 2]  # two chunks, each failed once and then ran
    assert same_table(pq.read_table(result.results), ref)
    def always(*args, **kw):
        raise RuntimeError("always")

    monkeypatch.setattr(runner, "simulate_rows", always)
    with pytest.raises(CampaignError, match=r"chunk 0 \(samples 0–5\) failed after 2 attempts: RuntimeError: always"):
        run_campaign(inputs, spec, samples=6, seed=11, out_dir=tmp_path / "fail", chunk_size=6, scheduler="inline",
                     retries=1)


# --- reports ------------------------------------------------------------------------------------


def test_summary_and_files_describe_the_results(tmp_path, inputs):
    """Some grasps moved out of reach: diverged samples are counted and left out of the statistics."""
    s = parse_uncertainty({"grasp_rx": {"dist": "uniform", "low": -0.3, "high": 0.0, "per": "shared"}})
    result = run_campaign(inputs, s, samples=8, seed=2, out_dir=tmp_path, chunk_size=8, scheduler="inline")
    t = pq.read_table(result.results)
    status = np.asarray(t.column("status").to_pylist())
    assert 0 < (status != 0).sum() < 8, "the test needs both finished and diverged samples"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["diverged_share"] == pytest.approx((status != 0).mean())
    assert summary["status_counts"]["finished"] == (status == 0).sum()
    l2 = t.column("L2_x").to_numpy(zero_copy_only=False)
    assert np.isnan(l2[status != 0]).all() and np.isfinite(l2[status == 0]).all()
    stats = summary["indexes"]["L2_x"]
    ok = l2[status == 0]
    assert stats["mean"] == pytest.approx(ok.mean()) and stats["p95"] == pytest.approx(np.percentile(ok, 95))
    assert stats["worst"] == ok.max() and stats["worst_sample"] == int(np.flatnonzero(l2 == ok.max())[0])
    manifest = json.loads((tmp_path / "campaign.json").read_text())
    assert manifest["format"] == runner.FORMAT and manifest["samples"] == 8 and manifest["seed"] == 2
    assert manifest["uncertainty"] == {"grasp_rx": {"dist": "uniform", "low": -0.3, "high": 0.0, "per": "shared"}}
    for name in ("summary.md", "figures/index_histograms.png", "figures/index_boxplots.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert not list(tmp_path.rglob(".*.tmp*"))  # atomic writes leave no temporary files
    assert set(INDEX_COLUMNS) <= set(t.column_names)


# --- what the theory predicts ---------------------------------------------------------------------


def test_gamma_alone_does_not_change_the_paper_weights_loop(tmp_path):
    """With R = I and scalar Q1, Q2, T11 = r·I with r² = γ²/(γ² − 1) and T12 = 10 r·I, so in eq. (25)
    ẍ_c = ẍ^d − 10 ė − M̂⁻¹(Ĉ + R⁻¹)(ė + 10 e): r cancels and the closed loop does not depend on γ.
    Campaigns at γ = 8, 4, 2 must agree to round-off (1e-9 relative: r is a rounded square root)."""
    s = parse_uncertainty(INPUT_UNCERTAINTY)
    runs = [pq.read_table(run_campaign(game_inputs(g, duration=0.2), s, samples=4, seed=1, out_dir=tmp_path / f"g{g}",
                                       chunk_size=4, scheduler="inline", report=False).results) for g in (8, 4, 2)]
    for t in runs[1:]:
        np.testing.assert_allclose(t.column("L2_x").to_numpy(), runs[0].column("L2_x").to_numpy(), rtol=1e-9)


@pytest.mark.slow
def test_worst_case_tracking_error_falls_with_gamma(tmp_path):
    """The attenuation γ can only go below √λ_max(R) (R < γ²I, eq. 27); the family R = γ²/2 · I
    (paper Q1, Q2, Q12) lowers γ by raising the feedback R⁻¹. Over identical draws of the
    uncertainty H∞ attenuates (parameter error and joint disturbance), the worst case and the
    mean of L2[x̃] must fall strictly as γ goes 8 → 4 → 2, and the paired differences agree."""
    s = parse_uncertainty(INPUT_UNCERTAINTY)
    inputs = [game_inputs(g, R=g * g / 2, duration=0.5, name=f"gamma-{g}") for g in (8, 4, 2)]
    result = run_comparison(inputs, s, samples=12, seed=1, out_dir=tmp_path, chunk_size=12, scheduler="inline")
    worst = [result.campaigns[f"gamma-{g}"].summary["indexes"]["L2_x"]["worst"] for g in (8, 4, 2)]
    mean = [result.campaigns[f"gamma-{g}"].summary["indexes"]["L2_x"]["mean"] for g in (8, 4, 2)]
    assert worst[0] > worst[1] > worst[2] and mean[0] > mean[1] > mean[2]
    paired = result.comparison["paired"]
    assert paired["gamma-2"]["L2_x"]["mean_diff"] < paired["gamma-4"]["L2_x"]["mean_diff"] < 0
    assert paired["gamma-2"]["L2_x"]["ci95"][1] < 0
    assert (tmp_path / "comparison.md").stat().st_size > 0 and (tmp_path / "comparison.json").is_file()
    # paired: every controller saw the very same draws
    tables = [pq.read_table(r.results) for r in result.campaigns.values()]
    for t in tables[1:]:
        assert t.column("link_mass_a1l1").to_pylist() == tables[0].column("link_mass_a1l1").to_pylist()
    assert compare({n: pq.read_table(r.results) for n, r in result.campaigns.items()})["baseline"] == "gamma-8"


def test_a_comparison_reruns_in_its_folder_but_never_replaces_a_file_it_did_not_write(tmp_path):
    """A comparison's own files are listed in the folder's output record (coopmanip.files): a rerun in the same
    folder replaces them; a user's comparison.md there (or an edited one) is refused by name and kept as it is.
    (A file of that name with any content used to be overwritten.)"""
    s = parse_uncertainty(INPUT_UNCERTAINTY)
    inputs = [game_inputs(g, duration=0.1, name=f"gamma-{g}") for g in (8, 4)]
    run = dict(samples=2, seed=1, chunk_size=2, scheduler="inline")
    run_comparison(inputs, s, out_dir=tmp_path / "ok", **run)
    assert foreign_entry(tmp_path / "ok", only=("comparison.json", "comparison.md", "figures")) is None
    run_comparison(inputs, s, out_dir=tmp_path / "ok", **run)  # its own files: replaced
    (tmp_path / "ok" / "comparison.md").write_text("my edits\n", encoding="utf-8")
    with pytest.raises(CampaignError, match=r"comparison\.md \(changed since coopmanip wrote it\)"):
        run_comparison(inputs, s, out_dir=tmp_path / "ok", **run)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "comparison.md").write_text("my thesis notes\n", encoding="utf-8")
    with pytest.raises(CampaignError, match=r"comparison\.md.*no \.coopmanip-output\.json"):
        run_comparison(inputs, s, out_dir=mine, **run)
    assert (mine / "comparison.md").read_text(encoding="utf-8") == "my thesis notes\n"
    assert sorted(p.name for p in mine.iterdir()) == ["comparison.md"]


# --- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize("options, words", [
    (dict(samples=0), "samples: must be a whole number ≥ 1, got 0"),
    (dict(samples=-3), "samples"),
    (dict(samples=4, chunk_size=0), "chunk_size"),
    (dict(samples=4, seed=-1), "seed"),
    (dict(samples=4, workers=0), "workers"),
])
def test_bad_options_are_refused_before_anything_runs(tmp_path, inputs, spec, options, words):
    options = {"seed": 0, **options}
    with pytest.raises(CampaignError, match=words):
        run_campaign(inputs, spec, out_dir=tmp_path / "x", scheduler="inline", **options)
    assert not (tmp_path / "x").exists()


def test_unreachable_scheduler_is_one_clear_error(tmp_path, monkeypatch, inputs, spec):
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1.0)
    start = time.perf_counter()
    with pytest.raises(CampaignError, match=r"scheduler tcp://127\.0\.0\.1:9: cannot connect within 1 s"):
        run_campaign(inputs, spec, samples=2, seed=0, out_dir=tmp_path, scheduler="tcp://127.0.0.1:9")
    assert time.perf_counter() - start < 30


# --- a scenario built as for a single run -----------------------------------------------------


def test_campaign_inputs_check_the_task_path_over_the_same_horizon_as_a_run(monkeypatch, tmp_path):
    """A 0.2 s run of a task that leaves the workspace after 0.2 s is refused by both paths alike."""
    from coopmanip.campaign.runner import campaign_inputs
    from coopmanip.experiments.build import TaskPathError, build_experiment
    from coopmanip.experiments.scenario import load_scenario

    monkeypatch.setenv("COOPMANIP_CACHE", str(tmp_path))
    scenario = load_scenario("uarm2-full-game", ["simulation.duration=0.2", "task.x_end=[0.6, 0.4, 0]"])
    with pytest.raises(TaskPathError, match=r"task path at t = ") as run_error:
        build_experiment(scenario)
    assert float(str(run_error.value).split("t = ")[1].split(" s")[0]) > 0.2  # beyond the run, inside the task
    with pytest.raises(TaskPathError) as campaign_error:
        campaign_inputs(scenario)
    assert str(campaign_error.value) == str(run_error.value)


# --- a bundled scenario through the command line ------------------------------------------------


@pytest.mark.slow
def test_cli_runs_a_scenario_and_refuses_bad_input(tmp_path, capsys, monkeypatch):
    from coopmanip.campaign.cli import main

    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "cli"
    argv = ["campaign", "uarm2-full-game", "--samples", "3", "--set", "simulation.duration=0.2",
            "--set", "uncertainty.link_mass.high=1.3", "--scheduler", "inline", "--chunk-size", "2", "--out",
            str(out), "--seed", "4", "-q"]
    assert main(argv) == 0
    assert capsys.readouterr().out.strip() == str(out / "summary.md")
    manifest = json.loads((out / "campaign.json").read_text())
    assert manifest["uncertainty"]["link_mass"]["high"] == 1.3 and manifest["scenario"]["name"] == "uarm2-full-game"
    assert pq.read_metadata(out / "results.parquet").num_rows == 3
    assert summarize(pq.read_table(out / "results.parquet"))["finished"] == 3
    for bad, words in (
        (["--samples", "0"], "--samples: must be a whole number ≥ 1, got 0"),
        (["--samples", "2", "--set", "uncertainty.coulomb.low=2.0"], "uncertainty.coulomb: empty support"),
        (["--samples", "2", "--scheduler", "tcp://127.0.0.1:9", "--set", "simulation.duration=0.2"],
         "scheduler tcp://127.0.0.1:9: cannot connect"),
        (["--samples", "2", "--set", "controller.gama=3"], "unknown key 'gama'"),
    ):
        code = main(["campaign", "uarm2-full-game", "--out", str(tmp_path / "bad"), "-q", *bad])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and words in err[0] and "Traceback" not in err[0], (bad, err)


@pytest.mark.slow
def test_cli_reads_the_uncertainty_table_of_a_scenario_file(tmp_path, capsys):
    from coopmanip.campaign.cli import main

    path = tmp_path / "robust.toml"
    path.write_text('name = "robust"\n[controller]\nkind = "game"\n[simulation]\nduration = 0.2\n'
                    '[uncertainty]\ncoulomb = {dist = "normal", mean = 1, std = 0.2, low = 0.5, high = 1.5}\n',
                    encoding="utf-8")
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--samples", "2", "--scheduler", "inline", "--out", str(out), "-q",
                 "--set", "uncertainty.coulomb.per='shared'"]) == 0
    manifest = json.loads((out / "campaign.json").read_text())
    assert manifest["uncertainty"] == {"coulomb": {"dist": "normal", "mean": 1.0, "std": 0.2, "low": 0.5,
                                                   "high": 1.5, "per": "shared"}}
    assert manifest["columns"] == ["coulomb"] and manifest["scenario"]["name"] == "robust"
    capsys.readouterr()


def test_campaign_validates_its_uncertainty_table_and_a_single_run_ignores_it(tmp_path, capsys):
    from coopmanip.campaign.cli import main
    from coopmanip.experiments.scenario import load_scenario

    path = tmp_path / "robust.toml"
    path.write_text('name = "robust"\n[controller]\nkind = "game"\n[simulation]\nduration = 0.2\n'
                    '[uncertainty]\nlink_mass = {dist = "uniform", low = "a", high = 1.2}\n', encoding="utf-8")
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--samples", "2", "--scheduler", "inline", "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["coopmanip: error: uncertainty.link_mass.low: must be a valid number, got 'a'"]
    assert not out.exists()
    scenario = load_scenario(path)  # the table is the campaign's: carried, not validated, by the scenario
    assert scenario.uncertainty == {"link_mass": {"dist": "uniform", "low": "a", "high": 1.2}}

"""Campaigns that tell the truth, and a campaign's bad input.

* A ``--scheduler`` that is not a reachable ``tcp://HOST:PORT`` is one line naming the address and what is
  wrong (no traceback from Dask's ``Client.__del__``, no "unexpected" error, no wait for a timeout where the
  connection is refused at once).
* :class:`coopmanip.plant.SimulationError` carries why and when a run stopped as fields; the per-sample path
  writes them into its rows without reading the message.
* A campaign that sets no chunk size gives every worker a share (a small campaign is not one task on one
  core) and the per-sample path reports progress sample by sample; a resumed campaign keeps its chunking.
* ρ/ν validity is reported for a quasi-LPV law alone.
* A local cluster leaves no Dask scratch folder or lock behind, and its HTTP server takes a free port quietly.
* Every distribution field is bounded and every error line is short (property tests over the whole
  ``[uncertainty]`` surface and the campaign's options).
* Faults run on the per-sample path: a row replays as its single run.
* Interrupted campaigns (SIGINT to the whole process group, SIGTERM to the command) end with one line, leave
  no scratch lock and resume to the same numbers without redoing finished chunks.

Runs are a few control steps long: what is tested is the handling, not the dynamics.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pickle
import shutil
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import cli, one_error_line, same_bits
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import coopmanip
from coopmanip.campaign import report, runner
from coopmanip.campaign.runner import (
    BATCH_CHUNK,
    MAX_CHUNKS,
    CampaignError,
    campaign_inputs,
    default_chunk_size,
    run_campaign,
    scheduler_address,
)
from coopmanip.campaign.uncertainty import FIELDS, MAX_LINE, UncertaintyError, parse_uncertainty
from coopmanip.experiments.scenario import load_scenario
from coopmanip.kernels.loop import BLOCK
from coopmanip.plant import STATUS_NONFINITE, STATUS_SPEED, STATUS_UNREACHABLE, Plant, SimulationError

SRC = Path(coopmanip.__file__).resolve().parents[1]
SHORT = "simulation.duration=0.02"  # 20 control steps


pytestmark = pytest.mark.usefixtures("module_synthesis_cache")


def _env(**extra) -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, **extra}


def console(argv, **kw) -> subprocess.CompletedProcess:
    """``coopmanip ARGV`` as a process: the real exit status and streams (what a Dask ``__del__`` prints too)."""
    return subprocess.run([sys.executable, "-m", "coopmanip.cli", *map(str, argv)], capture_output=True, text=True,
                          env=_env(), timeout=300, check=False, **kw)




def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --- the scheduler's address ------------------------------------------------------------------------


@pytest.mark.parametrize("address, words", [
    ("garbage", "scheduler garbage: not an address tcp://HOST:PORT"),
    ("tls://127.0.0.1:8786", "scheduler tls://127.0.0.1:8786: the 'tls' protocol needs TLS certificates"),
    ("tcp://127.0.0.1:99999", "scheduler tcp://127.0.0.1:99999: Port out of range"),
    ("tcp://127.0.0.1", "scheduler tcp://127.0.0.1: not an address tcp://HOST:PORT"),
])
def test_a_bad_scheduler_address_is_one_line_and_nothing_else(tmp_path, address, words):
    r = console(["campaign", "uarm2-full-game", "--samples", "2", "--set", SHORT, "--scheduler", address,
                 "--out", tmp_path / "out", "-q"])
    assert r.returncode == 2 and r.stdout == ""
    assert words in one_error_line(r.stderr)  # and no "Exception ignored in Client.__del__" traceback after it
    assert not (tmp_path / "out").exists()


def test_a_refused_connection_is_told_at_once_not_after_the_timeout(tmp_path, monkeypatch):
    """A closed port refuses the connection: the error says so (it did not wait for the connect timeout)."""
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 30.0)
    port = _free_port()
    code, out, err = cli(["campaign", "uarm2-full-game", "--samples", "2", "--set", SHORT, "--scheduler",
                          f"tcp://127.0.0.1:{port}", "--out", tmp_path / "out", "-q"])
    assert code == 2 and out == ""
    assert f"scheduler tcp://127.0.0.1:{port}: cannot connect within 30 s (Connection refused)" in one_error_line(err)


def test_a_port_where_no_dask_scheduler_answers_is_one_line(tmp_path, monkeypatch):
    """A server that accepts and stays silent (not a Dask scheduler, which speaks first): refused after the
    connect timeout, not waited on until it hangs up."""
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1.0)
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(4)
        address = "tcp://127.0.0.1:%d" % server.getsockname()[1]
        code, out, err = cli(["campaign", "uarm2-full-game", "--samples", "2", "--set", SHORT, "--scheduler",
                              address, "--out", tmp_path / "out", "-q"])
    assert code == 2 and out == ""
    assert f"scheduler {address}: cannot connect within 1 s (nothing answered there" in one_error_line(err)


@given(st.text(max_size=80))
@settings(max_examples=200, deadline=None)
def test_any_scheduler_text_is_an_address_or_one_short_line_naming_it(text):
    try:
        host_port = scheduler_address(text)
    except CampaignError as err:
        line = str(err)
        assert "\n" not in line and len(line) < 400 and line.startswith("scheduler ")
    else:
        assert text == "inline" or (host_port[0] and 1 <= host_port[1] <= 65535)


# --- SimulationError's fields -----------------------------------------------------------------------


def _game(duration: float = 0.02):
    from coopmanip.experiments.build import build_experiment

    return build_experiment(load_scenario("uarm2-full-game", [f"simulation.duration={duration}"]))


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_diverging_run_says_why_and_when_in_fields(engine):
    """A plant whose divergence limit is below any speed stops at the first control step: status SPEED, t = dt."""
    from coopmanip.simulation import simulate

    e = _game()
    plant = Plant(e.truth, disturbance=e.plant.disturbance, max_speed=1e-9)
    with pytest.raises(SimulationError) as err:
        simulate(plant, e.controller, 0.02, engine=engine)
    assert err.value.status == STATUS_SPEED and math.isclose(err.value.time, e.controller.dt)
    again = pickle.loads(pickle.dumps(err.value))  # as a worker process hands it back
    assert (again.status, again.time, str(again)) == (err.value.status, err.value.time, str(err.value))


def test_a_refused_run_has_no_status():
    from coopmanip.simulation import control_steps

    with pytest.raises(SimulationError) as err:
        control_steps(1e-6, 1e-3, n=3, n_q=6, m=2)
    assert err.value.status is None and err.value.time is None
    assert {STATUS_UNREACHABLE, STATUS_NONFINITE, STATUS_SPEED} == {1, 2, 3}  # results.parquet's codes


def test_the_per_sample_path_writes_the_fields_not_the_message(monkeypatch):
    """A sample whose run stops with a message in no known form still gets its status and time."""
    from coopmanip.campaign import spatial

    inputs = campaign_inputs(load_scenario("uarm2-full-game", [SHORT]))
    job = spatial.sample_job(inputs, parse_uncertainty({}), 0)

    def stops(*args, **kwargs):
        raise SimulationError("the plant gave up", status=STATUS_NONFINITE, time=0.0125)

    monkeypatch.setattr(spatial, "simulate", stops)
    table = spatial.run_sample_chunk(job, 0, 2)
    assert table.column("status").to_pylist() == [STATUS_NONFINITE] * 2
    assert table.column("fail_time").to_pylist() == [0.0125] * 2


# --- chunking and progress --------------------------------------------------------------------------


@given(samples=st.integers(1, 10**6), parallel=st.integers(1, 64), batched=st.booleans())
def test_the_default_chunk_size_gives_every_worker_a_share(samples, parallel, batched):
    size = default_chunk_size(samples, batched=batched, parallel=parallel)
    chunks = -(-samples // size)
    assert 1 <= size and chunks <= MAX_CHUNKS
    if not batched:
        assert size == 1 or chunks == MAX_CHUNKS or size == -(-samples // MAX_CHUNKS)
        return
    assert size <= BATCH_CHUNK
    assert chunks >= min(parallel, samples) or size == BATCH_CHUNK  # a share each, until chunks are full
    if size > BLOCK:
        assert size % BLOCK == 0  # whole blocks of lanes


def test_a_small_campaign_uses_every_worker_and_reports_each_share(tmp_path):
    inputs = campaign_inputs(load_scenario("uarm2-full-game", [SHORT]))
    seen = []
    result = run_campaign(inputs, parse_uncertainty(None), samples=50, seed=3, out_dir=tmp_path / "c", workers=2,
                          progress=lambda done, total: seen.append(done), report=False)
    assert json.loads((tmp_path / "c" / "campaign.json").read_text())["chunk_size"] == 25
    assert result.computed == (0, 1) and seen == [0, 25, 50]
    one = run_campaign(inputs, parse_uncertainty(None), samples=50, seed=3, out_dir=tmp_path / "one", chunk_size=64,
                       scheduler="inline", report=False)
    assert same_bits(pq.read_table(one.results), pq.read_table(result.results))  # the chunking changes no bit


def test_a_resumed_campaign_keeps_its_chunking_whatever_the_workers(tmp_path):
    inputs = campaign_inputs(load_scenario("uarm2-full-game", [SHORT]))
    spec = parse_uncertainty(None)
    first = run_campaign(inputs, spec, samples=12, seed=1, out_dir=tmp_path, chunk_size=3, scheduler="inline",
                         report=False)
    (tmp_path / "chunks" / "chunk-000002.parquet").unlink()  # as if the campaign had been stopped there
    again = run_campaign(inputs, spec, samples=12, seed=1, out_dir=tmp_path, workers=1, report=False)
    assert again.computed == (2,) and again.skipped == (0, 1, 3)
    assert same_bits(pq.read_table(again.results), pq.read_table(first.results))


# --- ρ/ν validity -----------------------------------------------------------------------------------


def _table(lpv_valid: list[bool]) -> pa.Table:
    n = len(lpv_valid)
    cols = {"sample": pa.array(range(n), pa.int64()), "status": pa.array([0] * n, pa.int64()),
            **{k: pa.array(np.linspace(0.5, 1.5, n)) for k in report.REPORT_INDEXES},
            "lpv_valid": pa.array(lpv_valid)}
    return pa.table(cols)


def test_validity_is_reported_for_a_quasi_lpv_law_alone():
    table = _table([True, False, False, True])
    lpv = report.summarize(table, law=report.QUASI_LPV_LAW)
    assert lpv["lpv_violation_share"] == 0.5 and "rho_ratio_max" in lpv["indexes"]
    for law in ("GameTheoryLaw", "ComputedTorqueLaw", None):
        other = report.summarize(table, law=law)
        assert other["lpv_violation_share"] is None
        assert not set(report.VALIDITY_INDEXES) & set(other["indexes"])


def test_a_game_theory_campaign_says_validity_does_not_apply(tmp_path):
    code, _, err = cli(["campaign", "uarm2-full-game", "--samples", "3", "--set", SHORT, "--scheduler", "inline",
                        "--out", tmp_path / "c", "-q"])
    assert code == 0, err
    text = (tmp_path / "c" / "summary.md").read_text(encoding="utf-8")
    assert "left the quasi-LPV validity set" not in text and "max |ρ|/P" not in text
    assert "ρ/ν validity: not applicable; the GameTheoryLaw position law has no validity set" in text
    assert json.loads((tmp_path / "c" / "summary.json").read_text())["lpv_violation_share"] is None


# --- the local cluster ------------------------------------------------------------------------------


def test_a_local_cluster_takes_a_free_port_quietly_and_leaves_no_scratch(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where Dask would put dask-scratch-space, here and in workers
    monkeypatch.setattr(tempfile, "tempdir", None)
    with socket.socket() as taken:
        with contextlib.suppress(OSError):
            taken.bind(("", 8787))  # the dashboard's default port, busy (if nobody has it already)
            taken.listen(1)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with runner._backend(1, None, in_process=False) as client:
                (folder,) = client.run(lambda dask_worker: dask_worker.local_directory).values()
                assert Path(folder).is_dir()
    assert not [str(w.message) for w in caught if "already in use" in str(w.message)]
    assert not Path(folder).exists() and list(tmp_path.iterdir()) == []


# --- the uncertainty table, bounded ----------------------------------------------------------------

_NUMBERS = st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                     st.sampled_from([1e300, -1e300, 1e7, -1e7, 1e6, 1e3, 0.0, 1.0, 5e-324]),
                     st.integers(-10**30, 10**30))


@st.composite
def _distributions(draw):
    kind = draw(st.sampled_from(["uniform", "normal", "fixed"]))
    keys = {"uniform": ("low", "high"), "normal": ("mean", "std", "low", "high"), "fixed": ("value",)}[kind]
    out = {"dist": kind, **{k: draw(_NUMBERS) for k in keys}}
    if draw(st.booleans()):
        out["low"], out["high"] = sorted((out.get("low", 0), out.get("high", 0)))
    return out


@given(name=st.sampled_from(list(FIELDS)), dist=_distributions())
@settings(max_examples=300, deadline=None)
def test_every_distribution_field_is_bounded_and_every_error_line_short(name, dist):
    try:
        spec = parse_uncertainty({name: dist})
    except UncertaintyError as err:
        assert err.lines and all(line.startswith(f"uncertainty.{name}") and len(line) <= MAX_LINE
                                 for line in err.lines), err.lines
        return
    d = getattr(spec, name)
    lo, hi = d.support()
    info = FIELDS[name]
    assert -info.maximum <= lo <= hi <= info.maximum
    for v in (getattr(d, k, 0.0) for k in ("mean", "std")):
        assert abs(v) <= info.maximum


@pytest.mark.parametrize("value", ["1e7", "1e300"])
def test_a_huge_fault_joint_is_one_short_line(tmp_path, value):
    code, out, err = cli(["campaign", "uarm2-fault-game", "--samples", "2", "--set", SHORT, "--set",
                          f"uncertainty.fault_joint={{dist='uniform', low=1, high={value}}}", "--scheduler",
                          "inline", "--out", tmp_path / "out", "-q"])
    line = one_error_line(err)
    assert code == 2 and "uncertainty.fault_joint.high" in line and len(line) < 300
    assert not (tmp_path / "out").exists()


def test_a_fault_joint_beyond_the_system_names_the_range_not_every_joint(tmp_path):
    code, _, err = cli(["campaign", "uarm2-fault-game", "--samples", "2", "--set", SHORT, "--set",
                        "uncertainty.fault_joint={dist='uniform', low=1, high=900}", "--scheduler", "inline",
                        "--out", tmp_path / "out", "-q"])
    assert code == 2
    assert "uncertainty.fault_joint: draws joints 1 … 899, but the system has joints 1 … 6" in one_error_line(err)


# --- the campaign's options as a whole --------------------------------------------------------------


_OPTION = st.one_of(st.integers(-5, 3), st.sampled_from([10**6 + 1, 10**9, 2**63, -(2**63)]))


@given(samples=_OPTION, chunk=st.one_of(st.none(), _OPTION, st.just(10**4 + 1)), seed=_OPTION,
       workers=st.one_of(st.none(), _OPTION, st.just(10**3)))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
def test_any_options_run_or_are_one_line_naming_the_flag(tmp_path_factory, samples, chunk, seed, workers):
    out = tmp_path_factory.mktemp("options") / "out"
    argv = ["campaign", "uarm2-full-game", "--samples", samples, "--seed", seed, "--set", SHORT, "--out", out, "-q"]
    argv += [] if chunk is None else ["--chunk-size", chunk]
    argv += [] if workers is None else ["--workers", workers]
    code, _, err = cli(argv)
    if code == 0:
        assert pq.read_metadata(out / "results.parquet").num_rows == samples
        return
    line = one_error_line(err)
    assert code == 2 and not out.exists()
    assert any(flag in line for flag in ("--samples", "--chunk-size", "--seed", "--workers")), line


# --- spatial campaigns: faults, bad folders, interruptions ------------------------------------------

SPATIAL = ["simulation.duration=0.015"]  # 15 control steps of the UR5e pair


@pytest.fixture(scope="module")
def spatial_inputs():
    pytest.importorskip("pinocchio")
    return campaign_inputs(load_scenario("ur5e-full-game", SPATIAL))


def _spatial_spec():
    from coopmanip.campaign.uncertainty import SPATIAL_DEFAULT_UNCERTAINTY

    return parse_uncertainty(None, default=SPATIAL_DEFAULT_UNCERTAINTY)


def test_a_spatial_campaign_over_faults_runs_and_replays_as_single_runs(tmp_path):
    """Faults on the per-sample path: the drawn joint fails at the drawn time, the controller switches after the
    drawn delay; each row is its single run (sample_case) to the bit, with a fault that changes the run."""
    pytest.importorskip("pinocchio")
    from coopmanip.campaign.runner import sample_case
    from coopmanip.simulation import simulate

    fault = ["faults=[{time = 0.004, arm = 1, joint = 2, detection_delay = 0.003}]"]
    inputs = campaign_inputs(load_scenario("ur5e-full-game", [*SPATIAL, *fault]))
    spec = parse_uncertainty({"fault_time": {"dist": "uniform", "low": 0.002, "high": 0.008},
                              "fault_joint": {"dist": "uniform", "low": 2, "high": 4},
                              "link_mass": {"dist": "uniform", "low": 0.9, "high": 1.1}})
    result = run_campaign(inputs, spec, samples=2, seed=4, out_dir=tmp_path / "c", scheduler="inline",
                          report=False)
    rows = pq.read_table(result.results).to_pylist()
    assert [r["status"] for r in rows] == [0, 0]
    for r in rows:
        case = sample_case(inputs, spec, 4, r["sample"])
        assert case.plant.fault is not None and case.plant.fault.joint == int(r["fault_joint"]) - 1
        assert case.switch is not None and math.isclose(case.switch.time, r["fault_time"] + 0.003)
        traj = simulate(case.plant, inputs.controller, 0.015, sensors=case.sensors, seed=case.noise_seed,
                        sensor_model=case.sensor_model, switch=case.switch)
        from coopmanip.experiments.indexes import performance_indexes

        assert performance_indexes(traj.arrays(), t_r=inputs.t_r).L2_x == r["L2_x"]
        healthy = simulate(case.plant.__class__(case.plant.system, disturbance=case.plant.disturbance),
                           inputs.controller, 0.015, sensors=case.sensors, seed=case.noise_seed,
                           sensor_model=case.sensor_model)
        assert not np.array_equal(healthy.tau, traj.tau)  # the fault took effect


def _lock_folder(path: Path):
    """``path`` made immutable (``chattr +i``: refused even to root), or the test skipped where that is not
    possible."""
    chattr = shutil.which("chattr")
    if chattr is None or subprocess.run([chattr, "+i", str(path)], capture_output=True).returncode != 0:
        pytest.skip("cannot make a folder read-only here (no chattr)")
    return lambda: subprocess.run([chattr, "-i", str(path)], check=True)


@pytest.mark.parametrize("where", ["read-only", "under a file", "cannot be made"])
def test_a_spatial_campaign_into_an_unwritable_folder_is_one_line_before_it_runs(tmp_path, where, monkeypatch):
    pytest.importorskip("pinocchio")
    started = []
    monkeypatch.setattr(runner, "_own_backend", lambda *a: started.append(a) or iter(()))
    if where == "read-only":
        out = tmp_path / "ro"
        out.mkdir()
        unlock = _lock_folder(out)
    elif where == "under a file":
        (tmp_path / "file").write_text("x")
        out, unlock = tmp_path / "file" / "out", lambda: None
    else:
        out, unlock = Path("/proc/coopmanip-campaign"), lambda: None
    try:
        code, _, err = cli(["campaign", "ur5e-full-game", "--samples", "2", *[a for s in SPATIAL for a in ("--set", s)],
                            "--out", out, "-q"])
    finally:
        unlock()
    line = one_error_line(err)
    assert code == 2 and str(out) in line and not started  # refused before any worker started
    if where == "read-only":
        assert list(out.iterdir()) == []


@pytest.mark.parametrize("argv, words", [
    (["--samples", "0"], "--samples: must be a whole number ≥ 1, got 0"),
    (["--samples", str(10**6 + 1)], "--samples: 1000001 is more than"),
    (["--workers", "0", "--samples", "2"], "--workers: must be a whole number in 1 …"),
])
def test_bad_spatial_options_are_one_line(tmp_path, argv, words):
    code, _, err = cli(["campaign", "ur5e-full-game", *argv, "--out", tmp_path / "out", "-q"])
    assert code == 2 and words in one_error_line(err) and not (tmp_path / "out").exists()


def test_a_bad_urdf_is_reported_before_any_worker_starts(tmp_path, monkeypatch):
    pytest.importorskip("pinocchio")
    started = []
    monkeypatch.setattr(runner, "_own_backend", lambda *a: started.append(a) or iter(()))
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'/>", encoding="utf-8")
    scenario = (SRC / "coopmanip" / "scenarios" / "ur5e-full-game.toml").read_text(encoding="utf-8")
    case = tmp_path / "case.toml"
    case.write_text(scenario.replace('urdf = "ur5e"', 'urdf = "bad.urdf"'), encoding="utf-8")
    assert "bad.urdf" in case.read_text(encoding="utf-8")
    code, _, err = cli(["campaign", case, "--samples", "2", "--workers", "2", "--out", tmp_path / "out", "-q"])
    assert code == 2 and "urdf" in one_error_line(err) and not started and not (tmp_path / "out").exists()


def _started(argv, tmp: Path) -> subprocess.Popen:
    """The command in a session of its own (a terminal's Ctrl-C goes to the whole group), temporaries in ``tmp``."""
    return subprocess.Popen([sys.executable, "-m", "coopmanip.cli", *map(str, argv)], env=_env(TMPDIR=str(tmp)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _chunks(out: Path) -> list[str]:
    folder = out / "chunks"
    return sorted(p.name for p in folder.glob("chunk-*.parquet")) if folder.is_dir() else []


@pytest.mark.parametrize("how", ["ctrl-c", "sigterm", "sigkill"])
@pytest.mark.slow
def test_an_interrupted_spatial_campaign_ends_in_one_line_and_resumes_to_the_same_numbers(tmp_path, how,
                                                                                          spatial_inputs):
    """Ctrl-C (SIGINT to the process group: the command and its Dask workers), SIGTERM to the command, or the
    command killed: it ends with one line (130, 143), no scratch folder or lock is left in the temporary
    folder, and the same campaign resumes without recomputing a finished chunk, to an undisturbed run's rows."""
    tmp, out = tmp_path / "tmp", tmp_path / "campaign"
    tmp.mkdir()
    argv = ["campaign", "ur5e-full-game", "--samples", "24", "--seed", "5", "--workers", "2", "--out", out, "-q",
            *[a for s in SPATIAL for a in ("--set", s)]]
    p = _started(argv, tmp)
    try:
        deadline = time.monotonic() + 400
        while not _chunks(out):
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "no chunk finished"
            time.sleep(0.01)
        if how == "ctrl-c":
            os.killpg(p.pid, signal.SIGINT)
        else:
            p.send_signal(signal.SIGTERM if how == "sigterm" else signal.SIGKILL)
        _, err = p.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)  # what a killed command left running (its workers)
    kept = _chunks(out)
    assert kept
    if how != "sigkill":
        assert p.returncode == {"ctrl-c": 130, "sigterm": 143}[how]
        assert ("interrupted" if how == "ctrl-c" else "terminated") in one_error_line(err)
        assert list(tmp.iterdir()) == []  # no dask-scratch-space, no worker lock
    spec = _spatial_spec()
    resumed = run_campaign(spatial_inputs, spec, samples=24, seed=5, out_dir=out, scheduler="inline", report=False)
    assert sorted(f"chunk-{c:06d}.parquet" for c in resumed.skipped) == kept  # nothing redone, nothing lost
    undisturbed = run_campaign(spatial_inputs, spec, samples=24, seed=5, out_dir=tmp_path / "undisturbed",
                               chunk_size=24, scheduler="inline", report=False)
    assert same_bits(pq.read_table(resumed.results), pq.read_table(undisturbed.results))


@pytest.mark.slow
def test_a_spatial_campaign_survives_the_loss_of_a_worker_mid_run(tmp_path, spatial_inputs):
    """The only worker is killed (SIGKILL) once the first sample is in; its nanny starts another, the samples
    it was running run again, and the rows are those of an undisturbed campaign, bit for bit."""
    from distributed import Client, LocalCluster

    spec = _spatial_spec()
    kw = {"samples": 4, "seed": 2, "report": False}
    undisturbed = run_campaign(spatial_inputs, spec, out_dir=tmp_path / "undisturbed", scheduler="inline", **kw)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster, set_as_default=False) as client:
        (first,) = client.run(os.getpid).values()
        reported = []

        def kill_after_the_first_sample(done, total):  # once before any chunk, then once per chunk
            reported.append(done)
            if len(reported) == 2:
                os.kill(first, signal.SIGKILL)

        killed = run_campaign(spatial_inputs, spec, out_dir=tmp_path / "killed", scheduler=client,
                              progress=kill_after_the_first_sample, **kw)
        (second,) = client.run(os.getpid).values()
    assert second != first and reported == [0, 1, 2, 3, 4]  # progress sample by sample
    assert killed.computed == (0, 1, 2, 3)
    assert same_bits(pq.read_table(killed.results), pq.read_table(undisturbed.results))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
@pytest.mark.slow
def test_a_very_large_campaign_ends_promptly_on_a_signal(tmp_path, sig):
    """A million samples on two workers, stopped once the first chunk is in: one line, the signal's status, the
    finished chunks kept (what a resumed run skips), nothing left in the temporary folder. (The wait for the end
    is bounded, as a guard against a hang, not timed.)"""
    tmp, out = tmp_path / "tmp", tmp_path / "campaign"
    tmp.mkdir()
    p = _started(["campaign", "uarm2-full-game", "--samples", 10**6, "--workers", "2", "--set", SHORT, "--out", out,
                  "-q"], tmp)
    try:
        deadline = time.monotonic() + 300
        while not _chunks(out):
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "no chunk finished"
            time.sleep(0.01)
        os.killpg(p.pid, sig) if sig == signal.SIGINT else p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 128 + sig
    assert "the finished chunks are kept" in one_error_line(err)
    assert _chunks(out) and list(tmp.iterdir()) == []

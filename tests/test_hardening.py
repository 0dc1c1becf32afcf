"""The command line's failure contract (``coopmanip --help``, "exit status"), tried the way a careless or hostile
user would: every failure is one line on stderr naming the field, file or time and what to change, exit status 2,
nothing written under ``--out`` nor left beside it; finished work is never lost.

* Property tests (hypothesis) draw non-finite, huge, negative, empty and wrong-typed values for every field of
  the scenario schema, found by walking its pydantic models, as ``--set`` overrides and inside whole scenario
  files, and for every quantity of a campaign's ``[uncertainty]`` table. A value that turns out to be valid
  for its field must give a finished run instead; the strategies are built so that few are.
* Fault injection: a campaign's only Dask worker killed mid-campaign, its scheduler lost and the same command
  resuming, a run killed (SIGKILL, SIGTERM) while it writes, a cached synthesis edited by hand.
* What a new user tries: a folder for a file, a file for a folder, a closed pipe, ``--out .``, stale locks.

Runs are 0.02 s long (20 control steps of 1 ms): what is tested is the handling, not the dynamics.
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import types
import typing
from pathlib import Path
from typing import Union

import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers import cli, one_error_line, same_bits
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import coopmanip
from coopmanip.campaign.uncertainty import FIELDS as UNCERTAIN_QUANTITIES
from coopmanip.experiments.scenario import Scenario, load_scenario, read_scenario_data
from coopmanip.experiments.scenario_errors import _is_model, _unwrap  # the schema walk the error lines use
from coopmanip.io.results import load_run

#: Every run's length: 20 control steps; the tests are about failing well, not about the dynamics.
SHORT = "simulation.duration=0.02"
#: The bundled scenario whose [controller] table has each kind's keys, and what keeps a valid draw quick.
BASES = {"game": ("uarm2-full-game", []), "lpv": ("uarm2-full-lpv", ["controller.grid_points=2"]),
         "computed-torque": ("uarm2-full-computed-torque", []), "hybrid": ("uarm2-under-hybrid", [])}
SRC = Path(coopmanip.__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("module_synthesis_cache")


def _env() -> dict[str, str]:
    """The environment of a child process that imports this coopmanip."""
    path = os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path}


def console(argv, **kw) -> subprocess.CompletedProcess:
    """``coopmanip ARGV`` as a process: the real exit status and streams."""
    return subprocess.run([sys.executable, "-m", "coopmanip.cli", *map(str, argv)], capture_output=True, text=True,
                          env=_env(), timeout=300, check=False, **kw)



def _sets(overrides) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def _listing(folder: Path) -> list[str]:
    """Every entry under ``folder``, hidden ones too."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# --- the schema, walked ---------------------------------------------------------------------------


def schema_leaves(model=Scenario, prefix: tuple = ()) -> list[tuple[str | None, tuple[str, ...]]]:
    """Every leaf field of the scenario schema: ``(controller kind or None, path)``; ``"[]"`` in a path stands
    for an entry of a list of tables (``[[system.arms]]``, ``[[faults]]``)."""
    out: list = []
    for name, field in model.model_fields.items():
        tp, path = _unwrap(field.annotation), prefix + (name,)
        if _is_model(tp):
            out += schema_leaves(tp, path)
        elif typing.get_origin(tp) in (Union, types.UnionType):  # [controller]: one table per kind
            for member in map(_unwrap, typing.get_args(tp)):
                kind = typing.get_args(member.model_fields["kind"].annotation)[0]
                out += [(kind, p) for _, p in schema_leaves(member, path)]
        elif typing.get_origin(tp) is list and _is_model(_unwrap(typing.get_args(tp)[0])):
            out += schema_leaves(_unwrap(typing.get_args(tp)[0]), path + ("[]",))
        else:
            out.append((None, path))
    return out


LEAVES = schema_leaves()
#: Fields a ``--set`` reaches on a bundled scenario (its [system] is the preset: no arms, no object).
SET_LEAVES = [(kind, ".".join(p)) for kind, p in LEAVES if "[]" not in p and p[:2] != ("system", "object")]
#: Fields inside lists of tables or the explicit object: set in whole scenario files.
FILE_LEAVES = [p for _, p in LEAVES if "[]" in p or p[:2] == ("system", "object")]


def test_the_walk_reaches_every_table_of_the_schema():
    tables = {".".join(p[:2]) if p[0] == "system" and len(p) > 2 else p[0] for _, p in LEAVES}
    assert tables >= {"system", "system.arms", "system.object", "plant", "task", "disturbance", "sensors",
                      "controller", "squeeze", "simulation", "faults", "uncertainty", "seed", "name"}
    assert {kind for kind, _ in LEAVES if kind} == set(BASES)
    assert len(SET_LEAVES) > 50 and len(FILE_LEAVES) > 15


# --- values a field should refuse ------------------------------------------------------------------


def _float_text(x: float) -> str:
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf") if math.isinf(x) else repr(x)


NON_FINITE = st.sampled_from(["nan", "+nan", "-nan", "inf", "+inf", "-inf"])
#: Beyond ±1e6, the range of every scenario number (scenario.MAX_MAGNITUDE), up to the largest float.
HUGE = st.one_of(st.sampled_from(["1e300", "-1e300", "1.7976931348623157e308", "1e7"]),
                 st.floats(min_value=1e6, exclude_min=True, allow_infinity=False).map(_float_text),
                 st.floats(max_value=-1e6, exclude_max=True, allow_infinity=False).map(_float_text))
#: Integers no float holds (309 digits and up), some beyond Python's 4300-digit conversion limit.
HUGE_INT = st.integers(309, 4400).map(lambda digits: "1" + "0" * digits)
NEGATIVE = st.one_of(st.sampled_from(["-1", "-0.5", "-1e-9", "-9223372036854775809"]),
                     st.floats(min_value=-1e6, max_value=-1e-12).map(_float_text))
EMPTY = st.sampled_from(['""', "''", "[]", "{}", "[[]]", "[{}]"])
WRONG_TYPE = st.one_of(
    st.sampled_from(['"abc"', "abc", "true", "false", '"nan"', '"1.0"', '["a"]', "{a = 1}", "{kind = 1}",
                     "1979-05-27", "07:32:00", "1979-05-27T07:32:00Z", "[true, false, true]", "[[1]]",
                     "[[nan, 1]]", "[1, [2]]", "1e-400", "0x7fffffffffffffff", "[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]"]),
    st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=6).map(json.dumps),
)
LISTS = st.lists(st.one_of(NON_FINITE, HUGE, NEGATIVE), min_size=1, max_size=7).map(lambda xs: f"[{', '.join(xs)}]")
#: At the edges of the range, often valid: the largest allowed magnitude and the smallest floats (a degree that
#: underflows to 0 rad, a quotient that overflows).
EDGES = st.sampled_from(["1e6", "-1e6", "999999.9", "1e-300", "5e-324", "-5e-324", "[5e-324, 5e-324, 5e-324]",
                         "[1e6, 1e6, 1e6]", "[0, 0, 0]"])
#: Mostly invalid for every field: NaN, ±inf, huge, negative, empty, wrong-typed, lists of such; and the edges.
VALUES = st.one_of(NON_FINITE, HUGE, HUGE_INT, NEGATIVE, EMPTY, WRONG_TYPE, LISTS, EDGES)


def _check_outcome(code: int, err: str, out: Path, *, field: str, left: list[str]) -> None:
    """Either a finished run (the value was valid for its field after all), or one error line naming the field
    (schema errors) and exit status 2, with nothing under ``--out`` and nothing new beside it (``left``)."""
    if code == 0:
        event("valid after all: the command finished")
        assert "error" not in err and "Traceback" not in err, err
        return
    event("refused")
    assert code == 2, (code, err)
    line = one_error_line(err)
    if "(with --set): " in line:  # refused by the schema: the line names the field
        assert field in line, (field, line)
    assert not out.exists()
    assert _listing(out.parent) == left


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(leaf=st.sampled_from(SET_LEAVES), text=VALUES)
@pytest.mark.slow
def test_a_bad_override_of_any_field_is_one_line_exit_2_and_writes_nothing(leaf, text):
    kind, key = leaf
    scenario, fast = BASES[kind or "game"]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        code, _, err = cli(["run", scenario, *_sets([SHORT, *fast, f"{key}={text}"]), "--out", out, "--no-figures",
                            "-q"])
        _check_outcome(code, err, out, field=key.rpartition(".")[2], left=[])
        if code == 0:
            load_run(out)  # complete, and it passes the checks on read


class _Raw(str):
    """A TOML literal written as it is (the drawn value)."""


def _toml(value) -> str:
    """``value`` as a TOML literal: tables inline, so that a whole scenario is one ``key = value`` per line."""
    if isinstance(value, _Raw):
        return str(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _float_text(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, (datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(map(_toml, value)) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value).__name__)


def _scenario_file(data: dict) -> str:
    return "".join(f"{json.dumps(k)} = {_toml(v)}\n" for k, v in data.items())


#: Two planar arms given explicitly (the UArm II preset's numbers, tests/test_scenarios.py), under game theory.
_PLANAR_ARM = {"lengths": [0.203, 0.203, 0.203], "masses": [0.85, 0.85, 0.625], "com": [0.096, 0.096, 0.077],
               "inertias": [0.0075, 0.0075, 0.006]}
FILE_BASES = {
    "planar": {"name": "planar", "controller": {"kind": "game"},
               "system": {"elbows": [-1, 1], "arms": [{"base": [0, 0, 0], **_PLANAR_ARM},
                                                      {"base": [0.45, 0, 0], **_PLANAR_ARM}],
                          "object": {"mass": 0.025, "inertia": 2.3e-5, "grasps": [[-0.046, 0, 90], [0.046, 0, 90]]}}},
    "urdf": read_scenario_data("ur5e-full-game")[0],
    "fault": read_scenario_data("uarm2-fault-game")[0],
}


def test_the_file_bases_are_valid_scenarios(tmp_path):
    for name, data in FILE_BASES.items():
        path = tmp_path / f"{name}.toml"
        path.write_text(_scenario_file(data), encoding="utf-8")
        assert read_scenario_data(path)[0] == data  # written as TOML and read back unchanged
        load_scenario(path)  # and valid


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(FILE_LEAVES), text=VALUES, spatial=st.booleans(), entry=st.integers(0, 1))
def test_a_bad_value_in_a_scenario_file_is_one_line_exit_2_and_writes_nothing(path, text, spatial, entry):
    data = copy.deepcopy(FILE_BASES["fault" if path[0] == "faults" else "urdf" if spatial else "planar"])
    node = data
    for part in path[:-1]:
        node = node[min(entry, len(node) - 1)] if part == "[]" else node[part]
    node[path[-1]] = _Raw(text)
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "in" / "case.toml"
        scenario.parent.mkdir()
        scenario.write_text(_scenario_file(data), encoding="utf-8")
        out = Path(tmp) / "out"
        code, _, err = cli(["run", scenario, "--set", SHORT, "--out", out, "--no-figures", "-q"])
        _check_outcome(code, err, out, field=path[-1], left=["in", "in/case.toml"])
        if code == 2 and "(with --set): " not in err:
            assert "case.toml" in err or path[-1] in err or re.search(r"\bt = [0-9.]+ s", err), err  # file, field, time


#: Every quantity of [uncertainty], each as a whole distribution and by each key a distribution may have.
UNCERTAINTY_KEYS = [f"uncertainty.{q}{'.' + k if k else ''}" for q in UNCERTAIN_QUANTITIES
                    for k in ("", "dist", "low", "high", "mean", "std", "value", "per")]


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(UNCERTAINTY_KEYS), text=VALUES)
@pytest.mark.slow
def test_a_bad_uncertainty_value_is_one_line_exit_2_and_writes_nothing(key, text):
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "campaign"
        code, _, err = cli(["campaign", "uarm2-fault-game", "--samples", "2", "--chunk-size", "2", "--scheduler",
                            "inline", *_sets([SHORT, f"{key}={text}"]), "--out", out, "-q"])
        _check_outcome(code, err, out, field=key.split(".")[1], left=[])
        if code == 2:
            assert key.split(".")[1] in err, err  # the quantity is named
        else:
            assert pq.read_metadata(out / "results.parquet").num_rows == 2


@pytest.mark.parametrize("argv, words", [
    (["run", "uarm2-full-game", "--set", "task.duration=nan"], "task.duration: must be a finite number"),
    (["run", "uarm2-full-game", "--set", "squeeze.gain=1" + "0" * 400], "squeeze.gain: an integer of 401 digits"),
    (["run", "uarm2-full-game", "--set", "seed=1" + "0" * 5000], "--set seed: 100000000000… has more digits"),
    (["campaign", "uarm2-full-game", "--samples", "2", "--set", "uncertainty.link_mass.low=-inf"],
     "uncertainty.link_mass.low: must be finite"),
])
def test_the_console_script_exits_2_with_one_line(tmp_path, argv, words):
    out = tmp_path / "out"
    r = console([*argv, "--out", out, "-q"])
    assert r.returncode == 2 and r.stdout == ""
    assert words in one_error_line(r.stderr)
    assert _listing(tmp_path) == []


# --- campaigns under faults ---------------------------------------------------------------------------



@pytest.mark.slow
def test_a_campaign_survives_the_loss_of_its_only_worker(tmp_path):
    """The worker is killed (SIGKILL) once the first chunk is in; its nanny starts another, the chunk it was
    running is run again, and the results are those of an undisturbed run, bit for bit."""
    from distributed import Client, LocalCluster

    from coopmanip.campaign.runner import campaign_inputs, run_campaign
    from coopmanip.campaign.uncertainty import parse_uncertainty

    inputs = campaign_inputs(load_scenario("uarm2-full-game", ["simulation.duration=0.2"]))
    spec = parse_uncertainty(None)
    kw = {"samples": 12, "seed": 11, "chunk_size": 2, "report": False}
    undisturbed = run_campaign(inputs, spec, out_dir=tmp_path / "undisturbed", scheduler="inline", **kw)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster, set_as_default=False) as client:
        (first,) = client.run(os.getpid).values()
        reported = []

        def kill_after_the_first_chunk(done, total):  # called once before any chunk, then once per chunk
            reported.append(done)
            if len(reported) == 2:
                os.kill(first, signal.SIGKILL)

        killed = run_campaign(inputs, spec, out_dir=tmp_path / "killed", scheduler=client,
                              progress=kill_after_the_first_chunk, **kw)
        (second,) = client.run(os.getpid).values()
    assert second != first  # the only worker was lost and replaced while chunks were left
    assert killed.computed == tuple(range(6)) and reported[-1] == 12
    assert same_bits(pq.read_table(killed.results), pq.read_table(undisturbed.results))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Cluster:
    """A Dask scheduler and one worker (no nanny), each a process, on a fixed address."""

    def __init__(self, port: int):
        self.address = f"tcp://127.0.0.1:{port}"
        quiet = {"env": _env(), "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        self.scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                                           "127.0.0.1", "--port", str(port), "--no-dashboard"], **quiet)
        self.worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", self.address,
                                        "--nthreads", "1", "--no-nanny", "--no-dashboard"], **quiet)

    def close(self) -> None:
        for p in (self.worker, self.scheduler):
            with contextlib.suppress(ProcessLookupError):
                p.kill()
            p.wait(timeout=30)


def _wait_for(condition, what: str, timeout: float = 180.0, process: subprocess.Popen | None = None) -> None:
    start = time.monotonic()
    while not condition():
        if process is not None and process.poll() is not None:
            raise AssertionError(f"the command ended (status {process.returncode}) before {what}: "
                                 f"{process.stderr.read() if process.stderr else ''}")
        assert time.monotonic() - start < timeout, f"no {what} within {timeout:g} s"
        time.sleep(0.005)


@pytest.mark.slow
def test_a_lost_scheduler_keeps_the_finished_chunks_and_the_same_command_resumes(tmp_path):
    """The worker is stopped once a chunk is in, then the scheduler killed: one line, exit status 2, naming the
    chunks kept and the command to run again; run again (a new scheduler on the same address) it finishes
    without recomputing them, and its results are those of an undisturbed campaign, bit for bit."""
    out = tmp_path / "campaign"
    port = _free_port()
    campaign_of = ["campaign", "uarm2-full-game", "--samples", "32", "--chunk-size", "4", "--seed", "3", "--set",
                   "simulation.duration=0.5", "-q"]
    command = [*campaign_of, "--scheduler", f"tcp://127.0.0.1:{port}", "--out", out]
    chunks = out / "chunks"
    cluster = _Cluster(port)
    try:
        campaign = subprocess.Popen([sys.executable, "-m", "coopmanip.cli", *map(str, command)], env=_env(),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _wait_for(lambda: chunks.is_dir() and any(chunks.glob("chunk-*.parquet")), "finished chunk",
                  process=campaign)
        cluster.worker.send_signal(signal.SIGSTOP)  # no chunk finishes from here on
        cluster.scheduler.kill()
        stdout, stderr = campaign.communicate(timeout=180)
    finally:
        cluster.close()
    assert campaign.returncode == 2 and stdout == ""
    line = one_error_line(stderr)
    kept = sorted(chunks.glob("chunk-*.parquet"))
    assert re.search(rf"scheduler tcp://127\.0\.0\.1:{port}: lost while the campaign ran .*; {len(kept)} of 8 "
                     rf"chunks are finished and kept in {re.escape(str(out))}: run the same command again", line), line
    assert 1 <= len(kept) < 8 and not (out / "results.parquet").exists()
    stamps = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in kept}

    cluster = _Cluster(port)
    try:
        again = console(command)
    finally:
        cluster.close()
    assert again.returncode == 0 and again.stderr == "", again.stderr
    assert {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in kept} == stamps  # kept, never recomputed
    undisturbed = tmp_path / "undisturbed"
    code, _, err = cli([*campaign_of, "--scheduler", "inline", "--out", undisturbed])
    assert code == 0, err
    assert same_bits(pq.read_table(out / "results.parquet"), pq.read_table(undisturbed / "results.parquet"))


# --- runs killed while they write -------------------------------------------------------------------


def _killed_while_writing(parent: Path, sig: int, delay: float = 0.2) -> subprocess.Popen:
    """A run (figures and an animation: seconds of writing) into ``parent/a``, sent ``sig`` ``delay`` s after its
    hidden temporary folder appears."""
    run = subprocess.Popen([sys.executable, "-m", "coopmanip.cli", "run", "uarm2-full-game", "--set",
                            "simulation.duration=0.2", "--animate", "--out", str(parent / "a"), "-q"],
                           env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: any(p.name.startswith(".a.") and p.name.endswith(".tmp") for p in parent.iterdir()),
              "temporary folder", process=run)
    time.sleep(delay)  # inside the import of the figures module, the figures or the animation
    run.send_signal(sig)
    run.wait(timeout=120)
    return run


@pytest.mark.slow
def test_a_killed_run_leaves_nothing_after_the_next_command(tmp_path):
    parent = tmp_path / "runs"
    parent.mkdir()
    run = _killed_while_writing(parent, signal.SIGKILL)
    assert run.returncode == -signal.SIGKILL
    left = _listing(parent)
    assert any(name.endswith(".tmp") for name in left) and ".a.lock" in left and "a" not in left  # as it died
    code, _, err = cli(["run", "uarm2-full-game", "--set", SHORT, "--out", parent / "b", "--no-figures", "-q"])
    assert code == 0, err
    assert [p.name for p in parent.iterdir()] == ["b"]  # the killed writer's folder and lock are gone


@pytest.mark.parametrize("delay", [0.0, 0.2, 0.8])
@pytest.mark.slow
def test_a_terminated_run_exits_143_and_leaves_nothing(tmp_path, delay):
    """At 0.2 s the signal often lands in the import of the figures module, which it made fail with an
    ImportError: the run went on without figures and exited 0."""
    run = _killed_while_writing(tmp_path, signal.SIGTERM, delay)
    assert run.returncode == 128 + signal.SIGTERM
    assert "terminated (SIGTERM)" in one_error_line(run.stderr.read())
    assert _listing(tmp_path) == []


def test_a_sigterm_swallowed_by_what_it_interrupted_still_ends_the_command(tmp_path, monkeypatch):
    """SIGTERM inside an import makes it fail with ImportError, which a run takes for a figure it may skip: the
    signal is remembered, and the run ends as terminated, writing nothing."""
    from coopmanip.io import figures

    def interrupted(*args, **kw):
        try:
            os.kill(os.getpid(), signal.SIGTERM)  # the command's handler raises Terminated during the sleep
            time.sleep(10)
        except KeyboardInterrupt:
            raise ImportError("initialization failed") from None
        raise AssertionError("SIGTERM was not turned into an exception")

    monkeypatch.setattr(figures, "write_run_figures", interrupted)
    code, _, err = cli(["run", "uarm2-full-game", "--set", SHORT, "--out", tmp_path / "run", "-q"])
    assert code == 128 + signal.SIGTERM and "terminated (SIGTERM)" in one_error_line(err)
    assert _listing(tmp_path) == []


# --- a cached synthesis edited by hand --------------------------------------------------------------


def _edit_gamma(json_path: Path, npz_path: Path) -> None:
    meta = json.loads(json_path.read_text())
    meta["result"]["gamma"] *= 2  # a larger γ still passes the LMIs (19): only the record's digest tells
    json_path.write_text(json.dumps(meta))


def _truncate_record(json_path: Path, npz_path: Path) -> None:
    json_path.write_bytes(json_path.read_bytes()[:100])


def _edit_arrays(json_path: Path, npz_path: Path) -> None:
    with np.load(npz_path, allow_pickle=False) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    arrays["X_basis"] = 1.01 * arrays["X_basis"]
    np.savez(npz_path, **arrays)


@pytest.mark.parametrize("edit, why", [(_edit_gamma, "its record was edited or damaged"),
                                       (_truncate_record, "unreadable record"),
                                       (_edit_arrays, "its arrays were edited or damaged")])
@pytest.mark.slow
def test_an_edited_synthesis_cache_entry_is_solved_again_with_one_warning(tmp_path, monkeypatch, edit, why):
    """synthesis/cache.py digests the whole entry (JSON and arrays): an edit is one warning line, the law is
    solved again (the same γ) and the entry rewritten, so the next command is a clean hit."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("COOPMANIP_CACHE", str(cache))
    argv = ["synthesize", "uarm2-full-lpv", "--set", "controller.grid_points=2", "-q"]
    code, first, err = cli(argv)
    assert code == 0 and err == ""
    edit(next(cache.glob("lpv-*.json")), next(cache.glob("lpv-*.npz")))
    code, again, err = cli(argv)
    assert code == 0
    warning = err.strip().splitlines()
    assert len(warning) == 1 and warning[0].startswith("coopmanip: warning: LPV cache entry "), warning
    assert why in warning[0] and "solved again" in warning[0]
    gamma = re.compile(r"gamma_min = \S+, gamma = \S+")
    assert gamma.search(again)[0] == gamma.search(first)[0]
    code, hit, err = cli(argv)
    assert code == 0 and err == "" and gamma.search(hit)[0] == gamma.search(first)[0]
    entries = list(cache.iterdir())  # the LPV entry rewritten in place, no temporary (the path checks' beside it)
    assert sorted(p.suffix for p in entries if p.name.startswith("lpv-")) == [".json", ".npz"]
    assert all(p.name.startswith(("lpv-", "path-")) for p in entries), entries


# --- what a new user tries ----------------------------------------------------------------------------


@pytest.mark.parametrize("argv, words", [
    ([], "no command; give one of list, synthesize, run"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["run", "uarm2-full-game"], "run: the following arguments are required: --out"),
    (["report", "somewhere", "--t-r", "abc"], "report: argument --t-r: expected a number > 0, got 'abc'"),
    (["report", "somewhere", "--t-r", "nan"], "must be a finite number > 0, got 'nan'"),
    (["calibrate", "--e-tau=-inf"], "calibrate: argument --e-tau: must be a finite number > 0"),
    (["campaign", "uarm2-full-game", "--samples", "many"], "argument --samples: invalid int value: 'many'"),
])
def test_a_usage_error_is_one_line_exit_2(argv, words):
    code, out, err = cli(argv)
    assert code == 2 and out == ""
    assert words in one_error_line(err)


@pytest.mark.parametrize("command", [["run", "uarm2-full-game", "--out", "{tmp}/out"],
                                     ["campaign", "uarm2-full-game", "--samples", "2", "--out", "{tmp}/out"]])
def test_a_failing_command_prints_its_error_line_alone(tmp_path, monkeypatch, command):
    """The numerical warnings on the way to a NaN (a 1e-300 kg box in space did this) are held back: one line."""
    import warnings

    from coopmanip.experiments import build
    from coopmanip.experiments.scenario import ScenarioError

    def warn_then_fail(scenario, **kw):
        warnings.warn("invalid value encountered in matmul", RuntimeWarning, stacklevel=2)
        raise ScenarioError("t = 0.0010 s: a grasp left the workspace; the run diverged")

    monkeypatch.setattr(build, "build_experiment", warn_then_fail)
    code, _, err = cli([a.replace("{tmp}", str(tmp_path)) for a in command])
    assert code == 2 and "the run diverged" in one_error_line(err)
    assert _listing(tmp_path) == []


def test_a_closed_pipe_ends_quietly():
    """``coopmanip list | head -0``: the reader is gone before the first line; no error, status 128 + SIGPIPE."""
    proc = subprocess.Popen([sys.executable, "-m", "coopmanip.cli", "list"], env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()
    assert proc.wait(timeout=120) == 128 + signal.SIGPIPE
    assert proc.stderr.read() == ""


def _make(tmp: Path) -> None:
    """What a user's folder may hold: a folder named like a scenario, files that are not scenarios, a run."""
    (tmp / "folder.toml").mkdir()
    (tmp / "folder").mkdir()
    (tmp / "broken.toml").write_text('name = "x\n', encoding="utf-8")
    (tmp / "latin1.toml").write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    (tmp / "huge.toml").write_text('[controller]\nkind = "game"\ngamma = 1' + "0" * 5000 + "\n", encoding="utf-8")
    (tmp / "file").write_text("not a folder", encoding="utf-8")
    (tmp / "mine").mkdir()
    (tmp / "mine" / "notes.txt").write_text("keep", encoding="utf-8")


@pytest.mark.parametrize("argv, words", [
    (["run", "no/such/case.toml", "--out", "out"], "scenario file 'no/such/case.toml': no such file"),
    (["run", "{tmp}/folder.toml", "--out", "out"], "folder.toml': is a folder; give a .toml file"),
    (["run", "./folder", "--out", "out"], "'./folder': is a folder, not a scenario"),
    (["run", "{tmp}/broken.toml", "--out", "out"], "broken.toml: invalid TOML"),
    (["run", "{tmp}/latin1.toml", "--out", "out"], "latin1.toml: cannot read: 'utf-8' codec"),
    (["run", "{tmp}/huge.toml", "--out", "out"], "huge.toml: an integer of more than 4300 digits"),
    (["run", "../../x", "--out", "out"], "scenario file '../../x': no such file"),
    (["run", "uarm2-full-game", "--set", "name=../../x", "--out", "out"], "name: must be a plain name"),
    (["run", "uarm2-full-game", "--set", "task.duration=1e5", "--set", SHORT, "--out", "out"],
     "task.duration: must be less than or equal to 600"),  # its path check alone took a day
    (["run", "uarm2-full-game", "--set", "task.duration=1e-300", "--set", SHORT, "--out", "out"],
     "task.duration: must be greater than or equal to"),  # the quintic overflowed: warnings, then a divergence
    (["run", "uarm2-full-game", "--set", "simulation.dt=5e-324", "--set", SHORT, "--out", "out"],
     "is inf control steps"),  # an OverflowError counting them
    (["run", "uarm2-full-game", "--set", "controller", "--out", "out"], "expected dotted.key=value"),
    (["run", "uarm2-full-game", "--set", "controller.gamma.x=1", "--out", "out"], "controller.gamma is a value"),
    (["run", "uarm2-full-game", "--set", SHORT, "--out", "file"], "file: exists and is not a directory"),
    (["run", "uarm2-full-game", "--set", SHORT, "--out", "file/run"], "file/run: cannot create"),
    (["run", "uarm2-full-game", "--set", SHORT, "--out", "mine"], "mine: exists and is not empty"),
    (["run", "uarm2-full-game", "--set", SHORT, "--out", "mine", "--force"], "not a folder coopmanip wrote"),
    (["report", "file"], "file: is a file, not a run directory"),
    (["report", "folder"], "folder: not a run directory (no summary.json)"),
    (["report", "mine"], "mine: not a run directory (no summary.json)"),
    (["campaign", "uarm2-full-game", "--samples", "2", "--set", SHORT, "--scheduler", "inline", "--out", "mine"],
     "mine: is not empty and holds no campaign"),
    (["campaign", "uarm2-full-game", "--samples", "2", "--set", SHORT, "--scheduler", "inline", "--out", "file"],
     "file: exists and is not a folder"),
    (["campaign", "../../x", "--samples", "2", "--out", "elsewhere"], "scenario file '../../x': no such file"),
])
def test_what_a_new_user_tries_is_one_line_exit_2_and_changes_nothing(tmp_path, monkeypatch, argv, words):
    _make(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    code, out, err = cli([a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert code == 2 and out == ""
    assert words in one_error_line(err)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root reads a file of mode 000")
def test_an_unreadable_scenario_file_is_one_line(tmp_path):
    path = tmp_path / "secret.toml"
    path.write_text('[controller]\nkind = "game"\n', encoding="utf-8")
    path.chmod(0)
    code, _, err = cli(["run", path, "--out", tmp_path / "out"])
    assert code == 2 and "secret.toml: cannot read" in one_error_line(err)


def test_out_dot_is_refused_in_an_empty_folder_and_in_a_run(tmp_path, monkeypatch):
    """The finished run replaces --out with one rename: were --out the current folder, the shell would be left
    in a removed folder. Refused, empty or not, forced or not; the folder is untouched."""
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    inode = here.stat().st_ino
    code, _, err = cli(["run", "uarm2-full-game", "--set", SHORT, "--out", ".", "--no-figures", "-q"])
    assert code == 2 and "holds the current folder" in one_error_line(err)
    assert here.stat().st_ino == inode and _listing(tmp_path) == ["here"]
    assert cli(["run", "uarm2-full-game", "--set", SHORT, "--out", tmp_path / "run", "--no-figures", "-q"])[0] == 0
    monkeypatch.chdir(tmp_path / "run")
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()}
    for out in (".", str(tmp_path / "run")):
        code, _, err = cli(["run", "uarm2-full-game", "--set", SHORT, "--out", out, "--force", "--no-figures", "-q"])
        assert code == 2 and "holds the current folder" in one_error_line(err)
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()} == before


@pytest.mark.parametrize("nu", ["[0, 0, 0]", "[5e-324, 5e-324, 5e-324]"])
@pytest.mark.slow
def test_a_run_whose_rate_bound_is_zero_is_written_and_read_back(tmp_path, nu):
    """ν = 0 is allowed (the schema's ≥ 0) and ν = 5e-324° is 0 rad: the run's summary held a bound that
    ``coopmanip report`` refused as damaged, after divide-by-zero warnings."""
    out = tmp_path / "run"
    code, _, err = cli(["run", "uarm2-full-lpv", *_sets([SHORT, "controller.grid_points=2", f"controller.rate_bound={nu}"]),
                        "--out", out, "--no-figures", "-q"])
    assert code == 0 and err == ""
    code, text, err = cli(["report", out])
    assert code == 0 and err == "" and "|rho_dot| <= nu: NO (max inf %)" in text


def test_a_stale_lock_beside_the_output_is_removed_and_a_foreign_file_is_kept(tmp_path):
    (tmp_path / ".gone.lock").write_text("4242", encoding="ascii")  # a killed writer's: nobody holds it
    (tmp_path / ".empty.lock").touch()  # killed between creating its lock and writing its pid
    (tmp_path / ".notes.lock").write_text("my own notes", encoding="utf-8")  # not coopmanip's
    code, _, err = cli(["run", "uarm2-full-game", "--set", SHORT, "--out", tmp_path / "run", "--no-figures", "-q"])
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == [".notes.lock", "run"]

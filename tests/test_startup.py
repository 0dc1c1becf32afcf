"""Start-up work done once: the task-path check cached on disk by a key of everything that decides it, the
kernels' compilation announced only when it happens, and each command importing only what it needs."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import coopmanip
import coopmanip.experiments.build as build
from coopmanip.experiments.build import PathCheck, TaskPathError, check_task_path
from coopmanip.experiments.path_cache import path_entry, path_key
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.task import QuinticTask

SRC = str(Path(coopmanip.__file__).resolve().parents[1])
#: The paper's task (SPEC §1): the line from [0.20, 0.35, 0°] to [0.25, 0.40, 0°] in 5 s.
PAPER_TASK = QuinticTask((0.20, 0.35, 0.0), (0.25, 0.40, 0.0), 5.0)


def _check(system=None, task=PAPER_TASK, cache_dir=None, **kw):
    kw = {"duration": 5.0, "min_sigma": 0.03, **kw}
    return check_task_path(system or uarm2_system(), task, cache_dir=cache_dir, **kw)


def _no_computation(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("the path was checked again instead of read from the cache")

    monkeypatch.setattr(build, "_check_poses", refuse)


# --- the path-check cache ----------------------------------------------------------------------


def test_a_cached_check_is_the_computed_one_read_back_without_computing(tmp_path, monkeypatch):
    computed = _check()
    first = _check(cache_dir=tmp_path)
    assert first == computed and isinstance(first, PathCheck)
    [entry] = tmp_path.glob("path-*.json")
    assert json.loads(entry.read_text())["result"]["check"]["samples"] == 1001  # one pose per 5 ms of 5 s
    _no_computation(monkeypatch)
    assert _check(cache_dir=tmp_path) == computed  # bit for bit: floats stored as JSON round-trip exactly


def test_a_refusal_is_cached_with_its_message(tmp_path, monkeypatch):
    far = QuinticTask((0.20, 0.35, 0.0), (0.60, 0.40, 0.0), 5.0)  # the wrist leaves the arms' reach
    with pytest.raises(TaskPathError) as computed:
        _check(task=far, cache_dir=tmp_path)
    _no_computation(monkeypatch)
    with pytest.raises(TaskPathError) as cached:
        _check(task=far, cache_dir=tmp_path)
    assert str(cached.value) == str(computed.value) and "t = " in str(cached.value)


def test_a_damaged_or_edited_entry_is_checked_again_and_rewritten(tmp_path):
    good = _check(cache_dir=tmp_path)
    [entry] = tmp_path.glob("path-*.json")
    meta = json.loads(entry.read_text())
    meta["result"]["check"]["min_sigma"][0] = 0.5  # a hand edit: the digest no longer matches
    entry.write_text(json.dumps(meta))
    assert _check(cache_dir=tmp_path) == good
    assert json.loads(entry.read_text())["result"]["check"]["min_sigma"][0] == good.min_sigma[0]
    entry.write_text("{not json")
    assert _check(cache_dir=tmp_path) == good


def _key(system=None, task=PAPER_TASK, duration=5.0, min_sigma=0.03, pitch_margin=math.radians(10.0)):
    times = np.linspace(0.0, duration, int(np.ceil(duration / build.PATH_CHECK_STEP)) + 1)
    return path_key(system or uarm2_system(), task, times, task.reference(times)[0], min_sigma=min_sigma,
                    pitch_margin=pitch_margin)


def test_the_key_names_the_thresholds_the_task_and_the_duration():
    base = _key()
    others = [_key(min_sigma=0.031), _key(pitch_margin=math.radians(9.0)), _key(duration=5.5),
              _key(task=QuinticTask((0.20, 0.35, 0.0), (0.25, 0.40, 1e-9), 5.0)),
              _key(system=dataclasses.replace(uarm2_system(), elbows=(1, 1)))]  # the bundled branches: (-1, 1)
    assert len({base, *others}) == 1 + len(others)
    assert _key() == base  # deterministic


@settings(max_examples=30, deadline=None)
@given(arm=st.integers(0, 1), field=st.sampled_from(["lengths", "base"]), index=st.integers(0, 2),
       ulps=st.integers(1, 2**20))
def test_any_change_of_an_arm_changes_the_key(arm, field, index, ulps):
    """The smallest change of any length or base coordinate (a few ulps) is another key: floats enter exactly."""
    system = uarm2_system()
    values = list(getattr(system.arms[arm], field))
    values[index] = float(values[index] + ulps * np.spacing(values[index]))  # ulps steps up (0 → denormals)
    arms = list(system.arms)
    arms[arm] = dataclasses.replace(arms[arm], **{field: tuple(values)})
    assert _key(system=dataclasses.replace(system, arms=tuple(arms))) != _key(system=system)


def test_the_build_caches_the_check_in_its_cache_folder(tmp_path, monkeypatch):
    from coopmanip.experiments.build import build_design
    from coopmanip.experiments.scenario import load_scenario

    scenario = load_scenario("uarm2-full-game", ["simulation.duration=0.05"])
    first = build_design(scenario, cache_dir=tmp_path)
    assert path_entry(tmp_path, _key(min_sigma=scenario.task.min_sigma)).exists()
    _no_computation(monkeypatch)
    assert build_design(scenario, cache_dir=tmp_path).path_check == first.path_check


# --- the compile notice ------------------------------------------------------------------------

_PROBE = """
from numba import njit


@njit(cache=True)
def twice(x):
    return 2.0 * x
"""

_DRIVE = """
import importlib.util, sys
from coopmanip.jit import compile_notice
spec = importlib.util.spec_from_file_location("coopmanip.probe_kernels", sys.argv[1])
module = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = module
spec.loader.exec_module(module)
seen = []
with compile_notice(seen.append):
    assert module.twice(1.5) == 3.0
print(seen)
"""


@pytest.mark.slow
def test_the_compile_notice_comes_on_a_cache_miss_only(tmp_path):
    """A coopmanip kernel compiled in a fresh process is announced once (numba's compile event); the next
    process loads it from the disk cache and announces nothing."""
    (tmp_path / "probe.py").write_text(textwrap.dedent(_PROBE))
    (tmp_path / "drive.py").write_text(textwrap.dedent(_DRIVE))

    def run() -> str:
        env = {"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
        done = subprocess.run([sys.executable, str(tmp_path / "drive.py"), str(tmp_path / "probe.py")],
                              capture_output=True, text=True, env=env, timeout=120)
        assert done.returncode == 0, done.stderr
        return done.stdout.strip()

    assert run() == "[30]"  # compiled: one notice, with the expected seconds of a non-kernel module
    assert run() == "[]"  # loaded from tmp_path/__pycache__: silent


_BESIDE = """
import json, sys
from coopmanip.experiments.build import build_experiment
from coopmanip.experiments.run import run_experiment
from coopmanip.experiments.scenario import load_scenario
from coopmanip.kernels.control import control
result = run_experiment(build_experiment(load_scenario("uarm2-under-game", ["simulation.duration=0.05"])))
stats = control.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values()),
                  "indexes": [result.indexes.L2_x, result.indexes.E_tau, result.indexes.E_h_oS]}))
"""


@pytest.mark.slow
def test_on_a_cache_miss_the_controller_compiles_in_a_second_process_and_the_loop_loads_it(tmp_path):
    """The planar loop's first compile puts the controller kernel on the second core (jit.compile_beside): in a
    fresh numba cache the run's own process loads ``control`` from the cache the second process wrote (no
    miss), and the run gives the same indexes, bit for bit, as the same run in this process."""
    from coopmanip.experiments.build import build_experiment
    from coopmanip.experiments.run import run_experiment
    from coopmanip.experiments.scenario import load_scenario

    env = {"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / "nb"),
           "COOPMANIP_CACHE": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", _BESIDE], capture_output=True, text=True, env=env, timeout=900)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    assert seen["misses"] == 0 and seen["hits"] >= 1, seen
    here = run_experiment(build_experiment(load_scenario("uarm2-under-game", ["simulation.duration=0.05"])))
    assert seen["indexes"] == [here.indexes.L2_x, here.indexes.E_tau, here.indexes.E_h_oS]


def test_nothing_is_compiled_beside_for_a_cached_signature(monkeypatch):
    """A signature in numba's cache (or compiled in this process) starts no second process."""
    import coopmanip.jit as jit
    from coopmanip.kernels.lanes import lu3

    a = np.eye(3)
    lu3(a)  # compiled (or loaded) here
    started = []
    monkeypatch.setattr(jit.subprocess, "Popen", lambda *a, **k: started.append(a))
    assert jit.is_cached(lu3, jit.signature((a,)))
    jit.compile_beside(lu3, [(a,)])
    assert started == []


def test_the_expected_compile_time_follows_the_kernel_family():
    from coopmanip.jit import COMPILE_SECONDS, compile_seconds

    assert compile_seconds("coopmanip.kernels.loop") == dict(COMPILE_SECONDS)["coopmanip.kernels"]
    assert compile_seconds("coopmanip.model.chain_kernels") == dict(COMPILE_SECONDS)["coopmanip.model.chain_kernels"]
    assert compile_seconds("numpy.linalg") is None and compile_seconds("coopmanipx") is None


# --- imports: each command loads what it needs -------------------------------------------------

HEAVY = ("dask", "distributed", "pyarrow", "cvxpy", "clarabel", "scipy.optimize", "scipy.sparse", "matplotlib",
         "pinocchio", "coopmanip.model.chain_kernels", "coopmanip.controllers.spatial_kernels",
         "coopmanip.campaign.runner", "coopmanip.experiments.calibration")


def _loaded_after(code: str, tmp_path) -> set[str]:
    script = textwrap.dedent(code) + "\nimport sys, json\nprint(json.dumps(sorted(sys.modules)))\n"
    env = {"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin", "HOME": str(tmp_path),
           "COOPMANIP_CACHE": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stdout.strip().splitlines()[-1]))


def test_building_the_parser_loads_no_heavy_library(tmp_path):
    loaded = _loaded_after("from coopmanip.cli import build_parser\nbuild_parser().parse_args(['list'])", tmp_path)
    assert not {m for m in HEAVY if m in loaded}
    assert "numba" not in loaded and not {m for m in loaded if m.startswith("coopmanip.experiments.scenario")}


@pytest.mark.slow
def test_a_planar_run_without_figures_loads_neither_spatial_kernels_nor_solvers_nor_plots(tmp_path):
    loaded = _loaded_after(f"""
        from coopmanip.cli import main
        assert main(["run", "uarm2-full-game", "--out", {str(tmp_path / "run")!r}, "--no-figures",
                     "--set", "simulation.duration=0.05", "-q"]) == 0
    """, tmp_path)
    assert not {m for m in HEAVY if m in loaded}
    assert "coopmanip.kernels.loop" in loaded  # the planar closed loop is what it ran
    assert "coopmanip.synthesis.lpv" not in loaded  # a game-theory design loads no quasi-LPV synthesis


def test_the_figures_module_loads_matplotlib_only_to_draw(tmp_path):
    """A reproduction hands its figures to worker processes: importing the module that names the jobs does not
    load matplotlib in the dispatching process; the first figure drawn does."""
    loaded = _loaded_after(f"""
        import sys
        from pathlib import Path
        import numpy as np
        from coopmanip.io import figures
        assert "matplotlib" not in sys.modules
        t, x = np.linspace(0.0, 1.0, 11), np.zeros((11, 3))
        figures.object_pose_figure({{"t": t, "x_o": x, "x_o_des": x}}, Path({str(tmp_path / "pose.png")!r}), title="t")
    """, tmp_path)
    assert "matplotlib" in loaded and (tmp_path / "pose.png").stat().st_size > 0


def test_without_matplotlib_the_figures_module_still_fails_to_import(tmp_path):
    loaded = _loaded_after("""
        import sys
        sys.modules["matplotlib"] = None  # as if not installed
        try:
            import coopmanip.io.figures
        except ImportError as err:
            assert err.name == "matplotlib", err
        else:
            raise AssertionError("imported without matplotlib")
    """, tmp_path)
    assert "coopmanip.io.figures" not in loaded


# --- one design per case in a reproduction -----------------------------------------------------


def test_a_design_serves_only_scenarios_with_its_inputs():
    from coopmanip.experiments.build import build_design, build_experiment, design_inputs
    from coopmanip.experiments.scenario import load_scenario

    short = ["simulation.duration=0.05"]
    base = load_scenario("uarm2-full-game", short)
    variant = load_scenario("uarm2-full-game", [*short, "plant.coulomb=0.1", "sensors.encoder_counts=4096"])
    other = load_scenario("uarm2-full-game", [*short, "controller.gamma=5"])
    assert design_inputs(base) == design_inputs(variant) != design_inputs(other)
    design = build_design(base)
    shared = build_experiment(variant, design=design)
    assert shared.synthesis is design.synthesis and shared.truth.arms[0].coulomb == (0.1,) * 3
    with pytest.raises(ValueError, match="another system, task, controller"):
        build_experiment(other, design=design)


def test_reproduce_designs_each_case_once_for_all_its_variants(monkeypatch):
    """The diagnostics re-run the reference case with other friction levels and the underactuated cases with
    other sensors and passive-joint friction: one design (path check and synthesis) per case serves them all."""
    import coopmanip.experiments.reproduce as reproduce_module

    made = []
    real = reproduce_module.build_design

    def counting(scenario, **kw):
        made.append(scenario.name)
        return real(scenario, **kw)

    monkeypatch.setattr(reproduce_module, "build_design", counting)
    rep = reproduce_module.reproduce(cases=["uarm2-full-game"], quick=True, overrides=["simulation.duration=0.2"])
    assert rep.diagnostics is not None and set(rep.diagnostics.separability) == {
        "L2_x/compensated", "E_tau/compensated", "L2_x/residual", "E_tau/residual"}  # two more runs of the case
    assert made[0] == "uarm2-full-game" and len(made) == len(set(made)), made  # the others' studies alike


# --- the console script's exit -----------------------------------------------------------------

_CONSOLE = """
import atexit, sys, threading, time


class Teardown:
    def __del__(self):
        print("torn down", flush=True)


held = Teardown()  # a module global: freed only by the interpreter's teardown
atexit.register(lambda: print("atexit handler ran", flush=True))
if sys.argv[1] == "--with-thread":  # a thread that is not a daemon, still running when the command ends
    del sys.argv[1]
    threading.Thread(target=lambda: (time.sleep(1.0), print("thread finished", flush=True))).start()
sys.argv = ["coopmanip", *sys.argv[1:]]
from coopmanip.cli import console_main
console_main()
"""


def _console(tmp_path, *argv: str) -> subprocess.CompletedProcess:
    (tmp_path / "console.py").write_text(textwrap.dedent(_CONSOLE))
    env = {"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    return subprocess.run([sys.executable, str(tmp_path / "console.py"), *argv], capture_output=True, text=True,
                          env=env, timeout=120)


def test_the_console_script_exits_with_the_status_after_the_atexit_handlers_and_skips_the_teardown(tmp_path):
    done = _console(tmp_path, "list")
    assert done.returncode == 0, done.stderr
    assert "uarm2-full-game" in done.stdout and done.stdout.rstrip().endswith("atexit handler ran")
    assert "torn down" not in done.stdout  # the interpreter's teardown was skipped
    bad = _console(tmp_path, "run", "no-such-scenario", "--out", str(tmp_path / "out"))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "unknown scenario" in bad.stderr
    assert not (tmp_path / "out").exists()


def test_the_console_script_waits_for_a_running_thread_as_an_ordinary_exit_does(tmp_path):
    done = _console(tmp_path, "--with-thread", "list")
    assert done.returncode == 0, done.stderr
    assert "thread finished" in done.stdout and "atexit handler ran" in done.stdout


def test_under_a_profiler_the_console_script_exits_the_ordinary_way(tmp_path):
    """``python -m cProfile -o F -m coopmanip.cli`` writes F once the command has returned."""
    env = {"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    done = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(tmp_path / "profile"), "-m", "coopmanip.cli",
                           "list"], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "uarm2-full-game" in done.stdout and (tmp_path / "profile").stat().st_size > 0

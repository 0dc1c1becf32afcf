"""Start-up and small commands end to end: warm ``coopmanip reproduce`` and a warm planar run (a script; nothing
here is asserted).

    python benchmarks/bench_startup.py --baseline /tmp/baseline/src          # both targets, HEAD and a baseline
    python benchmarks/bench_startup.py --repeat 3 --skip-reproduce           # the planar run only
    python benchmarks/bench_startup.py --cold                                # + a cold compile (minutes)
    python benchmarks/bench_startup.py --fresh                               # README command 1 from scratch

Each command runs in a fresh process (``python -m coopmanip.cli``) with ``PYTHONPATH`` set to the source tree
measured: this checkout's ``src`` and, with ``--baseline``, another tree (e.g. ``git archive`` of the commit
before a change, extracted with its ``__pycache__`` copied so that both load compiled kernels). Runs alternate
between the trees, so a busy shared machine slows both alike. Reported per run: the wall time, the CPU time of
the command's own process (``reproduce``'s figure workers are children of a fork server and are not counted:
their share is the figure time the old code spent in its one process), and the load average at the start.

"Warm" includes Python's bytecode: each tree is byte-compiled first (``compileall``, as ``pip install`` does),
since under ``PYTHONDONTWRITEBYTECODE=1`` a source checkout would otherwise compile coopmanip's modules from
source in every run (≈ 0.13 s of CPU on a 2-core machine); ``--no-bytecode`` measures that case instead (it
deletes the trees' ``.pyc`` files first).

Targets: warm ``coopmanip reproduce`` ≤ 15 s; warm ``coopmanip run uarm2-full-game --out D --no-figures``
≤ 1.5 s. ``--cold`` runs the planar command once with an empty numba cache (``NUMBA_CACHE_DIR``) to measure
the one-time compilation (and show the compile line). ``--fresh`` times README command 1 as a new user meets it
(target ≤ 120 s): a clone of this checkout's ``HEAD``, a new virtual environment, no pip cache
(``PIP_NO_CACHE_DIR=1``: every wheel fetched from the configured index), an empty coopmanip cache, then
``python3 -m pip install -e . && coopmanip reproduce --out runs/reproduce``; pip's time is reported apart.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1] / "src"
TARGETS = {"reproduce": 15.0, "run": 1.5, "fresh": 120.0}


def machine() -> str:
    return f"{platform.machine()} · {os.cpu_count()} logical CPUs · Python {platform.python_version()}"


def timed(src: Path, args: list[str], *, env_extra: dict[str, str] | None = None) -> tuple[float, float, str]:
    """``(wall s, CPU s, stderr)`` of ``python -m coopmanip.cli ARGS`` on the tree ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src), **(env_extra or {})}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "coopmanip.cli", *args], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(args)} on {src}: exit {done.returncode}\n{done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stderr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, default=None, help="another source tree (its src/) to time alike")
    ap.add_argument("--repeat", type=int, default=3, help="runs of the planar command per tree (default 3)")
    ap.add_argument("--skip-reproduce", action="store_true", help="only the planar run")
    ap.add_argument("--cold", action="store_true", help="also time one planar run with an empty numba cache")
    ap.add_argument("--no-bytecode", action="store_true",
                    help="delete the trees' .pyc files instead of byte-compiling them (under "
                         "PYTHONDONTWRITEBYTECODE=1 every run then compiles coopmanip's modules from source)")
    ap.add_argument("--fresh", action="store_true", help="only README command 1 in a new clone and venv")
    args = ap.parse_args()
    if args.fresh:
        fresh()
        return
    trees = {"this checkout": HERE} | ({"baseline": args.baseline.resolve()} if args.baseline else {})
    print(f"machine: {machine()}")
    for src in trees.values():
        if args.no_bytecode:  # Python's own cache only: the numba kernels' .nbi/.nbc files stay
            for pyc in (src / "coopmanip").rglob("__pycache__/*.pyc"):
                pyc.unlink()
        else:
            subprocess.run([sys.executable, "-m", "compileall", "-q", str(src / "coopmanip")], check=True,
                           stdout=subprocess.DEVNULL)
    from_source = args.no_bytecode and os.environ.get("PYTHONDONTWRITEBYTECODE")
    print(f"coopmanip's modules: {'compiled from source in every run' if from_source else 'byte-compiled'}")
    work = Path(tempfile.mkdtemp(prefix="bench-startup-"))
    try:
        run_args = ["run", "uarm2-full-game", "--out", str(work / "run"), "--no-figures", "--force", "-q"]
        for name, src in trees.items():  # warm-up: kernels loaded once, caches (path check, LPV) filled
            timed(src, run_args)
        print(f"\ncoopmanip run uarm2-full-game --no-figures (warm; target ≤ {TARGETS['run']} s)")
        results: dict[str, list[tuple[float, float, float]]] = {n: [] for n in trees}
        for _ in range(args.repeat):
            for name, src in trees.items():
                load = os.getloadavg()[0]
                wall, cpu, _ = timed(src, run_args)
                results[name].append((wall, cpu, load))
        for name, rows in results.items():
            print(f"  {name:14s} " + "; ".join(f"{w:.2f} s wall, {c:.2f} s CPU (load {ld:.1f})" for w, c, ld in rows)
                  + f"  → best {min(w for w, _, _ in rows):.2f} s wall, {min(c for _, c, _ in rows):.2f} s CPU")
        if not args.skip_reproduce:
            print(f"\ncoopmanip reproduce (warm: the LPV and path caches filled by a first run; target ≤ "
                  f"{TARGETS['reproduce']} s)")
            for name, src in trees.items():
                timed(src, ["reproduce", "--out", str(work / f"rep-{len(name)}"), "--force", "-q"])  # warm-up
            for name, src in trees.items():
                load = os.getloadavg()[0]
                wall, cpu, _ = timed(src, ["reproduce", "--out", str(work / "rep"), "--force", "-q"])
                print(f"  {name:14s} {wall:.1f} s wall, {cpu:.1f} s CPU (load {load:.1f})")
        if args.cold:
            print("\ncold: coopmanip run uarm2-full-game with an empty numba cache (one-time compilation)")
            for name, src in trees.items():
                cache = work / f"numba-{len(name)}"
                load = os.getloadavg()[0]
                wall, cpu, err = timed(src, run_args[:-1], env_extra={"NUMBA_CACHE_DIR": str(cache)})
                line = next((ln for ln in err.splitlines() if "compiling" in ln), "(no compile line)")
                print(f"  {name:14s} {wall:.1f} s wall, {cpu:.1f} s CPU (load {load:.1f}); {line.strip()}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def fresh() -> None:
    """README command 1 from scratch (module docstring), timed as a whole and pip apart."""
    repo = HERE.parent
    print(f"machine: {machine()}; load {os.getloadavg()[0]:.1f}; {repo} at "
          + subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True,
                           text=True).stdout.strip())
    work = Path(tempfile.mkdtemp(prefix="bench-fresh-"))
    try:
        subprocess.run(["git", "clone", "-q", str(repo), str(work / "repo")], check=True)
        subprocess.run([sys.executable, "-m", "venv", str(work / "venv")], check=True)
        env = {**os.environ, "PATH": f"{work / 'venv' / 'bin'}{os.pathsep}{os.environ['PATH']}",
               "PIP_NO_CACHE_DIR": "1", "COOPMANIP_CACHE": str(work / "cache")}
        env.pop("NUMBA_CACHE_DIR", None)
        env.pop("PYTHONPATH", None)
        start = time.perf_counter()
        subprocess.run(["python3", "-m", "pip", "install", "-q", "-e", "."], cwd=work / "repo", env=env, check=True)
        pip = time.perf_counter() - start
        subprocess.run(["coopmanip", "reproduce", "--out", "runs/reproduce", "-q"], cwd=work / "repo", env=env,
                       check=True, stdout=subprocess.DEVNULL)
        total = time.perf_counter() - start
        print(f"README command 1: {total:.1f} s (target ≤ {TARGETS['fresh']:.0f} s): pip install {pip:.1f} s, "
              f"coopmanip reproduce {total - pip:.1f} s (first compile included)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

"""Disk cache of quasi-LPV syntheses, at the edge of the synthesis layer.

The numerical synthesis (:mod:`coopmanip.synthesis.lpv`) reads and writes no files;
the build step (:func:`coopmanip.experiments.synthesis.synthesize`) calls
:func:`synthesize_lpv_cached`, which looks the problem up here before solving it.

An entry is two files in the cache folder (:func:`default_cache_dir`), named by a
SHA-256 key of everything the result depends on (A(ρ), the basis and ρ on the
certificate grid, B1, B2, C1, C2, the state dimension 2n, the options with the names of the
scheduled coordinates, the package versions, the cache format):

``lpv-KEY.npz``
    X_j and the synthesis grid, plain arrays (read without pickle).
``lpv-KEY.json``
    the rest of the record (γ_min, γ, ε, solver status, versions, times, …), the
    SHA-256 of the npz bytes, and a SHA-256 ``digest`` over the key, the record and
    that hash: the whole entry, JSON and arrays, is integrity-protected.

**Loading.** Both digests are recomputed; an entry whose JSON or arrays were edited
or damaged (a changed γ, a changed X_j, a truncated file) is refused with a
``RuntimeWarning`` and the synthesis is solved again and the entry rewritten. An
intact entry is still re-certified on eq. (19) before use. The digests detect
corruption and hand edits, not a forger who recomputes them (whoever can write the
cache can also write the code). **Writing** is atomic (:mod:`coopmanip.files`): the
npz first, the JSON last, so an interrupted write is a plain miss.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import io
import json
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmanip.files import default_cache_dir, write_bytes_atomic
from coopmanip.synthesis.errors import SynthesisError
from coopmanip.synthesis.lpv import LpvOptions, LpvProblem, LpvSynthesis, lpv_problem, restore

__all__ = [
    "CACHE_FORMAT",
    "default_cache_dir",
    "solver_versions",
    "cache_key",
    "cache_paths",
    "store",
    "load",
    "synthesize_lpv_cached",
]

#: Version of the entry layout; bump when the stored record changes (it is part of the key).
#: 2: the whole record is digested, not only the arrays.
#: 3: the options name the scheduled coordinates; the key names the state dimension.
CACHE_FORMAT = 3


def solver_versions(solver: str) -> dict[str, str]:
    """Versions of coopmanip, numpy, cvxpy, clarabel and ``solver`` ("not installed" if absent)."""

    def version(dist: str) -> str:
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            return "not installed"

    out = {name: version(name) for name in ("coopmanip", "numpy", "cvxpy", "clarabel")}
    if solver.lower() not in out:
        out[solver.lower()] = version(solver.lower())
    return out


def cache_key(problem: LpvProblem, versions: dict[str, str]) -> str:
    """SHA-256 of everything the result depends on (exact float64 bytes of the arrays)."""
    h = hashlib.sha256()
    header = {"format": CACHE_FORMAT, "n_states": int(problem.A.shape[1]), "options": problem.options.to_dict(),
              "versions": versions}
    h.update(json.dumps(header, sort_keys=True).encode())
    for name, arr in problem.matrices.items():
        h.update(name.encode())
        h.update(repr(arr.shape).encode())
        h.update(np.ascontiguousarray(arr, dtype="<f8").tobytes())
    for name, arr in (("rho", problem.dense), ("A", problem.A), ("f", problem.f), ("df", problem.df)):
        h.update(name.encode())
        h.update(repr(arr.shape).encode())
        h.update(np.ascontiguousarray(arr, dtype="<f8").tobytes())
    return h.hexdigest()


def cache_paths(cache_dir: Path | str, key: str) -> tuple[Path, Path]:
    """``(lpv-KEY.json, lpv-KEY.npz)`` in ``cache_dir``."""
    cache_dir = Path(cache_dir)
    return cache_dir / f"lpv-{key}.json", cache_dir / f"lpv-{key}.npz"


def _digest(key: str, record: Any, npz_sha256: str) -> str:
    """SHA-256 of the entry's JSON content in canonical form (sorted keys; floats round-trip exactly)."""
    body = {"format": CACHE_FORMAT, "key": key, "npz_sha256": npz_sha256, "result": record}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def store(cache_dir: Path | str, key: str, result: LpvSynthesis) -> None:
    """Write ``result`` under ``key`` (atomically; a folder that cannot be written is a warning)."""
    cache_dir = Path(cache_dir)
    json_path, npz_path = cache_paths(cache_dir, key)
    buf = io.BytesIO()
    np.savez(buf, X_basis=result.X_basis, grid=result.grid)
    npz_bytes = buf.getvalue()
    record = result.to_dict()
    del record["X_basis"], record["grid"]
    npz_sha256 = hashlib.sha256(npz_bytes).hexdigest()
    meta = {"format": CACHE_FORMAT, "key": key, "npz_sha256": npz_sha256, "result": record,
            "digest": _digest(key, record, npz_sha256)}
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(npz_path, npz_bytes)
        write_bytes_atomic(json_path, json.dumps(meta, indent=1).encode())
    except OSError as exc:
        warnings.warn(f"LPV synthesis not cached in {cache_dir}: {exc}", RuntimeWarning, stacklevel=3)


class _Damaged(Exception):
    """An entry that exists but cannot be trusted; the message says why."""


def _read(json_path: Path, npz_path: Path, key: str) -> tuple[dict[str, Any], NDArray[np.float64], NDArray[np.float64]]:
    """``(record, X_basis, grid)`` of an intact entry; :class:`_Damaged` naming the fault otherwise."""
    try:
        meta = json.loads(json_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise _Damaged(f"unreadable record ({exc})") from None
    if not isinstance(meta, dict) or not {"key", "npz_sha256", "result", "digest"} <= set(meta):
        raise _Damaged("not a cache record (keys missing)")
    if meta["digest"] != _digest(meta["key"], meta["result"], meta["npz_sha256"]):
        raise _Damaged("its record was edited or damaged (the digest does not match)")
    if meta["key"] != key:
        raise _Damaged("its record belongs to another key")
    try:
        npz_bytes = npz_path.read_bytes()
    except OSError as exc:
        raise _Damaged(f"its arrays cannot be read ({exc})") from None
    if hashlib.sha256(npz_bytes).hexdigest() != meta["npz_sha256"]:
        raise _Damaged("its arrays were edited or damaged (the digest does not match)")
    try:
        with np.load(io.BytesIO(npz_bytes), allow_pickle=False) as z:
            X_basis = np.array(z["X_basis"], dtype=float)
            grid = np.array(z["grid"], dtype=float)
    except (OSError, ValueError, KeyError) as exc:
        raise _Damaged(f"its arrays cannot be read ({exc})") from None
    return meta["result"], X_basis, grid


def load(cache_dir: Path | str, key: str, problem: LpvProblem) -> LpvSynthesis | None:
    """The entry ``key`` re-certified on ``problem``; ``None`` if there is none or it cannot be trusted
    (then with a ``RuntimeWarning`` saying why)."""
    json_path, npz_path = cache_paths(cache_dir, key)
    if not json_path.exists():
        return None
    try:
        record, X_basis, grid = _read(json_path, npz_path, key)
        try:
            result = restore(problem, record, X_basis, grid)
        except SynthesisError as err:
            raise _Damaged(str(err)) from None
        return dataclasses.replace(result, cache_hit=True)
    except _Damaged as why:
        warnings.warn(f"LPV cache entry {json_path}: {why}; ignored, the synthesis is solved again",
                      RuntimeWarning, stacklevel=3)
        return None


def synthesize_lpv_cached(
    a_of_rho: Callable[[NDArray[np.float64]], ArrayLike],
    *,
    B1: ArrayLike,
    B2: ArrayLike,
    C1: ArrayLike,
    C2: ArrayLike,
    options: LpvOptions | None = None,
    cache_dir: Path | str,
) -> LpvSynthesis:
    """:func:`coopmanip.synthesis.lpv.synthesize_lpv` through the disk cache in ``cache_dir``.

    A hit returns the stored result re-certified (``cache_hit``); a miss solves, records
    the package versions and stores the result. Raises what the synthesis raises.
    """
    problem = lpv_problem(a_of_rho, B1=B1, B2=B2, C1=C1, C2=C2, options=options)
    versions = solver_versions(problem.options.solver)
    key = cache_key(problem, versions)
    cached = load(cache_dir, key, problem)
    if cached is not None:
        return cached
    from coopmanip.synthesis.lpv.solve import solve_lpv

    result = dataclasses.replace(solve_lpv(problem), versions=versions)
    store(cache_dir, key, result)
    return result

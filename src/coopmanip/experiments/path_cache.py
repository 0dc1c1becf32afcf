"""Disk cache of task-path checks (:func:`coopmanip.experiments.build.check_task_path`).

The check solves the inverse kinematics of every arm at one pose every 5 ms of the run and
takes each arm Jacobian's smallest singular value: about a second in Python for a 5 s task,
and the same answer for every case that shares the nominal system, the task and the
thresholds (the paper's cases, a campaign, a sweep). The build
(:func:`coopmanip.experiments.build.build_design`) looks the answer up here first.

**Key.** SHA-256 of everything that decides the answer: the exact float64 bytes of the
sampled times and poses (so the task, its kind and the checked duration), the nominal
system as a canonical record of its fields (every float by its exact hexadecimal form; a
URDF arm's text, tip frame, joints, base, seed), the thresholds ``min_sigma`` and
``pitch_margin``, the cache format, the package version and the SHA-256 of the source of
the modules that compute the check (the model layer and the build), so a changed
algorithm is a miss, never a stale answer. A system with a field that has no canonical
form is not cached (checked every time).

**Entry.** ``path-KEY.json`` in the synthesis cache folder
(:func:`coopmanip.files.default_cache_dir`): plain JSON, the key, the result (the
:class:`~coopmanip.experiments.build.PathCheck` fields, or the refusal's message) and a
SHA-256 ``digest`` over both. An entry whose digest or key does not match is ignored and
rewritten. Written atomically (:mod:`coopmanip.files`); a folder that cannot be written is
a ``RuntimeWarning`` and the check is simply not cached.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import coopmanip
from coopmanip.files import write_bytes_atomic

__all__ = ["PATH_CACHE_FORMAT", "canonical", "path_key", "path_entry", "load_path_check", "store_path_check"]

#: Version of the entry layout (part of the key).
PATH_CACHE_FORMAT = 1


class _NoCanonicalForm(TypeError):
    """A value the key cannot represent exactly: the check is not cached."""


def canonical(value: Any) -> Any:
    """A JSON value that determines ``value`` exactly: floats as ``float.hex``, arrays as shape and
    hexadecimal entries, frozen dataclasses by type and their ``init`` fields (derived fields such as
    Pinocchio workspaces left out). Raises ``TypeError`` for anything else."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value).hex()
    if isinstance(value, str) or value is None:
        return value
    if isinstance(value, np.ndarray):
        return {"shape": list(value.shape), "values": [float(v).hex() for v in value.astype(float).ravel()]}
    if isinstance(value, (tuple, list)):
        return [canonical(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"type": f"{type(value).__module__}.{type(value).__qualname__}",
                "fields": {f.name: canonical(getattr(value, f.name)) for f in dataclasses.fields(value) if f.init}}
    raise _NoCanonicalForm(f"no canonical form for {type(value).__name__}")


@functools.cache
def _source_digest() -> str:
    """SHA-256 of the source files that compute the check: the model layer and the build."""
    root = Path(coopmanip.__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted([*(root / "model").glob("*.py"), root / "experiments" / "build.py", Path(__file__)]):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def path_key(system, task, times: np.ndarray, poses: np.ndarray, *, min_sigma: float,
             pitch_margin: float) -> str | None:
    """The cache key of one check (module docstring), or ``None`` when the system has no canonical form."""
    try:
        record = canonical(system)
    except _NoCanonicalForm:
        return None
    header = {"format": PATH_CACHE_FORMAT, "version": coopmanip.__version__, "source": _source_digest(),
              "task": type(task).__name__, "system": record, "min_sigma": float(min_sigma).hex(),
              "pitch_margin": float(pitch_margin).hex()}
    h = hashlib.sha256(json.dumps(header, sort_keys=True).encode())
    for arr in (times, poses):
        arr = np.ascontiguousarray(arr, dtype="<f8")
        h.update(repr(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def path_entry(cache_dir: Path | str, key: str) -> Path:
    """``path-KEY.json`` in ``cache_dir``."""
    return Path(cache_dir) / f"path-{key}.json"


def _digest(key: str, result: Any) -> str:
    body = {"format": PATH_CACHE_FORMAT, "key": key, "result": result}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def load_path_check(cache_dir: Path | str, key: str) -> dict[str, Any] | None:
    """The stored result of ``key`` (``{"check": {...}}`` or ``{"error": message}``), or ``None`` when
    there is none or it cannot be trusted."""
    try:
        meta = json.loads(path_entry(cache_dir, key).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("key") != key or "result" not in meta:
        return None
    result = meta["result"]
    if meta.get("digest") != _digest(key, result) or not isinstance(result, dict):
        return None
    check, error = result.get("check"), result.get("error")
    if isinstance(error, str) and check is None:
        return result
    fields = {"min_sigma", "at_time", "threshold", "samples"}
    if isinstance(check, dict) and set(check) == fields and error is None and _finite_numbers(check):
        return result
    return None


def _finite_numbers(check: dict[str, Any]) -> bool:
    lists = [check["min_sigma"], check["at_time"]]
    if not all(isinstance(v, list) and len(v) == len(lists[0]) for v in lists):
        return False
    numbers = [*lists[0], *lists[1], check["threshold"]]
    return (all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in numbers)
            and isinstance(check["samples"], int))


def store_path_check(cache_dir: Path | str, key: str, result: dict[str, Any]) -> None:
    """Write ``result`` under ``key`` atomically (a folder that cannot be written is a warning)."""
    meta = {"format": PATH_CACHE_FORMAT, "key": key, "result": result, "digest": _digest(key, result)}
    try:
        Path(cache_dir).mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path_entry(cache_dir, key), json.dumps(meta, indent=1).encode())
    except OSError as exc:
        warnings.warn(f"task-path check not cached in {cache_dir}: {exc}", RuntimeWarning, stacklevel=3)

"""A run directory (SPEC §4): write it atomically, read it back.

``DIR/summary.json``
    scenario name and description, configuration, controller, synthesis record,
    the three indexes and ``t_r``, the ρ/ν validity check (quasi-LPV), the task-path
    check, seed, software versions and the resolved scenario.
``DIR/model.json``
    ``{"plant": M, "nominal": M}`` with ``M = {"arms": [{"base", "lengths",
    "masses", "com", "inertias", "passive", "viscous_friction",
    "coulomb_friction", "coulomb_velocity"}], "object": {"mass", "inertia",
    "grasps"}, "gravity"}``, SI units and radians. Arms from URDF (SPEC §5) carry
    ``{"urdf", "tip_frame", "joints", "base", "passive", "viscous_friction",
    "coulomb_friction", "coulomb_velocity"}`` instead (``urdf``: the exact text the
    plant used, parameter errors applied; ``base = [x, y, z, roll, pitch, yaw]``); the
    spatial object a 3×3 ``inertia`` (about the COM, object axes) and 6-number grasps
    ``[x, y, z, roll, pitch, yaw]``; ``gravity`` then has 3 components.
``DIR/trajectory.npz``
    plain arrays (no pickled objects), time on axis 0: ``t, x_o, x_o_des, dx_o,
    dx_o_des, q, dq, tau, tau_applied, tau_d, h, h_oS`` (``x_o`` (N, n), ``h`` (N, m, n),
    ``h_oS`` (N, nm), n = 3 planar or 6 spatial; ``tau`` commanded, ``tau_applied``
    delivered: they differ only at a failed joint, SPEC §7).
``DIR/figures/*.png``
    the run's figures (paper figs. 2–6), when the figures module is available.

Everything is first written to a hidden temporary folder next to ``DIR`` and moved
into place with one rename at the end, so a failure leaves no partial ``DIR``.
Only plain data is read back: JSON, and ``np.load(..., allow_pickle=False)``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from coopmanip.files import Busy, check_terminated, claimed, foreign_entry, record_output, sibling_name
from coopmanip.model.system import CooperativeSystem

__all__ = [
    "FORMAT",
    "SUMMARY_FILE",
    "MODEL_FILE",
    "TRAJECTORY_FILE",
    "FIGURES_DIR",
    "TRAJECTORY_ARRAYS",
    "ResultsError",
    "SavedRun",
    "WrittenRun",
    "model_dict",
    "summary_dict",
    "to_jsonable",
    "write_json",
    "check_out_dir",
    "claim_out_dir",
    "written_by_coopmanip",
    "atomic_directory",
    "write_run_files",
    "run_figure_inputs",
    "write_run",
    "load_run",
    "check_arrays",
    "check_summary",
]

FORMAT = "coopmanip-run/1"
SUMMARY_FILE, MODEL_FILE, TRAJECTORY_FILE, FIGURES_DIR = "summary.json", "model.json", "trajectory.npz", "figures"
#: The arrays of trajectory.npz, SPEC §4.
TRAJECTORY_ARRAYS = ("t", "x_o", "x_o_des", "dx_o", "dx_o_des", "q", "dq", "tau", "tau_applied", "tau_d", "h",
                     "h_oS")
#: Arrays a run directory written before actuator faults were modelled may lack (``tau_applied`` = ``tau``).
OPTIONAL_ARRAYS = ("tau_applied",)
#: A run of redundant arms also has (N, n_q) each: ``posture_error`` (q − q_ref, rad) and ``dq_null``
#: (each arm's joint velocity in the null space of its tip Jacobian, rad/s).
SELF_MOTION_ARRAYS = ("posture_error", "dq_null")


class ResultsError(ValueError):
    """A run directory that cannot be written or read."""


# --- plain data -------------------------------------------------------------------------------


def to_jsonable(obj: Any) -> Any:
    """Numpy scalars/arrays and tuples to JSON types; non-finite floats to ``None``."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def write_json(path: Path, data: Any) -> None:
    Path(path).write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _arm_dict(a) -> dict:
    """One arm of model.json: SPEC §5's entry for an arm from URDF, SPEC §4's for a planar arm."""
    if hasattr(a, "urdf"):
        from coopmanip.model.urdf import arm_record

        return arm_record(a)
    return {
        "base": list(a.base),
        "lengths": list(a.lengths),
        "masses": list(a.masses),
        "com": list(a.com),
        "inertias": list(a.inertias),
        "passive": list(a.passive),
        "viscous_friction": list(a.viscous),
        "coulomb_friction": list(a.coulomb),
        "coulomb_velocity": a.coulomb_velocity,
    }


def model_dict(system: CooperativeSystem) -> dict:
    """One ``M`` of model.json (SPEC §4, §5), SI units and radians."""
    return {
        "arms": [_arm_dict(a) for a in system.arms],
        "object": {"mass": system.obj.mass, "inertia": system.obj.inertia, "grasps": [list(g) for g in system.obj.grasps]},
        "gravity": list(system.gravity),
    }


def _passive_pairs(system: CooperativeSystem) -> list[list[int]]:
    return [[i + 1, j + 1] for i, a in enumerate(system.arms) for j, p in enumerate(a.passive) if p]


def summary_dict(result) -> dict:
    """summary.json's content for a :class:`coopmanip.experiments.run.RunResult`."""
    sc = result.scenario
    nominal = result.nominal
    resolved = sc.resolved()
    return to_jsonable({
        "format": FORMAT,
        "scenario": sc.name,
        "description": sc.description,
        "configuration": {
            "actuation": "underactuated" if nominal.n_passive else "fully actuated",
            "object_dof": nominal.n,
            "arms": nominal.m,
            "joints": nominal.n_q,
            "passive_joints": _passive_pairs(nominal),
            "squeeze_control": sc.squeeze.enabled,
            "controlled_squeeze_components": nominal.n_e if sc.squeeze.enabled else 0,
            "disturbance": resolved["disturbance"],
            "sensors": resolved["sensors"],
        },
        "controller": {**resolved["controller"], "squeeze": resolved["squeeze"], "dt": sc.simulation.dt},
        "synthesis": result.synthesis.to_dict(),
        "indexes": {"L2_x": result.indexes.L2_x, "E_tau": result.indexes.E_tau, "E_h_oS": result.indexes.E_h_oS},
        "t_r": result.indexes.t_r,
        "duration": sc.duration,
        "lpv_validity": result.validity,
        "fault": result.fault,
        "limits": getattr(result, "limits", None),
        "chosen_start": getattr(result, "chosen_start", None),
        "task_path": result.path_check.to_dict(),
        "seed": sc.seed,
        "versions": result.versions,
        "simulation_wall_s": result.elapsed_s,
        "engine": result.engine,
        **(result.plant_step.to_dict() if result.plant_step is not None else {}),
        "resolved_scenario": resolved,
    })


# --- writing ----------------------------------------------------------------------------------


def _fresh_sibling(path: Path, suffix: str) -> Path:
    """A new hidden folder next to ``path`` (created with the user's umask, unlike mkdtemp)."""
    for _ in range(100):
        candidate = sibling_name(path, suffix)
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            continue
    raise ResultsError(f"{path}: cannot create a temporary folder next to it")


def written_by_coopmanip(folder: Path) -> bool:
    """Whether coopmanip wrote ``folder`` and nothing else is in it (:func:`coopmanip.files.foreign_entry`)."""
    return foreign_entry(folder) is None


def check_out_dir(out_dir: Path, *, overwrite: bool = False) -> Path:
    """Refuse an output path that is a file, an existing folder that holds the current folder, or a non-empty
    folder; with ``overwrite`` a non-empty folder only if coopmanip wrote it and nothing else is in it (its
    record lists every file, unchanged: :func:`coopmanip.files.foreign_entry`; else the foreign file is named).
    Creates nothing; returns the path absolute and normalised."""
    out_dir = Path(os.path.abspath(Path(out_dir).expanduser()))
    if not out_dir.name:
        raise ResultsError(f"{out_dir}: not a folder name; choose another --out")
    if out_dir.exists() and not out_dir.is_dir():
        raise ResultsError(f"{out_dir}: exists and is not a directory")
    cwd = Path(os.path.abspath(os.getcwd()))
    if out_dir.is_dir() and (cwd == out_dir or out_dir in cwd.parents):
        raise ResultsError(f"{out_dir}: holds the current folder, and the finished output replaces it with one "
                           "rename (the shell would be left in a removed folder): run from another folder or choose "
                           "another --out")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not overwrite:
            raise ResultsError(f"{out_dir}: exists and is not empty; choose another --out or pass --force")
        foreign = foreign_entry(out_dir)
        if foreign is not None:
            raise ResultsError(f"{out_dir}: not a folder coopmanip wrote, or it holds more: {foreign}; --force "
                               "replaces only a folder of coopmanip's own files, so nothing was deleted: choose "
                               "another --out, or move that file away")
    return out_dir


@contextlib.contextmanager
def claim_out_dir(out_dir: Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Hold ``out_dir`` for this process while the block runs (:func:`coopmanip.files.claimed`: one writer at a
    time, a killed writer's temporaries removed, parents created only for the block's life if it fails),
    checked by :func:`check_out_dir` before and once held. Yields the absolute path."""
    out_dir = check_out_dir(out_dir, overwrite=overwrite)  # refused before anything is created
    stack = contextlib.ExitStack()
    try:
        held = stack.enter_context(claimed(out_dir))
    except Busy as err:
        raise ResultsError(f"{err}; two runs into one --out would replace each other") from None
    except OSError as err:
        raise ResultsError(f"{out_dir}: cannot create: {err}") from None
    with stack:
        yield check_out_dir(held, overwrite=overwrite)


@contextlib.contextmanager
def atomic_directory(out_dir: Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh temporary folder next to ``out_dir``; on success rename it to ``out_dir``.

    On any exception the temporary folder is removed and ``out_dir`` is untouched. The complete folder
    gets its record of files (:func:`coopmanip.files.record_output`) before it is moved into place.
    An existing non-empty ``out_dir`` is refused unless ``overwrite`` and coopmanip wrote it and nothing
    else (:func:`check_out_dir`), in which case it is replaced only once the new content is complete.
    The folder is held while it is written (:func:`claim_out_dir`).
    """
    with claim_out_dir(out_dir, overwrite=overwrite) as held:
        try:
            tmp = _fresh_sibling(held, "tmp")
        except OSError as err:
            raise ResultsError(f"{held}: cannot create: {err}") from None
        try:
            yield tmp
            record_output(tmp)  # the folder is complete: its record proves it coopmanip's (--force)
            check_terminated()  # a SIGTERM swallowed while writing: the folder is not committed
            old = None
            if held.exists():
                check_out_dir(held, overwrite=overwrite)  # nothing foreign came in while the new folder was written
                old = sibling_name(held, "old")
                os.replace(held, old)
            os.replace(tmp, held)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


@dataclass(frozen=True)
class WrittenRun:
    """Where a run went, the figures written and any non-fatal warnings (e.g. no figures)."""

    path: Path
    figures: tuple[Path, ...] = ()
    warnings: tuple[str, ...] = field(default=())


def fault_events(fault: Mapping | None) -> list[tuple[float, str]]:
    """The instants a figure marks for summary.json's ``"fault"`` record: the fault, the switch."""
    if not fault:
        return []
    events = [(float(fault["fault_instant"]), f"fault (arm {fault['arm']}, joint {fault['joint']})")]
    if fault.get("switch_instant") is not None:
        events.append((float(fault["switch_instant"]), "switch to the underactuated law"))
    return events


def _write_figures(arrays: Mapping, model: Mapping, directory: Path, *, title: str,
                   events=()) -> tuple[list[Path], list[str]]:
    try:
        from coopmanip.io.figures import write_run_figures
    except ImportError as err:
        check_terminated()  # SIGTERM during the import fails it: the command is ending, not the figures
        return [], [f"figures skipped: the figures module is not available ({err})"]
    try:
        directory.mkdir(exist_ok=True)
        paths = write_run_figures(arrays, directory, title=title, model=model, events=events)
        return [Path(p) for p in paths], []
    except Exception as err:  # a figure is not worth losing a finished run
        check_terminated()
        return [], [f"figures skipped: {type(err).__name__}: {err}"]


def run_figure_inputs(result) -> tuple[dict[str, np.ndarray], dict[str, Any], dict[str, Any]]:
    """``(arrays, model, keywords)`` of a run's figures: what :func:`coopmanip.io.figures.write_run_figures`
    draws (the trajectory.npz arrays, model.json's dict, the title and the fault's events)."""
    arrays = {k: np.ascontiguousarray(v, dtype=float) for k, v in result.arrays.items()
              if k in TRAJECTORY_ARRAYS or k in SELF_MOTION_ARRAYS}
    model = {"plant": model_dict(result.truth), "nominal": model_dict(result.nominal)}
    return arrays, model, {"title": result.scenario.name or "run", "events": fault_events(result.fault)}


def write_run_files(result, directory: Path, *, figures: bool = True, animation: bool = False,
                    drawn: tuple[list[Path], list[str]] | None = None) -> WrittenRun:
    """Write a run's files into an existing (empty) ``directory``; not atomic by itself. ``drawn``: the figures'
    paths and warnings when the caller has drawn them already (``coopmanip reproduce`` draws its cases'
    figures in parallel)."""
    directory = Path(directory)
    arrays, model, keywords = run_figure_inputs(result)
    summary = summary_dict(result)
    warnings: list[str] = []
    fig_paths: list[Path] = []
    if drawn is not None:
        fig_paths, warnings = list(drawn[0]), list(drawn[1])
    elif figures:
        fig_paths, warnings = _write_figures(arrays, model, directory / FIGURES_DIR, **keywords)
    if animation:
        try:
            from coopmanip.io.animation import write_animation

            write_animation(arrays, model, directory / "animation.gif", title=result.scenario.name)
            summary["animation"] = "animation.gif"
        except Exception as err:  # nor is an animation
            check_terminated()
            warnings.append(f"animation skipped: {type(err).__name__}: {err}")
    from coopmanip.experiments.run import limit_warnings, start_notes

    warnings.extend(start_notes(summary.get("chosen_start")))
    warnings.extend(limit_warnings(summary.get("limits")))
    summary["figures"] = [str(p.relative_to(directory)) for p in fig_paths if p.is_relative_to(directory)]
    np.savez(directory / TRAJECTORY_FILE, **arrays)
    write_json(directory / MODEL_FILE, model)
    write_json(directory / SUMMARY_FILE, summary)
    return WrittenRun(directory, tuple(fig_paths), tuple(warnings))


def write_run(result, out_dir: Path, *, figures: bool = True, overwrite: bool = False,
              animation: bool = False) -> WrittenRun:
    """Write a run directory atomically (module docstring); returns where and what."""
    out_dir = Path(out_dir).expanduser().absolute()
    with atomic_directory(out_dir, overwrite=overwrite) as tmp:
        written = write_run_files(result, tmp, figures=figures, animation=animation)
    return WrittenRun(out_dir, tuple(out_dir / p.relative_to(tmp) for p in written.figures), written.warnings)


# --- reading ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SavedRun:
    """A run directory read back: summary.json, model.json and the trajectory arrays."""

    path: Path
    summary: dict
    model: dict
    arrays: dict[str, np.ndarray]


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ResultsError(f"{path.parent}: not a run directory (no {path.name})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ResultsError(f"{path}: cannot read: {err}") from None
    if not isinstance(data, dict):
        raise ResultsError(f"{path}: expected a JSON object")
    return data


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    """The arrays of trajectory.npz (no pickle); :class:`ResultsError` for a file that is not a complete npz."""
    try:
        npz = np.load(path, allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise ResultsError(f"{path}: not an npz archive of arrays (SPEC §4); run the scenario again")
        with npz:
            return {k: np.array(npz[k]) for k in npz.files}
    except FileNotFoundError:
        raise ResultsError(f"{path.parent}: not a run directory (no {path.name})") from None
    except ResultsError:
        raise
    except Exception as err:  # noqa: BLE001  (a damaged zip raises many kinds: BadZipFile, EOFError, zlib.error …)
        reason = str(err).splitlines()[0] if str(err) else "damaged"
        raise ResultsError(f"{path}: cannot read ({type(err).__name__}: {reason}); the file is truncated or "
                           "damaged, run the scenario again") from None


def check_arrays(arrays: Mapping[str, np.ndarray], path: Path | str = TRAJECTORY_FILE) -> None:
    """The arrays of trajectory.npz have SPEC §4's names, shapes and types: ``t (N,)`` increasing, ``x_o,
    x_o_des, dx_o, dx_o_des (N, n)`` with n = 3 or 6, ``q, dq, tau, tau_applied (optional), tau_d (N, n_q)``,
    ``h (N, m, n)``, ``h_oS (N, n m)`` (and, redundant arms, ``posture_error, dq_null (N, n_q)``), real and
    finite. :class:`ResultsError` naming the first array that is not."""
    missing = [k for k in TRAJECTORY_ARRAYS if k not in arrays and k not in OPTIONAL_ARRAYS]
    if missing:
        raise ResultsError(f"{path}: missing arrays {', '.join(missing)} (SPEC §4)")
    present = [k for k in TRAJECTORY_ARRAYS + SELF_MOTION_ARRAYS if k in arrays]
    for k in present:
        a = arrays[k]
        if a.dtype.kind not in "fiu":
            raise ResultsError(f"{path}: array {k} holds {a.dtype} values; SPEC §4 arrays are real numbers")
        if not np.all(np.isfinite(a)):
            raise ResultsError(f"{path}: array {k} holds non-finite values; a saved run's arrays are finite")
    t = arrays["t"]
    if t.ndim != 1 or t.size < 2:
        raise ResultsError(f"{path}: array t has shape {t.shape}; expected (N,) with N ≥ 2 sample times")
    if np.any(np.diff(t) <= 0):
        raise ResultsError(f"{path}: array t does not increase strictly")
    N, x = t.size, arrays["x_o"]
    n = x.shape[1] if x.ndim == 2 else None
    n_q = arrays["q"].shape[1] if arrays["q"].ndim == 2 else None
    m = arrays["h"].shape[1] if arrays["h"].ndim == 3 else None
    expected = {"x_o": (N, n), "x_o_des": (N, n), "dx_o": (N, n), "dx_o_des": (N, n), "q": (N, n_q),
                "dq": (N, n_q), "tau": (N, n_q), "tau_applied": (N, n_q), "tau_d": (N, n_q), "h": (N, m, n),
                "h_oS": (N, None if None in (m, n) else m * n), "posture_error": (N, n_q), "dq_null": (N, n_q)}
    for k, shape in expected.items():
        if k not in arrays:
            continue
        good = None not in shape and arrays[k].shape == shape and (k != "x_o" or n in (3, 6)) and min(shape) > 0
        if not good:
            want = "(N, n), n = 3 or 6" if k == "x_o" else "(" + ", ".join(
                "N" if i == 0 else "?" if d is None else str(d) for i, d in enumerate(shape)) + ")"
            raise ResultsError(f"{path}: array {k} has shape {arrays[k].shape}; expected {want} for N = {N} "
                               "samples (SPEC §4)")


def _is_real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_summary(summary: Mapping[str, Any], n: int, path: Path | str = SUMMARY_FILE) -> None:
    """The fields of summary.json that ``coopmanip report`` reads have their types: ``t_r`` a number > 0
    (or null), ``indexes`` numbers, ``configuration`` and ``controller`` tables, ``lpv_validity`` null or
    bounds per scheduled coordinate of an n-dimensional pose (P's > 0, ν's ≥ 0). :class:`ResultsError` naming the field."""

    def bad(field_: str, want: str, got) -> ResultsError:
        return ResultsError(f"{path}: {field_} must be {want}, got {json.dumps(got)[:60]}; the file was edited or "
                            "damaged, run the scenario again")

    t_r = summary.get("t_r")
    if t_r is not None and not (_is_real(t_r) and t_r > 0):
        raise bad("t_r", "a number > 0", t_r)
    for key in ("configuration", "controller"):
        if not isinstance(summary.get(key, {}), dict):
            raise bad(key, "a table", summary.get(key))
    indexes = summary.get("indexes", {})
    if not isinstance(indexes, dict):
        raise bad("indexes", "a table", indexes)
    for key in ("L2_x", "E_tau", "E_h_oS"):
        if indexes.get(key) is not None and not _is_real(indexes[key]):
            raise bad(f"indexes.{key}", "a number", indexes[key])
    validity = summary.get("lpv_validity")
    if validity is None:
        return
    if not isinstance(validity, dict):
        raise bad("lpv_validity", "a table or null", validity)
    columns = validity.get("columns", list(range(n)))
    if not (isinstance(columns, list) and columns and all(isinstance(c, int) and not isinstance(c, bool)
                                                          and 0 <= c < n for c in columns)):
        raise bad("lpv_validity.columns", f"a list of pose coordinates 0 … {n - 1}", columns)
    for key, floor in (("rho_in_P", "> 0"), ("rate_within_nu", "≥ 0")):  # ν = 0 is a scenario's right
        part = validity.get(key)
        bound = part.get("bound") if isinstance(part, dict) else None
        if not (isinstance(bound, list) and len(bound) == len(columns)
                and all(_is_real(b) and (b > 0 if floor == "> 0" else b >= 0) for b in bound)):
            raise bad(f"lpv_validity.{key}.bound", f"{len(columns)} numbers {floor} (one per scheduled coordinate)",
                      bound)


def load_run(out_dir: Path) -> SavedRun:
    """Read a run directory written by :func:`write_run` (plain data only, never pickle), checked:
    arrays by :func:`check_arrays`, summary.json by :func:`check_summary`."""
    out_dir = Path(out_dir).expanduser()
    if out_dir.exists() and not out_dir.is_dir():
        raise ResultsError(f"{out_dir}: is a file, not a run directory (the folder `coopmanip run --out` wrote)")
    if not out_dir.is_dir():
        raise ResultsError(f"{out_dir}: no such run directory")
    summary = _read_json(out_dir / SUMMARY_FILE)
    model = _read_json(out_dir / MODEL_FILE)
    path = out_dir / TRAJECTORY_FILE
    arrays = _read_arrays(path)
    check_arrays(arrays, path)
    check_summary(summary, arrays["x_o"].shape[1], out_dir / SUMMARY_FILE)
    return SavedRun(out_dir, summary, model, arrays)

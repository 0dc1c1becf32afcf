"""``coopmanip init``: a working, commented scenario for the user's own robot (six joints or more).

The arms stand on a circle facing its centre, where they hold the object at face centres (a box,
or a bar by its ends with two arms), tip z into the object. The circle's radius and the object's
height are tried as fractions of the arm's reach (the largest tip distance from the root over
sampled configurations), and for each the start configuration ``q_home`` of every arm is the one
the build chooses when it is not given (:func:`coopmanip.experiments.build.choose_q_home`: within
the joint limits, the best-conditioned branch along the task); the project's own task-path check (:func:`coopmanip.experiments.build.check_task_path`) then
decides, and the candidate whose path keeps the largest smallest singular value is written. The
controller is game-theory H∞ sized by ``error_poles`` (:data:`DEFAULT_ERROR_POLES`), the
disturbance the effort-scaled one. :func:`write_init` writes the file atomically.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coopmanip.experiments.scenario import ScenarioError

__all__ = ["DEFAULT_ERROR_POLES", "MAX_ARMS", "InitChoice", "init_scenario", "write_init"]

#: The error poles the written scenario asks for (s⁻¹): (s + 10)(s + 50), the paper's position-error
#: pole Q2/Q1 = 10 s⁻¹ and a velocity loop 5× faster and 20× below a 1 kHz sampling (a ratio of 5
#: also lets a quasi-LPV design at the default back-off place them, SPEC §8).
DEFAULT_ERROR_POLES = (10.0, 50.0)
#: Arms around the object: 2 to MAX_ARMS.
MAX_ARMS = 4
#: The objects: (mass kg, size m, grasp half-width m along the arm's direction).
_OBJECTS = {"box": (1.5, (0.2, 0.2, 0.15), 0.1), "bar": (1.0, (0.6, 0.05, 0.05), 0.3)}
#: Candidate base-circle radii and object heights, as fractions of the reach, most promising first.
_RADII = (0.55, 0.45, 0.65, 0.35)
_HEIGHTS = (0.3, 0.15, 0.45)
#: The task: from the start pose, this far (m, m, m, deg, deg, deg) in 5 s.
_MOVE = (0.05, 0.05, 0.05, 0.0, 0.0, 10.0)
_DURATION = 5.0


@dataclass(frozen=True)
class InitChoice:
    """The geometry chosen: base-circle radius and object height (m), each arm's q_home (deg), the path's
    smallest arm-Jacobian singular value, the reach (m) and how many candidates were tried."""

    radius: float
    height: float
    q_home: tuple[tuple[float, ...], ...]
    min_sigma: float
    reach: float
    tried: int


def _lock_error(err) -> ScenarioError:
    """A refusal of the lock (``locked.NAME: …``, ``locked: …``) as the option's: ``--lock NAME: …``."""
    text = str(err).splitlines()[0]
    return ScenarioError("--lock " + text.removeprefix("locked.") if text.startswith("locked.") else
                         "--lock" + text.removeprefix("locked"))


def _chain(urdf: Path, tip: str, locked: dict[str, float]):
    from coopmanip.model.urdf import UrdfArm, UrdfError, chain_joints, parse_urdf, read_urdf

    try:
        text = read_urdf(urdf)
        if not text.lstrip().startswith("<"):
            raise ScenarioError(f"--urdf: {str(urdf)!r} is not XML; give the robot's URDF file")
        parsed = parse_urdf(text)
    except UrdfError as err:
        raise ScenarioError(f"--urdf: {str(err).splitlines()[0]}") from None
    try:
        joints = chain_joints(parsed, tip, (), locked)
    except UrdfError as err:
        if str(err).startswith("locked"):
            raise _lock_error(err) from None
        raise ScenarioError(f"--tip: {str(err).splitlines()[0]}") from None
    if len(joints) < 6:
        raise ScenarioError(f"--tip: {len(joints)} moving joints from the URDF root to {tip!r} "
                            f"({', '.join(joints)}); a spatial cooperative system needs at least six: name a frame "
                            "six or more joints from the root")
    try:
        return UrdfArm(text, tip, tuple(joints), locked=locked), joints
    except UrdfError as err:
        raise ScenarioError(f"--urdf: {str(err).splitlines()[0]}") from None


def _reach(arm) -> float:
    rng = np.random.default_rng(0)
    tips = [arm.tip_pose(q)[:3, 3] for q in rng.uniform(-math.pi, math.pi, (200, arm.n))]
    return float(max(np.linalg.norm(p) for p in tips))


def _toml_list(values, fmt="{:.6g}") -> str:
    return "[" + ", ".join(fmt.format(0.0 if abs(float(v)) < 1e-9 else float(v)) for v in values) + "]"


def _text(urdf: str, tip: str, arms: int, obj: str, radius: float, height: float, q_homes=None,
          choice=None, locked=None) -> str:
    """The scenario file (TOML with comments) for this geometry; each arm's ``q_home`` (deg) from ``q_homes``
    (left out: the build chooses it)."""
    mass, size, half = _OBJECTS[obj]
    cx = radius
    lines = [
        f'name = "init-{Path(urdf).stem}"',
        f'description = "{arms} arms from {Path(urdf).name} (tip {tip}) carry a {mass:g} kg {obj} (written by '
        f'coopmanip init)"',
        "seed = 0",
        "",
    ]
    if choice is not None:
        lines += [
            f"# Written by `coopmanip init`: {arms} arms on a circle of radius {radius:.3f} m facing its centre,",
            f"# the {obj} {height:.3f} m above the bases; radius and height tried as fractions of the arm's reach",
            f"# ({choice.reach:.3f} m) and checked along the task (smallest arm-Jacobian singular value",
            f"# {choice.min_sigma:.3f}, {choice.tried} candidates tried). q_home: the start the build chooses when it",
            "# is left out (within the joint limits, the best-conditioned branch along the task). Every value below",
            "# may be edited.",
        ]
    lines += ["[system]", "underactuated = false      # every joint actuated; true: joint 1 of arm 1 passive", ""]
    for i in range(arms):
        th = math.pi + 2 * math.pi * i / arms
        base = [cx + radius * math.cos(th), radius * math.sin(th), 0.0, 0.0, 0.0, math.degrees(th + math.pi) % 360]
        lines += [
            "[[system.arms]]",
            f"urdf = {_quoted(urdf)}",
            f'tip_frame = "{tip}"',
            *([] if not locked else
              ["locked = { " + ", ".join(f"{_quoted(k)} = {v!r}" for k, v in locked.items())
               + " }      # joints held fixed (deg; m for a prismatic joint)"]),
            f"base = {_toml_list(base)}      # x, y, z (m), roll, pitch, yaw (deg): facing the object",
            *([] if q_homes is None else
              [f"q_home = {_toml_list(q_homes[i], '{:.4f}')}      # deg, the start configuration (IK seed)"]),
            "",
        ]
    grasps = []
    for i in range(arms):
        th = math.pi + 2 * math.pi * i / arms
        g = [half * math.cos(th), half * math.sin(th), 0.0, 0.0, 90.0, math.degrees(th + math.pi) % 360]
        grasps.append("    " + _toml_list([0.0 if abs(v) < 1e-12 else v for v in g]) + ",")
    lines += [
        "[system.object]",
        f"mass = {mass:g}                   # kg",
        f"size = {_toml_list(size)}      # m, a uniform box",
        "grasps = [                   # tip frame in the object frame (m, deg): tip z into the object",
        *grasps,
        "]",
        "",
        "# [plant] at its defaults for arms from URDF: joint friction, links +10 %, object +20 %: the truth the",
        "# controllers do not model.",
        "",
    ]
    start = [cx, 0.0, height, 0.0, 0.0, 0.0]
    end = [s + d for s, d in zip(start, _MOVE)]
    lines += [
        "[task]                       # x, y, z (m), roll, pitch, yaw (deg)",
        f"x_start = {_toml_list(start)}",
        f"x_end = {_toml_list(end)}",
        f"duration = {_DURATION:g}               # s",
        "",
        "[disturbance]                # windowed sines on every joint, scaled to each joint's URDF effort limit",
        'kind = "effort"',
        "scale = 1.0",
        "",
        "[simulation]",
        "dt = 0.001                   # s, 1 kHz sampling",
        "",
        "# Game-theory H-infinity (paper §5), its weights sized from the nominal reduced inertia along the task",
        f"# (SPEC §8) for the error dynamics (s + {DEFAULT_ERROR_POLES[0]:g})(s + {DEFAULT_ERROR_POLES[1]:g}) of every "
        "object coordinate;",
        "# `coopmanip synthesize FILE` prints the weights. kind = \"lpv\" or \"hybrid\" take error_poles too.",
        "[controller]",
        'kind = "game"',
        "gamma = 4.0",
        f"error_poles = {_toml_list(DEFAULT_ERROR_POLES)}   # s^-1",
        "",
        "[squeeze]                    # integral law, eqs. (13)-(16): the paper's gain, desired squeeze 0",
        "enabled = true",
        "gain = 0.9",
        "desired = 0.0",
        "",
    ]
    return "\n".join(lines)


def _quoted(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def init_scenario(urdf, tip: str, *, arms: int = 2, obj: str = "box", written_as: str | None = None,
                  locked: dict[str, float] | None = None) -> tuple[str, InitChoice]:
    """``(TOML text, choice)`` of a working scenario for the robot ``urdf`` (tip ``tip``, the joints ``locked``
    held fixed in every arm: :class:`coopmanip.model.urdf.UrdfArm`), the file named ``written_as`` in it
    (default its absolute path); raises :class:`ScenarioError` (one line naming the option) for input it
    cannot serve."""
    from coopmanip.experiments.build import TaskPathError, build_task, check_task_path, nominal_system
    from coopmanip.experiments.scenario import load_scenario
    from coopmanip.model.interface import KinematicsError

    if isinstance(arms, bool) or not isinstance(arms, int) or not 2 <= arms <= MAX_ARMS:
        raise ScenarioError(f"--arms: {arms!r}; give 2 to {MAX_ARMS} arms around the object")
    if obj not in _OBJECTS:
        raise ScenarioError(f"--object: {obj!r}; choose box or bar")
    if obj == "bar" and arms != 2:
        raise ScenarioError(f"--object bar: a bar is held by its two ends; give --arms 2 (or --object box), "
                            f"got --arms {arms}")
    path = Path(urdf).expanduser()
    if not path.is_file():
        raise ScenarioError(f"--urdf: no such file {str(urdf)!r}; give the path of the robot's URDF")
    locked = dict(locked or {})
    arm, _ = _chain(path, tip, locked)
    reach = _reach(arm)
    urdf_text = str(path.resolve())
    best, tried = None, 0
    with tempfile.TemporaryDirectory(prefix="coopmanip-init-") as scratch:
        scratch = Path(scratch)
        for radius_f in _RADII:
            for height_f in _HEIGHTS:
                tried += 1
                radius, height = radius_f * reach + _OBJECTS[obj][2], height_f * reach
                try:
                    trial = scratch / f"trial{tried}.toml"
                    trial.write_text(_text(urdf_text, tip, arms, obj, radius, height, locked=locked))
                    scenario = load_scenario(trial)
                    nominal, task = nominal_system(scenario), build_task(scenario)  # the build chooses each start
                    q_homes = tuple(tuple(float(v) for v in np.degrees(a.q_home)) for a in nominal.arms)
                    check = check_task_path(nominal, task, duration=task.duration, min_sigma=scenario.task.min_sigma,
                                            pitch_margin=math.radians(scenario.task.pitch_margin),
                                            cache_dir=scratch / "cache")
                except (ScenarioError, TaskPathError, KinematicsError, np.linalg.LinAlgError):
                    continue
                sigma = float(min(check.min_sigma))
                if best is None or sigma > best[3]:
                    best = (radius, height, q_homes, sigma)
    if best is None:
        raise ScenarioError(f"--urdf: no placement of {arms} arms around a {obj} reaches the default task with "
                            f"margin ({tried} tried, reach {reach:.3f} m); check --tip (the grasp frame) or write "
                            f"the scenario by hand")
    choice = InitChoice(best[0], best[1], best[2], best[3], reach, tried)
    named = urdf_text if written_as is None else written_as
    return _text(named, tip, arms, obj, choice.radius, choice.height, choice.q_home, choice, locked), choice


def _check_out(out: Path, force: bool) -> None:
    if out.exists() and out.is_dir():
        raise ScenarioError(f"--out: {str(out)!r} is a folder; give the path of the scenario file to write")
    if (out.exists() or out.is_symlink()) and not force:
        raise ScenarioError(f"--out: {str(out)!r} exists; give --force to replace it, or another path")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ScenarioError(f"--out: no folder {str(parent)!r}; create it first or give another path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ScenarioError(f"--out: the folder {str(parent)!r} is not writable; give another path")


def write_init(urdf, tip: str, out, *, arms: int = 2, obj: str = "box", force: bool = False,
               locked: dict[str, float] | None = None) -> InitChoice:
    """Write :func:`init_scenario`'s file to ``out`` atomically (refused before any work if ``out`` exists
    without ``force`` or cannot be written)."""
    from coopmanip.files import atomic_file

    out = Path(out).expanduser()
    _check_out(out, force)
    # the URDF named relative to the scenario file (as the scenario reads it) when it lies beside or below it
    absolute = Path(urdf).expanduser().resolve()
    relative = os.path.relpath(absolute, out.parent.resolve())
    written_as = str(absolute) if relative.startswith("..") else relative
    text, choice = init_scenario(urdf, tip, arms=arms, obj=obj, written_as=written_as, locked=locked)
    try:
        with atomic_file(out) as tmp:
            tmp.write_text(text, encoding="utf-8")
    except OSError as err:
        raise ScenarioError(f"--out: cannot write {str(out)!r} ({err.strerror or err})") from None
    return choice

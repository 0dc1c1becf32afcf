"""Figures of a run: the paper's figs. 2–6 and comparisons between runs.

Inputs are the plain arrays of ``trajectory.npz`` (SPEC §4, §5), as a dict or an
opened ``NpzFile``: ``t (N,)``, ``x_o, x_o_des (N, n)`` (planar n = 3: m, m, rad;
spatial n = 6: m, m, m, rad, rad, rad), ``tau, tau_d (N, n_q)`` (arm 1's joints first),
``h_oS (N, n m)``; the model, when given, is ``model.json``'s ``{"plant": M, "nominal": M}``
(or one ``M``). A spatial run's figures have six panels where a planar run's have three
(pose, squeeze: positions and forces in the left column, angles and moments in the right).
Every figure is drawn on its own Agg canvas (no pyplot, no screen, no global
backend change) and written atomically: to a hidden temporary file in the same
folder, then ``os.replace``.

Units on the page: positions in m, position errors in mm, angles in degrees,
forces in N, moments and torques in N m, time in s.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from coopmanip.files import atomic_file

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# matplotlib is imported by the first figure drawn (:func:`_matplotlib`), not here: a process that only hands
# the figures to workers (a reproduction's) never loads it (≈ 0.4 s of CPU). Without it this module still
# fails to import, as the optional figures should.
if importlib.util.find_spec("matplotlib") is None:
    raise ModuleNotFoundError("No module named 'matplotlib'", name="matplotlib")

__all__ = [
    "FIGURE_NAMES",
    "COMPARISON_QUANTITIES",
    "write_run_figures",
    "object_pose_figure",
    "tracking_error_figure",
    "joint_torques_figure",
    "squeeze_force_figure",
    "squeeze_comparison_figure",
    "comparison_figure",
    "render_all",
    "start_render",
    "Rendering",
]

#: File names written by :func:`write_run_figures`, in order.
FIGURE_NAMES = ("object_pose.png", "tracking_error.png", "joint_torques.png", "squeeze_force.png")
#: The fifth figure of a run of redundant arms (:func:`self_motion_figure`).
SELF_MOTION_FIGURE = "self_motion.png"

#: Quantities :func:`comparison_figure` can overlay.
COMPARISON_QUANTITIES = ("tracking_error", "object_pose", "squeeze_force")

DPI = 120

#: Readable on a report page at 100 %: applied while a figure is built and saved.
_RC = {
    "font.size": 10,
    "axes.titlesize": 10,
    "axes.labelsize": 10,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.fontsize": 8.5,
    "figure.titlesize": 11,
    "lines.linewidth": 1.4,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "legend.framealpha": 0.85,
}

_POSE_LABELS = (r"$x_o$ (m)", r"$y_o$ (m)", r"$\phi_o$ (deg)")
_POSE_NAMES = (r"$x_o$", r"$y_o$", r"$\phi_o$")
_ERROR_LABELS = (r"$x_o - x_o^d$ (mm)", r"$y_o - y_o^d$ (mm)", r"$\phi_o - \phi_o^d$ (deg)")
_WRENCH_LABELS = (r"$f_x$ (N)", r"$f_y$ (N)", r"$m_z$ (N m)")
_WRENCH_NAMES = ("force x", "force y", "moment")
# spatial (SPEC §5): x_o = [p; roll, pitch, yaw], wrench (f; m)
_POSE_LABELS_6 = (r"$x_o$ (m)", r"$y_o$ (m)", r"$z_o$ (m)", "roll (deg)", "pitch (deg)", "yaw (deg)")
_ERROR_NAMES = (r"$x_o - x_o^d$", r"$y_o - y_o^d$", r"$\phi_o - \phi_o^d$")
_ERROR_NAMES_6 = (r"$x_o - x_o^d$", r"$y_o - y_o^d$", r"$z_o - z_o^d$", "roll", "pitch", "yaw")
_ERROR_LABELS_6 = (r"$x_o - x_o^d$ (mm)", r"$y_o - y_o^d$ (mm)", r"$z_o - z_o^d$ (mm)", "roll error (deg)",
                   "pitch error (deg)", "yaw error (deg)")
_WRENCH_LABELS_6 = (r"$f_x$ (N)", r"$f_y$ (N)", r"$f_z$ (N)", r"$m_x$ (N m)", r"$m_y$ (N m)", r"$m_z$ (N m)")
_WRENCH_NAMES_6 = ("force x", "force y", "force z", "moment x", "moment y", "moment z")


def _labels(n: int, planar: tuple[str, ...], spatial: tuple[str, ...]) -> tuple[str, ...]:
    return planar if n == 3 else spatial


# --------------------------------------------------------------------------- files


def _matplotlib():
    """matplotlib and the two classes the figures are drawn with, imported on first use."""
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return mpl, FigureCanvasAgg, Figure


def _style() -> contextlib.AbstractContextManager:
    """:data:`_RC` applied while a figure is built and saved."""
    return _matplotlib()[0].rc_context(_RC)


def _canvas(figsize: tuple[float, float]) -> Figure:
    _, FigureCanvasAgg, Figure = _matplotlib()
    fig = Figure(figsize=figsize, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _new_figure(figsize: tuple[float, float], nrows: int = 1, *, sharex: bool = True):
    fig = _canvas(figsize)
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, axes


def _component_figure(n: int):
    """One panel per component: 3 stacked (planar), or a 3 × 2 grid (spatial: translation left,
    rotation right), in component order; the bottom row carries the time axis."""
    if n == 3:
        return _new_figure((7.0, 7.0), 3)
    fig = _canvas((10.0, 7.0))
    grid = fig.subplots(3, 2, sharex=True, squeeze=False)
    return fig, np.concatenate([grid[:, 0], grid[:, 1]])


def _finish_grid(axes, t: np.ndarray) -> None:
    """Time labels on the bottom panel of each column (one column planar, two spatial)."""
    if len(axes) == 3:
        _finish_time_axis(axes, t)
        return
    for col in (axes[:3], axes[3:]):
        _finish_time_axis(col, t)


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return path


# --------------------------------------------------------------------------- inputs


def _arrays(traj: Mapping, names: tuple[str, ...], what: str) -> dict[str, np.ndarray]:
    """The named arrays of ``traj`` as floats, checked for presence and length."""
    out, missing = {}, []
    for name in names:
        try:
            out[name] = np.asarray(traj[name], dtype=float)
        except KeyError:
            missing.append(name)
    if missing:
        raise ValueError(f"{what}: trajectory lacks {', '.join(missing)} (SPEC §4 arrays)")
    t = out.get("t")
    if t is not None:
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"{what}: t must be a non-empty 1-D array, got shape {t.shape}")
        for name, a in out.items():
            if a.ndim == 0 or a.shape[0] != t.size:
                raise ValueError(f"{what}: {name} has shape {a.shape}; expected {t.size} samples on axis 0 (len(t))")
    for name in ("x_o", "x_o_des"):
        if name in out and out[name].shape[1:] not in ((3,), (6,)):
            raise ValueError(f"{what}: {name} must be (N, 3) = (x, y, phi) or (N, 6) = (x, y, z, roll, pitch, yaw), "
                             f"got {out[name].shape}")
    return out


def _object_dof(traj: Mapping) -> int:
    """n of the run: from x_o (N, n), else h (N, m, n); 3 if neither is there."""
    for name, axis in (("x_o", 1), ("h", 2)):
        try:
            a = np.asarray(traj[name])
        except KeyError:
            continue
        if a.ndim > axis and a.shape[axis] in (3, 6):
            return int(a.shape[axis])
    return 3


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angle difference wrapped to [−π, π)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _tracking_error(a: dict[str, np.ndarray]) -> np.ndarray:
    """``x_o − x_o^d`` in display units: positions in mm, angles (wrapped) in degrees."""
    e = a["x_o"] - a["x_o_des"]
    k = 2 if e.shape[1] == 3 else 3  # positions (x, y | x, y, z), then angles (φ | roll, pitch, yaw)
    return np.column_stack([1e3 * e[:, :k], np.degrees(_wrap(e[:, k:]))])


def _pose_display(x: np.ndarray) -> np.ndarray:
    """Pose in display units: positions in m, angles in degrees."""
    k = 2 if x.shape[1] == 3 else 3
    return np.column_stack([x[:, :k], np.degrees(x[:, k:])])


def _model_part(model: Mapping | None) -> Mapping | None:
    """The plant's model ``M`` from ``{"plant": M, "nominal": M}``, or ``M`` itself."""
    if model is None:
        return None
    if "arms" in model:
        return model
    if "plant" in model:
        return model["plant"]
    raise ValueError("model: expected model.json's {'plant': M, 'nominal': M} or one M with an 'arms' list")


def _arm_joints(n_q: int, m_hint: int | None, model: Mapping | None) -> list[tuple[slice, tuple[bool, ...]]]:
    """Per arm: its slice of the stacked joint vector and its passive flags."""
    M = _model_part(model)
    if M is not None:
        out, start = [], 0
        for arm in M["arms"]:
            n = len(arm["joints"] if "joints" in arm else arm["lengths"])
            passive = tuple(bool(p) for p in arm.get("passive", ())) or (False,) * n
            if len(passive) != n:
                raise ValueError(f"model: arm {len(out) + 1} has {n} links but {len(passive)} passive flags")
            out.append((slice(start, start + n), passive))
            start += n
        if start != n_q:
            raise ValueError(f"model: its arms have {start} joints in all, but the trajectory has n_q = {n_q}")
        return out
    m = m_hint if m_hint and n_q % m_hint == 0 else max(n_q // 3, 1)
    n = n_q // m
    return [(slice(i * n, (i + 1) * n), (False,) * n) for i in range(m)]


def _n_arms(traj: Mapping) -> int | None:
    for name, axis, per in (("h", 1, 1), ("h_oS", 1, _object_dof(traj))):
        try:
            a = np.asarray(traj[name])
        except KeyError:
            continue
        if a.ndim > axis:
            return a.shape[axis] // per
    return None


def _squeeze_series(h_oS: np.ndarray, what: str, n: int = 3) -> list[tuple[str, np.ndarray]]:
    """The squeeze curves to draw: ``λ_S = h_oS,1`` for two arms, every arm's ``h_oS,i`` otherwise
    (each (N, n): n = 3 planar, 6 spatial)."""
    if h_oS.ndim != 2 or h_oS.shape[1] % n or h_oS.shape[1] < n:
        raise ValueError(f"{what}: h_oS must be (N, {n}m), got shape {h_oS.shape}")
    m = h_oS.shape[1] // n
    if m == 2:  # Âᵀ = [I; −I] ⇒ λ_S = ½(h_o1 − h_o2) = h_oS,1 (SPEC §2)
        return [(r"$\lambda_S = h_{oS,1}$", h_oS[:, 0:n])]
    return [(rf"$h_{{oS,{i + 1}}}$ (arm {i + 1})", h_oS[:, n * i : n * i + n]) for i in range(m)]


def _shared_legend(fig: Figure, ax) -> None:
    """One legend for panels that share their curves, below the time axis."""
    handles, labels = ax.get_legend_handles_labels()
    ncol = min(len(labels), 4 if max(map(len, labels)) < 30 else 2)
    fig.legend(handles, labels, loc="outside lower center", ncol=ncol)


def _mark_events(axes, events) -> None:
    """Vertical lines at the run's events (an actuator fault, the controller's switch: SPEC §7)."""
    styles = {"fault": dict(color="C3", ls="-"), "switch": dict(color="C2", ls="--")}
    for ax in axes:
        for t, what in events:
            ax.axvline(t, lw=1.0, alpha=0.8, label=what, **styles.get(what.split()[0], dict(color="0.3", ls=":")))


def _finish_time_axis(axes, t: np.ndarray) -> None:
    axes[-1].set_xlabel("t (s)")
    if t.size > 1 and t[-1] > t[0]:
        axes[-1].set_xlim(t[0], t[-1])


# --------------------------------------------------------------------------- one run


def object_pose_figure(traj: Mapping, path: Path, *, title: str, events=()) -> Path:
    """Object pose against the desired one, one panel per component (paper figs. 2–5): ``x_o, y_o, φ_o``
    stacked (planar), or ``x_o, y_o, z_o`` and roll, pitch, yaw in two columns (spatial)."""
    a = _arrays(traj, ("t", "x_o", "x_o_des"), "object_pose")
    x, xd = _pose_display(a["x_o"]), _pose_display(a["x_o_des"])
    n = x.shape[1]
    with _style():
        fig, axes = _component_figure(n)
        for k, ax in enumerate(axes):
            ax.plot(a["t"], xd[:, k], "k--", lw=1.1, label="desired")
            ax.plot(a["t"], x[:, k], color="C0", label="actual")
            ax.set_ylabel(_labels(n, _POSE_LABELS, _POSE_LABELS_6)[k])
        _mark_events(axes, events)
        _shared_legend(fig, axes[0])
        _finish_grid(axes, a["t"])
        fig.suptitle(f"{title}: object pose")
        return _save(fig, path)


def tracking_error_figure(traj: Mapping, path: Path, *, title: str, events=()) -> Path:
    """Tracking error ``x_o − x_o^d``: positions (mm) above, orientation (deg) below
    (φ in the plane; roll, pitch, yaw in space)."""
    a = _arrays(traj, ("t", "x_o", "x_o_des"), "tracking_error")
    e = _tracking_error(a)
    n = e.shape[1]
    k = 2 if n == 3 else 3
    with _style():
        fig, axes = _new_figure((7.0, 5.5), 2)
        for j in range(n):
            ax = axes[0] if j < k else axes[1]
            ax.plot(a["t"], e[:, j], color=f"C{j}", label=_labels(n, _ERROR_NAMES, _ERROR_NAMES_6)[j])
        axes[0].set_ylabel("position error (mm)")
        axes[1].set_ylabel("orientation error (deg)")
        _mark_events(axes, events)
        for ax in axes:
            ax.axhline(0.0, color="0.5", lw=0.8)
            ax.legend(loc="best")
        _finish_time_axis(axes, a["t"])
        fig.suptitle(f"{title}: tracking error")
        return _save(fig, path)


def _torque_inputs(traj: Mapping, model: Mapping | None, what: str):
    a = _arrays(traj, ("t", "tau", "tau_d"), what)
    tau, tau_d = a["tau"], a["tau_d"]
    if tau.ndim != 2 or tau_d.shape != tau.shape:
        raise ValueError(f"{what}: tau and tau_d must both be (N, n_q), got {tau.shape} and {tau_d.shape}")
    return a, _arm_joints(tau.shape[1], _n_arms(traj), model)


def joint_torques_figure(traj: Mapping, path: Path, *, title: str, model: Mapping | None = None,
                         events=()) -> Path:
    """Commanded torques ``τ`` (solid, held between samples) and disturbances ``τ_d``
    (thin dashed, same colour), one panel per arm. Passive joints (from the model's
    ``passive`` flags) are marked in the legend; their ``τ`` is zero."""
    a, arms = _torque_inputs(traj, model, "joint_torques")
    tau, tau_d = a["tau"], a["tau_d"]
    applied = np.asarray(traj["tau_applied"], float) if "tau_applied" in traj else None
    with _style():
        fig, axes = _new_figure((7.5, 2.6 * len(arms) + 0.6), len(arms))
        for i, (ax, (sl, passive)) in enumerate(zip(axes, arms)):
            for j, col in enumerate(range(sl.start, sl.stop)):
                c = f"C{j % 10}"
                tag = " (passive)" if passive[j] else ""
                ax.plot(a["t"], tau[:, col], color=c, drawstyle="steps-post", label=rf"$\tau_{{{j + 1}}}${tag}")
                ax.plot(a["t"], tau_d[:, col], color=c, ls="--", lw=0.8, label=rf"$\tau_{{d,{j + 1}}}$")
                if applied is not None and np.any(applied[:, col] != tau[:, col]):
                    ax.plot(a["t"], applied[:, col], color=c, ls=":", lw=1.6, drawstyle="steps-post",
                            label=rf"$\tau_{{{j + 1}}}$ delivered")
            _mark_events([ax], events)
            ax.set_ylabel("torque (N m)")
            ax.set_title(f"arm {i + 1}")
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        _finish_time_axis(axes, a["t"])
        fig.suptitle(f"{title}: joint torques (solid) and disturbances (dashed)")
        return _save(fig, path)


def squeeze_force_figure(traj: Mapping, path: Path, *, title: str, events=()) -> Path:
    """Squeeze wrench components, paper fig. 6: force x, y (N) and moment (N m) in the plane; the
    six components f_x, f_y, f_z (N), m_x, m_y, m_z (N m) in space.

    Two arms: ``λ_S = ½(h_o1 − h_o2)``, which equals arm 1's ``h_oS`` (arm 2's is its
    negative). More arms: each arm's ``h_oS,i``.
    """
    a = _arrays(traj, ("t", "h_oS"), "squeeze_force")
    n = _object_dof(traj)
    series = _squeeze_series(a["h_oS"], "squeeze_force", n)
    with _style():
        fig, axes = _component_figure(n)
        for k, ax in enumerate(axes):
            ax.axhline(0.0, color="0.5", lw=0.8)
            for i, (label, s) in enumerate(series):
                ax.plot(a["t"], s[:, k], color=f"C{i % 10}", label=label)
            ax.set_ylabel(_labels(n, _WRENCH_LABELS, _WRENCH_LABELS_6)[k])
            ax.set_title(_labels(n, _WRENCH_NAMES, _WRENCH_NAMES_6)[k], loc="left")
        _mark_events(axes, events)
        _shared_legend(fig, axes[0])
        _finish_grid(axes, a["t"])
        fig.suptitle(f"{title}: squeeze force")
        return _save(fig, path)


def self_motion_figure(traj: Mapping, path: Path, *, title: str, model: Mapping | None = None, events=()) -> Path:
    """A redundant system's self-motion, one row per arm: the posture error ``q − q_ref`` (deg, left) and each
    joint's velocity in the null space of the arm's tip Jacobian (rad/s, right)."""
    a = _arrays(traj, ("t", "posture_error", "dq_null"), "self_motion")
    arms = _arm_joints(a["posture_error"].shape[1], _n_arms(traj), model)
    with _style():
        fig = _canvas((11.0, 2.8 * len(arms) + 0.6))
        axes = fig.subplots(len(arms), 2, sharex=True, squeeze=False)
        for i, (row, (sl, passive)) in enumerate(zip(axes, arms)):
            for j, col in enumerate(range(sl.start, sl.stop)):
                tag = " (passive)" if passive[j] else ""
                row[0].plot(a["t"], np.degrees(a["posture_error"][:, col]), color=f"C{j % 10}",
                            label=rf"$q_{{{j + 1}}}${tag}")
                row[1].plot(a["t"], a["dq_null"][:, col], color=f"C{j % 10}")
            row[0].set_ylabel("posture error (deg)")
            row[1].set_ylabel("null-space q̇ (rad/s)")
            row[0].set_title(f"arm {i + 1}: q − q_ref", loc="left")
            row[1].set_title(f"arm {i + 1}: (I − J⁺J) q̇", loc="left")
            row[0].legend(loc="upper left", fontsize="small", ncol=2)
        _mark_events(list(axes.ravel()), events)
        for column in axes.T:
            _finish_time_axis(list(column), a["t"])
        fig.suptitle(f"{title}: self-motion (posture error and the joint velocity in the null space)")
        return _save(fig, path)


def write_run_figures(traj: Mapping, out_dir: Path, *, title: str, model: Mapping | None = None,
                      events=()) -> list[Path]:
    """Write the four figures of one run (:data:`FIGURE_NAMES`) into ``out_dir``, and a redundant system's
    :data:`SELF_MOTION_FIGURE` where the run has its self-motion arrays.

    ``model`` (model.json's dict) splits the joints per arm and marks passive joints
    in ``joint_torques.png``; without it each arm is assumed to have n_q / m joints.
    ``events``: ``(t, "fault …" | "switch …")`` pairs marked on every time axis (SPEC §7).
    """
    out_dir = Path(out_dir)
    # check every input before the first file is written
    _arrays(traj, ("t", "x_o", "x_o_des"), "write_run_figures")
    _torque_inputs(traj, model, "write_run_figures")
    _squeeze_series(_arrays(traj, ("t", "h_oS"), "write_run_figures")["h_oS"], "write_run_figures",
                    _object_dof(traj))
    return [
        object_pose_figure(traj, out_dir / FIGURE_NAMES[0], title=title, events=events),
        tracking_error_figure(traj, out_dir / FIGURE_NAMES[1], title=title, events=events),
        joint_torques_figure(traj, out_dir / FIGURE_NAMES[2], title=title, model=model, events=events),
        squeeze_force_figure(traj, out_dir / FIGURE_NAMES[3], title=title, events=events),
    ] + ([self_motion_figure(traj, out_dir / SELF_MOTION_FIGURE, title=title, model=model, events=events)]
         if "posture_error" in traj else [])


# --------------------------------------------------------------------------- several runs


def squeeze_comparison_figure(with_control: Mapping, without_control: Mapping, path: Path, *, title: str) -> Path:
    """Paper fig. 6: squeeze components with squeeze control (solid) and without (dashed)."""
    a_on = _arrays(with_control, ("t", "h_oS"), "squeeze_comparison (with control)")
    a_off = _arrays(without_control, ("t", "h_oS"), "squeeze_comparison (without control)")
    on = _squeeze_series(a_on["h_oS"], "squeeze_comparison (with control)")
    off = _squeeze_series(a_off["h_oS"], "squeeze_comparison (without control)")
    if len(on) != len(off):
        raise ValueError(
            f"squeeze_comparison: the runs hold different numbers of arms "
            f"({a_on['h_oS'].shape[1] // 3} and {a_off['h_oS'].shape[1] // 3})"
        )
    with _style():
        fig, axes = _new_figure((7.0, 7.0), 3)
        for k, ax in enumerate(axes):
            ax.axhline(0.0, color="0.5", lw=0.8)
            for i, ((label, s_on), (_, s_off)) in enumerate(zip(on, off)):
                c = f"C{i % 10}"
                ax.plot(a_on["t"], s_on[:, k], color=c, label=f"{label}, with squeeze control")
                ax.plot(a_off["t"], s_off[:, k], color=c, ls="--", lw=1.1, label=f"{label}, without squeeze control")
            ax.set_ylabel(_WRENCH_LABELS[k])
            ax.set_title(_WRENCH_NAMES[k], loc="left")
        _shared_legend(fig, axes[0])
        t_all = np.concatenate([a_on["t"], a_off["t"]])
        axes[-1].set_xlabel("t (s)")
        if t_all.max() > t_all.min():
            axes[-1].set_xlim(t_all.min(), t_all.max())
        fig.suptitle(f"{title}: squeeze force")
        return _save(fig, path)


def comparison_figure(
    runs: Mapping[str, Mapping], path: Path, *, quantity: str = "tracking_error", title: str | None = None
) -> Path:
    """Overlay several runs (legend = run name), three stacked panels.

    ``quantity``: ``"tracking_error"`` (x, y errors in mm, φ error in deg),
    ``"object_pose"`` (x, y in m, φ in deg, with the first run's desired pose dashed)
    or ``"squeeze_force"`` (arm 1's ``h_oS``: force x, y in N, moment in N m).
    """
    if quantity not in COMPARISON_QUANTITIES:
        raise ValueError(f"comparison_figure: quantity must be one of {COMPARISON_QUANTITIES}, got {quantity!r}")
    if not runs:
        raise ValueError("comparison_figure: no runs given")
    names = {"tracking_error": ("t", "x_o", "x_o_des"), "object_pose": ("t", "x_o", "x_o_des"),
             "squeeze_force": ("t", "h_oS")}[quantity]
    data = {name: _arrays(run, names, f"comparison_figure, run {name!r}") for name, run in runs.items()}
    labels = {"tracking_error": _ERROR_LABELS, "object_pose": _POSE_LABELS, "squeeze_force": _WRENCH_LABELS}[quantity]
    heading = {"tracking_error": "tracking error", "object_pose": "object pose",
               "squeeze_force": "squeeze force (arm 1)"}[quantity]

    def series(a: dict[str, np.ndarray]) -> np.ndarray:
        if quantity == "tracking_error":
            return _tracking_error(a)
        if quantity == "object_pose":
            return _pose_display(a["x_o"])
        return _squeeze_series(a["h_oS"], "comparison_figure")[0][1]

    with _style():
        fig, axes = _new_figure((7.5, 7.0), 3)
        if quantity == "object_pose":
            first = next(iter(data.values()))
            xd = _pose_display(first["x_o_des"])
            for k, ax in enumerate(axes):
                ax.plot(first["t"], xd[:, k], "k--", lw=1.1, label="desired")
        else:
            for ax in axes:
                ax.axhline(0.0, color="0.5", lw=0.8)
        for i, (name, a) in enumerate(data.items()):
            s = series(a)
            for k, ax in enumerate(axes):
                ax.plot(a["t"], s[:, k], color=f"C{i % 10}", label=name)
        for k, ax in enumerate(axes):
            ax.set_ylabel(labels[k])
        _shared_legend(fig, axes[0])
        t_all = np.concatenate([a["t"] for a in data.values()])
        axes[-1].set_xlabel("t (s)")
        if t_all.max() > t_all.min():
            axes[-1].set_xlim(t_all.min(), t_all.max())
        fig.suptitle(f"{title}: {heading}" if title else f"comparison: {heading}")
        return _save(fig, path)


# --------------------------------------------------------------------------- many figures at once


def _quiet_worker() -> None:
    """Worker processes leave Ctrl-C to the parent, which stops the pool and cleans up."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _render(job) -> Any:
    function, args, kwargs = job
    return function(*args, **kwargs)


class Rendering:
    """Figure jobs started by :func:`start_render`: :meth:`results` waits for them (in job order, each job's
    result or the exception it raised); :meth:`cancel` drops the jobs not started and waits for the others."""

    def __init__(self, jobs: Sequence[tuple[Callable, tuple, dict]], workers: int):
        self._jobs, self._pool, self._futures = list(jobs), None, []
        if workers <= 1:
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_quiet_worker)
        try:
            self._futures = [self._pool.submit(_render, job) for job in self._jobs]
        except BaseException:
            self.cancel()
            raise

    def results(self) -> list[Any]:
        out = []
        if self._pool is None:  # one worker: in this process, now
            for job in self._jobs:
                try:
                    out.append(_render(job))
                except Exception as err:  # noqa: BLE001  (returned to the caller, who decides)
                    out.append(err)
            return out
        try:
            for future in self._futures:
                try:
                    out.append(future.result())
                except Exception as err:  # noqa: BLE001
                    out.append(err)
        except BaseException:  # Ctrl-C, SIGTERM: drop the jobs not started, let the running ones finish, unwind
            self.cancel()
            raise
        self._pool.shutdown(wait=True)
        return out

    def cancel(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def start_render(jobs: Sequence[tuple[Callable, tuple, dict]], *, workers: int | None = None) -> Rendering:
    """Start figure jobs ``(function, args, kwargs)`` (module-level functions such as :func:`write_run_figures`)
    on ``workers`` processes (default: one per core, at most one per job; 1: in this process, when the results
    are asked for) and return at once, so that the caller goes on while they draw.

    A figure depends only on its inputs, so the files are the same bytes whichever process draws them; the
    workers start from a clean interpreter (``forkserver``/``spawn``, never a fork of this process's threads).
    """
    jobs = list(jobs)
    workers = min(len(jobs), os.cpu_count() or 1) if workers is None else min(workers, len(jobs))
    return Rendering(jobs, workers)


def render_all(jobs: Sequence[tuple[Callable, tuple, dict]], *, workers: int | None = None) -> list[Any]:
    """:func:`start_render`, then wait: in job order, each job's result or the exception it raised."""
    return start_render(jobs, workers=workers).results()

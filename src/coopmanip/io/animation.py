"""Animated GIF of a run: the arms carrying the object along the desired path.

Geometry comes from the model (model.json, SPEC §4; the plant's part is drawn,
since ``q`` and ``x_o`` are the plant's) by forward kinematics:

* arm joints and tip: absolute link angles ``φ_k = θ_base + Σ_{j≤k} q_j`` and
  ``p_k = p_base + Σ_{j≤k} l_j (cos φ_j, sin φ_j)``;
* grasp points: ``p_o + R(φ_o) r_i`` (eq. 1's constraint ``grasp_i(x_o) = tip_i(q_i)``),

so with a consistent trajectory every arm's tip lies on its grasp point. Links are
thick lines, active joints filled dots, passive joints hollow circles, the object a
thick bar (two arms) or polygon (more) through its grasp points.

A spatial run (arms from URDF, SPEC §5) is drawn in 3-D (:func:`spatial_frame_geometry`):
each arm as the polyline through its base, its joint origins and its tip frame, by
Pinocchio's forward kinematics of the URDF text in model.json (placed at the arm's
``base``); the object as the uniform box with its mass and inertia (edges
``a² = 6(I_yy + I_zz − I_xx)/m`` and so on, along the principal axes: the bundled box
itself) at ``x_o``, and its grasp points ``p_o + R(φ_o) r_i``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import matplotlib as mpl
import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from coopmanip.files import atomic_file
from coopmanip.io.figures import _model_part

__all__ = ["FrameGeometry", "link_points", "grasp_points", "frame_geometry", "frame_indices", "write_animation",
           "SpatialFrame", "ArmChain", "equivalent_box", "box_corners", "spatial_frame_geometry"]

#: Frame size and resolution: 5 × 4 in at 80 dpi (400 × 320 px).
FIGSIZE = (5.0, 4.0)
DPI = 80

_RC = {"font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "legend.fontsize": 7,
       "xtick.labelsize": 7, "ytick.labelsize": 7, "axes.grid": True, "grid.alpha": 0.3}


@dataclass(frozen=True)
class FrameGeometry:
    """What one frame draws, in world coordinates (m)."""

    arms: tuple[np.ndarray, ...]  # per arm, (n + 1, 2): joint 1 (the base) … joint n, then the tip
    grasps: np.ndarray  # (m, 2): grasp points of the object at x_o
    com: np.ndarray  # (2,): the object's COM


def link_points(arm: Mapping, q) -> np.ndarray:
    """Joint positions and tip of one arm, shape (n + 1, 2), by forward kinematics.

    ``arm`` is a model.json arm (``base = [x, y, θ]``, ``lengths``). Row 0 is the
    base (joint 1), row k the end of link k, the last row the tip.

    >>> link_points({"base": [0.1, 0.2, np.pi / 2], "lengths": [0.3, 0.2]}, [-np.pi / 2, np.pi / 2]).round(6)
    array([[0.1, 0.2],
           [0.4, 0.2],
           [0.4, 0.4]])
    """
    base = np.asarray(arm["base"], dtype=float)
    lengths = np.asarray(arm["lengths"], dtype=float)
    q = np.asarray(q, dtype=float)
    if base.shape != (3,):
        raise ValueError(f"arm base: expected [x, y, theta], got {arm['base']}")
    if q.shape != lengths.shape:
        raise ValueError(f"link_points: {lengths.size} links but {q.size} joint angles")
    phi = base[2] + np.cumsum(q)
    steps = lengths[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
    return np.vstack([base[:2], base[:2] + np.cumsum(steps, axis=0)])


def grasp_points(obj: Mapping, x_o) -> np.ndarray:
    """World positions of the object's grasp points, shape (m, 2): ``p_o + R(φ_o) r_i``.

    >>> grasp_points({"grasps": [[0.1, 0.0, 0.0]]}, [1.0, 2.0, np.pi / 2]).round(6)
    array([[1. , 2.1]])
    """
    x_o = np.asarray(x_o, dtype=float)
    r = np.asarray(obj["grasps"], dtype=float).reshape(-1, 3)[:, :2]
    c, s = np.cos(x_o[2]), np.sin(x_o[2])
    return x_o[:2] + r @ np.array([[c, s], [-s, c]])


def frame_geometry(model: Mapping, x_o, q) -> FrameGeometry:
    """Everything one frame draws at object pose ``x_o`` and stacked joints ``q``."""
    M = _model_part(model)
    arms = M["arms"]
    sizes = [len(a["lengths"]) for a in arms]
    q = np.asarray(q, dtype=float)
    if q.shape != (sum(sizes),):
        raise ValueError(f"frame_geometry: the model's arms have {sum(sizes)} joints, q has shape {q.shape}")
    if len(M["object"]["grasps"]) != len(arms):
        raise ValueError(f"model: {len(M['object']['grasps'])} grasps for {len(arms)} arms; expected one per arm")
    starts = np.concatenate([[0], np.cumsum(sizes)])
    pts = tuple(link_points(a, q[starts[i] : starts[i + 1]]) for i, a in enumerate(arms))
    x_o = np.asarray(x_o, dtype=float)
    return FrameGeometry(arms=pts, grasps=grasp_points(M["object"], x_o), com=x_o[:2].copy())


def frame_indices(t, *, fps: float, duration_s: float | None = None, max_frames: int = 100) -> tuple[np.ndarray, float]:
    """Samples to draw and the GIF's frame rate.

    The GIF lasts ``duration_s`` (default: the run's span ``t[-1] − t[0]``, real
    time) with ``round(fps · duration)`` frames, at most ``max_frames`` and at most
    one per sample; frames are evenly spaced in ``t`` (nearest sample) and the rate
    is lowered where the cap applies, so the duration holds. Returns
    ``(indices, fps_used)``.
    """
    t = np.asarray(t, dtype=float)
    if not fps > 0:
        raise ValueError(f"fps: must be > 0, got {fps}")
    if max_frames < 1:
        raise ValueError(f"max_frames: must be ≥ 1, got {max_frames}")
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    duration = span if duration_s is None else float(duration_s)
    if duration_s is not None and not duration > 0:
        raise ValueError(f"duration_s: must be > 0, got {duration_s}")
    if t.size < 2 or span <= 0 or duration <= 0:
        return np.zeros(1, dtype=int), float(fps)
    n = int(min(max(round(fps * duration), 2), max_frames, t.size))
    times = np.linspace(t[0], t[-1], n)
    right = np.clip(np.searchsorted(t, times), 1, t.size - 1)
    left = right - 1
    idx = np.where(times - t[left] <= t[right] - times, left, right)
    return idx, n / duration


def write_animation(
    traj: Mapping,
    model: Mapping,
    path: Path,
    *,
    fps: float = 20,
    duration_s: float | None = None,
    max_frames: int = 100,
    title: str | None = None,
) -> Path:
    """Write a GIF of the arms carrying the object (see the module docstring).

    Needs ``t, x_o, q`` from the trajectory (``x_o_des`` too, for the desired path).
    Frames as :func:`frame_indices`; written atomically; returns ``path``.
    """
    path = Path(path)
    arrays = {}
    for name in ("t", "x_o", "q", "x_o_des"):
        try:
            arrays[name] = np.asarray(traj[name], dtype=float)
        except KeyError:
            if name != "x_o_des":
                raise ValueError(f"write_animation: trajectory lacks {name} (SPEC §4 arrays)") from None
    t, x_o, q = arrays["t"], arrays["x_o"], arrays["q"]
    M = _model_part(model)
    if M["arms"] and "urdf" in M["arms"][0]:
        return _write_animation_3d(arrays, M, path, fps=fps, duration_s=duration_s, max_frames=max_frames, title=title)
    if t.ndim != 1 or t.size == 0 or x_o.shape != (t.size, 3) or q.ndim != 2 or q.shape[0] != t.size:
        raise ValueError(f"write_animation: expected t (N,), x_o (N, 3), q (N, n_q); got {t.shape}, {x_o.shape}, "
                         f"{q.shape}")
    idx, fps_used = frame_indices(t, fps=fps, duration_s=duration_s, max_frames=max_frames)
    frames = [frame_geometry(M, x_o[k], q[k]) for k in idx]
    passive = [np.asarray(a.get("passive", ()) or [False] * len(a["lengths"]), dtype=bool) for a in M["arms"]]
    for i, (p, a) in enumerate(zip(passive, M["arms"])):
        if p.shape != (len(a["lengths"]),):
            raise ValueError(f"model: arm {i + 1} has {len(a['lengths'])} links but {p.size} passive flags")
    x_des = arrays.get("x_o_des")

    with mpl.rc_context(_RC):
        fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        _set_limits(ax, frames, x_des)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        if title:
            ax.set_title(title)

        handles = []
        if x_des is not None:
            handles += ax.plot(x_des[:, 0], x_des[:, 1], color="0.35", lw=0.8, label="desired path", zorder=1)
        trail, = ax.plot([], [], color="C3", lw=1.0, label="object COM", zorder=5)
        com, = ax.plot([], [], "+", color="C3", ms=7, mew=1.5, zorder=5)
        handles.append(trail)
        bases = np.array([a["base"][:2] for a in M["arms"]], dtype=float)
        ax.plot(bases[:, 0], bases[:, 1], "s", color="0.4", ms=8, zorder=1)
        links, active_dots, passive_dots = [], [], []
        for i in range(len(M["arms"])):
            line, = ax.plot([], [], "-", lw=5, color=f"C{i % 10}", alpha=0.85, solid_capstyle="round",
                            label=f"arm {i + 1}", zorder=2)
            links.append(line)
            active_dots.append(ax.plot([], [], "o", color="k", ms=4, zorder=4)[0])
            passive_dots.append(ax.plot([], [], "o", mfc="white", mec="k", mew=1.5, ms=7, zorder=4)[0])
        handles += links
        bar, = ax.plot([], [], "-", color="k", lw=6, solid_capstyle="butt", label="object", zorder=3)
        handles.append(bar)
        if any(p.any() for p in passive):
            handles.append(Line2D([], [], ls="none", marker="o", mfc="white", mec="k", mew=1.5, ms=7,
                                  label="passive joint"))
        fig.legend(handles=handles, loc="outside lower center", ncol=3, framealpha=0.8)
        stamp = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", ha="left", fontsize=8,
                        bbox={"boxstyle": "round", "fc": "white", "ec": "0.7", "alpha": 0.85})
        fig.canvas.draw()  # lay out once, then keep that layout for every frame
        fig.set_layout_engine("none")

        def draw(k: int, geo: FrameGeometry) -> None:
            for i, pts in enumerate(geo.arms):
                links[i].set_data(pts[:, 0], pts[:, 1])
                joints = pts[:-1]
                active_dots[i].set_data(joints[~passive[i], 0], joints[~passive[i], 1])
                passive_dots[i].set_data(joints[passive[i], 0], joints[passive[i], 1])
            g = geo.grasps if len(geo.grasps) <= 2 else np.vstack([geo.grasps, geo.grasps[:1]])
            bar.set_data(g[:, 0], g[:, 1])
            trail.set_data(x_o[: k + 1, 0], x_o[: k + 1, 1])
            com.set_data([geo.com[0]], [geo.com[1]])
            stamp.set_text(f"t = {t[k]:.2f} s")

        writer = PillowWriter(fps=fps_used)
        with atomic_file(path) as tmp:
            with writer.saving(fig, tmp, dpi=DPI):
                for k, geo in zip(idx, frames):
                    draw(int(k), geo)
                    writer.grab_frame()
    return path


def _set_limits(ax, frames: list[FrameGeometry], x_des: np.ndarray | None) -> None:
    """Fixed, equal-aspect limits that hold every drawn point of every frame."""
    pts = [p for f in frames for p in (*f.arms, f.grasps, f.com[None])]
    if x_des is not None:
        pts.append(x_des[:, :2])
    allpts = np.vstack(pts)
    allpts = allpts[np.isfinite(allpts).all(axis=1)]
    if allpts.size == 0:
        raise ValueError("write_animation: no finite point to draw (q or x_o are all NaN)")
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-3) * 1.1
    half[1] *= 1.1  # headroom for the time stamp
    ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
    ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
    ax.set_aspect("equal", adjustable="box")


# --------------------------------------------------------------------------- spatial (3-D)


@dataclass(frozen=True)
class SpatialFrame:
    """What one 3-D frame draws, in world coordinates (m)."""

    arms: tuple[np.ndarray, ...]  # per arm, (n + 2, 3): base, joint 1 … joint n origins, tip frame
    box: np.ndarray  # (8, 3): the object's box corners (:func:`box_corners`)
    grasps: np.ndarray  # (m, 3)
    com: np.ndarray  # (3,)


class ArmChain:
    """Forward kinematics of one model.json arm from URDF, by Pinocchio (the URDF text, the base
    placement, the named joints, the locked joints' values and the tip frame; nothing from coopmanip's
    arm model)."""

    def __init__(self, arm: Mapping):
        import pinocchio as pin

        self._pin = pin
        self.model = pin.buildModelFromXML(arm["urdf"])
        self.data = self.model.createData()
        self.joint_ids = [self.model.getJointId(name) for name in arm["joints"]]
        self.neutral = pin.neutral(self.model)  # the locked joints at their values (rad or m), the others at zero
        locked = arm.get("locked") or {}
        if not isinstance(locked, Mapping):
            raise ValueError(f"model: locked joints must be a table of joint name: value (rad or m), got {locked!r}")
        for name, value in locked.items():
            if not self.model.existJointName(name):
                raise ValueError(f"model: locked joint {name!r} is not in the arm's URDF")
            if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
                raise ValueError(f"model: locked joint {name!r} has the value {value!r}, not a finite number")
            jm = self.model.joints[self.model.getJointId(name)]
            self.neutral[jm.idx_q: jm.idx_q + jm.nq] = (np.cos(value), np.sin(value)) if jm.nq == 2 else value
        if not self.model.existFrame(arm["tip_frame"]):
            raise ValueError(f"model: tip frame {arm['tip_frame']!r} is not in the arm's URDF")
        self.tip = self.model.getFrameId(arm["tip_frame"])
        b = np.asarray(arm["base"], dtype=float)
        if b.shape != (6,):
            raise ValueError(f"model: an arm from URDF has base [x, y, z, roll, pitch, yaw], got {arm['base']}")
        from coopmanip.model.objects import rotation_rpy

        self.R_base, self.p_base = rotation_rpy(b[3:]), b[:3]

    @property
    def n(self) -> int:
        return len(self.joint_ids)

    def points(self, q) -> np.ndarray:
        """Base, joint origins and tip in the world, (n + 2, 3)."""
        pin = self._pin
        full = self.neutral.copy()
        for jid, value in zip(self.joint_ids, np.asarray(q, dtype=float)):
            full[self.model.idx_qs[jid]] = value
        pin.forwardKinematics(self.model, self.data, full)
        pin.updateFramePlacements(self.model, self.data)
        local = [np.zeros(3)] + [self.data.oMi[j].translation for j in self.joint_ids]
        local.append(self.data.oMf[self.tip].translation)
        return self.p_base + np.array(local) @ self.R_base.T


def equivalent_box(mass: float, inertia) -> tuple[np.ndarray, np.ndarray]:
    """Edges (a, b, c) of the uniform box with this mass and inertia about its COM, and its axes
    (the principal axes, columns of a rotation in the object frame).

    ``I = m/12 · diag(b² + c², a² + c², a² + b²)`` inverted: ``a² = 6(I_2 + I_3 − I_1)/m`` (cyclic).

    >>> edges, _ = equivalent_box(1.5, np.diag([0.0078125, 0.0078125, 0.01]))
    >>> edges.round(6).tolist()
    [0.2, 0.2, 0.15]
    """
    values, axes = np.linalg.eigh(np.asarray(inertia, dtype=float))
    i1, i2, i3 = values
    sq = 6.0 / mass * np.array([i2 + i3 - i1, i1 + i3 - i2, i1 + i2 - i3])
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return np.sqrt(np.clip(sq, 0.0, None)), axes


def box_corners(x_o, edges, axes) -> np.ndarray:
    """World corners (8, 3) of a box with ``edges`` along ``axes`` (object frame) at the pose ``x_o``."""
    from coopmanip.model.objects import rotation_rpy

    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    local = (signs * np.asarray(edges) / 2) @ np.asarray(axes).T
    x_o = np.asarray(x_o, dtype=float)
    return x_o[:3] + local @ rotation_rpy(x_o[3:6]).T


#: The 12 edges of :func:`box_corners`' corners (index pairs differing in one sign).
_BOX_EDGES = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]


def spatial_frame_geometry(model: Mapping, chains: list[ArmChain], x_o, q) -> SpatialFrame:
    """Everything one 3-D frame draws at object pose ``x_o`` (6) and stacked joints ``q``."""
    from coopmanip.model.objects import rotation_rpy

    M = _model_part(model)
    q = np.asarray(q, dtype=float)
    starts = np.concatenate([[0], np.cumsum([c.n for c in chains])])
    if q.shape != (starts[-1],):
        raise ValueError(f"spatial_frame_geometry: the model's arms have {starts[-1]} joints, q has shape {q.shape}")
    arms = tuple(c.points(q[starts[i]: starts[i + 1]]) for i, c in enumerate(chains))
    obj = M["object"]
    edges, axes = equivalent_box(float(obj["mass"]), obj["inertia"])
    x_o = np.asarray(x_o, dtype=float)
    r = np.asarray(obj["grasps"], dtype=float).reshape(-1, 6)[:, :3]
    grasps = x_o[:3] + r @ rotation_rpy(x_o[3:6]).T
    return SpatialFrame(arms, box_corners(x_o, edges, axes), grasps, x_o[:3].copy())


def _write_animation_3d(arrays: Mapping, M: Mapping, path: Path, *, fps: float, duration_s: float | None,
                        max_frames: int, title: str | None) -> Path:
    """The 3-D GIF of a spatial run (module docstring)."""
    t, x_o, q = arrays["t"], arrays["x_o"], arrays["q"]
    if t.ndim != 1 or t.size == 0 or x_o.shape != (t.size, 6) or q.ndim != 2 or q.shape[0] != t.size:
        raise ValueError(f"write_animation: expected t (N,), x_o (N, 6), q (N, n_q) for a spatial run; got "
                         f"{t.shape}, {x_o.shape}, {q.shape}")
    if len(M["object"]["grasps"]) != len(M["arms"]):
        raise ValueError(f"model: {len(M['object']['grasps'])} grasps for {len(M['arms'])} arms; expected one per arm")
    chains = [ArmChain(a) for a in M["arms"]]
    idx, fps_used = frame_indices(t, fps=fps, duration_s=duration_s, max_frames=max_frames)
    frames = [spatial_frame_geometry(M, chains, x_o[k], q[k]) for k in idx]
    passive = [np.asarray(a.get("passive") or [False] * c.n, dtype=bool) for a, c in zip(M["arms"], chains)]
    x_des = arrays.get("x_o_des")

    with mpl.rc_context(_RC):
        fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(projection="3d")
        pts = np.vstack([p for f in frames for p in (*f.arms, f.box)] + ([x_des[:, :3]] if x_des is not None else []))
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3) * 1.05
        for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            set_lim(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.view_init(elev=20, azim=-60)
        if title:
            ax.set_title(title)
        handles = []
        if x_des is not None:
            handles += ax.plot(x_des[:, 0], x_des[:, 1], x_des[:, 2], color="0.35", lw=0.8, label="desired path")
        trail, = ax.plot([], [], [], color="C3", lw=1.0, label="object COM")
        handles.append(trail)
        links, active_dots, passive_dots = [], [], []
        for i in range(len(chains)):
            line, = ax.plot([], [], [], "-", lw=3, color=f"C{i % 10}", alpha=0.9, label=f"arm {i + 1}")
            links.append(line)
            active_dots.append(ax.plot([], [], [], "o", color="k", ms=2.5)[0])
            passive_dots.append(ax.plot([], [], [], "o", mfc="white", mec="k", mew=1.2, ms=5)[0])
        handles += links
        box_lines = [ax.plot([], [], [], "-", color="k", lw=1.2)[0] for _ in _BOX_EDGES]
        handles.append(Line2D([], [], color="k", lw=1.2, label="object"))
        grasp_dots, = ax.plot([], [], [], "D", color="k", ms=3)
        if any(p.any() for p in passive):
            handles.append(Line2D([], [], ls="none", marker="o", mfc="white", mec="k", mew=1.2, ms=5,
                                  label="passive joint"))
        fig.legend(handles=handles, loc="outside lower center", ncol=3, framealpha=0.8)
        stamp = ax.text2D(0.02, 0.95, "", transform=ax.transAxes, fontsize=8)
        fig.canvas.draw()
        fig.set_layout_engine("none")

        def draw(k: int, geo: SpatialFrame) -> None:
            for i, pts in enumerate(geo.arms):
                links[i].set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
                joints = pts[1:-1]
                for dots, sel in ((active_dots[i], ~passive[i]), (passive_dots[i], passive[i])):
                    dots.set_data_3d(joints[sel, 0], joints[sel, 1], joints[sel, 2])
            for line, (a, b) in zip(box_lines, _BOX_EDGES):
                seg = geo.box[[a, b]]
                line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
            grasp_dots.set_data_3d(geo.grasps[:, 0], geo.grasps[:, 1], geo.grasps[:, 2])
            trail.set_data_3d(x_o[: k + 1, 0], x_o[: k + 1, 1], x_o[: k + 1, 2])
            stamp.set_text(f"t = {t[k]:.2f} s")

        writer = PillowWriter(fps=fps_used)
        with atomic_file(path) as tmp:
            with writer.saving(fig, tmp, dpi=DPI):
                for k, geo in zip(idx, frames):
                    draw(int(k), geo)
                    writer.grab_frame()
    return path

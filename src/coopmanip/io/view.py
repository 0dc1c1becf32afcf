"""A run in the browser: one self-contained HTML page with a 3-D scene, a time slider and play/pause.

:func:`write_view` reads nothing but a run directory (SPEC §4, §5, read and checked by
:func:`coopmanip.io.results.load_run`) and writes one HTML file that fetches nothing when viewed:
three.js (the ``three`` package, :data:`THREE_VERSION`, MIT, its licence header kept) and its orbit
controls are inlined, the scene's data is one JSON block, meshes are inlined in it.

Everything is computed here, in Python, once per drawn frame; the page only places what it is given:

* **arms** by forward kinematics of model.json's plant (``q`` and ``x_o`` are the plant's): planar arms
  by the analytic formulas (:func:`coopmanip.io.animation.link_points`), arms from URDF by Pinocchio
  (:class:`coopmanip.io.animation.ArmChain`). Each arm is drawn as cylinders through its joint origins
  (base → joint 1 → … → tip) with a sphere at each joint (passive joints white), and, for an arm from
  URDF whose ``<visual>`` geometry Pinocchio can load (meshes in any format it reads, boxes, cylinders,
  spheres; mesh names resolved by :func:`mesh_dirs`), by that geometry instead, placed by Pinocchio's
  geometry placements;
* **the object**: the planar bar through the grasp points (its extent in the object frame), or the
  spatial uniform box with the object's mass and inertia
  (:func:`coopmanip.io.animation.equivalent_box`), at ``x_o``;
* **the desired path** (``x_o_des``) and the path the object's COM took (``x_o``), as lines;
* **the end-effector forces** as arrows at the grasp points, split into the squeeze part (``h_oS`` of
  trajectory.npz, paper §2.1) and the motion part, the rest (:func:`grasp_force_parts`).

Frames are the samples :func:`coopmanip.io.animation.frame_indices` picks: :data:`DEFAULT_FPS` per
simulated second, at most :data:`DEFAULT_MAX_FRAMES` (a longer run gets a lower rate); the page plays
them in real time.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from coopmanip.files import Busy, add_to_record, claimed, write_bytes_atomic
from coopmanip.io.results import MODEL_FILE, ResultsError, SavedRun

__all__ = ["VIEW_FILE", "THREE_VERSION", "DEFAULT_FPS", "DEFAULT_MAX_FRAMES", "ViewWritten", "grasp_force_parts",
           "mesh_dirs", "view_scene", "view_html", "write_view"]

#: The page ``coopmanip view RUN`` writes by default, inside RUN.
VIEW_FILE = "view.html"
#: The bundled three.js (``view_assets/``).
THREE_VERSION = "0.170.0"
#: Frames per simulated second, and the most frames a page holds (:func:`view_scene`).
DEFAULT_FPS = 30.0
DEFAULT_MAX_FRAMES = 600
#: Most triangles of URDF visual meshes per page: beyond it the arms are drawn as cylinders (page size).
MAX_MESH_TRIANGLES = 300_000

_ASSETS = Path(__file__).with_name("view_assets")
_DECIMALS = 5  # coordinates rounded to 10 µm (metres) in the page: far below a pixel


@dataclass(frozen=True)
class ViewWritten:
    """Where the page went, what it holds and what was drawn differently than asked (``notes``)."""

    path: Path
    frames: int
    fps: float
    size_bytes: int
    notes: tuple[str, ...] = ()


# --------------------------------------------------------------------------- forces


def grasp_force_parts(h, h_oS) -> tuple[np.ndarray, np.ndarray]:
    """The squeeze and motion parts of each end-effector force, ``(f_S, f_M)``, each (N, m, k), k = 2
    planar or 3 spatial, world axes.

    ``h`` (N, m, n) are the end-effector wrenches at the grasp points, ``h_oS`` (N, n m) the squeeze part
    of ``h_o = J_oqᵀ h`` (paper §2.1, :func:`coopmanip.forces.split_wrench`). Moving a wrench to the COM
    changes its moment only (``h_o,i = [f_i; m_i + r_i × f_i]``), so ``h_o,i``'s force is ``f_i``: the
    squeeze force of arm i is ``h_oS,i``'s force part and its motion force is the rest, ``f_i − f_S,i``
    (the same for every arm: ``h_oM`` is the mean of the wrenches).

    >>> f_S, f_M = grasp_force_parts(np.array([[[3.0, 1.0, 0.0], [-1.0, 1.0, 0.0]]]),
    ...                              np.array([[2.0, 0.0, 0.1, -2.0, 0.0, -0.1]]))
    >>> f_S.tolist(), f_M.tolist()
    ([[[2.0, 0.0], [-2.0, 0.0]]], [[[1.0, 1.0], [1.0, 1.0]]])
    """
    h = np.asarray(h, dtype=float)
    N, m, n = h.shape
    k = 2 if n == 3 else 3
    f_S = np.asarray(h_oS, dtype=float).reshape(N, m, n)[:, :, :k]
    return f_S, h[:, :, :k] - f_S


# --------------------------------------------------------------------------- model checks


class _ModelError(ValueError):
    """A field of model.json that does not fit the trajectory; :func:`view_scene` names the file."""


def _bad_model(field: str, want: str, got: Any = None) -> _ModelError:
    shown = "" if got is None else f", got {json.dumps(got, default=str)[:60]}"
    return _ModelError(f"{field} must be {want}{shown}; the file was edited or damaged, run the scenario again")


def _numbers(value, shape: tuple[int, ...] | None, field: str, want: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _bad_model(field, want, value) from None
    if (shape is not None and a.shape != shape) or not np.all(np.isfinite(a)):
        raise _bad_model(field, want, value)
    return a


def _plant_model(model: Mapping, n: int, n_q: int, m: int) -> dict:
    """model.json's plant part, checked for what the page draws (the field named when it is not so)."""
    M = model.get("plant", model) if isinstance(model, Mapping) else None
    if not isinstance(M, Mapping):
        raise _bad_model("plant", "a table (model.json is {\"plant\": M, \"nominal\": M})")
    arms = M.get("arms")
    if not isinstance(arms, list) or len(arms) != m:
        raise _bad_model("plant.arms", f"a list of {m} arms (one per wrench in trajectory.npz)",
                         len(arms) if isinstance(arms, list) else arms)
    total = 0
    for i, arm in enumerate(arms):
        where = f"plant.arms[{i}]"
        if not isinstance(arm, Mapping):
            raise _bad_model(where, "a table")
        if n == 6:
            for key in ("urdf", "tip_frame"):
                if not isinstance(arm.get(key), str):
                    raise _bad_model(f"{where}.{key}", "a string (an arm from URDF, SPEC §5)")
            joints = arm.get("joints")
            if not (isinstance(joints, list) and joints and all(isinstance(j, str) for j in joints)):
                raise _bad_model(f"{where}.joints", "a list of joint names", joints)
            _numbers(arm.get("base"), (6,), f"{where}.base", "[x, y, z, roll, pitch, yaw]")
            count = len(joints)
        else:
            _numbers(arm.get("base"), (3,), f"{where}.base", "[x, y, theta]")
            lengths = arm.get("lengths")
            count = len(lengths) if isinstance(lengths, list) else 0
            if count == 0:
                raise _bad_model(f"{where}.lengths", "a list of link lengths", lengths)
            _numbers(lengths, (count,), f"{where}.lengths", "a list of link lengths")
        passive = arm.get("passive")
        if passive not in (None, []) and not (isinstance(passive, list) and len(passive) == count
                                              and all(isinstance(p, bool) for p in passive)):
            raise _bad_model(f"{where}.passive", f"{count} true/false flags", passive)
        total += count
    if total != n_q:
        raise _bad_model("plant.arms", f"arms with n_q = {n_q} joints in all (trajectory.npz's q)", total)
    obj = M.get("object")
    if not isinstance(obj, Mapping):
        raise _bad_model("plant.object", "a table")
    mass = obj.get("mass")
    if not (isinstance(mass, (int, float)) and not isinstance(mass, bool) and math.isfinite(mass) and mass > 0):
        raise _bad_model("plant.object.mass", "a number > 0", mass)
    if n == 6:
        _numbers(obj.get("inertia"), (3, 3), "plant.object.inertia", "a 3×3 matrix")
    _numbers(obj.get("grasps"), (m, n), "plant.object.grasps", f"{m} grasps of {n} numbers")
    return dict(M)


# --------------------------------------------------------------------------- geometry


def _rounded(a) -> list:
    return np.round(np.asarray(a, dtype=float), _DECIMALS).tolist()


def _quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` (three.js order) of rotation matrices (…, 3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, dtype=float).reshape(-1, 3, 3)).as_quat()


def _rot_z(phi: np.ndarray) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    R = np.zeros(phi.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def _b64(a: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
            "#17becf"]  # matplotlib's C0 … C9, as in the figures and the GIF


def _planar_arms(M: Mapping, x_o: np.ndarray, q: np.ndarray) -> tuple[list[dict], np.ndarray]:
    """Per arm its points (F, n + 1, 3) by :func:`coopmanip.io.animation.frame_geometry` (joint 1 … joint n,
    tip; z = 0), and the grasp points (F, m, 3)."""
    from coopmanip.io.animation import frame_geometry

    frames = [frame_geometry(M, x, qk) for x, qk in zip(x_o, q)]

    def flat(a: np.ndarray) -> np.ndarray:  # planar points in the z = 0 plane
        return np.concatenate([a, np.zeros(a.shape[:-1] + (1,))], axis=-1)

    out = []
    for i, arm in enumerate(M["arms"]):
        n = len(arm["lengths"])
        out.append({"points": flat(np.array([f.arms[i] for f in frames])), "joints": list(range(n)),
                    "passive": list(arm.get("passive") or [False] * n), "visuals": [], "visual_poses": None})
    return out, flat(np.array([f.grasps for f in frames]))


def mesh_dirs(run_dir: Path) -> list[str]:
    """Where a URDF's relative and ``package://NAME/…`` mesh names are looked up: the run's folder, then each
    ``ROS_PACKAGE_PATH`` folder (absolute names and ``file://`` are used as they are)."""
    ros = [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    return [str(Path(run_dir).absolute()), *ros]


def _visuals(chain, urdf: str, arm_index: int, notes: list[str], dirs: list[str]) -> tuple[Any, Any, list[dict]]:
    """Pinocchio's visual geometry of an arm from URDF: (geometry model, its data, the page's shapes), or
    (None, None, []) when the URDF has none or a mesh cannot be loaded (a note says which)."""
    import pinocchio as pin

    try:
        with _quiet_stderr():
            gm = pin.buildGeomFromUrdfString(chain.model, urdf, pin.GeometryType.VISUAL, package_dirs=dirs)
    except (ValueError, RuntimeError) as err:
        lines = [line for line in str(err).splitlines() if line.strip()]
        reason = next((line.removeprefix("message: ") for line in lines if line.startswith("message:")),
                      lines[-1] if lines else "cannot load")
        notes.append(f"arm {arm_index + 1}: its visual meshes cannot be loaded ({reason}); drawn as cylinders")
        return None, None, []
    shapes = []
    for obj in gm.geometryObjects:
        geo = obj.geometry
        colour = [round(float(c), 4) for c in np.asarray(obj.meshColor, dtype=float)[:4]]  # float32 in Pinocchio
        kind = type(geo).__name__
        if hasattr(geo, "tri_indices") and hasattr(geo, "vertices"):
            vertices = np.asarray(geo.vertices(), dtype=float).reshape(-1, 3)
            triangles = np.array([[t[0], t[1], t[2]] for t in (geo.tri_indices(i) for i in range(geo.num_tris))],
                                 dtype=np.uint32).reshape(-1, 3)
            shapes.append({"kind": "mesh", "positions": _b64(vertices, "<f4"), "indices": _b64(triangles, "<u4"),
                           "triangles": int(len(triangles)), "colour": colour})
        elif kind == "Box":
            shapes.append({"kind": "box", "size": _rounded(2 * np.asarray(geo.halfSide)), "colour": colour})
        elif kind in ("Cylinder", "Capsule"):
            shapes.append({"kind": kind.lower(), "radius": float(geo.radius), "length": 2 * float(geo.halfLength),
                           "colour": colour})
        elif kind == "Sphere":
            shapes.append({"kind": "sphere", "radius": float(geo.radius), "colour": colour})
        else:
            shapes.append({"kind": "none"})
            notes.append(f"arm {arm_index + 1}: visual {obj.name} is a {kind}, which the page does not draw")
    if not any(s["kind"] != "none" for s in shapes):
        return None, None, []
    return gm, gm.createData(), shapes


@contextlib.contextmanager
def _quiet_stderr():
    """Hide what a C++ library prints on file descriptor 2 while it runs (its failure is reported as a note)."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _spatial_arms(M: Mapping, x_o: np.ndarray, q: np.ndarray, notes: list[str],
                  dirs: list[str]) -> tuple[list[dict], np.ndarray]:
    """Per arm its points (F, n + 2, 3) by :func:`coopmanip.io.animation.spatial_frame_geometry` (base, joint
    origins, tip) and its visual geometry placed in each frame, and the grasp points (F, m, 3)."""
    import pinocchio as pin

    from coopmanip.io.animation import ArmChain, spatial_frame_geometry

    chains, visuals = [], []
    for i, arm in enumerate(M["arms"]):
        try:
            with _quiet_stderr():
                chain = ArmChain(arm)
        except (ValueError, RuntimeError) as err:
            first = (str(err).strip().splitlines() or ["cannot read it"])[-1]
            if "locked joint" in first:  # ArmChain's own refusals
                raise _bad_model(f"plant.arms[{i}].locked", "joint names of the arm's URDF and finite values (rad or m)",
                                 arm.get("locked")) from None
            if "tip frame" in first:
                raise _bad_model(f"plant.arms[{i}].tip_frame", "a frame of the arm's URDF", arm["tip_frame"]) from None
            raise _bad_model(f"plant.arms[{i}].urdf", f"a URDF Pinocchio reads ({first[:120]})") from None
        if min(chain.joint_ids, default=0) <= 0 or max(chain.joint_ids) >= chain.model.njoints:
            raise _bad_model(f"plant.arms[{i}].joints", "joint names of the arm's URDF", arm["joints"])
        chains.append(chain)
        visuals.append(_visuals(chain, arm["urdf"], i, notes, dirs))
    points, poses, grasps = [], [[] for _ in chains], []
    for x, qk in zip(x_o, q):
        geo = spatial_frame_geometry(M, chains, x, qk)  # leaves each chain's data at this frame's kinematics
        points.append(geo.arms)
        grasps.append(geo.grasps)
        for i, (chain, (gm, gd, shapes)) in enumerate(zip(chains, visuals)):
            if gm is None:
                continue
            pin.updateGeometryPlacements(chain.model, chain.data, gm, gd)
            R = np.array([chain.R_base @ gd.oMg[g].rotation for g in range(len(shapes))])
            p = np.array([chain.p_base + chain.R_base @ gd.oMg[g].translation for g in range(len(shapes))])
            poses[i].append(np.hstack([p, _quaternions(R)]))
    out = []
    for i, (arm, chain, (gm, _, shapes)) in enumerate(zip(M["arms"], chains, visuals)):
        out.append({"points": np.array([f[i] for f in points]), "joints": list(range(1, chain.n + 1)),
                    "passive": list(arm.get("passive") or [False] * chain.n), "visuals": shapes,
                    "visual_poses": np.array(poses[i]) if gm is not None else None})
    triangles = sum(s.get("triangles", 0) for a in out for s in a["visuals"])
    if triangles > MAX_MESH_TRIANGLES:
        notes.append(f"the arms' visual meshes have {triangles} triangles, more than {MAX_MESH_TRIANGLES}: drawn as "
                     "cylinders to keep the page small")
        for a in out:
            a["visuals"], a["visual_poses"] = [], None
    return out, np.array(grasps)


def _planar_object(M: Mapping, x_o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bar through the grasp points: edges (3,), and per frame its centre (F, 3) and rotation (F, 3, 3)."""
    r = np.asarray(M["object"]["grasps"], dtype=float)[:, :2]
    lo, hi = r.min(axis=0), r.max(axis=0)
    span = float(np.max(hi - lo)) or 0.1
    thickness = max(0.12 * span, 0.005)
    edges = np.array([max(hi[0] - lo[0], thickness), max(hi[1] - lo[1], thickness), thickness])
    centre_local = np.append((lo + hi) / 2, 0.0)
    R = _rot_z(x_o[:, 2])
    centre = np.column_stack([x_o[:, :2], np.zeros(len(x_o))]) + R @ centre_local
    return edges, centre, R


def _spatial_object(M: Mapping, x_o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The uniform box of the object's mass and inertia: edges (3,), centre (F, 3), rotation (F, 3, 3)."""
    from coopmanip.io.animation import equivalent_box
    from coopmanip.model.objects import rotation_rpy

    obj = M["object"]
    edges, axes = equivalent_box(float(obj["mass"]), obj["inertia"])
    edges = np.maximum(edges, 0.01)  # a point-like inertia still shows
    R = np.array([rotation_rpy(x[3:6]) @ axes for x in x_o])
    return edges, x_o[:, :3].copy(), R


def _path(x: np.ndarray, planar: bool, most: int = 2000) -> list:
    step = max(1, math.ceil(len(x) / most))
    pts = x[::step]
    if len(x) and (len(x) - 1) % step:
        pts = np.vstack([pts, x[-1:]])
    pts = np.column_stack([pts[:, :2], np.zeros(len(pts))]) if planar else pts[:, :3]
    return _rounded(pts)


def view_scene(run: SavedRun, *, fps: float = DEFAULT_FPS, max_frames: int = DEFAULT_MAX_FRAMES) -> dict:
    """The page's data for a run read by :func:`coopmanip.io.results.load_run` (plain JSON types), with
    ``"notes"``: what is drawn otherwise than from the model (a mesh not found, say).

    Frames are :func:`coopmanip.io.animation.frame_indices` (``fps`` per simulated second, at most
    ``max_frames``). :class:`ResultsError` for a model.json that does not fit the trajectory.
    """
    from coopmanip.io.animation import frame_indices

    a = run.arrays
    t, x_o, q, h, h_oS = (np.asarray(a[k], dtype=float) for k in ("t", "x_o", "q", "h", "h_oS"))
    n, n_q, m = x_o.shape[1], q.shape[1], h.shape[1]
    planar = n == 3
    idx, fps_used = frame_indices(t, fps=fps, duration_s=None, max_frames=max_frames)
    notes: list[str] = []
    try:
        M = _plant_model(run.model, n, n_q, m)
        if planar:
            arms, grasps = _planar_arms(M, x_o[idx], q[idx])
        else:
            arms, grasps = _spatial_arms(M, x_o[idx], q[idx], notes, mesh_dirs(run.path))
    except _ModelError as err:
        raise ResultsError(f"{Path(run.path) / MODEL_FILE}: {err}") from None
    edges, centre, R = (_planar_object if planar else _spatial_object)(M, x_o[idx])
    f_S, f_M = grasp_force_parts(h[idx], h_oS[idx])
    if planar:
        f_S, f_M = (np.concatenate([f, np.zeros(f.shape[:2] + (1,))], axis=2) for f in (f_S, f_M))

    pts = np.vstack([p.reshape(-1, 3) for p in (*(arm["points"] for arm in arms), centre, grasps)]
                    + [np.asarray(_path(x, planar)) for x in (a["x_o_des"], x_o)])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.05)
    f_max = float(max(np.linalg.norm(f_S, axis=2).max(), np.linalg.norm(f_M, axis=2).max()))
    segments = np.linalg.norm(np.diff(np.vstack([arm["points"][0] for arm in arms]), axis=0), axis=1)
    link = float(np.median(segments[segments > 1e-6])) if np.any(segments > 1e-6) else 0.1

    def arm_json(i: int, arm: dict) -> dict:
        out = {"colour": _COLOURS[i % len(_COLOURS)], "points": _rounded(arm["points"].reshape(len(idx), -1)),
               "joints": arm["joints"], "passive": [bool(p) for p in arm["passive"]], "visuals": arm["visuals"]}
        if arm["visual_poses"] is not None:
            out["visual_poses"] = _rounded(arm["visual_poses"].reshape(len(idx), -1))
        return out

    return {
        "format": "coopmanip-view/1",
        "title": str(run.summary.get("scenario") or run.path.name),
        "planar": planar,
        "t": _rounded(t[idx]),
        "fps": fps_used,
        "arms": [arm_json(i, arm) for i, arm in enumerate(arms)],
        "link_radius": round(min(max(0.08 * link, 0.004), 0.05), _DECIMALS),
        "object": {"edges": _rounded(edges), "centre": _rounded(centre),
                   "quaternion": _rounded(_quaternions(R))},
        "grasps": _rounded(grasps.reshape(len(idx), -1)),
        "forces": {"squeeze": _rounded(f_S.reshape(len(idx), -1)), "motion": _rounded(f_M.reshape(len(idx), -1)),
                   "max_newton": f_max, "metres_per_newton": 0.35 * radius / f_max if f_max > 0 else 0.0},
        "path_desired": _path(np.asarray(a["x_o_des"], dtype=float), planar),
        "path": _path(x_o, planar),
        "bounds": {"centre": _rounded((lo + hi) / 2), "radius": radius},
        "notes": notes,
    }


# --------------------------------------------------------------------------- the page


def _asset(name: str, *, inline: bool = True) -> str:
    text = (_ASSETS / name).read_text(encoding="utf-8")
    if inline and ("</script" in text.lower() or "<!--" in text):  # would end the inline block early, or hide its end
        raise RuntimeError(f"view asset {name} contains </script or <!-- and cannot be inlined")
    return text


def _json_block(data: Any) -> str:
    """JSON safe inside a ``<script>`` element (``</`` and ``<!--`` cannot occur)."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace("\u2028", "\\u2028").replace("\u2029", "\\u2029")


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def view_html(scene: Mapping) -> str:
    """The page: three.js and the orbit controls inlined (as text, imported from blob URLs), the scene as a
    JSON block, the viewer's own script (``view_assets/viewer.js``)."""
    page = _asset("page.html", inline=False)
    parts = {"TITLE": _escape(f"{scene['title']} · coopmanip view"), "THREE": _asset("three.module.min.js"),
             "ORBIT": _asset("OrbitControls.js"), "VIEWER": _asset("viewer.js"), "DATA": _json_block(scene)}
    out = []
    rest = page
    for key in ("TITLE", "THREE", "ORBIT", "DATA", "VIEWER"):
        before, marker, rest = rest.partition(f"@@{key}@@")
        if not marker:
            raise RuntimeError(f"view asset page.html lacks @@{key}@@")
        out += [before, parts[key]]
    out.append(rest)
    return "".join(out)


def _check_out(path: Path) -> Path:
    """Refuse an output that is a folder, not an .html name or under a file (creates nothing)."""
    path = Path(os.path.abspath(Path(path).expanduser()))
    try:
        return _checked_out(path)
    except OSError as err:  # a folder on the way that cannot be searched, a name too long …
        raise ResultsError(f"{path}: cannot be written ({err.strerror or err}); choose another --out") from None


def _checked_out(path: Path) -> Path:
    if path.is_dir():
        raise ResultsError(f"{path}: is a folder; --out names the HTML file to write")
    if path.suffix.lower() not in (".html", ".htm"):  # never a run's own summary.json, say
        raise ResultsError(f"{path}: --out must name an .html file")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ResultsError(f"{path}: cannot be written: {parent} is a file, not a folder; choose another --out")
            break
    return path


def write_view(run: SavedRun, out: Path | None = None, *, fps: float = DEFAULT_FPS,
               max_frames: int = DEFAULT_MAX_FRAMES) -> ViewWritten:
    """Write the page of ``run`` to ``out`` (default ``RUN/view.html``) atomically, held against a second
    writer (:func:`coopmanip.files.claimed`). :class:`ResultsError` for a model that does not fit the
    trajectory or an output that cannot be written (nothing is left behind)."""
    path = _check_out(Path(run.path) / VIEW_FILE if out is None else Path(out))
    scene = view_scene(run, fps=fps, max_frames=max_frames)
    data = view_html(scene).encode("utf-8")
    try:
        with claimed(path) as held:
            write_bytes_atomic(held, data)
        add_to_record(run.path, path)  # a run directory stays coopmanip's (run --force may replace it)
    except Busy as err:
        raise ResultsError(str(err)) from None
    except OSError as err:
        raise ResultsError(f"{path}: cannot be written ({err.strerror or err}); choose another --out") from None
    return ViewWritten(path, len(scene["t"]), float(scene["fps"]), len(data), tuple(scene["notes"]))

"""Figures and animation: files are valid images, and the drawn geometry is the model's.

The trajectories here are synthetic but kinematically consistent: the object follows
the paper's quintic path (§6) with a small made-up tracking error, and ``q`` comes from
an inverse kinematics written in this file (independent of the package), so every
arm's tip must sit on its grasp point.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from coopmanip.io.animation import frame_geometry, frame_indices, grasp_points, link_points, write_animation
from coopmanip.io.figures import (
    FIGURE_NAMES,
    comparison_figure,
    object_pose_figure,
    squeeze_comparison_figure,
    write_run_figures,
)
from coopmanip.model.arm import Arm, tip_pose

L = 0.203  # UArm II link length, SPEC §1
HALF_BAR = 0.046  # half the object's length, paper Table I

#: Geometric tolerance (m): FK of an exact IK, so only rounding error remains.
GEOM_TOL = 1e-9


def _arm(base, *, passive=(False, False, False)) -> dict:
    return {"base": list(base), "lengths": [L, L, L], "masses": [0.85, 0.85, 0.625], "com": [0.096, 0.096, 0.077],
            "inertias": [0.0075, 0.0075, 0.006], "passive": list(passive)}


def two_arm_model(*, underactuated: bool = False) -> tuple[dict, tuple[int, ...]]:
    """SPEC §1 geometry: bases at (0, 0) and (0.45 m, 0), bar grasped at its ends, β = 90°."""
    M = {
        "arms": [_arm((0.0, 0.0, 0.0), passive=(underactuated, False, False)), _arm((0.45, 0.0, 0.0))],
        "object": {"mass": 0.025, "inertia": 2.3e-5,
                   "grasps": [[-HALF_BAR, 0.0, np.pi / 2], [HALF_BAR, 0.0, np.pi / 2]]},
        "gravity": [0.0, 0.0],
    }
    return {"plant": M, "nominal": M}, (-1, 1)


def three_arm_model() -> tuple[dict, tuple[int, ...]]:
    """A triangle held at its corners; each arm comes from outside, base 0.45 m from the centre."""
    centre = np.array([0.225, 0.375])  # middle of the paper's path
    arms, grasps = [], []
    for i in range(3):
        a = -np.pi / 2 + 2 * np.pi * i / 3
        u = np.array([np.cos(a), np.sin(a)])
        grasps.append([0.05 * u[0], 0.05 * u[1], a + np.pi])  # last link points at the COM
        base = centre + 0.45 * u
        arms.append(_arm((base[0], base[1], 0.0), passive=(i == 2, False, False)))
    M = {"arms": arms, "object": {"mass": 0.1, "inertia": 1e-4, "grasps": grasps}, "gravity": [0.0, 0.0]}
    return {"plant": M, "nominal": M}, (1, 1, 1)


def ik_3r(arm: dict, tip_xy, tip_phi, elbow: int) -> np.ndarray:
    """Closed-form inverse kinematics of a planar 3R arm (wrist point, then two-link law of cosines)."""
    bx, by, th = arm["base"]
    l1, l2, l3 = arm["lengths"]
    w = np.asarray(tip_xy) - l3 * np.array([np.cos(tip_phi), np.sin(tip_phi)]) - (bx, by)
    c2 = (w @ w - l1**2 - l2**2) / (2 * l1 * l2)
    assert abs(c2) < 0.99, "test geometry out of reach"
    q2 = elbow * np.arccos(c2)
    q1 = np.arctan2(w[1], w[0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2)) - th
    return np.array([q1, q2, tip_phi - th - q1 - q2])


def synthetic_run(model_and_elbows, *, n: int = 251, squeeze_gain: float = 1.0) -> dict:
    """SPEC §4 arrays for the paper's path (5 s), consistent with the model's kinematics."""
    model, elbows = model_and_elbows
    M = model["plant"]
    m = len(M["arms"])
    t = np.linspace(0.0, 5.0, n)
    s = t / 5.0
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5  # quintic, zero velocity and acceleration at the ends
    start, goal = np.array([0.20, 0.35, 0.0]), np.array([0.25, 0.40, 0.0])
    x_des = start + blend[:, None] * (goal - start)
    err = np.column_stack([1e-3 * np.sin(2 * t), -0.8e-3 * np.sin(3 * t), np.radians(0.3) * np.sin(t)])
    x_o = x_des + err
    q = np.empty((n, 3 * m))
    for k in range(n):
        G = grasp_points(M["object"], x_o[k])
        for i, arm in enumerate(M["arms"]):
            q[k, 3 * i : 3 * i + 3] = ik_3r(arm, G[i], x_o[k, 2] + M["object"]["grasps"][i][2], elbows[i])
    passive = np.concatenate([a["passive"] for a in M["arms"]]).astype(bool)
    tau = 0.2 * np.sin(np.outer(t, np.arange(1, 3 * m + 1)))
    tau[:, passive] = 0.0
    tau_d = 0.01 * np.exp(-((t - 2.5) ** 2) / 8)[:, None] * np.sin(np.outer(t, 4 + np.arange(3 * m)) * np.pi)
    lam1 = squeeze_gain * np.column_stack([0.3 * np.sin(t), -0.2 * np.cos(2 * t), 0.01 * np.sin(3 * t)])
    h_oS = np.tile(lam1, (1, m)) * np.repeat([1.0 if i % 2 == 0 else -1.0 for i in range(m)], 3)
    if m % 2:  # make the stack a true squeeze (the arms' parts sum to zero)
        h_oS[:, -3:] -= h_oS.reshape(n, m, 3).sum(axis=1)
    return {"t": t, "x_o": x_o, "x_o_des": x_des, "dx_o": np.gradient(x_o, t, axis=0),
            "dx_o_des": np.gradient(x_des, t, axis=0), "q": q, "dq": np.gradient(q, t, axis=0), "tau": tau,
            "tau_d": tau_d, "h": np.zeros((n, m, 3)), "h_oS": h_oS, "lam": lam1[:, :2]}


def assert_png(path, *, min_px=(500, 400)) -> None:
    assert path.exists() and path.stat().st_size > 10_000, path
    with Image.open(path) as im:
        assert im.format == "PNG"
        im.verify()
    with Image.open(path) as im:
        w, h = im.size
        assert min_px[0] <= w <= 2500 and min_px[1] <= h <= 2500, (path.name, im.size)
        assert len(im.convert("L").getcolors(maxcolors=1 << 16) or range(1 << 16)) > 2  # not blank


def no_temp_files(folder) -> bool:
    return not [p for p in folder.iterdir() if p.name.startswith(".")]


# --------------------------------------------------------------------------- kinematics


def test_link_points_two_link_by_hand():
    # base at (0.1, 0.2) facing +y; q1 = −90° turns link 1 to +x, q2 = +90° turns link 2 back to +y:
    # joint 2 at (0.1 + 0.3, 0.2), tip at (0.4, 0.2 + 0.2).
    pts = link_points({"base": [0.1, 0.2, np.pi / 2], "lengths": [0.3, 0.2]}, [-np.pi / 2, np.pi / 2])
    np.testing.assert_allclose(pts, [[0.1, 0.2], [0.4, 0.2], [0.4, 0.4]], atol=1e-12)


def test_link_points_tip_matches_package_forward_kinematics():
    # a second implementation: coopmanip.model.arm.tip_pose
    rng = np.random.default_rng(7)
    for _ in range(20):
        base = rng.uniform(-1, 1, 3)
        lengths = rng.uniform(0.1, 0.4, 4)
        q = rng.uniform(-np.pi, np.pi, 4)
        arm = Arm(lengths=tuple(lengths), masses=(1.0,) * 4, com=tuple(lengths / 2), inertias=(0.01,) * 4,
                  base=tuple(base))
        pts = link_points({"base": base, "lengths": lengths}, q)
        np.testing.assert_allclose(pts[-1], tip_pose(arm, q)[:2], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), lengths, atol=1e-12)


def test_grasp_points_by_hand():
    # object at (1, 2) turned 90°: a grasp 0.1 m along the object's x axis lies 0.1 m along world y
    np.testing.assert_allclose(grasp_points({"grasps": [[0.1, 0.0, 0.0], [0.0, -0.2, 1.0]]}, [1.0, 2.0, np.pi / 2]),
                               [[1.0, 2.1], [1.2, 2.0]], atol=1e-12)


@pytest.mark.parametrize("build", [two_arm_model, three_arm_model])
def test_first_frame_tips_on_grasp_points(build):
    model_and_elbows = build()
    traj = synthetic_run(model_and_elbows, n=11)
    geo = frame_geometry(model_and_elbows[0], traj["x_o"][0], traj["q"][0])
    assert len(geo.arms) == len(geo.grasps)
    for pts, g in zip(geo.arms, geo.grasps):
        np.testing.assert_allclose(pts[-1], g, atol=GEOM_TOL)
    np.testing.assert_allclose(geo.com, traj["x_o"][0, :2])


def test_frame_indices_subsample_and_keep_duration():
    t = np.linspace(0.0, 5.0, 5001)  # 1 ms samples
    idx, fps = frame_indices(t, fps=20)
    assert len(idx) == 100 and fps == pytest.approx(20) and idx[0] == 0 and idx[-1] == 5000
    idx, fps = frame_indices(t, fps=20, duration_s=10.0)  # 200 frames wanted, capped at 100: rate halves
    assert len(idx) == 100 and fps == pytest.approx(10)
    idx, fps = frame_indices(t[:5], fps=20, duration_s=2.0)  # never more frames than samples
    assert list(idx) == [0, 1, 2, 3, 4]
    assert len(frame_indices(t[:1], fps=20)[0]) == 1


# --------------------------------------------------------------------------- files


@pytest.mark.parametrize("build", [lambda: two_arm_model(underactuated=True), three_arm_model])
@pytest.mark.slow
def test_run_figures_are_valid_pngs(tmp_path, build, capfd, caplog):
    model_and_elbows = build()
    traj = synthetic_run(model_and_elbows)
    paths = write_run_figures(traj, tmp_path / "figures", title="test run", model=model_and_elbows[0])
    assert capfd.readouterr() == ("", "") and not caplog.records
    assert [p.name for p in paths] == list(FIGURE_NAMES)
    for p in paths:
        assert_png(p)
    assert no_temp_files(tmp_path / "figures")


@pytest.mark.slow
def test_run_figures_from_npz_without_model(tmp_path):
    traj = synthetic_run(two_arm_model())
    np.savez(tmp_path / "trajectory.npz", **traj)
    with np.load(tmp_path / "trajectory.npz") as npz:
        paths = write_run_figures(npz, tmp_path, title="from npz")
    for p in paths:
        assert_png(p)
    # a second write replaces the file in place
    before = paths[0].read_bytes()
    assert object_pose_figure(traj, paths[0], title="a different title") == paths[0]
    assert paths[0].read_bytes() != before and no_temp_files(tmp_path)


def test_missing_array_is_named(tmp_path):
    traj = synthetic_run(two_arm_model(), n=11)
    del traj["x_o_des"]
    with pytest.raises(ValueError, match="x_o_des"):
        write_run_figures(traj, tmp_path, title="broken")
    assert not list(tmp_path.iterdir())


def test_model_with_wrong_joint_count_is_refused(tmp_path):
    model, _ = three_arm_model()
    traj = synthetic_run(two_arm_model(), n=11)
    with pytest.raises(ValueError, match="n_q = 6"):
        write_run_figures(traj, tmp_path, title="mismatch", model=model)
    assert not list(tmp_path.iterdir())  # refused before any file is written


def test_squeeze_comparison(tmp_path):
    me = two_arm_model(underactuated=True)
    on, off = synthetic_run(me, squeeze_gain=0.3), synthetic_run(me, squeeze_gain=1.0)
    p = squeeze_comparison_figure(on, off, tmp_path / "fig6.png", title="quasi-LPV")
    assert_png(p)


@pytest.mark.parametrize("quantity", ["tracking_error", "object_pose", "squeeze_force"])
def test_comparison_figure(tmp_path, quantity):
    me = two_arm_model()
    runs = {"game theory": synthetic_run(me), "quasi-LPV": synthetic_run(me, n=101, squeeze_gain=0.5)}
    runs["quasi-LPV"]["x_o"] = runs["quasi-LPV"]["x_o"] + 0.5e-3
    assert_png(comparison_figure(runs, tmp_path / f"{quantity}.png", quantity=quantity))


def test_comparison_figure_refuses_unknown_quantity(tmp_path):
    with pytest.raises(ValueError, match="tracking_error"):
        comparison_figure({"a": synthetic_run(two_arm_model(), n=11)}, tmp_path / "x.png", quantity="torque")


@pytest.mark.parametrize("build", [lambda: two_arm_model(underactuated=True), three_arm_model])
@pytest.mark.slow
def test_animation_is_a_gif(tmp_path, build, capfd, caplog):
    model_and_elbows = build()
    traj = synthetic_run(model_and_elbows, n=501)
    path = write_animation(traj, model_and_elbows[0], tmp_path / "run.gif", fps=5)
    assert capfd.readouterr() == ("", "") and not caplog.records  # library code stays quiet
    assert path.stat().st_size > 5_000
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == (400, 320)
        assert im.n_frames == 25  # 5 s at 5 frames/s
        assert im.info["duration"] == 200  # ms per frame
    assert no_temp_files(tmp_path)


@pytest.mark.slow
def test_animation_duration_option(tmp_path):
    me = two_arm_model()
    path = write_animation(synthetic_run(me, n=101), me[0], tmp_path / "short.gif", fps=10, duration_s=2.0)
    with Image.open(path) as im:
        assert im.n_frames == 20 and im.info["duration"] == 100


@pytest.mark.slow
def test_figures_drawn_by_worker_processes_are_the_same_bytes(tmp_path):
    """`render_all` draws jobs on several processes (how `coopmanip reproduce` draws its cases): the files
    equal those drawn in this process, byte for byte, and a failing job is returned, not raised."""
    from coopmanip.io.figures import render_all

    runs = [synthetic_run(two_arm_model(), squeeze_gain=g) for g in (1.0, 0.5)]
    jobs = lambda root: [(write_run_figures, (r, root / f"run{i}"), {"title": f"run {i}"})  # noqa: E731
                         for i, r in enumerate(runs)] + [(write_run_figures, ({"t": np.zeros(3)}, root), {"title": "x"})]
    for root in (tmp_path / "here", tmp_path / "workers"):
        for i in range(2):
            (root / f"run{i}").mkdir(parents=True)
    here = render_all(jobs(tmp_path / "here"), workers=1)
    there = render_all(jobs(tmp_path / "workers"), workers=2)
    for a, b in zip(here[:2], there[:2]):
        assert [p.name for p in a] == [p.name for p in b] == list(FIGURE_NAMES)
        assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]
    assert isinstance(here[2], ValueError) and isinstance(there[2], ValueError) and "x_o" in str(there[2])

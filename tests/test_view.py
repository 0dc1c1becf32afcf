"""``coopmanip view``: the page's geometry against theory, the page in a real headless browser, bad input.

The browser tests drive Debian's chromium through playwright (``.ci/install-browser`` installs both). Without
them they are skipped, except under CI (the ``CI`` environment variable set), where they fail.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coopmanip.cli import main
from coopmanip.files import OUTPUT_RECORD, foreign_entry
from coopmanip.forces import object_wrenches, split_wrench
from coopmanip.io.results import load_run, write_run
from coopmanip.io.view import VIEW_FILE, grasp_force_parts, view_html, view_scene, write_view
from coopmanip.model.system import chain_terms, joint_state

#: The page rounds coordinates to 10 µm (view._DECIMALS); the plant holds its loop closed to far less.
ROUNDING = 2e-5


# ---------------------------------------------------------------- runs to view


@pytest.fixture(scope="module")
def planar_run(tmp_path_factory) -> Path:
    """A 0.2 s run of the underactuated UArm II (a passive joint to draw)."""
    from coopmanip.experiments.run import run_scenario
    from coopmanip.experiments.scenario import load_scenario

    out = tmp_path_factory.mktemp("view") / "planar"
    write_run(run_scenario(load_scenario("uarm2-under-game", ["task.duration=0.2"])), out, figures=False)
    return out


@pytest.fixture(scope="module")
def spatial_run(tmp_path_factory) -> Path:
    """A 0.2 s run of two UR5e arms carrying the box."""
    pytest.importorskip("pinocchio")
    from coopmanip.experiments.run import run_scenario
    from coopmanip.experiments.scenario import load_scenario

    out = tmp_path_factory.mktemp("view") / "spatial"
    write_run(run_scenario(load_scenario("ur5e-full-game", ["simulation.duration=0.2"])), out, figures=False)
    return out


def copy_run(run: Path, tmp_path: Path) -> Path:
    out = tmp_path / run.name
    shutil.copytree(run, out)
    return out


# ---------------------------------------------------------------- forces: the split of forces.py


def _h_strategy(m: int, n: int):
    return arrays(np.float64, (m, n), elements=st.floats(-50, 50, allow_nan=False))


@settings(max_examples=30, deadline=None)
@given(h=_h_strategy(2, 3), dx=arrays(np.float64, 3, elements=st.floats(-0.2, 0.2)))
def test_force_parts_are_forces_py_split_planar(uarm_under, h, dx):
    """f_S, f_M at the grasps are the force parts of split_wrench(object_wrenches(h)) (forces.py, §2.1)."""
    x = np.array([0.20, 0.35, 0.0])
    terms = chain_terms(uarm_under, x, dx)
    h_oS, h_oM = split_wrench(uarm_under, object_wrenches(terms, h))
    f_S, f_M = grasp_force_parts(h[None], h_oS[None])
    np.testing.assert_allclose(f_S[0], h_oS.reshape(2, 3)[:, :2], atol=1e-12)
    np.testing.assert_allclose(f_M[0], h_oM.reshape(2, 3)[:, :2], atol=1e-10)  # round-off of |h| ≤ 50 N sums


@pytest.fixture(scope="module")
def ur5e_pair():
    pytest.importorskip("pinocchio")
    from coopmanip.model.ur5e import ur5e_box_system

    return ur5e_box_system(2)


@settings(max_examples=15, deadline=None)
@given(h=_h_strategy(2, 6), seed=st.integers(0, 2**16))
def test_force_parts_are_forces_py_split_spatial(ur5e_pair, h, seed):
    from coopmanip.presets import box_task

    system = ur5e_pair
    rng = np.random.default_rng(seed)
    x = np.asarray(box_task().reference(0.0)[0]) + rng.uniform(-1, 1, 6) * [0.02, 0.02, 0.02, 0.1, 0.1, 0.1]
    q, dq = joint_state(system, x, np.zeros(6))
    terms = chain_terms(system, x, np.zeros(6), q, dq)
    h_oS, h_oM = split_wrench(system, object_wrenches(terms, h))
    f_S, f_M = grasp_force_parts(h[None], h_oS[None])
    np.testing.assert_allclose(f_M[0], h_oM.reshape(2, 6)[:, :3], atol=1e-10)
    np.testing.assert_allclose(f_S[0] + f_M[0], h[:, :3], atol=1e-12)


# ---------------------------------------------------------------- the scene against theory


def _tips_on_grasps(scene: dict) -> None:
    """Loop closure (eq. 1): every arm's tip, by the page's forward kinematics, is on its grasp point."""
    F = len(scene["t"])
    grasps = np.asarray(scene["grasps"]).reshape(F, -1, 3)
    for i, arm in enumerate(scene["arms"]):
        tips = np.asarray(arm["points"]).reshape(F, -1, 3)[:, -1]
        np.testing.assert_allclose(tips, grasps[:, i], atol=ROUNDING + 1e-6)


def test_planar_scene_closes_the_loop_and_samples_30_fps(planar_run):
    run = load_run(planar_run)
    scene = view_scene(run)
    t = run.arrays["t"]
    assert scene["planar"] and len(scene["arms"]) == 2
    assert len(scene["t"]) == round(30 * (t[-1] - t[0]))  # frame_indices: fps × span frames
    assert scene["t"][0] == pytest.approx(t[0]) and scene["t"][-1] == pytest.approx(t[-1])
    _tips_on_grasps(scene)
    assert scene["arms"][0]["passive"] == [True, False, False]  # uarm2-under: arm 1's joint 1
    pts = np.asarray(scene["arms"][0]["points"]).reshape(len(scene["t"]), -1, 3)
    assert np.all(pts[:, :, 2] == 0)  # a planar run lies in z = 0
    np.testing.assert_allclose(pts[:, 0, :2], np.broadcast_to(run.model["plant"]["arms"][0]["base"][:2], (len(pts), 2)))
    # the bar spans the grasp points: |r_1 − r_2| = 0.092 m (SPEC §1's bar, model.json)
    r = np.asarray(run.model["plant"]["object"]["grasps"])[:, :2]
    assert scene["object"]["edges"][0] == pytest.approx(np.linalg.norm(r[0] - r[1]))


def test_spatial_scene_closes_the_loop_and_has_the_box_of_its_inertia(spatial_run):
    scene = view_scene(load_run(spatial_run))
    assert not scene["planar"]
    _tips_on_grasps(scene)
    # ur5e-full-game's box: size [0.2, 0.2, 0.15] m (its TOML); model.json has mass and inertia only
    assert sorted(scene["object"]["edges"]) == pytest.approx([0.15, 0.2, 0.2], abs=1e-9)
    quats = np.asarray(scene["object"]["quaternion"])
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1, atol=1e-4)


def test_force_arrows_are_the_recorded_split(spatial_run):
    """The page's arrows: squeeze = h_oS's force part, motion = the rest, the same for both arms (the mean)."""
    run = load_run(spatial_run)
    scene = view_scene(run)
    F = len(scene["t"])
    motion = np.asarray(scene["forces"]["motion"]).reshape(F, 2, 3)
    squeeze = np.asarray(scene["forces"]["squeeze"]).reshape(F, 2, 3)
    np.testing.assert_allclose(motion[:, 0], motion[:, 1], atol=ROUNDING)
    np.testing.assert_allclose(squeeze[:, 0], -squeeze[:, 1], atol=ROUNDING)  # h_oS ∈ null(Aᵀ)
    assert scene["forces"]["max_newton"] > 1  # the arms hold a 1.8 kg box against gravity: ≈ 9 N each


def test_frames_are_capped(planar_run):
    scene = view_scene(load_run(planar_run), max_frames=4)
    assert len(scene["t"]) == 4
    assert scene["fps"] == pytest.approx(4 / (scene["t"][-1] - scene["t"][0]), rel=0.01)


# ---------------------------------------------------------------- URDF visual geometry


def write_cube_stl(path: Path, edge: float = 1.0) -> None:
    """A binary STL cube [0, edge]³ (12 triangles)."""
    v = np.array([[x, y, z] for x in (0, edge) for y in (0, edge) for z in (0, edge)], dtype=float)
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6), (0, 2, 6),
             (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", len(faces)))
        for a, b, c in faces:
            fh.write(struct.pack("<12fH", 0, 0, 0, *v[a], *v[b], *v[c], 0))


def with_visuals(run: Path, mesh: Path | str, missing: Path | str) -> None:
    """Give arm 1's forearm an STL visual (at the elbow joint's origin) and arm 2's one a mesh that does not exist."""
    model = json.loads((run / "model.json").read_text())
    for arm, path in zip(model["plant"]["arms"], (mesh, missing)):
        visual = (f'<visual><geometry><mesh filename="{path}" scale="0.1 0.1 0.1"/></geometry>'
                  '<material name="steel"><color rgba="0.5 0.5 0.6 1"/></material></visual>')
        assert '<link name="forearm_link">' in arm["urdf"]
        arm["urdf"] = arm["urdf"].replace('<link name="forearm_link">', '<link name="forearm_link">' + visual, 1)
    (run / "model.json").write_text(json.dumps(model))


def test_urdf_meshes_are_placed_by_their_joint(spatial_run, tmp_path):
    run_dir = copy_run(spatial_run, tmp_path)
    write_cube_stl(tmp_path / "cube.stl")
    with_visuals(run_dir, tmp_path / "cube.stl", tmp_path / "absent.stl")
    scene = view_scene(load_run(run_dir))
    arm1, arm2 = scene["arms"]
    assert [v["kind"] for v in arm1["visuals"]] == ["mesh"] and arm1["visuals"][0]["triangles"] == 12
    assert arm1["visuals"][0]["colour"] == [0.5, 0.5, 0.6, 1.0]
    F = len(scene["t"])
    poses = np.asarray(arm1["visual_poses"]).reshape(F, 7)
    elbow = np.asarray(arm1["points"]).reshape(F, -1, 3)[:, 3]  # rows: base, pan, lift, elbow, …
    np.testing.assert_allclose(poses[:, :3], elbow, atol=ROUNDING)  # no <origin>: the visual sits at its joint
    assert arm2["visuals"] == [] and "visual_poses" not in arm2
    assert any("arm 2" in note and "absent.stl" in note and "cylinders" in note for note in scene["notes"])
    _tips_on_grasps(scene)


@pytest.mark.parametrize("name", ["cube.stl", "package://parts/cube.stl", "package://elsewhere/cube.stl"])
def test_relative_and_package_mesh_names_are_found(spatial_run, tmp_path, monkeypatch, name):
    """Relative and package:// names: under the run's folder, then a ROS_PACKAGE_PATH folder (view.mesh_dirs)."""
    run_dir = copy_run(spatial_run, tmp_path)
    (run_dir / "parts").mkdir()
    write_cube_stl(run_dir / "cube.stl")
    write_cube_stl(run_dir / "parts" / "cube.stl")
    (tmp_path / "ros" / "elsewhere").mkdir(parents=True)
    write_cube_stl(tmp_path / "ros" / "elsewhere" / "cube.stl")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ros"))
    monkeypatch.chdir(tmp_path)  # not the run's folder: the names are not found relative to the current one
    with_visuals(run_dir, name, "package://nowhere/cube.stl")
    scene = view_scene(load_run(run_dir))
    assert [v["kind"] for v in scene["arms"][0]["visuals"]] == ["mesh"]
    assert scene["arms"][1]["visuals"] == [] and "nowhere" in " ".join(scene["notes"])


# ---------------------------------------------------------------- the page in a headless browser


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser"):
        if shutil.which(name):
            return shutil.which(name)
    return None


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    exe = _chromium()
    if sync_playwright is None or exe is None:
        why = "no headless browser (chromium and playwright: run .ci/install-browser)"
        if os.environ.get("CI", "").lower() not in ("", "0", "false"):
            pytest.fail(f"{why}; CI must run the browser tests")
        pytest.skip(why)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
        yield b
        b.close()


class Page:
    """A page of ``view.html`` open in the browser, with its console errors and network requests kept."""

    def __init__(self, browser, path: Path):
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page = browser.new_page(viewport={"width": 800, "height": 600})
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))

        def route(r):
            self.requests.append(r.request.url)
            if r.request.url.startswith("file://"):
                r.continue_()
            else:
                r.abort()

        self.page.route("**/*", route)
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_function("window.coopmanipView && window.coopmanipView.ready", timeout=60_000)

    def js(self, expression: str):
        return self.page.evaluate(expression)

    def pixel(self, x: float, y: float) -> tuple[int, int, int]:
        from io import BytesIO

        from PIL import Image

        image = Image.open(BytesIO(self.page.screenshot())).convert("RGB")
        return image.getpixel((int(round(x)), int(round(y))))

    def close(self) -> None:
        self.page.close()


def _saturated(rgb) -> bool:
    """A coloured pixel: an arm (C0 blue, C1 orange), not the grey background, grid or object."""
    return max(rgb) - min(rgb) > 60


def _longest_link(scene: dict, arm: int, frame: int) -> int:
    """The point row where arm ``arm``'s longest link starts in ``frame`` (drawn clear of the joint spheres)."""
    pts = np.asarray(scene["arms"][arm]["points"][frame]).reshape(-1, 3)
    return int(np.argmax(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def _check_page(page: Page, scene: dict | None) -> None:
    """Step the slider and play; with ``scene`` (cylinders drawn), each arm's longest link shows its colour."""
    n = page.js("window.coopmanipView.frames")
    assert n >= 2
    counts = page.js("window.coopmanipView.counts()")
    assert counts["arms"] == 2
    if scene is not None:
        assert counts["links"] >= 2 * 3
    page.page.focus("#slider")
    for key, frame in (("ArrowRight", 1), ("ArrowRight", 2), ("End", n - 1)):
        page.page.keyboard.press(key)
        assert page.js("window.coopmanipView.frame") == frame
        if scene is not None:  # each arm's longest link is drawn in its colour where the page projects it
            for i in range(2):
                row = _longest_link(scene, i, frame)
                a, b = page.js(f"[window.coopmanipView.project({i}, {row}), window.coopmanipView.project({i}, {row + 1})]")
                rgb = page.pixel((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
                assert _saturated(rgb), f"arm {i + 1} not drawn at frame {frame}: {rgb}"
    assert page.js("window.coopmanipView.counts()")["arrows"] == 4  # both parts at both grasps (zero at t = 0)
    page.page.keyboard.press("Home")
    page.page.click("#play")
    page.page.wait_for_function("window.coopmanipView.frame === window.coopmanipView.frames - 1 "
                                "&& !window.coopmanipView.playing", timeout=20_000)
    assert page.errors == []
    assert [u for u in page.requests if not u.startswith("file://")] == []  # fetches nothing


@pytest.mark.parametrize("which", ["planar_run", "spatial_run"])
@pytest.mark.slow
def test_page_draws_the_arms_and_plays(browser, which, request, tmp_path):
    run = request.getfixturevalue(which)
    written = write_view(load_run(run), tmp_path / "view.html")
    assert written.frames == 6 and written.size_bytes < 1_500_000  # three.js is ≈ 0.7 MB of it
    page = Page(browser, written.path)
    try:
        _check_page(page, view_scene(load_run(run)))
    finally:
        page.close()


def test_page_draws_urdf_meshes(browser, spatial_run, tmp_path):
    run_dir = copy_run(spatial_run, tmp_path)
    write_cube_stl(tmp_path / "cube.stl")
    with_visuals(run_dir, tmp_path / "cube.stl", tmp_path / "absent.stl")
    written = write_view(load_run(run_dir))
    page = Page(browser, written.path)
    try:
        counts = page.js("window.coopmanipView.counts()")
        assert counts["visuals"] == 1 and counts["links"] > 0  # arm 1 its mesh, arm 2 its cylinders
        assert "absent.stl" in page.page.inner_text("#legend")  # the note is shown
        _check_page(page, None)
    finally:
        page.close()


# ---------------------------------------------------------------- the command


def test_view_command_writes_run_view_html(planar_run, tmp_path, capsys):
    run = copy_run(planar_run, tmp_path)
    assert main(["view", str(run)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {run / VIEW_FILE}" in out and "frames" in out
    html = (run / VIEW_FILE).read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "Copyright 2010-2024 Three.js Authors" in html
    assert sorted(p.name for p in run.iterdir()) == [OUTPUT_RECORD, "model.json", "summary.json", "trajectory.npz",
                                                     VIEW_FILE]
    assert foreign_entry(run) is None  # the page is listed in the run's record: run --force may still replace it
    assert main(["view", str(run), "--out", str(tmp_path / "a" / "b.html")]) == 0  # parents created
    assert (tmp_path / "a" / "b.html").read_text(encoding="utf-8") == html


def test_page_inlines_everything(planar_run):
    html = view_html(view_scene(load_run(planar_run)))
    lower = html.lower()
    assert "<script src" not in lower and "<link" not in lower and "import(" in html
    assert lower.count("</script>") == 4  # three.js, the orbit controls, the data, the viewer: nothing ends early


def _tamper_model(path: Path, edit) -> None:
    model = json.loads(path.read_text())
    edit(model)
    path.write_text(json.dumps(model))


TAMPERED = {
    "no model.json": lambda run: (run / "model.json").unlink(),
    "no trajectory.npz": lambda run: (run / "trajectory.npz").unlink(),
    "truncated trajectory.npz": lambda run: (run / "trajectory.npz").write_bytes(
        (run / "trajectory.npz").read_bytes()[:300]),
    "model.json not JSON": lambda run: (run / "model.json").write_text("{"),
    "an arm missing": lambda run: _tamper_model(run / "model.json", lambda m: m["plant"]["arms"].pop()),
    "a link length a string": lambda run: _tamper_model(
        run / "model.json", lambda m: m["plant"]["arms"][0].__setitem__("lengths", ["a", 1, 2])),
    "a link too many": lambda run: _tamper_model(
        run / "model.json", lambda m: m["plant"]["arms"][0]["lengths"].append(0.1)),
    "grasps of two numbers": lambda run: _tamper_model(
        run / "model.json", lambda m: m["plant"]["object"].__setitem__("grasps", [[0, 0], [0, 0]])),
    "passive flags of numbers": lambda run: _tamper_model(
        run / "model.json", lambda m: m["plant"]["arms"][1].__setitem__("passive", [0, 0, 1])),
    "negative mass": lambda run: _tamper_model(
        run / "model.json", lambda m: m["plant"]["object"].__setitem__("mass", -1)),
}


def _refused(capsys, argv, field: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("coopmanip: error: "), err
    assert "Traceback" not in err and "coopmanip bug" not in err and "unexpected" not in err, err
    assert field in err, err


@pytest.mark.parametrize("how", list(TAMPERED))
def test_a_tampered_run_is_refused_with_one_line(planar_run, tmp_path, capsys, how):
    run = copy_run(planar_run, tmp_path)
    TAMPERED[how](run)
    field = {"no model.json": "model.json", "no trajectory.npz": "trajectory.npz",
             "truncated trajectory.npz": "trajectory.npz", "model.json not JSON": "model.json",
             "an arm missing": "plant.arms", "a link length a string": "plant.arms[0].lengths",
             "a link too many": "plant.arms", "grasps of two numbers": "plant.object.grasps",
             "passive flags of numbers": "plant.arms[1].passive", "negative mass": "plant.object.mass"}[how]
    _refused(capsys, ["view", str(run)], field)
    assert not (run / VIEW_FILE).exists() and not [p for p in run.iterdir()
                                                   if p.name.startswith(".") and p.name != OUTPUT_RECORD]


@pytest.mark.parametrize("how", ["urdf", "joints", "tip_frame"])
def test_a_tampered_urdf_arm_is_refused_with_one_line(spatial_run, tmp_path, capsys, how):
    run = copy_run(spatial_run, tmp_path)
    edit = {"urdf": lambda a: a.__setitem__("urdf", "<robot name='x'><link name='a'/"),
            "joints": lambda a: a["joints"].__setitem__(0, "no_such_joint"),
            "tip_frame": lambda a: a.__setitem__("tip_frame", "no_such_frame")}[how]
    _tamper_model(run / "model.json", lambda m: edit(m["plant"]["arms"][1]))
    _refused(capsys, ["view", str(run)], f"plant.arms[1].{how}")
    assert not (run / VIEW_FILE).exists()


def test_not_a_run_is_refused(tmp_path, capsys):
    _refused(capsys, ["view", str(tmp_path / "nothing")], "no such run directory")
    _refused(capsys, ["view", str(tmp_path)], "not a run directory")
    (tmp_path / "file").write_text("x")
    _refused(capsys, ["view", str(tmp_path / "file")], "is a file")


def test_an_output_that_cannot_be_written_is_refused(planar_run, tmp_path, capsys):
    run = copy_run(planar_run, tmp_path)
    _refused(capsys, ["view", str(run), "--out", str(run / "summary.json" / "view.html")], "is a file, not a folder")
    _refused(capsys, ["view", str(run), "--out", str(tmp_path)], "is a folder")
    _refused(capsys, ["view", str(run), "--out", str(run / "summary.json")], "must name an .html file")
    (tmp_path / "x.html").mkdir()
    _refused(capsys, ["view", str(run), "--out", str(tmp_path / "x.html")], "is a folder")
    _refused(capsys, ["view", str(run), "--out", "/proc/coopmanip-view/view.html"], "cannot be written")
    if os.geteuid() != 0:  # root writes into a read-only folder regardless
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o555)
        _refused(capsys, ["view", str(run), "--out", str(locked / "view.html")], "cannot be written")
        assert list(locked.iterdir()) == []
    assert sorted(p.name for p in run.iterdir()) == [OUTPUT_RECORD, "model.json", "summary.json", "trajectory.npz"]


def test_a_failed_write_keeps_the_old_page(planar_run, tmp_path, monkeypatch, capsys):
    """Atomic: a page that fails half-way leaves the previous one whole and no temporary."""
    run = copy_run(planar_run, tmp_path)
    assert main(["view", str(run)]) == 0
    before = (run / VIEW_FILE).read_bytes()

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken)
    _refused(capsys, ["view", str(run)], "No space left on device")
    assert (run / VIEW_FILE).read_bytes() == before
    assert sorted(p.name for p in run.iterdir()) == [OUTPUT_RECORD, "model.json", "summary.json", "trajectory.npz",
                                                     VIEW_FILE]

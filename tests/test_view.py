"""The offline 3-D view (``contact-residuals view``): kinematics against Pinocchio, the page
opened in headless Chromium with the network off (non-blank canvas, the slider moves the
robot, the plots follow), and bad inputs (one ``error:`` line, exit 2, no output).
"""

from __future__ import annotations

import base64
import io
import shutil
import struct
import types
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot_named

from contact_residuals.cli import main
from contact_residuals.dynamics.kinematics import body_poses_world
from contact_residuals.dynamics.model import RobotModel, visual_geometry
from contact_residuals.dynamics.state import RobotState
from contact_residuals.errors import ContactResidualsError
from contact_residuals.experiments import view
from contact_residuals.experiments.view_scene import robot_body_meshes
from contact_residuals.io.estimate import read_estimate, write_estimate
from contact_residuals.io.log import log_from_dict, read_log, write_log

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DURATION = 1.5  # s: 1 s contact-free (detector calibration), then the shoulder force


# ---------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("name", ["talos", "g1", "icub"])
def test_body_poses_match_pinocchio(name: str) -> None:
    robot = robot_named(name)
    rng = np.random.default_rng(7)
    T = 4
    q = rng.uniform(-1.5, 1.5, (T, robot.n))
    quat = rng.normal(size=(T, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    p = rng.normal(size=(T, 3))
    world_R_body, world_p_body = body_poses_world(robot, q, quat, p)
    pm = robot.pinocchio_model
    data = pm.createData()
    for t in range(T):
        state = RobotState(q[t], np.zeros(robot.n), quat[t], np.zeros(3), np.zeros(3), p[t])
        pin.forwardKinematics(pm, data, robot.pinocchio_configuration(state)[0])
        for b in range(robot.n + 1):
            M = data.oMi[1 if b == 0 else b + 1]  # free flyer is Pinocchio joint 1
            np.testing.assert_allclose(world_R_body[t, b], M.rotation, atol=1e-12)
            np.testing.assert_allclose(world_p_body[t, b], M.translation, atol=1e-12)


def test_body_poses_bad_shapes(talos: RobotModel) -> None:
    with pytest.raises(ContactResidualsError, match="q has shape"):
        body_poses_world(talos, np.zeros((3, 2)), np.tile([0, 0, 0, 1.0], (3, 1)))


def test_visual_meshes_decimated(talos: RobotModel) -> None:
    geoms = visual_geometry(talos)
    assert geoms and all(g.kind != "mesh" or Path(g.mesh_path).is_file() for g in geoms)
    meshes, stats = robot_body_meshes(talos, 20000)
    assert stats.source == "visual" and stats.faces_in > 100000
    assert 15000 < stats.faces_out < 26000
    bodies = [m.body for m in meshes]
    assert bodies == sorted(set(bodies)) and len(bodies) > 25
    full, _ = robot_body_meshes(talos, None)
    assert sum(len(m.faces) for m in full) == stats.faces_in
    # decimation keeps each body where it was (bounding box within 1.5 cm at 1/8 of the faces)
    for a, b in zip(meshes, full, strict=True):
        np.testing.assert_allclose(a.vertices.min(0), b.vertices.min(0), atol=1.5e-2)
        np.testing.assert_allclose(a.vertices.max(0), b.vertices.max(0), atol=1.5e-2)


# ---------------------------------------------------------------------------- data
@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A short simulated shoulder push, its estimate (localized at the view's frames)."""
    from contact_residuals.contacts.log_localization import localize_log
    from contact_residuals.io.log import log_from_dict
    from contact_residuals.pipeline.estimation import estimate_log
    from contact_residuals.sim import load_scenario, simulate

    robot = robot_named("talos")
    sc = load_scenario("shoulder-sine").with_(duration=DURATION)
    log = log_from_dict(simulate(sc, robot=robot), robot)
    est = dict(estimate_log(robot, log, classical=False, progress=False))
    shown = np.union1d(view.frame_samples(log.time, 40.0), view.plot_samples(len(log)))
    est.update(localize_log(robot, log, est, samples=shown))
    d = tmp_path_factory.mktemp("view")
    write_log(d / "log.npz", log)
    write_estimate(d / "est.npz", est)
    return {"dir": d, "log": d / "log.npz", "est": d / "est.npz"}


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def _user_error(rc: int, err: str, contains: str) -> None:
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert contains in lines[0], err


@pytest.fixture(scope="module")
def page(files: dict[str, Path]) -> Path:
    out = files["dir"] / "view.html"
    rc = main(["view", str(files["log"]), "--estimate", str(files["est"]), "--robot", "talos",
               "--out", str(out), "--rate", "40"])  # fmt: skip
    assert rc == 0
    return out


def test_page_content(page: Path, files: dict[str, Path]) -> None:
    text = page.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and "{{" not in text
    # offline: no URL the page would fetch (the inlined bundle mentions none it loads)
    for tag in ("<script src", "<link ", "<img ", "@import", "<iframe"):
        assert tag not in text
    log = read_log(files["log"])
    _, info = view.view_html(robot_named("talos"), log, read_estimate(files["est"]), rate=40)
    assert info["frames"] == int(DURATION * 40) + 1
    assert info["has_localization"] and info["has_truth"]
    assert info["truth_links"] == ["arm_right_1_link"]
    assert info["meshes"]["faces_out"] <= 26000
    assert page.stat().st_size < 4e6


def test_scene_commands_decode(talos: RobotModel) -> None:
    import umsgpack

    from contact_residuals.experiments.view_scene import Marker, scene_commands

    meshes, _ = robot_body_meshes(talos, 3000)
    blob = scene_commands(meshes, [Marker("p", "point", 0xFF0000, 0.01)], (0.5, 0.5, 0.5))
    cmds, pos = [], 0
    while pos < len(blob):
        (size,) = struct.unpack_from("<I", blob, pos)
        cmds.append(umsgpack.unpackb(blob[pos + 4 : pos + 4 + size]))
        pos += 4 + size
    paths = [c["path"] for c in cmds if c["type"] == "set_object"]
    assert paths == [f"/meshcat/robot/b{m.body}" for m in meshes] + ["/meshcat/markers/p"]


# ---------------------------------------------------------------------------- browser
@pytest.fixture(scope="module")
def browser() -> Any:
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (make test installs it)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM)
        yield b
        b.close()


def _pixels(data_url: str) -> np.ndarray:
    from PIL import Image

    raw = base64.b64decode(data_url.split(",", 1)[1])
    return np.asarray(Image.open(io.BytesIO(raw)).convert("RGBA"), dtype=np.int16)


def test_page_in_chromium_offline(browser: Any, page: Path) -> None:
    ctx = browser.new_context(viewport={"width": 1100, "height": 900}, offline=True)
    pg = ctx.new_page()
    requests: list[str] = []
    errors: list[str] = []
    pg.on("request", lambda r: requests.append(r.url))
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.route("**/*", lambda route: route.continue_() if route.request.url.startswith("file:")
             else route.abort())  # fmt: skip
    pg.goto(page.as_uri())
    pg.wait_for_function("window.viewReady === true", timeout=20000)
    assert not errors, errors
    assert requests == [page.as_uri()], requests  # nothing but the file itself
    stats = pg.evaluate("window.viewPage.stats()")
    assert stats["readyMs"] < 15000 and stats["renders"] >= 1

    # non-blank: the robot covers pixels that the empty scene does not
    full = _pixels(pg.evaluate("window.viewPage.image()"))
    empty = _pixels(
        pg.evaluate("""() => { const v = window.viewPage.viewer;
        const o = v.scene_tree.find(['meshcat']).object; o.visible = false;
        const img = v.capture_image(); o.visible = true; return img; }""")
    )
    robot_px = (np.abs(full - empty).sum(axis=2) > 30).mean()
    assert robot_px > 0.01, robot_px
    assert full[..., :3].std() > 5

    # the slider moves the robot: a hand link and the picture change
    n = pg.evaluate("window.viewPage.frames")
    talos = robot_named("talos")
    hand = talos.frame("arm_right_7_link").body
    pg.evaluate("window.viewPage.setFrame(0)")
    p0 = np.array(pg.evaluate(f"window.viewPage.bodyPosition({hand})"))
    img0 = _pixels(pg.evaluate("window.viewPage.image()"))
    slider = pg.locator("#slider")
    slider.focus()
    slider.fill(str(n - 1))  # an input event, as a user's drag
    assert pg.evaluate("window.viewPage.frame()") == n - 1
    p1 = np.array(pg.evaluate(f"window.viewPage.bodyPosition({hand})"))
    img1 = _pixels(pg.evaluate("window.viewPage.image()"))
    assert np.linalg.norm(p1 - p0) > 1e-4, (p0, p1)
    assert (np.abs(img1 - img0).sum(axis=2) > 30).sum() > 50
    # the page poses the hand where the project's kinematics put it at that sample
    log = read_log(page.parent / "log.npz", talos)
    k = int(pg.evaluate(f"window.viewPage.sample({n - 1})"))
    R, P = body_poses_world(talos, log.q[k : k + 1], log.base_quaternion[k : k + 1],
                            log.base_position[k : k + 1])  # fmt: skip
    np.testing.assert_allclose(p1, P[0, hand], atol=1e-5)

    # the contact markers and the readout follow the slider (the force acts at the end)
    assert "truth: arm_right_1_link" in pg.locator("#readout").inner_text()
    # playing advances time
    pg.evaluate("window.viewPage.setFrame(0); window.viewPage.play()")
    pg.wait_for_timeout(600)
    assert pg.evaluate("window.viewPage.time()") > 0.05
    pg.evaluate("window.viewPage.pause()")
    ctx.close()


# ---------------------------------------------------------------------------- bad inputs
def _other_log(files: dict[str, Path], tmp: Path) -> Path:
    log = read_log(files["log"]).to_dict()
    T = len(log["time"]) - 10
    short = {k: (v[:T] if np.ndim(v) and len(v) == T + 10 else v) for k, v in log.items()}
    write_log(tmp / "short.npz", short)
    return tmp / "short.npz"


def test_bad_inputs(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log, est = str(files["log"]), str(files["est"])
    out = tmp_path / "v.html"
    shifted = read_estimate(files["est"])
    shifted["time"] = shifted["time"] + 0.5
    write_estimate(tmp_path / "shifted.npz", shifted)
    other_joints = dict(read_estimate(files["est"]))
    other_joints["joint_names"] = other_joints["joint_names"].copy()
    other_joints["joint_names"][3] = "not_a_joint"
    write_estimate(tmp_path / "joints.npz", other_joints)
    missing = {k: v for k, v in read_estimate(files["est"]).items() if k != "r_int"}
    with open(tmp_path / "missing.npz", "wb") as f:
        np.savez(f, **missing)
    cases = [
        (
            [_other_log(files, tmp_path).as_posix(), "--estimate", est],
            "not an estimate of this log",
        ),
        ([log, "--estimate", str(tmp_path / "shifted.npz")], "its time at sample 0"),
        ([log, "--estimate", str(tmp_path / "joints.npz")], "'not_a_joint' is not a joint"),
        ([log, "--estimate", str(tmp_path / "missing.npz")], "missing key 'r_int'"),
        ([log, "--estimate", str(tmp_path / "none.npz")], "estimate file not found"),
        ([est, "--estimate", est], "missing key"),
    ]
    for args, message in cases:
        rc, _, err = _run(["view", *args, "--robot", "talos", "--out", str(out)], capsys)
        _user_error(rc, err, message)
        assert not out.exists()
        assert not list(tmp_path.glob(".v.html.*"))  # no temporary file left behind
    rc, _, err = _run(["view", log, "--estimate", est, "--robot", "g1", "--out", str(out)], capsys)
    _user_error(rc, err, "is not a joint of robot 'g1'")
    rc, _, err = _run(["view", log, "--estimate", est, "--robot", "talos", "--out", log], capsys)
    _user_error(rc, err, "is the input file")
    rc, _, err = _run(["view", log, "--estimate", est, "--robot", "talos", "--out", str(out),
                       "--rate", "0"], capsys)  # fmt: skip
    _user_error(rc, err, "positive")
    assert not out.exists()


def test_python_call_and_demo_section(files: dict[str, Path], tmp_path: Path) -> None:
    robot = robot_named("talos")
    log = read_log(files["log"], robot)
    est = read_estimate(files["est"], robot)
    s = view.write_view(robot, log, est, tmp_path / "a" / "v.html", rate=30, max_faces=5000)
    assert s.path.is_file() and s.frames == int(DURATION * 30) + 1 and s.meshes.faces_out < 11000
    with pytest.raises(ContactResidualsError, match="rate"):
        view.write_view(robot, log, est, tmp_path / "b.html", rate=-1.0)
    assert not (tmp_path / "b.html").exists()
    # the demo's section: an estimate without localization, localized at the frames
    plain = {k: v for k, v in est.items() if not k.startswith("contact_")}
    ctx = types.SimpleNamespace(robot=robot, robot_name="talos", log=log, estimate=plain,
                                out_dir=tmp_path)  # fmt: skip
    res = view.report_section(ctx)
    assert res["pages"][0][0] == "view.html" and (tmp_path / "view.html").is_file()
    assert res["metrics"]["frames"] == int(DURATION * view.VIEW_RATE) + 1


def test_log_without_base_state_is_posed_by_the_estimated_base(tmp_path: Path) -> None:
    """An IMU-only log (no base_* keys) is drawn with the estimate's estimated base state; an
    estimate without one gets the one-line error."""
    from contact_residuals.sim import load_scenario, simulate

    talos = robot_named("talos")
    sc = load_scenario("talos-imu-standing").with_(duration=0.4)
    log_path, est_path = tmp_path / "imu.npz", tmp_path / "est.npz"
    write_log(log_path, simulate(sc, robot=talos))
    assert main(["estimate", str(log_path), "--robot", "talos", "--out", str(est_path),
                 "--no-classical", "--no-progress"]) == 0  # fmt: skip
    log, est = read_log(log_path, talos), read_estimate(est_path, talos)
    assert not log.base_given and "base_quaternion" in est
    summary = view.write_view(talos, log, est, tmp_path / "v.html", max_faces=2000)
    assert summary.path.is_file()
    for key in (
        "base_quaternion",
        "base_angular_velocity",
        "base_linear_velocity",
        "base_position",
    ):
        est.pop(key)
    with pytest.raises(ContactResidualsError, match="no base state"):
        view.write_view(talos, log, est, tmp_path / "w.html", max_faces=2000)
    assert not (tmp_path / "w.html").exists()


def test_view_shows_the_causal_residuals_of_a_smoothed_estimate() -> None:
    """``view --residuals causal``: the r_*_causal keys stand in for r_*; an estimate without
    them is refused with a one-line error."""
    from contact_residuals.errors import ContactResidualsError
    from contact_residuals.experiments.view import with_residuals

    T = 5
    est = {k: np.full((T, 3), 1.0) for k in ("r_ext_force", "r_ext_moment")}
    est["r_int"] = np.ones((T, 2))
    assert with_residuals(est, "estimate") is est
    with pytest.raises(ContactResidualsError, match="not smoothed"):
        with_residuals(est, "causal")
    est.update({f"{k}_causal": 2.0 * est[k] for k in ("r_int", "r_ext_force", "r_ext_moment")})
    shown = with_residuals(est, "causal")
    for k in ("r_int", "r_ext_force", "r_ext_moment"):
        np.testing.assert_array_equal(shown[k], 2.0 * est[k])


def test_view_of_a_log_whose_rows_the_clock_model_re_timed(tmp_path: Path) -> None:
    """A log whose rows arrived late in bursts: ``estimate`` replaces the stamps with the
    clock model's times (metadata ``clock``); ``view`` re-times the log the same way
    instead of refusing the estimate as another log's, and still refuses a real mismatch."""
    from dataclasses import replace

    from test_io_clock import _late_stream

    from contact_residuals.sim import load_scenario, simulate

    talos = robot_named("talos")
    sim = simulate(load_scenario("talos-imu-standing").with_(duration=4.0), robot=talos)
    T = len(sim["time"])
    sub = {
        k: (v[::10] if isinstance(v, np.ndarray) and v.shape[:1] == (T,) else v)
        for k, v in sim.items()
    }  # fmt: skip  (100 Hz, as a real logger)
    lg = log_from_dict(sub, talos)
    s, _ = _late_stream(np.random.default_rng(2), len(lg), 1e7)
    log_path, est_path = tmp_path / "late.npz", tmp_path / "est.npz"
    write_log(log_path, replace(lg, time=(s - s[0]) * 1e-9))
    assert main(["estimate", str(log_path), "--robot", "talos", "--out", str(est_path),
                 "--no-classical", "--no-progress"]) == 0  # fmt: skip
    log, est = read_log(log_path, talos), read_estimate(est_path, talos)
    assert str(est["metadata"][()]).count("late deliveries") == 1
    assert not np.allclose(est["time"], log.time)
    summary = view.write_view(talos, log, est, tmp_path / "v.html", max_faces=2000)
    assert summary.path.is_file()
    est["time"] = est["time"] + 0.5
    with pytest.raises(ContactResidualsError, match="not an estimate of this log"):
        view.write_view(talos, log, est, tmp_path / "w.html", max_faces=2000)

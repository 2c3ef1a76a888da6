"""An interactive 3-D view of an estimate, as one offline HTML file (``contact-residuals view``).

The page shows the robot's visual meshes posed at every frame (the log decimated to
``rate`` frames per second), each link coloured from grey to red by its joint's |r_int|
relative to the largest |r_int| of the log (the paper's Figs. 5-6 colouring), the localized
contact point with its estimated force, the external-residual wrench r_ext at the base, the
feet's F/T forces and, when the log has ground truth, the true contact points and forces;
below it, plots of the contact force, the detection flag and the internal residual of the
joints that feel the most, with a cursor that follows the time slider (play/pause, speed).

The renderer is MeshCat's three.js viewer (:mod:`view_scene`), inlined from the installed
``meshcat`` package: the file opens from disk with no network. The page script
(``view_page/view.js``) poses the scene nodes from the embedded frame data.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import json
import os
import re
import time as _time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.kinematics import body_poses_world
from contact_residuals.dynamics.model import RobotModel, load_robot
from contact_residuals.errors import ContactResidualsError
from contact_residuals.experiments.view_scene import (
    Marker,
    MeshStats,
    meshcat_bundle,
    robot_body_meshes,
    scene_commands,
)
from contact_residuals.io.estimate import LOCALIZATION_KEYS, read_estimate, validate_estimate
from contact_residuals.io.files import atomic_output, check_output_path, one_line
from contact_residuals.io.log import RobotLog, log_from_dict, read_log

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]

__all__ = [
    "ViewSummary",
    "view_html",
    "write_view",
    "with_residuals",
    "view_files",
    "check_estimate_of_log",
    "frame_samples",
    "plot_samples",
    "report_section",
    "VIEW_RATE",
    "MAX_FACES",
]

#: Frames per second of the view (the log is decimated to it).
VIEW_RATE = 50.0
#: Triangle budget of the robot's meshes.
MAX_FACES = 12000
#: Samples per plotted series.
PLOT_POINTS = 2000
#: Joints whose internal residual is plotted (the largest |r_int|).
TOP_JOINTS = 4
#: Longest arrow, as a fraction of the robot's height.
ARROW_FRACTION = 0.3
ROBOT_RGB = (0.74, 0.74, 0.77)
HOT_RGB = (0.95, 0.06, 0.05)
COLORS = {
    "estimate": 0x1F6FEB,
    "truth": 0x1A9E3A,
    "r_ext_force": 0xF08C00,
    "r_ext_moment": 0x8E44AD,
    "ft": 0x00A3B4,
    "foot": 0x2E8B57,
}
PLOT_COLORS = ["#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22"]
_PAGE_DIR = Path(__file__).with_name("view_page")


@dataclass(frozen=True)
class ViewSummary:
    """What :func:`write_view` wrote.

    Attributes:
        path: the HTML file.
        size_bytes: its size.
        frames: 3-D frames in the page.
        rate_hz: frames per second of log time.
        samples: samples of the log.
        meshes: triangle counts (before/after decimation).
        seconds: wall time of building and writing the page.
    """

    path: Path
    size_bytes: int
    frames: int
    rate_hz: float
    samples: int
    meshes: MeshStats
    seconds: float

    def text(self) -> str:
        m = self.meshes
        return (
            f"wrote {self.path} ({self.size_bytes / 1e6:.1f} MB; {self.frames} frames at "
            f"{self.rate_hz:g} Hz from {self.samples} samples; {m.faces_out} of {m.faces_in} "
            f"{m.source} triangles; {self.seconds:.1f} s)"
        )


# ---------------------------------------------------------------------------- inputs
def on_estimate_clock(log: RobotLog, estimate: Mapping[str, NDArray[Any]]) -> RobotLog:
    """The log with the sample times its estimate used: an estimate whose metadata says the
    rows' stamps were replaced by the clock model's times (``clock`` mode ``regular``,
    :func:`~contact_residuals.pipeline.estimate_file.with_clock`) gets the log re-timed the
    same way (the model is deterministic); other logs as they are."""
    from contact_residuals.pipeline.estimate_file import with_clock

    meta_raw = estimate.get("metadata")
    try:
        meta = json.loads(str(np.asarray(meta_raw)[()])) if meta_raw is not None else {}
    except (TypeError, ValueError):
        return log
    if not isinstance(meta, dict):
        return log
    clock = meta.get("clock")
    if not isinstance(clock, dict) or (clock.get("mode"), clock.get("topic")) != (
        "regular",
        "rows",
    ):
        return log
    options = meta.get("options")
    asked = options.get("clock") if isinstance(options, dict) else None
    return with_clock(log, asked if asked in ("auto", "regular") else "auto")


def check_estimate_of_log(
    log: RobotLog, estimate: Mapping[str, NDArray[Any]], what: str = "estimate"
) -> None:
    """Refuse an estimate computed from another log (its time stamps differ).

    Raises:
        ContactResidualsError: different sample count, or a time stamp off by more than a
            thousandth of the sampling period.
    """
    t_log = np.asarray(log.time, dtype=float)
    t_est = np.asarray(estimate["time"], dtype=float)
    if t_est.shape != t_log.shape:
        raise ContactResidualsError(
            f"{what} is not an estimate of this log: it has {t_est.shape[0]} samples "
            f"({t_est[0]:g} to {t_est[-1]:g} s), the log {t_log.shape[0]} "
            f"({t_log[0]:g} to {t_log[-1]:g} s)"
        )
    tol = 1e-9 + 1e-3 * (float(np.median(np.diff(t_log))) if len(t_log) > 1 else 0.0)
    off = np.flatnonzero(np.abs(t_est - t_log) > tol)
    if off.size:
        i = int(off[0])
        raise ContactResidualsError(
            f"{what} is not an estimate of this log: its time at sample {i} is "
            f"{t_est[i]:.6g} s, the log's {t_log[i]:.6g} s"
        )
    names = [str(s) for s in np.asarray(estimate["joint_names"]).reshape(-1)]
    if sorted(names) != sorted(log.joint_names):
        raise ContactResidualsError(f"{what} joint_names differ from the log's joint_names")


def _as_log(robot: RobotModel, log: RobotLog | Mapping[str, Any]) -> RobotLog:
    if isinstance(log, RobotLog):
        if tuple(log.joint_names) == tuple(robot.joint_names):
            return log
        log = log.to_dict()
    try:
        return log_from_dict(log, robot)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"log: {one_line(exc)}") from None


def _as_estimate(robot: RobotModel, estimate: Mapping[str, Any]) -> dict[str, NDArray[Any]]:
    try:
        return validate_estimate(estimate, robot)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"estimate: {one_line(exc)}") from None


def _with_estimated_base(log: RobotLog, estimate: Mapping[str, NDArray[Any]]) -> RobotLog:
    """A log without base state (IMU only) posed with the estimate's estimated base state."""
    if log.base_given:
        return log
    keys = ("base_quaternion", "base_angular_velocity", "base_linear_velocity", "base_position")
    if not all(k in estimate for k in keys):
        raise ContactResidualsError(
            "the log has no base state and the estimate carries none "
            "(estimate it with --base-state imu)"
        )
    return dataclasses.replace(
        log,
        base_quaternion=np.asarray(estimate["base_quaternion"], dtype=float),
        base_angular_velocity=np.asarray(estimate["base_angular_velocity"], dtype=float),
        base_linear_velocity=np.asarray(estimate["base_linear_velocity"], dtype=float),
        base_position=np.asarray(estimate["base_position"], dtype=float),
        base_given=True,
    )


def _base_position(log: RobotLog, estimate: Mapping[str, NDArray[Any]]) -> Array:
    if log.base_position is not None:
        return np.asarray(log.base_position, dtype=float)
    for source in (log.truth.get("truth_base_position"), estimate.get("base_position")):
        if source is not None and np.shape(source) == (len(log), 3):
            return np.asarray(source, dtype=float)
    return np.zeros((len(log), 3))


# ---------------------------------------------------------------------------- frame data
class _Blob:
    """Float32 arrays packed one after the other; the page reads them by name."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.index: dict[str, list[int]] = {}
        self.offset = 0

    def add(self, name: str, a: Any) -> str:
        x = np.ascontiguousarray(np.asarray(a, dtype=np.float32))
        self.index[name] = [self.offset, int(x.size)]
        self.parts.append(x.tobytes())
        self.offset += int(x.size)
        return name

    def base64(self) -> str:
        return base64.b64encode(b"".join(self.parts)).decode("ascii")


def frame_samples(time: Array, rate: float) -> NDArray[np.int64]:
    """Indices of the samples nearest to a ``rate`` grid over the log (no duplicates)."""
    t = np.arange(time[0], time[-1] + 0.5 / rate, 1.0 / rate)
    k = np.rint(np.interp(t, time, np.arange(len(time)))).astype(np.int64)
    return np.unique(np.clip(k, 0, len(time) - 1))


def plot_samples(T: int) -> NDArray[np.int64]:
    """Indices of the samples the plots show (at most :data:`PLOT_POINTS`, evenly spread)."""
    return np.unique(np.rint(np.linspace(0, T - 1, min(T, PLOT_POINTS))).astype(np.int64))


def _rotations_to_quaternions(R: Array) -> Array:
    """(…, 3, 3) rotations → (…, 4) quaternions (x, y, z, w)."""
    from scipy.spatial.transform import Rotation

    flat = R.reshape(-1, 3, 3)
    return np.asarray(Rotation.from_matrix(flat).as_quat()).reshape(*R.shape[:-2], 4)


def _arrow_scale(vectors: list[Array], length: float) -> float:
    """Metres per unit so that the largest vector is ``length`` long (0 when all vanish)."""
    norms = [np.linalg.norm(v, axis=-1) for v in vectors if np.size(v)]
    top = max((float(np.nanmax(n)) for n in norms if np.isfinite(n).any()), default=0.0)
    return length / top if top > 0 else 0.0


def _frame_point(
    robot: RobotModel, R: Array, P: Array, frame: str, local: Array | None = None
) -> tuple[Array, Array]:
    """World origin (F, 3) and orientation (F, 3, 3) of a URDF frame, or of a point in it."""
    fr = robot.frame(frame)
    world_R_frame = R[:, fr.body] @ fr.body_R_frame
    p = P[:, fr.body] + R[:, fr.body] @ fr.body_p_frame
    if local is not None:
        p = p + world_R_frame @ np.asarray(local, dtype=float)
    return p, world_R_frame


def _nan_where(x: Array, hide: NDArray[np.bool_]) -> Array:
    out = np.array(x, dtype=float)
    out[hide] = np.nan
    return out


def _view_data(
    robot: RobotModel,
    log: RobotLog,
    est: Mapping[str, NDArray[Any]],
    rate: float,
    max_faces: int | None,
    title: str,
) -> tuple[dict[str, Any], _Blob, bytes, MeshStats]:
    time = np.asarray(log.time, dtype=float)
    T = len(time)
    k = frame_samples(time, rate)
    nb = robot.n + 1
    R, P = body_poses_world(robot, log.q[k], log.base_quaternion[k], _base_position(log, est)[k])
    blob = _Blob()
    meshes, stats = robot_body_meshes(robot, max_faces)
    pose = np.concatenate([P, _rotations_to_quaternions(R)], axis=-1)  # (F, nb, 7)
    blob.add("pose", pose)
    z = P[0, :, 2]
    height = max(0.3, float(z.max() - min(0.0, z.min())))
    length = ARROW_FRACTION * height

    # links coloured by their joint's |r_int| (share of the log's largest |r_int|)
    r_int = np.asarray(est["r_int"], dtype=float)
    r_max = float(np.abs(r_int).max()) if r_int.size else 0.0
    heat = np.zeros((len(k), nb))
    if r_max > 0:
        heat[:, 1:] = np.clip(np.abs(r_int[k]) / r_max, 0.0, 1.0)
    blob.add("heat", heat)

    markers: list[Marker] = []
    arrows: list[dict[str, Any]] = []
    points: list[dict[str, Any]] = []
    contact_vectors: list[Array] = [np.asarray(est["r_ext_force"])]

    # the estimate's contact
    has_loc = all(key in est for key in LOCALIZATION_KEYS)
    est_links: list[str] = [""]
    if has_loc:
        det = np.asarray(est["contact_detected"], dtype=bool)[k]
        pt = np.asarray(est["contact_point_world"], dtype=float)[k]
        fo = np.asarray(est["contact_force_world"], dtype=float)[k]
        hide = ~det | ~np.isfinite(pt).all(axis=1) | ~np.isfinite(fo).all(axis=1)
        pt, fo = _nan_where(pt, hide), _nan_where(fo, hide)
        contact_vectors.append(fo)
        link = np.asarray(est["contact_link"]).astype(str)[k]
        est_links = ["", *sorted(set(link.tolist()) - {""})]
        code = np.array([est_links.index(s) for s in link.tolist()], dtype=float)
        blob.add("est_link", code)
        blob.add("est_detected", det)
        markers += [
            Marker("est_point", "point", COLORS["estimate"], 0.022),
            Marker("est_force", "arrow", COLORS["estimate"], 0.009),
        ]
        points.append({"name": "est_point", "at": blob.add("est_point", pt)})
        arrows.append(
            {"name": "est_force", "at": "est_point", "vec": blob.add("est_force", fo),
             "tip": True, "unit": "contact"}
        )  # fmt: skip

    # the truth's contacts
    truth_links = [str(s) for s in np.asarray(log.truth.get("truth_contact_links", [])).ravel()]
    truth_ok = (
        bool(truth_links)
        and "truth_contact_points_local" in log.truth
        and "truth_contact_forces_world" in log.truth
    )
    if truth_ok:
        local = np.asarray(log.truth["truth_contact_points_local"], dtype=float)
        fw = np.asarray(log.truth["truth_contact_forces_world"], dtype=float)
        for j, lk in enumerate(truth_links):
            if lk not in robot.frames:
                raise ContactResidualsError(
                    f"log: truth_contact_links[{j}] {lk!r} is not a frame of robot {robot.name!r}"
                )
            p, _ = _frame_point(robot, R, P, lk, local[j])
            f = fw[k, j]
            off = np.linalg.norm(f, axis=1) < 1e-9
            p, f = _nan_where(p, off), _nan_where(f, off)
            contact_vectors.append(f)
            markers += [
                Marker(f"truth_point_{j}", "point", COLORS["truth"], 0.018),
                Marker(f"truth_force_{j}", "arrow", COLORS["truth"], 0.007),
            ]
            points.append({"name": f"truth_point_{j}", "at": blob.add(f"truth_point_{j}", p)})
            arrows.append(
                {"name": f"truth_force_{j}", "at": f"truth_point_{j}",
                 "vec": blob.add(f"truth_force_{j}", f), "tip": True, "unit": "contact"}
            )  # fmt: skip

    # r_ext at the base (F0 → world), F/T forces at their sensors (sensor frame → world)
    world_R_base = R[:, 0]
    base_origin = blob.add("base_origin", P[:, 0])
    f_ext = np.einsum("fab,fb->fa", world_R_base, np.asarray(est["r_ext_force"])[k])
    m_ext = np.einsum("fab,fb->fa", world_R_base, np.asarray(est["r_ext_moment"])[k])
    markers += [
        Marker("r_ext_force", "arrow", COLORS["r_ext_force"], 0.009),
        Marker("r_ext_moment", "arrow", COLORS["r_ext_moment"], 0.009),
    ]
    arrows += [
        {"name": "r_ext_force", "at": base_origin, "vec": blob.add("r_ext_force", f_ext),
         "tip": False, "unit": "contact"},
        {"name": "r_ext_moment", "at": base_origin, "vec": blob.add("r_ext_moment", m_ext),
         "tip": False, "unit": "moment"},
    ]  # fmt: skip
    ft_vectors = []
    for j, frame in enumerate(log.ft_frames):
        p, world_R_sensor = _frame_point(robot, R, P, frame)
        f = np.einsum("fab,fb->fa", world_R_sensor, np.asarray(log.ft_force)[k, j])
        ft_vectors.append(f)
        markers.append(Marker(f"ft_{j}", "arrow", COLORS["ft"], 0.008))
        arrows.append(
            {"name": f"ft_{j}", "at": blob.add(f"ft_origin_{j}", p),
             "vec": blob.add(f"ft_{j}", f), "tip": False, "unit": "ft"}
        )  # fmt: skip
    if "foot_forces_world" in est and "foot_frames" in est:  # estimated feet (no F/T)
        for j, frame in enumerate(np.asarray(est["foot_frames"]).astype(str)):
            p, _ = _frame_point(robot, R, P, str(frame))
            f = np.asarray(est["foot_forces_world"], dtype=float)[k, j]
            ft_vectors.append(f)
            markers.append(Marker(f"foot_{j}", "arrow", COLORS["foot"], 0.008))
            arrows.append(
                {"name": f"foot_{j}", "at": blob.add(f"foot_origin_{j}", p),
                 "vec": blob.add(f"foot_{j}", f), "tip": False, "unit": "ft"}
            )  # fmt: skip
    scales = {
        "contact": _arrow_scale(contact_vectors, length),
        "moment": _arrow_scale([m_ext], length),
        "ft": _arrow_scale(ft_vectors, length),
    }

    plots = _plots(robot, log, est, blob, has_loc, truth_ok, truth_links)
    meta = {
        "title": title,
        "robot": robot.name,
        "bodies": [m.body for m in meshes],
        "nbodies": nb,
        "frames": int(len(k)),
        "frame_time": blob.add("frame_time", time[k]),
        "frame_sample": blob.add("frame_sample", k),
        "rate": rate,
        "samples": T,
        "index": blob.index,
        "points": points,
        "arrows": arrows,
        "scales": scales,
        "est_links": est_links,
        "has_localization": has_loc,
        "has_truth": truth_ok,
        "truth_links": truth_links,
        "ft_frames": list(log.ft_frames),
        "foot_frames": [str(f) for f in np.asarray(est.get("foot_frames", []))],
        "r_int_max": r_max,
        "robot_rgb": ROBOT_RGB,
        "hot_rgb": HOT_RGB,
        "colors": {key: f"#{c:06x}" for key, c in COLORS.items()},
        "camera_target": [float(P[0, 0, 0]), float(P[0, 0, 1]), 0.55 * height],
        "height": height,
        "plots": plots,
        "meshes": {
            "source": stats.source,
            "geometries": stats.geometries,
            "faces_in": stats.faces_in,
            "faces_out": stats.faces_out,
        },
    }
    commands = scene_commands(meshes, markers, ROBOT_RGB)
    return meta, blob, commands, stats


def _plots(
    robot: RobotModel,
    log: RobotLog,
    est: Mapping[str, NDArray[Any]],
    blob: _Blob,
    has_loc: bool,
    truth_ok: bool,
    truth_links: list[str],
) -> list[dict[str, Any]]:
    """The plots under the 3-D view: series decimated to :data:`PLOT_POINTS` samples."""
    time = np.asarray(log.time, dtype=float)
    T = len(time)
    idx = plot_samples(T)
    blob.add("plot_time", time[idx])
    c = COLORS
    force: list[dict[str, Any]] = []
    flag: list[dict[str, Any]] = []
    fext = np.linalg.norm(np.asarray(est["r_ext_force"])[idx], axis=1)
    force.append(_series(blob, "p_fext", fext, "|r_ext force|", c["r_ext_force"], width=1.0))
    if has_loc:
        f = np.linalg.norm(np.asarray(est["contact_force_world"])[idx], axis=1)
        force.append(_series(blob, "p_fest", f, "estimated |f|", c["estimate"], width=2.0))
        det = np.asarray(est["contact_detected"], dtype=float)[idx]
        flag.append(_series(blob, "p_det", det, "detected", c["estimate"], width=2.0))
    if truth_ok:
        fw = np.asarray(log.truth["truth_contact_forces_world"], dtype=float)[idx]
        for j, lk in enumerate(truth_links):
            fj = np.linalg.norm(fw[:, j], axis=1)
            force.append(
                _series(blob, f"p_ftrue_{j}", fj, f"true |f| ({lk})", c["truth"], dash=True)
            )
        active = (np.linalg.norm(fw, axis=2) > 1e-9).any(axis=1).astype(float)
        flag.append(_series(blob, "p_active", active, "true contact", c["truth"], dash=True))
    r_int = np.asarray(est["r_int"], dtype=float)
    order: list[int] = []
    if r_int.size:
        order = [int(j) for j in np.argsort(-np.abs(r_int).max(axis=0))[:TOP_JOINTS]]
    tau = log.truth.get("truth_tau_int")
    joints: list[dict[str, Any]] = []
    for i, j in enumerate(order):
        name = robot.joint_names[int(j)]
        color = PLOT_COLORS[i % len(PLOT_COLORS)]
        joints.append(_series(blob, f"p_rint_{j}", r_int[idx, j], name, color, width=1.6))
        if tau is not None and np.shape(tau) == r_int.shape:
            joints.append(
                _series(blob, f"p_tau_{j}", np.asarray(tau)[idx, j], f"true ({name})", color,
                        dash=True, width=1.0, legend=False)
            )  # fmt: skip
    plots: list[dict[str, Any]] = [
        {"id": "force", "title": "contact force", "unit": "N", "series": force},
        {"id": "flag", "title": "detection", "unit": "", "series": flag, "ymin": -0.1,
         "ymax": 1.1, "height": 70},
        {"id": "rint", "title": "internal residual r_int (largest joints)", "unit": "N·m",
         "series": joints},
    ]  # fmt: skip
    return [p for p in plots if p["series"]]


def _series(
    blob: _Blob,
    key: str,
    y: Array,
    label: str,
    color: int | str,
    *,
    dash: bool = False,
    width: float = 1.3,
    legend: bool = True,
) -> dict[str, Any]:
    col = f"#{color:06x}" if isinstance(color, int) else color
    return {"y": blob.add(key, y), "label": label, "color": col, "dash": dash, "width": width,
            "legend": legend}  # fmt: skip


# ---------------------------------------------------------------------------- page
def _script_json(value: Any) -> str:
    """JSON for a ``<script type="application/json">`` element (no ``</`` inside)."""
    return json.dumps(value, allow_nan=False).replace("</", "<\\/")


def view_html(
    robot: RobotModel,
    log: RobotLog | Mapping[str, Any],
    estimate: Mapping[str, Any],
    *,
    rate: float = VIEW_RATE,
    max_faces: int | None = MAX_FACES,
    title: str | None = None,
) -> tuple[str, dict[str, Any]]:
    """The view page (one self-contained HTML document) of a log and its estimate.

    Args:
        robot: the robot model.
        log: the robot log (:class:`RobotLog` or key → array; validated, joints reordered
            by name into the robot's order).
        estimate: its estimate (DESIGN.md "Estimate"; validated the same way). Without the
            localization keys the page shows no estimated contact point.
        rate: frames per second of log time (the log is decimated to it; 30-60 plays
            smoothly).
        max_faces: triangle budget of the robot (meshes are decimated to it; None: all).
        title: the page title.

    Returns:
        The HTML text and the page's metadata (frames, mesh statistics, scales).

    Raises:
        ContactResidualsError: invalid log or estimate, an estimate of another log (time or
            joint names differ), unknown frames, missing meshes or a bad ``rate``.
    """
    if not (np.isfinite(rate) and rate > 0):
        raise ContactResidualsError(f"rate must be a positive number of frames/s, got {rate}")
    if max_faces is not None and max_faces < 100:
        raise ContactResidualsError(f"max_faces must be at least 100, got {max_faces}")
    est = _as_estimate(robot, estimate)
    lg = on_estimate_clock(_as_log(robot, log), est)
    check_estimate_of_log(lg, est)
    lg = _with_estimated_base(lg, est)
    title = title or f"{robot.name}: contact estimate, 3-D view"
    meta, blob, commands, _ = _view_data(robot, lg, est, float(rate), max_faces, title)
    css = (_PAGE_DIR / "view.css").read_text(encoding="utf-8")
    script = (_PAGE_DIR / "view.js").read_text(encoding="utf-8")
    page = (_PAGE_DIR / "view.html").read_text(encoding="utf-8")
    m = meta["meshes"]
    note = (
        f"{meta['frames']} frames at {rate:g} Hz from {meta['samples']} samples; "
        f"{m['faces_out']} of {m['faces_in']} {m['source']} mesh triangles"
    )
    replacements = {
        "{{TITLE}}": html.escape(title),
        "{{NOTE}}": html.escape(note),
        "{{CSS}}": css,
        "{{MESHCAT}}": meshcat_bundle(),
        "{{SCENE}}": base64.b64encode(commands).decode("ascii"),
        "{{META}}": _script_json(meta),
        "{{DATA}}": blob.base64(),
        "{{SCRIPT}}": script,
    }
    # one pass, so that no inserted text is scanned for placeholders
    page = re.sub(r"\{\{[A-Z]+\}\}", lambda m: replacements[m.group(0)], page)
    return page, meta


def write_view(
    robot: RobotModel,
    log: RobotLog | Mapping[str, Any],
    estimate: Mapping[str, Any],
    out: PathLike,
    **options: Any,
) -> ViewSummary:
    """Write the view page of a log and its estimate to ``out`` (atomically).

    Args:
        robot, log, estimate, options: see :func:`view_html`.
        out: the HTML file (its folder is created).

    Returns:
        What was written.

    Raises:
        ContactResidualsError: see :func:`view_html`; nothing is written then.
    """
    t0 = _time.perf_counter()
    path = check_output_path(out)
    text, meta = view_html(robot, log, estimate, **options)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    m = meta["meshes"]
    return ViewSummary(
        path=path,
        size_bytes=path.stat().st_size,
        frames=int(meta["frames"]),
        rate_hz=float(meta["rate"]),
        samples=int(meta["samples"]),
        meshes=MeshStats(m["source"], m["geometries"], m["faces_in"], m["faces_out"]),
        seconds=_time.perf_counter() - t0,
    )


def with_residuals(estimate: dict[str, Any], which: str) -> dict[str, Any]:
    """The estimate showing its ``"estimate"`` residuals (smoothed in a two-sided estimate)
    or its ``"causal"`` ones (``r_*_causal`` of ``estimate --smooth``: what a controller
    sees) as ``r_int``, ``r_ext_force``, ``r_ext_moment``."""
    if which == "estimate":
        return estimate
    if which != "causal":
        raise ContactResidualsError(f"residuals must be 'estimate' or 'causal', got {which!r}")
    keys = ("r_int", "r_ext_force", "r_ext_moment")
    if any(f"{k}_causal" not in estimate for k in keys):
        raise ContactResidualsError(
            "the estimate has no causal residuals (r_int_causal, ...): it is not smoothed "
            "(estimate --smooth)"
        )
    out = dict(estimate)
    out.update({k: estimate[f"{k}_causal"] for k in keys})
    return out


def view_files(
    log_path: PathLike,
    estimate_path: PathLike,
    robot: str | RobotModel,
    out: PathLike,
    residuals: str = "estimate",
    **options: Any,
) -> ViewSummary:
    """``contact-residuals view``: read a log and its estimate, write the view page.

    Args:
        log_path: the robot log (``.npz``).
        estimate_path: its estimate (``.npz``, from ``estimate``; ``--localize`` for the
            contact point).
        robot: a bundled robot name, a URDF path, or a model.
        out: the HTML file.
        residuals: ``"estimate"`` (the file's r_int, r_ext_*: smoothed in a two-sided
            estimate) or ``"causal"`` (its ``r_*_causal``, :func:`with_residuals`).
        options: see :func:`view_html`.

    Raises:
        ContactResidualsError: one line naming the file and the problem; nothing is written.
    """
    path = check_output_path(out, [log_path, estimate_path])
    model = robot if isinstance(robot, RobotModel) else load_robot(robot)
    log = read_log(log_path, model)
    est = read_estimate(estimate_path, model)
    try:
        est = with_residuals(est, residuals)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"estimate {estimate_path}: {one_line(exc)}") from None
    log = on_estimate_clock(log, est)
    try:
        check_estimate_of_log(log, est, f"estimate {estimate_path}")
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"{one_line(exc)} (log {log_path})") from None
    options.setdefault(
        "title", f"{model.name}: {Path(estimate_path).name} on {Path(log_path).name}"
    )
    return write_view(model, log, est, path, **options)


# ---------------------------------------------------------------------------- demo section
def report_section(ctx: Any) -> dict[str, Any]:
    """The demo report's 3-D view (``view.html`` beside ``index.html``).

    The demo's estimate has no localization: the contact is detected on the whole log and
    localized at the samples the page shows only (its frames and plot points,
    ``localize_log(samples=...)``).
    """
    from contact_residuals.contacts.log_localization import localize_log

    est = dict(ctx.estimate)
    if not all(key in est for key in LOCALIZATION_KEYS):
        time = np.asarray(ctx.log.time, dtype=float)
        shown = np.union1d(frame_samples(time, VIEW_RATE), plot_samples(len(time)))
        est.update(localize_log(ctx.robot, ctx.log, est, samples=shown))
    summary = write_view(
        ctx.robot,
        ctx.log,
        est,
        Path(ctx.out_dir) / "view.html",
        title=f"{ctx.robot_name}: demo, interactive 3-D view",
    )
    m = summary.meshes
    return {
        "title": "Interactive 3-D view",
        "text": (
            "The robot posed at every frame, links reddened by their joint's |r_int|, the "
            "localized contact and its force (blue), the applied force (green), r_ext at the "
            "base (orange force, purple moment), the feet's F/T forces (teal); plots follow "
            "the slider. Offline: one HTML file."
        ),
        "pages": [("view.html", summary.text().replace(f"wrote {summary.path} ", ""))],
        "metrics": {
            "file": "view.html",
            "size_MB": summary.size_bytes / 1e6,
            "frames": summary.frames,
            "rate_Hz": summary.rate_hz,
            "triangles": m.faces_out,
            "triangles_source": m.faces_in,
            "seconds": summary.seconds,
        },
    }

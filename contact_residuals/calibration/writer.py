"""Write a calibrated robot directory (DESIGN.md): ``robot.urdf`` + ``calibration.toml``.

``robot.urdf`` is the nominal URDF with

* each moving body's identified inertial on the link that names the body (the root link or
  the joint's child link, whose frame is the body frame); the inertials of fixed links merged
  into that body are removed (the model merges them the same way, so the body is unchanged);
* ``<dynamics damping="viscous" friction="coulomb"/>`` on every actuated joint;
* every mesh ``filename`` resolved to an absolute path (the file no longer lives in its ROS
  package, so ``package://`` could not be found from it).

``calibration.toml`` holds the friction model, the F/T offsets per sensor (subtracted from
the measured wrenches) and the fit report. The directory is written to a temporary folder
beside the target and renamed into place, so a failure never leaves a partial directory.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from contact_residuals.calibration.consistency import inertia_from_params
from contact_residuals.calibration.identification import CalibrationResult, body_links
from contact_residuals.dynamics.calibrated import CALIBRATED_URDF, CALIBRATION_FILE
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.robot_files import resolve_package_uri
from contact_residuals.errors import ContactResidualsError

__all__ = ["calibrated_urdf", "calibration_toml", "write_calibration"]


def _fmt(x: float | np.floating) -> str:
    return repr(float(x))


def calibrated_urdf(result: CalibrationResult) -> str:
    """The text of ``robot.urdf`` (module docstring)."""
    robot = result.robot
    src = Path(robot.urdf_path)
    root = ET.parse(src).getroot()
    links = {lk.get("name", ""): lk for lk in root.findall("link")}
    names = body_links(robot)
    m, c, Ic = inertia_from_params(result.params)
    owner = {f.name: f.body for f in robot.frames.values() if f.kind == "link"}
    for lname, lk in links.items():
        b = owner.get(lname)
        if b is None:
            continue
        for e in lk.findall("inertial"):
            lk.remove(e)
        if names[b] != lname:
            continue
        ine = ET.Element("inertial")
        ET.SubElement(ine, "origin", xyz=" ".join(_fmt(v) for v in c[b]), rpy="0 0 0")
        ET.SubElement(ine, "mass", value=_fmt(m[b]))
        I = 0.5 * (Ic[b] + Ic[b].T)
        ET.SubElement(
            ine,
            "inertia",
            ixx=_fmt(I[0, 0]),
            ixy=_fmt(I[0, 1]),
            ixz=_fmt(I[0, 2]),
            iyy=_fmt(I[1, 1]),
            iyz=_fmt(I[1, 2]),
            izz=_fmt(I[2, 2]),
        )
        lk.insert(0, ine)
    joints = {j.get("name", ""): j for j in root.findall("joint")}
    for i, jn in enumerate(robot.joint_names):
        j = joints.get(jn)
        if j is None:
            continue
        for e in j.findall("dynamics"):
            j.remove(e)
        ET.SubElement(
            j, "dynamics", damping=_fmt(result.viscous[i]), friction=_fmt(result.coulomb[i])
        )
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename")
        if fn:
            try:
                mesh.set("filename", resolve_package_uri(fn, src))
            except ContactResidualsError:  # absent here (a visual mesh not shipped): kept as
                pass  # written, as the source URDF had it; the model does not need it
    ET.indent(root, space="  ")
    head = (
        '<?xml version="1.0"?>\n'
        f"<!-- calibrated by contact-residuals from {src} "
        f"({result.samples} samples, rank {result.rank}) -->\n"
    )
    return head + ET.tostring(root, encoding="unicode") + "\n"


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)


def _toml_list(a: Sequence[float] | np.ndarray) -> str:
    return "[" + ", ".join(_fmt(v) for v in np.asarray(a, dtype=float).reshape(-1)) + "]"


def _toml_key(s: str) -> str:
    ok = s.replace("_", "").replace("-", "").isalnum() and s.isascii()
    return s if ok else _toml_str(s)


def calibration_toml(result: CalibrationResult, logs: Sequence[str] = ()) -> str:
    """The text of ``calibration.toml``: robot, friction, F/T offsets, fit report."""
    robot: RobotModel = result.robot
    names = body_links(robot)
    out: list[str] = [
        "# Calibrated robot (contact-residuals calibrate). robot.urdf beside this file holds the",
        "# identified inertial parameters; the observers read friction and F/T offsets here.",
        "format = 1",
        f"created = {_toml_str(_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds'))}",
        f"logs = [{', '.join(_toml_str(str(x)) for x in logs)}]",
        "",
        "[robot]",
        f"name = {_toml_str(robot.name)}",
        f"source_urdf = {_toml_str(robot.urdf_path)}",
        f"srdf = {_toml_str(robot.srdf_path or '')}",
        f"feet = [{', '.join(_toml_str(f) for f in robot.feet if f)}]",
        f"foot_kind = {_toml_str(robot.foot_kind)}",
        f"foot_ft = {'true' if robot.foot_ft else 'false'}",
        f"base = {_toml_str('floating' if robot.floating else 'fixed')}",
        "",
        "[friction]",
        'model = "viscous * dq + coulomb * tanh(dq / velocity_scale)"',
        f"velocity_scale = {_fmt(result.velocity_scale)}",
        "",
        "[friction.joints]",
    ]
    for i, jn in enumerate(robot.joint_names):
        out.append(
            f"{_toml_key(jn)} = {{ viscous = {_fmt(result.viscous[i])}, "
            f"coulomb = {_fmt(result.coulomb[i])} }}"
        )
    for s, f in enumerate(result.ft_frames):
        out += [
            "",
            "[[ft_sensor]]  # offsets in the sensor frame, subtracted from the measured wrench",
            f"frame = {_toml_str(f)}",
            f"force_offset = {_toml_list(result.ft_force_offset[s])}",
            f"moment_offset = {_toml_list(result.ft_moment_offset[s])}",
        ]
    if result.armature is not None and result.torque_bias is not None:
        out += [
            "",
            "[drive]  # the drive train: momentum (M + diag(armature)) dq, tau - torque_bias",
            f"joints = [{', '.join(_toml_str(j) for j in robot.joint_names)}]",
            f"armature = {_toml_list(result.armature)}  # rotor inertia, kg m^2 (reflected)",
            f"torque_bias = {_toml_list(result.torque_bias)}  # N m",
        ]
        gains = result.extra.get("drive_gains")
        fit = result.extra.get("drive_gain_fit")
        if gains is not None:
            out.append(f"drive_gains = {_toml_list(gains)}  # N m / A, current -> torque")
        if fit is not None:  # calibration.drive_gains.DriveGainFit
            spread = [x if np.isfinite(x) else -1.0 for x in fit.spread]
            out += [
                f"read_gains = {_toml_list(fit.read_gains)}  # N m / A, the mapping's",
                f"fitted_gains = {_toml_list(np.nan_to_num(fit.fitted, nan=-1.0))}"
                "  # from target current and torque",
                f"gain_spread = {_toml_list(spread)}  # relative, over 10 s chunks (-1: none)",
                "gain_identified = ["
                + ", ".join("true" if d else "false" for d in fit.determined)
                + f"]  # spread <= {_fmt(fit.max_spread)}: fitted, else the mapping's",
            ]
    fl_b, fl_a = result.floor_before, result.floor_after
    n = robot.n
    nb0 = 6 if robot.floating else 0
    jb, ja = fl_b[nb0:], fl_a[nb0:]
    out += [
        "",
        "[fit]",
        'method = "integrated momentum equations (no accelerations), prior-scaled truncated '
        "least squares on the identifiable combinations, outlier windows dropped, "
        'log-Cholesky physical consistency"',
        f"window = {_fmt(result.window)}",
        f"samples = {result.samples}",
        f"windows_used = {result.windows_used}",
        f"windows_total = {result.windows_total}",
        f"parameters = {len(result.parameter_names)}",
        f"identifiable_combinations = {result.rank}",
        f"consistency_step = {'true' if result.consistency_step else 'false'}",
        f"joint_floor_rms_before = {_fmt(np.sqrt(np.mean(jb**2)) if n else 0.0)}",
        f"joint_floor_rms_after = {_fmt(np.sqrt(np.mean(ja**2)) if n else 0.0)}",
        f"base_force_floor_before = {_fmt(np.linalg.norm(fl_b[3:6]) if nb0 else 0.0)}",
        f"base_force_floor_after = {_fmt(np.linalg.norm(fl_a[3:6]) if nb0 else 0.0)}",
        "",
        "[fit.residual_floor]  # RMS window-mean residual per channel (N m or N), kept windows",
        f"channels = [{', '.join(_toml_str(c) for c in result.channel_names)}]",
        f"before = {_toml_list(fl_b)}",
        f"after = {_toml_list(fl_a)}",
    ]
    for d in result.dropped:
        out += [
            "",
            "[[fit.dropped]]  # outlier (e.g. an unexpected contact), left out of the fit",
            f"log = {d.log}",
            f"start = {_fmt(d.start)}",
            f"stop = {_fmt(d.stop)}",
            f"score = {_fmt(d.score)}",
        ]
    m0, c0, I0 = inertia_from_params(result.params_prior)
    m1, c1, I1 = inertia_from_params(result.params)
    for b, lname in enumerate(names):
        if np.allclose(result.params[b], result.params_prior[b], rtol=1e-9, atol=1e-12):
            continue
        out += [
            "",
            "[[fit.changed]]",
            f"link = {_toml_str(lname)}",
            f"mass = [{_fmt(m0[b])}, {_fmt(m1[b])}]",
            f"com_before = {_toml_list(c0[b])}",
            f"com_after = {_toml_list(c1[b])}",
            f"inertia_before = {_toml_list(I0[b][[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]])}",
            f"inertia_after = {_toml_list(I1[b][[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]])}",
        ]
    out += [
        "",
        "[fit.unidentifiable]  # prior-scaled parameter combinations the data could not see",
        f"count = {len(result.unidentifiable)}",
        "combinations = [",
    ]
    out += [f"  {_toml_str(u)}," for u in result.unidentifiable]
    out += ["]", ""]
    return "\n".join(out)


def write_calibration(
    result: CalibrationResult, out_dir: str | os.PathLike[str], logs: Sequence[str] = ()
) -> Path:
    """Write ``out_dir/robot.urdf`` and ``out_dir/calibration.toml`` atomically.

    An existing ``out_dir`` is replaced only if it is a calibrated robot directory (or empty).

    Args:
        result: the calibration.
        out_dir: the directory.
        logs: names of the calibration logs (for the record).

    Returns:
        The directory path.

    Raises:
        ContactResidualsError: ``out_dir`` is a file or a non-empty unrelated directory.
    """
    dest = Path(out_dir)
    if dest.exists() and not dest.is_dir():
        raise ContactResidualsError(f"output {dest} exists and is not a directory")
    if dest.is_dir():
        entries = {p.name for p in dest.iterdir()}
        if entries and not entries <= {CALIBRATED_URDF, CALIBRATION_FILE}:
            raise ContactResidualsError(
                f"output {dest} is a non-empty directory that is not a calibrated robot"
            )
    urdf_text = calibrated_urdf(result)
    toml_text = calibration_toml(result, logs)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp"))
    try:
        (tmp / CALIBRATED_URDF).write_text(urdf_text, encoding="utf-8")
        (tmp / CALIBRATION_FILE).write_text(toml_text, encoding="utf-8")
        os.chmod(tmp, 0o755)
        old = None
        if dest.exists():
            old = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".old"))
            os.rmdir(old)
            os.replace(dest, old)
        os.replace(tmp, dest)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        with contextlib.suppress(OSError):
            shutil.rmtree(tmp)
        raise
    return dest

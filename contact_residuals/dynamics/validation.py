"""Validation of a robot model at load time (URDF text, the C++ parser, the built tree).

A URDF can be wrong in ways no parser complains about (a negative mass, an inertia that is not
positive semi-definite) and in ways the C++ URDF parser (urdfdom, used by Pinocchio) only prints
to stderr before it drops the element (``ixx="nan"``: the link's inertial is silently dropped).
This module checks the URDF text itself, captures what the C++ parser prints at the
file-descriptor level, and compares the parsed model with the text, so that a model is either
complete and valid or refused with one line naming every problem.

Checks (one :class:`ModelProblem` each):

* every link: ``<mass>`` finite and ≥ 0; ``<inertia>`` complete and finite, positive
  semi-definite, its principal moments (a, b, c) satisfying the triangle inequalities
  a + b ≥ c; an inertia without a mass is inconsistent. The URDF gives six numbers, so the
  3×3 inertia is symmetric by construction; the *built* body inertias (fixed links merged,
  see :func:`check_body_inertias`) are checked for finiteness, symmetry and PSD again.
* every joint: known type, parent and child links that exist, origin (xyz, rpy) finite, axis
  finite and non-zero (moving joints), limits and dynamics finite, lower ≤ upper;
* geometry (collision and visual): origin finite, sizes finite and ≥ 0, mesh scale finite;
* names: links and joints unique; structure: one tree (one root, every link the child of at
  most one joint, no loop);
* the C++ parser: any ``Error:`` line it prints is an error; the parsed model must carry the
  URDF's total mass and number of moving joints (a dropped element is an error).

Tolerance (:func:`inertia_tolerance`): ``INERTIA_RTOL · max|λ| + INERTIA_ATOL`` with
``INERTIA_RTOL = 1e-5`` (URDFs print six significant digits: each of the six numbers carries a
relative round-off up to 5e-6, so a flat plate or thin rod, exactly on the triangle boundary,
misses it by that much) and ``INERTIA_ATOL = 1e-12 kg·m²`` (iCub's point masses carry
round-off products such as ``ixx = iyy = -5.4e-20``, ``iyy = 4.1e-18`` with zero elsewhere; 1e-12
kg·m² is a millionth of the smallest real link inertia of the bundled robots, ≈ 1e-6 kg·m², and
at 100 rad/s² a torque of 1e-10 N·m). A negative principal moment beyond it is an error;
a triangle inequality or an inertia without mass beyond it is an *inconsistency*, which a user
may knowingly keep (``allow_inconsistent``) and then gets a one-line :class:`ModelWarning`.

A URDF link's inconsistent inertia (triangle inequality, inertia without mass, negative
principal moment) carries the link's name (:attr:`ModelProblem.link`): when replacing it by the
nearest consistent inertia changes the dynamics negligibly
(:mod:`~contact_residuals.dynamics.inertia_consistency`), the model loader does so and the
problem becomes part of the one warning line (``projected`` of :func:`raise_or_warn`).
"""

from __future__ import annotations

import math
import os
import re
import sys
import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError

__all__ = [
    "INERTIA_ATOL",
    "INERTIA_RTOL",
    "ModelProblem",
    "ModelWarning",
    "SUPPORTED_JOINT_TYPES",
    "captured_stderr",
    "check_body_inertias",
    "check_inertia",
    "check_parsed_model",
    "inertia_tolerance",
    "parser_problems",
    "raise_or_warn",
    "run_capturing_stderr",
    "validate_urdf_xml",
]

Array = NDArray[np.float64]
T = TypeVar("T")

INERTIA_RTOL = 1e-5
INERTIA_ATOL = 1e-12  # kg m^2
SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MAX_LISTED = 20  # problems listed in one message; the rest are counted


class ModelWarning(UserWarning):
    """A model inconsistency kept on request (``allow_inconsistent``)."""


@dataclass(frozen=True)
class ModelProblem:
    """One problem of a robot model.

    Attributes:
        where: the element, e.g. ``"link 'torso_2_link'"`` or ``"joint 'leg_left_1_joint'"``.
        problem: what is wrong, e.g. ``"mass is nan (must be finite and >= 0)"``.
        keepable: True for an inconsistency a user may knowingly keep (triangle inequality,
            inertia without mass), False for an error.
        link: for a URDF link's inconsistent inertia (triangle inequality, inertia without
            mass, not positive semi-definite), the link's name: the nearest consistent inertia
            may replace it when the change is negligible (see
            :mod:`~contact_residuals.dynamics.inertia_consistency`); else ``""``.
    """

    where: str
    problem: str
    keepable: bool = False
    link: str = ""

    def __str__(self) -> str:
        return f"{self.where}: {self.problem}" if self.where else self.problem


# ---------------------------------------------------------------------------- inertia
def inertia_tolerance(principal: Array) -> float:
    """Round-off accepted on principal moments (kg·m²), see the module docstring.

    Args:
        principal: the three principal moments (3,), kg·m².
    """
    return INERTIA_RTOL * float(np.max(np.abs(principal))) + INERTIA_ATOL


def check_inertia(mass: float, inertia: Array, where: str) -> list[ModelProblem]:
    """Physical consistency of one rigid body's inertia about its centre of mass.

    Args:
        mass: kg (finite, checked by the caller).
        inertia: (3, 3) rotational inertia about the CoM, kg·m², finite.
        where: element name for messages.

    Returns:
        Problems: not symmetric or negative principal moment (errors), triangle inequality
        violated or an inertia without mass (inconsistencies).
    """
    out: list[ModelProblem] = []
    scale = float(np.max(np.abs(inertia)))
    if np.max(np.abs(inertia - inertia.T)) > INERTIA_RTOL * scale + INERTIA_ATOL:
        return [ModelProblem(where, "inertia is not symmetric")]
    lam = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))  # ascending principal moments
    tol = inertia_tolerance(lam)
    moments = ", ".join(f"{v:.4g}" for v in lam)
    if lam[0] < -tol:
        out.append(
            ModelProblem(
                where,
                f"inertia is not positive semi-definite (principal moments {moments} kg m^2)",
            )
        )
        return out
    if lam[0] + lam[1] < lam[2] - tol:
        out.append(
            ModelProblem(
                where,
                f"inertia violates the triangle inequality (principal moments {moments} kg m^2: "
                f"{lam[0]:.4g} + {lam[1]:.4g} < {lam[2]:.4g})",
                keepable=True,
            )
        )
    if mass == 0.0 and lam[2] > tol:
        out.append(
            ModelProblem(where, f"inertia without mass (largest moment {lam[2]:.4g} kg m^2)", True)
        )
    return out


def check_body_inertias(
    names: list[str], mass: Array, com: Array, inertia_com: Array
) -> list[ModelProblem]:
    """Checks of the built (merged) body inertias: finite, mass ≥ 0, symmetric, PSD.

    Args:
        names: body names (n+1,) for messages.
        mass: (n+1,) kg. com: (n+1, 3) CoM in the body frame, m.
        inertia_com: (n+1, 3, 3) inertia about the CoM, kg·m².
    """
    out: list[ModelProblem] = []
    for b, name in enumerate(names):
        where = f"body {name!r}"
        if not (np.isfinite(mass[b]) and np.all(np.isfinite(com[b]))):
            out.append(ModelProblem(where, "mass or centre of mass is not finite"))
        elif not np.all(np.isfinite(inertia_com[b])):
            out.append(ModelProblem(where, "inertia is not finite"))
        elif mass[b] < 0:
            out.append(ModelProblem(where, f"mass {mass[b]:.6g} is negative"))
        else:
            out += [
                p for p in check_inertia(float(mass[b]), inertia_com[b], where) if not p.keepable
            ]
    return out


# ---------------------------------------------------------------------------- URDF text
def _number(text: str | None, what: str, where: str, out: list[ModelProblem]) -> float | None:
    """A finite float, or None after recording the problem."""
    if text is None:
        out.append(ModelProblem(where, f"{what} is missing"))
        return None
    try:
        v = float(text)
    except ValueError:
        out.append(ModelProblem(where, f"{what} {text.strip()!r} is not a number"))
        return None
    if not math.isfinite(v):
        out.append(ModelProblem(where, f"{what} is {text.strip()} (must be finite)"))
        return None
    return v


def _vector(
    text: str | None, what: str, where: str, out: list[ModelProblem], sizes: tuple[int, ...] = (3,)
) -> Array | None:
    """A finite vector of one of ``sizes`` entries (None: attribute absent → default)."""
    if text is None:
        return None
    parts = text.split()
    if len(parts) not in sizes:
        want = " or ".join(str(s) for s in sizes)
        out.append(ModelProblem(where, f"{what} {text.strip()!r} must have {want} numbers"))
        return None
    vals = []
    for p in parts:
        try:
            vals.append(float(p))
        except ValueError:
            out.append(ModelProblem(where, f"{what} {text.strip()!r} is not a vector of numbers"))
            return None
    v = np.array(vals)
    if not np.all(np.isfinite(v)):
        out.append(ModelProblem(where, f"{what} {text.strip()!r} is not finite"))
        return None
    return v


def _origin(elem: ET.Element, what: str, where: str, out: list[ModelProblem]) -> None:
    org = elem.find("origin")
    if org is not None:
        _vector(org.get("xyz"), f"{what}origin xyz", where, out)
        _vector(org.get("rpy"), f"{what}origin rpy", where, out)


_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _check_inertial(link: ET.Element, name: str, where: str, out: list[ModelProblem]) -> None:
    inertials = link.findall("inertial")
    if len(inertials) > 1:
        out.append(ModelProblem(where, f"has {len(inertials)} <inertial> elements"))
    if not inertials:
        return
    ine = inertials[0]
    _origin(ine, "inertial ", where, out)
    m_el = ine.find("mass")
    n0 = len(out)
    mass = _number(m_el.get("value") if m_el is not None else None, "mass", where, out)
    if mass is not None and mass < 0:
        out.append(ModelProblem(where, f"mass is {mass:g} (must be >= 0)"))
        mass = None
    i_el = ine.find("inertia")
    if i_el is None:
        out.append(ModelProblem(where, "inertial has no <inertia>"))
        return
    vals = [_number(i_el.get(k), k, where, out) for k in _INERTIA_KEYS]
    if mass is None or len(out) > n0 or any(v is None for v in vals):
        return
    xx, xy, xz, yy, yz, zz = (float(v) for v in vals)  # type: ignore[arg-type]
    inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    out += [replace(p, link=name) for p in check_inertia(mass, inertia, where)]


def _check_geometry(link: ET.Element, where: str, out: list[ModelProblem]) -> None:
    for tag in ("collision", "visual"):
        for el in link.findall(tag):
            _origin(el, f"{tag} ", where, out)
            geom = el.find("geometry")
            if geom is None or len(geom) == 0:
                out.append(ModelProblem(where, f"{tag} has no geometry"))
                continue
            g = geom[0]
            what = f"{tag} {g.tag}"
            if g.tag == "box":
                size = _vector(g.get("size"), f"{what} size", where, out)
                if g.get("size") is None:
                    out.append(ModelProblem(where, f"{what} size is missing"))
                elif size is not None and np.any(size < 0):
                    out.append(ModelProblem(where, f"{what} size {g.get('size')!r} is negative"))
            elif g.tag in ("cylinder", "capsule", "sphere"):
                keys = ("radius",) if g.tag == "sphere" else ("radius", "length")
                for k in keys:
                    v = _number(g.get(k), f"{what} {k}", where, out)
                    if v is not None and v < 0:
                        out.append(ModelProblem(where, f"{what} {k} is {v:g} (must be >= 0)"))
            elif g.tag == "mesh":
                if not g.get("filename"):
                    out.append(ModelProblem(where, f"{what} has no filename"))
                _vector(g.get("scale"), f"{what} scale", where, out, (1, 3))


def _check_joint(j: ET.Element, where: str, links: set[str], out: list[ModelProblem]) -> None:
    jt = j.get("type", "")
    if jt not in SUPPORTED_JOINT_TYPES:
        out.append(
            ModelProblem(
                where,
                f"unsupported type {jt!r} (supported: {', '.join(SUPPORTED_JOINT_TYPES)})",
            )
        )
    for tag in ("parent", "child"):
        el = j.find(tag)
        name = el.get("link") if el is not None else None
        if not name:
            out.append(ModelProblem(where, f"has no <{tag} link=...>"))
        elif name not in links:
            out.append(ModelProblem(where, f"{tag} link {name!r} does not exist"))
    _origin(j, "", where, out)
    axis_el = j.find("axis")
    if axis_el is not None:  # parsed for fixed joints too; must be non-zero where it moves
        axis = _vector(axis_el.get("xyz"), "axis", where, out)
        if axis_el.get("xyz") is None:
            out.append(ModelProblem(where, "axis has no xyz"))
        elif jt != "fixed" and axis is not None and float(np.linalg.norm(axis)) < 1e-12:
            out.append(ModelProblem(where, f"axis {axis_el.get('xyz')!r} is zero"))
    lim = j.find("limit")
    if lim is not None:
        vals = {}
        for k in ("lower", "upper", "effort", "velocity"):
            if lim.get(k) is not None:
                vals[k] = _number(lim.get(k), f"limit {k}", where, out)
        lo, hi = vals.get("lower"), vals.get("upper")
        if jt in ("revolute", "prismatic") and lo is not None and hi is not None and lo > hi:
            out.append(ModelProblem(where, f"limit lower {lo:g} > upper {hi:g}"))
        for k in ("effort", "velocity"):
            v = vals.get(k)
            if v is not None and v < 0:
                out.append(ModelProblem(where, f"limit {k} is {v:g} (must be >= 0)"))
    dyn = j.find("dynamics")
    if dyn is not None:
        for k in ("damping", "friction"):
            if dyn.get(k) is not None:
                _number(dyn.get(k), f"dynamics {k}", where, out)


def _check_tree(xml: ET.Element, links: list[str], out: list[ModelProblem]) -> None:
    parent_of: dict[str, str] = {}
    for j in xml.findall("joint"):
        p, c = j.find("parent"), j.find("child")
        pl, cl = (
            (p.get("link") if p is not None else None),
            (c.get("link") if c is not None else None),
        )
        if not pl or not cl:
            continue
        if cl in parent_of:
            out.append(
                ModelProblem(
                    f"link {cl!r}",
                    f"is the child of two joints (parents {parent_of[cl]!r}, {pl!r})",
                )
            )
            continue
        parent_of[cl] = pl
    link_set = set(links)
    roots = sorted(lk for lk in link_set if lk not in parent_of)
    if len(roots) != 1:
        what = ", ".join(repr(r) for r in roots[:6]) + (" ..." if len(roots) > 6 else "")
        out.append(
            ModelProblem(
                "",
                f"the links must form one tree with one root link, found {len(roots)} roots"
                + (f" ({what})" if roots else ""),
            )
        )
    for start in sorted(parent_of):  # a loop: walking up never reaches a root
        seen = {start}
        lk = start
        while lk in parent_of:
            lk = parent_of[lk]
            if lk in seen:
                out.append(ModelProblem(f"link {start!r}", "lies on a kinematic loop"))
                return
            seen.add(lk)


def validate_urdf_xml(xml: ET.Element) -> list[ModelProblem]:
    """All problems found in the URDF text (see the module docstring for the checks).

    Args:
        xml: the parsed ``<robot>`` element.

    Returns:
        The problems, in document order (empty for a valid URDF).
    """
    out: list[ModelProblem] = []
    if xml.tag != "robot":
        return [ModelProblem("", f"the root element is <{xml.tag}>, not <robot>")]
    link_els = xml.findall("link")
    if not link_els:
        return [ModelProblem("", "the URDF has no <link>")]
    links: list[str] = []
    for lk in link_els:
        name = lk.get("name", "")
        where = f"link {name!r}"
        if not name:
            out.append(ModelProblem("a <link>", "has no name"))
        elif name in links:
            out.append(ModelProblem(where, "is defined twice (link names must be unique)"))
        links.append(name)
        _check_inertial(lk, name, where, out)
        _check_geometry(lk, where, out)
    joints: set[str] = set()
    link_set = set(links)
    for j in xml.findall("joint"):
        name = j.get("name", "")
        where = f"joint {name!r}"
        if not name:
            out.append(ModelProblem("a <joint>", "has no name"))
        elif name in joints:
            out.append(ModelProblem(where, "is defined twice (joint names must be unique)"))
        joints.add(name)
        _check_joint(j, where, link_set, out)
    _check_tree(xml, links, out)
    return out


# ---------------------------------------------------------------------------- C++ parser
@contextmanager
def captured_stderr() -> Iterator[list[str]]:
    """Redirect file descriptor 2 (C/C++ ``stderr``) into a temporary file.

    Yields a list that holds, after the block, the captured text (one string). Python's
    ``sys.stderr`` is flushed before and after, so nothing is lost or interleaved.
    """
    result: list[str] = []
    try:
        sys.stderr.flush()
    except (AttributeError, ValueError):
        pass
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield result
        finally:
            try:
                sys.stderr.flush()
            except (AttributeError, ValueError):
                pass
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            result.append(tmp.read().decode("utf-8", errors="replace"))


def run_capturing_stderr(fn: Callable[[], T]) -> tuple[T | None, str, BaseException | None]:
    """Call ``fn()`` with fd 2 captured.

    Returns:
        ``(result or None, captured text, exception or None)``; only ``RuntimeError`` and
        ``ValueError`` (what Pinocchio raises for a bad file) are caught.
    """
    with captured_stderr() as text:
        try:
            value, exc = fn(), None
        except (RuntimeError, ValueError) as e:
            value, exc = None, e
    return value, text[0], exc


_LEVEL = re.compile(r"^\s*(Error|Warning|Warn):\s*(.*)$")


def parser_problems(text: str) -> tuple[list[str], list[str]]:
    """Split what the C++ URDF parser printed into error and warning messages.

    urdfdom prints ``Error:   <message>`` / ``Warning: <message>`` followed by an
    ``at line N in <source file>`` line (dropped here); other lines are kept as errors.

    Returns:
        (errors, warnings), each a list of one-line messages, duplicates removed.
    """
    errors: list[str] = []
    warns: list[str] = []
    for line in text.splitlines():
        s = " ".join(line.split())
        if not s or (s.startswith("at line ") and " in " in s):
            continue
        m = _LEVEL.match(s)
        target = warns if m and m.group(1) != "Error" else errors
        msg = m.group(2) if m else s
        if msg and msg not in target:
            target.append(msg)
    return errors, warns


def check_parsed_model(xml: ET.Element, pin_total_mass: float, pin_nv_joints: int) -> list[str]:
    """Compare the parsed model with the URDF text: nothing may have been dropped.

    Args:
        xml: the ``<robot>`` element (already validated).
        pin_total_mass: total mass of the parsed model, kg.
        pin_nv_joints: number of moving (non-fixed) joints of the parsed model.

    Returns:
        Messages (empty when the parsed model carries every mass and moving joint).
    """
    out = []
    mass = 0.0
    for lk in xml.findall("link"):
        m_el = lk.find("inertial/mass")
        if m_el is not None:
            mass += float(m_el.get("value", "0"))
    if abs(mass - pin_total_mass) > 1e-9 * max(1.0, mass):
        out.append(
            f"the URDF parser kept a total mass of {pin_total_mass:.6g} kg, the URDF has "
            f"{mass:.6g} kg (an inertial was dropped)"
        )
    n_moving = sum(1 for j in xml.findall("joint") if j.get("type") != "fixed")
    if n_moving != pin_nv_joints:
        out.append(
            f"the URDF parser kept {pin_nv_joints} moving joints, the URDF has {n_moving} "
            "(a joint was dropped)"
        )
    return out


# ---------------------------------------------------------------------------- reporting
def _listing(items: list[str]) -> str:
    shown = "; ".join(items[:MAX_LISTED])
    more = len(items) - MAX_LISTED
    return shown + (f"; and {more} more" if more > 0 else "")


def raise_or_warn(
    source: str | os.PathLike[str],
    problems: list[ModelProblem],
    parser_errors: Sequence[str] = (),
    *,
    allow_inconsistent: bool = False,
    projected: str = "",
    stacklevel: int = 3,
) -> list[str]:
    """Raise one error for all problems, or warn once for kept and projected inconsistencies.

    Args:
        source: the URDF path (named in the message).
        problems: from :func:`validate_urdf_xml` and :func:`check_body_inertias`.
        parser_errors: what the C++ parser reported (see :func:`parser_problems`).
        allow_inconsistent: keep inconsistencies (``keepable`` problems) with a warning.
        projected: what was done to the negligible inconsistencies (one clause, see
            :mod:`~contact_residuals.dynamics.inertia_consistency`), '' when none; it joins
            the kept inconsistencies in the one warning line.

    Returns:
        The kept inconsistencies as one-line strings (for reports).

    Raises:
        ContactResidualsError: one line listing every error (and every inconsistency when
            they are not allowed).
    """
    name = Path(source)
    errors = [str(p) for p in problems if not p.keepable]
    kept = [str(p) for p in problems if p.keepable]
    if errors or parser_errors or (kept and not allow_inconsistent):
        items = errors + ([] if allow_inconsistent else kept)
        text = _listing(items) if items else ""
        if parser_errors:
            said = f"the URDF parser said: {_listing(list(parser_errors))}"
            text = f"{text}; {said}" if text else said
        if kept and not errors and not parser_errors:
            text += (
                " (to keep these inconsistencies knowingly: allow_inconsistent=True, "
                "command line --allow-inconsistent-inertia)"
            )
        raise ContactResidualsError(f"URDF {name}: {text}")
    parts = [projected] if projected else []
    if kept:
        parts.append(
            f"kept {len(kept)} inconsistenc{'ies' if len(kept) > 1 else 'y'} "
            f"(allow_inconsistent): {_listing(kept)}"
        )
    if parts:
        warnings.warn(f"URDF {name}: {'; '.join(parts)}", ModelWarning, stacklevel=stacklevel)
    return kept

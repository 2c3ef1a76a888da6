"""Load every URDF that the installed example-robot-data ships and sort them by outcome.

Each file is loaded as a floating-base robot (``RobotModel.from_urdf``) and put in one of:

* ``ok``: accepted without a warning;
* ``projected``: accepted with one warning, negligible inertia inconsistencies projected
  (``contact_residuals.dynamics.inertia_consistency``); the links and the combined effect are
  printed;
* ``refused (inertia)``: an error over the inertias (a triangle inequality, an inertia without
  mass or a negative principal moment whose effect is not negligible); the largest-effect link
  is printed;
* ``refused (other)``: any other error (fixed to the world, no ``<link>``, ...).

Usage: ``python tools/check_example_robot_data.py [-v]`` (``-v``: the message of each file).
Prints one line per file and the counts; exit status 0.
"""

from __future__ import annotations

import re
import sys
import warnings
from collections import Counter

from contact_residuals import ContactResidualsError, RobotModel
from contact_residuals.dynamics.robot_files import example_robot_data_dir

INERTIA = re.compile(
    r"inertia violates the triangle inequality|inertia without mass|"
    r"inertia is not positive semi-definite"
)


def _effects(path: str) -> str:
    """The effect of each inconsistent link's projection (why it was refused)."""
    try:
        import xml.etree.ElementTree as ET

        import pinocchio as pin

        from contact_residuals.dynamics.inertia_consistency import inertia_corrections
        from contact_residuals.dynamics.validation import validate_urdf_xml
    except ImportError:  # the code before issue 26
        return ""
    xml = ET.parse(path).getroot()
    links = {p.link: p.problem for p in validate_urdf_xml(xml) if p.link}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pm = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
    negligible, others, _, _ = inertia_corrections(pm, xml, links)
    effects = ", ".join(
        f"{c.link} {c.torque:.1e} N m / {c.effect:.1e}" for c in negligible + others
    )
    return f" [effect of each projection on the joint torques / the kinetic energy: {effects}]"


def classify(path: str) -> tuple[str, str]:
    """(outcome, detail) of loading one URDF."""
    try:
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            robot = RobotModel.from_urdf(path)
    except ContactResidualsError as exc:
        msg = str(exc)
        if not INERTIA.search(msg):
            return "refused (other)", msg
        return "refused (inertia)", msg + _effects(path)
    if getattr(robot, "projected_inertias", ()):  # (absent before issue 26)
        assert len(rec) == 1, [str(w.message) for w in rec]
        return "projected", str(rec[0].message)
    return ("ok" if not rec else "warned"), "; ".join(str(w.message) for w in rec)


def main(argv: list[str]) -> int:
    verbose = "-v" in argv
    root = example_robot_data_dir()
    counts: Counter[str] = Counter()
    for path in sorted(root.rglob("*.urdf")):
        outcome, detail = classify(str(path))
        counts[outcome] += 1
        rel = path.relative_to(root)
        short = ""
        if outcome == "projected":
            short = detail.split(": ", 1)[1].split(" onto ")[0] + ": "
            short += detail.split("negligible inconsistency: ")[1].split("; see inspect")[0]
        elif outcome == "refused (inertia)":
            short = detail.split(": ", 1)[1][:60] + "... " + detail[detail.rfind(" [") + 1 :]
        print(f"{outcome:18s} {rel}" + (f"  {short}" if short else ""))
        if verbose and detail:
            print(f"    {detail}")
    total = sum(counts.values())
    summary = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    print(f"{total} URDFs under {root}: {summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

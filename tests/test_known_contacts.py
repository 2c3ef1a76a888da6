"""Known contacts: the dispatch of a log's contacts, the sole support polygons."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import contact_residuals as cr
from contact_residuals.contacts.known_contacts import (
    Foot,
    KnownContacts,
    _convex_hull,
    known_contacts,
    sole_support_polygon,
)
from contact_residuals.errors import ContactResidualsError


@pytest.fixture(scope="module")
def talos() -> cr.RobotModel:
    return cr.load_robot("talos")


def test_convex_hull_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        P = rng.normal(size=(int(rng.integers(5, 60)), 2)) * rng.uniform(0.01, 1.0, 2)
        hull = _convex_hull(P)
        ref = P[ConvexHull(P).vertices]  # counter-clockwise in 2-D
        assert len(hull) == len(ref)
        assert {tuple(np.round(p, 9)) for p in hull} == {tuple(np.round(p, 9)) for p in ref}
        x, y = hull[:, 0], hull[:, 1]
        area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        assert area == pytest.approx(ConvexHull(P).volume, rel=1e-6)  # > 0: counter-clockwise


def test_talos_sole_polygon_is_a_sole(talos: cr.RobotModel) -> None:
    for frame in talos.feet:
        poly = sole_support_polygon(talos, frame)
        assert poly is not None
        length, width = np.ptp(poly[:, 0]), np.ptp(poly[:, 1])
        # Talos's sole box: about 0.2 m × 0.1 m, centred near the sole frame
        assert 0.15 < length < 0.3 and 0.08 < width < 0.16
        assert np.all(np.abs(poly.mean(axis=0)) < 0.05)


def test_dispatch(talos: cr.RobotModel) -> None:
    with_ft = known_contacts(talos, talos.feet)
    assert with_ft.base == "floating" and with_ft.measured == talos.feet and not with_ft.estimated
    without = known_contacts(talos, ())
    assert without.foot_frames == talos.feet and without.r_ext_observable
    assert all(
        isinstance(f, Foot) and f.kind == "sole" and f.unknowns == 6 for f in without.estimated
    )
    points = known_contacts(replace(talos, foot_kind="point"), ())
    assert all(f.unknowns == 3 and f.support_polygon is None for f in points.estimated)
    fixed = known_contacts(replace(talos, floating=False), ())
    assert isinstance(fixed, KnownContacts) and not fixed.r_ext_observable


def test_no_feet_and_bad_foot_kind(talos: cr.RobotModel) -> None:
    none = known_contacts(replace(talos, feet=()), ())  # r_ext: the total, ground included
    assert none.base == "floating" and not none.measured and not none.estimated
    assert none.describe() == {"base": "floating", "measured": [], "estimated": []}
    with pytest.raises(ContactResidualsError, match="foot_kind"):
        known_contacts(replace(talos, foot_kind="hoof"), ())


def test_list_robots_shows_feet(capsys: pytest.CaptureFixture[str]) -> None:
    from contact_residuals.cli import main

    assert main(["list-robots"]) == 0
    out = capsys.readouterr().out
    assert "talos" in out and "foot F/T" in out and "no foot F/T" in out  # g1 has none

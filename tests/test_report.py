"""The demo report: end to end on a shortened scenario, the section protocol, the CLI."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from contact_residuals.errors import ContactResidualsError  # noqa: E402
from contact_residuals.experiments import report, report_sections  # noqa: E402
from contact_residuals.observers.reference_filter import first_order_filter  # noqa: E402

DURATION = 2.5  # the force starts at 1 s
FILES = (
    "fig3_classical.png",
    "fig4_internal.png",
    "fig7_external.png",
    "fig8_force.png",
    "snapshot.png",
    "metrics.json",
    "index.html",
)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _fake_section(ctx: report.ReportContext) -> dict[str, Any]:
    """An optional section in the protocol's shape (writes one small figure)."""
    plt = report_sections.pyplot()
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot(ctx.time, ctx.estimate["r_int"][:, 0])
    name = ctx.save_figure(fig, "fig9_fake.png")
    return {
        "title": "Fake section",
        "text": "added by the test",
        "figures": [(name, "a fake figure")],
        "metrics": {
            "samples": len(ctx.log),
            "nan": math.nan,
            "k": np.int64(3),
            # rendering runs after the optional sections (forking after EGL hangs)
            "snapshot_before": (ctx.out_dir / "snapshot.png").exists(),
        },
    }


def _broken_section(ctx: report.ReportContext) -> dict[str, Any]:
    raise RuntimeError("boom")


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """One shortened demo, with a fake optional section and a broken one."""
    out = tmp_path_factory.mktemp("demo")
    ok = types.ModuleType("_fake_report_ok")
    ok.report_section = _fake_section  # type: ignore[attr-defined]
    bad = types.ModuleType("_fake_report_bad")
    bad.report_section = _broken_section  # type: ignore[attr-defined]
    empty = types.ModuleType("_fake_report_empty")  # no report_section: skipped
    mp = pytest.MonkeyPatch()
    for mod in (ok, bad, empty):
        mp.setitem(sys.modules, mod.__name__, mod)
    mp.setattr(
        report,
        "OPTIONAL_SECTIONS",
        (
            ("fake", "_fake_report_ok"),
            ("broken", "_fake_report_bad"),
            ("empty", "_fake_report_empty"),
            ("absent", "_no_such_module_for_the_report"),
        ),
    )
    mp.delenv(report.SECTIONS_ENV, raising=False)
    try:
        with pytest.warns(UserWarning, match="report section 'broken' failed: RuntimeError: boom"):
            metrics = report.run_demo("talos", out, duration=DURATION, progress=False)
    finally:
        mp.undo()
    return out, metrics


def test_files(demo: tuple[Path, dict[str, Any]]) -> None:
    out, _ = demo
    for name in FILES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
        if name.endswith(".png"):
            assert path.read_bytes()[:8] == PNG_MAGIC
    assert not list(out.glob(".*.tmp")), "temporary files left behind"


def test_metrics(demo: tuple[Path, dict[str, Any]]) -> None:
    out, returned = demo
    text = (out / "metrics.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    m = json.loads(text)
    assert m["robot"] == "talos" and m["scenario"] == "shoulder-sine"
    assert m["samples"] == int(round(DURATION / m["dt_s"]))
    assert m["gains"]["internal"] == m["gains"]["external"] == 50.0
    rel = m["relative_error"]
    assert rel["r_int"] <= 0.02
    assert rel["r_ext"] <= 0.02
    assert rel["force_eq19"] <= 0.02
    assert rel["r_classical_joints"] > 0.5  # the paper's point: wrong joint torques
    assert m["standing"]["ok"]
    for key in ("simulation_s", "estimation_s", "figures_s", "total_s"):
        assert m["timings"][key] > 0
    joints = m["sections"]["internal"]["joints"]
    assert set(joints) == {"leg_left_4_joint", "leg_right_4_joint", "torso_1_joint"}
    assert all(v["relative_error"] <= 0.02 for v in joints.values())
    assert returned["relative_error"] == rel and returned["out_dir"] == str(out)


def test_classical_legs_read_zero(demo: tuple[Path, dict[str, Any]]) -> None:
    cls = demo[1]["sections"]["classical"]
    truth = cls["knee_peak_abs_truth_Nm"]
    assert truth > 0.1  # the contact does load the knees ...
    assert cls["knee_peak_abs_estimate_Nm"] < 1e-3 * truth  # ... the classical residual: 0
    chest = cls["joints"]["torso_1_joint"]["relative_error"]
    assert chest > 0.5  # the chest yaw is wrong


def test_sections_protocol(demo: tuple[Path, dict[str, Any]]) -> None:
    out, m = demo
    assert list(m["sections"]) == [
        "classical",
        "internal",
        "external",
        "force",
        "snapshot",
        "fake",
        "broken",
    ]
    assert m["sections"]["fake"] == {
        "samples": m["samples"],
        "nan": None,
        "k": 3,
        "snapshot_before": False,
    }
    assert "boom" in m["sections"]["broken"]["error"]
    assert (out / "fig9_fake.png").is_file()
    page = (out / "index.html").read_text()
    for name in (*FILES[:5], "fig9_fake.png"):
        assert f'src="{name}"' in page
    assert "Fake section" in page and "added by the test" in page
    assert "metrics.json" in page and "relative RMS error" in page
    assert "/tmp" not in page.split("<h2>Summary</h2>")[1]  # relative image paths only


def test_sections_env(monkeypatch: pytest.MonkeyPatch) -> None:
    mod = types.ModuleType("_fake_report_env")
    mod.report_section = _fake_section  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setattr(report, "OPTIONAL_SECTIONS", (("fake", "_fake_report_env"),))
    monkeypatch.setenv(report.SECTIONS_ENV, "")
    assert report._optional_sections() == []
    monkeypatch.setenv(report.SECTIONS_ENV, "fake, other")
    assert [n for n, _ in report._optional_sections()] == ["fake"]
    monkeypatch.delenv(report.SECTIONS_ENV)
    assert [n for n, _ in report._optional_sections()] == ["fake"]


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ContactResidualsError, match="no shoulder setup"):
        report.run_demo("nao", tmp_path / "a", duration=2.0, progress=False)
    with pytest.raises(ContactResidualsError, match="at least 1.5 s"):
        report.run_demo("talos", tmp_path / "b", duration=1.2, progress=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ContactResidualsError, match="not a directory"):
        report.run_demo("talos", tmp_path / "file", duration=2.0, progress=False)


def test_demo_scenario_other_robot() -> None:
    from contact_residuals.dynamics.model import load_robot

    g1 = load_robot("g1")
    sc = report.demo_scenario(g1, report.DEMO_ROBOTS["g1"], 3.0)
    assert sc.robot == "g1" and sc.duration == 3.0
    (f,) = sc.forces
    assert f.link == "right_shoulder_pitch_link"
    np.testing.assert_allclose(f.profile.vector, [10.0, 3.0, 0.0])
    icub = load_robot("icub")
    sc = report.demo_scenario(icub, report.DEMO_ROBOTS["icub"], None)
    np.testing.assert_allclose(
        sc.forces[0].profile.vector, np.array([40.0, 12.0, 0.0]) * icub.total_mass / 90.27
    )
    assert sc.duration == 10.0


def test_reference_filter_exact() -> None:
    """Exact for a ramp (linear hold) and for a held step (previous hold)."""
    K, dt = 50.0, 1e-3
    t = np.arange(400) * dt
    r = first_order_filter(t[:, None], K, t)
    np.testing.assert_allclose(r[:, 0], t - (1 - np.exp(-K * t)) / K, atol=1e-15)
    step = np.ones((400, 2))
    r = first_order_filter(step, [K, 2 * K], t, hold="previous")
    np.testing.assert_allclose(r[1:, 0], 1 - np.exp(-K * t[1:]), atol=1e-14)
    np.testing.assert_allclose(r[1:, 1], 1 - np.exp(-2 * K * t[1:]), atol=1e-14)
    assert np.all(r[0] == 0)
    # Non-uniform sampling follows the same recursion.
    tn = np.cumsum(np.r_[0.0, np.full(199, dt), np.full(200, 2 * dt)])
    rn = first_order_filter(tn, K, tn)
    np.testing.assert_allclose(rn, tn - (1 - np.exp(-K * tn)) / K, atol=1e-15)


def test_cli_demo(tmp_path: Path) -> None:
    out = tmp_path / "cli-demo"
    env = {**os.environ, "MUJOCO_GL": "egl", report.SECTIONS_ENV: ""}  # built-in sections only
    r = subprocess.run(
        [sys.executable, "-m", "contact_residuals", "demo", "--duration", "2.5", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "relative RMS error" in r.stdout and f"demo written to {out}" in r.stdout
    for name in FILES:
        assert (out / name).is_file(), name
    json.loads((out / "metrics.json").read_text())

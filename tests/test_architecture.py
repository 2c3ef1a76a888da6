"""The layer contracts (pyproject ``[tool.importlinter]``) and tools/check_architecture.py."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _checker():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(
        "check_arch", ROOT / "tools/check_architecture.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cycle_finder_on_small_graphs() -> None:
    check = _checker()
    g = grimp.ImportGraph()
    for m in ("p", "p.a", "p.b", "p.c", "p.d"):
        g.add_module(m)
    g.add_import(importer="p.a", imported="p.b")
    g.add_import(importer="p.b", imported="p.c")
    g.add_import(importer="p.d", imported="p.a")
    assert check.import_cycles(g) == []
    g.add_import(importer="p.c", imported="p.a")  # a -> b -> c -> a
    assert check.import_cycles(g) == [["p.a", "p.b", "p.c"]]


def test_package_passes_the_architecture_checks() -> None:
    res = subprocess.run(
        [sys.executable, str(ROOT / "tools/check_architecture.py")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stdout + res.stderr


def _copy_package(tmp_path: Path) -> Path:
    dst = tmp_path / "repo"
    shutil.copytree(
        ROOT / "contact_residuals",
        dst / "contact_residuals",
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")
    return dst


def _lint_imports(repo: Path) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("lint-imports")
    if not exe.exists():
        pytest.skip("lint-imports is not installed next to this interpreter")
    return subprocess.run(
        [str(exe), "--no-cache"],
        capture_output=True,
        text=True,
        cwd=repo,
        env={"PYTHONPATH": str(repo), "PATH": "/usr/bin:/bin"},
    )


def test_an_upward_import_breaks_the_contracts(tmp_path: Path) -> None:
    repo = _copy_package(tmp_path)
    assert _lint_imports(repo).returncode == 0
    target = repo / "contact_residuals/dynamics/floating_base.py"
    target.write_text(
        target.read_text() + "\nfrom contact_residuals.contacts.forces import contact_forces\n"
    )
    res = _lint_imports(repo)
    assert res.returncode != 0
    assert "BROKEN" in res.stdout and "contact_residuals.contacts" in res.stdout

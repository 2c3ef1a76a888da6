"""The numba cache directory per kernel-source hash (contact_residuals/numba_cache.py).

The end-to-end test edits an inline helper of a cached kernel in a copy of a tiny package
and runs it in fresh processes: with the per-hash directory the edit is seen; with plain
``cache=True`` (numba's ``__pycache__``, keyed on the kernel's own file) the stale result
comes back, which is what the mechanism exists to prevent.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba

import contact_residuals as cr
from contact_residuals import numba_cache
from contact_residuals.dynamics import kernels
from contact_residuals.numba_cache import kernel_files, numba_cache_dir, source_hash

PACKAGE_ROOT = Path(cr.__file__).parent


def _copy_package(tmp_path: Path) -> Path:
    root = tmp_path / "contact_residuals"
    shutil.copytree(PACKAGE_ROOT, root, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def test_hash_covers_every_kernel_file_and_nothing_else(tmp_path: Path) -> None:
    root = _copy_package(tmp_path)
    files = {p.relative_to(root).as_posix() for p in kernel_files(root)}
    # the helpers compiled into other files' cached entry points are part of the set
    for name in (
        "base_state/contact_point.py",
        "base_state/filter_step.py",
        "base_state/inekf.py",
        "base_state/so3.py",
        "observers/jump_filter.py",
        "dynamics/kernels.py",
    ):
        assert name in files
    assert "errors.py" not in files and "numba_cache.py" not in files
    h0 = source_hash(root, "0.1.0")
    assert h0 == source_hash(PACKAGE_ROOT, "0.1.0")  # the bytes, not the location
    assert source_hash(root, "0.1.1") != h0  # the package's version

    for name in sorted(files):  # any kernel file: one byte more changes the hash
        path = root / name
        original = path.read_bytes()
        path.write_bytes(original + b"#")
        assert source_hash(root, "0.1.0") != h0, name
        path.write_bytes(original)
    assert source_hash(root, "0.1.0") == h0

    # a file without numba is not in the key (its edit does not recompile the kernels)...
    errors = root / "errors.py"
    errors.write_bytes(errors.read_bytes() + b"\n# edited\n")
    assert source_hash(root, "0.1.0") == h0
    # ...until it imports numba
    errors.write_bytes(errors.read_bytes() + b"\ndef _f():\n    import numba  # noqa\n")
    assert source_hash(root, "0.1.0") != h0


def test_package_import_points_numba_at_the_per_hash_directory() -> None:
    expected = numba_cache_dir(PACKAGE_ROOT, "contact_residuals", cr.__version__)
    assert expected.name == f"contact_residuals-{source_hash(PACKAGE_ROOT, cr.__version__)}"
    assert numba.config.CACHE_DIR == str(expected)
    assert os.environ["NUMBA_CACHE_DIR"] == str(expected)
    # the locator of a real cached kernel, chosen when it was decorated, is under it
    dispatchers = [v for v in vars(kernels).values() if getattr(v, "_cache", None) is not None]
    assert dispatchers
    for dispatcher in dispatchers:
        cache_path = Path(dispatcher._cache._cache_path)
        assert expected in cache_path.parents, dispatcher


def test_parent_directory_user_setting_fallback_and_pruning(tmp_path: Path) -> None:
    root = tmp_path / "pkg"
    root.mkdir()
    (root / "k.py").write_text("import numba\n")
    leaf = f"pkg-{source_hash(root, '1')}"

    home = numba_cache_dir(root, "pkg", "1", {"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    assert home == tmp_path / "xdg" / "contact_residuals" / "numba" / leaf and home.is_dir()

    user = tmp_path / "user"
    assert numba_cache_dir(root, "pkg", "1", {"NUMBA_CACHE_DIR": str(user)}) == user / leaf
    # a child process inherits the directory chosen for its parent: same directory, not
    # a new hash level under it
    inherited = {
        "NUMBA_CACHE_DIR": str(user / leaf),
        "CONTACT_RESIDUALS_NUMBA_CACHE_DIR": str(user / leaf),
        "CONTACT_RESIDUALS_NUMBA_CACHE_PARENT": str(user),
    }
    assert numba_cache_dir(root, "pkg", "1", inherited) == user / leaf

    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")
    fallback = numba_cache_dir(root, "pkg", "1", {"XDG_CACHE_HOME": str(not_a_dir)})
    assert fallback.is_dir() and Path(tempfile.gettempdir()) in fallback.parents

    # pruning: old directories beyond KEEP go, recent ones and other names stay
    parent = tmp_path / "prune"
    old = time.time() - 2 * numba_cache.MIN_AGE_S
    stale = []
    for i in range(10):
        d = parent / f"pkg-{i:016x}"
        d.mkdir(parents=True)
        os.utime(d, (old + i, old + i))
        stale.append(d)
    recent = parent / f"pkg-{'f' * 16}"
    recent.mkdir()
    other = parent / f"other-{0:016x}"
    other.mkdir()
    os.utime(other, (old, old))
    current = numba_cache_dir(root, "pkg", "1", {"NUMBA_CACHE_DIR": str(parent)}, keep=4)
    left = sorted(p.name for p in parent.iterdir())
    # the current one, the recent one and the 2 most recent old ones make 4
    assert left == sorted([current.name, recent.name, other.name, stale[9].name, stale[8].name])


_HELPER = """from numba import njit


@njit(inline="always")
def helper(x):
    return x + {step}
"""

_KERNEL = """from numba import njit

from toypkg.helper import helper


@njit(cache=True)
def kernel(x):
    return 2.0 * helper(x)
"""

# contact_residuals/numba_cache.py loaded from its file (its functions, without the 3 s
# import of the whole package), after numba: the path where numba.config.CACHE_DIR is set
_INIT = """import importlib.util
import os
from pathlib import Path

import numba

if os.environ.get("TOY_PLAIN_CACHE") != "1":
    spec = importlib.util.spec_from_file_location("_numba_cache", {module!r})
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.configure_numba_cache(Path(__file__).parent, "toypkg", "0")
"""

_RUN = """import numba
import toypkg.kernel as k

value = k.kernel(1.0)
print(value, sum(k.kernel.stats.cache_hits.values()), numba.config.CACHE_DIR)
"""


def _toy_package(tmp_path: Path) -> Path:
    pkg = tmp_path / "toypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(_INIT.format(module=str(PACKAGE_ROOT / "numba_cache.py")))
    (pkg / "helper.py").write_text(_HELPER.format(step="1.0"))
    (pkg / "kernel.py").write_text(_KERNEL)
    return pkg


def _run(tmp_path: Path, plain: bool) -> tuple[float, int, str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("NUMBA_") and not k.startswith("CONTACT_RESIDUALS_NUMBA")
    }
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    env["PYTHONPATH"] = str(tmp_path)
    env["TOY_PLAIN_CACHE"] = "1" if plain else "0"
    out = subprocess.run(
        [sys.executable, "-c", _RUN],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout.split()
    return float(out[0]), int(out[1]), out[2] if len(out) > 2 else ""


def test_edited_helper_of_a_cached_kernel_is_recompiled(tmp_path: Path) -> None:
    # with the per-hash directory: cached (a fresh process loads it), then the edit is seen
    with_cache = tmp_path / "mechanism"
    with_cache.mkdir()
    pkg = _toy_package(with_cache)
    value, hits, first_dir = _run(with_cache, plain=False)
    assert (value, hits) == (4.0, 0)
    assert Path(first_dir).parent == with_cache / "xdg" / "contact_residuals" / "numba"
    value, hits, same_dir = _run(with_cache, plain=False)
    assert (value, hits, same_dir) == (4.0, 1, first_dir)  # loaded from the cache
    (pkg / "helper.py").write_text(_HELPER.format(step="2.0"))
    value, hits, new_dir = _run(with_cache, plain=False)
    assert (value, hits) == (6.0, 0) and new_dir != first_dir

    # plain cache=True (numba's __pycache__ beside the kernel): the same edit is not seen,
    # the stale step the mechanism prevents
    plain = tmp_path / "plain"
    plain.mkdir()
    pkg = _toy_package(plain)
    assert _run(plain, plain=True)[:2] == (4.0, 0)
    (pkg / "helper.py").write_text(_HELPER.format(step="2.0"))
    assert _run(plain, plain=True)[:2] == (4.0, 1)  # stale: 6.0 is right

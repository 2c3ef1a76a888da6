"""A numba on-disk cache that cannot be stale: one cache directory per hash of the kernels' sources.

numba's ``cache=True`` keys each cached entry point on its own file's stamp (mtime, size)
only, while the compiled code also holds every ``@njit`` function it calls, from other
files (``base_state/contact_point.py``'s inline kernels inside ``filter_step.py``'s step,
``so3.py`` inside ``inekf.py``'s...). Editing such a helper, or installing a changed version
over an old one in place, would leave the old compiled code in use. Here the cache
directory is named by a hash of the whole kernel source set — the bytes of every ``.py``
file of the package that imports numba, with the package's, numba's and Python's versions —
so any edit of any kernel file selects a fresh directory, and numba recompiles.

:func:`configure_numba_cache` runs first in ``contact_residuals/__init__.py``, before any
module that imports numba or decorates a kernel: it sets ``NUMBA_CACHE_DIR`` (numba reads it
at its own import, and again when the compiler reloads its config) and, when numba is
already imported, ``numba.config.CACHE_DIR``, which numba's ``UserProvidedCacheLocator``
reads when a ``cache=True`` dispatcher is created (at decoration). Child processes (Dask
workers) import the same package and get the same directory.

Where: ``$NUMBA_CACHE_DIR`` when the user set it, else ``${XDG_CACHE_HOME:-~/.cache}/
contact_residuals/numba``, holds one ``<name>-<hash>`` directory per source set; a temporary
directory when that is not writable. Directories beyond the :data:`KEEP` most recently used
and unused for :data:`MIN_AGE_S` are pruned, so the disk does not grow without bound.

Not in the key: a module-level constant that a kernel reads (numba freezes globals at
compile time) from a module that does not import numba; keep such constants in a kernel
module (none is elsewhere today: the constants the kernels read, e.g. ``FASTMATH`` and the
``OFF_*`` offsets, live in ``dynamics/kernels.py``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import MutableMapping
from pathlib import Path

__all__ = [
    "KEEP",
    "MIN_AGE_S",
    "configure_numba_cache",
    "kernel_files",
    "numba_cache_dir",
    "source_hash",
]

#: cache directories kept per package name (the most recently used ones)
KEEP = 6
#: a directory beyond :data:`KEEP` is removed only when unused for this long (s): another
#: checkout or a worker of an older install may still be using it
MIN_AGE_S = 24 * 3600.0

# a module "uses numba" when it imports it (at module level or inside a function)
_IMPORTS_NUMBA = re.compile(rb"^[ \t]*(?:import numba\b|from numba\b)", re.MULTILINE)
# set by configure_numba_cache: the directory it chose and the parent it chose it under,
# so that a child process (which inherits NUMBA_CACHE_DIR) does not take our directory
# for a user-set parent
_ENV_DIR = "CONTACT_RESIDUALS_NUMBA_CACHE_DIR"
_ENV_PARENT = "CONTACT_RESIDUALS_NUMBA_CACHE_PARENT"
_HASH_CHARS = 16


def kernel_files(package_root: Path) -> list[Path]:
    """The ``.py`` files under ``package_root`` that import numba, sorted."""
    files = []
    for folder, subfolders, names in os.walk(package_root):
        subfolders[:] = [sub for sub in subfolders if sub != "__pycache__"]
        for file_name in names:
            if file_name.endswith(".py"):
                path = Path(folder, file_name)
                data = path.read_bytes()
                # the substring test first: the regular expression is ~10x slower
                if b"numba" in data and _IMPORTS_NUMBA.search(data):
                    files.append(path)
    return sorted(files)


def _numba_version() -> bytes:
    """numba's version file, found without importing numba (its import reads
    ``NUMBA_CACHE_DIR``) nor reading the distributions' metadata (~100 ms)."""
    from importlib.util import find_spec

    spec = find_spec("numba")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        with contextlib.suppress(OSError):
            return Path(folder, "_version.py").read_bytes()
    return b"no numba"


def source_hash(package_root: Path, version: str) -> str:
    """Hex digest of the kernel source set of the package at ``package_root``.

    Covers each numba-importing file's path (relative to the root) and bytes, the package's
    ``version``, numba's version and the Python implementation and version.
    """
    digest = hashlib.sha256()
    for part in (version, sys.implementation.cache_tag or "", sys.version):
        digest.update(part.encode() + b"\0")
    digest.update(_numba_version() + b"\0")
    for path in kernel_files(package_root):
        data = path.read_bytes()
        digest.update(path.relative_to(package_root).as_posix().encode() + b"\0")
        digest.update(len(data).to_bytes(8, "little") + data)
    return digest.hexdigest()[:_HASH_CHARS]


def _cache_parent(environ: MutableMapping[str, str]) -> Path:
    """Where the per-hash directories go: the user's NUMBA_CACHE_DIR or the home cache."""
    env_dir = environ.get("NUMBA_CACHE_DIR", "")
    if env_dir and env_dir == environ.get(_ENV_DIR) and environ.get(_ENV_PARENT):
        return Path(environ[_ENV_PARENT])  # set by us (in this process or a parent one)
    if env_dir:
        return Path(env_dir)
    home_cache = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(home_cache) / "contact_residuals" / "numba"


def _writable_dir(path: Path) -> bool:
    """Create ``path`` and check that a file can be written in it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError:
        return False
    return True


def _prune(parent: Path, name: str, current: Path, keep: int, min_age_s: float) -> None:
    """Remove ``<name>-<hash>`` directories beyond the ``keep`` most recently used ones."""
    pattern = re.compile(re.escape(name) + f"-[0-9a-f]{{{_HASH_CHARS}}}")
    try:
        entries = [
            (entry.stat().st_mtime, entry)
            for entry in parent.iterdir()
            if entry != current and entry.is_dir() and pattern.fullmatch(entry.name)
        ]
    except OSError:
        return
    entries.sort(reverse=True)
    now = time.time()
    for mtime, entry in entries[max(keep - 1, 0) :]:
        if now - mtime > min_age_s:
            shutil.rmtree(entry, ignore_errors=True)


def numba_cache_dir(
    package_root: Path,
    name: str,
    version: str,
    environ: MutableMapping[str, str] | None = None,
    keep: int = KEEP,
    min_age_s: float = MIN_AGE_S,
) -> Path:
    """The (created, writable) cache directory of the package's current kernel sources.

    ``<parent>/<name>-<hash>`` with the parent from :func:`_cache_parent`, or under the
    temporary directory when that is not writable (a new one per process when that is not
    either); marks it used (mtime) and prunes the package's older directories. Reads
    ``environ`` (default ``os.environ``), never sets it.
    """
    environ = os.environ if environ is None else environ
    leaf = f"{name}-{source_hash(package_root, version)}"
    parent = _cache_parent(environ)
    if not _writable_dir(parent / leaf):
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        parent = Path(tempfile.gettempdir()) / f"contact_residuals-numba-{uid}"
        if not _writable_dir(parent / leaf):  # e.g. another user's directory of that name
            parent = Path(tempfile.mkdtemp(prefix="contact_residuals-numba-"))
            (parent / leaf).mkdir()
    cache_dir = parent / leaf
    with contextlib.suppress(OSError):  # writable but not ours: its mtime stays
        os.utime(cache_dir)
    _prune(parent, name, cache_dir, keep, min_age_s)
    return cache_dir


def configure_numba_cache(package_root: Path, name: str, version: str) -> Path:
    """Point numba's on-disk cache at :func:`numba_cache_dir`; returns the directory.

    Call it before the package's kernels are decorated: it sets ``NUMBA_CACHE_DIR`` (and
    ``numba.config.CACHE_DIR`` when numba is already imported), which numba's cache locator
    reads when a ``cache=True`` dispatcher is created.
    """
    cache_dir = numba_cache_dir(package_root, name, version)
    os.environ[_ENV_PARENT] = str(cache_dir.parent)
    os.environ[_ENV_DIR] = os.environ["NUMBA_CACHE_DIR"] = str(cache_dir)
    numba = sys.modules.get("numba")
    if numba is not None:
        numba.config.CACHE_DIR = str(cache_dir)
    return cache_dir

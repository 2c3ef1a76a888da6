"""``.npz`` files read safely (``allow_pickle=False``, one-line errors) and written
atomically (a temporary file in the destination folder, flushed and renamed), and output
paths checked before any work.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError

if TYPE_CHECKING:
    pass

Array = NDArray[np.float64]
StrArray = NDArray[np.str_]
PathLike = str | os.PathLike[str]

__all__ = ["read_npz", "write_npz", "atomic_output", "check_output_path", "prepare_output"]


# ---------------------------------------------------------------------------- helpers
def one_line(text: object) -> str:
    """Collapse a message to a single line."""
    s = " ".join(str(text).split())
    return s if s else "unknown error"


def exception_text(exc: BaseException) -> str:
    msg = one_line(exc)
    return type(exc).__name__ if msg == "unknown error" else msg


# ---------------------------------------------------------------------------- npz files
def read_npz(path: PathLike, what: str = "file") -> dict[str, NDArray[Any]]:
    """Load every array of an ``.npz`` file eagerly, with ``allow_pickle=False``.

    Args:
        path: the file.
        what: what the file is, for messages ("log", "estimate").

    Returns:
        Key → array.

    Raises:
        ContactResidualsError: missing/unreadable file, not an npz archive, truncated or corrupt
            archive, or object (pickled) arrays.
    """
    p = Path(path)
    if not p.exists():
        raise ContactResidualsError(f"{what} file not found: {p}")
    if p.is_dir():
        raise ContactResidualsError(f"{what} path {p} is a directory, not an .npz file")
    try:
        with open(p, "rb") as fh:
            magic = fh.read(6)
    except PermissionError:
        raise ContactResidualsError(
            f"{what} file {p} is not readable (permission denied)"
        ) from None
    if not (magic.startswith((b"PK", b"\x93NUMPY", b"\x80"))):  # zip, npy, pickle
        raise ContactResidualsError(f"{what} file {p} is not an .npz archive (not a zip file)")
    try:
        loaded = np.load(p, allow_pickle=False)
    except PermissionError:
        raise ContactResidualsError(
            f"{what} file {p} is not readable (permission denied)"
        ) from None
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise ContactResidualsError(
                f"{what} file {p} contains pickled (object) data, which is refused; "
                "store strings as numpy unicode arrays"
            ) from None
        raise ContactResidualsError(
            f"{what} file {p} is not an .npz archive ({exception_text(exc)})"
        ) from None
    except Exception as exc:  # truncated header, bad zip, ...
        raise ContactResidualsError(
            f"{what} file {p} is not a readable .npz archive ({exception_text(exc)})"
        ) from None
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise ContactResidualsError(f"{what} file {p} is a single .npy array, not an .npz archive")
    out: dict[str, NDArray[Any]] = {}
    with loaded:
        for key in loaded.files:
            try:
                out[key] = np.asarray(loaded[key])
            except ValueError as exc:
                if "pickle" in str(exc).lower():
                    raise ContactResidualsError(
                        f"{what} file {p}: key {key!r} is an object (pickled) array, which is "
                        "refused; store strings as numpy unicode arrays"
                    ) from None
                raise ContactResidualsError(
                    f"{what} file {p}: key {key!r} is corrupt ({exception_text(exc)})"
                ) from None
            except Exception as exc:  # BadZipFile, EOFError, zlib.error, OSError, ...
                raise ContactResidualsError(
                    f"{what} file {p} is truncated or corrupt at key {key!r} "
                    f"({exception_text(exc)})"
                ) from None
    return out


def to_saveable(key: str, value: Any) -> NDArray[Any]:
    """An array that ``np.savez`` stores without pickling (strings → unicode)."""
    if isinstance(value, Mapping):
        value = json.dumps(value)
    a = np.asarray(value)
    if a.dtype.kind == "O":
        try:
            if all(isinstance(v, str) for v in a.flat):
                return a.astype(str) if a.size else np.zeros(a.shape, dtype="<U1")
        except TypeError:
            pass
        raise ContactResidualsError(
            f"cannot save {key!r}: object arrays are not allowed (got {type(value).__name__})"
        )
    if a.dtype.kind not in "biufcUS":
        raise ContactResidualsError(f"cannot save {key!r}: unsupported dtype {a.dtype}")
    return a


def saveable_arrays(data: Mapping[str, Any]) -> dict[str, NDArray[Any]]:
    """Key → saveable array (see :func:`to_saveable`), with one-line errors."""
    out: dict[str, NDArray[Any]] = {}
    for key, value in data.items():
        try:
            out[str(key)] = to_saveable(str(key), value)
        except ContactResidualsError:
            raise
        except Exception as exc:  # ragged sequences, ...
            raise ContactResidualsError(f"{key} is not an array ({exception_text(exc)})") from None
    return out


@contextlib.contextmanager
def atomic_output(path: PathLike) -> Iterator[Path]:
    """A temporary file beside ``path`` (its folder created if needed), fsync'ed and renamed
    over ``path`` when the block succeeds; on any failure it is removed and ``path`` is
    untouched. The caller writes the temporary path.
    """
    dest = Path(path)
    if dest.is_dir():
        raise ContactResidualsError(f"output {dest} is a directory")
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    with contextlib.suppress(OSError):  # make the rename durable; not fatal if unsupported
        dfd = os.open(dest.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def write_npz(path: PathLike, arrays: Mapping[str, Any]) -> Path:
    """Atomically write arrays to an ``.npz`` file (uncompressed, :func:`atomic_output`).

    Args:
        path: destination (written exactly as given, no ``.npz`` is appended).
        arrays: key → array-like; strings become numpy unicode arrays, a dict becomes a 0-d
            JSON string.

    Returns:
        The destination path.

    Raises:
        ContactResidualsError: a value that cannot be stored without pickling.
        OSError: the destination cannot be written.
    """
    data = saveable_arrays(arrays)
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **data)  # type: ignore[arg-type]
    return Path(path)


def check_output_path(out: PathLike, inputs: Iterable[PathLike] = ()) -> Path:
    """Refuse an output path that is an input file or a directory (nothing is created).

    Args:
        out: the output file.
        inputs: input files that must not be overwritten.

    Raises:
        ContactResidualsError: ``out`` is one of ``inputs``, an existing directory, or its parent
            is an existing non-directory.
    """
    o = Path(out)
    if o.is_dir():
        raise ContactResidualsError(f"output {o} is a directory, expected a file path")
    for parent in o.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ContactResidualsError(f"output folder {parent} is not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ContactResidualsError(f"output folder {parent} is not writable")
            break
    for inp in inputs:
        i = Path(inp)
        same = False
        if o.exists() and i.exists():
            with contextlib.suppress(OSError):
                same = os.path.samefile(o, i)
        same = same or o.resolve() == i.resolve()
        if same:
            raise ContactResidualsError(
                f"output {o} is the input file {i}; choose another output path"
            )
    return o


def prepare_output(out: PathLike, inputs: Iterable[PathLike] = ()) -> Path:
    """:func:`check_output_path`, then create the output's parent folder."""
    o = check_output_path(out, inputs)
    try:
        o.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ContactResidualsError(
            f"cannot create output folder {o.parent}: {exception_text(exc)}"
        ) from None
    return o

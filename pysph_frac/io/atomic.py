"""Atomic file replacement.

A simulation can be killed at any moment (wall-clock limit, Ctrl-C, node failure). Every file
that a later run or a viewer reads -- ``.pvd`` collections, checkpoints, JSON summaries -- is
therefore written to a temporary file in the *same directory* and moved over the target with
:func:`os.replace`, which is atomic on POSIX and Windows when source and target share a file
system. A reader sees either the complete old file or the complete new one, never a torn write.

Temporary files are named ``.<basename>.<pid>.tmp``: hidden, tied to the writing process, and
matched by the project's ``*.tmp`` ignore rule. Two threads of one process must not write the
same target concurrently.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = ["atomic_path", "atomic_write", "sync_file", "temp_path_for", "write_json_atomic"]


def temp_path_for(path: str | os.PathLike[str]) -> Path:
    """Return the temporary sibling used while `path` is being written.

    Parameters
    ----------
    path : str or os.PathLike
        Final destination.

    Returns
    -------
    pathlib.Path
        ``<dir>/.<basename>.<pid>.tmp``. Same directory, so that :func:`os.replace` never
        crosses a file-system boundary (which would make it a non-atomic copy or fail).
    """
    p = Path(path)
    return p.with_name(f".{p.name}.{os.getpid()}.tmp")


def _fsync_file(path: Path) -> None:
    """Flush a file written by someone else (a C library) to stable storage."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(directory: Path) -> None:
    """Persist a rename by syncing its directory; best effort (not possible on Windows)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _unlink_quietly(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass


@contextmanager
def atomic_write(
    path: str | os.PathLike[str], mode: str = "w", encoding: str | None = "utf-8",
    durable: bool = True,
) -> Iterator[IO[Any]]:
    """Open a temporary file that replaces `path` only if the block completes.

    Parameters
    ----------
    path : str or os.PathLike
        Final destination. Its directory must exist.
    mode : str, default "w"
        ``"w"``/``"wt"`` for text or ``"wb"`` for bytes. Only truncating write modes make sense:
        the temporary file always starts empty.
    encoding : str or None, default "utf-8"
        Text encoding (ignored in binary mode). Fixed by default so files do not depend on
        the locale of the machine that wrote them.
    durable : bool, default True
        fsync the file and its directory, so that the new content survives a power cut
        or an OS crash.  False: atomic only against a crash of the process (a reader
        still never sees a torn file), for records rewritten every few steps whose
        durability comes from elsewhere (:func:`sync_file` at each checkpoint).

    Yields
    ------
    file object
        Write to it inside the ``with`` block.

    Notes
    -----
    On normal exit the data are flushed (and fsync'ed if `durable`), then moved over `path` with
    :func:`os.replace`. If the block (or the replace) raises, the temporary file is removed,
    any existing `path` is left untouched, and the exception propagates.
    """
    if mode not in ("w", "wt", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w', 'wt' or 'wb', got {mode!r}")
    target = Path(path)
    tmp = temp_path_for(target)
    text_encoding = None if "b" in mode else encoding
    try:
        with open(tmp, mode, encoding=text_encoding) as f:
            yield f
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        _unlink_quietly(tmp)
        if exc.filename is None and exc.errno is not None:  # name the file (a full disk)
            raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from exc
        raise
    except BaseException:
        _unlink_quietly(tmp)
        raise
    if durable:
        _fsync_dir(target.parent)


def sync_file(path: str | os.PathLike[str]) -> None:
    """Make a file written with ``atomic_write(..., durable=False)`` durable: fsync it
    and its directory (nothing when it does not exist)."""
    p = Path(path)
    if not p.exists():
        return
    _fsync_file(p)
    _fsync_dir(p.parent)


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path for libraries that write by file name (VTK, h5py).

    Parameters
    ----------
    path : str or os.PathLike
        Final destination. Its directory must exist.

    Yields
    ------
    pathlib.Path
        Temporary path in the same directory. The library must have written *and closed*
        the file by the end of the ``with`` block.

    Raises
    ------
    FileNotFoundError
        If the block finished without creating the temporary file.

    Notes
    -----
    On success the file is fsync'ed and moved over `path`; on any exception it is deleted
    and an existing `path` is left as it was.
    """
    target = Path(path)
    tmp = temp_path_for(target)
    _unlink_quietly(tmp)  # a stale file from a crashed process that had the same pid
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"{tmp} was not created while writing {target}")
        _fsync_file(tmp)
        os.replace(tmp, target)
    except OSError as exc:
        _unlink_quietly(tmp)
        if exc.filename is None and exc.errno is not None:  # name the file (a full disk)
            raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from exc
        raise
    except BaseException:
        _unlink_quietly(tmp)
        raise
    _fsync_dir(target.parent)


def _json_default(obj: Any) -> Any:
    """Convert NumPy values that :mod:`json` cannot encode into plain Python."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def _strict(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(obj, float | np.floating):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _strict(obj.tolist())
    return obj


def write_json_atomic(path: str | os.PathLike[str], obj: Any, durable: bool = True) -> None:
    """Write `obj` as JSON, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file.
    obj : Any
        JSON-compatible data. NumPy scalars and arrays (and paths) are converted to
        Python numbers, lists and strings; NaN and infinities to null (strict JSON).
    durable : bool, default True
        As in :func:`atomic_write`.

    Notes
    -----
    ``indent=2`` and sorted keys keep the files diff-friendly and reproducible.
    """
    with atomic_write(path, "w", durable=durable) as f:
        json.dump(_strict(obj), f, indent=2, sort_keys=True, default=_json_default,
                  allow_nan=False)
        f.write("\n")

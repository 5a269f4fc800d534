"""Exact restart files (HDF5, via h5py).

A checkpoint holds everything needed to continue a run bit for bit: the particle arrays with
their exact dtypes and shapes, scalar run state (time, step, dt, output counters, RNG state as
JSON text, ...), and the resolved scene configuration. It is an *exact* format tied to this
package's version, not a portable interchange format (the VTU files are that).

Layout (format version 1)::

    /             attrs: format="pysph_frac.checkpoint", format_version=1,
                         pysph_frac_version, scene_sha256,
                         created (ISO-8601 UTC, e.g. "2025-01-31T12:00:00Z")
    /state        attrs: one per run-state value, plus attrs_json (all of them as JSON)
    /particles/   one uncompressed dataset per array
    /scene_toml   UTF-8 string dataset: the resolved scene file

The typed HDF5 attributes under ``/state`` make the file readable with ``h5dump`` or HDFView;
``attrs_json`` is what :func:`load_checkpoint` uses, because HDF5 cannot tell ``True`` from
``1`` or ``[2.0]`` from ``2.0`` once read back through NumPy, and a restart must not silently
turn a step counter into a float.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import logging
import os
import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_write

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "checkpoint_name",
    "latest_checkpoint",
    "load_checkpoint",
    "save_checkpoint",
]

logger = logging.getLogger(__name__)

FORMAT = "pysph_frac.checkpoint"
FORMAT_VERSION = 1

_NAME_RE = re.compile(r"^checkpoint_(\d+)\.h5$")
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_RESERVED_ATTRS = ("attrs_json",)
_STATE_KEYS = ("arrays", "attrs", "scene_toml")


def _package_version() -> str:
    try:
        import pysph_frac
    except ImportError:  # the compiled core may be missing; the version is only informative
        return "unknown"
    return str(getattr(pysph_frac, "__version__", "unknown"))


def checkpoint_name(step: int) -> str:
    """File name of the checkpoint taken at time step `step`.

    Zero-padded to nine digits so that lexical and numerical order agree in directory
    listings; :func:`latest_checkpoint` parses the number and does not rely on it.
    """
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
        raise ValueError(f"step must be a non-negative integer, got {step!r}")
    return f"checkpoint_{int(step):09d}.h5"


def _normalise_attr(name: str, value: Any) -> Any:
    """Validate one run-state value and convert NumPy scalars to Python types."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, (bool, str, float)):
        return value
    if isinstance(value, int):
        if not _INT64_MIN <= value <= _INT64_MAX:
            raise ValueError(f"attrs[{name!r}] = {value} does not fit in int64")
        return value
    if isinstance(value, (list, tuple)):
        items = []
        for v in value:
            if isinstance(v, np.generic):
                v = v.item()
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError(f"attrs[{name!r}] lists may hold only numbers, got {v!r}")
            if isinstance(v, int) and not _INT64_MIN <= v <= _INT64_MAX:
                raise ValueError(f"attrs[{name!r}] element {v} does not fit in int64")
            items.append(v)
        return items
    raise TypeError(
        f"attrs[{name!r}] must be int, float, str, bool or a list of numbers, "
        f"got {type(value).__name__}"
    )


def _hdf5_attr_value(value: Any) -> Any:
    """The typed HDF5 attribute written next to the JSON copy (for human inspection)."""
    if isinstance(value, list):
        if all(isinstance(v, int) for v in value) and value:
            return np.asarray(value, dtype=np.int64)
        return np.asarray(value, dtype=np.float64)
    if isinstance(value, bool):
        return np.bool_(value)
    if isinstance(value, int):
        return np.int64(value)
    return value


def _validate_state(path: Path, state: Mapping[str, Any]) -> tuple[dict, dict, str]:
    unknown = set(state) - set(_STATE_KEYS)
    if unknown:
        raise ValueError(f"checkpoint state for {path}: unknown keys {sorted(unknown)}")
    arrays_in = state.get("arrays", {})
    attrs_in = state.get("attrs", {})
    scene_toml = state.get("scene_toml", "")
    if not isinstance(scene_toml, str):
        raise TypeError(f"scene_toml must be str, got {type(scene_toml).__name__}")

    arrays: dict[str, np.ndarray] = {}
    for name, value in arrays_in.items():
        if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
            raise ValueError(f"invalid array name {name!r} (non-empty, no '/')")
        arr = np.asarray(value)
        if arr.dtype.kind in "OUV" and arr.dtype.names is None:
            raise TypeError(f"arrays[{name!r}] has dtype {arr.dtype}, which HDF5 cannot store")
        arrays[name] = arr

    attrs: dict[str, Any] = {}
    for name, value in attrs_in.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"invalid attribute name {name!r}")
        if name in _RESERVED_ATTRS:
            raise ValueError(f"attribute name {name!r} is reserved")
        attrs[name] = _normalise_attr(name, value)
    return arrays, attrs, scene_toml


def save_checkpoint(path: str | os.PathLike[str], state: Mapping[str, Any]) -> None:
    """Write a checkpoint file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination, normally ``<dir>/checkpoint_name(step)``. Replaced only once the new file
        is complete, so a crash during the save keeps the previous checkpoint usable.
    state : mapping
        ``{"arrays": {name: ndarray}, "attrs": {name: value}, "scene_toml": str}``.
        Arrays are stored uncompressed with their exact dtype and shape (restarts must be
        bitwise). Attribute values may be int, float, str, bool, or a list of numbers; they
        come back from :func:`load_checkpoint` with the same Python types (tuples as lists).

    Raises
    ------
    ValueError, TypeError
        If `state` holds something that cannot be stored faithfully. Nothing is written.
    OSError
        If writing fails; an existing file at `path` is left intact.
    """
    import h5py

    target = Path(path)
    arrays, attrs, scene_toml = _validate_state(target, state)
    attrs_json = json.dumps(attrs, sort_keys=True)

    # The file is built in memory and written by Python in one piece: HDF5 reports a
    # failed write (a full disk) only when it flushes, from a destructor, and can crash
    # there; a Python write raises a clean OSError, and atomic_write removes its
    # temporary file.
    buf = io.BytesIO()
    with h5py.File(buf, "w", track_order=True) as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = np.int64(FORMAT_VERSION)
        f.attrs["pysph_frac_version"] = _package_version()
        f.attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        f.attrs["scene_sha256"] = hashlib.sha256(scene_toml.encode("utf-8")).hexdigest()

        grp_state = f.create_group("state", track_order=True)
        for name, value in attrs.items():
            grp_state.attrs[name] = _hdf5_attr_value(value)
        grp_state.attrs["attrs_json"] = attrs_json

        grp_particles = f.create_group("particles", track_order=True)
        for name, arr in arrays.items():
            grp_particles.create_dataset(name, data=arr)

        f.create_dataset("scene_toml", data=scene_toml, dtype=h5py.string_dtype("utf-8"))
    with atomic_write(target, "wb") as fh:
        fh.write(buf.getbuffer())


def _check_format(f: Any, path: Path) -> None:
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode("utf-8", "replace")
    if fmt != FORMAT:
        raise ValueError(f"{path} is not a pysph_frac checkpoint (format={fmt!r})")
    version = f.attrs.get("format_version")
    if not isinstance(version, (int, np.integer)) or int(version) != FORMAT_VERSION:
        raise ValueError(
            f"{path}: unsupported checkpoint format_version {version!r} "
            f"(this pysph_frac reads version {FORMAT_VERSION})"
        )


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Parameters
    ----------
    path : str or os.PathLike
        Checkpoint file.

    Returns
    -------
    dict
        ``{"arrays": {name: ndarray}, "attrs": {name: value}, "scene_toml": str}``, with
        arrays bitwise equal to those saved and attribute values of the saved Python types.

    Raises
    ------
    FileNotFoundError
        If `path` does not exist.
    OSError
        If the file is not readable HDF5 (e.g. truncated) or lacks parts of the layout.
    ValueError
        If it is HDF5 but not a pysph_frac checkpoint of a supported format version.
    """
    import h5py

    target = Path(path)
    if not target.is_file():
        raise FileNotFoundError(errno.ENOENT, "checkpoint not found", str(target))
    try:
        f = h5py.File(target, "r")
    except OSError as exc:
        raise OSError(f"cannot open checkpoint {target}: {exc}") from exc
    with f:
        _check_format(f, target)
        try:
            raw_json = f["state"].attrs["attrs_json"]
            if isinstance(raw_json, bytes):
                raw_json = raw_json.decode("utf-8")
            attrs = json.loads(raw_json)
            if not isinstance(attrs, dict):
                raise TypeError("attrs_json is not a JSON object")
            arrays: dict[str, np.ndarray] = {}
            for name, obj in f["particles"].items():
                if not isinstance(obj, h5py.Dataset):
                    raise TypeError(f"/particles/{name} is not a dataset")
                arrays[name] = np.asarray(obj[()])
            scene_toml = f["scene_toml"].asstr()[()]
        except (KeyError, OSError, ValueError, TypeError) as exc:
            raise OSError(f"corrupt checkpoint {target}: {exc}") from exc
    return {"arrays": arrays, "attrs": attrs, "scene_toml": str(scene_toml)}


def latest_checkpoint(directory: str | os.PathLike[str]) -> Path | None:
    """Most recent usable checkpoint in `directory`.

    Parameters
    ----------
    directory : str or os.PathLike
        Folder holding ``checkpoint_<step>.h5`` files. Other files are ignored.

    Returns
    -------
    pathlib.Path or None
        The file with the highest step that loads without error, or None if there is none
        (or the folder does not exist). Unreadable files are skipped with a warning: a run
        killed mid-save, or a damaged file, must not prevent restarting from an older one.
    """
    folder = Path(directory)
    if not folder.is_dir():
        return None
    candidates = []
    for p in folder.iterdir():
        m = _NAME_RE.match(p.name)
        if m and p.is_file():
            candidates.append((int(m.group(1)), p))
    for _, p in sorted(candidates, reverse=True):
        try:
            load_checkpoint(p)
        except (OSError, ValueError) as exc:
            logger.warning("skipping unusable checkpoint %s: %s", p, exc)
            continue
        return p
    return None

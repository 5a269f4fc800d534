"""Particle snapshots as VTK XML UnstructuredGrid (``.vtu``) files plus a ``.pvd`` collection.

Each particle is one ``VTK_VERTEX`` cell, so ParaView shows the points without a glyph filter
and every point-data array is available to its filters. Files use appended *raw* binary data
with 64-bit block headers, little-endian: the fastest and smallest uncompressed encoding that
every VTK reader accepts (see architecture notes B1). VTK's writer defaults (base64, zlib level
5, 32-bit headers, which cap a block at 4 GiB) are all overridden explicitly.

VTK is imported lazily, module by module (``vtkmodules.vtkIOXML`` and friends, ~0.4 s), never
as ``import vtk`` (~3 s), so that importing :mod:`pysph_frac` stays cheap for runs without output.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from .atomic import atomic_path, atomic_write

__all__ = ["PVDCollection", "read_vtu", "write_vtu"]

_COMPRESSORS = (None, "zlib", "lz4")


class _ErrorCollector:
    """Record VTK error messages instead of letting VTK print them.

    VTK readers and writers do not raise: on a truncated file the XML reader logs an error and
    returns an empty or partial grid (architecture notes B1, measured). Observing ``ErrorEvent``
    is the only reliable way to notice. The XML parser and the pipeline executive report through
    their own objects, so they are observed too (which also keeps stderr clean).
    """

    def __init__(self) -> None:
        from vtkmodules.util.misc import calldata_type
        from vtkmodules.util.vtkConstants import VTK_STRING
        from vtkmodules.vtkCommonCore import vtkCommand, vtkObject

        self._event = vtkCommand.ErrorEvent
        messages: list[str] = []
        self.messages = messages

        # Closes over the list, not `self`: VTK holds the callback from C++, where Python's
        # garbage collector cannot see a reference cycle back to this object.
        @calldata_type(VTK_STRING)
        def _callback(obj: Any, event: str, message: Any = None) -> None:
            messages.append(_clean_vtk_message(message) if message else event)

        self._callback = _callback
        # vtkXMLReader.Set*ErrorObserver want a vtkCommand, not a callable: register the
        # callback on a holder object and hand out the vtkCommand that wraps it.
        self._holder = vtkObject()
        self._command = self._holder.GetCommand(self._holder.AddObserver(self._event, _callback))

    def attach(self, algorithm: Any) -> None:
        """Observe `algorithm`, its executive and, for XML readers, its parser."""
        algorithm.AddObserver(self._event, self._callback)
        algorithm.GetExecutive().AddObserver(self._event, self._callback)
        if hasattr(algorithm, "SetParserErrorObserver"):
            algorithm.SetParserErrorObserver(self._command)
            algorithm.SetReaderErrorObserver(self._command)

    def summary(self) -> str:
        unique = list(dict.fromkeys(m for m in self.messages if m))
        return "; ".join(unique) or "unknown VTK error"


def _clean_vtk_message(message: str) -> str:
    """Keep the human-readable line of a VTK error (drop the source-file prefix and dumps)."""
    lines = [ln.strip() for ln in str(message).splitlines() if ln.strip()]
    for ln in lines:
        if ln.startswith("ERROR: In "):
            continue
        # "vtkClassName (0x55d0...): text" -> "vtkClassName: text"
        head, sep, text = ln.partition("): ")
        if sep and " (0x" in head:
            return f"{head.split(' (0x')[0]}: {text}"
        return ln
    return lines[0] if lines else ""


def _prepare_array(name: str, values: Any, n: int) -> np.ndarray:
    """Check one point-data array and make it contiguous, native-endian and VTK-typed."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"point_data names must be non-empty strings, got {name!r}")
    arr = np.asarray(values)
    if arr.ndim not in (1, 2) or arr.shape[0] != n:
        raise ValueError(
            f"point_data[{name!r}] must have shape ({n},) or ({n}, k), got {arr.shape}"
        )
    if arr.ndim == 2 and arr.shape[1] == 0:
        raise ValueError(f"point_data[{name!r}] has zero components")
    if arr.dtype == np.bool_:
        arr = arr.astype(np.uint8)  # VTK has no boolean array type that XML can store
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"point_data[{name!r}] has unsupported dtype {arr.dtype}")
    if not arr.dtype.isnative:
        arr = arr.astype(arr.dtype.newbyteorder("="))
    return np.ascontiguousarray(arr)


def write_vtu(
    path: str | os.PathLike[str],
    points: np.ndarray,
    point_data: Mapping[str, np.ndarray],
    time: float,
    compression: str | None = None,
) -> None:
    """Write one particle snapshot as a ``.vtu`` file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file; its directory must exist. Replaced only once fully written.
    points : ndarray, shape (N, 3)
        Particle positions [m]; stored as Float64.
    point_data : mapping of str to ndarray
        Per-particle arrays of shape (N,) (scalars) or (N, k) (k-component vectors, e.g.
        velocity with k = 3). Integer and floating dtypes are stored unchanged (int8, int32,
        int64, float64, ...); boolean arrays are stored as UInt8.
    time : float
        Simulated time [s], stored as the FieldData array ``TimeValue`` that VTK's XML readers
        use as the time of the file.
    compression : {None, "zlib", "lz4"}, default None
        Block compressor. None is fastest and reads back fastest; zlib is ~30 % smaller on
        particle data but ~15x slower to write; lz4 is a middle ground.

    Raises
    ------
    ValueError, TypeError
        On inconsistent shapes, unsupported dtypes or an unknown `compression`.
    OSError
        If VTK reports an error while writing. An existing file at `path` is left intact.
    """
    if compression not in _COMPRESSORS:
        raise ValueError(f"compression must be one of {_COMPRESSORS}, got {compression!r}")
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    n = pts.shape[0]
    arrays = {name: _prepare_array(name, values, n) for name, values in point_data.items()}
    time = float(time)

    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkDoubleArray, vtkPoints
    from vtkmodules.vtkCommonDataModel import VTK_VERTEX, vtkCellArray, vtkUnstructuredGrid
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridWriter

    grid = vtkUnstructuredGrid()

    # Zero-copy wrappers: `numpy_to_vtk(deep=False)` keeps a reference to the NumPy buffer on
    # the VTK array object, and all of them live until this function returns.
    vtk_points = vtkPoints()
    vtk_points.SetData(numpy_to_vtk(pts, deep=False))
    grid.SetPoints(vtk_points)

    # One vertex cell per particle: offsets 0..N, connectivity 0..N-1.
    ids = np.arange(n + 1, dtype=np.int64)
    cells = vtkCellArray()
    cells.SetData(
        numpy_to_vtkIdTypeArray(ids, deep=True),
        numpy_to_vtkIdTypeArray(ids[:n].copy(), deep=True),
    )
    grid.SetCells(VTK_VERTEX, cells)

    pd = grid.GetPointData()
    for name, arr in arrays.items():
        vtk_arr = numpy_to_vtk(arr, deep=False)
        vtk_arr.SetName(name)
        pd.AddArray(vtk_arr)

    time_value = vtkDoubleArray()
    time_value.SetName("TimeValue")
    time_value.SetNumberOfTuples(1)
    time_value.SetValue(0, time)
    grid.GetFieldData().AddArray(time_value)

    writer = vtkXMLUnstructuredGridWriter()
    errors = _ErrorCollector()
    errors.attach(writer)
    writer.SetInputData(grid)
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()
    writer.SetHeaderTypeToUInt64()
    writer.SetByteOrderToLittleEndian()
    if compression is None:
        writer.SetCompressorTypeToNone()
    elif compression == "zlib":
        writer.SetCompressorTypeToZLib()
    else:
        writer.SetCompressorTypeToLZ4()

    target = Path(path)
    with atomic_path(target) as tmp:
        writer.SetFileName(str(tmp))
        ok = writer.Write()
        if ok != 1 or errors.messages:
            raise OSError(f"failed to write VTU file {target}: {errors.summary()}")


def read_vtu(
    path: str | os.PathLike[str],
) -> tuple[np.ndarray, dict[str, np.ndarray], float | None]:
    """Read a ``.vtu`` file written by :func:`write_vtu` (or any unstructured grid).

    Parameters
    ----------
    path : str or os.PathLike
        File to read.

    Returns
    -------
    points : ndarray, shape (N, 3), float64
    point_data : dict of str to ndarray
        Shape (N,) for one-component arrays, (N, k) otherwise; dtypes as stored.
    time : float or None
        The ``TimeValue`` field-data value, or None if the file has none.

    Raises
    ------
    FileNotFoundError
        If `path` does not exist.
    OSError
        If VTK reports an error or the number of points read differs from the file header
        (truncated or corrupt files: VTK itself neither raises nor returns a failure code).
    """
    target = Path(path)
    if not target.is_file():
        raise FileNotFoundError(2, "VTU file not found", str(target))

    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

    reader = vtkXMLUnstructuredGridReader()
    errors = _ErrorCollector()
    errors.attach(reader)
    reader.SetFileName(str(target))
    reader.Update()
    if not errors.messages and not _ends_with_closing_tag(target):
        # Measured: losing only the tail of the appended data block raises no VTK error.
        errors.messages.append("file is truncated (no closing </VTKFile> tag)")
    if errors.messages:
        raise OSError(f"cannot read VTU file {target}: {errors.summary()}")
    grid = reader.GetOutput()
    n = grid.GetNumberOfPoints()
    if n != reader.GetNumberOfPoints():
        raise OSError(
            f"cannot read VTU file {target}: header declares {reader.GetNumberOfPoints()} "
            f"points but {n} were read"
        )

    vtk_points = grid.GetPoints()
    if vtk_points is None or n == 0:
        points = np.zeros((0, 3), dtype=np.float64)
    else:
        points = np.array(vtk_to_numpy(vtk_points.GetData()), dtype=np.float64)

    point_data: dict[str, np.ndarray] = {}
    pd = grid.GetPointData()
    for i in range(pd.GetNumberOfArrays()):
        vtk_arr = pd.GetArray(i)
        if vtk_arr is None:  # not a numeric array (e.g. strings): not ours, skip
            continue
        arr = np.array(vtk_to_numpy(vtk_arr))  # copy: independent of the reader's memory
        k = vtk_arr.GetNumberOfComponents()
        arr = arr.reshape(n) if k == 1 else arr.reshape(n, k)
        point_data[vtk_arr.GetName()] = arr

    time: float | None = None
    time_arr = grid.GetFieldData().GetArray("TimeValue")
    if time_arr is not None and time_arr.GetNumberOfTuples() > 0:
        time = float(time_arr.GetTuple1(0))
    return points, point_data, time


def _ends_with_closing_tag(path: Path) -> bool:
    """Whether the file ends with ``</VTKFile>``: a cheap truncation check for appended data."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        f.seek(max(0, size - 64))
        return f.read().rstrip().endswith(b"</VTKFile>")


class PVDCollection:
    """A ParaView ``.pvd`` collection: the list of (time, file) pairs of one time series.

    The whole file is rewritten atomically after every change, so a run killed at any point
    leaves a collection that opens in ParaView and lists every snapshot completed so far.
    Opening an existing collection loads its entries, so a resumed run appends to it; call
    :meth:`truncate_after` with the restart time first to drop snapshots that the restarted
    run will write again.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.pvd`` file. It is created on the first :meth:`add`.

    Raises
    ------
    ValueError
        If `path` exists but is not a readable VTK collection file.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._entries: list[tuple[float, str]] = []
        if self.path.exists():
            self._entries = self._load()

    def _load(self) -> list[tuple[float, str]]:
        try:
            root = ET.parse(self.path).getroot()
        except ET.ParseError as exc:
            raise ValueError(f"{self.path} is not a valid .pvd file: {exc}") from exc
        if root.tag != "VTKFile" or root.get("type") != "Collection":
            raise ValueError(f"{self.path} is not a VTK Collection file")
        entries = []
        for ds in root.iter("DataSet"):
            file = ds.get("file")
            timestep = ds.get("timestep")
            if file is None or timestep is None:
                raise ValueError(f"{self.path}: DataSet element without 'file' or 'timestep'")
            try:
                entries.append((float(timestep), file))
            except ValueError as exc:
                raise ValueError(f"{self.path}: bad timestep {timestep!r}") from exc
        entries.sort(key=lambda e: e[0])
        return entries

    @property
    def entries(self) -> list[tuple[float, str]]:
        """``(time, file)`` pairs sorted by time; `file` is relative to the ``.pvd``'s folder."""
        return list(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def add(self, time: float, vtu_path: str | os.PathLike[str]) -> None:
        """Register a snapshot and rewrite the ``.pvd``.

        Parameters
        ----------
        time : float
            Simulated time of the snapshot [s]; must be finite.
        vtu_path : str or os.PathLike
            The snapshot file, as a normal path (absolute, or relative to the current working
            directory). It is stored relative to the ``.pvd``'s directory so that the output
            folder can be moved or copied as a whole.

        Notes
        -----
        Adding a file that is already listed replaces its entry (the file was overwritten,
        e.g. by a restarted run), so a series never lists one file twice.
        """
        time = float(time)
        if not math.isfinite(time):
            raise ValueError(f"time must be finite, got {time}")
        rel = os.path.relpath(os.path.abspath(vtu_path), os.path.abspath(self.path.parent))
        rel = Path(rel).as_posix()
        entries = [e for e in self._entries if e[1] != rel]
        entries.append((time, rel))
        entries.sort(key=lambda e: e[0])  # stable: equal times keep insertion order
        self._entries = entries
        self._write()

    def truncate_after(self, time: float) -> None:
        """Drop entries with ``timestep > time`` and rewrite the ``.pvd``.

        Used on restart from a checkpoint taken at `time`: later snapshots belong to the
        abandoned continuation and will be written again. The snapshot files themselves are
        not deleted.
        """
        time = float(time)
        self._entries = [e for e in self._entries if e[0] <= time]
        self._write()

    def _write(self) -> None:
        lines = [
            '<?xml version="1.0"?>',
            '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
            "  <Collection>",
        ]
        for t, file in self._entries:
            # repr() is the shortest string that round-trips the float exactly.
            lines.append(
                f'    <DataSet timestep="{t!r}" group="" part="0" file={quoteattr(file)}/>'
            )
        lines += ["  </Collection>", "</VTKFile>", ""]
        with atomic_write(self.path, "w") as f:
            f.write("\n".join(lines))

"""Tests for pysph_frac.io: atomic writes, VTU/PVD output, HDF5 checkpoints."""

from __future__ import annotations

import json
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from pysph_frac.io import atomic
from pysph_frac.io.atomic import atomic_path, atomic_write, sync_file, write_json_atomic
from pysph_frac.io.checkpoint import (
    checkpoint_name,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from pysph_frac.io.vtu import PVDCollection, read_vtu, write_vtu

h5py = pytest.importorskip("h5py")
pytest.importorskip("vtkmodules.vtkIOXML")


def _tmp_files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def _particles(n: int, seed: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    points = rng.standard_normal((n, 3))
    data = {
        "velocity": rng.standard_normal((n, 3)),
        "rho": 1000.0 + rng.standard_normal(n),
        "id": np.arange(n, dtype=np.int64) + 2**40,
        "tag": rng.integers(-5, 5, n).astype(np.int8),
        "cell": rng.integers(0, 2**31 - 1, n).astype(np.int32),
    }
    return points, data


def _vtk_counts(path: Path) -> tuple[int, int]:
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    return grid.GetNumberOfPoints(), grid.GetNumberOfCells()


# --------------------------------------------------------------------------------------------
# atomic
# --------------------------------------------------------------------------------------------


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    with atomic_write(target) as f:
        f.write("one")
    with atomic_write(target) as f:
        f.write("two")
    assert target.read_text() == "two"
    assert _tmp_files(tmp_path) == []


def test_atomic_write_durable_false_skips_fsync_and_sync_file_makes_it_durable(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """durable=False: the same atomic replacement without an fsync (a record rewritten
    every few steps); sync_file then fsyncs the file and its folder."""
    import pysph_frac.io.atomic as atomic

    calls: list[int] = []
    real = os.fsync
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (calls.append(fd), real(fd))[1])
    target = tmp_path / "rec.csv"
    with atomic_write(target, durable=False) as f:
        f.write("a\n")
    write_json_atomic(tmp_path / "rec.json", {"x": 1}, durable=False)
    assert calls == []
    assert target.read_text() == "a\n" and _tmp_files(tmp_path) == []
    sync_file(target)
    assert len(calls) == 2            # the file, then its folder
    sync_file(tmp_path / "missing")   # nothing to make durable
    assert len(calls) == 2
    with atomic_write(target) as f:   # the default stays durable
        f.write("b\n")
    assert len(calls) == 4


def test_atomic_write_exception_keeps_old_file(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    target.write_text("old content")
    with pytest.raises(RuntimeError, match="boom"), atomic_write(target) as f:
        f.write("new partial")
        f.flush()
        assert (tmp_path / f".a.txt.{os.getpid()}.tmp").exists()
        raise RuntimeError("boom")
    assert target.read_text() == "old content"
    assert _tmp_files(tmp_path) == []


def test_atomic_write_failing_replace_keeps_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")

    def broken_replace(src: str, dst: str) -> None:
        raise OSError("disk on fire")

    monkeypatch.setattr(atomic.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk on fire"), atomic_write(target, "wb") as f:
        f.write(b"new")
    assert target.read_bytes() == b"old"
    assert _tmp_files(tmp_path) == []


def test_atomic_write_rejects_non_write_mode(tmp_path: Path) -> None:
    with pytest.raises(ValueError), atomic_write(tmp_path / "x", "a"):
        pass


def test_atomic_path_success_and_failure(tmp_path: Path) -> None:
    target = tmp_path / "lib.dat"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and not tmp.exists()
        tmp.write_bytes(b"v1")
    assert target.read_bytes() == b"v1"

    with pytest.raises(KeyError), atomic_path(target) as tmp:
        tmp.write_bytes(b"v2 half written")
        raise KeyError("library failed")
    assert target.read_bytes() == b"v1"
    assert _tmp_files(tmp_path) == []

    with pytest.raises(FileNotFoundError), atomic_path(target):
        pass  # the "library" never created the file
    assert target.read_bytes() == b"v1"


def test_write_json_atomic_converts_numpy(tmp_path: Path) -> None:
    target = tmp_path / "summary.json"
    write_json_atomic(
        target,
        {"b": np.int64(3), "a": np.arange(3), "c": np.float32(0.5), "d": np.bool_(True)},
    )
    text = target.read_text()
    assert json.loads(text) == {"a": [0, 1, 2], "b": 3, "c": 0.5, "d": True}
    assert text.index('"a"') < text.index('"b"')  # sorted keys
    assert '\n  "a"' in text  # indent=2


# --------------------------------------------------------------------------------------------
# VTU
# --------------------------------------------------------------------------------------------


def test_vtu_round_trip_exact(tmp_path: Path) -> None:
    n = 257
    points, data = _particles(n)
    path = tmp_path / "fluid_000001.vtu"
    write_vtu(path, points, data, time=0.0125)

    assert _vtk_counts(path) == (n, n)
    pts, pd, t = read_vtu(path)
    assert t == 0.0125
    assert pts.dtype == np.float64
    np.testing.assert_array_equal(pts, points)
    assert set(pd) == set(data)
    for name, arr in data.items():
        assert pd[name].dtype == arr.dtype, name
        assert pd[name].shape == arr.shape, name
        np.testing.assert_array_equal(pd[name], arr)
    assert _tmp_files(tmp_path) == []

    head = path.read_bytes()[:400].decode("ascii", "replace")
    assert 'header_type="UInt64"' in head and 'byte_order="LittleEndian"' in head
    assert "compressor=" not in head
    assert b'<AppendedData encoding="raw">' in path.read_bytes()


def test_vtu_cells_are_vertices(tmp_path: Path) -> None:
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonDataModel import VTK_VERTEX
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

    points, _ = _particles(10)
    path = tmp_path / "v.vtu"
    write_vtu(path, points, {}, time=1.0)
    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    assert all(grid.GetCellType(i) == VTK_VERTEX for i in range(grid.GetNumberOfCells()))
    conn = vtk_to_numpy(grid.GetCells().GetConnectivityArray())
    np.testing.assert_array_equal(conn, np.arange(10))


def test_vtu_empty(tmp_path: Path) -> None:
    path = tmp_path / "empty.vtu"
    write_vtu(
        path,
        np.zeros((0, 3)),
        {"rho": np.zeros(0), "velocity": np.zeros((0, 3)), "tag": np.zeros(0, np.int8)},
        time=2.5,
    )
    assert _vtk_counts(path) == (0, 0)
    pts, pd, t = read_vtu(path)
    assert pts.shape == (0, 3)
    assert t == 2.5
    assert pd["rho"].shape == (0,)
    assert pd["velocity"].shape == (0, 3)
    assert pd["tag"].dtype == np.int8


@pytest.mark.parametrize("compression", ["zlib", "lz4"])
def test_vtu_compressed_round_trip(tmp_path: Path, compression: str) -> None:
    points, data = _particles(1000, seed=3)
    path = tmp_path / "c.vtu"
    write_vtu(path, points, data, time=3.0, compression=compression)
    assert b"compressor=" in path.read_bytes()[:400]
    pts, pd, t = read_vtu(path)
    assert t == 3.0
    np.testing.assert_array_equal(pts, points)
    for name, arr in data.items():
        np.testing.assert_array_equal(pd[name], arr)


def test_vtu_bad_input(tmp_path: Path) -> None:
    points, _ = _particles(4)
    with pytest.raises(ValueError):
        write_vtu(tmp_path / "x.vtu", points[:, :2], {}, 0.0)
    with pytest.raises(ValueError):
        write_vtu(tmp_path / "x.vtu", points, {"rho": np.zeros(3)}, 0.0)
    with pytest.raises(ValueError):
        write_vtu(tmp_path / "x.vtu", points, {}, 0.0, compression="gzip")
    assert list(tmp_path.iterdir()) == []


def test_vtu_write_failure_raises_oserror(tmp_path: Path) -> None:
    points, _ = _particles(4)
    with pytest.raises(OSError, match="no_such_dir"):
        write_vtu(tmp_path / "no_such_dir" / "x.vtu", points, {}, 0.0)


def test_vtu_overwrite_is_atomic(tmp_path: Path) -> None:
    points, data = _particles(50)
    path = tmp_path / "f.vtu"
    write_vtu(path, points, data, 1.0)
    with pytest.raises(ValueError):
        write_vtu(path, points, {"bad": np.zeros(49)}, 2.0)
    assert read_vtu(path)[2] == 1.0
    assert _tmp_files(tmp_path) == []


def test_read_vtu_missing_and_truncated(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="missing.vtu"):
        read_vtu(tmp_path / "missing.vtu")

    points, data = _particles(500)
    good = tmp_path / "good.vtu"
    write_vtu(good, points, data, 1.0)
    raw = good.read_bytes()
    for cut in (0, 300, len(raw) // 2, len(raw) - 200, len(raw) - 10):
        bad = tmp_path / f"cut_{cut}.vtu"
        bad.write_bytes(raw[:cut])
        with pytest.raises(OSError, match=bad.name):
            read_vtu(bad)


# --------------------------------------------------------------------------------------------
# PVD
# --------------------------------------------------------------------------------------------


def _write_series(out: Path, times: list[float]) -> list[Path]:
    files = []
    for i, t in enumerate(times):
        points, data = _particles(20, seed=i)
        path = out / "vtu" / f"fluid_{i:06d}.vtu"
        path.parent.mkdir(exist_ok=True)
        write_vtu(path, points, data, t)
        files.append(path)
    return files


def test_pvd_entries_sorted_relative_and_parseable(tmp_path: Path) -> None:
    times = [0.0, 0.3, 0.1, 0.2]
    files = _write_series(tmp_path, times)
    pvd = PVDCollection(tmp_path / "fluid.pvd")
    for t, f in zip(times, files, strict=True):
        pvd.add(t, f)

    assert [t for t, _ in pvd.entries] == sorted(times)
    assert all(not Path(f).is_absolute() and f.startswith("vtu/") for _, f in pvd.entries)

    root = ET.parse(tmp_path / "fluid.pvd").getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    datasets = root.findall("./Collection/DataSet")
    assert [float(d.get("timestep")) for d in datasets] == sorted(times)
    for d in datasets:
        _, _, t = read_vtu(tmp_path / d.get("file"))
        assert t == float(d.get("timestep"))
    assert _tmp_files(tmp_path) == []


def test_pvd_reopen_appends_and_truncates(tmp_path: Path) -> None:
    files = _write_series(tmp_path, [0.0, 0.1, 0.2, 0.3])
    pvd_path = tmp_path / "fluid.pvd"
    pvd = PVDCollection(pvd_path)
    for t, f in zip([0.0, 0.1, 0.2], files[:3], strict=True):
        pvd.add(t, f)
    expected = pvd.entries

    resumed = PVDCollection(pvd_path)
    assert resumed.entries == expected
    resumed.add(0.3, files[3])
    assert len(PVDCollection(pvd_path)) == 4

    # Restart from a checkpoint at t = 0.1: later snapshots are dropped from the series.
    restarted = PVDCollection(pvd_path)
    restarted.truncate_after(0.1)
    assert [t for t, _ in restarted.entries] == [0.0, 0.1]
    assert [t for t, _ in PVDCollection(pvd_path).entries] == [0.0, 0.1]

    # Re-adding a file that is already listed replaces its entry instead of duplicating it.
    restarted.add(0.2, files[2])
    restarted.add(0.2, files[2])
    assert [f for _, f in restarted.entries] == [
        "vtu/fluid_000000.vtu",
        "vtu/fluid_000001.vtu",
        "vtu/fluid_000002.vtu",
    ]


def test_pvd_relative_to_its_own_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    out.mkdir()
    files = _write_series(out, [0.5])
    monkeypatch.chdir(tmp_path)
    pvd = PVDCollection(Path("run") / "fluid.pvd")
    pvd.add(0.5, Path("run") / "vtu" / files[0].name)
    assert pvd.entries == [(0.5, "vtu/fluid_000000.vtu")]


def test_pvd_rejects_garbage(tmp_path: Path) -> None:
    bad = tmp_path / "bad.pvd"
    bad.write_text("<not closed")
    with pytest.raises(ValueError, match="bad.pvd"):
        PVDCollection(bad)


# --------------------------------------------------------------------------------------------
# checkpoints
# --------------------------------------------------------------------------------------------


def _state(seed: int = 0, n: int = 1000) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "arrays": {
            "position": rng.standard_normal((n, 3)),
            "velocity": rng.standard_normal((n, 3)) * 1e-300,  # subnormal-range values
            "rho": np.where(rng.random(n) < 0.01, np.nan, rng.random(n)),
            "id": rng.integers(-(2**62), 2**62, n, dtype=np.int64),
            "tag": rng.integers(-128, 127, n, dtype=np.int8),
            "empty": np.zeros((0, 3)),
            "scalar": np.array(7.25),
        },
        "attrs": {
            "time": 0.1 + 0.2,
            "step": 12345,
            "dt": 1e-7,
            "converged": True,
            "paused": False,
            "integrator": "verlet",
            "empty_str": "",
            "gravity": [0.0, 0.0, -9.81],
            "counts": [1, 2, 3],
            "one": [2.0],
            "nothing": [],
            "whole_float": 3.0,
            "rng_state": json.dumps({"state": 2**100, "inc": 5}),
            "np_int": np.int32(4),
            "np_float": np.float64(0.5),
        },
        "scene_toml": '[fluid]\nrho0 = 1000.0\nname = "wasser \u00fc"\n',
    }


def test_checkpoint_round_trip_bitwise(tmp_path: Path) -> None:
    state = _state()
    path = tmp_path / checkpoint_name(12345)
    save_checkpoint(path, state)
    loaded = load_checkpoint(path)

    assert set(loaded) == {"arrays", "attrs", "scene_toml"}
    assert loaded["scene_toml"] == state["scene_toml"]
    assert set(loaded["arrays"]) == set(state["arrays"])
    for name, arr in state["arrays"].items():
        got = loaded["arrays"][name]
        assert isinstance(got, np.ndarray), name
        assert got.dtype == arr.dtype and got.shape == arr.shape, name
        assert got.tobytes() == arr.tobytes(), name  # bitwise, NaN payloads included

    expected_attrs = dict(state["attrs"], np_int=4, np_float=0.5)
    assert loaded["attrs"] == expected_attrs
    for name, value in expected_attrs.items():
        assert type(loaded["attrs"][name]) is type(value), name
    assert _tmp_files(tmp_path) == []


def test_checkpoint_layout(tmp_path: Path) -> None:
    path = tmp_path / "c.h5"
    save_checkpoint(path, _state(n=10))
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "pysph_frac.checkpoint"
        assert f.attrs["format_version"] == 1
        assert isinstance(f.attrs["pysph_frac_version"], str)
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", f.attrs["created"])
        assert f["state"].attrs["step"] == 12345
        np.testing.assert_array_equal(f["state"].attrs["gravity"], [0.0, 0.0, -9.81])
        assert "attrs_json" in f["state"].attrs
        assert f["particles/position"].shape == (10, 3)
        assert f["particles/position"].compression is None
        assert f["scene_toml"].asstr()[()].startswith("[fluid]")


def test_checkpoint_rejects_unstorable_state(tmp_path: Path) -> None:
    path = tmp_path / "c.h5"
    with pytest.raises(TypeError):
        save_checkpoint(path, {"arrays": {}, "attrs": {"x": {"nested": 1}}, "scene_toml": ""})
    with pytest.raises(TypeError):
        save_checkpoint(path, {"arrays": {}, "attrs": {"x": [[1, 2]]}, "scene_toml": ""})
    with pytest.raises(ValueError):
        save_checkpoint(path, {"arrays": {"a/b": np.zeros(2)}, "attrs": {}, "scene_toml": ""})
    with pytest.raises(ValueError):
        save_checkpoint(path, {"arrays": {}, "attrs": {}, "scene_toml": "", "extra": 1})
    assert not path.exists()


def test_checkpoint_bad_format_raises_value_error(tmp_path: Path) -> None:
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "something.else"
        f.attrs["format_version"] = 1
    with pytest.raises(ValueError, match="other.h5"):
        load_checkpoint(other)

    future = tmp_path / "future.h5"
    save_checkpoint(future, _state(n=5))
    with h5py.File(future, "r+") as f:
        f.attrs["format_version"] = 2
    with pytest.raises(ValueError, match="future.h5"):
        load_checkpoint(future)

    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w"):
        pass
    with pytest.raises(ValueError, match="plain.h5"):
        load_checkpoint(plain)


def test_checkpoint_missing_and_corrupt(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nope.h5"):
        load_checkpoint(tmp_path / "nope.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"definitely not hdf5" * 100)
    with pytest.raises(OSError, match="junk.h5"):
        load_checkpoint(junk)


def test_checkpoint_failure_mid_save_keeps_previous(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / checkpoint_name(1)
    first = _state(seed=1)
    save_checkpoint(path, first)
    before = path.read_bytes()

    real_create_dataset = h5py.Group.create_dataset
    calls = {"n": 0}

    def failing_create_dataset(self, name, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("simulated crash while writing datasets")
        return real_create_dataset(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing_create_dataset)
    with pytest.raises(RuntimeError, match="simulated crash"):
        save_checkpoint(path, _state(seed=2))
    monkeypatch.undo()

    assert calls["n"] == 3
    assert path.read_bytes() == before
    loaded = load_checkpoint(path)
    np.testing.assert_array_equal(loaded["arrays"]["position"], first["arrays"]["position"])
    assert _tmp_files(tmp_path) == []


def test_checkpoint_name() -> None:
    assert checkpoint_name(0) == "checkpoint_000000000.h5"
    assert checkpoint_name(1234) == "checkpoint_000001234.h5"
    assert checkpoint_name(10**10) == "checkpoint_10000000000.h5"
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError):
            checkpoint_name(bad)  # type: ignore[arg-type]


def test_latest_checkpoint_skips_truncated(tmp_path: Path) -> None:
    assert latest_checkpoint(tmp_path) is None
    assert latest_checkpoint(tmp_path / "does_not_exist") is None

    for step in (10, 200, 3000):
        save_checkpoint(tmp_path / checkpoint_name(step), _state(seed=step))
    (tmp_path / "checkpoint_notes.txt").write_text("ignored")
    (tmp_path / f".{checkpoint_name(99999)}.{os.getpid()}.tmp").write_bytes(b"stale")
    assert latest_checkpoint(tmp_path) == tmp_path / checkpoint_name(3000)

    newest = tmp_path / checkpoint_name(3000)
    raw = newest.read_bytes()
    newest.write_bytes(raw[: len(raw) // 2])  # killed mid-copy
    (tmp_path / checkpoint_name(2500)).write_bytes(b"")  # empty file
    assert latest_checkpoint(tmp_path) == tmp_path / checkpoint_name(200)
    assert load_checkpoint(latest_checkpoint(tmp_path))["attrs"]["step"] == 12345

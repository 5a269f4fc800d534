"""Hostile input: every numeric key gets inf, -inf, NaN and a wrong type; vectors get
wrong lengths; strings get control characters; files get bad encodings; counts get huge.
Each is refused by `check` (and a sample by `run`) with exit 2, a message that names the
file and the key, and nothing written."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pysph_frac.cli import main
from pysph_frac.scene import _ANALYSIS, _FRACTURE, _INJECTION, _PLAIN, dumps_toml

DX = 2e-4
BASE = {
    "run": {"name": "hostile", "steps": 3},
    "output": {"vtu_every": 0.0},
    "domain": {"lo": [-2e-3] * 3, "hi": [2e-3] * 3},
    "particles": {"dx": DX},
    "fluid": [{"shape": "sphere", "center": [0.0, 0.0, 0.0], "radius": 4 * DX}],
    "eos": {"model": "tait", "c": 10.0},
    "force": {"model": "smooth", "s_ff": 1e-5},
    "wall": {"model": "proximity_ratio"},
    "integrator": {"model": "verlet"},
}
FRACTURE_BASE = {
    "run": {"name": "hostile", "t_end": 1e-3},
    "output": {"vtu_every": 0.0},
    "particles": {"dx": 4e-4},
    "fracture": {"width": 4.8e-3, "length": 6e-3, "aperture": 2e-3},
    "injection": {"Q": 4e-6},
    "analysis": {},
}

# component parameters of the base scene's models
_COMPONENT_KEYS = {
    "eos": ("rho0", "c", "gamma"),
    "force": ("s_ff", "s_sf", "q0"),
    "wall": ("w", "threshold", "guard_solid_fraction", "dx"),
    "integrator": ("dt", "safety", "cfl_acoustic", "cfl_viscous", "cfl_force", "h_scale",
                   "dt_max"),
    "kernel": ("h",),
}

NAN, INF = float("nan"), float("inf")


def _toml(value) -> str:
    """TOML literal, with inf and nan spelled as TOML spells them."""
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, str):
        body = "".join(f"\\u{ord(ch):04x}" if ord(ch) < 0x20 or ord(ch) == 0x7F
                       or ch in '"\\' else ch for ch in value)
        return '"' + body + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def _cases() -> list[tuple[str, str, str, object]]:
    """(id, base name, dotted key, bad value)."""
    out = []
    plain = dict(_PLAIN, fracture=_FRACTURE, injection=_INJECTION, analysis=_ANALYSIS)
    for section, params in plain.items():
        base = "fracture" if section in ("fracture", "injection", "analysis") else "box"
        if base == "fracture" and section == "domain":
            continue
        for p in params:
            if base == "fracture" and section in ("domain", "gravity"):
                continue
            key = f"{section}.{p.name}"
            if p.kind in ("float", "int"):
                for v in (INF, -INF, NAN, "abc", [1.0]):
                    out.append((f"{key}={_toml(v)}", base, key, v))
            elif p.kind == "vec3":
                for v in ([1.0, 2.0], [INF, 0.0, 0.0], [NAN, 0.0, 0.0], "abc"):
                    out.append((f"{key}={_toml(v)}", base, key, v))
            elif p.kind == "str":
                out.append((f"{key}=1", base, key, 1))
                if p.choices:
                    out.append((f"{key}=bogus", base, key, "bogus\x07"))
            elif p.kind == "bool":
                out.append((f"{key}=str", base, key, "yes"))
    for section, keys in _COMPONENT_KEYS.items():
        for k in keys:
            for v in (INF, NAN, "abc"):
                out.append((f"{section}.{k}={_toml(v)}", "box", f"{section}.{k}", v))
    for v in ("a/b", "..", "x\x00y", "tab\there", "", "-lead", "x" * 200):
        out.append((f"run.name={v!r}", "box", "run.name", v))
    for v in ("", "a\x00b", "a\nb", "a\x1bb"):
        out.append((f"output.dir={v!r}", "box", "output.dir", v))
    out.append(("particles.dx=1e-9 (huge count)", "box", "particles.dx", 1e-9))
    out.append(("run.steps=1e30 (not an int)", "box", "run.steps", 1e30))
    out.append(("fluid.radius=inf", "box", "fluid.radius", INF))
    out.append(("fluid.center=[nan,0,0]", "box", "fluid.center", [NAN, 0.0, 0.0]))
    return out


CASES = _cases()


def _write(tmp_path: Path, base: str, key: str, value) -> Path:
    import copy

    d = copy.deepcopy(BASE if base == "box" else FRACTURE_BASE)
    section, name = key.split(".", 1)
    out = tmp_path / "out"
    d["output"]["dir"] = str(out)
    if section == "fluid":
        d["fluid"][0][name] = "__BAD__"
    else:
        d.setdefault(section, {})[name] = "__BAD__"
    text = dumps_toml(d).replace('"__BAD__"', _toml(value))
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_there_are_at_least_a_hundred_cases():
    assert len(CASES) >= 100


@pytest.mark.parametrize("case_id,base,key,value", CASES, ids=[c[0] for c in CASES])
def test_hostile_value_is_refused_naming_file_and_key(tmp_path, capsys, case_id, base, key,
                                                      value):
    path = _write(tmp_path, base, key, value)
    rc = main(["check", str(path)])
    err = capsys.readouterr().err
    assert rc == 2, (case_id, err)
    assert str(path) in err, err
    name = key.split(".", 1)[1]
    assert name in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("case_id,base,key,value", CASES[::9], ids=[c[0] for c in CASES[::9]])
def test_run_refuses_it_too_and_writes_nothing(tmp_path, capsys, case_id, base, key, value):
    path = _write(tmp_path, base, key, value)
    assert main(["run", str(path)]) == 2
    capsys.readouterr()
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["s.toml"]


@pytest.mark.parametrize("content,what", [
    (b"\xff\xfe[run]\nname = 'x'\n", "not UTF-8"),
    (b"[run]\nname = \"caf\xe9\"\n", "latin-1 byte"),
    (b"[run\nname = 1\n", "TOML syntax"),
    (b"\x00\x00\x00", "binary"),
])
def test_unreadable_scene_files(tmp_path, capsys, content, what):
    p = tmp_path / "bad.toml"
    p.write_bytes(content)
    assert main(["check", str(p)]) == 2, what
    err = capsys.readouterr().err
    assert str(p) in err


def test_missing_scene_and_a_folder_as_scene(tmp_path, capsys):
    assert main(["check", str(tmp_path / "none.toml")]) == 2
    assert main(["check", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "none.toml" in err and str(tmp_path) in err

"""Scene files: validation (every error at once), resolution, the TOML writer, building."""

from __future__ import annotations

import copy
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from pysph_frac.params import Param
from pysph_frac.scene import (
    SHAPES,
    SceneError,
    ShapeSpec,
    dumps_toml,
    load_default_scene,
    load_scene,
    loads_scene,
    register_shape,
    scene_differences,
    scene_from_dict,
    schema_markdown,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DX = 2e-4

TINY: dict = {
    "run": {"name": "tiny", "steps": 3},
    "output": {"vtu_every": 1e-6},
    "domain": {"lo": [-2e-3] * 3, "hi": [2e-3] * 3},
    "particles": {"dx": DX},
    "fluid": [{"shape": "sphere", "center": [0.0, 0.0, 0.0], "radius": 4 * DX}],
    "eos": {"c": 10.0},
    "force": {"model": "shigorina2019", "s_ff": 1.5e-5},
}


def tiny(**changes: dict | list) -> dict:
    """TINY with sections updated (dict) or replaced (list)."""
    d = copy.deepcopy(TINY)
    for section, value in changes.items():
        if isinstance(value, dict):
            d.setdefault(section, {}).update(value)
        else:
            d[section] = value
    return d


def errors_of(d: dict) -> list[str]:
    with pytest.raises(SceneError) as ei:
        scene_from_dict(d, source="s.toml")
    msg = str(ei.value)
    assert all(line.startswith("s.toml: ") for line in msg.splitlines())
    return ei.value.errors


def one_error(d: dict, *needles: str) -> str:
    errs = errors_of(d)
    assert len(errs) == 1, errs
    for n in needles:
        assert n in errs[0], errs[0]
    return errs[0]


# -- resolution -----------------------------------------------------------------------------------
def test_defaults_resolved() -> None:
    s = scene_from_dict(TINY)
    c = s.config
    assert c["kernel"] == {"model": "wendland_c2", "h": 40 ** (1 / 3) * DX}
    assert c["eos"] == {"model": "tait", "rho0": 1000.0, "c": 10.0, "gamma": 7.0,
                        "tension": "none", "bulk_from": 0.4, "bulk_to": 0.8,
                        "bulk_count": 0.9, "tic": False}
    assert c["particles"]["mass"] == pytest.approx(1000.0 * DX**3)
    assert c["output"]["dir"] == "runs/tiny"
    assert c["viscosity"]["mu"] == 1.296e-3
    assert c["wall"]["model"] == "none" and c["integrator"]["model"] == "verlet"
    assert "solid" not in c
    assert s.n_fluid == 257 and s.n_solid == 0
    assert list(c) == ["run", "output", "domain", "particles", "fluid", "kernel", "eos",
                       "density", "viscosity", "force", "gravity", "wall", "integrator", "health"]


def test_resolved_toml_round_trips_to_itself() -> None:
    s = load_default_scene()
    text = s.resolved_toml()
    again = loads_scene(text, "resolved.toml")
    assert again.config == s.config
    assert again.resolved_toml().splitlines()[1:] == text.splitlines()[1:]
    assert scene_differences(text, again.resolved_toml()) == []


def test_explicit_h_and_vtu_default() -> None:
    d = tiny(kernel={"h": 3 * DX}, run={"t_end": 1e-3})
    s = scene_from_dict(d)
    assert s.h == 3 * DX
    assert s.config["output"]["vtu_every"] == 1e-6  # given
    d["output"] = {}
    assert scene_from_dict(d).config["output"]["vtu_every"] == pytest.approx(1e-3 / 50)


def test_with_overrides_revalidates() -> None:
    s = scene_from_dict(TINY)
    s2 = s.with_overrides({"run.t_end": 2e-5, "output.dir": "elsewhere"})
    assert s2.t_end == 2e-5 and s2.steps == 3 and str(s2.out_dir) == "elsewhere"
    with pytest.raises(SceneError, match=r"run\.t_end: must be in \(0, inf\) s"):
        s.with_overrides({"run.t_end": -1.0})


def test_scene_differences_ignores_run_and_output_dir() -> None:
    a = scene_from_dict(TINY)
    b = a.with_overrides({"run.steps": 10, "run.threads": 1, "output.dir": "x"})
    assert scene_differences(a.resolved_toml(), b.resolved_toml()) == []
    c = a.with_overrides({"eos.c": 12.0})
    assert scene_differences(a.resolved_toml(), c.resolved_toml()) == ["eos.c: 10.0 -> 12.0"]


# -- errors -----------------------------------------------------------------------------------
def test_unknown_key_suggests() -> None:
    one_error(tiny(eos={"cc": 3}), "eos.cc: unknown key", "did you mean 'c'?", "rho0, c, gamma")


def test_unknown_section_suggests() -> None:
    d = tiny()
    d["kernal"] = {"h": 1e-3}
    one_error(d, "kernal: unknown section", "did you mean 'kernel'?")


def test_unknown_model_suggests() -> None:
    one_error(tiny(force={"model": "shigorina2018"}), "force.model: unknown force",
              "did you mean 'shigorina2019'?", "tartakovsky2016")
    one_error(tiny(kernel={"model": "wendland"}), "kernel.model", "wendland_c2")


def test_wrong_type_names_range() -> None:
    one_error(tiny(particles={"dx": "a"}), "particles.dx: expected a number, got 'a'",
              "(0, inf) m")


def test_missing_value() -> None:
    d = tiny()
    del d["particles"]["dx"]
    one_error(d, "particles.dx: missing value", "(0, inf)")
    d = tiny()
    del d["force"]["s_ff"]
    one_error(d, "force.s_ff: missing value", "[0, inf)")
    d = tiny()
    del d["run"]["steps"]
    one_error(d, "run.t_end: missing value", "steps")


@pytest.mark.parametrize("dx", [0.0, -1e-4])
def test_dx_not_positive(dx: float) -> None:
    one_error(tiny(particles={"dx": dx}), "particles.dx: must be in (0, inf) m")


def test_h_below_dx() -> None:
    one_error(tiny(kernel={"h": 0.5 * DX}), "kernel.h: must be >= dx")
    one_error(tiny(kernel={"n_neighbours": 0.5}), "kernel.n_neighbours", "[1, inf)")
    one_error(tiny(kernel={"h": 3 * DX, "n_neighbours": 30}), "either h or n_neighbours")


def test_component_range_from_class_params() -> None:
    one_error(tiny(eos={"c": -1}), "eos.c: must be in (0, inf) m/s, got -1")
    one_error(tiny(integrator={"safety": 3}), "integrator.safety: must be in (0, 2], got 3")
    one_error(tiny(eos={"model": "linear", "gamma": 7}), "eos.gamma: unknown key")


def test_shape_errors() -> None:
    one_error(tiny(fluid=[{"shape": "sphere", "center": [0, 0, 0], "radius": -1e-3}]),
              "fluid[0].radius: must be in (0, inf) m")
    one_error(tiny(fluid=[{"shape": "spere"}]), "fluid[0].shape: unknown shape",
              "did you mean 'sphere'?")
    one_error(tiny(fluid=[{"shape": "box", "lo": [0, 0, 0], "hi": [1e-3, -1e-3, 1e-3]}]),
              "fluid[0].hi: must be > lo", "axis y")
    one_error(tiny(fluid=[{"shape": "box", "lo": [0, 0, 0], "hi": [1e-3, 1e-3]}]),
              "fluid[0].hi: expected three numbers")
    one_error(tiny(fluid=[{"shape": "box", "lo": [0, 0, 0], "hi": [0.2 * DX] * 3}]),
              "fluid[0]: the box contains no lattice point")
    one_error(tiny(fluid=[]), "at least one [[fluid]] block")
    one_error(tiny(particles={"dx": 1e-8}), "particles.dx: the scene would hold about",
              "(fluid[0]: 2.14e+15)", "GiB are available", "is dx right?")
    d = tiny()
    d["fluid"] = d["fluid"][0]
    one_error(d, "fluid: expected an array of tables", "[[fluid]]")


def test_overlapping_blocks() -> None:
    blk = TINY["fluid"][0]
    one_error(tiny(fluid=[blk, blk]), "fluid[0]: overlaps fluid[1]")


def test_periodic_checks() -> None:
    box = {"shape": "box", "lo": [0, 0, 0], "hi": [2e-3] * 3}
    d = tiny(domain={"lo": [0, 0, 0], "hi": [2e-3, 2e-3, 1.2e-3],
                     "periodic": [True, False, True]}, fluid=[box])
    errs = errors_of(d)
    assert any("domain: periodic axis z has length 0.0012 m; must be >= 2 (h + skin)" in e
               for e in errs), errs
    assert any("fluid[0]: lies outside the domain along periodic axis z" in e for e in errs)
    assert len(errs) == 2
    one_error(tiny(domain={"periodic": [True, False]}), "domain.periodic: expected three booleans")
    one_error(tiny(domain={"hi": [2e-3, -3e-3, 2e-3]}), "domain.hi: must be > domain.lo")
    # a valid periodic box: the lattice tiles it exactly
    d = tiny(domain={"lo": [0, 0, 0], "hi": [2e-3] * 3, "periodic": [True] * 3}, fluid=[box])
    assert scene_from_dict(d).n_fluid == 1000


def test_force_none_with_params() -> None:
    one_error(tiny(force={"model": "none"}), "force: parameters s_ff given")


def test_collects_all_errors() -> None:
    d = tiny(eos={"c": -1, "cc": 1}, particles={"dx": "a"}, integrator={"safety": 0})
    d["junk"] = 1
    errs = errors_of(d)
    assert len(errs) == 5, errs


def test_toml_syntax_error(tmp_path: Path) -> None:
    p = tmp_path / "scene.toml"
    p.write_text("[run]\nsteps = 3\n[particles]\ndx 1\n")
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: TOML syntax error") and "line 4" in msg


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="cannot read scene file"):
        load_scene(tmp_path / "nope.toml")


# -- shapes registry, TOML writer, build ------------------------------------------------------
def test_register_shape() -> None:
    spec = ShapeSpec(params=(Param("n", "", "points", kind="int", low=1),),
                     builder=lambda v, dx: np.arange(3 * v["n"], dtype=float).reshape(-1, 3)
                     * dx * 2, doc="a line")
    register_shape("test_line", spec)
    try:
        s = scene_from_dict(tiny(fluid=[{"shape": "test_line", "n": 5}]))
        assert s.n_fluid == 5
        one_error(tiny(fluid=[{"shape": "test_line", "n": 0}]), "fluid[0].n: must be in [1, inf)")
    finally:
        del SHAPES["test_line"]


def test_dumps_toml_round_trip() -> None:
    d = {"a": 1, "b": 0.1 + 0.2, "c": 'q"\\\n\x7f', "d": [1.5e-300, -math.inf], "e": True,
         "skip": None, "t": {"x": [True, False], "k y": 2},
         "arr": [{"p": 1}, {"p": 2}]}
    back = tomllib.loads(dumps_toml(d))
    expected = {k: v for k, v in d.items() if k != "skip"}
    assert back == expected


def test_build_writes_resolved_and_reporters(tmp_path: Path) -> None:
    s = scene_from_dict(tiny(solid=[{"shape": "box", "lo": [-1e-3, -1e-3, -1.6e-3],
                                     "hi": [1e-3, 1e-3, -1.0e-3], "velocity": [1e-3, 0, 0]}]))
    sim, reps = s.build(tmp_path / "o", threads=1, progress=False)
    assert [type(r).__name__ for r in reps] == ["VTKReporter", "CheckpointReporter",
                                                 "CostReporter", "SummaryReporter"]
    assert sim.reporters == reps and sim.n_threads == 1
    text = (tmp_path / "o" / "scene_resolved.toml").read_text()
    assert text == s.with_overrides({"output.dir": str(tmp_path / "o"),
                                     "run.threads": 1}).resolved_toml()
    assert reps[1].scene_toml == text
    ps = sim.particles
    assert ps.n_fluid == s.n_fluid and ps.n_solid == s.n_solid > 0
    assert np.all(ps.v[ps.phase == 1] == [1e-3, 0, 0])
    assert np.all(ps.m == s.config["particles"]["mass"])


def test_schema_markdown_lists_components() -> None:
    md = schema_markdown()
    for name in ("wendland_c2", "tait", "shigorina2019", "verlet", "`s_ff` | N", "sphere"):
        assert name in md


@pytest.mark.parametrize("section,key,value", [
    ("eos", "c", math.inf), ("eos", "c", math.nan), ("kernel", "h", math.inf),
    ("run", "t_end", math.inf), ("integrator", "dt", math.inf),
    ("gravity", "g", [0.0, 0.0, -math.inf]), ("viscosity", "mu", math.inf),
    ("force", "s_ff", math.inf), ("particles", "dx", math.inf),
])
def test_infinite_and_nan_values_are_refused_with_their_key(section, key, value):
    """inf and NaN never pass validation: the error names the file, the key and 'finite'."""
    d = tiny(**{section: {key: value}})
    if section == "run":
        d["run"].pop("steps", None)
    with pytest.raises(SceneError) as ei:
        scene_from_dict(d, source="s.toml")
    msg = str(ei.value)
    assert "s.toml" in msg and f"{section}.{key}" in msg, msg
    assert "finite" in msg or "nan" in msg.lower(), msg


def test_infinite_velocity_of_a_block_is_refused():
    d = tiny(fluid=[{"shape": "sphere", "center": [0.0, 0.0, 0.0], "radius": 4 * DX,
                     "velocity": [0.0, math.inf, 0.0]}])
    with pytest.raises(SceneError, match=r"s\.toml.*velocity\[1\]: must be a finite number"):
        scene_from_dict(d, source="s.toml")


@pytest.mark.parametrize("name", ["", "a\x00b", "../up", "a/b", "with space", ".hidden",
                                  "x" * 101, "tab\there"])
def test_unsafe_run_names_are_refused(name):
    with pytest.raises(SceneError, match=r"s\.toml.*run\.name: must be 1-100 letters"):
        scene_from_dict(tiny(run={"name": name}), source="s.toml")


@pytest.mark.parametrize("out", ["", "a\x00b", "dir\nname"])
def test_empty_or_control_character_output_dirs_are_refused(out):
    with pytest.raises(SceneError, match=r"s\.toml.*output\.dir: must be a non-empty path"):
        scene_from_dict(tiny(output={"dir": out}), source="s.toml")


def test_safe_names_and_dirs_pass():
    s = scene_from_dict(tiny(run={"name": "Q=1e-05_seed+2.v1"}, output={"dir": "runs/x y"}))
    assert s.name == "Q=1e-05_seed+2.v1"


def test_total_particle_count_is_checked_against_the_memory(monkeypatch, tmp_path):
    """Blocks each under the per-block limit, together beyond the memory: refused before
    anything is allocated or written, naming every block's share."""
    from pysph_frac.cli import main
    from pysph_frac.scene import validate as scene_validate

    monkeypatch.setattr(scene_validate, "available_memory", lambda: 5e6)   # 5 MB
    blocks = [{"shape": "box", "lo": [-2e-3, -2e-3, z], "hi": [2e-3, 2e-3, z + 1e-3]}
              for z in (-2e-3, -1e-3, 0.0)]
    d = tiny(fluid=blocks)
    err = one_error(d, "particles.dx: the scene would hold about 6e+03 particles",
                    "fluid[0]: 2e+03, fluid[1]: 2e+03, fluid[2]: 2e+03", "is dx right?")
    assert "0.00466 GiB are available" in err
    out = tmp_path / "out"
    d["output"] = {"dir": str(out)}
    path = tmp_path / "s.toml"
    path.write_text(dumps_toml(d))
    assert main(["run", str(path)]) == 2
    assert not out.exists()


def test_a_scene_stored_before_the_tension_key_resumes_only_with_full_tension() -> None:
    """A resolved scene written before ``eos.tension`` existed was run with the full EOS
    tension: resuming it with the new default ("none") is a difference, with "full" not."""
    new = load_default_scene().resolved_toml()
    stored = new.replace('tension = "none"\n', "")
    assert 'tension = "none"' in new and "tension" not in stored.split("[eos]")[1].split("[")[0]
    assert scene_differences(stored, new) == ['eos.tension: "full" -> "none"']
    full = load_default_scene().with_overrides({"eos.tension": "full"}).resolved_toml()
    assert scene_differences(stored, full) == []


def test_density_section() -> None:
    sc = scene_from_dict(tiny(density={"model": "continuity", "diffusion": 0.05}))
    sim = sc.make_simulation()
    assert sim.density == "continuity" and sim.density_diffusion == 0.05
    assert scene_from_dict(tiny()).make_simulation().density == "summation"
    one_error(tiny(density={"model": "sum"}), "density.model", "'summation', 'continuity'")
    one_error(tiny(density={"diffusion": -1.0}), "density.diffusion", "[0, inf)")


def test_a_scene_stored_before_the_density_section_resumes_with_summation() -> None:
    new = load_default_scene().resolved_toml()
    head, rest = new.split("[density]\n")
    stored = head + rest[rest.index("\n["):].lstrip("\n")
    assert "[density]" not in stored
    assert scene_differences(stored, new) == []
    cont = load_default_scene().with_overrides({"density.model": "continuity"}).resolved_toml()
    assert scene_differences(stored, cont) == ['density.model: "summation" -> "continuity"']


# -- [settings] fluid ------------------------------------------------------------------------------
def _without_fluid_model(d: dict) -> dict:
    d = copy.deepcopy(d)
    d.pop("force", None)
    d["eos"].pop("c", None)
    return d


@pytest.mark.parametrize("name,dx,preset", [
    ("paper", 2e-4, "WATER_GLASS_PAPER"), ("paper", 4e-4, "WATER_GLASS_PAPER_COARSE"),
    ("liquid", 2e-4, "WATER_GLASS"), ("liquid", 4e-4, "WATER_GLASS_COARSE")])
def test_named_fluid_settings_fill_the_calibrated_keys(name, dx, preset) -> None:
    from pysph_frac import calibration as cal
    from pysph_frac.kernels import support_from_n

    p = getattr(cal, preset)
    d = _without_fluid_model(tiny(particles={"dx": dx}))
    d["settings"] = {"fluid": name}
    c = scene_from_dict(d).config
    assert "settings" not in c
    assert c["force"]["model"] == p["force"]
    assert (c["force"]["s_ff"], c["force"]["s_sf"]) == (p["s_ff"], p["s_sf"])
    assert (c["eos"]["c"], c["eos"]["tension"]) == (p["c"], p["tension"])
    assert c["kernel"]["h"] == pytest.approx(support_from_n(dx, p["n_neighbours"]))
    # the scene's own keys win, and the resolved scene needs no [settings]
    d["eos"]["c"] = 14.0
    sc = scene_from_dict(d)
    assert sc.config["eos"]["c"] == 14.0 and sc.config["force"]["s_ff"] == p["s_ff"]
    assert loads_scene(sc.resolved_toml()).config == sc.config


def test_the_paper_example_is_the_named_paper_settings() -> None:
    path = Path(__file__).resolve().parents[1] / "examples" / "paper" / "default_paper.toml"
    if not path.exists():
        pytest.skip("examples/ not available")
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    for section, keys in (("force", ("model", "s_ff", "s_sf")), ("eos", ("c", "tension")),
                          ("kernel", ("n_neighbours",))):
        for k in keys:
            raw[section].pop(k)
    raw["settings"] = {"fluid": "paper"}
    assert scene_from_dict(raw).config == load_scene(path).config


def test_named_fluid_settings_refuse_an_uncalibrated_dx_and_unknown_names() -> None:
    d = _without_fluid_model(tiny(particles={"dx": 3e-4}))
    d["settings"] = {"fluid": "paper"}
    one_error(d, "settings.fluid = 'paper'", "particles.dx = 0.0002 and 0.0004 m",
              "got particles.dx = 0.0003", "'custom'")
    d = _without_fluid_model(tiny())
    d["settings"] = {"fluid": "water"}
    one_error(d, "settings.fluid", "custom", "liquid", "paper")
    # "custom" fills nothing: the same scene as without [settings]
    d["settings"] = {"fluid": "custom"}
    custom = scene_from_dict(d).config
    assert custom == scene_from_dict(_without_fluid_model(tiny())).config
    assert custom["force"] == {"model": "none"}


def test_the_smooth_force_defaults_to_the_liquid_support() -> None:
    """force.model = "smooth" without a kernel support gets N = 90 (at the paper's N = 40
    its fluid keeps a yield stress); a support the scene gives wins, and the paper's
    force keeps N = 40."""
    from pysph_frac.kernels import support_from_n

    smooth = tiny(force={"model": "smooth", "s_ff": 7e-5})
    assert scene_from_dict(smooth).config["kernel"]["h"] == pytest.approx(
        support_from_n(DX, 90.0))
    smooth["kernel"] = {"n_neighbours": 60.0}
    assert scene_from_dict(smooth).config["kernel"]["h"] == pytest.approx(
        support_from_n(DX, 60.0))
    assert scene_from_dict(tiny()).config["kernel"]["h"] == pytest.approx(
        support_from_n(DX, 40.0))

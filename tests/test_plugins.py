"""Plugins through the command line: a scene's [run] plugins list and the entry-point
group pysph_frac.plugins, with the installable example in examples/plugin.

Each test runs the CLI in a child process, so that the example's components never
enter this process's registries (the generated docs list every registered component).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from _child import child_env

PLUGIN_DIR = Path(__file__).resolve().parents[1] / "examples" / "plugin"
pytestmark = pytest.mark.skipif(not PLUGIN_DIR.is_dir(), reason="examples/ not available")

SCENE = """
[run]
name = "plug"
steps = {steps}
threads = 1
{plugins}
[output]
dir = "{out}"
vtu_every = 0.0
[domain]
lo = [-2e-3, -2e-3, -2e-3]
hi = [2e-3, 2e-3, 2e-3]
[particles]
dx = 2e-4
[[fluid]]
shape = "sphere"
center = [0.0, 0.0, 0.0]
radius = 8e-4
[kernel]
model = "example_quartic"
n_neighbours = 40
[eos]
c = 10.0
[force]
model = "example_cosine"
s_ff = 1e-6
k = 3.0
"""


def _cli(tmp_path: Path, *args: str, extra_path: list[Path] = ()) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pysph_frac", *args], cwd=tmp_path,
                          env=child_env(*extra_path), capture_output=True, text=True,
                          timeout=300)


def _scene(tmp_path: Path, steps: int = 5, plugins: bool = True) -> tuple[Path, Path]:
    out = tmp_path / "out"
    p = tmp_path / "plug.toml"
    p.write_text(SCENE.format(steps=steps, out=out.as_posix(), plugins='plugins = '
                              '["pysph_frac_example_plugin"]' if plugins else ""))
    return p, out


def test_scene_plugins_reach_check_run_and_resume(tmp_path):
    scene, out = _scene(tmp_path)
    r = _cli(tmp_path, "check", str(scene), extra_path=[PLUGIN_DIR])
    assert r.returncode == 0, r.stderr
    assert "Quartic" in r.stdout and "TunableCosine" in r.stdout
    r = _cli(tmp_path, "run", str(scene), extra_path=[PLUGIN_DIR])
    assert r.returncode == 0, r.stderr
    summ = json.loads((out / "summary.json").read_text())
    assert "Quartic" in summ["components"]["kernel"] and "tabulated" in \
        summ["components"]["kernel"]
    assert "TunableCosine(s_ff=1e-06, s_sf=0.0, k=3.0)" in summ["components"]["force"]
    r = _cli(tmp_path, "run", str(scene), "--resume", "--steps", "8",
             extra_path=[PLUGIN_DIR])
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["steps"] == 8


def test_scene_plugins_reach_sweep(tmp_path):
    scene, _ = _scene(tmp_path, steps=2)
    sweep = tmp_path / "sw.toml"
    sweep.write_text(f'base = "{scene.as_posix()}"\nname = "sw"\n[vary]\n'
                     '"force.k" = [2.0, 3.0]\n')
    r = _cli(tmp_path, "sweep", str(sweep), "--dry-run", extra_path=[PLUGIN_DIR])
    assert r.returncode == 0, r.stderr + r.stdout


def test_an_unknown_plugin_is_bad_input(tmp_path):
    scene, out = _scene(tmp_path)
    scene.write_text(scene.read_text().replace("pysph_frac_example_plugin", "no_such_plugin"))
    r = _cli(tmp_path, "check", str(scene))
    assert r.returncode == 2
    assert "run.plugins[0]: cannot import plugin module 'no_such_plugin'" in r.stderr
    assert str(scene) in r.stderr


def test_without_the_plugin_the_model_is_unknown(tmp_path):
    scene, _ = _scene(tmp_path, plugins=False)
    r = _cli(tmp_path, "check", str(scene))
    assert r.returncode == 2 and "unknown kernel 'example_quartic'" in r.stderr


def test_an_installed_entry_point_is_loaded_without_naming_it(tmp_path):
    """A distribution that declares the entry point (here a bare .dist-info folder, as
    pip would leave it) makes the components known to every command."""
    site = tmp_path / "site"
    dist = site / "pysph_frac_example_plugin-0.1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: pysph_frac_example_plugin\n"
                                   "Version: 0.1.0\n")
    (dist / "entry_points.txt").write_text("[pysph_frac.plugins]\n"
                                           "example = pysph_frac_example_plugin\n")
    scene, _ = _scene(tmp_path, plugins=False)
    r = _cli(tmp_path, "check", str(scene), extra_path=[site, PLUGIN_DIR])
    assert r.returncode == 0, r.stderr
    assert "TunableCosine" in r.stdout

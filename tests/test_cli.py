"""The pysph-frac command line: exit codes, messages, outputs, exact resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from pysph_frac.cli import main
from pysph_frac.io.checkpoint import latest_checkpoint, load_checkpoint

pytest.importorskip("h5py")
pytest.importorskip("vtkmodules.vtkIOXML")


TINY = """\
[run]
name = "tiny"
steps = 4

[output]
vtu_every = 4e-6
checkpoint_every = 1e-5

[domain]
lo = [-2e-3, -2e-3, -2e-3]
hi = [2e-3, 2e-3, 2e-3]

[particles]
dx = 2e-4

[[fluid]]
shape = "sphere"
center = [0.0, 0.0, 0.0]
radius = 8e-4

[eos]
c = 10.0

[force]
model = "shigorina2019"
s_ff = 1.5e-5
"""

SUMMARY_KEYS = {"steps", "simulated_time_s", "wall_time_s", "particles", "particle_steps_per_s",
                "total_mass_kg", "max_abs_rho_over_rho0_minus_1", "threads", "components"}


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


# -- bad input: exit 2, one clear message, nothing written ------------------------------------
BAD = {
    "unknown_key": (TINY.replace("c = 10.0", "cc = 3"),
                    ["eos.cc: unknown key", "did you mean 'c'?", "rho0, c, gamma"]),
    "unknown_section": (TINY + "\n[eoss]\nc = 1\n",
                        ["eoss: unknown section", "did you mean 'eos'?"]),
    "unknown_model": (TINY.replace('"shigorina2019"', '"shigorina2018"'),
                      ["force.model: unknown force", "did you mean 'shigorina2019'?"]),
    "wrong_type": (TINY.replace("dx = 2e-4", 'dx = "a"'),
                   ["particles.dx: expected a number", "(0, inf) m"]),
    "missing_dx": (TINY.replace("dx = 2e-4", ""), ["particles.dx: missing value", "(0, inf)"]),
    "dx_zero": (TINY.replace("dx = 2e-4", "dx = 0.0"), ["particles.dx: must be in (0, inf) m"]),
    "dx_negative": (TINY.replace("dx = 2e-4", "dx = -2e-4"),
                    ["particles.dx: must be in (0, inf) m"]),
    "h_below_dx": (TINY + "\n[kernel]\nh = 1e-4\n", ["kernel.h: must be >= dx = 0.0002 m"]),
    "c_negative": (TINY.replace("c = 10.0", "c = -1"), ["eos.c: must be in (0, inf) m/s"]),
    "radius": (TINY.replace("radius = 8e-4", "radius = 0"),
               ["fluid[0].radius: must be in (0, inf) m"]),
    "syntax": (TINY.replace("dx = 2e-4", "dx 2e-4"), ["TOML syntax error", "line 14"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scene_exit_2(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text, needles = BAD[case]
    scene = write(tmp_path, text)
    out_dir = tmp_path / "out"
    rc, out, err = run_cli(capsys, "run", str(scene), "--out", str(out_dir))
    assert rc == 2
    assert "Traceback" not in err and "Traceback" not in out
    first = err.strip().splitlines()[0]
    assert first.startswith(f"{scene}: "), err
    for n in needles:
        assert n in err, err
    assert not out_dir.exists()
    rc, _, err2 = run_cli(capsys, "check", str(scene))
    assert rc == 2 and err2 == err


def test_bad_override_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = write(tmp_path, TINY)
    rc, _, err = run_cli(capsys, "run", str(scene), "--out", str(tmp_path / "o"),
                         "--t-end", "-1")
    assert rc == 2 and "run.t_end: must be in (0, inf) s" in err
    assert not (tmp_path / "o").exists()


def test_usage_error_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = run_cli(capsys, "run", "--threads", "many")
    assert rc == 2 and "usage:" in err


# -- check ------------------------------------------------------------------------------------
def test_check_default_scene(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, "check")
    assert rc == 0, err
    assert "scene 'default_fracture'" in out and "dt at t = 0" in out
    assert "Q_crit = K_s cos(phi) b d = 6.056e-05 m^3/s" in out  # 2.523 m/s x 2 mm x 1.2 cm
    assert "unstable (Q < Q_crit)" in out
    # the probe's estimate, and each part's share of a step (which sum to 100 %)
    assert "estimated wall time:" in out and "cost share: pair loops: momentum" in out
    shares = [float(line.rsplit(" ", 2)[-2]) for line in out.splitlines()
              if "cost share:" in line]
    assert abs(sum(shares) - 100) <= 0.5 * len(shares)    # each rounded to 1 %
    assert list(tmp_path.iterdir()) == []  # check writes nothing
    rc, out, err = run_cli(capsys, "check", "--no-estimate")
    assert rc == 0 and "estimated wall time" not in out


def test_run_logs_critical_flux_before_the_first_step(capsys: pytest.CaptureFixture[str],
                                                     tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The issue's "Q_crit printed before the run starts": on the console and in run.log."""
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, "run", "--steps", "2", "--out", "o")
    assert rc == 0, err
    log_text = (tmp_path / "o" / "run.log").read_text()
    line = "Q_crit = K_s cos(phi) b d = 6.056e-05 m^3/s"
    assert line in log_text and "unstable (Q < Q_crit) front expected" in log_text
    assert log_text.index(line) < log_text.index("checkpoint_")
    assert line in out + err


# -- a real run -------------------------------------------------------------------------------
def test_run_tiny(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = write(tmp_path, TINY)
    out_dir = tmp_path / "out"
    rc, out, err = run_cli(capsys, "run", str(scene), "--out", str(out_dir), "--threads", "2")
    assert rc == 0, err
    assert f"output: {out_dir}" in out and f"summary: {out_dir / 'summary.json'}" in out
    assert (out_dir / "fluid.pvd").is_file()
    assert len(list(out_dir.glob("fluid_*.vtu"))) >= 2
    assert latest_checkpoint(out_dir) is not None
    summary = json.loads((out_dir / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["steps"] == 4 and summary["particles"] == 257 and summary["threads"] == 2
    assert summary["components"]["force"].startswith("PairwiseForce2019")
    log = (out_dir / "run.log").read_text()
    assert "effect: pairwise force" in log and "kernel: WendlandC2" in log
    resolved = (out_dir / "scene_resolved.toml").read_text()
    assert load_checkpoint(latest_checkpoint(out_dir))["scene_toml"] == resolved
    # a second fresh run into the same folder must not mix checkpoints
    rc, _, err = run_cli(capsys, "run", str(scene), "--out", str(out_dir))
    assert rc == 2 and "--resume" in err and "--overwrite" in err
    rc, _, err = run_cli(capsys, "run", str(scene), "--out", str(out_dir), "--overwrite")
    assert rc == 0, err


def test_subprocess_module(tmp_path: Path) -> None:
    scene = write(tmp_path, TINY.replace("steps = 4", "steps = 2"))
    # the folder holding the package under test (site-packages in CI, the repo in a
    # development build): a subprocess must import the same, compiled, copy
    import pysph_frac

    pkg_root = str(Path(pysph_frac.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=pkg_root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "pysph_frac.cli", "run", str(scene), "--out",
                           str(tmp_path / "o"), "--log-level", "WARNING"],
                          capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "o" / "summary.json").is_file()
    bad = write(tmp_path, TINY.replace("c = 10.0", "c = -1"), "bad.toml")
    proc = subprocess.run([sys.executable, "-m", "pysph_frac", "check", str(bad)],
                          capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "eos.c: must be in (0, inf) m/s" in proc.stderr


# -- resume -----------------------------------------------------------------------------------
def test_resume_is_bitwise(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = write(tmp_path, TINY)
    n = 5
    a, b = tmp_path / "straight", tmp_path / "restarted"
    assert main(["run", str(scene), "--out", str(a), "--steps", str(2 * n)]) == 0
    assert main(["run", str(scene), "--out", str(b), "--steps", str(n)]) == 0
    assert load_checkpoint(latest_checkpoint(b))["attrs"]["step"] == n
    assert main(["run", str(scene), "--out", str(b), "--steps", str(2 * n), "--resume"]) == 0
    capsys.readouterr()
    sa, sb = (load_checkpoint(latest_checkpoint(d)) for d in (a, b))
    assert sa["attrs"]["step"] == sb["attrs"]["step"] == 2 * n
    assert sa["attrs"]["time"] == sb["attrs"]["time"] and sa["attrs"]["dt"] == sb["attrs"]["dt"]
    for name in ("x", "v", "a", "rho", "p", "x_build"):
        assert np.array_equal(sa["arrays"][name], sb["arrays"][name]), name
    # the VTU schedule continued too: same frame files
    assert sorted(p.name for p in a.glob("fluid_*.vtu")) == \
        sorted(p.name for p in b.glob("fluid_*.vtu"))


def test_resume_refuses_other_scene(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = write(tmp_path, TINY)
    out = tmp_path / "o"
    assert main(["run", str(scene), "--out", str(out), "--steps", "2"]) == 0
    before = sorted(p.name for p in out.iterdir())
    changed = write(tmp_path, TINY.replace("c = 10.0", "c = 12.0"), "changed.toml")
    capsys.readouterr()
    rc, _, err = run_cli(capsys, "run", str(changed), "--out", str(out), "--resume")
    assert rc == 2 and "eos.c: 10.0 -> 12.0" in err and "--force" in err
    assert "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == before
    rc, _, err = run_cli(capsys, "run", str(changed), "--out", str(out), "--resume", "--force",
                         "--steps", "3")
    assert rc == 0, err


def test_resume_without_checkpoint_starts_fresh(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    scene = write(tmp_path, TINY.replace("steps = 4", "steps = 1"))
    rc, _, err = run_cli(capsys, "run", str(scene), "--out", str(tmp_path / "o"), "--resume")
    assert rc == 0 and "no checkpoint" in err


def test_interrupt_exit_130(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                            monkeypatch: pytest.MonkeyPatch) -> None:
    from pysph_frac.simulation import Simulation

    advance = Simulation.advance

    def interrupted(self: Simulation) -> None:
        if self.step == 2:
            raise KeyboardInterrupt
        advance(self)

    monkeypatch.setattr(Simulation, "advance", interrupted)
    scene = write(tmp_path, TINY)
    out = tmp_path / "o"
    rc, _, err = run_cli(capsys, "run", str(scene), "--out", str(out))
    assert rc == 130 and "Traceback" not in err
    assert [ln for ln in err.splitlines() if ln.startswith("interrupted")] != []
    assert load_checkpoint(latest_checkpoint(out))["attrs"]["step"] == 2


def test_failure_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                        monkeypatch: pytest.MonkeyPatch) -> None:
    from pysph_frac.simulation import Simulation

    def boom(self: Simulation) -> None:
        raise FloatingPointError("time step became nan")

    monkeypatch.setattr(Simulation, "advance", boom)
    scene = write(tmp_path, TINY)
    rc, _, err = run_cli(capsys, "run", str(scene), "--out", str(tmp_path / "o"))
    assert rc == 1 and "time step became nan" in err and "Traceback" not in err
    rc, _, err = run_cli(capsys, "run", str(scene), "--out", str(tmp_path / "o2"),
                         "--log-level", "DEBUG")
    assert rc == 1 and "Traceback" in err


def test_bench_dispatch(capsys: pytest.CaptureFixture[str],
                        monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[list[str]] = []
    fake = types.ModuleType("pysph_frac.bench")
    fake.main = lambda argv: seen.append(argv) or 0  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "pysph_frac.bench", fake)
    assert main(["bench", "--n", "10"]) == 0 and seen == [["--n", "10"]]
    monkeypatch.setitem(sys.modules, "pysph_frac.bench", None)  # as if it did not exist
    rc, _, err = run_cli(capsys, "bench")
    assert rc == 1 and "not available" in err


def test_an_output_folder_that_cannot_be_made_is_bad_input(capsys: pytest.CaptureFixture[str],
                                                           tmp_path: Path) -> None:
    """Exit 2 (bad input, before anything runs), naming output.dir; nothing is written."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc, _, err = run_cli(capsys, "run", "--steps", "1", "--out", str(blocker / "sub"))
    assert rc == 2 and "output.dir" in err and "cannot create or write" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_bench_effects_is_dispatched(capsys: pytest.CaptureFixture[str]) -> None:
    from pysph_frac import bench
    with pytest.raises(SystemExit) as exc:
        bench.main(["--effects", "--help"])
    assert exc.value.code == 0
    assert "cost per step of each effect" in capsys.readouterr().out


def test_bench_effects_times_the_continuity_pass() -> None:
    """`bench --effects` attributes the continuity density's half-list pass to its own
    line (a scene without it has none)."""
    from pysph_frac.bench_effects import window_costs
    from pysph_frac.scene import scene_from_dict

    d = {"run": {"name": "drop", "t_end": 1e-3},
         "output": {"vtu_every": 0.0, "checkpoint_every": 0.0},
         "domain": {"lo": [-2e-3] * 3, "hi": [2e-3] * 3},
         "particles": {"dx": 2e-4},
         "fluid": [{"shape": "sphere", "center": [0.0, 0.0, 0.0], "radius": 8e-4}],
         "eos": {"c": 10.0}, "force": {"model": "shigorina2019", "s_ff": 1.5e-5}}
    label = "pair loops: continuity density"
    cont = window_costs(scene_from_dict({**d, "density": {"model": "continuity"}}),
                        threads=1, start=5e-5, window=1e-4)
    assert cont["steps"] > 0 and cont["parts"][label] > 0.0
    summ = window_costs(scene_from_dict(d), threads=1, start=5e-5, window=1e-4)
    assert summ["parts"].get(label, 0.0) == 0.0


def test_bench_repeat_reports_the_best_round(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """`bench --repeat R` runs every case R times and reports the best round of each,
    with every round in the JSON."""
    from pysph_frac import bench

    out = tmp_path / "b.json"
    assert bench.main(["--n", "8", "--steps", "2", "--threads", "1", "--shear", "0",
                       "--no-full", "--repeat", "3", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert len(rows) == 1
    rounds = rows[0]["rounds_particle_steps_per_s"]
    assert len(rounds) == 3 and rows[0]["particle_steps_per_s"] == max(rounds)
    assert "best of 3 rounds" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench.main(["--repeat", "0"])

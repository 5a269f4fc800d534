"""Sweeps: case expansion and naming, presets, skip-if-done, resume, Tables 1 and 2, CLI.

No simulation runs here: a fake runner writes the front.csv of a front advancing at a known
speed per section, so the assembled tables have analytic answers.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from pysph_frac.analysis.front import FRONT_CSV
from pysph_frac.paper_data import paper_column
from pysph_frac.sweep import (
    DONE,
    SweepError,
    assemble_tables,
    case_name,
    load_sweep,
    run_sweep,
    sweep_from_dict,
)

REPO = Path(__file__).resolve().parents[1]

SWEEP = """\
base = "scene.toml"

[vary]
"injection.Q" = [4e-6, 2e-5, 1e-4, 5e-4]
"fracture.roughness" = ["smooth", "D10"]

[overrides]
"output.vtu_every" = 0.0

[roughness.D10]
"fracture.roughness" = "self_affine"
"fracture.rough_D" = 0.01
"fracture.hurst" = 0.75
"fracture.seed" = 1

[Q."4e-06"]
"run.t_end" = 2.0

[analysis]
end_depth = 0.27

[table]
aperture = 0.002
width = 0.1
"""

B, D = 0.002, 0.1
SPEED = {"smooth": 1.0, "D10": 0.8}  # v = SPEED * sqrt(q) m/s, with a spread over sections


def write_sweep(tmp_path: Path, text: str = SWEEP) -> Path:
    (tmp_path / "scene.toml").write_text("# not read by the fake runner\n")
    p = tmp_path / "study.toml"
    p.write_text(text)
    return p


def section_speeds(case):
    q = case.values["injection.Q"] / (B * D)
    v0 = SPEED[case.labels["fracture.roughness"]] * math.sqrt(q)
    return v0 * (1.0 + 0.1 * np.linspace(-1, 1, 20))  # mean v0, sd known


class FakeRunner:
    """Writes front.csv (fronts at constant speed) and records the calls."""

    def __init__(self, fail=()):
        self.calls = []
        self.fail = set(fail)

    def __call__(self, case, out_dir, threads):
        self.calls.append((case.name, threads))
        if case.name in self.fail:
            raise RuntimeError("boom")
        v = section_speeds(case)
        t = np.linspace(0.0, 0.3 / v.min(), 200)
        z = np.minimum(np.outer(t, v), 0.3 - 1e-4)
        with open(out_dir / FRONT_CSV, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["time_s"] + [f"depth_{i}" for i in range(20)])
            for ti, zi in zip(t, z, strict=True):
                w.writerow([repr(float(ti)), *(repr(float(v)) for v in zi)])


def no_validate(case):
    return None


def test_expansion_names_and_presets(tmp_path):
    sw = load_sweep(write_sweep(tmp_path))
    assert sw.base == tmp_path / "scene.toml"
    assert sw.name == "study"
    cases = sw.cases
    assert [c.name for c in cases] == [
        "Q=4e-06_roughness=smooth", "Q=4e-06_roughness=D10",
        "Q=2e-05_roughness=smooth", "Q=2e-05_roughness=D10",
        "Q=0.0001_roughness=smooth", "Q=0.0001_roughness=D10",
        "Q=0.0005_roughness=smooth", "Q=0.0005_roughness=D10"]
    c0, c1 = cases[0], cases[1]
    # a string without a preset sets the key itself; with a preset, only the preset's keys
    assert c0.overrides == {"output.vtu_every": 0.0, "injection.Q": 4e-6,
                            "fracture.roughness": "smooth", "run.t_end": 2.0}
    assert c1.overrides == {"output.vtu_every": 0.0, "injection.Q": 4e-6, "run.t_end": 2.0,
                            "fracture.roughness": "self_affine", "fracture.rough_D": 0.01,
                            "fracture.hurst": 0.75, "fracture.seed": 1}
    assert "run.t_end" not in cases[2].overrides
    assert sw.row_key == "injection.Q" and sw.column_keys == ["fracture.roughness"]
    # deterministic, filesystem-safe names; clashing short names use the full key
    assert case_name({"a.x": 1.5, "b.x": "p/q r"}) == "a.x=1.5_b.x=p-q-r"
    assert case_name({"run.flag": True, "fracture.seed": 3}) == "flag=true_seed=3"
    # nested preset tables and [presets.<group>] work too
    sw2 = sweep_from_dict({"base": "s.toml", "vary": {"fracture.roughness": ["D20"]},
                           "presets": {"fracture.roughness": {"D20": {"fracture": {
                               "rough_D": 0.02}}}}})
    assert sw2.cases[0].overrides == {"fracture.rough_D": 0.02}


def test_sweep_file_errors_are_all_reported(tmp_path):
    with pytest.raises(SweepError) as e:
        sweep_from_dict({"vary": {"Q": [], "fracture.seed": [1, 1]},
                         "analysis": {"method": "x", "bogus": 1},
                         "table": {"rows": "nope", "aperture": -1}, "stray": 3})
    msg = str(e.value)
    for part in ("base: missing", "vary.Q", "repeated value", "analysis.method",
                 "analysis.bogus", "table.rows", "table.aperture", "stray"):
        assert part in msg, part
    with pytest.raises(SweepError, match="same label 1e-06"):
        sweep_from_dict({"base": "s.toml", "vary": {"a.q": [1e-6, 1.0000001e-6]}})
    with pytest.raises(SweepError, match="same folder name"):
        sweep_from_dict({"base": "s.toml", "vary": {"a.q": ["p/q", "p-q"]}})
    with pytest.raises(SweepError, match="TOML syntax"):
        load_sweep(write_sweep(tmp_path, "base = \n"))


def test_run_skip_done_resume_and_tables(tmp_path):
    sw = load_sweep(write_sweep(tmp_path))
    out = tmp_path / "out"
    runner = FakeRunner(fail={"Q=0.0005_roughness=D10"})
    lines = []
    st = run_sweep(sw, out, 4, runner=runner, validate=no_validate, echo=lines.append)
    assert len(runner.calls) == 8 and all(th == 4 for _, th in runner.calls)
    assert st["Q=0.0005_roughness=D10"] == "failed"
    assert sum(v == "ran" for v in st.values()) == 7
    done = json.loads((out / "Q=2e-05_roughness=smooth" / DONE).read_text())
    case = sw.cases[2]
    v = section_speeds(case)
    assert done["front"]["v_mean"] == pytest.approx(v.mean(), rel=1e-9)
    assert done["front"]["v_std"] == pytest.approx(v.std(), rel=1e-9)
    assert done["front"]["n"] == 20 and done["front"]["end_depth"] == 0.27
    assert done["values"] == {"injection.Q": 2e-5, "fracture.roughness": "smooth"}
    assert not (out / "Q=0.0005_roughness=D10" / DONE).exists()
    manifest = json.loads((out / "sweep.json").read_text())
    assert len(manifest["cases"]) == 8 and manifest["row_key"] == "injection.Q"

    # rerun: finished cases are skipped, the failed one is run again
    runner2 = FakeRunner()
    st2 = run_sweep(sw, out, None, runner=runner2, validate=no_validate, echo=lines.append)
    assert [c for c, _ in runner2.calls] == ["Q=0.0005_roughness=D10"]
    assert st2["Q=0.0005_roughness=D10"] == "ran"
    assert sum(v == "done" for v in st2.values()) == 7

    # dry run writes nothing and reports the status
    (out / "Q=4e-06_roughness=smooth" / DONE).unlink()
    (out / "Q=4e-06_roughness=smooth" / "checkpoint_000000010.h5").write_bytes(b"")
    runner3 = FakeRunner()
    st3 = run_sweep(sw, out, None, dry_run=True, runner=runner3, validate=no_validate,
                    echo=lines.append)
    assert runner3.calls == [] and st3["Q=4e-06_roughness=smooth"] == "partial"
    assert not (out / "Q=4e-06_roughness=smooth" / DONE).exists()
    assert any("partial" in ln for ln in lines)

    # Table 1: rows Q, v_mean and sd per roughness, paper columns beside
    with open(out / "table1.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["Q_m3_per_s"]) for r in rows] == [4e-6, 2e-5, 1e-4, 5e-4]
    r = rows[1]
    assert float(r["smooth_v_mean"]) == pytest.approx(math.sqrt(0.1), rel=1e-9)
    assert float(r["D10_v_mean"]) == pytest.approx(0.8 * math.sqrt(0.1), rel=1e-9)
    assert float(r["smooth_sd"]) == pytest.approx(section_speeds(case).std(), rel=1e-9)
    assert float(r["paper_smooth_v_mean"]) == 0.41 and float(r["paper_smooth_sd"]) == 0.0291
    assert float(r["paper_D10_v_mean"]) == 0.36 and float(r["paper_D10_sd"]) == 0.0433
    assert float(rows[3]["paper_smooth_v_mean"]) == 2.53
    md = (out / "table1.md").read_text()
    assert "| Q (m³/s) | q (m/s) | smooth v̄ (m/s) | smooth σ_v (m/s) | D10 v̄ (m/s)" in md
    assert float(rows[3]["q_m_per_s"]) == pytest.approx(2.5)
    assert float(rows[3]["paper_Q_m3_per_s"]) == 5e-4
    assert "(0.41)" in md and "(0.0433)" in md

    # Table 2: q = Q/(b d), v* = v/b; the fit recovers p = 0.5 exactly
    with open(out / "table2.csv") as f:
        rows2 = list(csv.DictReader(f))
    assert [float(r["q_m_per_s"]) for r in rows2] == pytest.approx([0.02, 0.1, 0.5, 2.5])
    assert float(rows2[0]["smooth_vstar"]) == pytest.approx(math.sqrt(0.02) / B, rel=1e-9)
    assert float(rows2[0]["paper_smooth_vstar"]) == 76.0
    assert float(rows2[3]["paper_D10_vstar"]) == 1200.0
    fits = json.loads((out / "fits.json").read_text())
    assert fits["columns"]["smooth"]["sim"]["p"] == pytest.approx(0.5, abs=1e-9)
    assert fits["columns"]["D10"]["sim"]["p"] == pytest.approx(0.5, abs=1e-9)
    assert fits["columns"]["D10"]["sim"]["prefactor"] == pytest.approx(0.8 / B, rel=1e-9)
    assert fits["nicholl_glass_2005"]["p"] == pytest.approx(0.48, abs=0.01)
    assert "Power law" in (out / "table2.md").read_text()

    # report-only recomputes from front.csv with changed analysis settings
    sw.analysis["method"] = "lsq"
    st4 = run_sweep(sw, out, report_only=True, runner=runner3, validate=no_validate)
    assert runner3.calls == [] and st4["Q=2e-05_roughness=smooth"] == "done"
    w = assemble_tables(sw, out)
    assert set(w) == {"table1.csv", "table1.md", "table2.csv", "table2.md", "fits.json"}

    # a dynamically similar sweep (K_s 2x lower): rows matched at q/K_s, paper values scaled
    sw.table["paper_velocity_scale"] = 0.5
    assemble_tables(sw, out)
    with open(out / "table1.csv") as f:
        rows = list(csv.DictReader(f))
    # q = 0.5 m/s here is q/K_s of the paper's q = 1 m/s: no paper row; q = 2.5 <-> paper 5.0: none;
    # q = 0.02 <-> 0.04 (Q = 8e-6, smooth 0.25 m/s x 0.5)
    assert float(rows[0]["paper_Q_m3_per_s"]) == 8e-6
    assert float(rows[0]["paper_smooth_v_mean"]) == pytest.approx(0.125)
    assert float(rows[0]["paper_smooth_sd"]) == pytest.approx(0.5 * 0.0813)
    assert "paper_velocity_scale = 0.5" in (out / "table1.md").read_text()


def test_replicates_average_into_one_column_with_error_bars(tmp_path):
    """table.replicates = "injection.seed": the seeds make no columns; each cell is the mean
    of the seeds' v̄ and σ_v, with their sample standard deviation beside it."""
    text = SWEEP.replace('"fracture.roughness" = ["smooth", "D10"]',
                         '"fracture.roughness" = ["smooth", "D10"]\n"injection.seed" = [0, 1, 2]')
    text = text.replace("width = 0.1", 'width = 0.1\nreplicates = "injection.seed"')
    sw = load_sweep(write_sweep(tmp_path, text))
    assert sw.column_keys == ["fracture.roughness"] and sw.row_key == "injection.Q"
    assert len(sw.cases) == 24

    def runner(case, out_dir, threads):
        v = section_speeds(case) * (1.0 + 0.1 * case.values["injection.seed"])
        t = np.linspace(0.0, 0.3 / v.min(), 200)
        z = np.minimum(np.outer(t, v), 0.3 - 1e-4)
        np.savetxt(out_dir / FRONT_CSV, np.column_stack([t, z]), delimiter=",",
                   header=",".join(["time_s"] + [f"depth_{i}" for i in range(20)]),
                   comments="")

    out = tmp_path / "out"
    run_sweep(sw, out, runner=runner, validate=no_validate)
    with open(out / "table1.csv") as f:
        rows = list(csv.DictReader(f))
    r = rows[1]                                     # Q = 2e-5: q = 0.1 m/s
    factors = 1.0 + 0.1 * np.arange(3)
    base = math.sqrt(0.1) * (1.0 + 0.1 * np.linspace(-1, 1, 20))
    means = factors * base.mean()
    sds = factors * base.std()
    assert int(r["smooth_replicates"]) == 3
    assert float(r["smooth_v_mean"]) == pytest.approx(means.mean(), rel=1e-9)
    assert float(r["smooth_v_mean_spread"]) == pytest.approx(means.std(ddof=1), rel=1e-9)
    assert float(r["smooth_sd"]) == pytest.approx(sds.mean(), rel=1e-9)
    assert float(r["smooth_sd_spread"]) == pytest.approx(sds.std(ddof=1), rel=1e-9)
    md = (out / "table1.md").read_text()
    assert "seed=" not in md.splitlines()[0]
    assert f"{means.mean():.3g} ± {means.std(ddof=1):.2g} (0.41)" in md
    assert "3 values of injection.seed" in md
    # the report script draws the replicates as one series with error bars
    pytest.importorskip("matplotlib")
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_fracture_report", REPO / "scripts" / "make_fracture_report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    assert report.main([str(out), "--out", str(tmp_path / "rep"), "--no-fingers"]) == 0
    for name in ("fig3_mean_velocity.png", "fig4_velocity_std.png", "fig7_vstar.png",
                 "fracture_report.md"):
        assert (tmp_path / "rep" / name).stat().st_size > 0
    assert "± " in (tmp_path / "rep" / "fracture_report.md").read_text()

    import tomllib

    raw = tomllib.loads(text)
    raw["table"]["replicates"] = "injection.nope"
    with pytest.raises(SweepError, match="table.replicates"):
        sweep_from_dict(raw, "x.toml", root=tmp_path)


def test_validation_happens_before_any_run(tmp_path):
    sw = load_sweep(write_sweep(tmp_path))
    runner = FakeRunner()

    def validate(case):
        if case.labels["fracture.roughness"] == "D10":
            raise ValueError("fracture.rough_D: bad")

    with pytest.raises(SweepError) as e:
        run_sweep(sw, tmp_path / "out", runner=runner, validate=validate)
    assert runner.calls == [] and str(e.value).count("fracture.rough_D: bad") == 4


def test_paper_column_names():
    assert paper_column("smooth") == "smooth" and paper_column("rough_D20") == "D20"
    assert paper_column("foo") is None and paper_column("foo", {"foo": "D10"}) == "D10"


def test_cli_sweep_dry_run_and_errors(tmp_path, capsys, monkeypatch):
    from pysph_frac.cli import main
    from pysph_frac.sweep import runner as sweep_runner

    p = write_sweep(tmp_path)
    monkeypatch.setattr(sweep_runner, "scene_validator", no_validate)
    rc = main(["sweep", str(p), "--out", str(tmp_path / "o"), "--dry-run"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Q=4e-06_roughness=D10: new" in out and "8 case(s)" in out
    assert not (tmp_path / "o").exists()
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2
    assert main(["sweep", str(p), "--dry-run", "--report-only"]) == 2
    # report-only on an empty folder: nothing to do, exit 0
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--report-only"]) == 0


TINY_FRACTURE = """\
[run]
name = "tiny_fracture"
t_end = 0.0015

[output]
vtu_every = 0.0
checkpoint_every = 0.0008

[particles]
dx = 2e-4

[force]
model = "shigorina2019"
s_ff = 1.5e-5
s_sf = 1.07e-5

[wall]
model = "proximity_ratio"

[fracture]
width = 2e-3
length = 4e-3
aperture = 2e-3

[injection]
Q = 2e-6

[analysis]
front_every = 2e-4
n_sections = 2
"""


def test_real_scene_runner_and_exact_resume(tmp_path, caplog):
    """A 2 x 4 mm fracture, 1.5 ms: done.json, front.csv; an interrupted case resumes exactly."""
    pytest.importorskip("h5py")
    caplog.set_level(logging.INFO, logger="pysph_frac")
    from pysph_frac.io.checkpoint import latest_checkpoint

    (tmp_path / "tiny.toml").write_text(TINY_FRACTURE)
    (tmp_path / "sw.toml").write_text('base = "tiny.toml"\n[vary]\n"injection.Q" = [2e-6]\n'
                                      '"fracture.roughness" = ["smooth"]\n')
    sw = load_sweep(tmp_path / "sw.toml")
    out = tmp_path / "out"
    assert run_sweep(sw, out, 1) == {"Q=2e-06_roughness=smooth": "ran"}
    case = out / "Q=2e-06_roughness=smooth"
    done = json.loads((case / DONE).read_text())
    assert done["front"]["n"] == 2 and done["front"]["end_depth"] == pytest.approx(0.0036)
    assert done["front"]["v_mean"] > 0.1  # the inlet pushes at q = Q/(bd) = 0.5 m/s
    ref = (case / FRONT_CSV).read_text()
    assert len(ref.splitlines()) == 1 + 8  # header + t = 0, 0.2, ..., 1.4 ms
    # "interrupt" after the first checkpoint: drop done.json and the final checkpoint
    (case / DONE).unlink()
    latest_checkpoint(case).unlink()
    assert run_sweep(sw, out, 1) == {"Q=2e-06_roughness=smooth": "ran"}
    assert (case / FRONT_CSV).read_text() == ref
    assert "resumed from" in (case / "run.log").read_text()
    assert (out / "table1.csv").exists()


def test_done_case_is_extended_when_t_end_grows_and_refused_when_changed(tmp_path, caplog):
    """A longer run.t_end resumes the finished case; any other change of a finished case's
    settings stops the sweep before anything runs, naming the case and the key."""
    pytest.importorskip("h5py")
    caplog.set_level(logging.INFO, logger="pysph_frac")
    (tmp_path / "tiny.toml").write_text(TINY_FRACTURE)
    sweep = ('base = "tiny.toml"\n[vary]\n"injection.Q" = [2e-6]\n'
             '"fracture.roughness" = ["smooth"]\n[overrides]\n"run.t_end" = {t}\n')
    (tmp_path / "sw.toml").write_text(sweep.format(t=0.001))
    out = tmp_path / "out"
    name = "Q=2e-06_roughness=smooth"
    assert run_sweep(load_sweep(tmp_path / "sw.toml"), out, 1) == {name: "ran"}
    (tmp_path / "sw.toml").write_text(sweep.format(t=0.0015))
    sw = load_sweep(tmp_path / "sw.toml")
    lines = []
    assert run_sweep(sw, out, 1, dry_run=True, echo=lines.append) == {name: "extend"}
    assert "run.t_end: 0.001 -> 0.0015 s" in lines[0]
    assert run_sweep(sw, out, 1, echo=lines.append) == {name: "ran"}
    assert "resumed from" in (out / name / "run.log").read_text()
    # the same as running to 1.5 ms at once
    ref = tmp_path / "ref"
    assert run_sweep(sw, ref, 1) == {name: "ran"}
    assert (out / name / FRONT_CSV).read_text() == (ref / name / FRONT_CSV).read_text()
    done = json.loads((out / name / DONE).read_text())
    assert done["front"] == json.loads((ref / name / DONE).read_text())["front"]
    assert run_sweep(sw, out, 1) == {name: "done"}

    # a shorter t_end, or a changed base scene: refused, nothing run or lost
    before = (out / name / DONE).read_text()
    (tmp_path / "sw.toml").write_text(sweep.format(t=0.001))
    with pytest.raises(SweepError, match="ran longer than now asked"):
        run_sweep(load_sweep(tmp_path / "sw.toml"), out, 1)
    (tmp_path / "tiny.toml").write_text(TINY_FRACTURE.replace("s_ff = 1.5e-5", "s_ff = 1.6e-5"))
    with pytest.raises(SweepError) as e:
        run_sweep(sw, out, 1)
    assert name in str(e.value) and "force.s_ff: 1.5e-05 -> 1.6e-05" in str(e.value)
    assert "delete its folder" in str(e.value)
    assert (out / name / DONE).read_text() == before


def test_done_case_with_changed_overrides_is_refused_without_a_stored_scene(tmp_path):
    """Runners that write no scene: the overrides stored in done.json are compared."""
    sw = load_sweep(write_sweep(tmp_path))
    out = tmp_path / "out"
    run_sweep(sw, out, runner=FakeRunner(), validate=no_validate)
    grown = load_sweep(write_sweep(tmp_path, SWEEP.replace('"run.t_end" = 2.0',
                                                            '"run.t_end" = 3.0')))
    runner = FakeRunner()
    st = run_sweep(grown, out, runner=runner, validate=no_validate)
    assert sorted(c for c, _ in runner.calls) == ["Q=4e-06_roughness=D10",
                                                  "Q=4e-06_roughness=smooth"]
    assert st["Q=4e-06_roughness=D10"] == "ran" and st["Q=2e-05_roughness=D10"] == "done"
    changed = load_sweep(write_sweep(tmp_path, SWEEP.replace(
        '"run.t_end" = 2.0', '"run.t_end" = 3.0').replace('"fracture.hurst" = 0.75',
                                                          '"fracture.hurst" = 0.8')))
    runner = FakeRunner()
    with pytest.raises(SweepError) as e:
        run_sweep(changed, out, runner=runner, validate=no_validate)
    assert runner.calls == [] and len(e.value.errors) == 4
    assert all("fracture.hurst: 0.75 -> 0.8" in m for m in e.value.errors)


def test_reduced_fracture_is_compared_at_the_same_specific_discharge(tmp_path):
    """d = 1 cm: Q = 1e-5 m^3/s is the paper's q = 0.5 m/s row (Q = 1e-4 in 10 cm)."""
    text = SWEEP.replace("[4e-6, 2e-5, 1e-4, 5e-4]", "[1e-5]").replace("width = 0.1",
                                                                      "width = 0.01")
    text = text.replace('[Q."4e-06"]\n"run.t_end" = 2.0\n', "")
    sw = load_sweep(write_sweep(tmp_path, text))
    out = tmp_path / "out"
    run_sweep(sw, out, runner=lambda c, d, th: None, validate=no_validate)
    with open(out / "table1.csv") as f:
        (row,) = list(csv.DictReader(f))
    assert float(row["q_m_per_s"]) == pytest.approx(0.5)
    assert float(row["paper_Q_m3_per_s"]) == 1e-4
    assert float(row["paper_smooth_v_mean"]) == 0.89 and row["smooth_v_mean"] == ""
    with open(out / "table2.csv") as f:
        (row2,) = list(csv.DictReader(f))
    assert float(row2["paper_D10_vstar"]) == 360.0


def test_parallel_jobs_run_real_cases_like_the_serial_sweep(tmp_path, caplog):
    """--jobs 2: two cases in two processes give the same front.csv as one after the other,
    with done.json, run.log lines at the parent's log level and the tables."""
    pytest.importorskip("h5py")
    caplog.set_level(logging.INFO, logger="pysph_frac")
    (tmp_path / "tiny.toml").write_text(TINY_FRACTURE.replace("t_end = 0.0015", "t_end = 6e-4"))
    (tmp_path / "sw.toml").write_text('base = "tiny.toml"\n[vary]\n"injection.Q" = [2e-6, 3e-6]\n'
                                      '"fracture.roughness" = ["smooth"]\n')
    sw = load_sweep(tmp_path / "sw.toml")
    serial = run_sweep(sw, tmp_path / "serial", 1)
    para = run_sweep(sw, tmp_path / "para", 1, jobs=2)
    assert serial == para == {"Q=2e-06_roughness=smooth": "ran", "Q=3e-06_roughness=smooth": "ran"}
    for name in para:
        a, b = tmp_path / "serial" / name, tmp_path / "para" / name
        assert (a / FRONT_CSV).read_text() == (b / FRONT_CSV).read_text()
        assert json.loads((b / DONE).read_text())["jobs"] == 2
        assert "effect: pairwise force" in (b / "run.log").read_text()
    assert (tmp_path / "para" / "table1.csv").exists()
    with pytest.raises(ValueError, match="jobs"):
        run_sweep(sw, tmp_path / "x", 1, jobs=0)


def test_the_errors_a_case_can_raise_cross_processes():
    """A case run by a --jobs worker reports its failure through pickling: each of the
    package's errors comes back with its message and its fields."""
    import pickle

    from pysph_frac.health import HealthStop
    from pysph_frac.io.lock import FolderLocked
    from pysph_frac.scene.schema import SceneError

    for e in (SweepError("case", ["a", "b"]), SceneError("s.toml", ["eos.c: must be > 0"]),
              HealthStop("mach", "v_max/c = 0.9"), FolderLocked(Path("out"), 12, "host")):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e) and vars(back) == vars(e)


def test_a_failed_parallel_case_leaves_the_others_running(tmp_path, caplog):
    """--jobs 2: a case that fails in its worker (here: its folder is held by a live run)
    is reported with its own error, and the other case still runs to its done.json."""
    pytest.importorskip("h5py")
    from pysph_frac.io.lock import RunLock

    (tmp_path / "tiny.toml").write_text(TINY_FRACTURE.replace("t_end = 0.0015", "t_end = 2e-4"))
    (tmp_path / "sw.toml").write_text('base = "tiny.toml"\n[vary]\n"injection.Q" = [2e-6, 3e-6]\n'
                                      '"fracture.roughness" = ["smooth"]\n')
    sw = load_sweep(tmp_path / "sw.toml")
    out = tmp_path / "para"
    held = out / "Q=2e-06_roughness=smooth"
    held.mkdir(parents=True)
    caplog.set_level(logging.ERROR, logger="pysph_frac")
    with RunLock(held):
        status = run_sweep(sw, out, 1, jobs=2)
    assert status == {"Q=2e-06_roughness=smooth": "failed", "Q=3e-06_roughness=smooth": "ran"}
    assert (out / "Q=3e-06_roughness=smooth" / DONE).exists()
    assert "in use by a live run" in caplog.text and "BrokenProcessPool" not in caplog.text


def _live_processes_in_group(pgid):
    """PIDs of the processes of group ``pgid`` that are not zombies (Linux /proc)."""
    live = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            live.append(int(stat.parent.name))
    return live


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("how", ["SIGTERM to the sweep", "Ctrl-C to the process group"])
def test_a_stopped_parallel_sweep_stops_its_workers(tmp_path, how):
    """--jobs 2 stopped by SIGTERM to the sweep's process (`kill`, a batch system) or by
    Ctrl-C (SIGINT to the whole process group): the running cases end their step,
    checkpoint and stop, the queued one does not start, no worker is left running, and
    the command exits 130.  (With SIGTERM the workers used to run on, orphaned, through
    the queue; with Ctrl-C they went on to the queued case.)"""
    pytest.importorskip("h5py")
    import os
    import signal
    import subprocess
    import sys
    import time

    from _child import child_env

    (tmp_path / "tiny.toml").write_text(TINY_FRACTURE.replace("t_end = 0.0015", "t_end = 0.05"))
    (tmp_path / "sw.toml").write_text(
        'base = "tiny.toml"\n[vary]\n"injection.Q" = [2e-6, 3e-6, 4e-6]\n'
        '"fracture.roughness" = ["smooth"]\n')
    out = tmp_path / "out"
    names = [f"Q={q}_roughness=smooth" for q in ("2e-06", "3e-06", "4e-06")]
    log = open(tmp_path / "sweep.log", "w")                   # noqa: SIM115 (closed below)
    proc = subprocess.Popen([sys.executable, "-m", "pysph_frac", "sweep", "sw.toml", "--out",
                             str(out), "--jobs", "2", "--threads", "1"], cwd=tmp_path,
                            start_new_session=True, stdout=log, stderr=subprocess.STDOUT,
                            env=child_env(),
                            # a test run in the background inherits an ignored SIGINT,
                            # which Python then keeps: give the sweep the terminal's
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not all(
                list((out / n).glob("checkpoint_*.h5")) for n in names[:2]):
            time.sleep(0.2)
        assert proc.poll() is None, (tmp_path / "sweep.log").read_text()
        if how.startswith("SIGTERM"):
            proc.send_signal(signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=120)
        assert proc.returncode == 130, (tmp_path / "sweep.log").read_text()
        time.sleep(0.5)
        assert _live_processes_in_group(proc.pid) == []     # no worker left running
    finally:
        log.close()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    for n in names[:2]:
        assert list((out / n).glob("checkpoint_*.h5")) and not (out / n / DONE).exists()
        assert not (out / n / ".pysph_frac.lock").exists()
    assert not (out / names[2] / "run.log").exists()


def test_a_parallel_case_is_done_when_it_ends(tmp_path):
    """--jobs 2: a short case started beside a long one gets its done.json when it ends,
    not after the long one (a sweep stopped meanwhile would have run it again)."""
    pytest.importorskip("h5py")
    (tmp_path / "tiny.toml").write_text(TINY_FRACTURE.replace("t_end = 0.0015", "t_end = 4e-3"))
    (tmp_path / "sw.toml").write_text(
        'base = "tiny.toml"\n[vary]\n"injection.Q" = [2e-6, 3e-6]\n'
        '"fracture.roughness" = ["smooth"]\n[Q."3e-06"]\n"run.t_end" = 2e-4\n')
    sw = load_sweep(tmp_path / "sw.toml")
    out = tmp_path / "para"
    run_sweep(sw, out, 1, jobs=2)
    long_done = out / "Q=2e-06_roughness=smooth" / DONE
    short_done = out / "Q=3e-06_roughness=smooth" / DONE
    assert short_done.stat().st_mtime < long_done.stat().st_mtime


def test_report_reads_stored_fingertips_of_a_case_without_checkpoints(tmp_path):
    """A case kept without checkpoints (docs/data) carries its fingertips as CSV; the
    report reads them back with their types and applies the depth limits."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_fracture_report", REPO / "scripts" / "make_fracture_report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    rows = [{"front_depth": 0.004, "necked": True, "v_hat": 0.3, "L_cos_phi": 0.002,
             "length_fracture_m": 0.024},
            {"front_depth": 0.012, "necked": False, "v_hat": 0.5, "L_cos_phi": 0.001,
             "length_fracture_m": 0.024},
            {"front_depth": 0.023, "necked": True, "v_hat": 0.2, "L_cos_phi": 0.003,
             "length_fracture_m": 0.024}]
    report.write_fingertips(rows, tmp_path / report.TIPS_NAME)
    assert report.read_fingertips(tmp_path / report.TIPS_NAME) == rows
    got = report.case_fingertips(tmp_path, 0.005, 0.9)      # 5 mm to 0.9 L
    assert got == rows[1:2]

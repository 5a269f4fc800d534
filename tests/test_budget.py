"""`--budget`: the cost scaling of the candidates by hand, the choice within a budget, and
the CLI's refusals (the model's accuracy is measured in docs/accuracy.md, not here)."""

from __future__ import annotations

import math

import pytest

from pysph_frac.budget import _dt_ratio, options, pareto, suggest
from pysph_frac.cli import main
from pysph_frac.estimate import CostEstimate
from pysph_frac.scene import load_default_scene


def _estimate(**kw):
    # 1000 steps of 10 ms at 1000 fluid particles, 4 ms of them fixed: 10 s
    args = dict(wall_s=10.0, steps=1000, step_s=0.01, dt_s=1e-5, probe_steps=20, threads=1,
                fluid_probe=1000.0, fluid_mean=1000.0, v_max=0.1, compression_max=0.01,
                limits={"acoustic": 1e-5, "viscous": 1e-2, "acceleration": 1e-3},
                fixed_s=0.004)
    args.update(kw)
    return CostEstimate(**args)


def test_dt_ratio_by_hand():
    lim = {"acoustic": 1e-5, "viscous": 1e-2, "acceleration": math.inf}
    assert _dt_ratio(lim, 2.0, 1.0, 1.0) == pytest.approx(2.0)       # h/c
    assert _dt_ratio(lim, 1.0, 1.0, 2.0) == pytest.approx(0.5)
    assert _dt_ratio(lim, 1.0, 8.0, 1.0) == pytest.approx(2.0)       # h ∝ N^(1/3)
    # a viscous limit binds once the spacing is fine enough: h² falls faster than h
    assert _dt_ratio({"acoustic": 1e-5, "viscous": 2e-5}, 0.25, 1.0, 1.0) == \
        pytest.approx(0.25**2 * 2.0)


def test_options_scale_the_probe_by_hand():
    scene = load_default_scene()
    est = _estimate()
    opts = options(scene, est)
    own = [o for o in opts if o.scene_setting]
    assert len(own) == 1 and own[0].wall_s == pytest.approx(est.wall_s)
    # the smooth force keeps its N (its liquid behaviour needs the long support)
    assert all(o.n_neigh == pytest.approx(90.0) for o in opts)
    # the fracture's candidates divide its aperture: b/dx from 3 to 12
    b = scene.fracture["spec"].aperture
    assert sorted({round(b / o.dx, 6) for o in opts}) == list(range(3, 13))
    # 1.25 x the spacing (b = 4 dx): 1/1.25 the steps (acoustic limit), a step of
    # 4 ms / 1.25² + 6 ms / 1.25³ (no wall share in this probe)
    model_own = 1000 * 0.01
    k = est.wall_s / model_own
    (o2,) = [o for o in opts if math.isclose(o.dx, b / 4) and o.c == 5.0]
    assert o2.steps == 800
    assert o2.wall_s == pytest.approx(k * 800 * (0.004 / 1.25**2 + 0.006 / 1.25**3))
    assert o2.error is None          # b/dx = 4: outside the measured flux series
    # with a wall share w the per-fluid part scales by (1 - w + w f)
    est_w = _estimate(shares={"walls: no-slip extrapolation": 0.25,
                              "pair loops: momentum": 0.75})
    (ow,) = [o for o in options(scene, est_w) if math.isclose(o.dx, b / 4) and o.c == 5.0]
    assert ow.wall_s == pytest.approx(
        k * 800 * (0.004 / 1.25**2 + 0.006 / 1.25**3 * (0.75 + 0.25 * 1.25)))
    # half the spacing at the calibrated preset of 0.2 mm
    (oh,) = [o for o in opts if math.isclose(o.dx, 0.5 * scene.dx) and o.c == 5.0]
    assert oh.strengths == "calibration.WATER_GLASS" and oh.error is not None
    assert abs(oh.error) < abs(own[0].error)
    front = pareto(opts)
    assert all(a.wall_s <= b.wall_s and a.accuracy > b.accuracy
               for a, b in zip(front[:-1], front[1:], strict=True))


def test_suggest_picks_the_most_accurate_that_fits():
    scene = load_default_scene()
    est = _estimate()
    opts = options(scene, est)
    for budget in (10.0, 50.0, 500.0):
        best, lines = suggest(scene, est, budget)
        fits = [o for o in opts if o.wall_s <= budget and math.isfinite(o.accuracy)]
        assert best is not None and best.wall_s <= budget
        assert best.accuracy == min(o.accuracy for o in fits)
        assert lines[0].startswith(f"budget {budget:g} s")
    best, lines = suggest(scene, est, 1.0)
    assert best is None and any("no candidate fits" in s for s in lines)
    assert any("the budget buys t = 0.003 s of t_end = 0.03 s" in s for s in lines)


def test_cli_budget_refusals(tmp_path, capsys):
    assert main(["check", "--budget", "0"]) == 2
    assert "--budget: must be a wall time > 0 s" in capsys.readouterr().err
    assert main(["check", "--budget", "60", "--no-estimate"]) == 2
    assert "needs the estimate's probe" in capsys.readouterr().err
    out = tmp_path / "o"
    assert main(["run", "--budget", "0.01", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--budget: the run is estimated to take" in err and "beyond the budget" in err
    assert not out.exists()                     # nothing written


def test_check_prints_what_the_budget_buys(capsys):
    assert main(["check", "--budget", "3600"]) == 0
    out = capsys.readouterr().out
    assert "budget 3600 s on" in out and "the scene as it is: dx = 0.0004 m" in out
    assert "Pareto front" in out and "in the probe: v_max" in out

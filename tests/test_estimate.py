"""The wall-time estimate: its fluid-growth model by hand, and that check and run report
it (its accuracy is measured in docs/accuracy.md, not asserted here: timings vary)."""

from __future__ import annotations

import json
import math

import pytest

from pysph_frac.cli import main
from pysph_frac.estimate import mean_fluid, predict


def test_mean_fluid_by_hand():
    # 100 particles growing at 10/s to a full fracture of 200: full after 10 s
    assert mean_fluid(100, 10.0, 200, 20.0) == pytest.approx((150 * 10 + 200 * 10) / 20)
    assert mean_fluid(100, 10.0, 200, 5.0) == pytest.approx(125.0)
    assert mean_fluid(100, 0.0, 200, 5.0) == 100.0
    assert mean_fluid(100, 10.0, 50, 5.0) == 100.0          # already beyond the cap
    assert mean_fluid(100, 10.0, math.inf, 4.0) == pytest.approx(120.0)


def test_predict_by_hand():
    # 10 ms per step, dt = 0.1 ms, 10 ms to go: 100 steps
    assert predict(0.01, 1e-4, 100, 0.0, 0.01, None, 0.0, math.inf) == \
        pytest.approx((1.0, 100, 100.0))
    assert predict(0.01, 1e-4, 100, 0.0, 0.01, 50, 0.0, math.inf)[:2] == \
        pytest.approx((0.5, 50))
    # the fluid grows by half over the run: the steps cost 1.5 x the probe's on average
    assert predict(0.01, 1e-4, 100, 0.0, 0.01, None, 1e4, math.inf) == \
        pytest.approx((1.5, 100, 150.0))
    with pytest.raises(ValueError):
        predict(0.01, 1e-4, 100, 0.0, None, None, 0.0, math.inf)


def test_run_records_the_estimate_beside_the_actual_time(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("pysph_frac.estimate.CostReporter.__init__.__defaults__",
                        (None, 2, 5, 0.0))     # skip 2 steps, measure 5 (not 3 s)
    assert main(["run", "--steps", "12", "--out", "o", "--log-level", "INFO"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    est = s["estimate"]
    assert est["steps"] == 12 and est["probe_steps"] == 5 and est["wall_s"] > 0
    assert est["actual_wall_s"] > est["measured_after_s"] > 0
    assert est["actual_over_predicted"] == pytest.approx(est["actual_wall_s"] / est["wall_s"])
    assert "estimated wall time:" in (tmp_path / "o" / "run.log").read_text()


def test_window_splits_the_fixed_and_the_fluid_part_by_hand():
    from pysph_frac.estimate import _Window

    w = _Window(min_steps=3, seconds=0.0)
    for n, p in ((10, 0.25), (20, 0.5), (30, 0.75)):
        assert not w.enough(100.0)
        w.add(1.0, n, p)
    assert w.enough(100.0)             # 3 steps, and the fluid count passed 10
    # 1.5 of the 3 s in the loops that grow with the fluid (60 particle-steps): a = 0.5 s
    # per step, b = 0.025 s per fluid particle, so a step at the last count, 30, costs 1.25
    assert w.fit() == pytest.approx((1.25, 30.0, 0.5))
    empty = _Window(min_steps=1, seconds=0.0)
    empty.add(0.2, 0)
    assert not empty.enough(500.0)     # a run that will hold fluid: wait for some
    assert empty.fit() == pytest.approx((0.2, 0.0, 0.2))

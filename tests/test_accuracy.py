"""The error-against-cost study: its benchmarks against their analytic answers, the
Pareto front and convergence order against hand-computed ones, and the study's resume."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pysph_frac.accuracy import cases, study
from pysph_frac.accuracy.study import convergence_order, pareto, plan, run_study


def test_pareto_front_by_hand():
    cost = [1.0, 2.0, 3.0, 2.0, 5.0, 1.0]
    err = [0.10, 0.05, 0.05, -0.20, 0.01, math.nan]
    # (2, 0.05) beats (3, 0.05) and (2, 0.20); NaN is never on the front
    np.testing.assert_array_equal(pareto(cost, err), [True, True, False, False, True, False])
    np.testing.assert_array_equal(pareto([1.0, 1.0], [0.1, 0.1]), [True, True])   # ties


def test_convergence_order_by_hand():
    res = np.array([10.0, 20.0, 40.0])
    assert convergence_order(res, 3.0 * res**-2.0) == pytest.approx(2.0)
    assert convergence_order(res, -0.5 * res**-1.0) == pytest.approx(1.0)   # sign ignored
    assert convergence_order([10.0], [0.1]) is None
    assert convergence_order([10.0, 20.0], [0.1, math.nan]) is None


def test_plans_vary_one_knob_at_a_time():
    for tier in ("quick", "full"):
        cs = plan(tier)
        assert len({c.name for c in cs}) == len(cs)
        for c in cs:
            base = study.BASE[c.benchmark]
            differ = {k for k in base if c.settings[k] != base[k]}
            assert differ == (set() if c.knob == "base" else {c.knob})
    with pytest.raises(ValueError, match="tier"):
        plan("medium")


def test_shear_wave_and_poiseuille_converge_to_their_answers():
    """The decay rate against nu k^2 and the flux against F b^2/(12 nu): the error
    shrinks with resolution (the study's quick-tier values, docs/accuracy.md)."""
    s20, s40 = cases.shear_wave(res=20), cases.shear_wave(res=40)
    assert -0.04 < s20["error"] < s40["error"] < 0.0 and abs(s40["error"]) < 0.015
    p5, p10 = cases.poiseuille(res=5), cases.poiseuille(res=10)
    assert 0.0 < p10["error"] < p5["error"] and p10["error"] < 0.05
    for r in (s20, p5):
        assert r["particle_steps"] == r["particles"] * r["steps"] > 0
        assert r["pair_steps"] > 20 * r["particle_steps"]     # tens of neighbours each


def test_hydrostatic_gradient_is_rho0_g():
    r = cases.hydrostatic(res=16)
    assert abs(r["error"]) < 0.02 and r["gradient_spread"] < 0.01


def test_film_on_a_wall_flows_at_nusselts_rate():
    """A 4-dx film of the liquid settings down a wall: its mean velocity is Nusselt's
    g δ²/(3ν) within 1 % (measured -0.3 %); with a five times softer EOS the pairwise
    force's cohesion compresses it and it flows far slower (measured -42 %)."""
    r = cases.film(res=4, threads=2)
    assert abs(r["error"]) < 0.01 and r["velocity_spread"] < 0.005
    assert r["thickness_m"] == pytest.approx(4 * cases.DX)
    soft = cases.film(res=4, c=1.0, threads=2)
    assert soft["error"] < -0.2


def test_study_resumes_and_records_a_failed_case(tmp_path, monkeypatch):
    """A tiny plan with a stand-in benchmark (error = 1/res, or a failure): the second
    run reuses every record, a changed setting reruns its case, and the outputs hold
    the convergence order and the front."""
    calls = []

    def fake(res, n_neigh, c, kernel, safety, threads):
        calls.append(res)
        if safety > 1.5:
            raise FloatingPointError("unstable")
        return {"error": 1.0 / res, "wall_s": 0.1 * res, "particles": 10, "steps": res,
                "particle_steps": 10 * res, "fluid_particles": 10, "mach": 0.01}

    monkeypatch.setitem(study.BENCHMARKS, "fake", (fake, "L/dx", "a stand-in"))
    monkeypatch.setitem(study.BASE, "fake", {"res": 10, "n_neigh": 40.0, "c": 1.0,
                                            "kernel": "wendland_c2", "safety": 1.0})
    monkeypatch.setitem(study.PLANS, "tiny", {"fake": {"res": [20, 40], "safety": [2.0]}})
    recs = run_study(tmp_path, "tiny", progress=lambda s: None)
    assert calls == [10, 20, 40, 10] and [r["status"] for r in recs][-1].startswith("failed")
    fits = json.loads((tmp_path / "fits.json").read_text())
    assert fits["fake"]["order"] == pytest.approx(1.0)
    assert fits["fake"]["pareto"] == ["base", "res=20", "res=40"]   # the failure is not
    assert "failed: FloatingPointError" in (tmp_path / "results.md").read_text()
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert lines[0].startswith("benchmark,knob,res") and len(lines) == 5
    run_study(tmp_path, "tiny", progress=lambda s: None)
    assert calls == [10, 20, 40, 10]                     # all kept
    monkeypatch.setitem(study.PLANS, "tiny", {"fake": {"res": [20, 80]}})
    run_study(tmp_path, "tiny", progress=lambda s: None)
    assert calls == [10, 20, 40, 10, 80]                 # only the new case ran


def test_expected_flux_error_interpolates_the_measured_series():
    from pysph_frac.accuracy.expected import expected_lines, interpolate, measured

    s = measured()["poiseuille"]
    r, e = s["res"], s["error"]
    assert r == sorted(r) and len(r) == len(e) >= 3
    assert interpolate("poiseuille", r[1]) == pytest.approx(e[1])
    mid = math.sqrt(r[0] * r[1])                   # log-log: the geometric mean
    assert interpolate("poiseuille", mid) == pytest.approx(math.sqrt(e[0] * e[1]))
    assert interpolate("poiseuille", 0.5 * r[0]) is None
    assert interpolate("poiseuille", 2 * r[-1]) is None

    # a fracture at b/dx = 8 with N = 40: the series' own point
    from pysph_frac.scene import load_default_scene

    scene = load_default_scene().with_overrides({"particles.dx": 2e-3 / r[1],
                                                 "kernel.n_neighbours": 40.0,
                                                 "kernel.h": None})
    line = expected_lines(scene)[0]
    assert f"{100 * e[1]:+.1f} % at b/dx = {r[1]:g}, N = 40" in line


def test_expected_flux_error_scales_with_the_measured_n_series():
    from pysph_frac.accuracy.expected import error_at, measured, n_factor

    s = measured()["poiseuille"]
    ns = s["n_neigh"]
    e40 = ns["error"][ns["n"].index(40.0)]
    e90 = ns["error"][ns["n"].index(90.0)]
    assert ns["at_res"] == 8 and e40 == pytest.approx(s["error"][s["res"].index(8)])
    assert n_factor("poiseuille", 40.0) == pytest.approx(1.0)
    assert n_factor("poiseuille", 90.0) == pytest.approx(e90 / e40)
    assert n_factor("poiseuille", 200.0) is None
    assert error_at("poiseuille", 5, 90.0) == pytest.approx(s["error"][0] * e90 / e40)
    # the hydrostatic error changes sign across its N series: no factor
    assert n_factor("hydrostatic", 60.0) is None


def test_expected_sigma_theta_from_the_calibrated_preset():
    from pysph_frac import calibration as cal
    from pysph_frac.accuracy.expected import calibrated_preset, fluid_lines
    from pysph_frac.scene import load_default_scene, load_scene
    from pysph_frac.scene.build import default_scene_path

    default = load_default_scene()
    assert calibrated_preset(default)[0] == "WATER_GLASS_COARSE"
    (line,) = fluid_lines(default)
    p = cal.WATER_GLASS_COARSE
    assert f"sigma = {p['sigma']:.4g} +- {p['sigma_err']:.1g} N/m" in line
    assert f"theta = {p['theta']:.1f} +- {p['theta_err']:.1f} deg" in line
    # without solids s_sf does not act: sigma only
    drop = load_scene(str(default_scene_path().parent / "droplet.toml"))
    (line,) = fluid_lines(drop)
    assert calibrated_preset(drop)[0] == "WATER_GLASS" and "theta" not in line
    # other strengths: no measurement is claimed
    other = default.with_overrides({"force.s_ff": 2e-4})
    assert calibrated_preset(other) is None
    assert "not calibrated" in fluid_lines(other)[0]


def test_expected_density_error_by_hand():
    from pysph_frac.accuracy.expected import density_terms, flow_speed_for
    from pysph_frac.scene import load_default_scene

    scene = load_default_scene()
    d = scene.fracture["domain"]
    height = float(d.hi[2] - d.lo[2])                 # gravity along -z
    t = density_terms(scene, 5.0, v=1.0)
    assert t["hydrostatic"] == pytest.approx(9.81 * height / 25.0)
    assert t["capillary"] == pytest.approx(0.0730 / 1e-3 / (1000.0 * 25.0))
    assert t["flow"] == pytest.approx(0.5 / 25.0)
    assert density_terms(scene, 10.0)["hydrostatic"] == pytest.approx(t["hydrostatic"] / 4)
    assert flow_speed_for(0.01, 5.0) == pytest.approx(5.0 * math.sqrt(0.02))

"""Fracture scenes: hydraulics, inlet mass balance, rough walls, front regimes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pysph_frac.analysis.front import front_statistics, load_front_csv, section_velocities
from pysph_frac.fracture import FractureSpec, build_fracture, hydraulics
from pysph_frac.geometry.rough import measure_hurst
from pysph_frac.kernels import support_from_n
from pysph_frac.particles import FLUID, SOLID
from pysph_frac.scene import load_scene, scene_from_dict

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_paper_critical_flux():
    """Q_crit = K_s b d = rho g b^2/(12 mu) b d = 5.05e-4 m^3/s for the paper's set-up."""
    hy = hydraulics(FractureSpec(width=0.1, length=0.3, aperture=2e-3), 1000.0, 1.296e-3)
    assert hy["K_s"] == pytest.approx(2.523, rel=1e-3)
    assert hy["Q_crit"] == pytest.approx(5.05e-4, rel=2e-3)
    tilted = hydraulics(FractureSpec(width=0.1, length=0.3, aperture=2e-3, inclination=60.0),
                        1000.0, 1.296e-3)
    assert tilted["Q_crit"] == pytest.approx(0.5 * hy["Q_crit"], rel=1e-12)


def _tiny(Q=4e-6, rough=False, t_end=4e-3, mode="push", feed="layers", prefill=True,
          parcel=3, relax=False, fill_gaps=True):
    d = {
        "run": {"name": "tiny", "t_end": t_end},
        "output": {"vtu_every": 0.0},
        "particles": {"dx": 4e-4},
        "fracture": {"width": 4.8e-3, "length": 6e-3, "aperture": 2e-3,
                     "roughness": "self_affine" if rough else "smooth",
                     "rough_D": 4e-3 if rough else 0.0},
        "injection": {"Q": Q, "mode": mode, "feed": feed, "prefill": prefill,
                      "parcel": parcel, "relax_parcels": relax, "fill_gaps": fill_gaps},
        # the paper's settings (Eq 11, its Tait EOS with tension), as in examples/paper/
        "eos": {"c": 2.5, "tension": "full"},
        "force": {"model": "shigorina2019", "s_ff": 2.73e-5, "s_sf": 1.885e-5},
        "wall": {"model": "proximity_ratio"},
    }
    return scene_from_dict(d)


@pytest.mark.parametrize("rough,feed", [(False, "layers"), (True, "layers"),
                                        (False, "random"), (True, "random"),
                                        (False, "parcels"), (True, "parcels")])
def test_injected_mass_is_rho0_Q_t(rough, feed):
    """Mass in (present + removed - initial piston) equals rho0 Q t within one layer."""
    sc = _tiny(rough=rough, feed=feed, prefill=feed == "layers")
    sim = sc.make_simulation(threads=1)
    inlet = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet")
    outlet = next(s for s in sim.sources if type(s).__name__ == "Outlet")
    m0 = sim.particles.m[sim.particles.phase == FLUID].sum()
    n_solid = sim.particles.n_solid
    sim.run(t_end=sc.t_end)
    m_now = sim.particles.m[sim.particles.phase == FLUID].sum()
    injected = m_now + outlet.removed_mass - m0
    layer = len(inlet.cells) * 1000.0 * 4e-4**3
    expected = 1000.0 * sc.config["injection"]["Q"] * sim.time
    assert abs(injected - expected) <= layer * (1 + 1e-9)
    assert inlet.injected_volume() * 1000.0 == pytest.approx(injected, rel=1e-12)
    if feed == "layers":
        assert inlet.n_layers >= 3
    elif feed == "random":
        assert m0 == 0.0 and inlet.n_inserted >= 3 * len(inlet.cells)
        # continuous: behind Q t by less than one particle (cells free up fast enough here)
        assert expected - injected < 1000.0 * 4e-4**3 * (1 + 1e-9)
    else:
        parcel = 3 * 3 * 5 * 1000.0 * 4e-4**3   # 3 columns x 5 cells (aperture) x 3 layers
        assert m0 == 0.0 and inlet.n_inserted >= 3 * len(inlet.cells)
        assert inlet.n_inserted % 45 == 0
        assert 0 <= expected - injected < parcel * (1 + 1e-9)
    assert sim.particles.n_solid == n_solid  # walls untouched


def test_random_feed_spacing_and_restart():
    """The random feed never puts a particle within 0.7 dx of another fluid particle, uses
    cells all across the width, and a restart from a saved state continues bitwise."""
    from scipy.spatial import cKDTree

    sc = _tiny(Q=4e-6, t_end=3e-3, feed="random", prefill=False)
    sim = sc.make_simulation(threads=1)
    sim.attach()
    inlet = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet")
    seen_x = []
    L = sim.domain.length
    while sim.time < 1.5e-3:
        id_before = int(sim.particles.id.max())
        sim.run(n_steps=1)
        ps = sim.particles
        fl = np.flatnonzero(ps.phase == FLUID)
        new = fl[ps.id[fl] > id_before]          # inserted this step (ids only grow)
        if len(new) and len(fl) > len(new):
            old = np.setdiff1d(fl, new)
            box = np.where(sim.domain.periodic, L, 1e3)
            tree = cKDTree(np.mod(ps.x[old] - sim.domain.lo, box), boxsize=box)
            d, _ = tree.query(np.mod(ps.x[new] - sim.domain.lo, box))
            assert d.min() > 0.7 * 4e-4
            seen_x.extend(ps.x[new, 0])
    assert np.ptp(seen_x) > 0.8 * 4.8e-3
    st = sim.get_state()
    sim.run(n_steps=30)
    again = _tiny(Q=4e-6, t_end=3e-3, feed="random", prefill=False).make_simulation(threads=1)
    again.set_state(st)
    again.run(n_steps=30)
    assert np.array_equal(sim.particles.x, again.particles.x)
    assert inlet.n_inserted == next(s for s in again.sources
                                    if type(s).__name__ == "ConstantFluxInlet").n_inserted


def test_parcel_feed_blocks_spacing_and_restart():
    """The parcel feed inserts whole blocks (parcel consecutive columns, wrapping across the
    periodic width, x the aperture x parcel layers) as soon as each is due, never within
    0.7 dx of other fluid, at places all across the width; a restart from a saved state
    continues bitwise."""
    from scipy.spatial import cKDTree

    dx, n = 4e-4, 3
    sc = _tiny(Q=4e-6, t_end=4e-3, feed="parcels", prefill=False, parcel=n)
    sim = sc.make_simulation(threads=1)
    sim.attach()
    inlet = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet")
    width = 4.8e-3
    starts = []
    L = sim.domain.length
    while sim.time < 2.9e-3:
        id_before = int(sim.particles.id.max())
        sim.run(n_steps=1)
        ps = sim.particles
        fl = np.flatnonzero(ps.phase == FLUID)
        new = fl[ps.id[fl] > id_before]
        # each parcel goes in as soon as it is due (no bunching): less than one owed
        assert inlet.Q * sim.time - inlet.n_inserted * dx**3 < n * n * 5 * dx**3 * (1 + 1e-9)
        if not len(new):
            continue
        assert len(new) % (n * n * 5) == 0
        box = np.where(sim.domain.periodic, L, 1e3)
        old = np.setdiff1d(fl, new)
        if len(old):
            tree = cKDTree(np.mod(ps.x[old] - sim.domain.lo, box), boxsize=box)
            assert tree.query(np.mod(ps.x[new] - sim.domain.lo, box))[0].min() > 0.7 * dx
        for blk in np.split(np.sort(new), len(new) // (n * n * 5)):
            xb = ps.x[blk]
            cols = np.unique(np.floor(xb[:, 0] / dx + 1e-6).astype(int))
            assert len(cols) == n
            # consecutive columns modulo the width (12 columns)
            assert any(set((c0 + np.arange(n)) % 12) == set(cols) for c0 in cols)
            assert len(np.unique(np.floor(xb[:, 1] / dx))) == 5      # whole aperture
            assert np.ptp(xb[:, 2]) == pytest.approx((n - 1) * dx, abs=0.05 * dx)
            starts.append(xb[0, 0])
    assert len(starts) >= 4 and np.ptp(starts) > 0.5 * width
    st = sim.get_state()
    sim.run(n_steps=30)
    again = _tiny(Q=4e-6, t_end=4e-3, feed="parcels", prefill=False,
                  parcel=n).make_simulation(threads=1)
    again.set_state(st)
    again.run(n_steps=30)
    assert np.array_equal(sim.particles.x, again.particles.x)
    assert inlet.n_inserted == next(s for s in again.sources
                                    if type(s).__name__ == "ConstantFluxInlet").n_inserted


def test_parcel_feed_fills_the_gaps_of_a_full_inlet():
    """At a flux that fills the inlet (q = 1 m/s), parcels dropped at random places leave
    runs of free columns narrower than a parcel: voids in the inflow.  With fill_gaps
    every insertion that fills gaps leaves no free column in the insertion zone; the
    injected mass stays rho0 Q t within one parcel, no particle goes in within 0.7 dx of
    another, and a low flux never fills the inlet, so nothing is filled there."""
    from scipy.spatial import cKDTree

    dx, n = 4e-4, 4
    Q = 1.0 * 2e-3 * 4.8e-3                      # q = 1 m/s over b d
    for fill in (False, True):
        sc = _tiny(Q=Q, t_end=3e-3, feed="parcels", prefill=False, parcel=n, fill_gaps=fill)
        sim = sc.make_simulation(threads=1)
        sim.attach()
        inlet = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet")
        box = np.where(sim.domain.periodic, sim.domain.length, 1e3)
        fills = 0
        while sim.time < 3e-3:
            id_before = int(sim.particles.id.max()) if len(sim.particles) else -1
            filled_before = inlet.n_gap_filled
            sim.run(n_steps=1)
            ps = sim.particles
            fl = np.flatnonzero(ps.phase == FLUID)
            new, old = fl[ps.id[fl] > id_before], fl[ps.id[fl] <= id_before]
            if len(new) and len(old):
                tree = cKDTree(np.mod(ps.x[old] - sim.domain.lo, box), boxsize=box)
                assert tree.query(np.mod(ps.x[new] - sim.domain.lo, box))[0].min() > 0.7 * dx
            if fill:
                assert Q * sim.time - inlet.n_inserted * dx**3 < n * n * 5 * dx**3 * (1 + 1e-9)
            if inlet.n_gap_filled > filled_before:
                fills += 1
                free = inlet._free_cells(sim, n).all(axis=0)
                col_free = np.bincount(inlet._col_of, weights=~free,
                                       minlength=inlet.n_columns) == 0
                assert not col_free.any()
        assert (fills > 0) == fill and (inlet.n_gap_filled > 0) == fill
    low = _tiny(Q=4e-6, t_end=3e-3, feed="parcels", prefill=False, parcel=3)
    sim = low.make_simulation(threads=1)
    sim.run(t_end=3e-3)
    assert next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet"
                ).n_gap_filled == 0


def test_parcel_relaxation_runs_once(monkeypatch):
    """The relaxed displacement field is computed at the first insertion and reused for
    every parcel of the same shape (it is one small simulation of 10 ms)."""
    import pysph_frac.sources as src

    calls = []
    real = src.relaxed_parcel_shift

    def counting(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(src, "relaxed_parcel_shift", counting)
    sim = _tiny(Q=2e-5, t_end=2e-3, feed="parcels", prefill=False, parcel=3,
                relax=True).make_simulation(threads=1)
    sim.run(t_end=2e-3)
    inlet = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet")
    assert inlet.n_inserted >= 3 * 45 and len(calls) == 1


@pytest.mark.parametrize("rough", [False, True])
def test_relaxed_parcels_do_not_snap(rough):
    """A lattice parcel has a cut support on every face and snaps when it is released
    (speeds ~0.3 c); a relaxed parcel is the lattice block plus one displacement field,
    the same for every parcel, and keeps the block's mass and centre of mass."""
    def first_parcel(relax):
        sc = _tiny(Q=4e-6, rough=rough, feed="parcels", prefill=False, parcel=4, relax=relax)
        d = sc.raw
        d["fracture"]["g"] = 0.0
        sim = scene_from_dict(d).make_simulation(threads=1)
        inlet = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet")
        inlet.release = inlet.top + 1.0           # no kinematic zone: free as soon as it is in
        while inlet.n_inserted == 0:
            sim.run(n_steps=1)
        f = sim.fluid_idx
        x0 = sim.particles.x[f].mean(axis=0)
        sim.run(t_end=sim.time + 1e-3)
        v = np.linalg.norm(sim.particles.v[sim.fluid_idx] - inlet.velocity, axis=1).max()
        return inlet, x0, v, sim

    inlet_l, x_l, v_lattice, _ = first_parcel(False)
    inlet_r, x_r, v_relaxed, sim = first_parcel(True)
    assert inlet_l._shift is None and inlet_r._shift.shape == (4, 4, 5, 3)
    assert np.allclose(inlet_r._shift.reshape(-1, 3).mean(axis=0), 0.0, atol=1e-12)
    assert inlet_r.n_inserted == inlet_l.n_inserted == 80
    c = sim.eos.c
    assert v_lattice > 0.1 * c
    # measured (paper settings, c = 2.5 m/s): 0.83 / 0.76 m/s against 0.13 / 0.17 m/s; what
    # is left is the pull of the walls' upper end, which a parcel at the inlet sees
    assert v_relaxed < 0.3 * v_lattice, (v_relaxed, v_lattice)


def test_parcel_size_is_validated():
    from pysph_frac.scene import SceneError

    with pytest.raises(SceneError, match=r"injection\.parcel: must be in \[1, 12\]"):
        _tiny(feed="parcels", prefill=False, parcel=13)
    with pytest.raises(SceneError, match=r"injection\.parcel: .* do not fit"):
        scene_from_dict({**_tiny(feed="parcels", parcel=3).raw,
                         "fracture": {"width": 4.8e-3, "length": 6e-3, "aperture": 2e-3,
                                      "buffer": 8e-4},
                         "injection": {"Q": 4e-6, "feed": "parcels", "parcel": 5}})


@pytest.mark.parametrize("mode", ["piston", "push"])
def test_inlet_zone_moves_at_least_at_the_inlet_speed_and_releases(mode):
    """'piston': the zone moves rigidly at q; 'push': nothing in it moves slower than q."""
    sc = _tiny(Q=4e-6, t_end=3e-3, mode=mode)
    sim = sc.make_simulation(threads=1)
    inlet = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet")
    sim.run(t_end=sc.t_end)
    ps = sim.particles
    pis = inlet.in_piston(sim)
    assert pis.any()
    q = inlet.q_cells
    if mode == "piston":
        np.testing.assert_allclose(ps.v[pis], np.broadcast_to(inlet.velocity, ps.v[pis].shape))
    else:
        assert np.all(-ps.v[pis, 2] >= q * (1 - 1e-12))
    assert inlet.velocity[2] == pytest.approx(-4e-6 / (len(inlet.cells) * (4e-4) ** 2))
    released = (ps.phase == FLUID) & ~pis
    assert released.any()  # fluid has entered the fracture and is free
    assert np.any(np.abs(ps.v[released, 2] - inlet.velocity[2]) > 1e-6)


def _start_up_speed(hold):
    path = EXAMPLES / "paper" / "default_paper.toml"
    if not path.exists():
        pytest.skip("examples/ not available")
    sc = load_scene(path).with_overrides({"output.vtu_every": 0.0, "injection.hold": hold})
    sim = sc.make_simulation(threads=1)
    inlet = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet")
    vmax = 0.0
    for t in (1e-3, 2e-3):
        sim.run(t_end=t)
        vmax = max(vmax, float(np.linalg.norm(sim.particles.v[sim.fluid_idx], axis=1).max()))
    return vmax, inlet


def test_inlet_hold_keeps_the_insertion_plane_from_snapping():
    """Fresh lattice layers at the insertion plane have a cut support (rho ~ 0.66 rho0), so
    the EOS puts them under tension; free, they snap onto the column at ~1500 m/s^2.  The
    default hold (one h, held at q) keeps the start-up's speeds near q + g t (the default
    scene with the paper's settings, c = 2.5 m/s)."""
    vmax, inlet = _start_up_speed(None)
    assert inlet.hold == pytest.approx(load_scene(EXAMPLES / "paper" / "default_paper.toml").h)
    q = inlet.q_cells
    assert vmax < 2 * q            # measured 0.71 m/s with q = 0.5 m/s
    vmax0, inlet0 = _start_up_speed(0.0)
    assert inlet0.hold == 0.0
    assert vmax0 > 2 * q           # measured 1.66 m/s without the hold


def test_rough_fracture_walls_and_hurst():
    """Walls are mated offset copies; the generated surface has the requested Hurst exponent."""
    dx = 2e-4
    h = support_from_n(dx)
    spec = FractureSpec(width=0.02, length=0.04, aperture=2e-3, roughness="self_affine",
                        rough_D=0.01, hurst=0.75, seed=3)
    solid, wall_id, field, dom, _ = build_fracture(spec, dx, h)
    assert dom.periodic.tolist() == [True, False, False]
    zeta = measure_hurst(field)
    assert abs(zeta - 0.75) < 0.1
    # no solid particle inside the gap f(x, z) <= y < f(x, z) + b
    f = field(solid[:, 0], solid[:, 2])
    inside = (solid[:, 1] >= f) & (solid[:, 1] < f + spec.aperture - 1e-12)
    assert not inside.any()
    assert set(np.unique(wall_id)) == {0, 1}


def test_dry_fracture_costs_no_wall_rows():
    """Solids far from fluid get no neighbour rows (only those near the inlet piston)."""
    sc = _tiny(Q=1e-6, t_end=1e-3)
    sim = sc.make_simulation(threads=1)
    sim.attach()
    active = len(sim.nlist.solid.query)
    assert 0 < active < 0.5 * sim.particles.n_solid
    assert np.all(sim.particles.phase[sim.nlist.solid.query] == SOLID)


# -- regimes of the reduced set-up (examples/reduced_fracture.toml) ---------------------------
def _reduced_case(tmp_path, Q, t_end):
    """Run the reduced scene at flux Q; v_sec as the sweep measures it ("window" over the
    leading front's transit from 0.1 L to 0.6 L, examples/reduced_sweep.toml)."""
    sc = load_scene(EXAMPLES / "reduced_fracture.toml").with_overrides(
        {"injection.Q": Q, "run.t_end": t_end, "output.vtu_every": 0.0,
         "analysis.front_every": 2.5e-4, "output.dir": str(tmp_path)})
    sim, _ = sc.build(progress=False)
    sim.run(t_end=t_end)
    times, depths = load_front_csv(tmp_path / "front.csv")
    L = sc.config["fracture"]["length"]
    v = section_velocities(times, depths, method="window", start_depth=0.1 * L,
                           end_depth=0.6 * L)
    b, d = sc.config["fracture"]["aperture"], sc.config["fracture"]["width"]
    return front_statistics(v), Q / (b * d)


# Measured values of these cases: docs/fracture_study.md (section "Regimes").
@pytest.fixture(scope="module")
def stable_case(tmp_path_factory):
    """q = 1.125 m/s = 1.58 K_s (the paper's q = 4 m/s)."""
    return _reduced_case(tmp_path_factory.mktemp("stable"), 8.1e-5, 0.026)


@pytest.fixture(scope="module")
def low_flux_case(tmp_path_factory):
    """q = 0.0113 m/s = 0.016 K_s (the paper's Q = 8e-6, where its sigma_v peaks)."""
    return _reduced_case(tmp_path_factory.mktemp("low_flux"), 8.1e-7, 0.09)


@pytest.mark.slow
def test_stable_front_above_critical_flux(stable_case):
    """Above Q_crit: a flat front moving at v = q within 15 %."""
    st, q = stable_case
    assert st.mean == pytest.approx(q, rel=0.15)
    assert st.std < 0.05 * q


@pytest.mark.slow
def test_front_outruns_the_flux_below_critical(low_flux_case):
    """Below Q_crit the fluid runs far ahead of the mean flux, v > q, as in Table 1."""
    st, q = low_flux_case
    assert math.isfinite(st.mean)
    assert st.mean > 2.0 * q


@pytest.mark.slow
def test_front_is_unstable_below_critical(low_flux_case, stable_case):
    """Below Q_crit the front is unstable: sigma_v well above the stable front's noise floor
    (taken as 5 x; the paper's peak is 40 x its floor) and at least 10 % of v (the paper's
    33 % at this q/K_s)."""
    st, _ = low_flux_case
    assert st.std > 5.0 * stable_case[0].std
    assert st.std > 0.1 * st.mean


def _column_scene(z_lo: float, z_hi: float, vz: float = 0.0, top: float = 4e-3,
                  **sections) -> dict:
    """A periodic (x, y) column of fluid from z_lo to z_hi [m] moving at vz [m/s]."""
    return {
        "run": {"name": "column", "t_end": 1.0},
        "output": {"vtu_every": 0.0},
        "domain": {"lo": [0.0, 0.0, -8e-3], "hi": [2.4e-3, 2.4e-3, top],
                   "periodic": [True, True, False]},
        "particles": {"dx": 2e-4},
        "fluid": [{"shape": "box", "lo": [0.0, 0.0, z_lo], "hi": [2.4e-3, 2.4e-3, z_hi],
                   "velocity": [0.0, 0.0, vz]}],
        "eos": {"c": 5.0},
        **sections,
    }


def _fall_through_outlet(slack_h: float, n_removed: int = 100):
    """A column falling through an outlet at z = -1 mm; checks the mass account per step."""
    from pysph_frac.sources import Outlet

    d = _column_scene(0.0, 2.4e-3, -0.5, gravity={"g": [0.0, 0.0, -9.81]})
    sim = scene_from_dict(d).make_simulation(threads=1)
    sim.attach()
    out = Outlet(2, -1e-3, flow_sign=-1, slack=slack_h * sim.h)
    sim.sources.append(out)
    m0 = sim.total_mass()
    beyond_max = 0.0
    while out.removed < n_removed:
        sim.run(n_steps=1)
        assert sim.total_mass() + out.removed_mass == pytest.approx(m0, rel=1e-12)
        z = sim.particles.x[sim.fluid_idx, 2]
        beyond_max = max(beyond_max, float(np.max(-1e-3 - z, initial=0.0)))
    return sim, out, beyond_max


def test_outlet_removes_within_slack_and_keeps_the_mass_account():
    """Removed + present mass is the initial mass at every step, and no particle is ever
    more than the slack past the plane after the sources (0: none past it at all)."""
    _, _, beyond0 = _fall_through_outlet(0.0)
    sim1, _, beyond1 = _fall_through_outlet(1.0)
    assert beyond0 == 0.0
    assert 0.0 < beyond1 <= sim1.h


def _column_through_plane(buffer_h: float):
    """A lattice column at rest, periodic across, reaching 4 h past an outlet at z = 0,
    after one outlet pass and a density update."""
    from pysph_frac.sources import Outlet

    d = _column_scene(-3.2e-3, 6e-3, top=8e-3)
    d["eos"]["tension"] = "full"      # where a cut support is under tension: the buffer's case
    sim = scene_from_dict(d).make_simulation(threads=1)
    sim.attach()
    sim.update_density()
    ps = sim.particles
    bulk = float(np.median(ps.rho[ps.phase == FLUID]))
    out = Outlet(2, 0.0, flow_sign=-1, buffer=buffer_h * sim.h)
    sim.sources.append(out)
    out.apply(sim)
    sim.update_density()
    return sim, out, bulk


def test_outlet_buffer_keeps_the_upstream_support_and_carries_no_tension():
    """Deleting at the plane cuts the support of the fluid just upstream (its summation
    density falls, the EOS puts it under tension: the snap that threw drop remnants at
    metres per second).  With a buffer of h the particles past the plane stay until
    they are h past it: every upstream particle keeps the exact bulk lattice sum, and
    the cut one h further on meets particles whose pressure is floored at 0."""
    sim, out, bulk = _column_through_plane(1.0)
    ps, h = sim.particles, sim.h
    z = ps.x[:, 2]
    fluid = ps.phase == FLUID
    assert z[fluid].min() >= -h - 1e-12                # removed beyond the buffer
    upstream = fluid & (z > 0.0) & (z < 6e-3 - h)      # away from the column's top
    assert np.allclose(ps.rho[upstream], bulk, rtol=1e-12, atol=0.0)
    buf = out.in_buffer(sim)
    assert buf.sum() > 0 and np.all(ps.p[buf] >= 0.0)
    assert np.all(ps.rho[buf & (z < -0.5 * h)] < 0.95 * bulk)   # their support is cut

    sim0, _, _ = _column_through_plane(0.0)
    ps0 = sim0.particles
    z0 = ps0.x[:, 2]
    near = (ps0.phase == FLUID) & (z0 > 0.0) & (z0 < 0.5 * h)
    first = near & (z0 < sim0.dx)
    assert first.sum() > 0
    assert np.all(ps0.rho[near] < 0.97 * bulk)       # measured 0.72 and 0.96 x bulk
    assert np.all(ps0.rho[first] < 0.8 * bulk) and np.all(ps0.p[first] < -1000.0)


@pytest.mark.slow
def test_fluid_leaving_through_the_outlet_does_not_snap():
    """The small fracture at c = 5 m/s, 15-45 ms (fluid reaches the outlet at 14 ms):
    with the default outlet buffer the fastest upstream particle stays below 0.3 c
    (measured 0.67-0.91 m/s); removed at the plane, the remnants snapped to 2-3.2 m/s
    (Mach 0.63) and the neighbour list was rebuilt 697 times instead of 365."""
    d = _tiny(Q=4e-6, t_end=0.045).raw
    d["eos"]["c"] = 5.0
    sim = scene_from_dict(d).make_simulation(threads=1)
    out = next(s for s in sim.sources if type(s).__name__ == "Outlet")
    assert out.buffer == pytest.approx(sim.h)
    sim.run(t_end=0.015)
    vmax = 0.0
    for k in range(12):
        sim.run(t_end=0.015 + 2.5e-3 * (k + 1))
        ps = sim.particles
        up = (ps.phase == FLUID) & ~out.in_buffer(sim)
        vmax = max(vmax, float(np.linalg.norm(ps.v[up], axis=1).max()))
    assert out.removed > 500
    assert vmax < 0.3 * 5.0


def _plug_through_outlet(tail: float | None, t_end: float = 0.045):
    """A plug of liquid (the liquid settings) bridging the walls 2-4.4 mm above the outlet
    of a 6 mm fracture, falling under gravity; nothing is injected (Q is tiny)."""
    d = {
        "run": {"name": "plug", "t_end": t_end},
        "output": {"vtu_every": 0.0},
        "particles": {"dx": 4e-4},
        "fracture": {"width": 4.8e-3, "length": 6e-3, "aperture": 2e-3},
        "injection": {"Q": 1e-9, "feed": "parcels", "prefill": False, "parcel": 3},
        "fluid": [{"shape": "box", "lo": [0.0, 0.0, -4.4e-3], "hi": [4.8e-3, 2e-3, -2e-3]}],
        "kernel": {"n_neighbours": 90},
        "eos": {"c": 5.0},
        "viscosity": {"mu": 4.6e-3},
        "force": {"model": "smooth", "s_ff": 1.38e-4, "s_sf": 8.69e-5},
        "wall": {"model": "proximity_ratio"},
    }
    if tail is not None:
        d["fracture"]["tail"] = tail
    sc = scene_from_dict(d)
    sim = sc.make_simulation(threads=1)
    out = next(s for s in sim.sources if type(s).__name__ == "Outlet")
    m0 = float(sim.particles.m[sim.particles.phase == FLUID].sum())
    sim.run(t_end=t_end)
    return sc, sim, out, m0


def test_outflow_leaves_between_walls_and_does_not_hang():
    """By default the walls go on through the outlet buffer and its slack (fracture.tail),
    so the outflow leaves as it would from a longer fracture: the plug is removed whole
    by 40 ms (measured), and the health monitor's mass check stays quiet once the fluid is
    gone.  Walls that end at the outlet plane make it a capillary barrier: the plug
    hangs from their lower edge, and is even drawn back up (measured: its lowest
    particle 0.24 mm past the plane at 30 ms, 0.9 mm above it at 60 ms); in the reduced
    fracture the outflow piled up there, 5 % compressed."""
    sc, sim, out, m0 = _plug_through_outlet(None)
    h = sim.h
    assert sc.config["fracture"]["tail"] == pytest.approx(out.buffer + out.slack)
    assert out.buffer == pytest.approx(h) and out.slack == pytest.approx(h)
    solid_z = sim.particles.x[sim.particles.phase == SOLID, 2]
    assert solid_z.min() < -6e-3 - 2 * h + sim.dx
    assert out.removed_mass == pytest.approx(m0, rel=1e-12) and sim.particles.n_fluid == 0
    _, sim0, out0, _ = _plug_through_outlet(0.0)
    assert sim0.particles.x[sim0.particles.phase == SOLID, 2].min() > -6e-3
    assert out0.removed == 0 and sim0.particles.n_fluid == 360


def test_monitors_wait_for_the_list_after_a_removal(tmp_path):
    """After an outlet removes particles the neighbour list is stale until the next step:
    the compressibility monitor and the health monitor's wall check, due at every step
    here, wait for it instead of indexing removed particles (a sweep case once failed
    with an IndexError at such a step)."""
    from pysph_frac.liquid import CompressibilityMonitor
    from pysph_frac.sources import Outlet

    # solids below the fluid: in cell order they come first, so a stale fluid row
    # index points past the end of the arrays after a removal
    d = _column_scene(-1.2e-3, 1.2e-3, -0.5, solid=[
        {"shape": "box", "lo": [0.0, 0.0, -7.6e-3], "hi": [2.4e-3, 2.4e-3, -7e-3]}])
    sim = scene_from_dict(d).make_simulation(threads=1)
    sim.health.wall_every = 1
    out = Outlet(2, -1e-3, flow_sign=-1, buffer=0.0)
    sim.sources.append(out)
    mon = CompressibilityMonitor(tmp_path, every_time=1e-9)
    sim.add_reporter(mon)
    removals = 0
    while removals < 2:
        n = out.removed
        sim.run(n_steps=1)
        removals += out.removed > n
    assert len(mon.rows) >= sim.step - 2        # every step but those after a removal
    assert sim.health.checked == sim.step


def test_compressibility_monitor_writes_its_samples(tmp_path):
    """The monitor samples every compressibility_every s, writes the CSV and the maxima
    (overall and after the start-up) atomically, and carries its rows in the state."""
    import json

    d = _tiny(t_end=3e-3).raw
    d["output"] = {"vtu_every": 0.0, "dir": str(tmp_path / "o")}
    d["analysis"] = {"compressibility_every": 1e-3, "startup": 2e-3}
    sc = scene_from_dict(d)
    sim, reps = sc.build(threads=1, progress=False)
    sim.run(t_end=sc.t_end)
    for r in reps:
        r.finish(sim)
    mon = next(r for r in reps if type(r).__name__ == "CompressibilityMonitor")
    rows = (tmp_path / "o" / "compressibility.csv").read_text().splitlines()
    assert rows[0].startswith("t,mach,p99_compression")
    ts = [float(r.split(",")[0]) for r in rows[1:]]
    assert len(ts) == 4 and ts[0] == 0.0 and ts[-1] >= 3e-3 * (1 - 1e-9)
    agg = json.loads((tmp_path / "o" / "compressibility.json").read_text())
    assert agg["samples"] == 4 and agg["samples_after_startup"] == 2
    mach = [float(r.split(",")[1]) for r in rows[1:]]
    assert agg["max_mach"] == pytest.approx(max(mach), rel=1e-5)
    assert agg["max_mach_after_startup"] == pytest.approx(max(mach[2:]), rel=1e-5)
    assert 0.0 < agg["max_mach"] < 1.0
    st = mon.state()
    assert len(st["rows"]) == 4 * len(mon.FIELDS)
    from pysph_frac.liquid import CompressibilityMonitor

    again = CompressibilityMonitor(tmp_path / "p", every_time=1e-3, startup=2e-3)
    again.restore(st)
    assert again.rows == mon.rows and again.next_time == mon.next_time
    # a checkpoint written before the dilation column (no field count stored)
    n_old = len(mon.FIELDS_UNNAMED)
    old = {k: v for k, v in st.items() if k != "n_fields"}
    old["rows"] = [v for r in mon.rows for v in r[:n_old]]
    older = CompressibilityMonitor(tmp_path / "q", every_time=1e-3, startup=2e-3)
    older.restore(old)
    assert [r[:n_old] for r in older.rows] == [r[:n_old] for r in mon.rows]
    assert all(math.isnan(r[-1]) for r in older.rows)
    assert older.aggregate(sim)["max_mach"] == agg["max_mach"]
    assert older.aggregate(sim)["max_p99_dilation_interior"] is None
    # the summation reading is the state's own with the summation density
    for k in ("p99_interior", "p99_compression", "p99_dilation_interior"):
        assert agg[f"max_{k}_summation"] == agg[f"max_{k}"]


def test_the_monitor_reads_the_summation_density_beside_the_continuity_density(tmp_path):
    """With the continuity density the *_summation columns are the summation density's
    statistics of the same state (liquid.summation_reading), which differ."""
    import json

    from pysph_frac.liquid import compressibility, summation_reading

    d = _tiny(t_end=2e-3).raw
    d["output"] = {"vtu_every": 0.0, "dir": str(tmp_path / "o")}
    d["analysis"] = {"compressibility_every": 1e-3}
    d["density"] = {"model": "continuity"}
    sc = scene_from_dict(d)
    sim, reps = sc.build(threads=1, progress=False)
    sim.run(t_end=sc.t_end)
    agg = json.loads((tmp_path / "o" / "compressibility.json").read_text())
    assert agg["max_p99_compression_summation"] != agg["max_p99_compression"]
    now, read = compressibility(sim), summation_reading(sim)
    assert read["p99_compression"] != now["p99_compression"]
    assert compressibility(sim) == now            # the state is left as it was


@pytest.mark.parametrize("phi", [0.0, 30.0, 60.0])
def test_fracture_gravity_and_hydraulics(phi):
    """The scene's gravity is g (0, -sin phi, -cos phi) exactly (walls normal to y, flow
    along -z), and the hydraulics use its component along the fracture: Q_crit =
    K_s cos(phi) b d with K_s = rho g b^2 / (12 mu) (Eqs 22-23)."""
    sc = _tiny(rough=False).with_overrides({"fracture.inclination": phi,
                                            "fracture.g": 9.81})
    sim = sc.make_simulation(threads=1)
    p = math.radians(phi)
    np.testing.assert_allclose(sim.gravity, 9.81 * np.array([0.0, -math.sin(p), -math.cos(p)]),
                               rtol=0, atol=1e-15)
    spec = sc.fracture["spec"]
    mu = sc.config["viscosity"]["mu"]
    hy = hydraulics(spec, 1000.0, mu)
    b, d = spec.aperture, spec.width
    K_s = 1000.0 * 9.81 * b * b / (12.0 * mu)
    assert hy["K_s"] == pytest.approx(K_s, rel=1e-12)
    assert hy["Q_crit"] == pytest.approx(K_s * math.cos(p) * b * d, rel=1e-12)
    # and the stability line the run logs says the same
    Q = sc.config["injection"]["Q"]
    line = sc.stability_lines()[1]
    assert ("unstable" not in line) == (Q > K_s * math.cos(p) * b * d)


def _small_liquid_case(tmp_path, Q, t_end):
    """examples/reduced_fracture_liquid.toml cut to 4.8 mm x 8 mm, at c = 5 m/s (half the
    steps of the scene's 10 m/s; the stable front is the same at 5 and 7 m/s, 1.07 and
    1.06 m/s, docs/liquid.md); v_sec by the sweep's window method over 0.1-0.6 L."""
    sc = load_scene(EXAMPLES / "reduced_fracture_liquid.toml").with_overrides({
        "eos.c": 5.0,
        "fracture.width": 4.8e-3, "fracture.length": 8e-3, "injection.Q": Q,
        "run.t_end": t_end, "output.vtu_every": 0.0, "output.checkpoint_every": 0.0,
        "analysis.front_every": 2.5e-4, "analysis.n_sections": 2,
        "output.dir": str(tmp_path), "run.threads": 1})
    sim, _ = sc.build(progress=False)
    sim.run(t_end=t_end)
    times, depths = load_front_csv(tmp_path / "front.csv")
    L = sc.config["fracture"]["length"]
    v = section_velocities(times, depths, method="window", start_depth=0.1 * L,
                           end_depth=0.6 * L)
    spec = sc.fracture["spec"]
    hy = hydraulics(spec, 1000.0, sc.config["viscosity"]["mu"])
    return front_statistics(v), Q / (spec.aperture * spec.width), hy["K_s"]


def test_the_paper_s_central_result_in_miniature(tmp_path):
    """Eq 22 in a fracture small enough for every run of the suite (liquid settings):
    above Q_crit (q = 1.6 K_s) a flat front at v = q, below it (q = 0.08 K_s) fluid that
    outruns the mean flux.  Measured: v = 1.04 q with sigma_v = 0.005 m/s, and v = 3.0 q."""
    st, q, K_s = _small_liquid_case(tmp_path / "stable", 1.09e-5, 0.012)
    assert q > K_s
    assert st.mean == pytest.approx(q, rel=0.15)
    assert st.std < 0.05 * q
    lo, q_lo, _ = _small_liquid_case(tmp_path / "low", 5.5e-7, 0.04)
    assert q_lo < K_s
    assert lo.mean > 2.0 * q_lo


def _saturated_slug_speed(phi: float, t_end: float = 6e-3) -> tuple[float, float]:
    """Mean speed along the fracture [m/s] of fluid filling a smooth fracture of b = 8 dx,
    periodic along the flow, under the fracture's own gravity vector, and K_s cos(phi)."""
    from pysph_frac import Domain, ParticleSet, ProximityRatioWall, Simulation, Tait
    from pysph_frac.geometry.lattice import box_lattice
    from pysph_frac.geometry.walls import n_wall_layers, parallel_plates
    from pysph_frac.kernels import WendlandC2

    dx, nb, mu = 2e-4, 8, 0.2
    L = 10 * dx
    h = support_from_n(dx, 40.0)
    layers = n_wall_layers(h, dx)
    spec = FractureSpec(width=L, length=L, aperture=nb * dx, inclination=phi)
    solid, lo, hi = parallel_plates([0, 0, 0], [L, 1.0, L], dx, nb * dx, 1, layers,
                                    center=0.5 * nb * dx)
    ps = ParticleSet.from_arrays(box_lattice([0, lo, 0], [L, hi, L], dx), 1000 * dx**3)
    ps.add(solid, 1000 * dx**3, SOLID)
    dom = Domain([0, lo - layers * dx - h, 0], [L, hi + layers * dx + h, L],
                 [True, False, True])
    sim = Simulation(ps, dom, WendlandC2(h=h), Tait(c=5.0), mu=mu, gravity=spec.gravity(),
                     wall=ProximityRatioWall(), n_threads=1, dx=dx)
    sim.run(t_end=t_end)
    u = -float(np.mean(sim.particles.v[sim.fluid_idx, 2]))
    return u, hydraulics(spec, 1000.0, mu)["K_s"] * math.cos(math.radians(phi))


def test_saturated_slug_moves_at_K_s_cos_phi():
    """A saturated fracture drains at the Darcy speed K_s cos(phi) (Eqs 22-23): the run
    at phi = 60 deg moves at cos 60 = 0.5 of the vertical one to 0.3 % (measured 0.4995;
    the discretisation's +5 % on K_s itself, the no-slip plane just beyond the
    interface, cancels in the ratio), so a gravity component along the fracture that is
    off by 1 % fails."""
    u0, k0 = _saturated_slug_speed(0.0)
    u60, k60 = _saturated_slug_speed(60.0)
    assert u0 == pytest.approx(k0, rel=0.08)          # measured 1.047 K_s
    assert u60 / u0 == pytest.approx(0.5, rel=3e-3)
    assert k60 / k0 == pytest.approx(0.5, rel=1e-12)


def test_a_full_parcel_inlet_says_so_once(caplog):
    """A flux that keeps the parcel inlet full is told, once, that a layer feed carries it
    without seams; a low flux is told nothing."""
    import logging

    for Q, expected in ((1.0 * 2e-3 * 4.8e-3, 1), (0.01 * 2e-3 * 4.8e-3, 0)):
        caplog.clear()
        sim = _tiny(Q=Q, t_end=3e-3, feed="parcels", prefill=False, parcel=4).make_simulation(
            threads=1)
        with caplog.at_level(logging.WARNING, logger="pysph_frac.sources"):
            sim.run(t_end=3e-3)
        told = [r for r in caplog.records if "parcel inlet is full" in r.getMessage()]
        assert len(told) == expected, Q
        if told:
            assert 'injection.feed = "layers"' in told[0].getMessage()


def test_a_stored_scene_without_fill_gaps_ran_without_it():
    """A scene stored before injection.fill_gaps existed was run with the gaps left, so it
    differs from the default (a resume or a finished sweep case is refused) and matches
    fill_gaps = false."""
    import tomli_w
    import tomllib

    from pysph_frac.scene import scene_differences

    on = _tiny(feed="parcels", prefill=False)
    raw = tomllib.loads(on.resolved_toml())
    del raw["injection"]["fill_gaps"]
    stored = tomli_w.dumps(raw)
    diff = scene_differences(stored, on.resolved_toml())
    assert len(diff) == 1 and diff[0].startswith("injection.fill_gaps:")
    off = _tiny(feed="parcels", prefill=False, fill_gaps=False)
    assert scene_differences(stored, off.resolved_toml()) == []


def _filled_column(overhang):
    """A smooth fracture filled from a layer inlet at q = 1.125 m/s (the liquid settings
    at c = 14 m/s, the full EOS tension, the continuity density), after 9 ms."""
    d = {
        "run": {"name": "col", "t_end": 9e-3},
        "output": {"vtu_every": 0.0},
        "particles": {"dx": 4e-4},
        "fracture": {"width": 4.8e-3, "length": 1.2e-2, "aperture": 2e-3,
                     "overhang": overhang},
        "injection": {"Q": 1.125 * 4.8e-3 * 2e-3, "feed": "layers"},
        "kernel": {"n_neighbours": 90},
        "eos": {"c": 14.0, "tension": "full"},
        "density": {"model": "continuity"},
        "viscosity": {"mu": 4.6e-3},
        "force": {"model": "smooth", "s_ff": 1.38e-4, "s_sf": 8.69e-5},
        "wall": {"model": "proximity_ratio"},
    }
    sc = scene_from_dict(d)
    sim = sc.make_simulation(threads=1)
    sim.run(t_end=sc.t_end)
    return sim


def _count_density_offset(sim):
    """Median (summation - continuity density)/rho0 over the released fluid with a
    complete support (more than 2 h below the insertion plane and above the front)."""
    from pysph_frac import _core

    ps, fl = sim.particles, sim.nlist.fluid
    rs = ps.rho.copy()
    _core.summation_density(ps.x, ps.m, fl.query, fl.offsets, fl.nbrs, sim.ckernel,
                            sim.domain.cbox, rs, None, True, 1)
    top = next(s for s in sim.sources if type(s).__name__ == "ConstantFluxInlet").top
    z = ps.x[fl.query, 2]
    inner = (z < top - 2 * sim.h) & (z > z.min() + 2 * sim.h)
    assert inner.sum() > 100
    return float(np.median((rs[fl.query] - ps.rho[fl.query])[inner]) / 1000.0)


@pytest.mark.slow
def test_continuity_density_needs_walls_over_the_inlet():
    """With the continuity density, fluid inserted where the walls end counts the walls'
    support it moves into as a compression (the summation density sees the same change
    as part of a cut support): the column then holds fewer particles than its density
    says.  Walls overhanging the insertion plane by h (the default with the continuity
    density) keep the two densities together."""
    with_walls = _count_density_offset(_filled_column(None))
    without = _count_density_offset(_filled_column(0.0))
    assert abs(with_walls) < 0.01
    assert without < -0.02


@pytest.mark.parametrize("generator", ["spectral", "diamond_square"])
def test_walls_beyond_the_relief_carry_its_edge_profiles(generator):
    """The walls above the insertion plane (the overhang) carry the buffer's flat
    profile, the relief at z = 0, and the walls below the outlet plane (the tail) the
    relief's profile at z = -L.  Both generators tile along the flow; the relief of the
    other end wrapped round there once put a wall step 0.4 mm above the inserted layers,
    which the continuity density read as a stretch of the fluid passing under it (down
    to -8 % in the held zone of a rough stable case)."""
    base = _tiny(rough=True)
    cfg = dict(base.config, density={"model": "continuity"},
               fracture=dict(base.config["fracture"], generator=generator))
    sc = scene_from_dict(cfg)
    ps = sc.particles()
    sol = ps.x[ps.phase == SOLID]
    field, dx, top, length = sc.fracture["field"], 4e-4, sc.fracture["z_top"], 6e-3
    layer = np.round(sol[:, 2] / dx - 0.5).astype(int)
    col = np.round(sol[:, 0] / dx - 0.5).astype(int)
    xs = (np.arange(col.max() + 1) + 0.5) * dx

    def lower_wall_top(k):
        """Per column, the highest solid of wall 0 (below the widest gap) in layer k."""
        out = []
        for c in range(len(xs)):
            y = np.sort(sol[(layer == k) & (col == c), 1])
            out.append(y[np.argmax(np.diff(y))])
        return np.array(out)

    def expected(z):
        return (np.ceil(field(xs, np.full(len(xs), z)) / dx - 0.5 - 1e-9) - 0.5) * dx

    over = np.unique(layer[sol[:, 2] > top])
    tail = np.unique(layer[sol[:, 2] < -length])
    assert len(over) and len(tail)
    assert not np.allclose(expected(0.0), expected(-length))   # the ends differ
    for k in over:
        assert np.allclose(lower_wall_top(k), expected(0.0)), k
    for k in tail:
        assert np.allclose(lower_wall_top(k), expected(-length)), k


def test_the_walls_overhang_the_inlet_with_the_continuity_density():
    """With the continuity density the walls go on h (rounded up to dx) above the
    insertion plane; the fracture below, the inlet and every solid there are unchanged;
    with the summation density nothing is added."""
    plain = _tiny(rough=True)
    cont = scene_from_dict(dict(plain.config, density={"model": "continuity"}))
    a, b = plain.particles(), cont.particles()
    sa, sb = a.x[a.phase == SOLID], b.x[b.phase == SOLID]
    top = plain.fracture["z_top"]
    assert cont.fracture["z_top"] == top
    h, dx = plain.h, 4e-4
    assert sa[:, 2].max() == pytest.approx(top - 0.5 * dx)       # cell centres
    assert sb[:, 2].max() == pytest.approx(top - 0.5 * dx + math.ceil(h / dx - 1e-9) * dx)
    below = sb[sb[:, 2] <= top + 1e-12]
    key = np.lexsort(sa.T)
    assert np.array_equal(sa[key], below[np.lexsort(below.T)])
    assert cont.fracture["inlet"].top == plain.fracture["inlet"].top
    # stated as given: None keeps meaning h with the continuity density
    assert "overhang" not in cont.resolved_toml()

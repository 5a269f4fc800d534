"""The model's defaults, as docs/model.md states them, in the components and in the NumPy
reference alike: a changed default would otherwise pass the compiled-against-reference
comparisons, which read the same component."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import numpy as np
import pytest

import pysph_frac as pf
import pysph_frac._reference as ref

MODEL_MD = Path(__file__).resolve().parents[1] / "docs" / "model.md"

#: docs/model.md §2 (Tait) and §8 (time step): the paper's values
GAMMA, RHO0 = 7.0, 1000.0
C_A, C_NU, C_F, K = 0.25, 0.125, 0.25, 3.0


def test_docs_state_these_values():
    if not MODEL_MD.exists():
        pytest.skip("docs/ not available (installed package only)")
    text = MODEL_MD.read_text(encoding="utf-8")
    assert re.search(r"γ = 7\b", text)
    assert "C_a = 0.25, C_ν = 0.125, C_f = 0.25" in text


def test_component_defaults_are_the_model_values():
    t = pf.Tait()
    assert (t.gamma, t.rho0) == (GAMMA, RHO0)
    i = pf.ModifiedVelocityVerlet()
    assert (i.cfl_acoustic, i.cfl_viscous, i.cfl_force, i.h_scale, i.safety) == (
        C_A, C_NU, C_F, K, 1.0)
    assert inspect.signature(ref.tait_pressure).parameters["gamma"].default == GAMMA


def test_reference_time_step_uses_the_model_values():
    h, c, mu, rho0 = 6.8e-4, 2.5, 1.296e-3, RHO0
    a = np.array([[3.0, 0.0, 4.0]])           # |a| = 5 m/s^2
    v = np.array([[0.0, 1.0, 0.0]])           # |v| = 1 m/s
    lim = ref.timestep_limits(h, c, mu, rho0, a, v)
    assert lim["acoustic"] == pytest.approx(C_A * h / (K * (c + 1.0)), rel=1e-12)
    assert lim["viscous"] == pytest.approx(C_NU * rho0 * h * h / (K * K * mu), rel=1e-12)
    assert lim["acceleration"] == pytest.approx(C_F * np.sqrt(h / (K * 5.0)), rel=1e-12)

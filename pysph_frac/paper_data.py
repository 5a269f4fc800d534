"""The numbers of the paper that the study compares with, transcribed once.

Shigorina, Tartakovsky & Kordilla (2019), "Investigation of gravity-driven infiltration
instabilities in smooth and rough fractures using a pairwise-force smoothed particle
hydrodynamics model", Vadose Zone J. 18:180115, doi:10.2136/vzj2018.08.0159: its
set-up, Tables 1 and 2, the power-law exponents and the fingertip lengths of Fig 8, and
the experiment it compares with (Nicholl & Glass 2005).  The sweep tables and the plots
read them from here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

# Table 1 (mean front velocity v_mean, m/s, and its standard deviation over 20 sections;
# m/s, see docs/model.md §11) and Table 2 (q = Q/(b d), m/s; v* = v_mean/b, 1/s), for the
# 10 x 30 cm fracture with b = 2 mm; rough walls: Hurst exponent 0.75, D = 10 or 20 mm.
# Transcribed from the paper's tables.
PAPER_SETUP: dict[str, float] = {"aperture_m": 2.0e-3, "width_m": 0.1, "length_m": 0.3,
                                 "rho_kg_m3": 1000.0, "g_m_s2": 9.81, "mu_Pa_s": 1.296e-3}
PAPER_TABLE1: dict[str, Any] = {
    "Q": (4e-6, 8e-6, 2e-5, 4e-5, 6e-5, 1e-4, 3e-4, 5e-4, 8e-4),
    "smooth": {"v_mean": (0.15, 0.25, 0.41, 0.55, 0.69, 0.89, 1.63, 2.53, 3.69),
               "sd": (0.0346, 0.0813, 0.0291, 0.0154, 0.0035, 0.0023, 0.0021, 0.0020, 0.0020)},
    "D10": {"v_mean": (0.13, 0.21, 0.36, 0.50, 0.61, 0.71, 1.55, 2.50, 3.60),
            "sd": (0.0368, 0.0927, 0.0433, 0.0251, 0.0047, 0.0036, 0.0033, 0.0030, 0.0030)},
    "D20": {"v_mean": (0.12, 0.23, 0.32, 0.43, 0.53, 0.65, 1.45, 2.41, 3.50),
            "sd": (0.0387, 0.0956, 0.0477, 0.0339, 0.0075, 0.0061, 0.0039, 0.0032, 0.0031)},
}
# Table 2, simulated columns (same row order as Table 1; q = 2.53 is the paper's value for
# Q = 5.06e-4 m^3/s).
PAPER_TABLE2: dict[str, Any] = {
    "Q": PAPER_TABLE1["Q"],
    "q": (0.02, 0.04, 0.10, 0.20, 0.30, 0.50, 1.50, 2.53, 4.00),
    "smooth": (76.0, 120.0, 240.0, 270.0, 340.0, 450.0, 820.0, 1300.0, 1900.0),
    "D10": (64.0, 120.0, 180.0, 250.0, 300.0, 360.0, 780.0, 1200.0, 1800.0),
    "D20": (60.0, 110.0, 160.0, 210.0, 280.0, 330.0, 730.0, 1200.0, 1800.0),
}
# Table 2, experimental columns: Nicholl & Glass (2005, Fig 27), textured-glass cell
# 30 x 60 cm, b = 0.2255 mm; q (m/s) and finger velocity normalised by the aperture (1/s).
NICHOLL_GLASS_2005: dict[str, Any] = {
    "aperture_m": 0.2255e-3,
    "q": (1.7e-5, 3.7e-5, 7.4e-5, 1.7e-4, 3.7e-4, 7.4e-4, 9.9e-4, 1.48e-3, 2.46e-3),
    "vf_star": (7.39, 9.24, 13.3, 20.7, 29.6, 37.0, 48.0, 59.1, 81.3),
}
# The exponents p of v* = C q^p stated in the paper's text (Fig 7 shows lines p = 0.5, 0.53).
# Note: a log-log least-squares fit of Table 2 itself gives p = 0.58 (smooth), 0.59 (D10),
# 0.61 (D20) and 0.48 (experiment).
PAPER_POWER_LAW: dict[str, Any] = {"simulation": (0.50, 0.55), "experiment": 0.48}
#: stagnant fingertip lengths of Fig 8 [m] (Eq 32) and the exponent of Eq 36
PAPER_TIP = {"L_bar_sim_m": 0.010, "L_bar_exp_m": 0.0285, "eps": 0.1}

_PAPER_ALIASES = {"smooth": "smooth", "d10": "D10", "d20": "D20", "rough_d10": "D10",
                  "rough_d20": "D20"}


def paper_column(label: str, mapping: Mapping[str, str] | None = None) -> str | None:
    """The paper's column ("smooth", "D10", "D20") for a sweep column label, or None.

    Parameters
    ----------
    label : str
        Column label (the roughness label, e.g. "smooth", "D10", "rough_D20").
    mapping : mapping, optional
        Explicit label -> paper column (the sweep's ``table.paper``).
    """
    if mapping and label in mapping:
        return str(mapping[label])
    return _PAPER_ALIASES.get(label.lower())


__all__ = ["PAPER_SETUP", "PAPER_TABLE1", "PAPER_TABLE2", "NICHOLL_GLASS_2005",
           "PAPER_POWER_LAW", "PAPER_TIP", "paper_column"]

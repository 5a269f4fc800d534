"""Hydraulics of a parallel-plate fracture: the quantities that say which regime a flow
is in (Eqs 22-27 of Shigorina et al. 2019).

The saturated conductivity K_s = rho g b^2 / (12 mu), the critical injection rate
Q_crit = K_s cos(phi) b d above which the front is stable, the specific discharge
q = Q/(b d), and the velocity normalisations of the front analysis.  The fracture
builder, the scene's stability lines and the front analysis all read them from here.
"""

from __future__ import annotations

import math

import numpy as np


def specific_discharge(Q: float | np.ndarray, b: float, d: float) -> float | np.ndarray:
    r"""Specific discharge (Eq 26), :math:`q = Q/(b d)` [m/s].

    Parameters
    ----------
    Q : float or ndarray
        Volumetric injection rate [m³/s].
    b : float
        Aperture [m].
    d : float
        Fracture width [m].
    """
    return np.asarray(Q, dtype=float) / (b * d) if np.ndim(Q) else float(Q) / (b * d)


def saturated_conductivity(b: float, rho: float = 1000.0, g: float = 9.81,
                           mu: float = 1.296e-3) -> float:
    r"""Saturated hydraulic conductivity of a parallel-plate fracture (Eq 23) [m/s].

    .. math:: K_s = \frac{k\rho g}{\mu} = \frac{\rho g b^2}{12\mu}, \qquad k = \frac{b^2}{12}

    Parameters
    ----------
    b : float
        Aperture [m].
    rho : float
        Density [kg/m³].
    g : float
        Gravitational acceleration [m/s²].
    mu : float
        Dynamic viscosity [Pa s].

    Returns
    -------
    float
        K_s [m/s]; 2.52 m/s for b = 2 mm and water (docs/model.md §9).
    """
    return rho * g * b * b / (12.0 * mu)


def critical_flux(b: float, d: float, rho: float = 1000.0, g: float = 9.81,
                  mu: float = 1.296e-3, phi: float = 0.0) -> float:
    r"""Injection rate at the stability limit of Eq 22 [m³/s].

    .. math:: Q_{crit} = K_s \cos\varphi \; b\, d

    Parameters
    ----------
    b, d : float
        Aperture and width [m].
    rho, g, mu : float
        Density [kg/m³], gravity [m/s²], viscosity [Pa s].
    phi : float, default 0
        Inclination of the fracture from the vertical [rad].

    Returns
    -------
    float
        Q_crit [m³/s]; 5.05e-4 m³/s for the paper's set-up (b = 2 mm, d = 0.1 m).
    """
    return saturated_conductivity(b, rho, g, mu) * math.cos(phi) * b * d


def is_stable(q: float | np.ndarray, Ks: float, phi: float = 0.0) -> bool | np.ndarray:
    r"""Whether the front is gravitationally stable (Eq 22).

    Unstable if :math:`q < K_s\cos\varphi`; returns ``q >= K_s cos(phi)``.

    Parameters
    ----------
    q : float or ndarray
        Specific discharge [m/s] (Eq 26).
    Ks : float
        Saturated conductivity [m/s] (Eq 23).
    phi : float, default 0
        Inclination from the vertical [rad].
    """
    res = np.asarray(q, dtype=float) >= Ks * math.cos(phi)
    return bool(res) if res.ndim == 0 else res


def normalised_velocity(v: float | np.ndarray, b: float) -> float | np.ndarray:
    r"""Aperture-normalised velocity (Eq 27), :math:`v^* = \bar v / b` [1/s].

    Parameters
    ----------
    v : float or ndarray
        Mean front (or finger) velocity [m/s].
    b : float
        Aperture [m].
    """
    return np.asarray(v, dtype=float) / b if np.ndim(v) else float(v) / b


def scaled_velocity(v: float | np.ndarray, Ks: float, phi: float = 0.0,
                    kr: float = 1.0) -> float | np.ndarray:
    r"""Scaled fingertip velocity of Eq 35, :math:`\hat v = v/(K_s k_r \cos\varphi)` [-].

    Parameters
    ----------
    v : float or ndarray
        Fingertip velocity [m/s].
    Ks : float
        Saturated conductivity [m/s].
    phi : float, default 0
        Inclination from the vertical [rad].
    kr : float, default 1
        Relative permeability of the (saturated) tip.
    """
    den = Ks * kr * math.cos(phi)
    return np.asarray(v, dtype=float) / den if np.ndim(v) else float(v) / den


__all__ = ["specific_discharge", "saturated_conductivity", "critical_flux", "is_stable",
           "normalised_velocity", "scaled_velocity"]

"""Post-processing: mechanical stress and surface tension, front tracking, fingers."""

from .fingers import Fingertip, fingertips, fluid_clusters, tip_length_eq35, tip_length_model
from .front import (
    FrontStatistics,
    PowerLawFit,
    critical_flux,
    front_depths,
    front_statistics,
    is_stable,
    load_front_csv,
    normalised_velocity,
    power_law_fit,
    saturated_conductivity,
    scaled_velocity,
    section_velocities,
    specific_discharge,
)
from .stress import droplet_state, pair_virial, particle_pressure, slab_surface_tension

__all__ = [
    "FrontStatistics", "FrontTracker", "PowerLawFit", "critical_flux", "front_depths",
    "front_statistics", "is_stable", "load_front_csv", "normalised_velocity", "power_law_fit",
    "saturated_conductivity", "scaled_velocity", "section_velocities", "specific_discharge",
    "Fingertip", "fingertips", "fluid_clusters", "tip_length_eq35", "tip_length_model",
    "droplet_state", "pair_virial", "particle_pressure", "slab_surface_tension",
]


def __getattr__(name: str):
    # FrontTracker is a reporter (pysph_frac.reporters); kept importable from here
    if name == "FrontTracker":
        from ..reporters import FrontTracker

        return FrontTracker
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""Post-processing: mechanical stress, surface tension, droplet shape and contact angle."""

from .stress import (
    droplet_state,
    pair_virial,
    particle_pressure,
    slab_surface_tension,
)

__all__ = ["pair_virial", "particle_pressure", "slab_surface_tension", "droplet_state"]

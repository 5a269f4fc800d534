"""Geometry builders: particle lattices, wall particles and self-affine rough surfaces.

Pure NumPy/SciPy; all lengths in metres. See :mod:`.lattice`, :mod:`.walls` and :mod:`.rough`.
"""

from .lattice import (
    box_lattice,
    remove_overlap,
    sphere_lattice,
    spherical_cap_lattice,
    spherical_cap_params,
)
from .rough import (
    HeightField,
    diamond_square,
    diamond_square_expected_rms,
    measure_hurst,
    spectral_surface,
)
from .walls import (
    heightfield_wall,
    n_wall_layers,
    parallel_plates,
    rough_fracture_fluid,
    rough_fracture_walls,
)

__all__ = [
    "HeightField",
    "box_lattice",
    "diamond_square",
    "diamond_square_expected_rms",
    "heightfield_wall",
    "measure_hurst",
    "n_wall_layers",
    "parallel_plates",
    "remove_overlap",
    "rough_fracture_fluid",
    "rough_fracture_walls",
    "spectral_surface",
    "sphere_lattice",
    "spherical_cap_lattice",
    "spherical_cap_params",
]

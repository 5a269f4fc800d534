# cython: language_level=3
"""Compiled core of pysph_frac: neighbour search, SPH pair loops, integration.

One extension module assembled from .pxi includes (see ARCHITECTURE.md).  Every
loop here has a slow NumPy twin in ``pysph_frac._reference`` used by the tests.
"""

from libc.math cimport pow

include "omp_compat.pxi"
include "kernels.pxi"
include "nnps.pxi"
include "sph.pxi"
include "integrate.pxi"

# OpenMP shim: the module builds and runs serially when the compiler has no OpenMP.
# Cython's prange compiles without -fopenmp (it simply runs serially); only direct
# omp_* calls need this guard.
cdef extern from *:
    """
    #ifdef _OPENMP
      #include <omp.h>
      #define PSF_OPENMP 1
    #else
      #define PSF_OPENMP 0
      static int omp_get_max_threads(void) { return 1; }
    #endif
    """
    bint PSF_OPENMP
    int omp_get_max_threads() noexcept nogil


def openmp_enabled():
    """True if the compiled core was built with OpenMP."""
    return bool(PSF_OPENMP)


def max_threads():
    """Threads OpenMP would use by default (honours OMP_NUM_THREADS); 1 without OpenMP."""
    return int(omp_get_max_threads())

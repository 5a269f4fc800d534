# The modified velocity-Verlet of Eq 20 (LAMMPS fix sph), over the moving particles.


def verlet_predict(double[:, ::1] x, double[:, ::1] v, double[:, ::1] a,
                   double[:, ::1] vest, int[::1] idx, double dt, int n_threads=1):
    """Eq 20a-c: v <- v + dt/2 a (half step), vest <- v(t) + dt a, x <- x + dt v_half."""
    cdef Py_ssize_t q
    cdef int i, c
    cdef double vh
    with nogil:
        for q in prange(idx.shape[0], num_threads=n_threads, schedule="static"):
            i = idx[q]
            for c in range(3):
                vest[i, c] = v[i, c] + dt * a[i, c]
                vh = v[i, c] + 0.5 * dt * a[i, c]
                v[i, c] = vh
                x[i, c] = x[i, c] + dt * vh


def verlet_correct(double[:, ::1] v, double[:, ::1] a, int[::1] idx, double dt,
                   int n_threads=1):
    """Eq 20d: v(t+dt) = v(t+dt/2) + dt/2 a(t+dt)."""
    cdef Py_ssize_t q
    cdef int i, c
    with nogil:
        for q in prange(idx.shape[0], num_threads=n_threads, schedule="static"):
            i = idx[q]
            for c in range(3):
                v[i, c] = v[i, c] + 0.5 * dt * a[i, c]

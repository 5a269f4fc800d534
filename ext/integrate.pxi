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


def state_extrema(double[:, ::1] x, double[:, ::1] v, double[:, ::1] a, double[::1] rho,
                  int[::1] idx):
    """One pass over the particles `idx` for the time-step limits and the health checks.

    Returns (max |v|, max |a|, max rho, n_bad): n_bad counts the particles with a
    non-finite x, v or rho; a non-finite v or a makes its maximum NaN (so the time
    step does too, as a NumPy maximum would).  Serial: the result is exact and
    does not depend on the thread count.
    """
    cdef Py_ssize_t q
    cdef int i, c
    cdef double v2, a2, vmax2 = 0.0, amax2 = 0.0, rmax = -INFINITY, t
    cdef long long bad = 0
    cdef bint vnan = False, anan = False, b
    with nogil:
        for q in range(idx.shape[0]):
            i = idx[q]
            v2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
            a2 = a[i, 0] * a[i, 0] + a[i, 1] * a[i, 1] + a[i, 2] * a[i, 2]
            b = not (rho[i] - rho[i] == 0.0)
            for c in range(3):
                t = x[i, c]
                if not (t - t == 0.0):
                    b = True
                t = v[i, c]
                if not (t - t == 0.0):
                    b = True
            if v2 != v2:
                vnan = True
            elif v2 > vmax2:
                vmax2 = v2
            if a2 != a2:
                anan = True
            elif a2 > amax2:
                amax2 = a2
            if rho[i] > rmax:
                rmax = rho[i]
            if b:
                bad += 1
    return (float("nan") if vnan else sqrt(vmax2), float("nan") if anan else sqrt(amax2),
            rmax, bad)

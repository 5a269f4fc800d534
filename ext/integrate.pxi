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


cdef enum:
    EXTREMA_CHUNKS = 32   # fixed, so the chunks do not depend on the thread count


cdef void extrema_chunk(const double* x, const double* v, const double* a,
                        const double* rho, const int* idx, Py_ssize_t q0, Py_ssize_t q1,
                        double* out) noexcept nogil:
    """out = (max |v|^2, max |a|^2, max rho, n_bad, v NaN, a NaN) over idx[q0:q1]."""
    cdef Py_ssize_t q
    cdef int i, c
    cdef double v2, a2, vmax2 = 0.0, amax2 = 0.0, rmax = -INFINITY, t
    cdef double bad = 0.0, vnan = 0.0, anan = 0.0
    cdef bint b
    for q in range(q0, q1):
        i = idx[q]
        v2 = v[3 * i] * v[3 * i] + v[3 * i + 1] * v[3 * i + 1] + v[3 * i + 2] * v[3 * i + 2]
        a2 = a[3 * i] * a[3 * i] + a[3 * i + 1] * a[3 * i + 1] + a[3 * i + 2] * a[3 * i + 2]
        b = not (rho[i] - rho[i] == 0.0)
        for c in range(3):
            t = x[3 * i + c]
            if not (t - t == 0.0):
                b = True
            t = v[3 * i + c]
            if not (t - t == 0.0):
                b = True
        if v2 != v2:
            vnan = 1.0
        elif v2 > vmax2:
            vmax2 = v2
        if a2 != a2:
            anan = 1.0
        elif a2 > amax2:
            amax2 = a2
        if rho[i] > rmax:
            rmax = rho[i]
        if b:
            bad += 1.0
    out[0] = vmax2
    out[1] = amax2
    out[2] = rmax
    out[3] = bad
    out[4] = vnan
    out[5] = anan


def state_extrema(double[:, ::1] x, double[:, ::1] v, double[:, ::1] a, double[::1] rho,
                  int[::1] idx, int n_threads=1):
    """One pass over the particles `idx` for the time-step limits and the health checks.

    Returns (max |v|, max |a|, max rho, n_bad): n_bad counts the particles with a
    non-finite x, v or rho; a non-finite v or a makes its maximum NaN (so the time
    step does too, as a NumPy maximum would).  Maxima and counts are exact, so the
    result does not depend on the thread count (the chunks are fixed in any case).
    """
    cdef Py_ssize_t nq = idx.shape[0], t, q0, q1
    cdef double part[EXTREMA_CHUNKS][6]
    cdef double vmax2 = 0.0, amax2 = 0.0, rmax = -INFINITY
    cdef long long bad = 0
    cdef bint vnan = False, anan = False
    if nq == 0:
        return 0.0, 0.0, -INFINITY, 0
    cdef const double* xp = &x[0, 0]
    cdef const double* vp = &v[0, 0]
    cdef const double* ap = &a[0, 0]
    with nogil:
        for t in prange(EXTREMA_CHUNKS, num_threads=n_threads, schedule="static"):
            q0 = (t * nq) // EXTREMA_CHUNKS
            q1 = ((t + 1) * nq) // EXTREMA_CHUNKS
            extrema_chunk(xp, vp, ap, &rho[0], &idx[0], q0, q1, &part[t][0])
    for t in range(EXTREMA_CHUNKS):
        vmax2 = part[t][0] if part[t][0] > vmax2 else vmax2
        amax2 = part[t][1] if part[t][1] > amax2 else amax2
        rmax = part[t][2] if part[t][2] > rmax else rmax
        bad += <long long>part[t][3]
        vnan = vnan or part[t][4] != 0.0
        anan = anan or part[t][5] != 0.0
    return (float("nan") if vnan else sqrt(vmax2), float("nan") if anan else sqrt(amax2),
            rmax, bad)


def continuity_predict(double[::1] rho, double[::1] drho, int[::1] idx, double dt,
                       int n_threads=1):
    """The Verlet continuity density's predictor: rho <- rho + dt drho over idx."""
    cdef Py_ssize_t q
    cdef int i
    with nogil:
        for q in prange(idx.shape[0], num_threads=n_threads, schedule="static"):
            i = idx[q]
            rho[i] = rho[i] + dt * drho[i]


def continuity_correct(double[::1] rho, double[::1] drho, double[::1] new, jump,
                       int[::1] idx, double dt, int n_threads=1):
    """The Verlet continuity density's corrector over idx: rho <- rho + dt/2 (new -
    jump - drho) (jump: the wall's rate jumps, or None), then drho <- new."""
    cdef Py_ssize_t q
    cdef int i
    cdef double half_dt = 0.5 * dt, end
    cdef double[::1] jv
    cdef const double* jp = NULL
    if jump is not None:
        jv = jump
        jp = &jv[0]
    with nogil:
        for q in prange(idx.shape[0], num_threads=n_threads, schedule="static"):
            i = idx[q]
            end = new[i] if jp == NULL else new[i] - jp[i]
            rho[i] = rho[i] + half_dt * (end - drho[i])
            drho[i] = new[i]

# The SPH pair loops: summation density, phase number densities and colour
# gradient (walls), and the momentum equation.  All are gather loops over the CSR
# list: particle i sums its own row, so the result is bitwise independent of the
# thread count.  Each row is a cdef function so its scratch arrays are private to
# the thread (C arrays declared in a prange body would be shared).


cdef inline double pair_r2(const double[:, ::1] x, int i, int j, const BoxC* box,
                           double* d) noexcept nogil:
    d[0] = x[i, 0] - x[j, 0]
    d[1] = x[i, 1] - x[j, 1]
    d[2] = x[i, 2] - x[j, 2]
    min_image(box, d)
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2]


cdef double density_row(int i, const double[:, ::1] x, const double[::1] m,
                        const long long[::1] offs, const int[::1] nb, Py_ssize_t q,
                        const KernelC* kp, const BoxC* box) noexcept nogil:
    cdef double s = 0.0, r2, h2 = kp.h * kp.h
    cdef double d[3]
    cdef Py_ssize_t k
    cdef int j
    for k in range(offs[q], offs[q + 1]):
        j = nb[k]
        r2 = pair_r2(x, i, j, box, d)
        if r2 < h2:
            s += m[j] * kernel_w(kp, sqrt(r2))
    return s


def summation_density(double[:, ::1] x, double[::1] m, int[::1] query,
                      long long[::1] offs, int[::1] nb, CKernel kernel, CBox box,
                      double[::1] rho, double[::1] base=None, bint include_self=True,
                      int n_threads=1):
    """rho[i] = base[q] + m_i W(0) [if include_self] + sum_j m_j W(r_ij)  (Eq 6).

    `base` (per row) carries a constant part, e.g. the solid-solid sum of a fixed
    wall particle, which never changes and is computed once.
    """
    cdef Py_ssize_t nq = query.shape[0], q
    cdef int i
    cdef double s, w0
    cdef bint has_base = base is not None
    cdef const KernelC* kp = &kernel.k
    w0 = kernel_w(kp, 0.0)
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = query[q]
            s = density_row(i, x, m, offs, nb, q, kp, &box.b)
            if include_self:
                s = s + m[i] * w0
            if has_base:
                s = s + base[q]
            rho[i] = s


cdef void phase_row(int i, Py_ssize_t q, const double[:, ::1] x, const double[::1] m,
                    const double[::1] rho, const signed char[::1] phase,
                    const long long[::1] offs, const int[::1] nb, const KernelC* kp,
                    const BoxC* box, double[::1] n_f, double[::1] n_s,
                    double[:, ::1] grad_c, int grad_phase) noexcept nogil:
    cdef double sf = 0.0, ss = 0.0, gx = 0.0, gy = 0.0, gz = 0.0
    cdef double r2, r, fr, h2 = kp.h * kp.h, w0 = kernel_w(kp, 0.0)
    cdef double d[3]
    cdef Py_ssize_t k
    cdef int j
    if phase[i] == 0:
        sf = w0
    else:
        ss = w0
    for k in range(offs[q], offs[q + 1]):
        j = nb[k]
        r2 = pair_r2(x, i, j, box, d)
        if r2 >= h2:
            continue
        r = sqrt(r2)
        if phase[j] == 0:
            sf += kernel_w(kp, r)
        else:
            ss += kernel_w(kp, r)
        if phase[j] == grad_phase:
            fr = kernel_fr(kp, r) * m[j] / rho[j]
            gx += fr * d[0]
            gy += fr * d[1]
            gz += fr * d[2]
    n_f[q] = sf
    n_s[q] = ss
    grad_c[q, 0] = gx
    grad_c[q, 1] = gy
    grad_c[q, 2] = gz


def phase_densities(double[:, ::1] x, double[::1] m, double[::1] rho,
                    signed char[::1] phase, int[::1] query, long long[::1] offs,
                    int[::1] nb, CKernel kernel, CBox box, double[::1] n_f,
                    double[::1] n_s, double[:, ::1] grad_c, int n_threads=1,
                    int grad_phase=0):
    """Per row q: n_f, n_s (Eq 12, self included) and a colour gradient (Eq 17-18).

    grad_c[q] = sum_{j of phase grad_phase} (m_j/rho_j) grad_i W(r_ij) (0: the fluid
    colour of Eq 18; 1: the solid colour); outputs are indexed by row.
    """
    cdef Py_ssize_t nq = query.shape[0], q
    cdef const KernelC* kp = &kernel.k
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            phase_row(query[q], q, x, m, rho, phase, offs, nb, kp, &box.b, n_f, n_s, grad_c,
                      grad_phase)


def tait_pressure(double[::1] rho, int[::1] idx, double rho0, double c, double gamma,
                  double[::1] p, double p_min=-INFINITY, int n_threads=1):
    """P = (c^2 rho0 / gamma) [(rho/rho0)^gamma - 1]  (Eq 7), clamped below at p_min."""
    cdef Py_ssize_t q
    cdef int i
    cdef double B = c * c * rho0 / gamma, inv = 1.0 / rho0, val
    with nogil:
        for q in prange(idx.shape[0], num_threads=n_threads, schedule="static"):
            i = idx[q]
            val = B * (pow(rho[i] * inv, gamma) - 1.0)
            if val < p_min:
                val = p_min
            p[i] = val


def linear_pressure(double[::1] rho, int[::1] idx, double rho0, double c,
                    double[::1] p, double p_min=-INFINITY, int n_threads=1):
    """P = c^2 (rho - rho0), clamped below at p_min."""
    cdef Py_ssize_t q
    cdef int i
    cdef double c2 = c * c, val
    with nogil:
        for q in prange(idx.shape[0], num_threads=n_threads, schedule="static"):
            i = idx[q]
            val = c2 * (rho[i] - rho0)
            if val < p_min:
                val = p_min
            p[i] = val


cdef long long accel_row(int i, Py_ssize_t q, const double[:, ::1] x,
                         const double[:, ::1] vest, const double[::1] rho,
                         const double[::1] p, const double[::1] m,
                         const signed char[::1] phase, const long long[::1] offs,
                         const int[::1] nb, const KernelC* kp, const BoxC* box,
                         double two_mu, bint do_visc, const ForceC* fp, bint do_pf,
                         double* out) noexcept nogil:
    cdef double h2 = kp.h * kp.h, r2, r, fr, cp, cv, cf
    cdef double ax = 0.0, ay = 0.0, az = 0.0
    cdef double rhoi = rho[i]
    cdef double pri = p[i] / (rhoi * rhoi)
    cdef double inv_mi = 1.0 / m[i]
    cdef double vix = vest[i, 0], viy = vest[i, 1], viz = vest[i, 2]
    cdef double d[3]
    cdef int pi = phase[i], j
    cdef Py_ssize_t k
    cdef long long npairs = 0
    for k in range(offs[q], offs[q + 1]):
        j = nb[k]
        r2 = pair_r2(x, i, j, box, d)
        if r2 >= h2:
            continue
        npairs += 1
        r = sqrt(r2)
        fr = kernel_fr(kp, r)
        # pressure: -m_j (P_i/rho_i^2 + P_j/rho_j^2) grad_i W,  grad_i W = fr * r_ij
        cp = -m[j] * (pri + p[j] / (rho[j] * rho[j])) * fr
        ax += cp * d[0]
        ay += cp * d[1]
        az += cp * d[2]
        if do_visc:
            # Morris (1997): m_j (mu_i + mu_j)/(rho_i rho_j) (1/r) dW/dr  v_ij
            cv = m[j] * two_mu / (rhoi * rho[j]) * fr
            ax += cv * (vix - vest[j, 0])
            ay += cv * (viy - vest[j, 1])
            az += cv * (viz - vest[j, 2])
        if do_pf and r > 0.0:
            # pairwise force (Eq 11): s_ij shape(r) r_ij / r, per unit mass of i
            cf = fp.s[pi][phase[j]] * force_shape(fp, r) / r * inv_mi
            ax += cf * d[0]
            ay += cf * d[1]
            az += cf * d[2]
    out[0] = ax
    out[1] = ay
    out[2] = az
    return npairs


cdef long long accel_row_to(int i, Py_ssize_t q, const double[:, ::1] x,
                            const double[:, ::1] vest, const double[::1] rho,
                            const double[::1] p, const double[::1] m,
                            const signed char[::1] phase, const long long[::1] offs,
                            const int[::1] nb, const KernelC* kp, const BoxC* box,
                            double two_mu, bint do_visc, const ForceC* fp, bint do_pf,
                            double gx, double gy, double gz,
                            double[:, ::1] acc) noexcept nogil:
    cdef double out[3]
    cdef long long n = accel_row(i, q, x, vest, rho, p, m, phase, offs, nb, kp, box,
                                 two_mu, do_visc, fp, do_pf, out)
    acc[i, 0] = out[0] + gx
    acc[i, 1] = out[1] + gy
    acc[i, 2] = out[2] + gz
    return n


def accelerations(double[:, ::1] x, double[:, ::1] vest, double[::1] rho, double[::1] p,
                  double[::1] m, signed char[::1] phase, int[::1] query,
                  long long[::1] offs, int[::1] nb, CKernel kernel, CBox box,
                  double mu, CForce force, g, double[:, ::1] acc, int n_threads=1):
    """Eq 5 for the particles in `query`: pressure + Morris viscosity + pairwise force + g.

    Terms a scene does not declare are not evaluated: mu == 0 skips viscosity,
    force None skips the pairwise force.  Returns the number of pairs with r < h.
    """
    cdef Py_ssize_t nq = query.shape[0], q
    cdef double gx = g[0], gy = g[1], gz = g[2]
    cdef bint do_visc = mu > 0.0
    cdef bint do_pf = force is not None and force.f.kind != F_NONE
    cdef const KernelC* kp = &kernel.k
    cdef ForceC fdummy
    fdummy.kind = F_NONE
    cdef const ForceC* fp = &fdummy
    if do_pf:
        fp = &force.f
    cdef long long npairs = 0
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            npairs += accel_row_to(query[q], q, x, vest, rho, p, m, phase, offs, nb, kp,
                                   &box.b, 2.0 * mu, do_visc, fp, do_pf, gx, gy, gz, acc)
    return npairs

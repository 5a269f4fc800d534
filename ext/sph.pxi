# The SPH pair loops: summation density, phase number densities and colour
# gradient (walls), and the momentum equation.  All are gather loops over the CSR
# list: particle i sums its own row, so the result is bitwise independent of the
# thread count.  Each row is a cdef function on raw pointers, so its scratch
# arrays are private to the thread (C arrays declared in a prange body would be
# shared) and no memoryview struct is copied per pair.


cdef inline double pair_r2(const double* x, int i, int j, const BoxC* box,
                           double* d) noexcept nogil:
    d[0] = x[3 * i] - x[3 * j]
    d[1] = x[3 * i + 1] - x[3 * j + 1]
    d[2] = x[3 * i + 2] - x[3 * j + 2]
    min_image(box, d)
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2]


cdef inline const double* vec_ptr(double[:, ::1] a):
    return &a[0, 0] if a.shape[0] > 0 else NULL


cdef inline const double* sca_ptr(double[::1] a):
    return &a[0] if a.shape[0] > 0 else NULL


cdef double density_row(int i, const double* x, const double* m, long long k0,
                        long long k1, const int* nb, const KernelC* kp,
                        const BoxC* box) noexcept nogil:
    cdef double s = 0.0, r2, h2 = kp.h * kp.h
    cdef double d[3]
    cdef long long k
    cdef int j
    for k in range(k0, k1):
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
    cdef const double* xp = vec_ptr(x)
    cdef const double* mp = sca_ptr(m)
    cdef const int* nbp = &nb[0] if nb.shape[0] > 0 else NULL
    w0 = kernel_w(kp, 0.0)
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = query[q]
            s = density_row(i, xp, mp, offs[q], offs[q + 1], nbp, kp, &box.b)
            if include_self:
                s = s + mp[i] * w0
            if has_base:
                s = s + base[q]
            rho[i] = s


cdef void phase_row(int i, Py_ssize_t q, const double* x, const double* m,
                    const double* rho, const signed char* phase, long long k0, long long k1,
                    const int* nb, const KernelC* kp, const BoxC* box, double* n_f,
                    double* n_s, double* grad_c, int grad_phase) noexcept nogil:
    cdef double sf = 0.0, ss = 0.0, gx = 0.0, gy = 0.0, gz = 0.0
    cdef double r2, r, fr, h2 = kp.h * kp.h, w0 = kernel_w(kp, 0.0)
    cdef double d[3]
    cdef long long k
    cdef int j
    if phase[i] == 0:
        sf = w0
    else:
        ss = w0
    for k in range(k0, k1):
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
    grad_c[3 * q] = gx
    grad_c[3 * q + 1] = gy
    grad_c[3 * q + 2] = gz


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
    if nq == 0:
        return
    cdef const KernelC* kp = &kernel.k
    cdef const double* xp = vec_ptr(x)
    cdef const double* mp = sca_ptr(m)
    cdef const double* rp = sca_ptr(rho)
    cdef const signed char* php = &phase[0]
    cdef const int* nbp = &nb[0] if nb.shape[0] > 0 else NULL
    cdef double* nfp = &n_f[0]
    cdef double* nsp = &n_s[0]
    cdef double* gp = &grad_c[0, 0]
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            phase_row(query[q], q, xp, mp, rp, php, offs[q], offs[q + 1], nbp, kp, &box.b,
                      nfp, nsp, gp, grad_phase)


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


cdef struct AccelArgs:
    const double* x
    const double* vest
    const double* rho
    const double* p
    const double* m
    const signed char* phase
    const long long* offs
    const int* nb
    const KernelC* kp
    const BoxC* box
    const ForceC* fp
    double two_mu
    bint do_visc
    bint do_pf
    double g[3]
    double* acc


cdef long long accel_row(int i, Py_ssize_t q, const AccelArgs* A) noexcept nogil:
    cdef const double* x = A.x
    cdef const double* vest = A.vest
    cdef const double* rho = A.rho
    cdef const double* m = A.m
    cdef const KernelC* kp = A.kp
    cdef double h2 = kp.h * kp.h, r2, r, fr, cp, cv, cf, rhoj, rmin = 1e-12 * kp.h
    cdef double ax = 0.0, ay = 0.0, az = 0.0
    cdef double rhoi = rho[i]
    cdef double pri = A.p[i] / (rhoi * rhoi)
    cdef double inv_mi = 1.0 / m[i]
    cdef double vix = vest[3 * i], viy = vest[3 * i + 1], viz = vest[3 * i + 2]
    cdef double two_mu = A.two_mu
    cdef bint do_visc = A.do_visc, do_pf = A.do_pf
    cdef double d[3]
    cdef int pi = A.phase[i], pj, j
    cdef long long k
    cdef long long npairs = 0
    for k in range(A.offs[q], A.offs[q + 1]):
        j = A.nb[k]
        r2 = pair_r2(x, i, j, A.box, d)
        if r2 >= h2:
            continue
        npairs += 1
        r = sqrt(r2)
        fr = kernel_fr(kp, r)
        rhoj = rho[j]
        # pressure: -m_j (P_i/rho_i^2 + P_j/rho_j^2) grad_i W,  grad_i W = fr * r_ij
        cp = -m[j] * (pri + A.p[j] / (rhoj * rhoj)) * fr
        ax += cp * d[0]
        ay += cp * d[1]
        az += cp * d[2]
        if do_visc:
            # Morris (1997): m_j (mu_i + mu_j)/(rho_i rho_j) (1/r) dW/dr  v_ij
            cv = m[j] * two_mu / (rhoi * rhoj) * fr
            ax += cv * (vix - vest[3 * j])
            ay += cv * (viy - vest[3 * j + 1])
            az += cv * (viz - vest[3 * j + 2])
        if do_pf:
            # pairwise force (Eq 11): s_ij shape(r) r_ij / r, per unit mass of i
            # (r = 0 gives d = 0 and a finite cf: no contribution)
            pj = A.phase[j]
            cf = A.fp.s[pi][pj] * force_shape(A.fp, r, pi | pj) / (r if r > rmin else rmin) \
                * inv_mi
            ax += cf * d[0]
            ay += cf * d[1]
            az += cf * d[2]
    A.acc[3 * i] = ax + A.g[0]
    A.acc[3 * i + 1] = ay + A.g[1]
    A.acc[3 * i + 2] = az + A.g[2]
    return npairs


def accelerations(double[:, ::1] x, double[:, ::1] vest, double[::1] rho, double[::1] p,
                  double[::1] m, signed char[::1] phase, int[::1] query,
                  long long[::1] offs, int[::1] nb, CKernel kernel, CBox box,
                  double mu, CForce force, g, double[:, ::1] acc, int n_threads=1):
    """Eq 5 for the particles in `query`: pressure + Morris viscosity + pairwise force + g.

    Terms a scene does not declare are not evaluated: mu == 0 skips viscosity,
    force None skips the pairwise force.  Returns the number of pairs with r < h.
    """
    cdef Py_ssize_t nq = query.shape[0], q
    if nq == 0:
        return 0
    cdef AccelArgs A
    cdef ForceC fdummy
    fdummy.kind = F_NONE
    A.x = vec_ptr(x)
    A.vest = vec_ptr(vest)
    A.rho = sca_ptr(rho)
    A.p = sca_ptr(p)
    A.m = sca_ptr(m)
    A.phase = &phase[0]
    A.offs = &offs[0]
    A.nb = &nb[0] if nb.shape[0] > 0 else NULL
    A.kp = &kernel.k
    A.box = &box.b
    A.two_mu = 2.0 * mu
    A.do_visc = mu > 0.0
    A.do_pf = force is not None and force.f.kind != F_NONE
    A.fp = &force.f if A.do_pf else &fdummy
    A.g[0] = g[0]
    A.g[1] = g[1]
    A.g[2] = g[2]
    A.acc = &acc[0, 0]
    cdef long long npairs = 0
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            npairs += accel_row(query[q], q, &A)
    return npairs


def wall_velocity(double[:, ::1] x, double[:, ::1] vest, double[:, ::1] v,
                  int[::1] query, long long[::1] offs, int[::1] nb, CKernel kernel,
                  CBox box, int n_threads=1):
    """Extrapolated velocity of wall particles for no-slip (Adami, Hu & Adams 2012).

    For each active solid row q (fluid neighbours only):
    vest[i] = 2 v[i] - sum_f vest_f W_if / sum_f W_if, with v[i] the prescribed wall
    velocity: the viscous term then sees a velocity field that vanishes (relative
    to the wall) at the fluid-solid interface rather than inside the wall.
    Rows without fluid within h keep vest = v.
    """
    cdef Py_ssize_t nq = query.shape[0], q
    if nq == 0:
        return
    cdef const KernelC* kp = &kernel.k
    cdef const double* xp = vec_ptr(x)
    cdef const int* nbp = &nb[0] if nb.shape[0] > 0 else NULL
    cdef double* vep = &vest[0, 0]
    cdef const double* vp = vec_ptr(v)
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            shepard_row(query[q], xp, vep, vp, offs[q], offs[q + 1], nbp, kp, &box.b)


cdef void shepard_row(int i, const double* x, double* vest, const double* v, long long k0,
                      long long k1, const int* nb, const KernelC* kp,
                      const BoxC* box) noexcept nogil:
    cdef double sw = 0.0, sx = 0.0, sy = 0.0, sz = 0.0, w, r2, h2 = kp.h * kp.h
    cdef double d[3]
    cdef long long k
    cdef int j
    for k in range(k0, k1):
        j = nb[k]
        r2 = pair_r2(x, i, j, box, d)
        if r2 >= h2:
            continue
        w = kernel_w(kp, sqrt(r2))
        sw += w
        sx += w * vest[3 * j]
        sy += w * vest[3 * j + 1]
        sz += w * vest[3 * j + 2]
    if sw > 0.0:
        vest[3 * i] = 2.0 * v[3 * i] - sx / sw
        vest[3 * i + 1] = 2.0 * v[3 * i + 1] - sy / sw
        vest[3 * i + 2] = 2.0 * v[3 * i + 2] - sz / sw
    else:
        vest[3 * i] = v[3 * i]
        vest[3 * i + 1] = v[3 * i + 1]
        vest[3 * i + 2] = v[3 * i + 2]

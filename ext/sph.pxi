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


cdef inline double diffused_difference(int i, int j, const double* rho, const double* bf,
                                       double half_ic2, const double* wd,
                                       const double* d) noexcept nogil:
    """The density diffusion's difference of the fluid pair (i, j), d = x_i - x_j:
    rho_i - rho_j, less what the body forces hold at rest when bf is given (grad P =
    rho b: rho_j - rho_i = (rho b)_ij . x_ji / c^2, half_ic2 = 1/(2 c^2)), times the
    smaller of the two weights when wd is given (symmetric, so the diffusion still
    conserves sum_i V_i rho_i)."""
    cdef double psi = rho[i] - rho[j]
    if bf != NULL:
        psi = psi - half_ic2 * ((rho[i] * bf[3 * i] + rho[j] * bf[3 * j]) * d[0]
                                + (rho[i] * bf[3 * i + 1] + rho[j] * bf[3 * j + 1]) * d[1]
                                + (rho[i] * bf[3 * i + 2] + rho[j] * bf[3 * j + 2]) * d[2])
    if wd != NULL:
        psi = psi * (wd[i] if wd[i] < wd[j] else wd[j])
    return psi


cdef inline const double* vec_ptr(double[:, ::1] a):
    return &a[0, 0] if a.shape[0] > 0 else NULL


cdef inline const double* sca_ptr(double[::1] a):
    return &a[0] if a.shape[0] > 0 else NULL


cdef double density_row(int i, const double* x, const double* m, long long k0,
                        long long k1, const int* nb, const KernelC* kp,
                        const BoxC* box, double* wout) noexcept nogil:
    """Sum of m_j W over the row; W of each entry (0 beyond h) to wout if not NULL."""
    cdef double s = 0.0, r2, w, h2 = kp.h * kp.h
    cdef double d[3]
    cdef long long k
    cdef int j
    for k in range(k0, k1):
        j = nb[k]
        r2 = pair_r2(x, i, j, box, d)
        if r2 < h2:
            w = kernel_w(kp, sqrt(r2))
            s += m[j] * w
        else:
            w = 0.0
        if wout != NULL:
            wout[k] = w
    return s


def summation_density(double[:, ::1] x, double[::1] m, int[::1] query,
                      long long[::1] offs, int[::1] nb, CKernel kernel, CBox box,
                      double[::1] rho, double[::1] base=None, bint include_self=True,
                      int n_threads=1, double[::1] w_out=None):
    """rho[i] = base[q] + m_i W(0) [if include_self] + sum_j m_j W(r_ij)  (Eq 6).

    `base` (per row) carries a constant part, e.g. the solid-solid sum of a fixed
    wall particle, which never changes and is computed once.  `w_out` (one double
    per list entry) receives W of each entry, 0 beyond h (for `wall_velocity`).
    """
    cdef Py_ssize_t nq = query.shape[0], q
    cdef int i
    cdef double s, w0
    cdef bint has_base = base is not None
    cdef double* wp = NULL
    if w_out is not None:
        if w_out.shape[0] < nb.shape[0]:
            raise ValueError("w_out is shorter than the neighbour list")
        if w_out.shape[0] > 0:
            wp = &w_out[0]
    cdef const KernelC* kp = &kernel.k
    cdef const double* xp = vec_ptr(x)
    cdef const double* mp = sca_ptr(m)
    cdef const int* nbp = &nb[0] if nb.shape[0] > 0 else NULL
    w0 = kernel_w(kp, 0.0)
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = query[q]
            s = density_row(i, xp, mp, offs[q], offs[q + 1], nbp, kp, &box.b, wp)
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
    const double* pr     # P / rho^2 per particle (half-list loops)
    const double* irho   # 1 / rho per particle (half-list loops)
    const double* im     # 1 / m per particle (half-list loops)
    # the continuity density's rate in the same pass (accelerations_half's drho)
    double* drho         # out, per particle; NULL: no rate
    const double* vwall  # a solid's wall velocity (the rate's; vest is the viscous one)
    double dhc2          # 2 delta h_s c of the diffusion [m^2/s]; 0: none
    const double* bf     # the balanced form's body acceleration b; NULL: uniform
    double half_ic2      # 1 / (2 c^2), with bf
    const double* wd     # per-particle diffusion weight; NULL: 1
    double* bout         # out: the pairwise-force acceleration (+ g later); NULL: none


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
            cf = pair_force_over_r(A.fp, pi, pj, r, rmin) * inv_mi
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
                  CBox box, int n_threads=1, double[::1] w=None,
                  unsigned char[::1] moved=None):
    """Extrapolated velocity of wall particles for no-slip (Adami, Hu & Adams 2012).

    For each active solid row q (fluid neighbours only):
    vest[i] = 2 v[i] - sum_f vest_f W_if / sum_f W_if, with v[i] the prescribed wall
    velocity: the viscous term then sees a velocity field that vanishes (relative
    to the wall) at the fluid-solid interface rather than inside the wall.
    Rows without fluid within h keep vest = v.  Given `w` (W of each entry, from the
    solids' density pass over the same rows) and `moved` (per particle: moved since
    then, e.g. by a bounce-back), W is taken from `w` for the particles that have not
    moved: the same numbers, without evaluating the kernel again.
    """
    cdef Py_ssize_t nq = query.shape[0], q
    if nq == 0:
        return
    cdef const KernelC* kp = &kernel.k
    cdef const double* xp = vec_ptr(x)
    cdef const int* nbp = &nb[0] if nb.shape[0] > 0 else NULL
    cdef double* vep = &vest[0, 0]
    cdef const double* vp = vec_ptr(v)
    cdef const double* wp = NULL
    cdef const unsigned char* mv = NULL
    if w is not None:
        if moved is None or w.shape[0] < nb.shape[0] or moved.shape[0] < x.shape[0]:
            raise ValueError("wall_velocity: w needs one entry per list entry and moved "
                             "one per particle")
        wp = &w[0] if w.shape[0] > 0 else NULL
        mv = &moved[0]
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            shepard_row(query[q], xp, vep, vp, offs[q], offs[q + 1], nbp, kp, &box.b,
                        wp, mv)


cdef void shepard_row(int i, const double* x, double* vest, const double* v, long long k0,
                      long long k1, const int* nb, const KernelC* kp,
                      const BoxC* box, const double* wst,
                      const unsigned char* moved) noexcept nogil:
    cdef double sw = 0.0, sx = 0.0, sy = 0.0, sz = 0.0, w, r2, h2 = kp.h * kp.h
    cdef double d[3]
    cdef long long k
    cdef int j
    for k in range(k0, k1):
        j = nb[k]
        if wst != NULL and moved[j] == 0:
            w = wst[k]
            if w == 0.0:        # beyond h (W > 0 inside)
                continue
        else:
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



# -- half lists: each fluid-fluid pair once (Newton's third law) -------------------
# The half rows (solid neighbours, and fluid neighbours j > i) are processed slab by
# slab (neighbours.half_rows): a slab's rows add each pair term to i and to j, and j
# lies in the same slab or the next.  The even slabs run in parallel, then the odd
# ones, so no two threads ever write the same particle; the pairs across a periodic
# z boundary (slab 0 to the last slab) are added to j by the last slab's task.  Each
# particle receives its terms in an order fixed by the slabs, which depend on the
# geometry only: the results are bitwise independent of the thread count.


cdef void tic_row(int i, long long k0, long long k1, const double* x, const double* rho,
                  const double* p, const double* m, const int* nb, const KernelC* kp,
                  const BoxC* box, double* out) noexcept nogil:
    cdef double d[3]
    cdef double h2 = kp.h * kp.h, r2, c, gx = 0.0, gy = 0.0, gz = 0.0
    cdef double rhoi = rho[i], pi_ = p[i], pri = p[i] / (rho[i] * rho[i]), rhoj
    cdef long long k
    cdef int j
    for k in range(k0, k1):
        j = nb[k]
        r2 = pair_r2(x, i, j, box, d)
        if r2 >= h2 or r2 == 0.0:
            continue
        rhoj = rho[j]
        # the symmetric term the pair loop gave, less the difference form
        c = m[j] * ((pri + p[j] / (rhoj * rhoj)) - (p[j] - pi_) / (rhoi * rhoj)) \
            * kernel_fr(kp, sqrt(r2))
        gx += c * d[0]
        gy += c * d[1]
        gz += c * d[2]
    out[0] = gx
    out[1] = gy
    out[2] = gz


def tensile_correction(double[:, ::1] x, double[::1] rho, double[::1] p, double[::1] m,
                       int[::1] query, long long[::1] offs, int[::1] nb, long long[::1] rows,
                       CKernel kernel, CBox box, double[:, ::1] out, int n_threads=1):
    """out[t], for the row rows[t] (a particle i under tension): what turns the
    symmetric pressure term of the pair loop into the difference form,

        sum_j m_j [(P_i/rho_i^2 + P_j/rho_j^2) - (P_j - P_i)/(rho_i rho_j)] grad_i W_ij,

    over the fluid and solid neighbours within h.  A gather over the full rows."""
    cdef Py_ssize_t nr = rows.shape[0], t
    if nr == 0:
        return
    if out.shape[0] < nr:
        raise ValueError("tensile_correction: out needs one row per entry of rows")
    if np.min(rows) < 0 or np.max(rows) >= query.shape[0]:
        raise ValueError("tensile_correction: rows out of range")
    cdef const double* xp = vec_ptr(x)
    cdef const double* rp = sca_ptr(rho)
    cdef const double* pp = sca_ptr(p)
    cdef const double* mp = sca_ptr(m)
    cdef const KernelC* kp = &kernel.k
    cdef long long q
    with nogil:
        for t in prange(nr, num_threads=n_threads, schedule="static"):
            q = rows[t]
            tic_row(query[q], offs[q], offs[q + 1], xp, rp, pp, mp, &nb[0], kp, &box.b,
                    &out[t, 0])


cdef struct HalfArgs:
    const int* query
    const long long* hoffs
    const int* nb
    const int* slab
    const long long* srow
    int nslab
    const long long* wrap_k
    const long long* wrap_q
    Py_ssize_t nwrap
    # the extent of all positions along each axis (set by `set_extent`; until then
    # -inf, +inf, so that no row is taken as clear of the periodic images)
    double xlo[3]
    double xhi[3]


cdef HalfArgs half_args(int[::1] query, long long[::1] hoffs, int[::1] hnb, int[::1] slab,
                        long long[::1] slab_rows, long long[::1] wrap_k,
                        long long[::1] wrap_q):
    cdef HalfArgs H
    H.query = &query[0]
    H.hoffs = &hoffs[0]
    H.nb = &hnb[0] if hnb.shape[0] > 0 else NULL
    H.slab = &slab[0]
    H.srow = &slab_rows[0]
    H.nslab = slab_rows.shape[0] - 1
    H.nwrap = wrap_k.shape[0]
    H.wrap_k = &wrap_k[0] if H.nwrap > 0 else NULL
    H.wrap_q = &wrap_q[0] if H.nwrap > 0 else NULL
    cdef int a
    for a in range(3):
        H.xlo[a] = -INFINITY
        H.xhi[a] = INFINITY
    if slab_rows[H.nslab] != query.shape[0] or hoffs.shape[0] != query.shape[0] + 1:
        raise ValueError("half list and slab rows do not match the query")
    if H.nslab > 1 and H.nslab % 2:
        raise ValueError("the number of slabs must be 1 or even")
    return H


cdef struct PhaseOut:
    # per particle: fluid and solid number densities (Eq 12, self included) and the
    # solid colour gradient sum_solid (m_j/rho_j) grad_i W (Eq 17); NULL: not wanted
    double* n_f
    double* n_s
    double* grad_cs
    const double* rho_solid   # the densities the colour gradient divides by


cdef inline void density_slab_t(int s, const HalfArgs* H, const double* x, const double* m,
                                const signed char* phase, const KernelC* kp,
                                const BoxC* box, double w0, double* rho,
                                const PhaseOut* P, const bint do_phase) noexcept nogil:
    """One slab's rows of the density pass; with do_phase (a constant in each caller)
    also the phase number densities and the solid colour gradient of the wall."""
    cdef double sum_i, r2, r, w, mi, cf, h2 = kp.h * kp.h
    cdef double nf_i = 0.0, ns_i = 0.0, gx = 0.0, gy = 0.0, gz = 0.0
    cdef double* d
    cdef double dw[3]
    cdef int cj[CHUNK]
    cdef double cd[3 * CHUNK]
    cdef double cr2[CHUNK]
    cdef long long q, k
    cdef int i, j, c, nc
    cdef bint clear
    cdef RowC R
    # local copies: the stores to rho could alias the structs' fields
    cdef BoxC bx = box[0]
    cdef KernelC kc = kp[0]
    kp = &kc
    for q in range(H.srow[s], H.srow[s + 1]):
        i = H.query[q]
        mi = m[i]
        sum_i = 0.0
        if do_phase:
            nf_i = w0
            ns_i = 0.0
            gx = 0.0
            gy = 0.0
            gz = 0.0
        R.x[0] = x[3 * i]
        R.x[1] = x[3 * i + 1]
        R.x[2] = x[3 * i + 2]
        clear = clear_of_images(R.x, H, &bx, kp.h)
        k = H.hoffs[q]
        while k < H.hoffs[q + 1]:
            if clear:
                nc = within_h(&R, x, H.nb, k, H.hoffs[q + 1], &bx, h2, cj, cd, cr2, False)
            else:
                nc = within_h(&R, x, H.nb, k, H.hoffs[q + 1], &bx, h2, cj, cd, cr2, True)
            k += CHUNK
            for c in range(nc):
                j = cj[c]
                d = &cd[3 * c]
                r = sqrt(cr2[c])
                w = kernel_w(kp, r)
                sum_i += m[j] * w
                if phase[j] == 0:
                    if H.slab[j] <= s + 1:
                        rho[j] += mi * w
                        if do_phase:
                            P.n_f[j] += w
                    if do_phase:
                        nf_i += w
                elif do_phase:
                    ns_i += w
                    cf = kernel_fr(kp, r) * m[j] / P.rho_solid[j]
                    gx += cf * d[0]
                    gy += cf * d[1]
                    gz += cf * d[2]
        rho[i] += sum_i + mi * w0
        if do_phase:
            P.n_f[i] += nf_i
            P.n_s[i] = ns_i
            P.grad_cs[3 * i] = gx
            P.grad_cs[3 * i + 1] = gy
            P.grad_cs[3 * i + 2] = gz
    if s == H.nslab - 1:
        for q in range(H.nwrap):
            i = H.query[H.wrap_q[q]]
            j = H.nb[H.wrap_k[q]]
            r2 = pair_r2(x, i, j, box, dw)
            if r2 < h2:
                w = kernel_w(kp, sqrt(r2))
                rho[j] += m[i] * w
                if do_phase:
                    P.n_f[j] += w


cdef void density_slab(int s, const HalfArgs* H, const double* x, const double* m,
                       const signed char* phase, const KernelC* kp, const BoxC* box,
                       double w0, double* rho, const PhaseOut* P) noexcept nogil:
    if P.n_f != NULL:
        density_slab_t(s, H, x, m, phase, kp, box, w0, rho, P, True)
    else:
        density_slab_t(s, H, x, m, phase, kp, box, w0, rho, P, False)


def summation_density_half(double[:, ::1] x, double[::1] m, signed char[::1] phase,
                           int[::1] query, long long[::1] hoffs, int[::1] hnb,
                           int[::1] slab, long long[::1] slab_rows, long long[::1] wrap_k,
                           long long[::1] wrap_q, CKernel kernel, CBox box,
                           double[::1] rho, int n_threads=1, double[::1] n_f=None,
                           double[::1] n_s=None, double[:, ::1] grad_cs=None):
    """Eq 6 for the fluid rows over a half list: rho_i = m_i W(0) + sum_j m_j W(r_ij).

    The sum of `summation_density` over the full rows, in another fixed order (equal
    to round-off), with half the kernel evaluations.  Given n_f, n_s and grad_cs (per
    particle), the same pass also gives each fluid particle what `phase_densities`
    gives with grad_phase = 1 (n_f, n_s self included; the solid colour gradient,
    which divides by the solids' rho: their densities must be up to date).
    """
    cdef Py_ssize_t nq = query.shape[0], q
    if nq == 0:
        return
    cdef HalfArgs H = half_args(query, hoffs, hnb, slab, slab_rows, wrap_k, wrap_q)
    cdef PhaseOut P
    P.n_f = NULL
    P.n_s = NULL
    P.grad_cs = NULL
    P.rho_solid = &rho[0]
    if n_f is not None:
        if n_s is None or grad_cs is None:
            raise ValueError("give n_f, n_s and grad_cs together")
        if n_f.shape[0] < rho.shape[0] or n_s.shape[0] < rho.shape[0] \
                or grad_cs.shape[0] < rho.shape[0]:
            raise ValueError("n_f, n_s and grad_cs need one entry per particle")
        P.n_f = &n_f[0]
        P.n_s = &n_s[0]
        P.grad_cs = &grad_cs[0, 0]
    cdef const KernelC* kp = &kernel.k
    cdef const double* xp = vec_ptr(x)
    cdef const double* mp = sca_ptr(m)
    cdef const signed char* php = &phase[0]
    cdef double* rp = &rho[0]
    cdef double w0 = kernel_w(kp, 0.0)
    cdef int colour, t, ncol, i
    cdef bint do_phase = P.n_f != NULL
    with nogil:
        set_extent(&H, xp, x.shape[0])
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = H.query[q]
            rp[i] = 0.0
            if do_phase:
                P.n_f[i] = 0.0
        for colour in range(2):
            ncol = (H.nslab - colour + 1) // 2
            for t in prange(ncol, num_threads=n_threads, schedule="dynamic", chunksize=1):
                density_slab(2 * t + colour, &H, xp, mp, php, kp, &box.b, w0, rp, &P)


# Compile-time effect flags: each flag is a fused type of two empty marker structs, so
# Cython writes one C function per combination and `if Visc_t is FlagOn` is decided
# when the module is compiled: the loop of a scene without viscosity has no viscous
# code at all (an inline function with constant bint arguments is not enough: the C
# compiler keeps a large loop out of line and tests the flags per pair).
cdef struct FlagOn:
    char _unused
cdef struct FlagOff:
    char _unused
ctypedef fused Visc_t:
    FlagOn
    FlagOff
ctypedef fused Force_t:
    FlagOn
    FlagOff
ctypedef fused Rate_t:
    FlagOn
    FlagOff
cdef struct FlagBody:      # the diffusion, and the body acceleration written out
    char _unused
ctypedef fused Diff_t:
    FlagOn
    FlagOff
    FlagBody


cdef struct RowC:
    # the row particle's values, copied into locals once per row: the pair loop's
    # stores to acc could alias the arrays, so the compiler would reload them per pair
    int i
    int phase
    double x[3]
    double v[3]
    double pr
    double irho
    double im


cdef inline void load_row(RowC* R, int i, const AccelArgs* A) noexcept nogil:
    R.i = i
    R.phase = A.phase[i]
    R.x[0] = A.x[3 * i]
    R.x[1] = A.x[3 * i + 1]
    R.x[2] = A.x[3 * i + 2]
    R.v[0] = A.vest[3 * i]
    R.v[1] = A.vest[3 * i + 1]
    R.v[2] = A.vest[3 * i + 2]
    R.pr = A.pr[i]
    R.irho = A.irho[i]
    R.im = A.im[i]


cdef inline double row_r2(const RowC* R, const double* x, int j, const BoxC* box,
                          double* d, const bint images) noexcept nogil:
    """`pair_r2` with the row particle's position from R; `images` (a constant at each
    call): take the minimum image (False where `clear_of_images` holds)."""
    d[0] = R.x[0] - x[3 * j]
    d[1] = R.x[1] - x[3 * j + 1]
    d[2] = R.x[2] - x[3 * j + 2]
    if images:
        min_image(box, d)
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2]


cdef void factors_wendland(int nc, const double* cr2, const KernelC* kp, const ForceC* fp,
                           int pi, int fkind, double* cr, double* cfr,
                           double* cpf) noexcept nogil:
    """`pair_factors` for the Wendland C2 kernel with no pairwise force, the paper's
    or the smooth one: the same operations in the same order as `kernel_fr` and
    `pair_force_over_r`, so bitwise the same, but with the kind tests out of the loop
    so that it vectorises (sqrtpd, divpd)."""
    cdef int c
    cdef double r, q, t, a, b, e, rr
    cdef double k20 = -20.0 * kp.alpha, kih = kp.inv_h
    cdef double fih = 0.0, s0 = 0.0, q0 = 0.0, rmin = 1e-12 * kp.h
    if fkind != F_NONE:    # (without a force fp is a placeholder with only its kind set)
        fih = fp.inv_h
        s0 = fp.s[pi][0]
        q0 = fp.q0[pi]
    if fkind == F_TSK2019:
        for c in range(nc):
            r = sqrt(cr2[c])
            cr[c] = r
            t = pos(1.0 - r * kih)
            cfr[c] = k20 * t * t * t * kih * kih
            q = r * fih
            a = pos(0.5 - q)
            b = pos(0.25 - q)
            e = pos(1.0 - q)
            rr = r if r > rmin else rmin
            cpf[c] = s0 * (136.0 * (a * a * a) - 512.0 * (b * b * b) - 2.0 * (e * e * e)) / rr
    elif fkind == F_SMOOTH:
        for c in range(nc):
            r = sqrt(cr2[c])
            cr[c] = r
            t = pos(1.0 - r * kih)
            cfr[c] = k20 * t * t * t * kih * kih
            q = r * fih
            e = pos(1.0 - q)
            rr = r if r > rmin else rmin
            cpf[c] = s0 * (q * e * e * e * (q0 - q)) / rr
    else:
        for c in range(nc):
            r = sqrt(cr2[c])
            cr[c] = r
            t = pos(1.0 - r * kih)
            cfr[c] = k20 * t * t * t * kih * kih


cdef inline void pair_factors(int nc, const double* cr2, const KernelC* kp,
                              const ForceC* fp, int pi, double* cr, double* cfr,
                              double* cpf, Force_t force) noexcept nogil:
    """The scalar factors of a chunk of pairs, from their squared distances alone: r,
    F = (1/r) dW/dr and, with the pairwise force, its coefficient against a fluid j,
    s_{pi,0} shape(r) / r.  The iterations are independent (no gather, no store but
    to the chunk's arrays), so the core overlaps their long chains (sqrt, the shape
    polynomials, the division) instead of waiting on each pair's in turn."""
    cdef double r, rmin = 1e-12 * kp.h
    cdef int c
    cdef int fkind = fp.kind if Force_t is FlagOn else F_NONE
    if kp.kind == K_WENDLAND_C2 and (fkind == F_NONE or fkind == F_TSK2019
                                     or fkind == F_SMOOTH):
        factors_wendland(nc, cr2, kp, fp, pi, fkind, cr, cfr, cpf)
        return
    for c in range(nc):
        r = sqrt(cr2[c])
        cr[c] = r
        cfr[c] = kernel_fr(kp, r)
        if Force_t is FlagOn:
            cpf[c] = pair_force_over_r(fp, pi, 0, r, rmin)


cdef inline void pair_term(const RowC* R, int j, const AccelArgs* A, double r, double fr,
                           double pf, const double* d, double* G, Visc_t visc,
                           Force_t force, double* gpf) noexcept nogil:
    """G_ij: a_i gets m_j G_ij and a_j gets -m_i G_ij (the terms of `accel_row`).

    G_ij = -(P_i/rho_i^2 + P_j/rho_j^2) F r_ij + 2 mu/(rho_i rho_j) F v_ij
           + s_ij shape(r) r_ij / (r m_i m_j),   F = (1/r) dW/dr,
    with r, F and pf = s shape(r)/r against a fluid j from `pair_factors` (a solid j's
    is evaluated here).  P/rho^2, 1/rho and 1/m come from per-particle arrays: no
    division per pair but the 1/r of the pairwise force.  With the pairwise force,
    gpf = its part of the coefficient of r_ij.
    """
    cdef double gv
    cdef double gp = -(R.pr + A.pr[j]) * fr
    cdef int pj
    if Force_t is FlagOn:
        pj = A.phase[j]
        if pj != 0:
            pf = pair_force_over_r(A.fp, R.phase, pj, r, 1e-12 * A.kp.h)
        gpf[0] = pf * (R.im * A.im[j])
        gp = gp + gpf[0]
    G[0] = gp * d[0]
    G[1] = gp * d[1]
    G[2] = gp * d[2]
    if Visc_t is FlagOn:
        gv = A.two_mu * (R.irho * A.irho[j]) * fr
        G[0] = G[0] + gv * (R.v[0] - A.vest[3 * j])
        G[1] = G[1] + gv * (R.v[1] - A.vest[3 * j + 1])
        G[2] = G[2] + gv * (R.v[2] - A.vest[3 * j + 2])


cdef inline void rate_term(const RowC* R, int j, const AccelArgs* A, double fr, const double* d,
                           Diff_t diffusion, double* conv, double* diff) noexcept nogil:
    """The continuity rate's pair (i, j) at the pass's positions, as
    `continuity_pair` with the velocities vest (a solid j: its wall velocity vwall):
    conv = F v_ij . r_ij (i takes m_j conv, a fluid j m_i conv) and, for a fluid j
    with the diffusion, diff = F psi_ij (i takes V_j diff, j takes -V_i diff)."""
    cdef const double* vj
    if A.phase[j] == 0:
        vj = A.vest
    else:
        vj = A.vwall
    conv[0] = fr * ((R.v[0] - vj[3 * j]) * d[0]
                    + (R.v[1] - vj[3 * j + 1]) * d[1]
                    + (R.v[2] - vj[3 * j + 2]) * d[2])
    if Diff_t is FlagOff or A.phase[j] != 0:
        diff[0] = 0.0
        return
    diff[0] = diffused_difference(R.i, j, A.rho, A.bf, A.half_ic2, A.wd, d) * fr


cdef enum:
    CHUNK = 64    # candidates screened at a time by `within_h`


cdef void set_extent(HalfArgs* H, const double* x, Py_ssize_t n) noexcept nogil:
    """H.xlo, H.xhi: the smallest and largest coordinate of all n positions."""
    cdef Py_ssize_t i
    cdef int a
    for a in range(3):
        H.xlo[a] = INFINITY
        H.xhi[a] = -INFINITY
    for i in range(n):
        for a in range(3):
            if x[3 * i + a] < H.xlo[a]:
                H.xlo[a] = x[3 * i + a]
            if x[3 * i + a] > H.xhi[a]:
                H.xhi[a] = x[3 * i + a]


cdef inline bint clear_of_images(const double* xi, const HalfArgs* H, const BoxC* box,
                                 double h) noexcept nogil:
    """True when no periodic image of any particle comes within h of x_i: every
    stored position lies in [xlo, xhi], so an image (shifted by +-L) lies beyond
    xlo + L or below xhi - L.  Then the raw difference x_i - x_j of a pair within h is
    its minimum image, and a pair the raw difference puts beyond h is beyond h (the
    minimum image is never longer): the row needs no minimum-image test.  Open axes
    (L = inf) always pass."""
    cdef int a
    for a in range(3):
        if not (xi[a] - h >= H.xhi[a] - box.L[a] and xi[a] + h <= H.xlo[a] + box.L[a]):
            return False
    return True


cdef inline int within_h(const RowC* R, const double* x, const int* nb, long long k0,
                         long long k1, const BoxC* box, double h2, int* cj, double* cd,
                         double* cr2, const bint images) noexcept nogil:
    """The candidates nb[k0 : min(k0 + CHUNK, k1)] closer than h to the row particle,
    in their order: their indices, separations x_i - x_j and squared distances;
    returns how many.  Every candidate is written, and the count only advances past
    those within h, so the loop has no data-dependent branch.  `images` (a constant
    at each call): take the minimum image; False where `clear_of_images` holds."""
    cdef long long k, kend = k0 + CHUNK if k0 + CHUNK < k1 else k1
    cdef int n = 0, j
    cdef double r2
    for k in range(k0, kend):
        j = nb[k]
        r2 = row_r2(R, x, j, box, &cd[3 * n], images)
        cj[n] = j
        cr2[n] = r2
        n += <int>(r2 < h2)
    return n


cdef long long accel_slab_t(int s, const HalfArgs* H, const AccelArgs* A, Visc_t visc,
                            Force_t force, Rate_t rate, Diff_t diffusion) noexcept nogil:
    """One slab's rows: one compiled loop per effect set (the flags' types), without
    the terms a scene leaves out: viscosity, the pairwise force, and the continuity
    density's rate with or without its diffusion (FlagBody: with it, and the pairwise
    force's acceleration written to A.bout, the balanced form's next body)."""
    cdef double h2 = A.kp.h * A.kp.h, r2, mi, mj, ax, ay, az, fr
    cdef double ri = 0.0, conv = 0.0, diff = 0.0, voli = 0.0
    cdef double gpf = 0.0, bx = 0.0, by = 0.0, bz = 0.0
    cdef double* d
    cdef double dw[3]
    cdef double G[3]
    cdef int cj[CHUNK]
    cdef double cd[3 * CHUNK]
    cdef double cr2[CHUNK]
    cdef double cr[CHUNK]
    cdef double cfr[CHUNK]
    cdef double cpf[CHUNK]
    cdef long long q, k, npairs = 0
    cdef int i, j, c, nc
    cdef bint clear
    # local copies: the stores through acc could alias the structs' fields
    cdef AccelArgs L = A[0]
    cdef BoxC box = A.box[0]
    cdef KernelC kern = A.kp[0]
    cdef ForceC frc
    cdef RowC R
    if Force_t is FlagOn:
        frc = A.fp[0]
        L.fp = &frc
    L.box = &box
    L.kp = &kern
    A = &L
    cdef double* acc = L.acc
    cdef const int* slab = H.slab
    for q in range(H.srow[s], H.srow[s + 1]):
        i = H.query[q]
        load_row(&R, i, A)
        clear = clear_of_images(R.x, H, A.box, A.kp.h)
        mi = A.m[i]
        ax = 0.0
        ay = 0.0
        az = 0.0
        if Rate_t is FlagOn:
            ri = 0.0
            if Diff_t is not FlagOff:
                voli = mi * A.irho[i]
        if Diff_t is FlagBody:
            bx = 0.0
            by = 0.0
            bz = 0.0
        k = H.hoffs[q]
        while k < H.hoffs[q + 1]:
            # the candidates within h first, branch-free (a third of the stored pairs
            # lie beyond h, in no predictable order), then the pair terms unbranched
            if clear:
                nc = within_h(&R, A.x, H.nb, k, H.hoffs[q + 1], A.box, h2, cj, cd, cr2,
                              False)
            else:
                nc = within_h(&R, A.x, H.nb, k, H.hoffs[q + 1], A.box, h2, cj, cd, cr2,
                              True)
            k += CHUNK
            pair_factors(nc, cr2, A.kp, A.fp, R.phase, cr, cfr, cpf, force)
            for c in range(nc):
                j = cj[c]
                d = &cd[3 * c]
                fr = cfr[c]
                pair_term(&R, j, A, cr[c], fr, cpf[c], d, G, visc, force, &gpf)
                mj = A.m[j]
                ax += mj * G[0]
                ay += mj * G[1]
                az += mj * G[2]
                if Rate_t is FlagOn:
                    rate_term(&R, j, A, fr, d, diffusion, &conv, &diff)
                    ri += mj * conv
                    if Diff_t is not FlagOff:
                        ri += A.dhc2 * (mj * A.irho[j]) * diff
                if Diff_t is FlagBody:
                    if Force_t is FlagOn:
                        bx += mj * (gpf * d[0])
                        by += mj * (gpf * d[1])
                        bz += mj * (gpf * d[2])
                if A.phase[j] == 0:
                    npairs += 2
                    if slab[j] <= s + 1:
                        acc[3 * j] -= mi * G[0]
                        acc[3 * j + 1] -= mi * G[1]
                        acc[3 * j + 2] -= mi * G[2]
                        if Rate_t is FlagOn:
                            A.drho[j] += mi * conv
                            if Diff_t is not FlagOff:
                                A.drho[j] -= A.dhc2 * voli * diff
                        if Diff_t is FlagBody:
                            if Force_t is FlagOn:
                                A.bout[3 * j] -= mi * (gpf * d[0])
                                A.bout[3 * j + 1] -= mi * (gpf * d[1])
                                A.bout[3 * j + 2] -= mi * (gpf * d[2])
                else:
                    npairs += 1
        acc[3 * i] += ax
        acc[3 * i + 1] += ay
        acc[3 * i + 2] += az
        if Rate_t is FlagOn:
            A.drho[i] += ri
        if Diff_t is FlagBody:
            A.bout[3 * i] += bx
            A.bout[3 * i + 1] += by
            A.bout[3 * i + 2] += bz
    if s == H.nslab - 1:
        for q in range(H.nwrap):
            i = H.query[H.wrap_q[q]]
            j = H.nb[H.wrap_k[q]]
            load_row(&R, i, A)
            d = dw
            r2 = row_r2(&R, A.x, j, A.box, d, True)
            if r2 < h2:
                pair_factors(1, &r2, A.kp, A.fp, R.phase, cr, cfr, cpf, force)
                fr = cfr[0]
                pair_term(&R, j, A, cr[0], fr, cpf[0], d, G, visc, force, &gpf)
                mi = A.m[i]
                acc[3 * j] -= mi * G[0]
                acc[3 * j + 1] -= mi * G[1]
                acc[3 * j + 2] -= mi * G[2]
                if Rate_t is FlagOn:
                    rate_term(&R, j, A, fr, d, diffusion, &conv, &diff)
                    A.drho[j] += mi * conv
                    if Diff_t is not FlagOff:
                        A.drho[j] -= A.dhc2 * (mi * A.irho[i]) * diff
                if Diff_t is FlagBody:
                    if Force_t is FlagOn:
                        A.bout[3 * j] -= mi * (gpf * d[0])
                        A.bout[3 * j + 1] -= mi * (gpf * d[1])
                        A.bout[3 * j + 2] -= mi * (gpf * d[2])
    return npairs


cdef long long accel_slab(int s, const HalfArgs* H, const AccelArgs* A) noexcept nogil:
    """Dispatch to the loop of the scene's effect set (pressure always; viscosity, the
    pairwise force and the continuity rate with or without diffusion, and the body
    acceleration written out, when declared)."""
    cdef FlagOn on
    cdef FlagOff off
    cdef FlagBody body
    cdef int rate = 0 if A.drho == NULL else (1 if A.dhc2 == 0.0 else
                                              (3 if A.bout != NULL else 2))
    if A.do_visc:
        if A.do_pf:
            if rate == 0:
                return accel_slab_t(s, H, A, on, on, off, off)
            if rate == 1:
                return accel_slab_t(s, H, A, on, on, on, off)
            if rate == 2:
                return accel_slab_t(s, H, A, on, on, on, on)
            return accel_slab_t(s, H, A, on, on, on, body)
        if rate == 0:
            return accel_slab_t(s, H, A, on, off, off, off)
        if rate == 1:
            return accel_slab_t(s, H, A, on, off, on, off)
        if rate == 2:
            return accel_slab_t(s, H, A, on, off, on, on)
        return accel_slab_t(s, H, A, on, off, on, body)
    if A.do_pf:
        if rate == 0:
            return accel_slab_t(s, H, A, off, on, off, off)
        if rate == 1:
            return accel_slab_t(s, H, A, off, on, on, off)
        if rate == 2:
            return accel_slab_t(s, H, A, off, on, on, on)
        return accel_slab_t(s, H, A, off, on, on, body)
    if rate == 0:
        return accel_slab_t(s, H, A, off, off, off, off)
    if rate == 1:
        return accel_slab_t(s, H, A, off, off, on, off)
    if rate == 2:
        return accel_slab_t(s, H, A, off, off, on, on)
    return accel_slab_t(s, H, A, off, off, on, body)


def accelerations_half(double[:, ::1] x, double[:, ::1] vest, double[::1] rho,
                       double[::1] p, double[::1] m, signed char[::1] phase,
                       int[::1] query, long long[::1] hoffs, int[::1] hnb, int[::1] slab,
                       long long[::1] slab_rows, long long[::1] wrap_k,
                       long long[::1] wrap_q, CKernel kernel, CBox box, double mu,
                       CForce force, g, double[:, ::1] acc, int n_threads=1,
                       double[::1] drho=None, double[:, ::1] vwall=None,
                       double delta_hc=0.0, double[:, ::1] body=None, double c2=0.0,
                       double[::1] weight=None, double[:, ::1] body_out=None):
    """Eq 5 for the fluid rows over a half list (the terms of `accelerations`).

    Each fluid pair is evaluated once.  Returns the number of pairs within h,
    counted as the full rows count them (a fluid pair twice, a solid pair once).

    Given ``drho`` (one entry per particle), the same pass also writes the continuity
    density's rate of the fluid rows: `continuity_rate` at these positions (no
    offset, back = 0) with the velocities vest (a solid: its wall velocity ``vwall``),
    ``delta_hc`` [m^2/s], ``body``, ``c2`` and ``weight`` as there.  The pair terms
    share the separation vector and the kernel derivative of the momentum's pair.
    Given ``body_out`` too (with the diffusion), the pass writes to it what
    `body_acceleration_half` gives at these positions (g + the pairwise force's
    acceleration of the fluid rows): the balanced form's body for the next step.
    """
    cdef Py_ssize_t nq = query.shape[0], q
    if nq == 0:
        return 0
    cdef HalfArgs H = half_args(query, hoffs, hnb, slab, slab_rows, wrap_k, wrap_q)
    cdef AccelArgs A
    cdef ForceC fdummy
    fdummy.kind = F_NONE
    A.x = vec_ptr(x)
    A.vest = vec_ptr(vest)
    A.rho = sca_ptr(rho)
    A.p = sca_ptr(p)
    A.m = sca_ptr(m)
    A.phase = &phase[0]
    A.offs = &hoffs[0]
    A.nb = H.nb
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
    cdef Py_ssize_t n = rho.shape[0], jj
    pr_arr = np.empty(n)
    irho_arr = np.empty(n)
    im_arr = np.empty(n)
    cdef double[::1] pr = pr_arr
    cdef double[::1] irho = irho_arr
    cdef double[::1] im = im_arr
    A.pr = &pr[0]
    A.irho = &irho[0]
    A.im = &im[0]
    cdef double* ap = &acc[0, 0]
    cdef long long npairs = 0
    cdef int i, colour, t, ncol
    A.drho = NULL
    A.vwall = NULL
    A.dhc2 = 0.0
    A.bf = NULL
    A.half_ic2 = 0.0
    A.wd = NULL
    A.bout = NULL
    if drho is not None:
        if drho.shape[0] < n or vwall is None or vwall.shape[0] < n:
            raise ValueError("accelerations_half: drho and vwall need one entry per "
                             "particle")
        if not delta_hc >= 0.0:
            raise ValueError("accelerations_half: delta_hc must be >= 0")
        A.drho = &drho[0]
        A.vwall = vec_ptr(vwall)
        A.dhc2 = 2.0 * delta_hc
        if body is not None and delta_hc > 0.0:
            if body.shape[0] < n or not c2 > 0.0:
                raise ValueError("accelerations_half: body needs one row per particle "
                                 "and c2 > 0")
            A.bf = vec_ptr(body)
            A.half_ic2 = 0.5 / c2
        if weight is not None and delta_hc > 0.0:
            if weight.shape[0] < n:
                raise ValueError("accelerations_half: weight needs one entry per "
                                 "particle")
            A.wd = sca_ptr(weight)
        if body_out is not None and delta_hc > 0.0:
            if body_out.shape[0] < n:
                raise ValueError("accelerations_half: body_out needs one row per "
                                 "particle")
            A.bout = &body_out[0, 0]
    cdef double* dp = A.drho
    cdef double* bop = A.bout
    with nogil:
        set_extent(&H, A.x, x.shape[0])
        for jj in prange(n, num_threads=n_threads, schedule="static"):
            irho[jj] = 1.0 / rho[jj]
            pr[jj] = p[jj] * irho[jj] * irho[jj]
            im[jj] = 1.0 / m[jj]
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = H.query[q]
            ap[3 * i] = 0.0
            ap[3 * i + 1] = 0.0
            ap[3 * i + 2] = 0.0
            if dp != NULL:
                dp[i] = 0.0
            if bop != NULL:
                bop[3 * i] = 0.0
                bop[3 * i + 1] = 0.0
                bop[3 * i + 2] = 0.0
        for colour in range(2):
            ncol = (H.nslab - colour + 1) // 2
            for t in prange(ncol, num_threads=n_threads, schedule="dynamic", chunksize=1):
                npairs += accel_slab(2 * t + colour, &H, &A)
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = H.query[q]
            ap[3 * i] = ap[3 * i] + A.g[0]
            ap[3 * i + 1] = ap[3 * i + 1] + A.g[1]
            ap[3 * i + 2] = ap[3 * i + 2] + A.g[2]
            if bop != NULL:
                bop[3 * i] = bop[3 * i] + A.g[0]
                bop[3 * i + 1] = bop[3 * i + 1] + A.g[1]
                bop[3 * i + 2] = bop[3 * i + 2] + A.g[2]
    return npairs


# -- continuity density (the alternative to Eq 6) ------------------------------------
cdef void continuity_row(int i, long long k0, long long k1, const double* x,
                         const double* v, const double* rho, const double* m,
                         const signed char* phase, const int* nb, const KernelC* kp,
                         const BoxC* box, double back, double dhc,
                         const double* bf, double half_ic2, const double* wd,
                         double* out) noexcept nogil:
    cdef double d[3]
    cdef double h2 = kp.h * kp.h, r2, fr, bj, s = 0.0, diff = 0.0, psi
    cdef long long k
    cdef int j, a
    for k in range(k0, k1):
        j = nb[k]
        # the pair at the middle of the step: a fluid particle back by half its move
        bj = back if phase[j] == 0 else 0.0
        for a in range(3):
            d[a] = (x[3 * i + a] - back * v[3 * i + a]) - (x[3 * j + a] - bj * v[3 * j + a])
        min_image(box, d)
        r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        if r2 >= h2 or r2 == 0.0:
            continue
        fr = kernel_fr(kp, sqrt(r2))
        s += m[j] * fr * ((v[3 * i] - v[3 * j]) * d[0] + (v[3 * i + 1] - v[3 * j + 1]) * d[1]
                          + (v[3 * i + 2] - v[3 * j + 2]) * d[2])
        if phase[j] == 0:
            psi = diffused_difference(i, j, rho, bf, half_ic2, wd, d)
            diff += m[j] / rho[j] * psi * fr
    out[i] = s + 2.0 * dhc * diff


def continuity_rate(double[:, ::1] x, double[:, ::1] v, double[::1] rho, double[::1] m,
                    signed char[::1] phase, int[::1] query, long long[::1] offs, int[::1] nb,
                    CKernel kernel, CBox box, double back, double delta_hc,
                    double[::1] out, int n_threads=1, double[:, ::1] body=None,
                    double c2=0.0, double[::1] weight=None):
    """out[i] = D rho_i / Dt for the fluid rows (a gather over the full rows):

        sum_j m_j (v_i - v_j) . grad_i W(x_i - back v_i - x_j + back v_j)
        + delta_hc * sum_{j fluid} 2 (rho_j - rho_i) (x_ji . grad_i W_ij) / r_ij^2 m_j / rho_j

    v is the velocity each particle moved with over the step (a solid's is its wall
    velocity, and a solid does not move), and the pairs are taken where they were
    `back` seconds earlier (half a step: the midpoint rule); the second sum is the
    density diffusion of Molteni & Colagrossi (2009), delta_hc = delta h_s c [m^2/s]
    (0: none).  With `body` (N, 3) [m/s^2], the non-pressure acceleration b that the
    pressure balances at rest, and c2 = dP/drho [m^2/s^2], the diffused difference is
    rho_j - rho_i - (rho_i b_i + rho_j b_j)/2 . x_ji / c2: what the body forces hold at
    rest is not diffused (Fourtakas et al. 2019 for gravity).  With `weight` (N,) in
    [0, 1], each pair's diffused difference is multiplied by min(weight_i, weight_j):
    0 leaves a particle out of the diffusion (near a free surface, where a support
    that the flow cut lowers the continuity density as it lowers the summation)."""
    cdef Py_ssize_t nq = query.shape[0], q
    if nq == 0:
        return
    if out.shape[0] < x.shape[0]:
        raise ValueError("continuity_rate: out needs one entry per particle")
    cdef const double* xp = vec_ptr(x)
    cdef const double* vp = vec_ptr(v)
    cdef const double* rp = sca_ptr(rho)
    cdef const double* mp = sca_ptr(m)
    cdef const signed char* php = &phase[0]
    cdef const int* nbp = &nb[0] if nb.shape[0] > 0 else NULL
    cdef const KernelC* kp = &kernel.k
    cdef double* op = &out[0]
    cdef const double* bp = NULL
    cdef double half_ic2 = 0.0
    if body is not None and delta_hc > 0.0:
        if body.shape[0] < x.shape[0] or not c2 > 0.0:
            raise ValueError("continuity_rate: body needs one row per particle and c2 > 0")
        bp = vec_ptr(body)
        half_ic2 = 0.5 / c2
    cdef const double* wp = NULL
    if weight is not None and delta_hc > 0.0:
        if weight.shape[0] < x.shape[0]:
            raise ValueError("continuity_rate: weight needs one entry per particle")
        wp = sca_ptr(weight)
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            continuity_row(query[q], offs[q], offs[q + 1], xp, vp, rp, mp, php, nbp, kp,
                           &box.b, back, delta_hc, bp, half_ic2, wp, op)


cdef inline void continuity_pair(int i, int j, const double* xm, const double* v,
                                 const double* rho, const double* vol, const double* m,
                                 const signed char* phase, const KernelC* kp,
                                 const BoxC* box, double h2, const double* bf,
                                 double half_ic2, const double* wd, const bint do_diff,
                                 double* conv_i, double* diff_i, double* conv_j,
                                 double* diff_j) noexcept nogil:
    """The pair (i, j) of `continuity_row`, each pair once, at the mid-step positions
    xm: i's convective and diffusive terms (conv_i, diff_i) and, for a fluid j, j's
    (the same convective term with m_i for m_j; the diffused difference changes sign;
    vol = m/rho).  conv_j and diff_j stay untouched for a solid j and beyond h."""
    cdef double d[3]
    cdef double r2 = pair_r2(xm, i, j, box, d), fr, psi, vd
    if r2 >= h2 or r2 == 0.0:
        return
    fr = kernel_fr(kp, sqrt(r2))
    vd = fr * ((v[3 * i] - v[3 * j]) * d[0] + (v[3 * i + 1] - v[3 * j + 1]) * d[1]
               + (v[3 * i + 2] - v[3 * j + 2]) * d[2])
    conv_i[0] += m[j] * vd
    if phase[j] != 0:
        return
    conv_j[0] += m[i] * vd
    if not do_diff:
        return
    psi = diffused_difference(i, j, rho, bf, half_ic2, wd, d) * fr
    diff_i[0] += vol[j] * psi
    diff_j[0] -= vol[i] * psi


cdef void continuity_slab(int s, const HalfArgs* H, const double* xm, const double* v,
                          const double* rho, const double* vol, const double* m,
                          const signed char* phase, const KernelC* kp, const BoxC* box,
                          double dhc2, const double* bf, double half_ic2, const double* wd,
                          double* out) noexcept nogil:
    """One slab's rows of `continuity_rate_half`: each row takes its own part of every
    entry, and a fluid j in the slab or the next its part of the pair; j's part of the
    wrap-around entries is added with the last slab (as in `density_slab_t`)."""
    cdef double conv_i, diff_i, conv_j, diff_j, h2 = kp.h * kp.h
    cdef bint do_diff = dhc2 != 0.0
    cdef long long q, k
    cdef int i, j
    for q in range(H.srow[s], H.srow[s + 1]):
        i = H.query[q]
        conv_i = 0.0
        diff_i = 0.0
        for k in range(H.hoffs[q], H.hoffs[q + 1]):
            j = H.nb[k]
            conv_j = 0.0
            diff_j = 0.0
            continuity_pair(i, j, xm, v, rho, vol, m, phase, kp, box, h2, bf, half_ic2, wd,
                            do_diff, &conv_i, &diff_i, &conv_j, &diff_j)
            # j's part of a wrap-around entry (j beyond the next slab) is added below
            if phase[j] == 0 and H.slab[j] <= s + 1:
                out[j] += conv_j + dhc2 * diff_j
        out[i] += conv_i + dhc2 * diff_i
    if s == H.nslab - 1:
        for q in range(H.nwrap):
            i = H.query[H.wrap_q[q]]
            j = H.nb[H.wrap_k[q]]
            conv_i = 0.0
            diff_i = 0.0
            conv_j = 0.0
            diff_j = 0.0
            continuity_pair(i, j, xm, v, rho, vol, m, phase, kp, box, h2, bf, half_ic2, wd,
                            do_diff, &conv_i, &diff_i, &conv_j, &diff_j)
            out[j] += conv_j + dhc2 * diff_j


def continuity_rate_half(double[:, ::1] x, double[:, ::1] v, double[::1] rho,
                         double[::1] m, signed char[::1] phase, int[::1] query,
                         long long[::1] hoffs, int[::1] hnb, int[::1] slab,
                         long long[::1] slab_rows, long long[::1] wrap_k,
                         long long[::1] wrap_q, CKernel kernel, CBox box, double back,
                         double delta_hc, double[::1] out, int n_threads=1,
                         double[:, ::1] body=None, double c2=0.0,
                         double[::1] weight=None):
    """`continuity_rate` over a half list (each fluid-fluid pair once, its terms added
    to both particles): the same rate, in another fixed order (equal to round-off),
    bitwise the same for any thread count (the slabs of one colour share no particle).
    """
    cdef Py_ssize_t nq = query.shape[0], q
    if nq == 0:
        return
    if out.shape[0] < x.shape[0]:
        raise ValueError("continuity_rate_half: out needs one entry per particle")
    cdef HalfArgs H = half_args(query, hoffs, hnb, slab, slab_rows, wrap_k, wrap_q)
    cdef Py_ssize_t n = x.shape[0], p
    # per particle, once: the mid-step position (a solid does not move) and m/rho
    xm_arr = np.empty((n, 3))
    vol_arr = np.empty(n)
    cdef double[:, ::1] xm = xm_arr
    cdef double[::1] vol = vol_arr
    cdef const double* vp = vec_ptr(v)
    cdef const double* rp = sca_ptr(rho)
    cdef const double* mp = sca_ptr(m)
    cdef const signed char* php = &phase[0]
    cdef const KernelC* kp = &kernel.k
    cdef double* op = &out[0]
    cdef const double* bp = NULL
    cdef const double* wp = NULL
    cdef double half_ic2 = 0.0
    cdef double dhc2 = 2.0 * delta_hc
    cdef double bk
    cdef int colour, t, ncol, i, a
    if body is not None and delta_hc > 0.0:
        if body.shape[0] < x.shape[0] or not c2 > 0.0:
            raise ValueError("continuity_rate_half: body needs one row per particle and "
                             "c2 > 0")
        bp = vec_ptr(body)
        half_ic2 = 0.5 / c2
    if weight is not None and delta_hc > 0.0:
        if weight.shape[0] < x.shape[0]:
            raise ValueError("continuity_rate_half: weight needs one entry per particle")
        wp = sca_ptr(weight)
    with nogil:
        for p in prange(n, num_threads=n_threads, schedule="static"):
            bk = back if php[p] == 0 else 0.0
            for a in range(3):
                xm[p, a] = x[p, a] - bk * vp[3 * p + a]
            vol[p] = mp[p] / rp[p] if php[p] == 0 else 0.0
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = H.query[q]
            op[i] = 0.0
        for colour in range(2):
            ncol = (H.nslab - colour + 1) // 2
            for t in prange(ncol, num_threads=n_threads, schedule="dynamic", chunksize=1):
                continuity_slab(2 * t + colour, &H, &xm[0, 0], vp, rp, &vol[0], mp, php, kp,
                                &box.b, dhc2, bp, half_ic2, wp, op)


cdef void body_row(int i, long long k0, long long k1, const double* x, const double* m,
                   const signed char* phase, const int* nb, const KernelC* kp,
                   const BoxC* box, const ForceC* fp, const double* g,
                   double* out) noexcept nogil:
    cdef double d[3]
    cdef double h2 = kp.h * kp.h, r2, r, cf, rmin = 1e-12 * kp.h
    cdef double ax = 0.0, ay = 0.0, az = 0.0, inv_mi = 1.0 / m[i]
    cdef int pi = phase[i], j
    cdef long long k
    if fp != NULL:
        for k in range(k0, k1):
            j = nb[k]
            r2 = pair_r2(x, i, j, box, d)
            if r2 >= h2:
                continue
            r = sqrt(r2)
            cf = pair_force_over_r(fp, pi, phase[j], r, rmin) * inv_mi
            ax += cf * d[0]
            ay += cf * d[1]
            az += cf * d[2]
    out[3 * i] = ax + g[0]
    out[3 * i + 1] = ay + g[1]
    out[3 * i + 2] = az + g[2]


def body_acceleration(double[:, ::1] x, double[::1] m, signed char[::1] phase,
                      int[::1] query, long long[::1] offs, int[::1] nb, CKernel kernel,
                      CBox box, CForce force, g, double[:, ::1] out, int n_threads=1):
    """out[i] = g + the pairwise-force acceleration of Eq 11 (fluid and solid
    neighbours) for the rows in `query` [m/s^2]: the non-pressure acceleration that the
    pressure balances in a liquid at rest (viscosity vanishes there).  force None:
    g alone."""
    cdef Py_ssize_t nq = query.shape[0], q
    if nq == 0:
        return
    if out.shape[0] < x.shape[0]:
        raise ValueError("body_acceleration: out needs one row per particle")
    cdef double gg[3]
    gg[0] = g[0]
    gg[1] = g[1]
    gg[2] = g[2]
    cdef const ForceC* fp = NULL
    if force is not None and force.f.kind != F_NONE:
        fp = &force.f
    cdef const double* xp = vec_ptr(x)
    cdef const double* mp = sca_ptr(m)
    cdef const signed char* php = &phase[0]
    cdef const int* nbp = &nb[0] if nb.shape[0] > 0 else NULL
    cdef const KernelC* kp = &kernel.k
    cdef double* op = &out[0, 0]
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            body_row(query[q], offs[q], offs[q + 1], xp, mp, php, nbp, kp, &box.b, fp, gg,
                     op)


cdef inline void body_pair(int i, int j, const AccelArgs* A, double r2, const double* d,
                           double* G) noexcept nogil:
    """The pairwise-force part of `pair_term`: a_i gets m_j G, a_j gets -m_i G."""
    cdef double r = sqrt(r2), rmin = 1e-12 * A.kp.h
    cdef int pi = A.phase[i], pj = A.phase[j]
    cdef double gp = pair_force_over_r(A.fp, pi, pj, r, rmin) * (A.im[i] * A.im[j])
    G[0] = gp * d[0]
    G[1] = gp * d[1]
    G[2] = gp * d[2]


cdef void body_slab(int s, const HalfArgs* H, const AccelArgs* A) noexcept nogil:
    """One slab's rows of `body_acceleration_half` (the loop of `accel_slab_t`)."""
    cdef double h2 = A.kp.h * A.kp.h, r2, mi, mj, ax, ay, az
    cdef double d[3]
    cdef double G[3]
    cdef double* acc = A.acc
    cdef long long q, k
    cdef int i, j
    for q in range(H.srow[s], H.srow[s + 1]):
        i = H.query[q]
        mi = A.m[i]
        ax = 0.0
        ay = 0.0
        az = 0.0
        for k in range(H.hoffs[q], H.hoffs[q + 1]):
            j = H.nb[k]
            r2 = pair_r2(A.x, i, j, A.box, d)
            if r2 >= h2:
                continue
            body_pair(i, j, A, r2, d, G)
            mj = A.m[j]
            ax += mj * G[0]
            ay += mj * G[1]
            az += mj * G[2]
            if A.phase[j] == 0 and H.slab[j] <= s + 1:
                acc[3 * j] -= mi * G[0]
                acc[3 * j + 1] -= mi * G[1]
                acc[3 * j + 2] -= mi * G[2]
        acc[3 * i] += ax
        acc[3 * i + 1] += ay
        acc[3 * i + 2] += az
    if s == H.nslab - 1:
        for q in range(H.nwrap):
            i = H.query[H.wrap_q[q]]
            j = H.nb[H.wrap_k[q]]
            r2 = pair_r2(A.x, i, j, A.box, d)
            if r2 < h2:
                body_pair(i, j, A, r2, d, G)
                mi = A.m[i]
                acc[3 * j] -= mi * G[0]
                acc[3 * j + 1] -= mi * G[1]
                acc[3 * j + 2] -= mi * G[2]


def body_acceleration_half(double[:, ::1] x, double[::1] m, signed char[::1] phase,
                           int[::1] query, long long[::1] hoffs, int[::1] hnb,
                           int[::1] slab, long long[::1] slab_rows, long long[::1] wrap_k,
                           long long[::1] wrap_q, CKernel kernel, CBox box, CForce force,
                           g, double[:, ::1] out, int n_threads=1):
    """`body_acceleration` over a half list: each fluid pair once, in the slab order of
    `accelerations_half` (bitwise independent of the thread count)."""
    cdef Py_ssize_t nq = query.shape[0], q, jj
    if nq == 0:
        return
    if out.shape[0] < x.shape[0]:
        raise ValueError("body_acceleration_half: out needs one row per particle")
    cdef HalfArgs H = half_args(query, hoffs, hnb, slab, slab_rows, wrap_k, wrap_q)
    cdef AccelArgs A
    cdef bint do_pf = force is not None and force.f.kind != F_NONE
    A.x = vec_ptr(x)
    A.m = sca_ptr(m)
    A.phase = &phase[0]
    A.kp = &kernel.k
    A.box = &box.b
    A.fp = &force.f if do_pf else NULL
    A.acc = &out[0, 0]
    cdef Py_ssize_t n = m.shape[0]
    im_arr = np.empty(n)
    cdef double[::1] im = im_arr
    A.im = &im[0]
    cdef double g0 = g[0], g1 = g[1], g2 = g[2]
    cdef double* op = &out[0, 0]
    cdef int i, colour, t, ncol
    with nogil:
        for jj in prange(n, num_threads=n_threads, schedule="static"):
            im[jj] = 1.0 / m[jj]
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = H.query[q]
            op[3 * i] = 0.0
            op[3 * i + 1] = 0.0
            op[3 * i + 2] = 0.0
        if do_pf:
            for colour in range(2):
                ncol = (H.nslab - colour + 1) // 2
                for t in prange(ncol, num_threads=n_threads, schedule="dynamic",
                                chunksize=1):
                    body_slab(2 * t + colour, &H, &A)
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = H.query[q]
            op[3 * i] = op[3 * i] + g0
            op[3 * i + 1] = op[3 * i + 1] + g1
            op[3 * i + 2] = op[3 * i + 2] + g2

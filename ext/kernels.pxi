# Compiled twins of the smoothing kernels and pairwise-force shapes.
#
# Every evaluator is a small inline function selected by an integer `kind`
# (ARCHITECTURE.md, "Component life cycle"): the kind is the same for every pair of
# a run, so the branch is always predicted and costs next to nothing beside the
# kernel arithmetic.  User-defined Python components arrive here as tables
# (kind *_TABLE), never as Python calls.

from libc.math cimport sqrt, cos, M_PI

cdef enum:
    K_WENDLAND_C2 = 0
    K_CUBIC_SPLINE = 1
    K_TABLE = 2

cdef enum:
    F_NONE = 0
    F_TSK2019 = 1
    F_COSINE = 2
    F_TABLE = 3
    F_SMOOTH = 4


cdef struct Table:
    # Samples y_k = y(k*dr), k = 0..n-1, with (n-1)*dr = rmax; linear interpolation.
    double* y
    int n
    double inv_dr


cdef inline double table_eval(const Table* t, double r) noexcept nogil:
    """Linear interpolation; exactly 0 at and beyond the support (r >= rmax)."""
    cdef double s = r * t.inv_dr
    cdef int k = <int> s
    if k >= t.n - 1:
        return 0.0
    cdef double f = s - k
    return t.y[k] + f * (t.y[k + 1] - t.y[k])


cdef struct KernelC:
    int kind
    double h
    double inv_h
    double alpha       # normalisation constant of the analytic kernels
    Table w            # W(r)            (K_TABLE only)
    Table fr           # (1/r) dW/dr     (K_TABLE only)


# The analytic forms are written branch-free with t = max(1 - q, 0): they vanish
# exactly for r >= h, so the pair loops need no unpredictable `r < h` branch.

cdef inline double pos(double a) noexcept nogil:
    """max(a, 0): a select, which gcc vectorises in the pair-factor loops."""
    return a if a > 0.0 else 0.0


cdef inline double kernel_w(const KernelC* k, double r) noexcept nogil:
    """W(r, h) for r >= 0; exactly 0 for r >= h."""
    cdef double q = r * k.inv_h
    cdef double t, u
    if k.kind == K_WENDLAND_C2:
        t = pos(1.0 - q)
        t = t * t
        return k.alpha * t * t * (1.0 + 4.0 * q)
    elif k.kind == K_CUBIC_SPLINE:
        # 1 - 6q^2 + 6q^3 (q <= 1/2), 2 (1-q)^3 (q < 1) == 2 t^3 - 8 u^3
        t = pos(1.0 - q)
        u = pos(0.5 - q)
        return k.alpha * (2.0 * t * t * t - 8.0 * u * u * u)
    return table_eval(&k.w, r)


cdef inline double kernel_fr(const KernelC* k, double r) noexcept nogil:
    """(1/r) dW/dr for r >= 0, finite at r = 0; exactly 0 for r >= h."""
    cdef double q = r * k.inv_h
    cdef double t
    if k.kind == K_WENDLAND_C2:
        t = pos(1.0 - q)
        return -20.0 * k.alpha * t * t * t * k.inv_h * k.inv_h
    elif k.kind == K_CUBIC_SPLINE:
        if q <= 0.5:
            return k.alpha * (-12.0 + 18.0 * q) * k.inv_h * k.inv_h
        t = pos(1.0 - q)
        return -6.0 * k.alpha * t * t / q * k.inv_h * k.inv_h
    return table_eval(&k.fr, r)


cdef struct ForceC:
    int kind
    double h
    double inv_h
    double s[2][2]     # pair strengths s_{psi_i psi_j} (N), indexed by phase
    double q0[2]       # zero crossing r/h of the smooth shape (F_SMOOTH only), per pair
    Table shape[2]     # dimensionless shape (F_TABLE only), per pair
    # pair index: 0 fluid-fluid, 1 solid-fluid (phase_i | phase_j; solid-solid pairs
    # are never evaluated)


cdef inline double force_shape(const ForceC* f, double r, int sf) noexcept nogil:
    """Dimensionless radial shape of the pairwise force; positive = repulsion.

    ``sf`` is the pair index (0 fluid-fluid, 1 solid-fluid): the smooth shape and the
    tabulated one may differ between the two kinds of pair."""
    cdef double q = r * f.inv_h
    cdef double t
    cdef double a, b, c
    if f.kind == F_TSK2019:
        # 8 f(2q) - f(q), f(q) = 2 (1-q)+^3 - 8 (1/2-q)+^3 the cubic-spline shape of
        # docs/model.md section 5, is 136 a^3 - 512 b^3 - 2 c^3 with a = (1/2-q)+,
        # b = (1/4-q)+, c = (1-q)+ (as (1-2q)+ = 2a, (1/2-2q)+ = 2b): three cubes
        a = pos(0.5 - q)
        b = pos(0.25 - q)
        c = pos(1.0 - q)
        return 136.0 * (a * a * a) - 512.0 * (b * b * b) - 2.0 * (c * c * c)
    elif f.kind == F_COSINE:
        return cos(1.5 * M_PI * q) if q < 1.0 else 0.0
    elif f.kind == F_SMOOTH:
        # q (1-q)^3 (q0 - q): repulsive below q0, attractive above, zero at r = 0
        t = pos(1.0 - q)
        return q * t * t * t * (f.q0[sf] - q)
    elif f.kind == F_TABLE:
        return table_eval(&f.shape[sf], r)
    return 0.0


cdef inline double pair_force_over_r(const ForceC* f, int pi, int pj, double r,
                                     double rmin) noexcept nogil:
    """s_ij shape(r) / r of the pairwise force between phases pi and pj [N/m]; times
    the pair's separation vector it is the force on the first particle.  r is floored
    at rmin: a pair at r = 0 has a zero separation vector and gets a finite factor."""
    return f.s[pi][pj] * force_shape(f, r, pi | pj) / (r if r > rmin else rmin)


cdef class CKernel:
    """Compiled twin of a Kernel; built once by the Simulation at set-up."""
    cdef KernelC k
    cdef object _tables   # keeps table arrays alive

    def __init__(self, int kind, double h, double alpha=0.0, w_table=None, fr_table=None):
        import numpy as _np
        if h <= 0:
            raise ValueError("h must be > 0")
        self.k.kind = kind
        self.k.h = h
        self.k.inv_h = 1.0 / h
        self.k.alpha = alpha
        self._tables = []
        cdef double[::1] tw, tf
        if kind == K_TABLE:
            tw = _np.ascontiguousarray(w_table, dtype=_np.float64)
            tf = _np.ascontiguousarray(fr_table, dtype=_np.float64)
            if tw.shape[0] < 2 or tf.shape[0] != tw.shape[0]:
                raise ValueError("kernel tables need >= 2 matching samples")
            self._tables = [tw, tf]
            self.k.w.y = &tw[0]
            self.k.w.n = tw.shape[0]
            self.k.w.inv_dr = (tw.shape[0] - 1) / h
            self.k.fr.y = &tf[0]
            self.k.fr.n = tf.shape[0]
            self.k.fr.inv_dr = (tf.shape[0] - 1) / h
        elif kind not in (K_WENDLAND_C2, K_CUBIC_SPLINE):
            raise ValueError(f"unknown kernel kind {kind}")

    @property
    def h(self):
        return self.k.h

    def w(self, r):
        """Vectorised W(r) through the compiled path (for tests)."""
        import numpy as _np
        cdef double[::1] rr = _np.ascontiguousarray(r, dtype=_np.float64).ravel()
        out = _np.zeros(rr.shape[0])
        cdef double[::1] o = out
        cdef Py_ssize_t i
        for i in range(rr.shape[0]):
            if 0.0 <= rr[i] < self.k.h:
                o[i] = kernel_w(&self.k, rr[i])
        return out.reshape(_np.shape(r))

    def fr(self, r):
        """Vectorised (1/r) dW/dr through the compiled path (for tests)."""
        import numpy as _np
        cdef double[::1] rr = _np.ascontiguousarray(r, dtype=_np.float64).ravel()
        out = _np.zeros(rr.shape[0])
        cdef double[::1] o = out
        cdef Py_ssize_t i
        for i in range(rr.shape[0]):
            if 0.0 <= rr[i] < self.k.h:
                o[i] = kernel_fr(&self.k, rr[i])
        return out.reshape(_np.shape(r))


cdef class CForce:
    """Compiled twin of an InteractionForce (radial shape times s_{phase_i phase_j}).

    ``q0`` and ``shape_table`` are the fluid-fluid pairs' zero crossing (smooth shape)
    and table; ``q0_sf`` and ``shape_table_sf`` the solid-fluid pairs', defaulting to
    the fluid-fluid ones (None)."""
    cdef ForceC f
    cdef object _tables

    def __init__(self, int kind, double h, s_matrix, shape_table=None, double q0=0.0,
                 q0_sf=None, shape_table_sf=None):
        import numpy as _np
        if h <= 0:
            raise ValueError("h must be > 0")
        self.f.kind = kind
        self.f.q0[0] = q0
        self.f.q0[1] = q0 if q0_sf is None else float(q0_sf)
        self.f.h = h
        self.f.inv_h = 1.0 / h
        s = _np.asarray(s_matrix, dtype=_np.float64)
        if s.shape != (2, 2):
            raise ValueError("s_matrix must be 2x2 (phase x phase)")
        cdef int a, b
        for a in range(2):
            for b in range(2):
                self.f.s[a][b] = s[a, b]
        self._tables = []
        cdef double[::1] ts
        if kind == F_TABLE:
            tabs = [shape_table, shape_table if shape_table_sf is None else shape_table_sf]
            for a in range(2):
                ts = _np.ascontiguousarray(tabs[a], dtype=_np.float64)
                if ts.shape[0] < 2:
                    raise ValueError("force table needs >= 2 samples")
                self._tables.append(ts)
                self.f.shape[a].y = &ts[0]
                self.f.shape[a].n = ts.shape[0]
                self.f.shape[a].inv_dr = (ts.shape[0] - 1) / h
        elif kind not in (F_NONE, F_TSK2019, F_COSINE, F_SMOOTH):
            raise ValueError(f"unknown force kind {kind}")

    def shape(self, r, int pair=0):
        """Vectorised dimensionless shape through the compiled path (for tests);
        ``pair`` 0 fluid-fluid, 1 solid-fluid."""
        import numpy as _np
        cdef double[::1] rr = _np.ascontiguousarray(r, dtype=_np.float64).ravel()
        out = _np.zeros(rr.shape[0])
        cdef double[::1] o = out
        cdef Py_ssize_t i
        for i in range(rr.shape[0]):
            if 0.0 <= rr[i] < self.f.h:
                o[i] = force_shape(&self.f, rr[i], 1 if pair else 0)
        return out.reshape(_np.shape(r))

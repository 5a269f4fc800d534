# Neighbour search: a cell-linked list binned by counting sort, queried into a
# compressed (CSR) full neighbour list.  Each query particle owns its row, so the
# build is a deterministic gather: two passes (count, fill) in prange, the row
# order fixed by the stencil order and the cell order.  The list is built with
# cutoff h + skin and reused until the two largest displacements sum to the skin
# (Verlet list).

from libc.math cimport floor, fmod, INFINITY
from libc.stdlib cimport malloc, calloc, realloc, free
from libc.string cimport memcpy
from cython.parallel cimport prange
import numpy as np
cimport numpy as cnp

cnp.import_array()


cdef struct BoxC:
    double lo[3]
    double L[3]       # box length along periodic axes (INFINITY otherwise)
    double half[3]    # L/2, so the minimum-image test never fires on open axes
    int periodic[3]


cdef inline void min_image(const BoxC* b, double* d) noexcept nogil:
    if d[0] > b.half[0]:
        d[0] -= b.L[0]
    elif d[0] < -b.half[0]:
        d[0] += b.L[0]
    if d[1] > b.half[1]:
        d[1] -= b.L[1]
    elif d[1] < -b.half[1]:
        d[1] += b.L[1]
    if d[2] > b.half[2]:
        d[2] -= b.L[2]
    elif d[2] < -b.half[2]:
        d[2] += b.L[2]


cdef class CBox:
    """Compiled view of a Domain: bounds and per-axis periodicity (SI metres)."""
    cdef BoxC b

    def __init__(self, lo, hi, periodic):
        cdef int a
        for a in range(3):
            if not hi[a] > lo[a]:
                raise ValueError("box needs hi > lo on every axis")
            self.b.lo[a] = lo[a]
            self.b.periodic[a] = 1 if periodic[a] else 0
            if periodic[a]:
                self.b.L[a] = hi[a] - lo[a]
                self.b.half[a] = 0.5 * (hi[a] - lo[a])
            else:
                self.b.L[a] = INFINITY
                self.b.half[a] = INFINITY

    def displacement(self, xi, xj):
        """Minimum-image x_i - x_j (for tests)."""
        cdef double d[3]
        d[0] = xi[0] - xj[0]
        d[1] = xi[1] - xj[1]
        d[2] = xi[2] - xj[2]
        min_image(&self.b, d)
        return (d[0], d[1], d[2])


# Cells are cutoff / CELL_REACH wide and the stencil reaches CELL_REACH cells each
# way: with reach 2 the 5x5x5 stencil covers (5/2)^3 = 15.6 cutoff^3 instead of the
# 27 cutoff^3 of one-cutoff cells, so 42 % fewer distance tests per list build.
DEF CELL_REACH = 2
DEF STENCIL = 2 * CELL_REACH + 1


cdef inline int axis_cells(int c, int nc, int periodic, int* out) noexcept nogil:
    """Distinct cell indices within CELL_REACH of c along one axis (deduplicated)."""
    cdef int n = 0, k, cc, t, dup
    for k in range(-CELL_REACH, CELL_REACH + 1):
        cc = c + k
        if periodic:
            if cc < 0:
                cc += nc
            elif cc >= nc:
                cc -= nc
        elif cc < 0 or cc >= nc:
            continue
        dup = 0
        for t in range(n):
            if out[t] == cc:
                dup = 1
        if not dup:
            out[n] = cc
            n += 1
    return n


def cell_reach():
    """Cells per cutoff length (the stencil reaches this many cells each way)."""
    return CELL_REACH


def cell_grid(lo, hi, periodic, double cutoff):
    """Cells per axis and their edge length for a neighbour cutoff.

    Cells are at least cutoff / CELL_REACH wide.  Periodic axes get an integer
    number of equal cells spanning the box; open axes get cells of exactly that
    size starting at lo, and particles outside the box are clamped into the edge
    cells (clamping is monotone, so neighbours within the cutoff stay within
    CELL_REACH cell indices: the search remains exact).
    """
    nc = np.zeros(3, dtype=np.int32)
    size = np.zeros(3)
    cdef double cell_size = cutoff / CELL_REACH
    for a in range(3):
        L = hi[a] - lo[a]
        if periodic[a]:
            n = max(1, int(floor(L / cell_size)))
            nc[a] = n
            size[a] = L / n
        else:
            nc[a] = max(1, int(np.ceil(L / cell_size)))
            size[a] = cell_size
    return nc, size


def bin_particles(double[:, ::1] x, lo, int[::1] ncell, double[::1] cell_size):
    """Counting-sort particles into cells.

    Returns (cell_coord (N,3) int32, cell_start (ncells+1) int64, cell_list (N) int32);
    the particles of cell c are cell_list[cell_start[c]:cell_start[c+1]] in index order.
    """
    cdef Py_ssize_t n = x.shape[0], i
    cdef int a, c, nx = ncell[0], ny = ncell[1], nz = ncell[2]
    cdef Py_ssize_t ncells = <Py_ssize_t> nx * ny * nz
    cdef double l0 = lo[0], l1 = lo[1], l2 = lo[2]
    coord_arr = np.empty((n, 3), dtype=np.int32)
    start_arr = np.zeros(ncells + 1, dtype=np.int64)
    list_arr = np.empty(n, dtype=np.int32)
    cdef int[:, ::1] coord = coord_arr
    cdef long long[::1] start = start_arr
    cdef int[::1] lst = list_arr
    cdef long long[::1] fill
    cdef double lov[3]
    lov[0] = l0
    lov[1] = l1
    lov[2] = l2
    cdef Py_ssize_t cid
    for i in range(n):
        for a in range(3):
            c = <int> floor((x[i, a] - lov[a]) / cell_size[a])
            if c < 0:
                c = 0
            elif c >= ncell[a]:
                c = ncell[a] - 1
            coord[i, a] = c
        cid = (<Py_ssize_t> coord[i, 2] * ny + coord[i, 1]) * nx + coord[i, 0]
        start[cid + 1] += 1
    for cid in range(ncells):
        start[cid + 1] += start[cid]
    fill_arr = start_arr[:ncells].copy()
    fill = fill_arr
    for i in range(n):
        cid = (<Py_ssize_t> coord[i, 2] * ny + coord[i, 1]) * nx + coord[i, 0]
        lst[fill[cid]] = <int> i
        fill[cid] += 1
    return coord_arr, start_arr, list_arr


cdef Py_ssize_t scan_row(Py_ssize_t i, const double[:, ::1] x, const int[:, ::1] coord,
                         const long long[::1] start, const int[::1] lst,
                         const int* ncell, const BoxC* box, double rc2,
                         const signed char[::1] phase, int phase_filter,
                         int* out) noexcept nogil:
    """Neighbours j != i of particle i within sqrt(rc2); writes them to out if not NULL."""
    cdef int cx[STENCIL]
    cdef int cy[STENCIL]
    cdef int cz[STENCIL]
    cdef int nxc, nyc, nzc, a, b, c, jj
    cdef Py_ssize_t cnt = 0, k, cid
    cdef int j
    cdef double d[3]
    nxc = axis_cells(coord[i, 0], ncell[0], box.periodic[0], cx)
    nyc = axis_cells(coord[i, 1], ncell[1], box.periodic[1], cy)
    nzc = axis_cells(coord[i, 2], ncell[2], box.periodic[2], cz)
    for c in range(nzc):
        for b in range(nyc):
            for a in range(nxc):
                cid = (<Py_ssize_t> cz[c] * ncell[1] + cy[b]) * ncell[0] + cx[a]
                for k in range(start[cid], start[cid + 1]):
                    j = lst[k]
                    if j == i:
                        continue
                    if phase_filter >= 0 and phase[j] != phase_filter:
                        continue
                    d[0] = x[i, 0] - x[j, 0]
                    d[1] = x[i, 1] - x[j, 1]
                    d[2] = x[i, 2] - x[j, 2]
                    min_image(box, d)
                    if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < rc2:
                        if out != NULL:
                            out[cnt] = j
                        cnt += 1
    return cnt


cdef Py_ssize_t row_bound(Py_ssize_t i, const int[:, ::1] coord, const long long[::1] start,
                          const int* ncell, const BoxC* box) noexcept nogil:
    """Upper bound on the row length of i: the particles in its stencil cells."""
    cdef int cx[STENCIL]
    cdef int cy[STENCIL]
    cdef int cz[STENCIL]
    cdef int nxc, nyc, nzc, a, b, c
    cdef Py_ssize_t cid, tot = 0
    nxc = axis_cells(coord[i, 0], ncell[0], box.periodic[0], cx)
    nyc = axis_cells(coord[i, 1], ncell[1], box.periodic[1], cy)
    nzc = axis_cells(coord[i, 2], ncell[2], box.periodic[2], cz)
    for c in range(nzc):
        for b in range(nyc):
            for a in range(nxc):
                cid = (<Py_ssize_t> cz[c] * ncell[1] + cy[b]) * ncell[0] + cx[a]
                tot += start[cid + 1] - start[cid]
    return tot


cdef struct Cands:
    # the candidates of one cell's stencil, gathered once for all the rows of that cell:
    # positions, the periodic shift that min_image would apply to x_i - x_j, the index
    double* x
    double* s
    int* j
    Py_ssize_t n
    Py_ssize_t cap
    Py_ssize_t cell


cdef int gather_cands(Py_ssize_t i, const double[:, ::1] x, const int[:, ::1] coord,
                      const long long[::1] start, const int[::1] lst, const int* ncell,
                      const BoxC* box, const signed char[::1] phase, int phase_filter,
                      Cands* C) noexcept nogil:
    """The particles of i's stencil cells (phase-filtered), in the order `scan_row` visits
    them, with each one's shift.  0 ok, -1 no memory."""
    cdef int cc[3][STENCIL]
    cdef double sh[3][STENCIL]
    cdef int nc_[3]
    cdef int a, b, c, ax, k, v, j
    cdef Py_ssize_t need, cid, kk, n = 0
    cdef void* tmp
    for ax in range(3):
        nc_[ax] = 0
        for k in range(-CELL_REACH, CELL_REACH + 1):
            v = coord[i, ax] + k
            if box.periodic[ax]:
                if v < 0:
                    v += ncell[ax]
                    sh[ax][nc_[ax]] = -box.L[ax]
                elif v >= ncell[ax]:
                    v -= ncell[ax]
                    sh[ax][nc_[ax]] = box.L[ax]
                else:
                    sh[ax][nc_[ax]] = 0.0
            elif v < 0 or v >= ncell[ax]:
                continue
            else:
                sh[ax][nc_[ax]] = 0.0
            cc[ax][nc_[ax]] = v
            nc_[ax] += 1
    need = row_bound(i, coord, start, ncell, box)
    if need > C.cap:
        C.cap = 2 * need + 256
        tmp = realloc(C.x, 3 * C.cap * sizeof(double))
        if tmp == NULL:
            return -1
        C.x = <double*> tmp
        tmp = realloc(C.s, 3 * C.cap * sizeof(double))
        if tmp == NULL:
            return -1
        C.s = <double*> tmp
        tmp = realloc(C.j, C.cap * sizeof(int))
        if tmp == NULL:
            return -1
        C.j = <int*> tmp
    for c in range(nc_[2]):
        for b in range(nc_[1]):
            for a in range(nc_[0]):
                cid = (<Py_ssize_t> cc[2][c] * ncell[1] + cc[1][b]) * ncell[0] + cc[0][a]
                for kk in range(start[cid], start[cid + 1]):
                    j = lst[kk]
                    if phase_filter >= 0 and phase[j] != phase_filter:
                        continue
                    C.x[3 * n] = x[j, 0]
                    C.x[3 * n + 1] = x[j, 1]
                    C.x[3 * n + 2] = x[j, 2]
                    C.s[3 * n] = sh[0][a]
                    C.s[3 * n + 1] = sh[1][b]
                    C.s[3 * n + 2] = sh[2][c]
                    C.j[n] = j
                    n += 1
    C.n = n
    return 0


cdef Py_ssize_t scan_cands(Py_ssize_t i, const double[:, ::1] x, const Cands* C,
                           double rc2, int* out) noexcept nogil:
    """`scan_row` over the gathered candidates: the same neighbours in the same order
    (d = (x_i - x_j) - shift is min_image's arithmetic), without a branch per
    candidate: each is written and kept when it is within the cutoff."""
    cdef double xi0 = x[i, 0], xi1 = x[i, 1], xi2 = x[i, 2], d0, d1, d2
    cdef Py_ssize_t t, cnt = 0
    cdef int j, ii = <int> i
    cdef const double* cx = C.x
    cdef const double* cs = C.s
    for t in range(C.n):
        j = C.j[t]
        d0 = (xi0 - cx[3 * t]) - cs[3 * t]
        d1 = (xi1 - cx[3 * t + 1]) - cs[3 * t + 1]
        d2 = (xi2 - cx[3 * t + 2]) - cs[3 * t + 2]
        out[cnt] = j
        cnt += (d0 * d0 + d1 * d1 + d2 * d2 < rc2) & (j != ii)
    return cnt


cdef int scan_block(Py_ssize_t q0, Py_ssize_t q1, const int[::1] query,
                    const double[:, ::1] x, const int[:, ::1] coord,
                    const long long[::1] start, const int[::1] lst, const int* ncell,
                    const BoxC* box, double rc2, const signed char[::1] phase,
                    int phase_filter, bint by_cell, long long* counts, int** buf_out,
                    Py_ssize_t* used_out) noexcept nogil:
    """Rows q0..q1-1 into one growable buffer (private to the block). 0 ok, -1 no memory.

    by_cell: consecutive rows of one cell share one gathered candidate list (the
    particles are in cell order, so a cell's rows are consecutive); else each row
    walks its stencil cells (`scan_row`, needed where a periodic axis has fewer
    than 2 CELL_REACH + 2 cells and min_image must choose among images)."""
    cdef Py_ssize_t cap = 0, used = 0, q, need, cnt, cid, i
    cdef int* buf = NULL
    cdef int* tmp
    cdef Cands C
    cdef int status = 0
    C.x = NULL
    C.s = NULL
    C.j = NULL
    C.n = 0
    C.cap = 0
    C.cell = -1
    for q in range(q0, q1):
        i = query[q]
        if by_cell:
            cid = (<Py_ssize_t> coord[i, 2] * ncell[1] + coord[i, 1]) * ncell[0] + coord[i, 0]
            if cid != C.cell:
                if gather_cands(i, x, coord, start, lst, ncell, box, phase, phase_filter,
                                &C) != 0:
                    status = -1
                    break
                C.cell = cid
            need = C.n + 1      # the branch-free scan writes one slot past its count
        else:
            need = row_bound(i, coord, start, ncell, box)
        if used + need > cap:
            cap = 2 * (used + need) + 1024
            tmp = <int*> realloc(buf, cap * sizeof(int))
            if tmp == NULL:
                status = -1
                break
            buf = tmp
        if by_cell:
            cnt = scan_cands(i, x, &C, rc2, buf + used)
        else:
            cnt = scan_row(i, x, coord, start, lst, ncell, box, rc2, phase, phase_filter,
                           buf + used)
        counts[q] = cnt
        used += cnt
    free(C.x)
    free(C.s)
    free(C.j)
    if status != 0:
        free(buf)
        buf_out[0] = NULL
        return -1
    buf_out[0] = buf
    used_out[0] = used
    return 0


def query_neighbours(double[:, ::1] x, int[::1] query, int[:, ::1] coord,
                     long long[::1] start, int[::1] lst, int[::1] ncell, CBox box,
                     double cutoff, signed char[::1] phase, int phase_filter=-1,
                     int n_threads=1):
    """CSR neighbour list of the particles in `query` (row q is particle query[q]).

    phase_filter = -1 keeps every neighbour, otherwise only that phase.
    Returns (offsets int64 (nq+1), neighbours int32).  The rows are cut into a
    fixed number of blocks (independent of the thread count), each scanned once
    into its own buffer and then concatenated: one distance pass, deterministic.
    """
    cdef Py_ssize_t nq = query.shape[0], q, b
    cdef double rc2 = cutoff * cutoff
    offs_arr = np.zeros(nq + 1, dtype=np.int64)
    cdef long long[::1] offs = offs_arr
    cdef int nc[3]
    nc[0] = ncell[0]
    nc[1] = ncell[1]
    nc[2] = ncell[2]
    cdef Py_ssize_t nblocks = min(nq, 512) if nq > 0 else 0
    if nblocks == 0:
        return offs_arr, np.zeros(0, dtype=np.int32)
    bounds_arr = (np.arange(nblocks + 1, dtype=np.int64) * nq) // nblocks
    cdef long long[::1] bounds = bounds_arr
    cdef int** bufs = <int**> calloc(nblocks, sizeof(int*))
    cdef Py_ssize_t* used = <Py_ssize_t*> calloc(nblocks, sizeof(Py_ssize_t))
    cdef int* status = <int*> calloc(nblocks, sizeof(int))
    cdef long long* counts = &offs[1]
    cdef int fail = 0, a
    # the candidate lists need every periodic axis to hold each stencil cell once
    cdef bint by_cell = True
    for a in range(3):
        if box.b.periodic[a] and nc[a] < STENCIL + 1:
            by_cell = False
    if bufs == NULL or used == NULL or status == NULL:
        free(bufs)
        free(used)
        free(status)
        raise MemoryError()
    try:
        with nogil:
            for b in prange(nblocks, num_threads=n_threads, schedule="dynamic"):
                status[b] = scan_block(bounds[b], bounds[b + 1], query, x, coord, start, lst,
                                       nc, &box.b, rc2, phase, phase_filter, by_cell,
                                       counts, &bufs[b], &used[b])
        for b in range(nblocks):
            if status[b] != 0:
                fail = 1
        if fail:
            raise MemoryError("neighbour list buffer")
        for q in range(nq):
            offs[q + 1] += offs[q]
        nb_arr = np.empty(offs[nq], dtype=np.int32)
        if offs[nq] > 0:
            _concat(nb_arr, bufs, used, bounds, offs, nblocks)
        return offs_arr, nb_arr
    finally:
        for b in range(nblocks):
            free(bufs[b])
        free(bufs)
        free(used)
        free(status)


cdef void _concat(object nb_arr, int** bufs, Py_ssize_t* used, long long[::1] bounds,
                  long long[::1] offs, Py_ssize_t nblocks):
    cdef int[::1] nb = nb_arr
    cdef Py_ssize_t b
    for b in range(nblocks):
        if used[b] > 0:
            memcpy(&nb[offs[bounds[b]]], bufs[b], used[b] * sizeof(int))


def displaced(double[:, ::1] x, double[:, ::1] x0, int[::1] idx, CBox box, double dmax,
              Py_ssize_t limit):
    """The particles of idx whose minimum-image |x_i - x0_i| exceeds dmax, in idx order
    (int32), or None when there are more than `limit` of them."""
    cdef Py_ssize_t q, i, n = 0
    cdef double d[3]
    cdef double d2max = dmax * dmax
    out_arr = np.empty(limit + 1, dtype=np.int32)
    cdef int[::1] out = out_arr
    with nogil:
        for q in range(idx.shape[0]):
            i = idx[q]
            d[0] = x[i, 0] - x0[i, 0]
            d[1] = x[i, 1] - x0[i, 1]
            d[2] = x[i, 2] - x0[i, 2]
            min_image(&box.b, d)
            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > d2max:
                if n == limit:
                    n = limit + 1
                    break
                out[n] = <int> i
                n += 1
    if n > limit:
        return None
    return out_arr[:n].copy()


def rows_hold_all_within(double[:, ::1] x, int[::1] movers, long long[::1] rows,
                         long long[::1] offs, int[::1] nbrs, int[:, ::1] coord,
                         long long[::1] start, int[::1] lst, int[::1] ncell, lo,
                         double[::1] cell_size, CBox box, double h):
    """Whether the rows of the particles `movers` (rows[k]: the row of movers[k]) still
    hold every particle now within h of them (current positions x).

    The cells (coord, start, lst) are those of the list's build.  A particle that has
    moved at most `dmax` since the build lies within h + dmax of a mover's present
    place, inside the stencil of the cell that place falls in as long as h + dmax is
    at most the cutoff; the movers themselves are tested pairwise.  Used to keep a
    list whose displacement test failed because of a few particles (a bounce-back's
    jump, the fastest drops): the pairs between the others are safe by the usual
    test (each moved at most skin/2)."""
    cdef Py_ssize_t nm = movers.shape[0], k, kk, t, cid, n = x.shape[0]
    cdef int i, j, a, b, c, ax, nxc, nyc, nzc
    cdef int cx[STENCIL]
    cdef int cy[STENCIL]
    cdef int cz[STENCIL]
    cdef int ci[3]
    cdef int nc[3]
    cdef double d[3]
    cdef double h2 = h * h, u
    cdef bint ok = True
    mark_arr = np.zeros(n, dtype=np.int64)
    cdef long long[::1] mark = mark_arr
    cdef double lov[3]
    for ax in range(3):
        lov[ax] = lo[ax]
        nc[ax] = ncell[ax]
    with nogil:
        for k in range(nm):
            i = movers[k]
            for kk in range(offs[rows[k]], offs[rows[k] + 1]):
                mark[nbrs[kk]] = k + 1
            # the cell of i's present place in the build's grid
            for ax in range(3):
                u = x[i, ax] - lov[ax]
                ci[ax] = <int> floor(u / cell_size[ax])
                if box.b.periodic[ax]:      # (wrapped positions: only round-off)
                    ci[ax] = ((ci[ax] % nc[ax]) + nc[ax]) % nc[ax]
                elif ci[ax] < 0:            # clamped, as bin_particles does
                    ci[ax] = 0
                elif ci[ax] >= nc[ax]:
                    ci[ax] = nc[ax] - 1
            nxc = axis_cells(ci[0], nc[0], box.b.periodic[0], cx)
            nyc = axis_cells(ci[1], nc[1], box.b.periodic[1], cy)
            nzc = axis_cells(ci[2], nc[2], box.b.periodic[2], cz)
            for c in range(nzc):
                for b in range(nyc):
                    for a in range(nxc):
                        cid = (<Py_ssize_t> cz[c] * nc[1] + cy[b]) * nc[0] + cx[a]
                        for t in range(start[cid], start[cid + 1]):
                            j = lst[t]
                            if j == i or mark[j] == k + 1:
                                continue
                            d[0] = x[i, 0] - x[j, 0]
                            d[1] = x[i, 1] - x[j, 1]
                            d[2] = x[i, 2] - x[j, 2]
                            min_image(&box.b, d)
                            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < h2:
                                ok = False
                                break
                        if not ok:
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if not ok:
                break
            # the other movers, wherever they are now
            for kk in range(nm):
                j = movers[kk]
                if j == i or mark[j] == k + 1:
                    continue
                d[0] = x[i, 0] - x[j, 0]
                d[1] = x[i, 1] - x[j, 1]
                d[2] = x[i, 2] - x[j, 2]
                min_image(&box.b, d)
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < h2:
                    ok = False
                    break
            if not ok:
                break
    return bool(ok)


def two_largest_displacements(double[:, ::1] x, double[:, ::1] x0, int[::1] idx, CBox box):
    """The two largest minimum-image |x_i - x0_i| over idx, as (first, second).

    Two particles that were beyond h + skin at the build can have come within h
    only if their displacements sum to more than the skin; a fixed solid only if
    the fluid particle moved more than the skin.  So the list stays valid while
    first + second <= skin, which tolerates one fast particle twice as long as
    the usual 2 max |d| <= skin."""
    cdef Py_ssize_t q, i
    cdef double d[3]
    cdef double m1 = 0.0, m2 = 0.0, r2
    with nogil:
        for q in range(idx.shape[0]):
            i = idx[q]
            d[0] = x[i, 0] - x0[i, 0]
            d[1] = x[i, 1] - x0[i, 1]
            d[2] = x[i, 2] - x0[i, 2]
            min_image(&box.b, d)
            r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
            if r2 > m1:
                m2 = m1
                m1 = r2
            elif r2 > m2:
                m2 = r2
    return sqrt(m1), sqrt(m2)


cdef inline double fmod_pos(double u, double L) noexcept nogil:
    """u mod L in [0, L), robust to round-off at the seam."""
    cdef double r = fmod(u, L)
    if r < 0.0:
        r += L
    if r >= L:
        r = 0.0
    return r


def wrap_periodic(double[:, ::1] x, int[::1] idx, CBox box):
    """Map positions of idx back into [lo, lo+L) along the periodic axes."""
    cdef Py_ssize_t q, i
    cdef int a
    with nogil:
        for q in range(idx.shape[0]):
            i = idx[q]
            for a in range(3):
                if box.b.periodic[a]:
                    if x[i, a] < box.b.lo[a] or x[i, a] >= box.b.lo[a] + box.b.L[a]:
                        x[i, a] = box.b.lo[a] + fmod_pos(x[i, a] - box.b.lo[a], box.b.L[a])


def transpose_rows(long long[::1] offs, int[::1] nbrs, int[::1] query, signed char[::1] phase,
                   int want):
    """Rows of the `want`-phase particles built by transposing a neighbour list.

    The cutoff test is symmetric, so j is in row i exactly when i is in row j: the
    rows of the solids next to fluid follow from the fluid rows in O(pairs), with
    no second cell search.  Returns (active int32: the `want`-phase particles found
    in any row, ascending; offsets int64; neighbours int32 ascending within a row,
    in the order of `query`; has uint8 per input row: 1 if it holds such a particle).
    Serial and order-fixed, so the result does not depend on the thread count.
    """
    cdef Py_ssize_t nq = query.shape[0], n = phase.shape[0], q, k, j, r, na = 0
    cnt_arr = np.zeros(n, dtype=np.int64)
    has_arr = np.zeros(nq, dtype=np.uint8)
    cdef long long[::1] cnt = cnt_arr
    cdef unsigned char[::1] has = has_arr
    with nogil:
        for q in range(nq):
            for k in range(offs[q], offs[q + 1]):
                j = nbrs[k]
                if phase[j] == want:
                    cnt[j] += 1
                    has[q] = 1
        for j in range(n):
            if cnt[j] > 0:
                na += 1
    active_arr = np.empty(na, dtype=np.int32)
    roff_arr = np.zeros(na + 1, dtype=np.int64)
    cdef int[::1] active = active_arr
    cdef long long[::1] roff = roff_arr
    row_arr = np.full(n, -1, dtype=np.int64)
    cdef long long[::1] row = row_arr
    with nogil:
        r = 0
        for j in range(n):
            if cnt[j] > 0:
                active[r] = <int> j
                row[j] = r
                roff[r + 1] = roff[r] + cnt[j]
                cnt[j] = roff[r]          # reused as the fill cursor
                r += 1
    out_arr = np.empty(roff[na], dtype=np.int32)
    cdef int[::1] out = out_arr
    with nogil:
        for q in range(nq):
            for k in range(offs[q], offs[q + 1]):
                j = nbrs[k]
                if phase[j] == want:
                    out[cnt[j]] = query[q]
                    cnt[j] += 1
    return active_arr, roff_arr, out_arr, has_arr


def select_rows(long long[::1] offs, int[::1] nbrs, int[::1] query, long long[::1] sel):
    """Sub-list of a CSR neighbour list: the rows `sel` (indices into `query`), in order."""
    cdef Py_ssize_t ns = sel.shape[0], s, q
    so_arr = np.zeros(ns + 1, dtype=np.int64)
    sq_arr = np.empty(ns, dtype=np.int32)
    cdef long long[::1] so = so_arr
    cdef int[::1] sq = sq_arr
    for s in range(ns):
        q = sel[s]
        so[s + 1] = so[s] + offs[q + 1] - offs[q]
        sq[s] = query[q]
    sn_arr = np.empty(so[ns], dtype=np.int32)
    cdef int[::1] sn = sn_arr
    with nogil:
        for s in range(ns):
            q = sel[s]
            if offs[q + 1] > offs[q]:
                memcpy(&sn[so[s]], &nbrs[offs[q]], (offs[q + 1] - offs[q]) * sizeof(int))
    return so_arr, sn_arr, sq_arr



def half_rows(long long[::1] offs, int[::1] nbrs, int[::1] query, signed char[::1] phase,
              int[::1] slab, int nslab, int n_threads=1):
    """Half list (each fluid-fluid pair once) of a full fluid list, grouped in slabs.

    Row q (particle i = query[q]) keeps, in list order, its solid neighbours and the
    fluid neighbours j > i.  ``slab`` gives each particle its slab (a band of cell
    planes along z at least one cutoff wide, numbered up the cell order; the rows
    must be in slab order, as they are after the cell-order sort).  Then j > i lies
    in the slab of i or the next one, except across a periodic z boundary: those
    entries (rows of slab 0, fluid j in a slab > 1) are listed apart.
    Returns (hoffs int64, hnb int32, slab_rows int64 (nslab+1): the rows of slab s are
    slab_rows[s]:slab_rows[s+1]; wrap_k int64, wrap_q int64: entry and row of each
    wrap-around entry).
    """
    cdef Py_ssize_t nq = query.shape[0], q, k, j, w, s, wend
    cdef int i
    hoffs_arr = np.zeros(nq + 1, dtype=np.int64)
    srow_arr = np.zeros(nslab + 1, dtype=np.int64)
    cdef long long[::1] hoffs = hoffs_arr
    cdef long long[::1] srow = srow_arr
    cdef bint ordered = True
    with nogil:
        for q in range(1, nq):
            if slab[query[q]] < slab[query[q - 1]]:
                ordered = False
                break
    if not ordered:
        raise ValueError("half_rows: the rows are not in slab order")
    s = 0
    for q in range(nq):
        while s < slab[query[q]]:
            s += 1
            srow[s] = q
    while s < nslab:
        s += 1
        srow[s] = nq
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = query[q]
            w = 0
            for k in range(offs[q], offs[q + 1]):     # kept: a solid j, or a fluid j > i
                j = nbrs[k]
                w = w + ((phase[j] != 0) | (j > i))
            hoffs[q + 1] = w
        for q in range(nq):
            hoffs[q + 1] += hoffs[q]
    hnb_arr = np.empty(hoffs[nq], dtype=np.int32)
    cdef int[::1] hnb = hnb_arr
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            i = query[q]
            w = hoffs[q]
            wend = hoffs[q + 1]
            # without a branch on the test: every entry is written to the next free slot
            # and kept when it passes; the slot past the row's end belongs to the next
            # row (maybe another thread's), so nothing is written there
            for k in range(offs[q], offs[q + 1]):
                j = nbrs[k]
                if w < wend:
                    hnb[w] = <int> j
                w = w + ((phase[j] != 0) | (j > i))
    # the entries across a periodic z boundary: rows of slab 0, fluid j beyond slab 1
    cdef Py_ssize_t nw = 0
    if nslab > 2:
        with nogil:
            for k in range(hoffs[srow[0]], hoffs[srow[1]]):
                j = hnb[k]
                if phase[j] == 0 and slab[j] > 1:
                    nw += 1
    wk_arr = np.empty(nw, dtype=np.int64)
    wq_arr = np.empty(nw, dtype=np.int64)
    cdef long long[::1] wk = wk_arr
    cdef long long[::1] wq = wq_arr
    if nw > 0:
        w = 0
        with nogil:
            for q in range(srow[0], srow[1]):
                for k in range(hoffs[q], hoffs[q + 1]):
                    j = hnb[k]
                    if phase[j] == 0 and slab[j] > 1:
                        wk[w] = k
                        wq[w] = q
                        w += 1
    return hoffs_arr, hnb_arr, srow_arr, wk_arr, wq_arr



cdef long long count_row(int i, long long k0, long long k1, const double[:, ::1] x,
                         const int[::1] nbrs, const BoxC* box, double r2,
                         const unsigned char* mp) noexcept nogil:
    cdef double d[3]      # local: private to the thread
    cdef long long k, c = 0
    cdef int j
    for k in range(k0, k1):
        j = nbrs[k]
        if mp != NULL and mp[j] == 0:
            continue
        d[0] = x[i, 0] - x[j, 0]
        d[1] = x[i, 1] - x[j, 1]
        d[2] = x[i, 2] - x[j, 2]
        min_image(box, d)
        if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2:
            c += 1
    return c


def count_within(double[:, ::1] x, int[::1] query, long long[::1] offs, int[::1] nbrs,
                 CBox box, double r, unsigned char[::1] mask=None, int n_threads=1):
    """Per row q: the neighbours of query[q] closer than r (only those with mask[j] set,
    if a mask is given).  A gather over the rows (int64 per row)."""
    cdef Py_ssize_t nq = query.shape[0], q
    out_arr = np.zeros(nq, dtype=np.int64)
    if nq == 0:
        return out_arr
    cdef long long[::1] out = out_arr
    cdef const unsigned char* mp = NULL
    if mask is not None:
        if mask.shape[0] < x.shape[0]:
            raise ValueError("count_within: the mask needs one entry per particle")
        mp = &mask[0]
    with nogil:
        for q in prange(nq, num_threads=n_threads, schedule="static"):
            out[q] = count_row(query[q], offs[q], offs[q + 1], x, nbrs, &box.b, r * r, mp)
    return out_arr


cdef double nearest_row(int i, long long k0, long long k1, const double[:, ::1] x,
                        const int[::1] nbrs, const BoxC* box, double r2,
                        const unsigned char* mp) noexcept nogil:
    cdef double d[3]      # local: private to the thread
    cdef double best = r2, s
    cdef long long k
    cdef int j
    for k in range(k0, k1):
        j = nbrs[k]
        if mp[j] == 0:
            continue
        d[0] = x[i, 0] - x[j, 0]
        d[1] = x[i, 1] - x[j, 1]
        d[2] = x[i, 2] - x[j, 2]
        min_image(box, d)
        s = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        if s < best:
            best = s
    return sqrt(best)


def nearest_within(double[:, ::1] x, int[::1] query, long long[::1] offs, int[::1] nbrs,
                   CBox box, double r, unsigned char[::1] mask, long long[::1] rows=None,
                   int n_threads=1):
    """Per row q (or per entry of `rows`, indices of rows): the distance from query[q] to
    its nearest neighbour j with mask[j] set, 0 if mask[query[q]] is set itself, r if
    none is closer than r.  A gather over the rows."""
    cdef Py_ssize_t nq = query.shape[0] if rows is None else rows.shape[0], t, q
    out_arr = np.empty(nq, dtype=np.float64)
    if nq == 0:
        return out_arr
    if mask.shape[0] < x.shape[0]:
        raise ValueError("nearest_within: the mask needs one entry per particle")
    cdef double[::1] out = out_arr
    cdef const unsigned char* mp = &mask[0]
    cdef bint all_rows = rows is None
    if not all_rows and (np.min(rows) < 0 or np.max(rows) >= query.shape[0]):
        raise ValueError("nearest_within: rows out of range")
    with nogil:
        for t in prange(nq, num_threads=n_threads, schedule="static"):
            q = t if all_rows else rows[t]
            if mp[query[q]]:
                out[t] = 0.0
            else:
                out[t] = nearest_row(query[q], offs[q], offs[q + 1], x, nbrs, &box.b, r * r, mp)
    return out_arr

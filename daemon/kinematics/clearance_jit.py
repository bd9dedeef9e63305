"""Compiled parts of :class:`daemon.kinematics.clearance.RockCloud`'s bounded nearest-point
queries: the screen (which points lie in a grid cell near the rock) and the search for the points
it passes (columns of cells over the rock points sorted by cell).

A whole pass's link samples are a few hundred thousand points, of which a few per cent are near
the rock. In numpy the screen (cell index, clip, flat index, look-up) is five passes over the
points with their temporaries, ~0.2 µs a point, several times the cost of the search it leaves;
compiled, it is one pass. The search answers what a k-d tree's bounded query does, in about half
its time on a plan's link samples. Building the cloud (one point per voxel, the search's cells,
the occupancy grid and its dilation) is compiled too: numpy's reductions along the short axis of
(M, 3) and its sorts by cell made it the planner's critical path on scans; a radix sort of the
cells' keys and a counting sort into the search's cells do in one or two passes what the sorts
did, with the same order. So are the clearance cloud's screens of floating returns
(daemon/planning/surface.py: the median rule of a cell's rock and the isolation of a return in
its voxels), sorts and look-ups of a few hundred thousand keys each. Importing this module
imports numba, so clearance.py and surface.py import it on first use."""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.chain import F64


@numba.njit(cache=True, nogil=True)
def near_points(x: F64, origin: F64, inv_cell: float, last: NDArray[np.int64],
                strides: NDArray[np.int64], near: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Indices of the points x (K, 3) whose grid cell (clipped into the grid) is marked in the
    flat ``near`` grid; the same cells as RockCloud's numpy screen."""
    K = x.shape[0]
    out = np.empty(K, dtype=np.int64)
    m = 0
    for k in range(K):
        flat = 0
        for a in range(3):
            c = math.floor((x[k, a] - origin[a]) * inv_cell)
            c = min(max(c, 0), last[a])
            flat += c * strides[a]
        if near[flat]:
            out[m] = k
            m += 1
    return out[:m]


_DIGIT = 16  # bits of the radix sort's digit (65 536 counts: within the caches)


@numba.njit(cache=True, nogil=True)
def box(points: F64) -> tuple[F64, F64]:
    """The least and the greatest coordinate of points (M, 3) along each axis."""
    lo = points[0].copy()
    hi = points[0].copy()
    for i in range(1, points.shape[0]):
        for a in range(3):
            v = points[i, a]
            if v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
    return lo, hi


@numba.njit(cache=True, nogil=True)
def radix_order(key: NDArray[np.int64], top: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """A stable argsort of keys all in [0, ``top``) (np.argsort(key, kind="stable")), by a
    least-significant-digit radix sort, and the keys in that order."""
    n = key.shape[0]
    order = np.arange(n)
    keys = key.copy()
    other = np.empty(n, dtype=np.int64)
    other_keys = np.empty(n, dtype=np.int64)
    mask = (1 << _DIGIT) - 1
    shift = 0
    while shift < 63 and (top - 1) >> shift > 0:
        count = np.zeros(mask + 2, dtype=np.int64)
        for i in range(n):
            count[((keys[i] >> shift) & mask) + 1] += 1
        for d in range(mask + 1):
            count[d + 1] += count[d]
        for i in range(n):
            d = (keys[i] >> shift) & mask
            other[count[d]] = order[i]
            other_keys[count[d]] = keys[i]
            count[d] += 1
        order, other = other, order
        keys, other_keys = other_keys, keys
        shift += _DIGIT
    return order, keys


@numba.njit(cache=True, nogil=True)
def first_of_each(key: NDArray[np.int64], top: int) -> NDArray[np.int64]:
    """The index of the first occurrence of each distinct key (all in [0, ``top``)), in order
    of the keys: np.unique(key, return_index=True)[1]."""
    order, keys = radix_order(key, top)
    first = np.empty(key.shape[0], dtype=np.int64)
    m = 0
    for i in range(key.shape[0]):
        if i == 0 or keys[i] != keys[i - 1]:
            first[m] = order[i]
            m += 1
    return first[:m]


@numba.njit(cache=True, nogil=True)
def voxel_keys(points: F64, voxel: float, margin: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each point's voxel of ``voxel`` as a linear key (x major) in a box of voxels from the
    points' lowest to their highest, ``margin`` voxels wider on every side, and the box's span."""
    n = points.shape[0]
    vox = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for a in range(3):
            vox[i, a] = math.floor(points[i, a] / voxel)
    lo = vox[0].copy()
    hi = vox[0].copy()
    for i in range(n):
        for a in range(3):
            lo[a] = min(lo[a], vox[i, a])
            hi[a] = max(hi[a], vox[i, a])
    span = hi - lo + 1 + 2 * margin
    key = np.empty(n, dtype=np.int64)
    for i in range(n):
        key[i] = (((vox[i, 0] - lo[0] + margin) * span[1] + vox[i, 1] - lo[1] + margin) * span[2]
                  + vox[i, 2] - lo[2] + margin)
    return key, span


@numba.njit(cache=True, nogil=True)
def counting_order(key: NDArray[np.int64], top: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """A stable argsort of keys all in [0, ``top``) by one counting pass, and where each key's
    run starts in that order (``top`` + 1: the count last)."""
    n = key.shape[0]
    start = np.zeros(top + 1, dtype=np.int64)
    for i in range(n):
        start[key[i] + 1] += 1
    for c in range(top):
        start[c + 1] += start[c]
    at = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[at[key[i]]] = i
        at[key[i]] += 1
    return order, start


@numba.njit(cache=True, nogil=True)
def thin_cloud(pts: F64, nrm: F64, voxel: float) -> tuple[int, F64, F64]:
    """Points (M, 3) with normals thinned to the first point of each voxel of ``voxel``, the
    voxels in order of their linear key (x major), the normals scaled to unit length; or a
    status: 1 a coordinate is not finite, 2 a normal is (nearly) the zero vector (0: neither)."""
    n = pts.shape[0]
    for i in range(n):
        for a in range(3):
            if not (math.isfinite(pts[i, a]) and math.isfinite(nrm[i, a])):
                return 1, pts[:0], nrm[:0]
    for i in range(n):
        if math.sqrt(nrm[i, 0] * nrm[i, 0] + nrm[i, 1] * nrm[i, 1] + nrm[i, 2] * nrm[i, 2]) < 1e-12:
            return 2, pts[:0], nrm[:0]
    key, span = voxel_keys(pts, voxel, 0)
    first = first_of_each(key, span[0] * span[1] * span[2])
    out_p = np.empty((first.shape[0], 3))
    out_n = np.empty((first.shape[0], 3))
    for k in range(first.shape[0]):
        i = first[k]
        # the norm as numpy's (x² + y²) + z², so the unit normals are the same to the bit
        length = math.sqrt(nrm[i, 0] * nrm[i, 0] + nrm[i, 1] * nrm[i, 1] + nrm[i, 2] * nrm[i, 2])
        for a in range(3):
            out_p[k, a] = pts[i, a]
            out_n[k, a] = nrm[i, a] / length
    return 0, out_p, out_n


@numba.njit(cache=True, nogil=True)
def sort_into_cells(points: F64, base: F64, h: float, dims: NDArray[np.int64]
                    ) -> tuple[NDArray[np.int64], NDArray[np.int64], F64]:
    """The points' order by their cell of ``h`` from ``base`` (clipped into ``dims``; x major,
    ties in the points' order: a stable argsort of the cells' keys), the first point of each
    cell (and the count last), and the points in that order (a counting sort)."""
    n = points.shape[0]
    flat = np.empty(n, dtype=np.int64)
    for i in range(n):
        f = 0
        for a in range(3):
            f = f * dims[a] + min(math.floor((points[i, a] - base[a]) / h), dims[a] - 1)
        flat[i] = f
    order, start = counting_order(flat, dims[0] * dims[1] * dims[2])
    ordered = np.empty((n, 3))
    for k in range(n):
        for a in range(3):
            ordered[k, a] = points[order[k], a]
    return order, start, ordered


@numba.njit(cache=True, nogil=True)
def occupied_cells(points: F64, origin: F64, cell: float, pad: int
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The cells of ``cell`` from ``origin`` that hold a point (K, 3), in order of their linear
    key (x major), and the grid's shape: ``pad`` cells beyond the last."""
    n = points.shape[0]
    cells = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for a in range(3):
            cells[i, a] = math.floor((points[i, a] - origin[a]) / cell)
    shape = cells[0].copy()
    for i in range(n):
        for a in range(3):
            shape[a] = max(shape[a], cells[i, a])
    shape += pad + 1
    key = np.empty(n, dtype=np.int64)
    for i in range(n):
        key[i] = (cells[i, 0] * shape[1] + cells[i, 1]) * shape[2] + cells[i, 2]
    first = first_of_each(key, shape[0] * shape[1] * shape[2])
    out = np.empty((first.shape[0], 3), dtype=np.int64)
    for k in range(first.shape[0]):
        for a in range(3):
            out[k, a] = cells[first[k], a]
    return out, shape


@numba.njit(cache=True, nogil=True)
def in_front_of_median(station: F64, arc: F64, r: F64, cell: float, offset: float,
                       min_points: int) -> NDArray[np.bool_]:
    """For points at ``station`` and ``arc`` (m along the lining) with radius ``r``: whether
    their cell of ``cell`` × ``cell`` holds at least ``min_points`` points and their radius is
    more than ``offset`` below the median of the cell's (the lower median of an even count)."""
    n = r.shape[0]
    si = np.empty(n, dtype=np.int64)
    ai = np.empty(n, dtype=np.int64)
    for i in range(n):
        si[i] = math.floor(station[i] / cell)
        ai[i] = math.floor(arc[i] / cell)
    s0, a0 = si.min(), ai.min()
    a_span = ai.max() - a0 + 1
    key = (si - s0) * a_span + (ai - a0)
    order, keys = radix_order(key, (si.max() - s0 + 1) * a_span)
    out = np.zeros(n, dtype=np.bool_)
    values = np.empty(n)
    start = 0
    for i in range(1, n + 1):
        if i < n and keys[i] == keys[start]:
            continue
        count = i - start
        if count >= min_points:
            for j in range(count):
                values[j] = r[order[start + j]]
            cell_r = values[:count]
            cell_r.sort()
            median = cell_r[(count - 1) // 2]
            for j in range(start, i):
                out[order[j]] = median - r[order[j]] > offset
        start = i
    return out


@numba.njit(cache=True, nogil=True)
def alone_in_voxels(points: F64, cand: NDArray[np.int64], cell: float) -> NDArray[np.bool_]:
    """Of the points ``cand`` of ``points`` (M, 3), which have no other point in their voxel of
    ``cell`` nor in the 26 round it: the voxels' keys sorted once (a radix sort), each
    candidate's nine columns of three voxels looked up by bisection."""
    n = points.shape[0]
    # a voxel of margin on every side: a neighbour's key never wraps into another column
    key, span = voxel_keys(points, cell, 1)
    _, keys = radix_order(key, span[0] * span[1] * span[2])
    out = np.empty(cand.shape[0], dtype=np.bool_)
    for c in range(cand.shape[0]):
        total = 0
        for a in range(-1, 2):
            for b in range(-1, 2):
                first = key[cand[c]] + (a * span[1] + b) * span[2] - 1
                j = np.searchsorted(keys, first)
                while j < n and keys[j] <= first + 2 and total < 2:
                    total += 1
                    j += 1
        out[c] = total == 1
    return out


@numba.njit(cache=True, nogil=True)
def dilate_ball(cells: NDArray[np.int64], shape: NDArray[np.int64], cost: NDArray[np.int64],
                limit: int) -> NDArray[np.bool_]:
    """The cells (a grid of ``shape``) of the ball round the occupied cells ``cells`` (K, 3):
    those at an offset (dx, dy, dz) from one with cost[|dx|] + cost[|dy|] + cost[|dz|] ≤ ``limit``
    (|d| < len(cost)), within the grid.

    A sum of costs per axis is a separable minimum: the least cost along z from the occupied
    cells, then along y, then along x, each a pass over planes of x (in 16-bit lanes) instead of
    writing every occupied cell's ~1 000-cell ball (most cells of a shell's dilation are written
    by dozens of its cells). The planes go through a ring of the 2·r + 1 the pass along x needs:
    the memory beyond the result is that ring's, not the grid's twice over."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    r = cost.shape[0] - 1
    ring = 2 * r + 1
    cap = np.uint16(limit + 1)  # any cost above the limit is as good as this (sums stay in 16 bits)
    c16 = np.empty(r + 1, dtype=np.uint16)
    for d in range(r + 1):
        c16[d] = min(cost[d], limit + 1)
    # the cells by plane of x (a counting sort)
    first = np.zeros(nx + 1, dtype=np.int64)
    for k in range(cells.shape[0]):
        first[cells[k, 0] + 1] += 1
    for x in range(nx):
        first[x + 1] += first[x]
    at = first[:-1].copy()
    by_x = np.empty(cells.shape[0], dtype=np.int64)
    for k in range(cells.shape[0]):
        by_x[at[cells[k, 0]]] = k
        at[cells[k, 0]] += 1
    plane = ny * nz
    along_z = np.empty(plane, dtype=np.uint16)
    along_y = np.empty((ring, plane), dtype=np.uint16)
    filled = np.zeros(ring, dtype=np.bool_)  # whether a ring plane has any cost below the cap
    near = np.zeros((nx, plane), dtype=np.bool_)
    least = np.empty(plane, dtype=np.uint16)
    top = np.uint16(limit)
    for x in range(nx + r):
        if x < nx:
            slot = x % ring
            filled[slot] = first[x + 1] > first[x]
            if filled[slot]:
                along_z[:] = cap
                for n in range(first[x], first[x + 1]):
                    k = by_x[n]
                    y, z = cells[k, 1], cells[k, 2]
                    for dz in range(max(-r, -z), min(r, nz - 1 - z) + 1):
                        c = c16[abs(dz)]
                        if c < along_z[y * nz + z + dz]:
                            along_z[y * nz + z + dz] = c
                # whole planes as one loop of ny·nz, the sums kept in 16 bits (numba would widen
                # them to 64) and the indices non-negative (no wrap-around check): vectorised
                out = along_y[slot]
                out[:] = cap
                for dy in range(max(-r, 1 - ny), min(r, ny - 1) + 1):
                    n, c = (ny - abs(dy)) * nz, c16[abs(dy)]
                    dst = out[max(0, -dy) * nz:max(0, -dy) * nz + n]
                    src = along_z[max(0, dy) * nz:max(0, dy) * nz + n]
                    for i in range(n):
                        dst[i] = min(dst[i], np.uint16(src[i] + c))
        xo = x - r  # the plane whose window of planes xo − r … xo + r is in the ring now
        if xo < 0:
            continue
        least[:] = cap
        for dx in range(max(-r, -xo), min(r, nx - 1 - xo) + 1):
            if filled[(xo + dx) % ring]:
                row, c = along_y[(xo + dx) % ring], c16[abs(dx)]
                for i in range(plane):
                    least[i] = min(least[i], np.uint16(row[i] + c))
        hit = near[xo]
        for i in range(plane):
            hit[i] = least[i] <= top
    return near.reshape(nx, ny, nz)


@numba.njit(cache=True, nogil=True, inline="always")
def _gap2(d: int, u: float, cell_m: float, slack: float) -> float:
    """The squared least distance along one axis from a query at fraction ``u`` of its cell to
    the cell ``d`` cells away (0 for its own), less ``slack`` against rounding."""
    if d > 0:
        g = (d - u) * cell_m - slack
    elif d < 0:
        g = (-d - 1 + u) * cell_m - slack
    else:
        return 0.0
    return g * g if g > 0.0 else 0.0


@numba.njit(cache=True, nogil=True)
def nearest_in_columns(x: F64, lo: int, hi: int, d: F64, idx: NDArray[np.int64], base: F64,
                       cell_m: float, dims: NDArray[np.int64], start: NDArray[np.int64], pts: F64,
                       order: NDArray[np.int64], columns: NDArray[np.int64], key: F64,
                       bound2: float) -> None:
    """Rows lo…hi of the nearest rock point within the bound of points x (K, 3): its distance
    into ``d`` (inf beyond) and index into ``idx`` (len(pts) beyond).

    The rock points ``pts`` are sorted by cell of ``cell_m`` on a grid of ``dims`` cells from
    ``base`` (x major, z minor: a column of cells along z is one run of points), ``start`` the
    first point of each cell (and the count last), ``order`` each sorted point's index in the
    caller's order. ``columns`` (C, 2): the (dx, dy) offsets of the columns that can hold a point
    within the bound, in ascending order of ``key``, a lower bound on the squared distance to
    them from anywhere in the query's cell. The search stops at the first column whose key is not
    below the best squared distance found (``bound2`` at first), skips a column whose squared
    distance from the query itself is not below it, and in the others looks only at the cells
    along z that can hold a nearer point. A point replaces the best only when strictly nearer: of
    points tied for the nearest, the first met in this order."""
    M = pts.shape[0]
    slack = 1e-9 * cell_m  # the gaps are lower bounds less this, against rounding at cell faces
    for k in range(lo, hi):
        px, py, pz = x[k, 0], x[k, 1], x[k, 2]
        tx, ty, tz = (px - base[0]) / cell_m, (py - base[1]) / cell_m, (pz - base[2]) / cell_m
        cx, cy, cz = math.floor(tx), math.floor(ty), math.floor(tz)
        ux, uy, uz = tx - cx, ty - cy, tz - cz
        best = bound2
        found = M
        for o in range(columns.shape[0]):
            if key[o] >= best:
                break
            dx, dy = columns[o, 0], columns[o, 1]
            gx = cx + dx
            gy = cy + dy
            if gx < 0 or gx >= dims[0] or gy < 0 or gy >= dims[1]:
                continue
            g2 = _gap2(dx, ux, cell_m, slack) + _gap2(dy, uy, cell_m, slack)
            if g2 >= best:
                continue
            # cells cz + m (m > 0) are (m − uz) cells away along z, cells cz − m (m > 0) m − 1 + uz
            reach = (math.sqrt(best - g2) + slack) / cell_m
            z0 = max(cz - math.floor(1.0 - uz + reach), 0)
            z1 = min(cz + math.floor(uz + reach), dims[2] - 1)
            if z0 > z1:
                continue
            col = (gx * dims[1] + gy) * dims[2]
            for j in range(start[col + z0], start[col + z1 + 1]):
                ex = pts[j, 0] - px
                ey = pts[j, 1] - py
                ez = pts[j, 2] - pz
                s = ex * ex + ey * ey + ez * ez
                if s < best:
                    best = s
                    found = j
        if found < M:
            d[k] = math.sqrt(best)
            idx[k] = order[found]
        else:
            d[k] = np.inf
            idx[k] = M

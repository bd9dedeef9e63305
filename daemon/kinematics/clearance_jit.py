"""Compiled parts of :class:`daemon.kinematics.clearance.RockCloud`'s bounded nearest-point
queries: the screen (which points lie in a grid cell near the rock) and the search for the points
it passes (columns of cells over the rock points sorted by cell).

A whole pass's link samples are a few hundred thousand points, of which a few per cent are near
the rock. In numpy the screen (cell index, clip, flat index, look-up) is five passes over the
points with their temporaries, ~0.2 µs a point, several times the cost of the search it leaves;
compiled, it is one pass. The search answers what a k-d tree's bounded query does, in about half
its time on a plan's link samples. Importing this module imports numba, so clearance.py imports
it on first use."""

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


@numba.njit(cache=True, nogil=True)
def dilate_ball(cells: NDArray[np.int64], shape: NDArray[np.int64], cost: NDArray[np.int64],
                limit: int) -> NDArray[np.bool_]:
    """The cells (a grid of ``shape``) of the ball round the occupied cells ``cells`` (K, 3):
    those at an offset (dx, dy, dz) from one with cost[|dx|] + cost[|dy|] + cost[|dz|] ≤ ``limit``
    (|d| < len(cost)), within the grid.

    A sum of costs per axis is a separable minimum: the least cost along z from the occupied
    cells, then along y, then along x, each a pass over the grid's rows along z (contiguous, in
    16-bit lanes) instead of writing every occupied cell's ~1 000-cell ball (most cells of a
    shell's dilation are written by dozens of its cells)."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    r = cost.shape[0] - 1
    cap = np.uint16(limit + 1)  # any cost above the limit is as good as this (sums stay in 16 bits)
    c16 = np.empty(r + 1, dtype=np.uint16)
    for d in range(r + 1):
        c16[d] = min(cost[d], limit + 1)
    along_z = np.full((nx, ny, nz), cap, dtype=np.uint16)
    for k in range(cells.shape[0]):
        x, y, z = cells[k, 0], cells[k, 1], cells[k, 2]
        for dz in range(max(-r, -z), min(r, nz - 1 - z) + 1):
            c = c16[abs(dz)]
            if c < along_z[x, y, z + dz]:
                along_z[x, y, z + dz] = c
    # a plane of x at a time, as one loop of ny·nz (the sums kept in 16 bits, numba would widen
    # them to 64; the indices non-negative, no wrap-around check): the loops vectorise
    plane = ny * nz
    src = along_z.reshape(nx, plane)
    along_y = np.full((nx, plane), cap, dtype=np.uint16)
    for x in range(nx):
        for dy in range(max(-r, 1 - ny), min(r, ny - 1) + 1):
            # rows y and y + dy, both inside the grid
            n, c = (ny - abs(dy)) * nz, c16[abs(dy)]
            out = along_y[x, max(0, -dy) * nz:max(0, -dy) * nz + n]
            row = src[x, max(0, dy) * nz:max(0, dy) * nz + n]
            for i in range(n):
                out[i] = min(out[i], np.uint16(row[i] + c))
    near = np.zeros((nx, plane), dtype=np.bool_)
    least = np.empty(plane, dtype=np.uint16)
    top = np.uint16(limit)
    for x in range(nx):
        least[:] = cap
        for dx in range(max(-r, -x), min(r, nx - 1 - x) + 1):
            row, c = along_y[x + dx], c16[abs(dx)]
            for i in range(plane):
                least[i] = min(least[i], np.uint16(row[i] + c))
        hit = near[x]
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

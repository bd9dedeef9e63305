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
def dilate_ball(cells: NDArray[np.int64], shape: NDArray[np.int64], reach: NDArray[np.int64]) -> NDArray[np.bool_]:
    """The cells (a grid of ``shape``) within reach of an occupied cell ``cells`` (K, 3): cell
    c + (dx, dy, dz) for |dz| ≤ reach[|dx|, |dy|] (−1: none), a ball's columns; the grid's border
    is never reached (the caller pads it)."""
    near = np.zeros((shape[0], shape[1], shape[2]), dtype=np.bool_)
    r = reach.shape[0] - 1
    for k in range(cells.shape[0]):
        x, y, z = cells[k, 0], cells[k, 1], cells[k, 2]
        for dx in range(-r, r + 1):
            for dy in range(-r, r + 1):
                h = reach[abs(dx), abs(dy)]
                if h >= 0:
                    near[x + dx, y + dy, z - h:z + h + 1] = True
    return near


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

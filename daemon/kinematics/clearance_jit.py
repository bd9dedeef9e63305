"""Compiled screen of :class:`daemon.kinematics.clearance.RockCloud`'s bounded nearest-point
queries: which points lie in a grid cell near the rock.

A whole pass's link samples are a few hundred thousand points, of which a few per cent are near
the rock. In numpy the screen (cell index, clip, flat index, look-up) is five passes over the
points with their temporaries, ~0.2 µs a point, several times the cost of the k-d tree queries it
leaves; compiled, it is one pass. Importing this module imports numba, so clearance.py imports it
on first use.
"""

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

"""Compiled kernel of the deposition model (daemon/planning/deposition.py): the concrete every
sample of a sprayed path lays on every surface cell within the cut-off of its footprint.

A pass has ~10⁴ samples and the map ~10⁴ cells, about 10⁶ pairs within the cut-off. In numpy the
pairs came from a k-d tree's sparse distance matrix and the formula ran as ~40 array operations
over a million-element temporary each (0.11 s on two threads); here the samples' aim points go
into buckets one cut-off radius wide, each cell looks into the 27 buckets around it, and the
formula runs pair by pair with nothing stored. The formula's parts are deposition.py's own
functions (``sigma_at``, ``kept_share``), compiled from the same source. numba's cache does not
see changes to them: after editing either, delete this module's cache files.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from daemon.kinematics.clearance_jit import counting_order
from daemon.planning.deposition import kept_share, sigma_at
from daemon.planning.surface import F64

_sigma = numba.njit(cache=True)(sigma_at)
_kept = numba.njit(cache=True)(kept_share)

# layout of the parameter vector ``par``
P_EXIT, P_TAN, P_CUT, P_KEPT, P_WALL, P_OVER, P_INC, P_MAX = range(8)


@numba.njit(cache=True, nogil=True)
def lay(aims: F64, pos: F64, dirs: F64, vol: F64, cells: F64, normals: F64, par: F64,
        radius: float) -> F64:
    """Areal volume (m) laid on cells (C, 3) with inward normals (C, 3) by samples at pos (K, 3)
    spraying along dirs (K, 3) with volumes vol (K,), their aim points aims (K, 3); pairs whose
    aim point is farther than ``radius`` from the cell are left out, as are those behind the
    nozzle or beyond ``cutoff`` σ from the axis (see deposition.py for the formula)."""
    K, C = aims.shape[0], cells.shape[0]
    out = np.zeros(C)
    if K == 0 or C == 0:
        return out
    lo, hi = np.empty(3), np.empty(3)
    for a in range(3):
        lo[a], hi[a] = aims[:, a].min(), aims[:, a].max()
    # buckets at least one radius wide (the 27 around a cell then hold every sample within it),
    # and wider where the radius is small against the samples' spread: about one sample per
    # bucket at most, so that memory follows the samples, not the box
    volume = (hi[0] - lo[0] + radius) * (hi[1] - lo[1] + radius) * (hi[2] - lo[2] + radius)
    side = max(radius, (volume / K) ** (1.0 / 3.0))
    dims = np.empty(3, dtype=np.int64)
    for a in range(3):
        dims[a] = int((hi[a] - lo[a]) / side) + 1
    # counting sort of the samples by bucket
    key = np.empty(K, dtype=np.int64)
    for i in range(K):
        b = 0
        for a in range(3):
            b = b * dims[a] + min(int((aims[i, a] - lo[a]) / side), dims[a] - 1)
        key[i] = b
    order, start = counting_order(key, dims[0] * dims[1] * dims[2])
    r2 = radius * radius
    cut2 = par[P_CUT] * par[P_CUT]
    norm = 2.0 * math.pi * par[P_KEPT]
    cb = np.empty(3, dtype=np.int64)
    for j in range(C):
        cx, cy, cz = cells[j, 0], cells[j, 1], cells[j, 2]
        nx, ny, nz = normals[j, 0], normals[j, 1], normals[j, 2]
        outside = False
        for a in range(3):
            f = math.floor((cells[j, a] - lo[a]) / side)
            if f < -1 or f > dims[a]:
                outside = True  # no bucket within one of the cell's
            cb[a] = f
        if outside:
            continue
        acc = 0.0
        for bx in range(max(cb[0] - 1, 0), min(cb[0] + 1, dims[0] - 1) + 1):
            for by in range(max(cb[1] - 1, 0), min(cb[1] + 1, dims[1] - 1) + 1):
                for bz in range(max(cb[2] - 1, 0), min(cb[2] + 1, dims[2] - 1) + 1):
                    b = (bx * dims[1] + by) * dims[2] + bz
                    for k in range(start[b], start[b + 1]):
                        i = order[k]
                        ax, ay, az = aims[i, 0] - cx, aims[i, 1] - cy, aims[i, 2] - cz
                        if ax * ax + ay * ay + az * az > r2:
                            continue
                        vx, vy, vz = cx - pos[i, 0], cy - pos[i, 1], cz - pos[i, 2]
                        dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
                        h = vx * dx + vy * dy + vz * dz
                        if h <= 0.0:
                            continue
                        dist2 = vx * vx + vy * vy + vz * vz
                        rho2 = max(dist2 - h * h, 0.0)
                        sigma = _sigma(par[P_EXIT], par[P_TAN], h)
                        if rho2 >= cut2 * sigma * sigma:
                            continue
                        inv = 1.0 / math.sqrt(max(dist2, 1e-12))
                        cos_inc = min(max(-(vx * nx + vy * ny + vz * nz) * inv, 0.0), 1.0)
                        cos_proj = min(max(-(dx * nx + dy * ny + dz * nz), 0.0), 1.0)
                        dens = math.exp(-0.5 * rho2 / (sigma * sigma)) / (norm * sigma * sigma)
                        acc += vol[i] * dens * cos_proj * _kept(par[P_WALL], par[P_OVER], par[P_INC],
                                                                par[P_MAX], -nz, cos_inc)
        out[j] = acc
    return out

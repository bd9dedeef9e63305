"""Compiled kernels of the planner's geometry: the surface grid's positions and normals
(surface.py), its envelope's rank filter along the stations, the stand-off probe's per-line
estimate (:class:`daemon.planning.surface.LocalSurface`) and the slicing's test of which points
far from a middle plane can be left out of its nearest pairs (slicing.py).

Each is one pass over cells or lines doing what the numpy code did in a dozen passes with (S, A,
3) or (N, k) temporaries, with the same operations in the same order (sums over a line's
neighbours excepted: they differ from numpy's pairwise sums in the last bits). Importing this
module imports numba, so its users import it on first use (:func:`warm` compiles or loads every
kernel).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@numba.njit(cache=True, nogil=True)
def rank_along_rows(x: F64, size: int, rank: int) -> F64:
    """scipy.ndimage's rank filter with footprint (``size``, 1), mode "nearest": every cell the
    ``rank``-th smallest (0-based) of the ``size`` cells centred on it along axis 0, the array's
    edges repeated. Finite input only: the window is kept sorted as it slides down a column (the
    cell leaving it found by equality, the one entering put in its place and moved into order)."""
    n, m = x.shape
    half = size // 2
    out = np.empty_like(x)
    win = np.empty(size)
    col = np.empty(n)
    for j in range(m):
        for i in range(n):
            col[i] = x[i, j]
        for q in range(size):
            win[q] = col[min(max(q - half, 0), n - 1)]
        win.sort()
        out[0, j] = win[rank]
        for i in range(1, n):
            leaving = col[max(i - half - 1, 0)]
            p = 0
            while win[p] != leaving:
                p += 1
            win[p] = col[min(i + half, n - 1)]
            while p > 0 and win[p - 1] > win[p]:
                win[p - 1], win[p] = win[p], win[p - 1]
                p -= 1
            while p < size - 1 and win[p + 1] < win[p]:
                win[p + 1], win[p] = win[p], win[p + 1]
                p += 1
            out[i, j] = win[rank]
    return out


@numba.njit(cache=True, nogil=True)
def _on_section(c: F64, lat: F64, up: F64, i: int, r: float, ca: float, sa: float,
                k: int) -> float:
    return c[i, k] + (r * ca) * lat[i, k] + (r * sa) * up[i, k]


@numba.njit(cache=True, nogil=True)
def grid_geometry(frames: F64, trig: F64, r_pos: F64, r_fit: F64, g_s: F64, g_a: F64,
                  ds: float, da: float) -> tuple[F64, F64, F64]:
    """Cell positions on the surface r_pos, unit inward normals of the local planes (radius
    r_fit, slopes g_s, g_a per cell along the stations and angles) and their areas (S, A).

    ``frames`` (3, 3, S, 3): centre, lateral and up axes at the stations, the stations + ds/2 and
    − ds/2; ``trig`` (3, 2, A): cos and sin of the angles, the angles + da/2 and − da/2. The
    tangents are central differences of the frame over a cell (as ``frame.point`` would give
    them), the normal their cross product turned towards the centre line."""
    n_s, n_a = r_pos.shape
    pos = np.empty((n_s, n_a, 3))
    nrm = np.empty((n_s, n_a, 3))
    area = np.empty((n_s, n_a))
    c, lat, up = frames[0, 0], frames[0, 1], frames[0, 2]
    cp, latp, upp = frames[1, 0], frames[1, 1], frames[1, 2]
    cm, latm, upm = frames[2, 0], frames[2, 1], frames[2, 2]
    t_s = np.empty(3)
    t_a = np.empty(3)
    n = np.empty(3)
    for i in range(n_s):
        for j in range(n_a):
            ca, sa = trig[0, 0, j], trig[0, 1, j]
            r0 = r_fit[i, j]
            hi_s, lo_s = r0 + 0.5 * g_s[i, j], r0 - 0.5 * g_s[i, j]
            hi_a, lo_a = r0 + 0.5 * g_a[i, j], r0 - 0.5 * g_a[i, j]
            inward = 0.0
            for k in range(3):
                pos[i, j, k] = _on_section(c, lat, up, i, r_pos[i, j], ca, sa, k)
                t_s[k] = (_on_section(cp, latp, upp, i, hi_s, ca, sa, k)
                          - _on_section(cm, latm, upm, i, lo_s, ca, sa, k)) / ds
                t_a[k] = (_on_section(c, lat, up, i, hi_a, trig[1, 0, j], trig[1, 1, j], k)
                          - _on_section(c, lat, up, i, lo_a, trig[2, 0, j], trig[2, 1, j], k)) / da
            n[0] = t_s[1] * t_a[2] - t_s[2] * t_a[1]
            n[1] = t_s[2] * t_a[0] - t_s[0] * t_a[2]
            n[2] = t_s[0] * t_a[1] - t_s[1] * t_a[0]
            for k in range(3):
                inward += n[k] * (c[i, k] - _on_section(c, lat, up, i, r0, ca, sa, k))
            sign = -1.0 if inward < 0 else 1.0
            norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
            area[i, j] = norm * ds * da
            div = norm if norm > 0 else 1.0
            for k in range(3):
                nrm[i, j, k] = (sign * n[k]) / div
    return pos, nrm, area


@numba.njit(cache=True, nogil=True)
def probe_lines(x: F64, direction: F64, idx: I64, dist: F64, points: F64, sigma: float,
                min_points: int, outlier_m: float, robust: bool) -> tuple[F64, F64]:
    """One step of LocalSurface.probe for every line (N): from its origin ``x`` along
    ``direction``, its neighbours ``idx`` (N, k) at distances ``dist``: the moved origins and
    the smallest squared distance of a neighbour from the line."""
    n_lines, k = idx.shape
    out = np.empty((n_lines, 3))
    lateral_min = np.empty(n_lines)
    along = np.empty(k)
    lateral2 = np.empty(k)
    w = np.empty(k)
    part = np.empty(k)
    for i in range(n_lines):
        x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
        d0, d1, d2 = direction[i, 0], direction[i, 1], direction[i, 2]
        low = np.inf
        for q in range(k):
            p = idx[i, q]
            a = ((points[p, 0] - x0) * d0 + (points[p, 1] - x1) * d1) + (points[p, 2] - x2) * d2
            along[q] = a
            lateral2[q] = max(dist[i, q] * dist[i, q] - a * a, 0.0)
            low = min(low, lateral2[q])
        sigma2 = sigma * sigma
        if min_points > 0:
            part[:] = lateral2
            part.sort()
            sigma2 = max(sigma2, part[min_points - 1])
        total = 0.0
        moment = 0.0
        for q in range(k):
            w[q] = math.exp(-0.5 * lateral2[q] / sigma2) + 1e-12
            total += w[q]
            moment += w[q] * along[q]
        est = moment / total
        if robust:
            for _ in range(3):
                total = 0.0
                moment = 0.0
                for q in range(k):
                    u = (along[q] - est) / outlier_m
                    wr = w[q] * max(1.0 - u * u, 0.0) ** 2
                    total += wr
                    moment += wr * along[q]
                # all neighbours beyond the cut: the plain mean stands
                if total > 1e-9:
                    est = moment / total
        out[i, 0] = x0 + est * d0
        out[i, 1] = x1 + est * d1
        out[i, 2] = x2 + est * d2
        lateral_min[i] = low
    return out, lateral_min


@numba.njit(cache=True, nogil=True)
def near_bound(x: F64, near: F64, depth: F64, centre: F64, axes: F64, cell: float, reach: int,
               limit: F64) -> NDArray[np.bool_]:
    """For each point x: is one of the points ``near`` (at ``depth`` from a plane with this
    centre and in-plane unit ``axes`` (2, 3)) nearer than ``limit``? Looked for among the points
    nearest the plane in x's cell of the plane (cells ``cell`` wide) and those around it, ring by
    ring out to ``reach`` cells (the rock's slope moves a point's projection off its neighbours'
    cells); False where none of them is."""
    n_near = near.shape[0]
    cu = np.empty(n_near, dtype=np.int64)
    cv = np.empty(n_near, dtype=np.int64)
    for q in range(n_near):
        u = v = 0.0
        for k in range(3):
            u += (near[q, k] - centre[k]) * axes[0, k]
            v += (near[q, k] - centre[k]) * axes[1, k]
        cu[q], cv[q] = math.floor(u / cell), math.floor(v / cell)
    out = np.zeros(x.shape[0], dtype=np.bool_)
    if n_near == 0:
        return out
    lo_u, lo_v = cu.min(), cv.min()
    n_u, n_v = cu.max() - lo_u + 1, cv.max() - lo_v + 1
    rep = np.full((n_u, n_v), -1, dtype=np.int64)
    for q in range(n_near):
        r = rep[cu[q] - lo_u, cv[q] - lo_v]
        if r < 0 or depth[q] < depth[r]:
            rep[cu[q] - lo_u, cv[q] - lo_v] = q
    for i in range(x.shape[0]):
        u = v = 0.0
        for k in range(3):
            u += (x[i, k] - centre[k]) * axes[0, k]
            v += (x[i, k] - centre[k]) * axes[1, k]
        iu, iv = math.floor(u / cell) - lo_u, math.floor(v / cell) - lo_v
        for ring in range(reach + 1):
            for du in range(-ring, ring + 1):
                for dv in range(-ring, ring + 1):
                    if max(abs(du), abs(dv)) != ring or out[i]:
                        continue
                    if iu + du < 0 or iv + dv < 0 or iu + du >= n_u or iv + dv >= n_v:
                        continue
                    r = rep[iu + du, iv + dv]
                    if r >= 0:
                        d2 = 0.0
                        for k in range(3):
                            d2 += (x[i, k] - near[r, k]) ** 2
                        out[i] = d2 < limit[i] * limit[i]
            if out[i]:
                break
    return out


def warm() -> None:
    """Compile (or load from the cache) every kernel on tiny inputs."""
    rank_along_rows(np.zeros((3, 2)), 3, 1)
    grid_geometry(np.ones((3, 3, 2, 3)), np.ones((3, 2, 2)), np.ones((2, 2)), np.ones((2, 2)),
                  np.zeros((2, 2)), np.zeros((2, 2)), 0.1, 0.1)
    probe_lines(np.zeros((1, 3)), np.ones((1, 3)), np.zeros((1, 2), np.int64), np.ones((1, 2)),
                np.ones((1, 3)), 0.1, 1, 0.1, True)
    near_bound(np.zeros((1, 3)), np.ones((2, 3)), np.zeros(2), np.zeros(3), np.eye(3)[:2], 0.1, 1,
               np.ones(1))

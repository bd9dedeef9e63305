"""Compiled kernels of the planner's geometry: the surface grid's positions and normals
(surface.py), its footprint planes' moments, its envelope's rank filter along the stations, the
stand-off probe's nearest points and per-line estimate (:class:`daemon.planning.surface.
LocalSurface`) and the slicing's test of which points far from a middle plane can be left out of
its nearest pairs (slicing.py); and whether a sensor saw a point past the obstacles (the
shadows of the clearance cloud, surface.py), and the innermost return per cell of the lining
(its unseen cells, surface.py).

Each is one pass over cells or lines doing what the numpy code did in a dozen passes with (S, A,
3) or (N, k) temporaries, with the same operations in the same order (sums over a line's
neighbours and the footprint moments' factoring excepted: they differ in the last bits).
Importing this module imports numba, so its users import it on first use (:func:`warm` compiles
or loads every kernel).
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
def _run(points: F64, keys: I64, starts: I64, key_lo: int, key_hi: int, x: F64, best_d2: F64,
         best: I64) -> None:
    """The points of the cells key_lo … key_hi (one column of cells: contiguous in ``points``)
    offered to the k nearest so far."""
    lo, hi = 0, keys.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] < key_lo:
            lo = mid + 1
        else:
            hi = mid
    end = lo
    while end < keys.shape[0] and keys[end] <= key_hi:
        end += 1
    if end > lo:
        _take(points, starts[lo], starts[end], x, best_d2, best)


@numba.njit(cache=True, nogil=True)
def _take(points: F64, first: int, last: int, x: F64, best_d2: F64, best: I64) -> None:
    """Points first … last − 1 offered to the k nearest so far (sorted by squared distance)."""
    k = best.shape[0]
    for p in range(first, last):
        d2 = ((points[p, 0] - x[0]) ** 2 + (points[p, 1] - x[1]) ** 2) + (points[p, 2] - x[2]) ** 2
        if d2 < best_d2[k - 1]:
            q = k - 1
            while q > 0 and best_d2[q - 1] > d2:
                best_d2[q] = best_d2[q - 1]
                best[q] = best[q - 1]
                q -= 1
            best_d2[q] = d2
            best[q] = p


@numba.njit(cache=True, nogil=True)
def _nearest(points: F64, keys: I64, starts: I64, lo: F64, dims: I64, cell: float, x: F64,
             within: float, best_d2: F64, best: I64) -> None:
    """The k nearest (k = len(best)) of ``points`` (sorted by cell, see LocalSurface) to x, given
    that at least k lie ``within`` this distance (inf: not known): cubes of cells growing around
    x's until the k-th nearest found is nearer than any cell outside (exact: a k-d tree's
    neighbours, ties aside); in each column of cells only the run that can hold a point nearer
    than the k-th found so far; all points once the cube is 8 cells out."""
    c0 = math.floor((x[0] - lo[0]) / cell)
    c1 = math.floor((x[1] - lo[1]) / cell)
    c2 = math.floor((x[2] - lo[2]) / cell)
    for attempt in range(2):
        # a margin on the bound: a point just on it is one of the k
        best_d2[:] = (within * (1.0 + 1e-9)) ** 2 if attempt == 0 else np.inf
        best[:] = -1
        for rho in range(9):
            if rho == 8:
                best_d2[:] = np.inf
                _take(points, 0, points.shape[0], x, best_d2, best)
                return
            for di in range(-rho, rho + 1):
                i = c0 + di
                if i < 0 or i >= dims[0]:
                    continue
                gi = max(lo[0] + i * cell - x[0], x[0] - lo[0] - (i + 1) * cell, 0.0) ** 2
                if gi >= best_d2[-1]:
                    continue
                for dj in range(-rho, rho + 1):
                    j = c1 + dj
                    if j < 0 or j >= dims[1]:
                        continue
                    gj = gi + max(lo[1] + j * cell - x[1], x[1] - lo[1] - (j + 1) * cell, 0.0) ** 2
                    if gj >= best_d2[-1]:
                        continue
                    k_lo, k_hi = max(c2 - rho, 0), min(c2 + rho, dims[2] - 1)
                    if best_d2[-1] < np.inf:
                        half = math.sqrt(best_d2[-1] - gj)
                        k_lo = max(k_lo, math.floor((x[2] - half - lo[2]) / cell))
                        k_hi = min(k_hi, math.floor((x[2] + half - lo[2]) / cell))
                    base = (i * dims[1] + j) * dims[2]
                    if abs(di) == rho or abs(dj) == rho:
                        if k_lo <= k_hi:
                            _run(points, keys, starts, base + k_lo, base + k_hi, x, best_d2, best)
                    else:
                        # the column's inner cells were searched in the smaller cubes
                        if k_lo <= c2 - rho:
                            _run(points, keys, starts, base + c2 - rho, base + c2 - rho, x,
                                 best_d2, best)
                        if k_hi >= c2 + rho:
                            _run(points, keys, starts, base + c2 + rho, base + c2 + rho, x,
                                 best_d2, best)
            # nothing outside the searched cube is nearer than its nearest face
            reach = min(x[0] - (lo[0] + (c0 - rho) * cell), lo[0] + (c0 + rho + 1) * cell - x[0],
                        x[1] - (lo[1] + (c1 - rho) * cell), lo[1] + (c1 + rho + 1) * cell - x[1],
                        x[2] - (lo[2] + (c2 - rho) * cell), lo[2] + (c2 + rho + 1) * cell - x[2])
            covered = (c0 - rho <= 0 and c0 + rho >= dims[0] - 1 and c1 - rho <= 0
                       and c1 + rho >= dims[1] - 1 and c2 - rho <= 0 and c2 + rho >= dims[2] - 1)
            if covered or (reach > 0 and best_d2[-1] <= reach * reach):
                break
        if best[-1] >= 0:
            return


@numba.njit(cache=True, nogil=True)
def _estimate(points: F64, x: F64, d: F64, best_d2: F64, best: I64, sigma: float,
              min_points: int, outlier_m: float, robust: bool, along: F64, lateral2: F64,
              w: F64) -> tuple[float, float]:
    """The offset along the line x + t·d of the surface its neighbours ``best`` show (see
    LocalSurface.probe) and the smallest squared distance of one from the line."""
    k = best.shape[0]
    low = np.inf
    for q in range(k):
        p = best[q]
        a = ((points[p, 0] - x[0]) * d[0] + (points[p, 1] - x[1]) * d[1]) + (points[p, 2] - x[2]) * d[2]
        along[q] = a
        lateral2[q] = max(best_d2[q] - a * a, 0.0)
        low = min(low, lateral2[q])
    sigma2 = sigma * sigma
    if min_points > 0:
        # the min_points-th smallest: a partial selection sort into w (filled again below)
        w[:] = lateral2
        for q in range(min_points):
            low_q = q
            for p in range(q + 1, k):
                if w[p] < w[low_q]:
                    low_q = p
            w[q], w[low_q] = w[low_q], w[q]
        sigma2 = max(sigma2, w[min_points - 1])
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
    return est, low


@numba.njit(cache=True, nogil=True)
def probe_lines(x: F64, direction: F64, points: F64, keys: I64, starts: I64, lo: F64, dims: I64,
                cell: float, k: int, sigma: float, min_points: int,
                outlier_m: float) -> tuple[F64, F64]:
    """LocalSurface.probe of every line (N) from ``x`` along ``direction``: the surface points
    (from the origin, then once more from that first estimate, the last step robust if
    ``outlier_m`` > 0) and the smallest squared distance of a neighbour from the line; ``points``
    sorted by cell (knn_cells)."""
    n_lines = x.shape[0]
    out = np.empty((n_lines, 3))
    lateral_min = np.empty(n_lines)
    best_d2 = np.empty(k)
    best = np.empty(k, dtype=np.int64)
    along = np.empty(k)
    lateral2 = np.empty(k)
    w = np.empty(k)
    origin = np.empty(3)
    prev = np.empty(3)
    prev_kth = np.inf
    for i in range(n_lines):
        origin[:] = x[i]
        d = direction[i]
        # the lines come in order along arcs: the previous line's k nearest bound this one's
        within = prev_kth + math.sqrt(((origin[0] - prev[0]) ** 2 + (origin[1] - prev[1]) ** 2)
                                      + (origin[2] - prev[2]) ** 2) if i else np.inf
        prev[:] = origin
        for last in (False, True):
            _nearest(points, keys, starts, lo, dims, cell, origin, within, best_d2, best)
            kth = math.sqrt(best_d2[-1])
            if not last:
                prev_kth = kth
            est, low = _estimate(points, origin, d, best_d2, best, sigma, min_points, outlier_m,
                                 last and outlier_m > 0, along, lateral2, w)
            # the moved origin has the k within the k-th distance and the move
            move = 0.0
            for a in range(3):
                move += (est * d[a]) ** 2
                origin[a] = origin[a] + est * d[a]
            within = kth + math.sqrt(move)
            lateral_min[i] = low
        out[i] = origin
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


@numba.njit(cache=True, nogil=True)
def _smooth_axis0(x: F64, taps: F64) -> F64:
    """scipy.ndimage.correlate1d along axis 0 with the symmetric kernel [taps[r] … taps[0] …
    taps[r]], mode "constant" (0 outside), in its order of operations (the rows padded with
    zeros, so that the inner loops run along the rows without a test)."""
    n, m = x.shape
    r = taps.shape[0] - 1
    pad = np.zeros((n + 2 * r, m))
    pad[r:r + n] = x
    out = np.empty_like(x)
    for i in range(n):
        for j in range(m):
            out[i, j] = x[i, j] * taps[0]
        for t in range(1, r + 1):
            for j in range(m):
                out[i, j] += (pad[r + i + t, j] + pad[r + i - t, j]) * taps[t]
    return out


@numba.njit(cache=True, nogil=True)
def _smooth_axis1(x: F64, taps: F64) -> F64:
    """As _smooth_axis0, along axis 1 (on the transpose: the loops along rows are the fast ones)."""
    return np.ascontiguousarray(_smooth_axis0(np.ascontiguousarray(x.T), taps).T)


@numba.njit(cache=True, nogil=True)
def local_plane(v: F64, weights: F64, taps: F64, lam: float) -> tuple[F64, F64, F64, F64]:
    """surface._local_plane's weighted moments and plane per cell: (v₀ − ref or NaN, g_i, g_j,
    total weight), ``v`` the values less their reference (0 where the weight is 0), ``taps`` the
    Gaussian's half kernel, ``lam`` the ridge. The 2-d Gaussian is a pass along axis 0 and one
    along axis 1 (as scipy's gaussian_filter), and a factor constant along axis 0 (the cell's j)
    is taken out of the first pass: 14 passes for the 9 moments instead of 18."""
    n, m = v.shape
    ii = np.empty((n, m))
    for i in range(n):
        ii[i, :] = float(i)
    jj = np.empty((n, m))
    for j in range(m):
        jj[:, j] = float(j)
    w_ = weights
    f_w = _smooth_axis0(w_, taps)
    f_wi = _smooth_axis0(w_ * ii, taps)
    f_wii = _smooth_axis0(w_ * ii * ii, taps)
    f_wv = _smooth_axis0(w_ * v, taps)
    f_wiv = _smooth_axis0(w_ * ii * v, taps)
    w = _smooth_axis1(f_w, taps)
    s_i = _smooth_axis1(f_wi, taps)
    s_ii = _smooth_axis1(f_wii, taps)
    s_v = _smooth_axis1(f_wv, taps)
    s_iv = _smooth_axis1(f_wiv, taps)
    s_j = _smooth_axis1(f_w * jj, taps)
    s_jj = _smooth_axis1(f_w * jj * jj, taps)
    s_ij = _smooth_axis1(f_wi * jj, taps)
    s_jv = _smooth_axis1(f_wv * jj, taps)
    floor = 1e-9 * max(w.max(), 1e-300)
    v0 = np.empty((n, m))
    gi = np.empty((n, m))
    gj = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            ok = w[i, j] > floor
            inv = 1.0 / w[i, j] if ok else 0.0
            mi, mj, mv = s_i[i, j] * inv, s_j[i, j] * inv, s_v[i, j] * inv
            cii = s_ii[i, j] * inv - mi * mi
            cjj = s_jj[i, j] * inv - mj * mj
            cij = s_ij[i, j] * inv - mi * mj
            civ = s_iv[i, j] * inv - mi * mv
            cjv = s_jv[i, j] * inv - mj * mv
            a, b, d = cii + lam, cij, cjj + lam
            det = a * d - b * b
            det = det if det > 1e-12 else np.inf
            gi[i, j] = (d * civ - b * cjv) / det
            gj[i, j] = (a * cjv - b * civ) / det
            v0[i, j] = mv + gi[i, j] * (i - mi) + gj[i, j] * (j - mj) if ok else np.nan
    return v0, gi, gj, w


# the march's empty-space blocks: fine ones of 2 cells a side, their distance to an occupied one
# counted up to 2 blocks, and coarse ones of 2^_COARSE_SHIFT fine ones, counted up to 15
_COARSE_SHIFT = 2
_FINE_REACH, _COARSE_REACH = 2, 15


@numba.njit(cache=True, nogil=True, inline="always")
def _spread(src: NDArray[np.uint8], dst: NDArray[np.uint8]) -> None:
    """dst[i] = min over j of max(|i − j|, src[j]) along one line (the search stops at a
    distance that cannot do better)."""
    n = src.shape[0]
    for i in range(n):
        best = int(src[i])
        d = 1
        while d < best:
            if i >= d:
                best = min(best, max(int(src[i - d]), d))
            if i + d < n:
                best = min(best, max(int(src[i + d]), d))
            d += 1
        dst[i] = best


@numba.njit(cache=True, nogil=True)
def empty_blocks(occupied: NDArray[np.bool_], shift: int, cap: int) -> NDArray[np.uint8]:
    """For every block of 2^``shift`` cells a side (the last ones may reach beyond the grid):
    the chessboard distance in blocks to the nearest block holding an occupied cell (0: it holds
    one; at most ``cap``: none nearer). A maximum of offsets is a separable minimum: along z,
    then y, then x."""
    nx, ny, nz = occupied.shape
    size = 1 << shift
    bx, by, bz = (nx + size - 1) >> shift, (ny + size - 1) >> shift, (nz + size - 1) >> shift
    dist = np.full((bx, by, bz), cap, dtype=np.uint8)
    for i in range(nx):
        for j in range(ny):
            row = occupied[i, j]
            for h in range(nz):
                if row[h]:
                    dist[i >> shift, j >> shift, h >> shift] = 0
    prev = dist.copy()
    for i in range(bx):
        for j in range(by):
            _spread(prev[i, j], dist[i, j])
    prev[:] = dist
    for i in range(bx):
        for h in range(bz):
            _spread(prev[i, :, h], dist[i, :, h])
    prev[:] = dist
    for j in range(by):
        for h in range(bz):
            _spread(prev[:, j, h], dist[:, j, h])
    return dist


@numba.njit(cache=True, nogil=True, inline="always")
def _to_face(p: float, d: float, length: float, low: float, high: float) -> float:
    """Distance along a line (direction ``d`` / ``length``) from coordinate ``p`` to the face of
    [low, high] it heads for, each face moved 1e-9 m inwards (inf along a line that keeps the
    coordinate)."""
    if d > 0.0:
        return (high - 1e-9 - p) * length / d
    if d < 0.0:
        return (low + 1e-9 - p) * length / d
    return np.inf


@numba.njit(cache=True, nogil=True, inline="always")
def _clear_ahead(p: F64, d: F64, length: float, origin: F64, side: float, block: I64, r: int) -> float:
    """Distance along a line from ``p`` (direction ``d`` / ``length``) to the far face of the
    cube of blocks of ``side`` within r − 1 of ``block``."""
    ahead = np.inf
    for a in range(3):
        ahead = min(ahead, _to_face(p[a], d[a], length, origin[a] + (block[a] - r + 1) * side,
                                    origin[a] + (block[a] + r) * side))
    return ahead


@numba.njit(cache=True, nogil=True)
def seen_from(occupied: NDArray[np.bool_], origin: F64, cell: float, sensor: F64, targets: F64,
              short_m: float, step_m: float, skip: bool = True) -> NDArray[np.bool_]:
    """For each target point (K, 3): whether the straight line from ``sensor`` to ``short_m``
    before it passes no occupied cell of the grid ``occupied`` (cells of ``cell`` from
    ``origin``; outside the grid is free), looked at every ``step_m`` along it.

    The same points of the line are looked at as by marching all of it, less those that cannot
    be in an occupied cell: before the line enters the grid's box and after it leaves it, and
    in empty space: in a block r blocks from the nearest one that holds an occupied cell
    (chessboard distance; coarse blocks of 8³ cells, then fine ones of 2³), the march jumps to
    the far face of the cube of blocks within r − 1 round it. The faces are moved 1e-9 m
    inwards, so rounding never skips a point the plain march looks at. ``skip`` False: the plain
    march (every point of every line; the benchmark's baseline)."""
    nx, ny, nz = occupied.shape
    # skip False: the blocks are never looked at
    fine = empty_blocks(occupied, 1, _FINE_REACH) if skip else np.zeros((1, 1, 1), dtype=np.uint8)
    coarse = (empty_blocks(fine == 0, _COARSE_SHIFT, _COARSE_REACH) if skip
              else np.zeros((1, 1, 1), dtype=np.uint8))
    sides = (2.0 * cell, (2 << _COARSE_SHIFT) * cell)
    box_hi = (origin[0] + nx * cell, origin[1] + ny * cell, origin[2] + nz * cell)
    out = np.ones(targets.shape[0], dtype=np.bool_)
    d = np.empty(3)
    p = np.empty(3)
    block = np.empty(3, dtype=np.int64)
    for k in range(targets.shape[0]):
        for a in range(3):
            d[a] = targets[k, a] - sensor[a]
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        steps = int((length - short_m) / step_m)
        if steps < 0:
            continue
        # the stretch of the line inside the grid's box grown by 2e-9 m on every side
        t0, t1 = 0.0, np.inf
        for a in range(3):
            lo, hi = origin[a] - 2e-9, box_hi[a] + 2e-9
            if d[a] == 0.0:
                if not lo <= sensor[a] <= hi:
                    t0, t1 = 1.0, 0.0
            else:
                ta, tb = (lo - sensor[a]) * length / d[a], (hi - sensor[a]) * length / d[a]
                t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if not skip:
            t0, t1 = 0.0, np.inf
        if t0 > t1:
            continue
        m = max(int(min(t0 / step_m, steps + 1)) - 1, 0)
        last = min(steps, int(min(t1 / step_m, steps)) + 1)
        while m <= last:
            f = m * step_m / max(length, 1e-12)
            for a in range(3):
                p[a] = sensor[a] + f * d[a]
            i = math.floor((p[0] - origin[0]) / cell)
            j = math.floor((p[1] - origin[1]) / cell)
            h = math.floor((p[2] - origin[2]) / cell)
            if not (0 <= i < nx and 0 <= j < ny and 0 <= h < nz):
                m += 1
                continue
            # the coarse blocks first, then the fine ones: a jump to the far face of the cube of
            # blocks within r − 1 of this one, which holds no occupied cell
            if not skip:
                if occupied[i, j, h]:
                    out[k] = False
                    break
                m += 1
                continue
            big = 1 + _COARSE_SHIFT
            block[0], block[1], block[2] = i >> big, j >> big, h >> big
            r = int(coarse[block[0], block[1], block[2]])
            side = sides[1]
            if r == 0:
                block[0], block[1], block[2] = i >> 1, j >> 1, h >> 1
                r = int(fine[block[0], block[1], block[2]])
                side = sides[0]
                if r == 0:
                    if occupied[i, j, h]:
                        out[k] = False
                        break
                    m += 1
                    continue
            ahead = _clear_ahead(p, d, length, origin, side, block, r)
            m += 1 + (int(ahead / step_m) if ahead > 0.0 else 0)
    return out


@numba.njit(cache=True, nogil=True)
def least_per_cell(cell: I64, values: F64, cells: int) -> F64:
    """The least of ``values`` (K,) in each of ``cells`` cells (their flat indices ``cell``, (K,)),
    inf where none falls: np.minimum.at from inf without its per-element dispatch, for finite
    values (a NaN is skipped here, where np.minimum.at would keep it)."""
    out = np.full(cells, np.inf)
    for k in range(cell.shape[0]):
        c = cell[k]
        if values[k] < out[c]:
            out[c] = values[k]
    return out


def warm() -> None:
    """Compile (or load from the cache) every kernel on tiny inputs."""
    rank_along_rows(np.zeros((3, 2)), 3, 1)
    least_per_cell(np.zeros(1, dtype=np.int64), np.zeros(1), 1)
    grid_geometry(np.ones((3, 3, 2, 3)), np.ones((3, 2, 2)), np.ones((2, 2)), np.ones((2, 2)),
                  np.zeros((2, 2)), np.zeros((2, 2)), 0.1, 0.1)
    local_plane(np.zeros((3, 3)), np.ones((3, 3)), np.array([0.5, 0.25]), 0.1)
    pts = np.zeros((2, 3))
    probe_lines(np.ones((1, 3)), np.ones((1, 3)), pts, np.zeros(1, np.int64),
                np.array([0, 2]), np.zeros(3), np.ones(3, np.int64), 0.1, 2, 0.1, 1, 0.1)
    seen_from(np.zeros((2, 2, 2), dtype=np.bool_), np.zeros(3), 0.1, np.zeros(3), np.ones((1, 3)), 0.05, 0.05)
    near_bound(np.zeros((1, 3)), np.ones((2, 3)), np.zeros(2), np.zeros(3), np.eye(3)[:2], 0.1, 1,
               np.ones(1))

"""The paper's spray points (§3, Fig. 5): cut the cloud with planes perpendicular to the axis
spaced by the jet's diameter; in each pair of neighbouring slices find the mutually nearest point
pairs; the lines joining them cross the middle plane at the points to spray.

For a curved tunnel each plane is perpendicular to the centreline's local tangent at its station
(the paper's "parallel to X = 0" once the cloud is aligned to a straight axis). Nearest pairs come
from one cKDTree per slice; the loop is over slices (on two threads), never over points.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from daemon.planning.surface import F64, TargetSurface, kernels


def arc_stations(start: float, end: float, spacing: float, margin: float) -> F64:
    """Stations of the middle planes (one arc each): evenly ``spacing`` apart, centred on the
    section and reaching ``margin`` beyond both of its ends."""
    span = (end - start) + 2 * margin
    n = int(np.ceil(span / spacing - 1e-9)) + 1
    centre = 0.5 * (start + end)
    return np.asarray(centre + (np.arange(n) - (n - 1) / 2) * spacing, dtype=np.float64)


# Mutual nearest pairs lie close to the middle plane (on the true rock sampled every 3 cm, within
# 4 cm of it): only the points near it (within _NEAR_M, or the _NEAR_SHARE of the slice nearest to
# it where a steel arch left a gap there) are searched for them, and a point farther away only
# where it could be in a pair: the result is the same as searching all (see _Side and _mutual)
_NEAR_M = 0.06
_NEAR_SHARE = 0.15
_REACH = 3  # cells (of _NEAR_M) around a point's own in which a near point is looked for


class _Side:
    """The points of one slice of a pair and their ``depth`` into it: signed distance from the
    middle plane, away from the other slice. The plane's normal is a projection: points of the two
    slices are at least the sum of their depths apart, which bounds how near to a point of the
    other slice one beyond the ``near`` ones (depth < ``cut``) can be."""

    def __init__(self, points: F64, depth: F64):
        self.points = points
        self.depth = depth
        share = int(_NEAR_SHARE * len(depth))
        self.cut = max(_NEAR_M, float(np.partition(depth, share)[share])) if len(depth) else _NEAR_M
        self.near = np.flatnonzero(depth < self.cut)
        self.tree = cKDTree(points[self.near], balanced_tree=False) if len(self.near) else None
        self._all: cKDTree | None = None

    def nearest(self, x: F64, x_depth: F64) -> NDArray[np.int64]:
        """Index of the nearest point of this slice to each of ``x`` (points of the other slice
        at ``x_depth`` into it): among the near points where one is nearer than any point beyond
        them can be (−inf: search all), else among all."""
        out = np.zeros(len(x), dtype=np.int64)
        redo = np.ones(len(x), dtype=bool)
        if self.tree is not None and len(x):
            d, j = self.tree.query(x)
            out = self.near[j]
            redo = ~(d < self.cut + x_depth)
        if redo.any():
            if self._all is None:
                self._all = cKDTree(self.points, balanced_tree=False)
            out[redo] = self._all.query(x[redo])[1]
        return out


def _beyond_unsure(x: _Side, y: _Side, plane_axes: F64) -> NDArray[np.int64]:
    """The points of x beyond its near ones that can be in a pair with a point of y beyond its
    near ones: the two are at least x's depth + y.cut apart, so not where a near point of y is
    nearer than that (geometry_jit.near_bound: the near y nearest the plane in x's cell of the
    plane and the cells around it)."""
    beyond = np.ones(len(x.points), dtype=bool)
    beyond[x.near] = False
    idx = np.flatnonzero(beyond)
    ruled_out = kernels().near_bound(x.points[idx], y.points[y.near], y.depth[y.near],
                                     plane_axes[0], plane_axes[1:], _NEAR_M, _REACH,
                                     y.cut + x.depth[idx])
    return idx[~ruled_out]


def _mutual(a: _Side, b: _Side, plane_axes: F64) -> NDArray[np.int64]:
    """For every point of slice a, the index of its nearest point in b where that pair is mutually
    nearest, −1 elsewhere; ``plane_axes`` (3, 3): the plane's centre and two in-plane axes.

    The near points' nearest neighbours are searched. A point of a beyond the near ones is in a
    pair with a near b only if it is that b's nearest; with a b beyond them only if neither is
    ruled out by a near point of the other slice (_beyond_unsure): the fewer of those left on
    either side are searched (a beside a hole in b, or b beside one in a)."""
    ab = np.full(len(a.points), -1, dtype=np.int64)
    ba = np.full(len(b.points), -1, dtype=np.int64)
    ab[a.near] = b.nearest(a.points[a.near], a.depth[a.near])
    ba[b.near] = a.nearest(b.points[b.near], b.depth[b.near])
    search = np.zeros(len(a.points), dtype=bool)
    search[ba[b.near]] = True
    search[a.near] = False
    unsure_a, unsure_b = _beyond_unsure(a, b, plane_axes), _beyond_unsure(b, a, plane_axes)
    if len(unsure_a) and len(unsure_b):
        if len(unsure_b) < len(unsure_a):
            ba[unsure_b] = a.nearest(b.points[unsure_b], np.full(len(unsure_b), -np.inf))
            search[ba[unsure_b]] = True
        else:
            search[unsure_a] = True
    search[a.near] = False
    found = np.flatnonzero(search)
    ab[found] = b.nearest(a.points[found], np.full(len(found), -np.inf))
    known = np.flatnonzero(ab >= 0)
    need = np.unique(ab[known][ba[ab[known]] < 0])
    ba[need] = a.nearest(b.points[need], np.full(len(need), -np.inf))
    return np.where((ab >= 0) & (ba[np.maximum(ab, 0)] == np.arange(len(a.points))), ab, -1)


def spray_points(surface: TargetSurface, middles: F64, spacing: float) -> list[F64]:
    """For each middle plane at station m: the slices [m − spacing, m) and [m, m + spacing), their
    mutually nearest point pairs, and where the pairs' joining lines cross the plane (K, 3)."""
    s, pts = surface.station, surface.points
    edges = np.concatenate([middles - spacing, middles[-1:], middles[-1:] + spacing])
    slab = np.searchsorted(edges, s, side="right") - 1  # slice k is [edges[k], edges[k + 1])
    order = np.argsort(slab, kind="stable")
    bounds = np.searchsorted(slab[order], np.arange(len(edges)))
    members = [order[bounds[k]:bounds[k + 1]] for k in range(len(edges) - 1)]
    centres = surface.frame.point(middles)
    tangents, lat, up = surface.frame.frame(middles)

    def plane(k: int) -> F64:
        a_pts, b_pts = pts[members[k]], pts[members[k + 1]]
        if len(a_pts) == 0 or len(b_pts) == 0:
            return np.zeros((0, 3))
        t_m = tangents[k]
        a = _Side(a_pts, (centres[k] - a_pts) @ t_m)
        b = _Side(b_pts, (b_pts - centres[k]) @ t_m)
        ab = _mutual(a, b, np.stack([centres[k], lat[k], up[k]]))
        mutual = ab >= 0
        pa, pb = a_pts[mutual], b_pts[ab[mutual]]
        denom = (pb - pa) @ t_m
        ok = np.abs(denom) > 1e-9
        f = ((centres[k] - pa[ok]) @ t_m) / denom[ok]
        return pa[ok] + f[:, None] * (pb[ok] - pa[ok])

    # the planes are independent and the trees' builds and searches release the GIL: two
    # threads nearly halve the step
    with ThreadPoolExecutor(max_workers=2) as pool:
        return list(pool.map(plane, range(len(middles))))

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

from daemon.planning.surface import F64, TargetSurface


def arc_stations(start: float, end: float, spacing: float, margin: float) -> F64:
    """Stations of the middle planes (one arc each): evenly ``spacing`` apart, centred on the
    section and reaching ``margin`` beyond both of its ends."""
    span = (end - start) + 2 * margin
    n = int(np.ceil(span / spacing - 1e-9)) + 1
    centre = 0.5 * (start + end)
    return np.asarray(centre + (np.arange(n) - (n - 1) / 2) * spacing, dtype=np.float64)


def spray_points(surface: TargetSurface, middles: F64, spacing: float) -> list[F64]:
    """For each middle plane at station m: the slices [m − spacing, m) and [m, m + spacing), their
    mutually nearest point pairs, and where the pairs' joining lines cross the plane (K, 3)."""
    s, pts = surface.station, surface.points
    edges = np.concatenate([middles - spacing, middles[-1:], middles[-1:] + spacing])
    slab = np.searchsorted(edges, s, side="right") - 1  # slice k is [edges[k], edges[k + 1])
    members = [np.flatnonzero(slab == k) for k in range(len(edges) - 1)]
    centres = surface.frame.point(middles)
    tangents, _, _ = surface.frame.frame(middles)

    def tree(m: NDArray[np.int64]) -> cKDTree | None:
        return cKDTree(pts[m]) if len(m) else None

    def plane(k: int) -> F64:
        a_idx, b_idx = members[k], members[k + 1]
        ta, tb = trees[k], trees[k + 1]
        if ta is None or tb is None:
            return np.zeros((0, 3))
        _, ab = tb.query(pts[a_idx])  # nearest in b of each a
        # only the b points that are some a's nearest can be in a mutual pair: the others'
        # nearest in a is never looked up (most of b lies farther from the plane than them)
        hit = np.zeros(len(b_idx), dtype=bool)
        hit[ab] = True
        ba = np.full(len(b_idx), -1, dtype=np.int64)
        ba[hit] = ta.query(pts[b_idx[hit]])[1]
        mutual = ba[ab] == np.arange(len(a_idx))
        pa, pb = pts[a_idx[mutual]], pts[b_idx[ab[mutual]]]
        t_m = tangents[k]
        denom = (pb - pa) @ t_m
        ok = np.abs(denom) > 1e-9
        f = ((centres[k] - pa[ok]) @ t_m) / denom[ok]
        return pa[ok] + f[:, None] * (pb[ok] - pa[ok])

    # the planes are independent and the trees' builds and searches release the GIL: two
    # threads nearly halve the step
    with ThreadPoolExecutor(max_workers=2) as pool:
        trees = list(pool.map(tree, members))
        return list(pool.map(plane, range(len(middles))))

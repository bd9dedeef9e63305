"""Round ducts among perception's obstacle points: found, fitted, and made solid for the clearance.

A ventilation duct in a tunnel is round (an inflated flexible tube, a steel spiral duct) and runs
along the tunnel. Perception sees its near side only; the planner fills an obstacle's unseen far
side with its shadows along the scan's rays (:meth:`TargetSurface.clearance_cloud`), which for a
duct also fill its flanks and the gap behind it. Where the seen points are a cylinder, its far
side is known instead:

- :func:`fit_ducts`: the obstacle points binned by station; in each bin, each connected cluster's
  points fitted by a robust algebraic circle in the section plane, kept where the fit is tight,
  the seen arc wide enough to pin the radius and the radius plausible; consecutive bins that agree
  join into one :class:`Duct`, which ends where its points end. Returns the ducts and which
  obstacle points they explain (on or inside their surface, within a tolerance).
- :func:`duct_cloud`: a duct as clearance-cloud points with normals pointing away from its axis
  (the surface, inner coaxial shells and end caps), so that the planner's nearest-point look-up
  finds every point inside it near a cloud point and behind one.
- :func:`near_ducts`: which points lie within a distance of a duct's solid (the shadows its
  solid makes needless there).

The duct's shadows are not needless everywhere: it also hides the lining behind it, which no
ray saw. Measured on a sim scan, dropping every shadow of the duct's points let the boom's links
meet that unseen rock (1–1.4 m from the duct, where the shadows had kept them out); keeping the
shadows farther than 0.3 m from the solid (:func:`near_ducts`) kept them out.

Pure functions over numpy arrays; the loops are over bins, clusters and ducts, never points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from daemon.planning.surface import F64, Mask, PlanningError, TunnelFrame, section_points

# the robust circle fit: Tukey's biweight on the radial residuals, this many MADs wide, refitted
# this many times (the second pass already drops a person's or a cable's points in a duct's bin)
_TUKEY_MADS = 4.685 / 0.6745
_ROUNDS = 6
_MIN_SCALE_M = 0.003  # a residual scale below the sensor's range noise is not believed
# a bin's fit speaks for its cluster only where it explains most of it: a person's or a vehicle's
# points hold circles through some of them too
_MIN_INLIERS = 0.8


@dataclass(frozen=True)
class Duct:
    """A fitted round duct: its centre in each fitted section plane as lateral and up offsets
    from the tunnel's centreline (``offset`` (B, 2) at increasing ``stations`` (B,)), one
    ``radius`` (m), the stations ``start``…``end`` its explained points span (the model holds
    there only), and the RMS radial residual of its points (m)."""

    stations: F64
    offset: F64
    radius: float
    start: float
    end: float
    rms: float

    def offset_at(self, stations: ArrayLike) -> F64:
        """The centre's (lateral, up) offsets at ``stations`` (N, 2), linear between the fitted
        sections and held beyond the first and last."""
        s = np.asarray(stations, dtype=float)
        return np.stack([np.interp(s, self.stations, self.offset[:, k]) for k in range(2)], axis=-1)

    def axis(self, frame: TunnelFrame, stations: ArrayLike) -> F64:
        """Points of the duct's axis at ``stations`` (N, 3), base frame."""
        off = self.offset_at(stations)
        return frame.point(np.asarray(stations, dtype=float), np.arctan2(off[:, 1], off[:, 0]),
                           np.hypot(off[:, 0], off[:, 1]))


def fit_ducts(points: ArrayLike, frame: TunnelFrame, bin_m: float = 0.5, link_m: float = 0.15,
              min_points: int = 20, max_rms_m: float = 0.02, min_arc_deg: float = 100.0,
              min_radius_m: float = 0.15, max_radius_m: float = 1.0, join_centre_m: float = 0.05,
              join_radius_m: float = 0.03, min_length_m: float = 1.0, explain_m: float = 0.05
              ) -> tuple[list[Duct], Mask]:
    """The round ducts among obstacle ``points`` (K, 3) and which points they explain (K,).

    The points are split into clusters (points within ``link_m`` of each other chain into one)
    and into bins of ``bin_m`` along the stations. The points of one cluster in one bin, at least
    ``min_points``, are fitted by a circle in the section plane (algebraic, Tukey-reweighted); the
    fit is kept where its inliers are at least 80 % of the points, their RMS radial residual at
    most ``max_rms_m``, the arc they span (360° less the widest gap between them round the
    centre) at least ``min_arc_deg`` and the radius within ``min_radius_m``…``max_radius_m``.
    Fits in neighbouring bins whose centres lie within ``join_centre_m`` and radii within
    ``join_radius_m`` join into one duct (a duct's axis is thus within about
    atan(join_centre_m / bin_m) of the centreline's direction); a duct shorter than
    ``min_length_m`` is dropped. Its radius is the median of its sections'; each section's
    centre is refitted at that radius.

    A point is explained by a duct where its station lies within the stations its fitted
    sections' inliers span and it lies on the surface or inside, at most ``explain_m`` outside
    the radius (``explain_m`` at most :func:`duct_cloud`'s margin keeps every explained point
    inside the solid the planner keeps clear of). The rest (other objects, a duct's ends in
    bins too sparse to fit, a duct seen over too narrow an arc) are not: they keep their
    shadows.

    Empty ``points`` give no ducts; NaN or a wrong shape raise :class:`PlanningError`."""
    p = np.asarray(points, dtype=float)
    if p.size == 0:
        return [], np.zeros(0, dtype=bool)
    if p.ndim != 2 or p.shape[1] != 3:
        raise PlanningError(f"duct fit: obstacle points must be (K, 3), got shape {p.shape}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        raise PlanningError(f"duct fit: {int(bad.sum())} of {len(p)} obstacle points are NaN or "
                            f"infinite (first at index {int(np.flatnonzero(bad)[0])})")
    if bin_m <= 0.0 or link_m <= 0.0 or min_points < 3:
        raise PlanningError(f"duct fit: bin_m {bin_m} and link_m {link_m} must be > 0, "
                            f"min_points {min_points} at least 3")
    s, th, r = frame.coords(p)
    xy = np.column_stack([r * np.cos(th), r * np.sin(th)])
    cluster = _clusters(p, link_m)
    b = np.floor((s - s.min()) / bin_m).astype(np.int64)
    # groups of one cluster in one bin, in bin order
    key = b * (int(cluster.max()) + 1) + cluster
    order = np.argsort(key, kind="stable")
    k = key[order]
    first = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
    count = np.diff(np.append(first, len(k)))
    fits: list[_Section] = []
    for g in np.flatnonzero(count >= min_points):
        idx = order[first[g]:first[g] + count[g]]
        sec = _fit_circle(xy[idx], idx)
        if (sec is not None and sec.inliers.size >= _MIN_INLIERS * idx.size and sec.rms <= max_rms_m
                and sec.arc_deg >= min_arc_deg and min_radius_m <= sec.radius <= max_radius_m):
            fits.append(_Section(int(b[idx[0]]), float(np.mean(s[sec.inliers])), sec))
    ducts = [d for run in _runs(fits, join_centre_m, join_radius_m)
             if (d := _duct(run, xy, s)).end - d.start >= min_length_m]
    return ducts, _near(ducts, s, xy, explain_m, 0.0)


def near_ducts(points: ArrayLike, ducts: list[Duct], frame: TunnelFrame, distance_m: float
               ) -> Mask:
    """Which of ``points`` (N, 3) lie inside a duct's solid grown by ``distance_m`` (radius +
    ``distance_m``, ``distance_m`` beyond its end stations): e.g. the shadows its solid makes
    needless near it."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if not ducts or len(p) == 0:
        return np.zeros(len(p), dtype=bool)
    s, th, r = frame.coords(p)
    return _near(ducts, s, np.column_stack([r * np.cos(th), r * np.sin(th)]), distance_m, distance_m)


def _near(ducts: list[Duct], s: F64, xy: F64, radial_m: float, axial_m: float) -> Mask:
    """Points at stations ``s`` and section coordinates ``xy`` within ``radial_m`` of a duct's
    surface or inside it, between its end stations widened by ``axial_m``."""
    out = np.zeros(len(s), dtype=bool)
    for d in ducts:
        within = np.flatnonzero((s >= d.start - axial_m) & (s <= d.end + axial_m))
        rho = np.hypot(*(xy[within] - d.offset_at(s[within])).T)
        out[within[rho <= d.radius + radial_m]] = True
    return out


def duct_cloud(ducts: list[Duct], frame: TunnelFrame, margin_m: float, spacing_m: float = 0.05,
               fill_m: float = 0.1) -> tuple[F64, F64]:
    """The ducts as solids of their radius plus ``margin_m`` (and ``margin_m`` beyond their end
    stations), as clearance-cloud points (P, 3) and unit normals pointing away from each duct's
    axis (P, 3): the surface every
    ``spacing_m`` round and along, its end caps (normals along the axis, outwards) on the same
    grid, and inside, coaxial shells spaced so that every point of the solid lies within
    ``fill_m`` of a cloud point whose normal puts it behind that point, and within about
    0.71 ``fill_m`` of the nearest. (The planner takes a link point with no cloud point within
    its search bound as clear, one nearer than the link clearance, or behind its nearest cloud
    point, as colliding: ``fill_m`` at most the link clearance leaves no point inside clear.)"""
    if margin_m < 0.0 or spacing_m <= 0.0 or fill_m <= 0.0:
        raise PlanningError(f"duct cloud: margin_m {margin_m} must be ≥ 0, spacing_m "
                            f"{spacing_m} and fill_m {fill_m} > 0")
    # inside, shells h apart with points h apart round and along: a point between two shells
    # lies within h radially and h/√2 across of a point of the shell outside it, h·√1.5 in all
    h = fill_m / np.sqrt(1.5)
    pts, nrm = [np.zeros((0, 3))], [np.zeros((0, 3))]
    for d in ducts:
        outer = d.radius + margin_m
        inner = outer - h * np.arange(1, int(np.ceil(outer / h)))
        s0, s1 = d.start - margin_m, d.end + margin_m
        for radius, step in [(outer, spacing_m), *((float(ri), h) for ri in inner)]:
            p, n = _shell(d, frame, radius, step, s0, s1)
            pts.append(p)
            nrm.append(n)
        for end, sign in ((s0, -1.0), (s1, 1.0)):
            p, n = _cap(d, frame, end, outer, spacing_m, sign)
            pts.append(p)
            nrm.append(n)
    return np.vstack(pts), np.vstack(nrm)


@dataclass(frozen=True)
class _Circle:
    centre: F64  # (2,) in the section plane
    radius: float
    rms: float  # of the inliers' radial residuals
    arc_deg: float
    inliers: NDArray[np.int64]  # indices into the obstacle points


@dataclass(frozen=True)
class _Section:
    bin: int
    station: float
    circle: _Circle


def _clusters(points: F64, link_m: float) -> NDArray[np.int64]:
    """Connected clusters: points within ``link_m`` of each other share a label."""
    pairs = cKDTree(points).query_pairs(link_m, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return np.asarray(connected_components(graph, directed=False)[1], dtype=np.int64)


def _kasa(xy: F64, w: F64) -> tuple[F64, float] | None:
    """Weighted algebraic circle fit: x² + y² = 2a·x + 2b·y + c (centre (a, b), r² = c + a² + b²)."""
    A = np.column_stack([2.0 * xy, np.ones(len(xy))]) * np.sqrt(w)[:, None]
    rhs = (xy ** 2).sum(axis=1) * np.sqrt(w)
    sol, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    r2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
    if not np.isfinite(r2) or r2 <= 0.0:
        return None
    return sol[:2], float(np.sqrt(r2))


def _fit_circle(xy: F64, idx: NDArray[np.int64]) -> _Circle | None:
    """The robust circle through section points ``xy`` (n, 2), the obstacle points ``idx``."""
    w = np.ones(len(xy))
    fit = None
    for _ in range(_ROUNDS):
        fit = _kasa(xy, w)
        if fit is None:
            return None
        res = np.linalg.norm(xy - fit[0], axis=1) - fit[1]
        scale = max(float(np.median(np.abs(res[w > 0] - np.median(res[w > 0])))), _MIN_SCALE_M)
        u = res / (_TUKEY_MADS * scale)
        w = np.where(np.abs(u) < 1.0, (1.0 - u ** 2) ** 2, 0.0)
        if np.count_nonzero(w) < 3:
            return None
    assert fit is not None
    centre, radius = fit
    keep = w > 0
    res = np.linalg.norm(xy[keep] - centre, axis=1) - radius
    ang = np.sort(np.arctan2(*(xy[keep] - centre).T[::-1]))
    gaps = np.diff(np.append(ang, ang[0] + 2.0 * np.pi))
    return _Circle(centre, radius, float(np.sqrt(np.mean(res ** 2))),
                   float(np.degrees(2.0 * np.pi - gaps.max())), idx[keep])


def _runs(fits: list[_Section], centre_m: float, radius_m: float) -> list[list[_Section]]:
    """The fits chained into runs: a fit joins the run of a fit in the bin before whose centre
    and radius agree with it (the best-supported where several do)."""
    runs: list[list[_Section]] = []
    open_: list[list[_Section]] = []  # runs whose last fit is in the previous bin
    for bin_ in sorted({f.bin for f in fits}):
        here = sorted((f for f in fits if f.bin == bin_), key=lambda f: -f.circle.inliers.size)
        prev = [run for run in open_ if run[-1].bin == bin_ - 1]
        nxt: list[list[_Section]] = []
        for f in here:
            match = [run for run in prev
                     if np.linalg.norm(run[-1].circle.centre - f.circle.centre) <= centre_m
                     and abs(run[-1].circle.radius - f.circle.radius) <= radius_m]
            if match:
                run = max(match, key=lambda r: r[-1].circle.inliers.size)
                prev.remove(run)
                run.append(f)
            else:
                run = [f]
                runs.append(run)
            nxt.append(run)
        open_ = nxt
    return runs


def _duct(run: list[_Section], xy: F64, s: F64) -> Duct:
    """One run of section fits as a duct: the median radius, each centre refitted at it
    (Gauss–Newton on the inliers' radial residuals)."""
    radius = float(np.median([f.circle.radius for f in run]))
    centres, res_all = [], []
    for f in run:
        c = f.circle.centre.copy()
        q = xy[f.circle.inliers]
        for _ in range(3):
            v = q - c
            rho = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
            J = -v / rho[:, None]
            c = c - np.linalg.lstsq(J, rho - radius, rcond=None)[0]
        centres.append(c)
        res_all.append(np.linalg.norm(q - c, axis=1) - radius)
    inl = np.concatenate([f.circle.inliers for f in run])
    res = np.concatenate(res_all)
    return Duct(np.array([f.station for f in run]), np.array(centres), radius,
                float(s[inl].min()), float(s[inl].max()), float(np.sqrt(np.mean(res ** 2))))


def _steps(start: float, end: float, step: float) -> F64:
    """Stations from ``start`` to ``end`` inclusive, at most ``step`` apart."""
    return np.linspace(start, end, max(int(np.ceil((end - start) / step)), 1) + 1)


def _shell(d: Duct, frame: TunnelFrame, radius: float, step: float, start: float, end: float
           ) -> tuple[F64, F64]:
    """Points of the coaxial surface of ``radius`` from station ``start`` to ``end``, at most
    ``step`` apart round and along, and their outward normals."""
    st = _steps(start, end, step)
    count = max(int(np.ceil(2.0 * np.pi * radius / step)), 3)
    psi = 2.0 * np.pi * np.arange(count) / count
    _, lat, up = frame.frame(st)
    centre = d.axis(frame, st)
    p = section_points(centre[:, None], lat[:, None], up[:, None], psi[None, :], radius)
    n = section_points(np.zeros(3), lat[:, None], up[:, None], psi[None, :], 1.0)
    return p.reshape(-1, 3), n.reshape(-1, 3)


def _cap(d: Duct, frame: TunnelFrame, station: float, outer: float, step: float, sign: float
         ) -> tuple[F64, F64]:
    """The disc closing the duct at ``station`` inside its surface's last ring (rings every
    ``step`` in from ``outer``, each every ``step`` round), normals along the axis, ``sign``
    outwards."""
    rings = np.append(outer - step * np.arange(1, int(np.ceil(outer / step))), 0.0)
    count = np.maximum(np.ceil(2.0 * np.pi * rings / step).astype(np.int64), 1)
    rho = np.repeat(rings, count)
    psi = 2.0 * np.pi * (np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)) \
        / np.repeat(count, count)
    st = np.array([station])
    t, lat, up = frame.frame(st)
    p = section_points(d.axis(frame, st), lat, up, psi, rho)
    return p, np.broadcast_to(sign * t, p.shape).copy()

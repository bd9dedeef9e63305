"""From the paper's spray points to nozzle arcs, and from arcs to one serpentine path.

Per middle plane (paper §3): the spray points are ordered along the arc, binned into a profile
r(θ) (bins without points filled from the surface grid, the arc split only where the surface is
unknown over more than ``max_gap_m``), smoothed (Gaussian σ ``smoothing_m`` along the arc, so
that the nozzle ignores smaller bumps), and each is moved ``standoff_m`` inward along the local
surface normal, which is the spray axis: the normal is the surface grid's, averaged over the spray
footprint (of the envelope: steel arches do not tilt it); the stand-off is measured along that
axis to the local surface (not to the smoothed profile; its σ widened where the cloud is sparse,
``range_min_points``, and returns in front of the rock down-weighted, ``range_outlier_m``), so a
bump under the axis moves the nozzle back by the bump, not sideways, except where that surface
is an arch flange or something else well inside the envelope, or unseen: there the envelope sets
it. The nozzle points are then spaced evenly along the arc.

Arcs run right to left (decreasing angle); with ``serpentine`` the next arc runs back the other
way, joined by a short spraying link at the arc ends; otherwise every arc starts on the same side
and the move back is not sprayed.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

from daemon.kinematics.geometry import unit
from daemon.perception.profile import binned_quantile
from daemon.planning.settings import PathConfig
from daemon.planning.surface import F64, LocalSurface, SurfaceGrid, lining_angle, section_points


@dataclass(frozen=True)
class Arc:
    """One run of nozzle points along a middle plane, in spraying order."""

    station: float
    positions: F64  # (M, 3) nozzle tips
    directions: F64  # (M, 3) unit spray axes, pointing at the surface
    surface: F64  # (M, 3) where the axes meet the surface
    angles: F64  # (M,) lining angle of the surface points


@dataclass(frozen=True)
class SprayPath:
    """One pass: every nozzle point in order, which arc it belongs to (−1: a link between arcs)
    and whether the segment from it to the next point sprays."""

    positions: F64
    directions: F64
    surface: F64
    arc: NDArray[np.int64]
    spraying: NDArray[np.bool_]
    arcs: list[Arc]

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def reversed(self) -> SprayPath:
        """The same pass run backwards (the next pass starts where this one ends)."""
        spray = np.append(self.spraying[:-1][::-1], False)
        return SprayPath(self.positions[::-1], self.directions[::-1], self.surface[::-1],
                         self.arc[::-1], spray, self.arcs[::-1])


def _runs(known: NDArray[np.bool_], max_gap_bins: int) -> list[NDArray[np.int64]]:
    """Bin index ranges [first known … last known] of runs split where more than
    ``max_gap_bins`` bins in a row are unknown; runs of fewer than 3 bins are dropped."""
    idx = np.flatnonzero(known)
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) > max_gap_bins + 1) + 1
    return [np.arange(r[0], r[-1] + 1) for r in np.split(idx, cut) if r[-1] - r[0] >= 2]


def _resample(values: list[F64], length: F64, step: float) -> list[F64]:
    """Values along a polyline with cumulative ``length`` at even spacing ≤ ``step``."""
    total = float(length[-1])
    m = max(2, int(np.ceil(total / step - 1e-9)) + 1)
    u = np.linspace(0.0, total, m)
    out = []
    for v in values:
        cols = v.reshape(len(length), -1)
        out.append(np.column_stack([np.interp(u, length, c) for c in cols.T]).reshape(
            (m, *v.shape[1:])))
    return out


_Aims = tuple[F64, F64, F64, F64]  # a run of points: stations, lining angles, aims, normals


def slice_arcs(points: F64, station: float, grid: SurfaceGrid, local: LocalSurface,
               cfg: PathConfig, keep: F64 | None = None) -> list[Arc]:
    """The arcs (one per run without a long gap) on the middle plane at ``station`` from its
    spray points (K, 3), in increasing angle. The profile is the median radius of the spray points
    per bin; bins without any (a shadow in the scan, a plane with few points) take the grid's
    footprint-smoothed surface, and only where that is unknown too does the arc break. ``keep``
    (lining-angle intervals (J, 2)) limits the arcs to where spraying is needed."""
    st = np.array(station)
    _, lat, up = grid.frame.frame(st)
    section = (grid.frame.point(st), lat, up)
    return _arcs([_aim_runs(points, station, section, grid, cfg, keep)], grid, local, cfg)[0]


def _aim_runs(points: F64, station: float, section: tuple[F64, F64, F64], grid: SurfaceGrid,
              cfg: PathConfig, keep: F64 | None) -> list[_Aims]:
    """The smoothed profile of :func:`slice_arcs` as runs of aim points with their normals;
    ``section``: the frame at the station (centre, lateral and up axes)."""
    c, lat, up = section
    d = points - c
    lv, uv = d @ lat, d @ up
    theta = lining_angle(np.arctan2(uv, lv))
    r = np.hypot(lv, uv)
    row = grid.smooth_radius_at(np.full(len(grid.angles), station), grid.angles)
    row_known = np.isfinite(row) & (row * np.sin(grid.angles) + grid.floor_depth
                                    >= cfg.arc_min_height_m)
    usable = uv + grid.floor_depth >= cfg.arc_min_height_m
    span = np.concatenate([theta[usable], grid.angles[row_known]])
    if span.size < 3:
        return []
    r_ref = float(np.nanmedian(np.concatenate([r[usable], row[row_known]])))
    da = cfg.profile_step_m / r_ref
    lo = float(span.min())
    nb = int(np.floor((float(span.max()) - lo) / da)) + 1
    th_bins = lo + (np.arange(nb) + 0.5) * da
    b = np.floor((theta[usable] - lo) / da).astype(np.int64)
    r_bins, _ = binned_quantile(np.clip(b, 0, nb - 1), r[usable], nb, 0.5, 1)
    fill = grid.smooth_radius_at(np.full(nb, station), th_bins)
    r_bins = np.where(np.isfinite(r_bins), r_bins, fill)
    known = np.isfinite(r_bins) & (r_bins * np.sin(th_bins) + grid.floor_depth
                                   >= cfg.arc_min_height_m)
    if keep is not None:
        known &= ((th_bins[:, None] >= keep[:, 0]) & (th_bins[:, None] <= keep[:, 1])).any(axis=1)
    runs = []
    sigma_bins = cfg.smoothing_m / cfg.profile_step_m
    for bins in _runs(known, int(np.ceil(cfg.max_gap_m / cfg.profile_step_m))):
        ok = known[bins]
        th = np.asarray(th_bins[bins], dtype=np.float64)
        rr = np.interp(th, th[ok], r_bins[bins][ok])
        if sigma_bins > 0:
            rr = gaussian_filter1d(rr, sigma_bins, mode="nearest")
        st = np.full(len(bins), station)
        aim = section_points(c, lat, up, th, rr)
        n = grid.normal_at(st, th)
        good = np.isfinite(n).all(axis=1)
        if good.sum() < 2:
            continue
        idx = np.arange(len(bins))
        n = unit(np.column_stack([np.interp(idx, idx[good], n[good, k]) for k in range(3)]))
        runs.append((st, th, aim, n))
    return runs


def _hits(runs: list[_Aims], grid: SurfaceGrid, local: LocalSurface, cfg: PathConfig
          ) -> list[F64]:
    """:func:`_surface_hit` of every run in one call (one neighbour search, not one per run)."""
    if not runs:
        return []
    s, th, aim, n = (np.concatenate(part) for part in zip(*runs, strict=True))
    hit = _surface_hit(aim, n, s, th, grid, local, cfg)
    return np.split(hit, np.cumsum([len(run[0]) for run in runs])[:-1])


def _arcs(planes: list[list[_Aims]], grid: SurfaceGrid, local: LocalSurface, cfg: PathConfig
          ) -> list[list[Arc]]:
    """Every plane's runs as arcs: stand-off along the normal from the surface hit, resampled."""
    hits = iter(_hits([run for runs in planes for run in runs], grid, local, cfg))
    out = []
    for runs in planes:
        arcs = []
        for st, th, _aim, n in runs:
            hit = next(hits)
            nozzle = hit + cfg.standoff_m * n
            length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(nozzle, axis=0),
                                                                     axis=1))])
            pos, hit_e, dirs, ang = _resample([nozzle, hit, -n, th], length, cfg.point_spacing_m)
            arcs.append(Arc(float(st[0]), pos, unit(dirs), hit_e, ang))
        out.append(arcs)
    return out


def _surface_hit(aim: F64, n: F64, s: F64, th: F64, grid: SurfaceGrid, local: LocalSurface,
                 cfg: PathConfig) -> F64:
    """Where the axes through ``aim`` along ``n`` meet the rock: the local surface, unless no
    cloud point is near the axis (a shadow) or it lies more than ``protrusion_m`` inside the
    envelope (an arch flange, an object): there the envelope."""
    hit, lateral = local.probe(aim, n, cfg.range_min_points, cfg.range_outlier_m)
    frame = grid.frame
    env_r = grid.smooth_radius_at(s, th)
    _, _, r_hit = frame.coords(hit)
    env = frame.point(s, th, env_r)
    shadow = lateral > 3.0 * local.sigma
    use_env = np.isfinite(env_r) & (shadow | (r_hit < env_r - cfg.protrusion_m))
    return np.where(use_env[:, None], env, np.where(shadow[:, None], aim, hit))


def _flip(arc: Arc) -> Arc:
    return Arc(arc.station, arc.positions[::-1], arc.directions[::-1], arc.surface[::-1],
               arc.angles[::-1])


def _links(ends: list[tuple[Arc, Arc, int]], grid: SurfaceGrid) -> list[_Aims]:
    """For each (a, b, m): m points between the end of arc a and the start of arc b, aimed like
    arc points: stations and angles interpolated, normal from the grid (the stand-off along it
    follows). All links in one frame call: the frame's fixed cost per call is most of theirs."""
    if not ends:
        return []
    f = [np.arange(1, m + 1) / (m + 1) for _, _, m in ends]
    s = np.concatenate([a.station + fk * (b.station - a.station)
                        for (a, b, _), fk in zip(ends, f, strict=True)])
    th = np.concatenate([a.angles[-1] + fk * (b.angles[0] - a.angles[-1])
                         for (a, b, _), fk in zip(ends, f, strict=True)])
    fallback = np.concatenate([
        unit(-(a.directions[-1] + fk[:, None] * (b.directions[0] - a.directions[-1])))
        for (a, b, _), fk in zip(ends, f, strict=True)])
    n = grid.normal_at(s, th)
    known = np.asarray(np.isfinite(n).all(axis=1), dtype=bool)
    n = np.where(known[:, None], n, fallback)
    centres = grid.frame.point(np.array([a.station for a, _, _ in ends]))
    r_end = np.repeat(np.linalg.norm(np.array([a.surface[-1] for a, _, _ in ends]) - centres,
                                     axis=1), [m for _, _, m in ends])
    env = grid.smooth_radius_at(s, th)
    aim = grid.frame.point(s, th, np.where(np.isnan(env), r_end, env))
    cut = np.cumsum([m for _, _, m in ends])[:-1]
    return list(zip(*(np.split(x, cut) for x in (s, th, aim, n)), strict=True))


def assemble(slices: list[list[Arc]], grid: SurfaceGrid, local: LocalSurface, cfg: PathConfig,
             spacing: float) -> SprayPath:
    """One pass over all slices' arcs in order: right to left first (decreasing angle), then
    alternating if serpentine. Links between arcs are aimed like arcs, at the point spacing; a
    link sprays when the path is serpentine and the link is no longer than two arc spacings."""
    ordered: list[Arc] = []
    forward = cfg.first_direction == "left_to_right"
    for arcs in slices:
        if not arcs:
            continue
        run = arcs if forward else [_flip(a) for a in arcs[::-1]]
        ordered.extend(run)
        if cfg.serpentine:
            forward = not forward
    if not ordered:
        return SprayPath(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
                         np.zeros(0, np.int64), np.zeros(0, bool), [])
    pos: list[F64] = []
    dirs: list[F64] = []
    surf: list[F64] = []
    arc_id: list[NDArray[np.int64]] = []
    spray: list[NDArray[np.bool_]] = []
    gaps = [float(np.linalg.norm(b.positions[0] - a.positions[-1]))
            for a, b in itertools.pairwise(ordered)]
    sprays = [cfg.serpentine and gap <= 2.0 * spacing + 1e-9 for gap in gaps]
    count = [int(np.ceil(gap / cfg.point_spacing_m - 1e-9)) - 1 if on else 0
             for gap, on in zip(gaps, sprays, strict=True)]
    linked = [k for k in range(1, len(ordered)) if count[k - 1] > 0]
    runs = _links([(ordered[k - 1], ordered[k], count[k - 1]) for k in linked], grid)
    links = dict(zip(linked, zip(runs, _hits(runs, grid, local, cfg), strict=True), strict=True))
    for k, arc in enumerate(ordered):
        if k:
            spray[-1][-1] = sprays[k - 1]
            if k in links:
                (_s, _th, _aim, n), hit = links[k]
                pos.append(hit + cfg.standoff_m * n)
                dirs.append(-n)
                surf.append(hit)
                arc_id.append(np.full(len(hit), -1))
                spray.append(np.ones(len(hit), bool))
        pos.append(arc.positions)
        dirs.append(arc.directions)
        surf.append(arc.surface)
        arc_id.append(np.full(len(arc.positions), k))
        s = np.ones(len(arc.positions), bool)
        s[-1] = False
        spray.append(s)
    return SprayPath(np.concatenate(pos), np.concatenate(dirs), np.concatenate(surf),
                     np.concatenate(arc_id).astype(np.int64), np.concatenate(spray), ordered)


def plan_path(spray_pts: list[F64], middles: F64, grid: SurfaceGrid, local: LocalSurface,
              cfg: PathConfig, spacing: float, keep: list[F64 | None] | None = None) -> SprayPath:
    """Arcs for every middle plane and the serpentine pass through them."""
    centres = grid.frame.point(middles)
    _, lat, up = grid.frame.frame(middles)
    planes = [_aim_runs(p, float(m), (centres[k], lat[k], up[k]), grid, cfg,
                        None if keep is None else keep[k])
              for k, (p, m) in enumerate(zip(spray_pts, middles, strict=True))]
    slices = _arcs(planes, grid, local, cfg)
    return assemble(slices, grid, local, cfg, spacing)

"""The planner's input and its surface model: the target surface and the grid it is seen through.

- :class:`TunnelFrame`: what planning needs of a centreline (perception's ``Centreline`` and
  :class:`TruthFrame` over a simulated world's true centreline both fit): ``coords(points) ->
  (station, angle, radius)``, ``point(station, angle, radius)`` and ``frame(station) -> (T, L, U)``.
  Angles as in daemon/perception/design.py (0 = left spring line, 90° = crown, ±180° = right);
  planning unwraps them to (−90°, 270°] so that the lining (walls and crown) is one interval.
- :class:`TargetSurface`: the cleaned lining cloud (base frame), optional inward normals, which
  points are steel (arches: obstacles, but not the rock to be sprayed at its own normal), the
  frame, the floor depth below the centreline, the boom's and the face's stations.
- :class:`Region`: the stations and the height over the floor that are to be sprayed.
- :class:`SurfaceGrid`: the rock as a radius field r(station, angle) on a regular grid, each
  cell the median of its rock points (steel left out), smoothed by normalised convolution
  lightly (σ ``range_sigma_m``: the surface as it is), and as an envelope that also leaves out
  unlabelled protrusions narrower than the footprint, fitted over the footprint by local planes
  (σ ``normal_sigma_m``, every cell with rock weighing alike, unseen strips along the axis
  bridged by straight lines between the rock on either side: their normals are the spray
  axes). Cells without points stay empty;
  cells where only steel was seen take the envelope (the rock behind the arch).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from types import ModuleType
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import gaussian_filter, maximum_filter, minimum_filter

from daemon.kinematics.geometry import unit
from daemon.perception.profile import binned_quantile
from daemon.planning.settings import PathConfig

F64 = NDArray[np.float64]
Mask = NDArray[np.bool_]


def kernels() -> ModuleType:
    """The compiled kernels (geometry_jit.py), imported on first use (numba takes ~0.5 s to
    import)."""
    from daemon.planning import geometry_jit

    return geometry_jit


def cloud_kernels() -> ModuleType:
    """The compiled screens of the clearance cloud's floating returns (they share the rock
    cloud's radix sort, daemon/kinematics/clearance_jit.py), imported on first use."""
    from daemon.kinematics import clearance_jit

    return clearance_jit


# LocalSurface's cells: on the planner's clouds (sampled every 3 cm) a line's 24 nearest points lie
# within its own cell and the ring around it, of about 24 points each (measured on the true rock:
# 0.1 m cells 47 ms for 3 800 lines, 0.14–0.3 m 31–37 ms)
_CELL_M = 0.2


class PlanningError(ValueError):
    """Input the planner cannot use (empty cloud, NaN, no target region); says what and where."""


class TunnelFrame(Protocol):
    def coords(self, points: ArrayLike) -> tuple[F64, F64, F64]: ...

    def point(self, station: ArrayLike, angle: ArrayLike = 0.0, radius: ArrayLike = 0.0) -> F64: ...

    def frame(self, station: ArrayLike) -> tuple[F64, F64, F64]: ...


def lining_angle(theta: ArrayLike) -> F64:
    """Angles unwrapped to (−π/2, 3π/2]: left wall foot … crown … right wall foot, increasing."""
    th = np.asarray(theta, dtype=float)
    return np.where(th <= -np.pi / 2, th + 2 * np.pi, th)


def check_cloud(points: ArrayLike, what: str) -> F64:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise PlanningError(f"{what}: points must be (N, 3), got shape {p.shape}")
    if p.shape[0] == 0:
        raise PlanningError(f"{what}: the cloud is empty")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        raise PlanningError(f"{what}: {int(bad.sum())} of {len(p)} points are NaN or infinite "
                            f"(first at index {int(np.flatnonzero(bad)[0])})")
    return p


@dataclass(frozen=True)
class TargetSurface:
    """The cleaned lining (walls and crown) in the base frame and the tunnel frame around it."""

    points: F64
    frame: TunnelFrame
    floor_depth: float  # the floor lies this far below the centreline (along U)
    boom_station: float  # station of the boom's base origin
    face_station: float | None = None
    normals: F64 | None = None  # unit, into the tunnel; None: inward radial
    steel: Mask | None = None  # points on steel arches; None: none known
    # what else the boom keeps clear of but does not spray (perception's solid objects: the duct,
    # a vehicle, people), (K, 3) base frame; None: nothing known
    obstacles: F64 | None = None
    # where the scans were taken from (S, 3): an obstacle's far side, unseen, lies behind it
    # along the rays; None: not known
    sensors: F64 | None = None
    # the floor and the face, kept clear of as the lining is but not sprayed: points (B, 3)
    # and unit normals into the tunnel (B, 3); None: not known
    bounds: tuple[F64, F64] | None = None
    station: F64 = field(init=False)
    angle: F64 = field(init=False)
    radius: F64 = field(init=False)

    def __post_init__(self) -> None:
        p = check_cloud(self.points, "target surface")
        if self.normals is not None and np.shape(self.normals) != p.shape:
            raise PlanningError(f"target surface: {np.shape(self.normals)} normals for {len(p)} points")
        if self.steel is not None and np.shape(self.steel) != (len(p),):
            raise PlanningError(f"target surface: {np.shape(self.steel)} steel labels for {len(p)} "
                                "points")
        if not np.isfinite(self.floor_depth):
            raise PlanningError("target surface: the floor depth is not finite")
        if self.obstacles is not None:
            obs = np.asarray(self.obstacles, dtype=np.float64)
            obs = obs.reshape(0, 3) if obs.size == 0 else obs
            if obs.ndim != 2 or obs.shape[1] != 3:
                raise PlanningError(f"target surface: obstacles must be (K, 3) points, got shape {obs.shape}")
            if not np.isfinite(obs).all():
                raise PlanningError("target surface: an obstacle point is NaN or infinite")
            object.__setattr__(self, "obstacles", obs)
        s, th, r = self.frame.coords(p)
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "station", s)
        object.__setattr__(self, "angle", lining_angle(th))
        object.__setattr__(self, "radius", r)

    @property
    def height(self) -> F64:
        """Height of every point over the floor."""
        return self.radius * np.sin(self.angle) + self.floor_depth

    def inward_normals(self) -> F64:
        if self.normals is not None:
            return unit(self.normals)
        centre = self.frame.point(self.station)
        return unit(centre - self.points)

    def select(self, mask: Mask) -> TargetSurface:
        """The points in ``mask``; their tunnel coordinates are carried over, not recomputed
        (the frame's ``coords`` costs more than the rest of a section's grid), and the points
        are not checked again (they were when this surface was made)."""
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            check_cloud(self.points[idx], "target surface")  # raises: the cloud is empty
        out = copy.copy(self)
        # np.take: several times faster than a boolean index on (N, 3)
        for name in ("points", "normals", "steel", "station", "angle", "radius"):
            value = getattr(self, name)
            object.__setattr__(out, name, None if value is None else np.take(value, idx, axis=0))
        return out

    def any_above(self, height: float) -> bool:
        """Whether a point lies ``height`` or more over the floor (:attr:`height` ≥ it), looked
        for a block of points at a time (one is found in the first block of any lining)."""
        block = 65536
        for start in range(0, len(self.radius), block):
            r, a = self.radius[start:start + block], self.angle[start:start + block]
            if (r * np.sin(a) + self.floor_depth >= height).any():
                return True
        return False

    def floating(self, offset_m: float, cell_m: float, min_points: int, alone_m: float) -> Mask:
        """Returns that float in front of the rock around them: non-steel points more than
        ``offset_m`` nearer the centreline than the median of the rock points in their cell
        (``cell_m`` along the station and the arc) where the cell holds at least ``min_points``,
        with no other return (nor obstacle point) within about ``alone_m``. A weak return's range
        noise (σ up to 10 cm) puts such points 0.1–0.3 m in front of the arches and the mesh,
        alone in the air; an object standing out of the rock over most of a cell moves the median
        itself, and one over less has its own returns beside each other: both are kept."""
        return self._floating(offset_m, cell_m, min_points, alone_m, False)[0]

    def floating_obstacles(self, alone_m: float) -> Mask:
        """Perception's obstacle points alone in the air (no other return nor obstacle point
        within about ``alone_m``): a dust speck that passed its solid test by chance (2 % of
        the rays return from dust near the sensor; on a full 1.2 M-ray scan a few of them do).
        An object's returns, a cable's along its line, lie a few centimetres apart."""
        return self._floating(0.0, 1.0, 1, alone_m, True)[1]

    def _floating(self, offset_m: float, cell_m: float, min_points: int, alone_m: float,
                  obstacles: bool) -> tuple[Mask, Mask]:
        """:meth:`floating` (none where ``offset_m`` ≤ 0) and, with ``obstacles``,
        :meth:`floating_obstacles`, their isolation looked at in one pass over the voxels."""
        n = len(self.points)
        lining = self._in_front(offset_m, cell_m, min_points)
        cand = np.flatnonzero(lining)
        n_obs = 0 if not obstacles or self.obstacles is None else len(self.obstacles)
        alone = _alone(self._every(), np.concatenate([cand, n + np.arange(n_obs)]), alone_m)
        # the face, the floor and steel perception did not mark lie in front of the rock of their
        # cell too, but as surfaces, with neighbours a few centimetres away: kept
        lining[cand[~alone[:cand.size]]] = False
        return lining, alone[cand.size:]

    def _in_front(self, offset_m: float, cell_m: float, min_points: int) -> Mask:
        """The median rule of :meth:`floating` alone."""
        n = len(self.points)
        rock = np.ones(n, dtype=bool) if self.steel is None else ~self.steel
        idx = np.flatnonzero(rock)
        if offset_m <= 0.0 or idx.size == 0:
            return np.zeros(n, dtype=bool)
        r = self.radius[idx]
        arc = self.angle[idx] * float(np.median(r))
        out = np.zeros(n, dtype=bool)
        out[idx] = cloud_kernels().in_front_of_median(np.ascontiguousarray(self.station[idx]), arc, r,
                                                      float(cell_m), float(offset_m), int(min_points))
        return out

    def _every(self) -> F64:
        return self.points if self.obstacles is None else np.vstack([self.points, self.obstacles])

    def clearance_cloud(self, floating_offset_m: float = 0.0, floating_cell_m: float = 0.2,
                        floating_min_points: int = 5, floating_alone_m: float = 0.05,
                        shadow_m: float = 0.0, shadow_step_m: float = 0.1,
                        unseen_cell_m: float = 0.0, unseen_gap_m: float = 0.2) -> tuple[F64, F64]:
        """What the boom keeps clear of: the surface with its inward normals (without the
        returns floating in front of it, see :meth:`floating`; ``floating_offset_m`` 0: every
        return), and the obstacles with normals towards the centreline: a link between an
        obstacle and the lining counts as behind it (squeezed between the duct and the rock is no
        place for the boom) and the clearance goal pushes it back towards the middle of the
        tunnel, away from both. (Measured: with the plain distance to an object instead,
        reachability on a full 1.2 M-point sim scan fell from 93.5 % to 89.4 %.)

        An obstacle's far side is unseen: with ``shadow_m`` > 0 and the sensors known, the space
        behind each obstacle point along the ray from each sensor, up to ``shadow_m`` beyond it
        (points every ``shadow_step_m``), is an obstacle too. (Without it, a boom re-aimed round
        the ventilation duct tucked its wrist into the gap between the duct and the wall that
        no ray had seen, and met the duct's far side.) The floor and the face (``bounds``) are
        kept clear of as the lining is.

        The lining no ray reached (behind the duct, far from the sensor) is rock too: with
        ``unseen_cell_m`` > 0 every cell of that size (along the stations and the lining) with no
        return within ``unseen_gap_m``, between the lining's first and last stations and above
        the floor, gets a point as near the centreline as the returns round it allow
        (:func:`_unseen`). (Without it a link could pass through a gap in the cloud the
        shadows do not reach: a plan with the duct modelled as a cylinder put links 1.7 m from
        the duct into rock no ray had seen.)"""
        points, normals = [self.points], [self.inward_normals()]
        drop, lone = self._floating(floating_offset_m, floating_cell_m, floating_min_points,
                                    floating_alone_m, floating_offset_m > 0.0)
        station, angle, radius = self.station, self.angle, self.radius
        if drop.any():
            keep = np.flatnonzero(~drop)  # np.take: several times faster than a boolean index
            points, normals = [np.take(points[0], keep, axis=0)], [np.take(normals[0], keep, axis=0)]
            station, angle, radius = np.take(station, keep), np.take(angle, keep), np.take(radius, keep)
        if unseen_cell_m > 0.0:
            fill = _unseen(station, angle, radius, self.floor_depth, unseen_cell_m, unseen_gap_m)
            if len(fill):
                at = self.frame.point(fill[:, 0], fill[:, 1], fill[:, 2])
                points.append(at)
                normals.append(unit(self.frame.point(fill[:, 0]) - at))
        if self.bounds is not None:
            points.append(self.bounds[0])
            normals.append(self.bounds[1])
        if self.obstacles is not None and len(self.obstacles):
            obs = self.obstacles
            if lone.size:
                obs = obs[~lone]
            if shadow_m > 0.0 and self.sensors is not None and len(obs):
                obs = np.vstack([obs, _shadows(obs, self.sensors, shadow_m, shadow_step_m)])
            points.append(obs)
            normals.append(unit(self.frame.point(self.frame.coords(obs)[0]) - obs))
        # the parts copied once, into the cloud
        if len(points) == 1:
            return points[0], normals[0]
        return np.concatenate(points), np.concatenate(normals)

    def rock(self) -> TargetSurface:
        """The surface without its steel: what is sprayed at its own normal and stand-off."""
        return self if self.steel is None or not self.steel.any() else self.select(~self.steel)


@dataclass(frozen=True)
class Region:
    """Stations [start, end] of the section and the lowest height over the floor to spray."""

    start: float
    end: float
    min_height: float

    @property
    def length(self) -> float:
        return self.end - self.start


# the window round an unseen cell grows to at most this many cells a side before the column's
# profile alone is used
_UNSEEN_MAX_WINDOW = 65
# the lowest lining filled is this far over the floor (below, the floor's returns and the wall
# foot's mix in a column's profile; the floor is a bound of its own)
_WALL_FOOT_M = 0.5
# an angle whose profile is nearer the centreline than this share of the median radius is the
# floor's or the face's, not the lining's
_WALL_SHARE = 0.7
# rock bulges at most this far inside the profile (overbreak σ 0.07 m, an arch's flange 0.2 m)
_UNSEEN_BULGE_M = 0.3


def _unseen(station: F64, angle: F64, radius: F64, floor_depth: float, cell_m: float, gap_m: float) -> F64:
    """The lining cells without a return in a patch of them wider than twice ``gap_m`` (along
    the stations and the lining; a link through a narrower gap has points behind the returns
    either side, which the clearance check sees): (E, 3) station, lining angle and radius of a
    point for each, on a grid of ``cell_m`` along the stations and (at the median radius) the
    lining, between the returns' first and last stations, on the walls and the crown: at angles
    whose profile is not much nearer the centreline than the median return (``_WALL_SHARE``),
    more than ``_WALL_FOOT_M`` over the floor (the floor is a bound of its own). None for a
    lining with no radius to speak of (every return on the centreline).

    Its radius is the nearest to the centreline that the returns round it allow: the lining's
    profile at its angle (the median over the stations of each angle's innermost return per
    cell) plus the least offset from that profile of any return in the smallest window of cells
    round it that holds one (3 × 3 cells, doubling up to 65 × 65; beyond, ``_UNSEEN_BULGE_M``
    inside the profile), returns more than that inside it left out. So the shape of the section
    is kept and the rock's bulges round the patch are not missed. No margin is taken off it: the
    fill should be the rock's surface, so that a link behind the rock has a fill point as its
    nearest (with the fill 5 cm in front, a point 0.09 m behind the rock at a patch's edge had the
    edge's returns nearest, seen from aside, and read 0.16 m clear); a fill a few centimetres
    behind a bulge the returns round it do not show leaves a link there most of its clearance."""
    typical = float(np.median(radius))
    if not typical > 0.0:
        return np.zeros((0, 3))
    da = cell_m / typical
    s0, a0 = float(station.min()), float(angle.min())
    ns = int((station.max() - s0) / cell_m) + 1
    na = int((angle.max() - a0) / da) + 1
    flat = ((station - s0) / cell_m).astype(np.int64) * na + ((angle - a0) / da).astype(np.int64)
    inner = kernels().least_per_cell(flat, np.ascontiguousarray(radius, dtype=float), ns * na).reshape(ns, na)
    seen = np.isfinite(inner)
    cols = np.flatnonzero(seen.any(axis=0))
    # every column in cols holds a return: no all-NaN median
    profile = np.interp(np.arange(na), cols, np.nanmedian(np.where(seen[:, cols], inner[:, cols], np.nan), axis=0))
    a = a0 + (np.arange(na) + 0.5) * da
    # the walls and the crown: over the floor, and not the floor's (or the face's) returns near
    # the centreline
    wall = (profile * np.sin(a) + floor_depth > _WALL_FOOT_M) & (profile > _WALL_SHARE * typical)
    # a patch's core: no return within the gap; the patch: its core and every unseen cell within
    # the gap of it (a link behind the rock next to a seen edge has that edge's returns nearest,
    # seen from aside, not from behind)
    k = round(gap_m / cell_m)
    core = ~maximum_filter(seen, size=2 * k + 1, mode="constant", cval=False)
    todo = maximum_filter(core, size=2 * k + 1, mode="constant", cval=False) & ~seen & wall[None, :]
    if not todo.any():
        return np.zeros((0, 3))
    # returns far inside the profile are not rock (the face's rubble, what perception left of an
    # object): the least offset of rock is looked for among the others
    offset = inner - profile[None, :]
    offset = np.where(seen & (offset >= -_UNSEEN_BULGE_M), offset, np.inf)
    least = np.full(inner.shape, np.inf)
    out = todo.copy()
    size = 3
    while todo.any() and size <= _UNSEEN_MAX_WINDOW:
        near = minimum_filter(offset, size=size, mode="constant", cval=np.inf)
        got = todo & np.isfinite(near)
        least[got] = near[got]
        todo &= ~got
        size = 2 * size - 1
    least[todo] = -_UNSEEN_BULGE_M
    i, j = np.nonzero(out)
    r = profile[j] + least[i, j]
    above = r * np.sin(a[j]) + floor_depth > _WALL_FOOT_M
    return np.column_stack([s0 + (i + 0.5) * cell_m, a[j], r])[above]


def _shadows(points: F64, sensors: F64, depth_m: float, step_m: float) -> F64:
    """Points behind ``points`` (K, 3) as each of ``sensors`` (S, 3) sees them: along each ray
    beyond the point, every ``step_m`` up to ``depth_m`` (the points thinned to one per voxel of
    ``step_m`` first: the shadow of a surface is as dense as its steps), less those another
    sensor saw past the obstacles (its line to them crosses no voxel of ``step_m`` holding an
    obstacle point, up to half a voxel before them, so the obstacle that casts a point's shadow
    also hides it from the other sensor where that one's line passes it): space one scan's rays
    crossed is free."""
    cell = np.floor(points / step_m).astype(np.int64)
    cell -= cell.min(axis=0)
    span = cell.max(axis=0) + 1
    # the first point of each voxel in the voxels' row order, by their linear keys (np.unique on
    # rows sorts lexicographically, ~8× slower)
    first = cloud_kernels().first_of_each((cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2],
                                          int(np.prod(span)))
    p = points[first]
    sensors = np.asarray(sensors, dtype=float).reshape(-1, 3)
    steps = step_m * np.arange(1, int(np.ceil(depth_m / step_m)) + 1)
    behind = [(p[:, None] + unit(p - s)[:, None] * steps[None, :, None]).reshape(-1, 3) for s in sensors]
    if len(sensors) > 1:
        origin = points.min(axis=0) - step_m
        vox = np.floor((points - origin) / step_m).astype(np.int64)
        occupied = np.zeros(tuple(vox.max(axis=0) + 2), dtype=bool)
        occupied[vox[:, 0], vox[:, 1], vox[:, 2]] = True
        k = kernels()
        for i in range(len(sensors)):
            hidden = np.ones(len(behind[i]), dtype=bool)
            for j in range(len(sensors)):
                if j != i:
                    hidden &= ~k.seen_from(occupied, origin, step_m, sensors[j], behind[i],
                                           0.5 * step_m, 0.5 * step_m)
            behind[i] = behind[i][hidden]
    return np.concatenate(behind, axis=0)


def _alone(points: F64, cand: NDArray[np.int64], cell_m: float) -> NDArray[np.bool_]:
    """Of the points ``cand`` of ``points``, which have no other point in their voxel of
    ``cell_m`` nor in the 26 round it (compiled: the voxels' keys sorted once)."""
    cand = cand.astype(np.int64)
    if cand.size == 0:
        return np.zeros(0, dtype=bool)
    return cloud_kernels().alone_in_voxels(np.ascontiguousarray(points, dtype=np.float64), cand,
                                           float(cell_m))


def target_region(surface: TargetSurface, start_ahead_m: float, length_m: float,
                  min_height_m: float, face_clearance_m: float) -> Region:
    """The section ``start_ahead_m`` … + ``length_m`` ahead of the boom, cut short before the face
    and to where the cloud has points; PlanningError if nothing is left."""
    start = surface.boom_station + start_ahead_m
    end = start + length_m
    why = ""
    if surface.face_station is not None and end > surface.face_station - face_clearance_m:
        end = surface.face_station - face_clearance_m
        why = f" (the face is at station {surface.face_station:.2f} m)"
    lo, hi = float(surface.station.min()), float(surface.station.max())
    start, end = max(start, lo), min(end, hi)
    if end - start < 0.1:
        raise PlanningError(
            f"no target region: stations {surface.boom_station + start_ahead_m:.2f}…"
            f"{surface.boom_station + start_ahead_m + length_m:.2f} m{why} and the cloud "
            f"({lo:.2f}…{hi:.2f} m) leave less than 0.1 m to spray")
    if not surface.any_above(min_height_m):
        raise PlanningError(f"no target region: no lining point is {min_height_m} m above the floor")
    return Region(start, end, min_height_m)


class LocalSurface:
    """Where a line along the surface normal meets the cloud: the Gaussian-weighted (σ ``sigma``,
    by distance from the line) mean offset along the line of the ``k`` nearest points, from the
    line's origin and then once more from that first estimate. :meth:`probe` can widen σ where
    the cloud is sparse and down-weight outliers along the line (see there).

    The nearest points are found in cubic cells (the points sorted by cell, each line's cells
    searched ring by ring: exact, the k-d tree's neighbours ties aside), compiled with the
    estimate (geometry_jit.probe_lines)."""

    def __init__(self, points: F64, sigma: float, k: int = 24):
        p = np.asarray(points, dtype=np.float64)
        self.sigma = sigma
        self.k = min(k, len(points))
        # per column: reductions and gathers along axis 0 of (N, 3) are several times slower
        cols = [np.ascontiguousarray(p[:, a]) for a in range(3)]
        self.lo = np.array([c.min() for c in cols])
        self.cell = _CELL_M
        for _ in range(2):
            i, j, k_ = (np.floor((c - lo) / self.cell).astype(np.int64)
                        for c, lo in zip(cols, self.lo, strict=True))
            self.dims = np.array([i.max(), j.max(), k_.max()], dtype=np.int64) + 1
            key = (i * self.dims[1] + j) * self.dims[2] + k_
            order = np.argsort(key)
            key = key[order]
            first = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
            # cells of about k points: a cloud far denser or sparser than the planner's is cut
            # again in cells scaled to it (points per cell go with the cell's area on a surface)
            share = len(p) / len(first) / max(self.k, 1)
            if 0.25 <= share <= 4.0:
                break
            self.cell *= float(np.sqrt(1.0 / share))
        self.points = np.take(p, order, axis=0)
        self.keys = key[first]
        self.starts = np.append(first, len(p)).astype(np.int64)

    def hit(self, origin: F64, direction: F64) -> F64:
        """Surface points (M, 3) on the lines origin + t·direction (unit directions)."""
        return self.probe(origin, direction)[0]

    def probe(self, origin: F64, direction: F64, min_points: int = 0,
              outlier_m: float = 0.0) -> tuple[F64, F64]:
        """Surface points on the lines and the distance of the nearest cloud point from each
        line (large where the cloud has no points near the line).

        ``min_points``: σ grows, line by line, to the distance from the line of its
        ``min_points``-th nearest neighbour where that is larger: where the cloud is sparse a
        fixed σ leaves the estimate to the one or two nearest points and their range noise.
        ``outlier_m`` (> 0): the last estimate is refined by Tukey's biweight on the offsets along the
        line (points this far from the estimate weigh nothing): returns a few centimetres in
        front of the rock (wire mesh, a bolt plate, stray returns) no longer pull it inwards."""
        hit, low = kernels().probe_lines(
            np.ascontiguousarray(origin, dtype=np.float64),
            np.ascontiguousarray(direction, dtype=np.float64), self.points, self.keys,
            self.starts, self.lo, self.dims, self.cell, self.k, self.sigma,
            min(int(min_points), self.k), float(outlier_m))
        return hit, np.sqrt(low)


def _smooth(values: F64, weights: F64, sigma_cells: float) -> tuple[F64, F64]:
    """Normalised convolution: Gaussian-weighted mean of per-cell means, and the weight."""
    if sigma_cells <= 0:
        return values, weights
    w = gaussian_filter(weights, sigma_cells, mode="constant", truncate=3.0)
    v = gaussian_filter(np.where(weights > 0, values * weights, 0.0), sigma_cells,
                        mode="constant", truncate=3.0)
    return np.where(w > 0, v / np.where(w > 0, w, 1.0), np.nan), w


def _local_plane(values: F64, weights: F64, sigma_cells: float, ridge: float = 0.05
                 ) -> tuple[F64, F64, F64, F64]:
    """Gaussian-weighted least-squares plane v ≈ v₀ + g_i·Δi + g_j·Δj about every cell (first-
    order normalised convolution; Gaussian σ ``sigma_cells``, truncated at 3σ, zero outside the
    grid): (v₀, g_i, g_j per cell, total weight). Unlike the weighted mean it is unbiased on a
    sloping surface when the weights are lopsided (the edge of a shadow, a dense patch beside a
    sparse one). ``ridge`` (× σ²) pulls the slopes of cells with one-sided support towards
    zero. Compiled (geometry_jit.local_plane): the moments' nine filters and the per-cell solve
    in one call."""
    ref = float(np.sum(np.where(weights > 0, values * weights, 0.0)) / max(weights.sum(), 1e-12))
    v = np.where(weights > 0, values - ref, 0.0)
    # scipy.ndimage's Gaussian kernel (truncate 3), its centre and right half
    radius = int(3.0 * sigma_cells + 0.5)
    phi = np.exp(-0.5 / sigma_cells ** 2 * np.arange(-radius, radius + 1) ** 2)
    taps = (phi / phi.sum())[radius:]
    v0, gi, gj, w = kernels().local_plane(v, np.ascontiguousarray(weights, dtype=np.float64), taps,
                                          ridge * sigma_cells ** 2)
    return v0 + ref, gi, gj, w


@dataclass(frozen=True)
class SurfaceGrid:
    """r(station, angle) on a regular grid: ``stations`` (S,), ``angles`` (A,) (lining angles),
    cell counts (rock and steel), the median radius of each cell's rock smoothed for range (where
    only steel was seen: the footprint-smoothed rock behind it) and over the footprint,
    positions and footprint-smoothed unit inward normals (S, A, 3), cell areas (S, A) m²; NaN
    where the surface is unknown."""

    frame: TunnelFrame
    floor_depth: float
    stations: F64
    angles: F64
    count: F64
    radius: F64  # lightly smoothed: where the surface is
    smooth: F64  # the envelope (arches and other narrow protrusions left out), smoothed over the
    # footprint; it bridges shadows about a footprint wide
    position: F64
    normal: F64  # footprint-smoothed
    area: F64

    @property
    def ds(self) -> float:
        return float(self.stations[1] - self.stations[0])

    @property
    def da(self) -> float:
        return float(self.angles[1] - self.angles[0])

    @property
    def height(self) -> F64:
        return self.radius * np.sin(self.angles)[None, :] + self.floor_depth

    @property
    def has_data(self) -> Mask:
        return self.count > 0

    def mask(self, region: Region) -> Mask:
        """Cells of the target: with points, inside the stations, high enough over the floor,
        with a known footprint normal (a cell whose points are too few and too far from others
        for a footprint fit, found on a full 1.2 M-point scan, cannot be sprayed at an angle nor
        have its layer predicted)."""
        s = self.stations[:, None]
        return (self.has_data & (s >= region.start) & (s <= region.end)
                & (self.height >= region.min_height) & np.isfinite(self.normal[..., 0]))

    def _bilinear(self, values: F64, s: F64, a: F64) -> F64:
        """values (S, A, ...) at (s, a); NaN outside the grid or next to an empty cell."""
        fs = (np.asarray(s, dtype=float) - self.stations[0]) / self.ds
        fa = (np.asarray(a, dtype=float) - self.angles[0]) / self.da
        inside = (fs >= 0) & (fs <= len(self.stations) - 1) & (fa >= 0) & (fa <= len(self.angles) - 1)
        i = np.clip(np.floor(fs).astype(np.int64), 0, len(self.stations) - 2)
        j = np.clip(np.floor(fa).astype(np.int64), 0, len(self.angles) - 2)
        u, v = fs - i, fa - j
        extra = (1,) * (values.ndim - 2)
        u = u.reshape(u.shape + extra)
        v = v.reshape(v.shape + extra)
        out = (values[i, j] * (1 - u) * (1 - v) + values[i + 1, j] * u * (1 - v)
               + values[i, j + 1] * (1 - u) * v + values[i + 1, j + 1] * u * v)
        return np.where(inside.reshape(inside.shape + extra), out, np.nan)

    def normal_at(self, s: ArrayLike, a: ArrayLike) -> F64:
        """Footprint-smoothed unit inward normals at stations s and lining angles a."""
        return unit(self._bilinear(self.normal, np.asarray(s), np.asarray(a)))

    def radius_at(self, s: ArrayLike, a: ArrayLike) -> F64:
        return self._bilinear(self.radius, np.asarray(s), np.asarray(a))

    def smooth_radius_at(self, s: ArrayLike, a: ArrayLike) -> F64:
        return self._bilinear(self.smooth, np.asarray(s), np.asarray(a))

    def cells(self, mask: Mask) -> tuple[F64, F64, F64]:
        """Positions, normals and areas of the cells in ``mask`` (flattened, row-major)."""
        return self.position[mask], self.normal[mask], self.area[mask]


def _bridge(values: F64, known: Mask, max_cells: int) -> tuple[F64, F64]:
    """Cells not ``known`` between two known cells of the same angle column (axis 1) at most
    ``max_cells`` apart along the stations (axis 0), filled by linear interpolation between
    them: (the values with the fills, 1.0 on the filled cells, else 0.0)."""
    n = values.shape[0]
    idx = np.broadcast_to(np.arange(n)[:, None], values.shape)
    prev = np.maximum.accumulate(np.where(known, idx, -1), axis=0)
    nxt = np.minimum.accumulate(np.where(known, idx, n)[::-1], axis=0)[::-1]
    fill = ~known & (prev >= 0) & (nxt < n) & (nxt - prev - 1 <= max_cells)
    cols = np.broadcast_to(np.arange(values.shape[1])[None, :], values.shape)
    f = (idx - prev) / np.maximum(nxt - prev, 1)
    line = (values[np.clip(prev, 0, n - 1), cols] * (1 - f)
            + values[np.clip(nxt, 0, n - 1), cols] * f)
    return np.where(fill, line, values), fill.astype(float)


def section_points(centre: F64, lat: F64, up: F64, angles: ArrayLike, radius: ArrayLike) -> F64:
    """``frame.point`` from the frame already evaluated: points at ``angles`` and ``radius`` in
    the section planes with these centres and lateral and up axes (…, 3), broadcast."""
    r, a = np.asarray(radius, dtype=float), np.asarray(angles, dtype=float)
    return centre + (r * np.cos(a))[..., None] * lat + (r * np.sin(a))[..., None] * up


def _frames(frame: TunnelFrame, stations: F64) -> F64:
    """Centres, lateral and up axes at the stations (3, S, 3)."""
    _, lat, up = frame.frame(stations)
    return np.stack([frame.point(stations), lat, up])


def build_grid(surface: TargetSurface, s_range: tuple[float, float], cell_m: float,
               range_sigma_m: float, normal_sigma_m: float, protrusion_m: float = 0.1,
               bridge_m: float | None = None) -> SurfaceGrid:
    """The surface between stations s_range as a :class:`SurfaceGrid` with cells ``cell_m``;
    ``bridge_m``: unseen strips of rock up to this long along the axis are bridged for the
    footprint fit (None: [path] bridge_m's default)."""
    if bridge_m is None:
        bridge_m = float(PathConfig.model_fields["bridge_m"].default)
    s, a, r = surface.station, surface.angle, surface.radius
    sel = (s >= s_range[0] - cell_m) & (s <= s_range[1] + cell_m)
    if not sel.any():
        raise PlanningError(f"no surface points between stations {s_range[0]:.2f} and "
                            f"{s_range[1]:.2f} m")
    s, a, r = s[sel], a[sel], r[sel]
    steel = (np.zeros(len(s), dtype=bool) if surface.steel is None
             else np.asarray(surface.steel[sel], dtype=bool))
    if steel.all():
        raise PlanningError(f"only steel between stations {s_range[0]:.2f} and {s_range[1]:.2f} m")
    r_ref = float(np.median(r[~steel]))
    da = cell_m / r_ref
    stations = np.arange(s_range[0] - cell_m, s_range[1] + 1.5 * cell_m, cell_m)
    angles = np.arange(a.min(), a.max() + da, da)
    n_s, n_a = len(stations), len(angles)
    i = np.clip(np.rint((s - stations[0]) / cell_m).astype(np.int64), 0, n_s - 1)
    j = np.clip(np.rint((a - angles[0]) / da).astype(np.int64), 0, n_a - 1)
    flat = np.where(steel, -1, i * n_a + j)
    # the median keeps a cell on the rock where a few points of an arch or the mesh fall in it
    r_med, cnt = binned_quantile(flat, r, n_s * n_a, 0.5, 1)
    count = cnt.reshape(n_s, n_a).astype(float)
    on_steel = np.bincount((i * n_a + j)[steel], minlength=n_s * n_a).reshape(n_s, n_a)
    r_cell = np.nan_to_num(r_med.reshape(n_s, n_a))
    r_range, w_range = _smooth(r_cell, count, range_sigma_m / cell_m)
    # the envelope: the rock without steel arches (rings at one station, narrower than the
    # footprint) and the like. Cells more than protrusion_m inside a high percentile of the
    # cells within about ±2σ of the footprint along the axis (small holes filled) are left out;
    # the rest smoothed over the footprint give the normals
    filled, _ = _smooth(r_cell, count, 1.0)
    filled = np.where(count > 0, r_cell, np.where(np.isfinite(filled), filled, r_ref))
    size = 2 * int(np.ceil(2.0 * normal_sigma_m / cell_m)) + 1
    # scipy's percentile_filter(filled, 75, size=(size, 1), mode="nearest"), compiled: scipy's
    # is a general N-d rank filter, ten times slower on this 1-d footprint
    outer = kernels().rank_along_rows(filled, size, int(size * 75.0 / 100.0))
    # cells weigh by the area they cover, not by their points: the footprint's normal is an area
    # average, and a scan samples the rock unevenly (densely where it looks at it square on,
    # near the sensor): weighted by points, a dense patch on one side of the footprint tilts its
    # plane (measured on a 400 k-ray sim scan: axis within 2° of the true footprint normal
    # 68.6 -> 71.2 %, on two merged scans 90.9 -> 94.3 %; the true rock's unchanged)
    rock = ((count > 0) & (r_cell >= outer - protrusion_m)).astype(float)
    # unseen rock between seen rock of the same angle (an arch's strip, the shadow it casts, a
    # strip the scan missed) is filled by straight lines between them: the mean slope across a
    # strip is the difference of its edges over its width, which a plane fitted to one side does
    # not know (400 k-ray sim scan: axis within 2° 69.8 -> 80.2 %, two merged scans 94.2 ->
    # 96.8 %); the filled cells count as rock for the footprint fit
    r_fit, filled_in = _bridge(r_cell, rock > 0, round(bridge_m / cell_m))
    rock = rock + filled_in
    r_norm, g_s, g_a, w_norm = _local_plane(r_fit, rock, normal_sigma_m / cell_m)
    # the surface is known where data are near: a tenth of the typical cell's weight (for the
    # footprint-wide field, a fiftieth of the footprint covered: it bridges shadows up to about a
    # footprint wide)
    typical = float(np.median(count[count > 0]))
    r_range = np.where(w_range >= 0.1 * typical, r_range, np.nan)
    r_norm = np.where(w_norm >= 0.02, r_norm, np.nan)
    # behind steel the rock is where its envelope bridges it: the layer there is laid on the rock
    # with the arch embedded in it
    r_range = np.where(np.isfinite(r_range) | (on_steel == 0), r_range, r_norm)
    # positions and the local planes' normals, their tangents by central differences of the frame
    # over a cell (the frame evaluated once per station, not once per cell)
    frame = surface.frame
    h_s, h_a = 0.5 * cell_m, 0.5 * da
    frames = np.stack([_frames(frame, stations + h) for h in (0.0, h_s, -h_s)])
    trig = np.stack([(np.cos(angles + h), np.sin(angles + h)) for h in (0.0, h_a, -h_a)])
    pos, nrm, area = kernels().grid_geometry(frames, trig, np.nan_to_num(r_range, nan=r_ref),
                                          np.nan_to_num(r_norm, nan=r_ref), g_s, g_a, cell_m, da)
    unknown = ~np.isfinite(r_range)
    pos[unknown] = np.nan
    nrm[~np.isfinite(r_norm)] = np.nan
    area[unknown] = 0.0
    return SurfaceGrid(surface.frame, surface.floor_depth, stations, angles, count + on_steel,
                       r_range, r_norm, pos, nrm, area)

"""The whole perception pipeline: a scan in the base frame → the cleaned tunnel surface, its axis,
centreline, slices and profiles. This is the API the planner builds on.

``process_scan(points, cfg, design, sensor=None, clock=None) -> ScanResult``

- ``points`` (N, 3): the scan in the base frame (see daemon/perception/frame.py to get there).
- ``sensor``: the sensor's position in the base frame, if known: the local origin and the centre
  of the range crop (without it the crop is skipped and the median point is the local origin).
- ``clock``: a callable returning seconds (e.g. ``time.perf_counter``); when given, the result's
  ``timings_s`` holds the time of every step. The cores never read a clock themselves.

Steps (perception.toml tables): frame (local origin, range crop) → voxel downsample → local planes
on a coarse grid (normals) → axis direction from the normals, axis point from a design-profile
fit, centreline through per-slice fits → floor plane → profile residual (denoise: per-station,
per-angle robust profile of the reliable patches, i.e. those whose normal is perpendicular to the
axis) → objects (connected components on a voxel grid with the floor set aside, the footprint of
removed objects cleared from the floor) → the centreline refitted on the cleaned surface → slices.

:class:`ScanResult` holds, in the base frame: the kept surface ``points`` with inward unit
``normals`` and ``part`` (0 lining: walls, crown, arches, mesh; 1 floor; 2 face), ``steel``
(the lining points on a found steel arch, see daemon/perception/arches.py; None where arches
were not looked for), the points'
``station``/``angle``/``radius`` on ``centreline`` (a :class:`~daemon.perception.centreline.
Centreline`: ``coords(points)`` and ``point(station, angle, radius)`` parametrise any point),
``axis_point``/``axis_direction`` (the centreline at the median station of the lining and its
tangent there), ``slices`` (:class:`~daemon.perception.slices.Slice`), the fitted mean overbreak,
the floor's normal,
``counts``, ``timings_s``, and for evaluation the class of every downsampled voxel and the voxel
of every input point. ``to_json()`` is the documented output format of ``shotcrete scan process``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from daemon.kinematics.geometry import unit
from daemon.perception.arches import ArchFit, find_arches, steel_mask
from daemon.perception.axis import axis_direction, fit_centreline, straight_axis
from daemon.perception.centreline import AxisError, Centreline
from daemon.perception.design import DesignError, DesignProfile
from daemon.perception.filters import (
    FilterError,
    angular_spacing,
    components,
    face_station,
    fit_floor,
    footprint,
    seen_through,
)
from daemon.perception.profile import bin_index, fill_angles
from daemon.perception.settings import PerceptionConfig
from daemon.perception.slices import Slice, make_slices
from daemon.perception.voxel import (
    GridError,
    cell_keys,
    downsample,
    group,
    means,
    patches,
    smallest_eigen,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

PART_LINING, PART_FLOOR, PART_FACE = 0, 1, 2
# class of every downsampled voxel: the three parts kept, then what was removed
NOISE, OBJECT = 3, 4
CLASS_NAMES = ("lining", "floor", "face", "noise", "object")


class PerceptionError(ValueError):
    """A scan in which no tunnel can be found, with the reason."""


@dataclass(frozen=True)
class ScanResult:
    points: F64
    normals: NDArray[np.float32]
    part: NDArray[np.uint8]
    station: F64
    angle: F64
    radius: F64
    centreline: Centreline
    axis_point: F64
    axis_direction: F64
    slices: list[Slice]
    design: DesignProfile
    overbreak_mean_m: float
    floor_normal: F64 | None  # unit, base frame, at the axis point; None if no floor was found
    counts: dict[str, int]
    timings_s: dict[str, float]
    voxel_class: NDArray[np.int8]
    voxel_of_input: I64
    arches: tuple[ArchFit, ...] = ()  # steel arches found (base frame), marks of the design axis
    steel: NDArray[np.bool_] | None = None  # kept points on a found arch (flange and sides)
    # the removed objects that are solid, their returns on a surface with their neighbours in the
    # scan (the duct, vehicles, people, a cable; downsampled, base frame): not surface, but what
    # the boom must keep clear of; dust is not among them. None: not known (no sensor position
    # to tell dust from solid)
    obstacles: F64 | None = None
    # where the scans were taken from (K, 3), base frame: the space behind an object as its
    # sensor saw it is unseen; None: not known
    sensors: F64 | None = None

    @property
    def station_range(self) -> tuple[float, float]:
        """Stations where the centreline rests on fitted slices and the lining was seen."""
        s = self.station[self.part == PART_LINING]
        lo, hi = self.centreline.station_range
        return max(lo, float(s.min())), min(hi, float(s.max()))

    def centreline_points(self, step_m: float = 0.5) -> F64:
        """The centreline sampled over :attr:`station_range`."""
        lo, hi = self.station_range
        st = np.arange(np.ceil(lo / step_m) * step_m, hi + 1e-9, step_m)
        return self.centreline.point(st)

    def to_json(self) -> dict[str, Any]:
        """The output of ``shotcrete scan process`` (NaN, i.e. occluded, as null)."""
        def arr(v: F64, nd: int = 4) -> list[Any]:
            return [None if not np.isfinite(x) else round(float(x), nd) for x in v]
        slices = [{"station": round(sl.station, 4), "centre": arr(sl.centre),
                   "profile": {"angles_deg": arr(np.degrees(sl.angles), 3),
                               "radius_m": arr(sl.radius)},
                   "overbreak_m": arr(sl.overbreak)} for sl in self.slices]
        return {"axis": {"point": arr(self.axis_point), "direction": arr(self.axis_direction, 6)},
                "centreline": [arr(p) for p in self.centreline_points()],
                "slices": slices, "counts": dict(self.counts),
                "timings_s": {k: round(v, 4) for k, v in self.timings_s.items()}}


class _Timer:
    def __init__(self, clock: Callable[[], float] | None):
        self.clock = clock
        self.last = clock() if clock else 0.0
        self.timings: dict[str, float] = {}

    def mark(self, step: str) -> None:
        if self.clock is None:
            return
        now = self.clock()
        self.timings[step] = self.timings.get(step, 0.0) + now - self.last
        self.last = now


def _dot(a: F64, b: F64) -> F64:
    return np.einsum("ij,ij->i", a, b)


def scan_spacing(directions: F64) -> float:
    """The scan's angular spacing from a thinned sample of its directions: a sample of every k-th
    return is k times sparser, so its spacing is √k times the scan's."""
    k = max(1, len(directions) // 200_000)
    return angular_spacing(directions[::k]) / np.sqrt(k)


def supported(directions: F64, scan: I64, spacing: float, spacings: float, range_m: float,
              min_returns: int) -> NDArray[np.bool_]:
    """Returns (directions (N, 3) from their own sensor, the scan of each) that lie on a surface:
    at least ``min_returns`` other returns of the same scan within ``spacings`` × its angular
    ``spacing`` in direction (a box about the ray) came back within ``range_m`` of its range.
    A solid object, however thin (a cable, a hanger), stops neighbouring rays at about the same
    range; dust in the air returns from a random depth on a few percent of the rays, so its
    neighbours went on to the lining or came back from other depths."""
    rng = np.sqrt(_dot(directions, directions))
    feat = np.column_stack([directions / (np.maximum(rng, 1e-12) * (spacings * spacing))[:, None],
                            rng / range_m, 4.0 * np.asarray(scan, dtype=float)])
    # the return itself and its nearest others in that box (a k-nearest query stops at k, a
    # count of all neighbours would not: many times faster on a surface)
    dist, _ = cKDTree(feat).query(feat, k=min_returns + 1, p=np.inf, distance_upper_bound=1.0)
    return np.isfinite(dist[:, -1])


def narrow(points: F64, size: float) -> F64:
    """The spread (1σ, m) of every point's cell along the middle of its three principal
    directions, the larger of two grids of ``size`` half a cell apart (a sliver of a sheet at the
    edge of one grid's cell lies well inside the other's): about zero on a line or a dot, a fair
    share of ``size`` on a sheet or in a lump; inf in a cell of fewer than three points."""
    out = np.zeros(len(points))
    for shift in (0.0, 0.5 * size):
        inverse, counts = group(cell_keys(points + shift, size)[0])
        d = points - means(points, inverse, counts)[inverse]
        cov = np.empty((counts.size, 3, 3))
        for a in range(3):
            for b in range(a, 3):
                cov[:, a, b] = cov[:, b, a] = np.bincount(inverse, weights=d[:, a] * d[:, b],
                                                          minlength=counts.size) / counts
        middle = np.sqrt(smallest_eigen(cov)[0][:, 1])
        out = np.maximum(out, np.where(counts >= 3, middle, np.inf)[inverse])
    return out


def process_scan(points: F64, cfg: PerceptionConfig, design: DesignProfile,
                 sensor: F64 | None = None, clock: Callable[[], float] | None = None,
                 rays: tuple[F64, I64] | None = None) -> ScanResult:
    """The cleaned surface, axis, centreline and slices of one (merged) scan; see the module.
    ``rays``: for a merged scan, the sensor positions (K, 3) and which one saw each point (N,),
    so that the solid-object test follows each scan's own rays (default: every point from
    ``sensor``)."""
    try:
        return _process(points, cfg, design, sensor, clock, rays)
    except (AxisError, DesignError, FilterError, GridError) as exc:
        raise PerceptionError(str(exc)) from None


def _process(points: F64, cfg: PerceptionConfig, design: DesignProfile, sensor: F64 | None,
             clock: Callable[[], float] | None, rays: tuple[F64, I64] | None) -> ScanResult:
    tm = _Timer(clock)
    pts = np.asarray(points, dtype=float)
    n_in = len(pts)
    if n_in < cfg.min_points:
        raise PerceptionError(f"{n_in} points: a tunnel scan needs at least {cfg.min_points}")
    # 1. local origin (precision, brief §3) and the range crop
    origin = (np.asarray(sensor, dtype=float) if sensor is not None
              else np.round(np.median(pts[:: max(1, n_in // 20000)], axis=0)))
    p = pts - origin
    voxel_of_input = np.full(n_in, -1, np.int64)
    sel = None
    # each return's ray from its own sensor (a merged cloud's second scan is cropped by its own
    # sensor, not again by the first's) and which scan it is from
    sensors = None if rays is None else np.asarray(rays[0], dtype=float)
    where_from = (sensors if sensors is not None
                  else None if sensor is None else np.asarray(sensor, dtype=float).reshape(1, 3))
    scan_of = np.zeros(n_in, dtype=np.int64) if rays is None else np.asarray(rays[1], dtype=np.int64)
    ray_dir = p if sensors is None else pts - sensors[scan_of]
    if sensor is not None:
        r2 = _dot(ray_dir, ray_dir)
        sel = np.flatnonzero((r2 >= cfg.frame.min_range_m ** 2) & (r2 <= cfg.frame.max_range_m ** 2))
        p, ray_dir, scan_of = p[sel], ray_dir[sel], scan_of[sel]
        if len(p) < cfg.min_points:
            raise PerceptionError(f"only {len(p)} points within {cfg.frame.min_range_m}–"
                                  f"{cfg.frame.max_range_m} m of the sensor: not a tunnel scan "
                                  "(or the pose is wrong)")
    tm.mark("frame")

    # 4. voxel downsample
    q, vox = downsample(p, cfg.voxel.size_m)
    if sel is None:
        voxel_of_input[:] = vox
    else:
        voxel_of_input[sel] = vox
    tm.mark("downsample")

    # local planes
    pt = patches(q, cfg.normals.voxel_m)
    planar = pt.planar(cfg.normals.min_points, cfg.normals.max_flatness)
    if planar.sum() < 50:
        raise PerceptionError(f"no surface found: only {int(planar.sum())} planar patches of "
                              f"{cfg.normals.voxel_m} m")
    tm.mark("normals")

    # 7. axis and centreline on the reliable patches
    ax = cfg.axis
    sin_rel = np.sin(np.radians(ax.reliable_angle_deg))
    zero = -origin  # the base frame's origin: station 0 is at its foot
    a0 = axis_direction(pt.normal[planar], pt.count[planar].astype(float), ax)
    rel0 = planar & (np.abs(pt.normal @ a0) < sin_rel)
    w_p = np.ones(len(pt.count))  # area weights: one per planar patch
    line, delta = straight_axis(pt.centroid[rel0], w_p[rel0], a0, design, ax, zero)
    if ax.centreline:
        line, delta = fit_centreline(pt.centroid[rel0], w_p[rel0], line, design, ax)
    tm.mark("axis")

    # tunnel coordinates of the points and patches
    cq = line.local(q)
    s_q, th_q, r_q = cq.station, cq.angle, cq.radius
    slu_q = np.column_stack([s_q, r_q * np.cos(th_q), r_q * np.sin(th_q)])
    cp = line.local(pt.centroid, pt.normal)
    assert cp.vt is not None and cp.vu is not None
    s_p, th_p, r_p = cp.station, cp.angle, cp.radius
    slu_p = np.column_stack([s_p, r_p * np.cos(th_p), r_p * np.sin(th_p)])
    along_p = np.abs(cp.vt)
    reliable = planar & (along_p < sin_rel)

    # 6a. the floor plane
    fl = cfg.floor
    lo, hi = design.floor_angles()
    floor_ang_q = (th_q < lo) & (th_q > hi)
    floor_ang_p = (th_p < lo) & (th_p > hi)
    cand = (planar & floor_ang_p & (np.abs(cp.vu) > np.cos(np.radians(fl.normal_angle_deg)))
            & (slu_p[:, 2] < -0.5 * design.floor_depth))
    plane = fit_floor(slu_p[cand], w_p[cand])
    if plane is not None:
        floor_q = floor_ang_q & (np.abs(plane.height(slu_q)) < fl.band_m)
        floor_p = floor_ang_p & (np.abs(plane.height(slu_p)) < fl.band_m)
    else:
        floor_q = np.zeros(len(q), dtype=bool)
        floor_p = np.zeros(len(pt.count), dtype=bool)
    tm.mark("floor")

    # 5. residual against a per-station, per-angle robust profile of the reliable patches
    dn = cfg.denoise
    n_a = round(360.0 / dn.angle_deg)
    s0 = float(s_q.min())
    n_s = int(np.ceil((float(s_q.max()) - s0) / dn.station_m)) + 1
    lin_p = reliable & ~floor_p
    b = bin_index(s_p[lin_p], th_p[lin_p], s0, dn.station_m, n_s, n_a)
    flat = np.full(n_s * n_a, -np.inf)
    np.maximum.at(flat, b[b >= 0], r_p[lin_p][b >= 0])
    prof = flat.reshape(n_s, n_a)
    ang_c = -np.pi + (np.arange(n_a) + 0.5) * (2 * np.pi / n_a)
    floor_bins = (ang_c < lo) & (ang_c > hi)
    expected = design.radius(ang_c) + np.where(floor_bins, 0.0, delta)
    prof[(prof < expected - dn.max_underbreak_m) | (prof > expected + dn.max_overbreak_m)] = np.nan
    prof[:, floor_bins] = expected[floor_bins]
    prof = fill_angles(prof)
    empty = np.isnan(prof).any(axis=1)
    prof[empty] = expected
    res_q = r_q - prof.reshape(-1)[bin_index(s_q, th_q, s0, dn.station_m, n_s, n_a)]
    res_p = r_p - prof.reshape(-1)[bin_index(s_p, th_p, s0, dn.station_m, n_s, n_a)]
    band_q = (res_q >= -dn.inside_m) & (res_q <= dn.outside_m)
    band_p = (res_p >= -dn.inside_m) & (res_p <= dn.outside_m)
    tm.mark("denoise")

    # the working face: inside the section at the far end of the lining, facing along the axis
    face_p = planar & (along_p > np.cos(np.radians(30.0))) & (res_p < -dn.inside_m)
    fs = face_station(s_p[lin_p & band_p], s_p[face_p], 20, dn.face_band_m)
    face_q = ((s_q >= fs) & (res_q < -dn.inside_m) & ~floor_q if fs is not None
              else np.zeros(len(q), dtype=bool))

    ob = cfg.objects
    # 6. objects: connected components, kept if the largest or lying on the tunnel profile
    on_q = band_q | face_q
    split = fl.remove_first and ob.method == "components"
    cl = ~floor_q if split else np.ones(len(q), dtype=bool)
    comp, sizes = components(slu_q[cl], ob.grid_m)
    keep_comp = np.zeros(len(sizes), dtype=bool)
    keep_comp[int(np.argmax(sizes))] = True
    if ob.method == "components":
        frac = np.bincount(comp, weights=on_q[cl], minlength=len(sizes)) / np.maximum(sizes, 1)
        keep_comp |= frac >= ob.on_profile_fraction
    isolated = np.zeros(len(sizes), dtype=bool)
    spacing = scan_spacing(p) if sensor is not None else np.inf
    if sensor is not None and ob.isolated_max_points > 0:
        # a speck of a few points where the scan samples a surface far more densely than the
        # grid is not a surface: it is dust (returns in the air near the sensor)
        rng_q = np.sqrt(_dot(q, q))[cl]
        med = np.full(len(sizes), np.inf)
        small = np.flatnonzero(sizes <= ob.isolated_max_points)
        if small.size:
            in_small = np.isin(comp, small)
            order = np.argsort(comp[in_small], kind="stable")
            cs, rs = comp[in_small][order], rng_q[in_small][order]
            first = np.searchsorted(cs, small)
            med[small] = rs[np.minimum(first + (sizes[small] - 1) // 2, len(rs) - 1)]
        isolated = med * spacing < ob.isolated_spacing_fraction * ob.grid_m
        keep_comp &= ~isolated
        keep_comp[int(np.argmax(sizes))] = True
    kept_q = np.zeros(len(q), dtype=bool)
    kept_q[cl] = keep_comp[comp]
    object_q = np.zeros(len(q), dtype=bool)
    object_q[cl] = ~keep_comp[comp] & ~isolated[comp]
    # dust specks are neither objects nor obstacles
    speck_q = np.zeros(len(q), dtype=bool)
    speck_q[cl] = isolated[comp]
    if split:
        kept_q |= floor_q
        if plane is not None and object_q.any():
            low = object_q & (plane.height(slu_q) < ob.footprint_height_m)
            under = footprint(slu_q[low][:, :2], slu_q[floor_q][:, :2], ob.grid_m)
            idx = np.flatnonzero(floor_q)[under]
            kept_q[idx] = False
            object_q[idx] = True
    tm.mark("objects")

    cls = np.full(len(q), NOISE, np.int8)
    cls[object_q] = OBJECT
    cls[kept_q & ~floor_q & ~face_q & (band_q | (not dn.enabled))] = PART_LINING
    cls[kept_q & floor_q] = PART_FLOOR
    cls[kept_q & face_q] = PART_FACE
    # steel arches in the lining: marks of the design axis (the rock's overbreak is not)
    arches: list[ArchFit] = []
    if cfg.arches.enabled and ax.centreline:
        ac = np.flatnonzero((cls == PART_LINING) & (res_q < -cfg.arches.gap_m))
        arches = find_arches(q[ac], s_q[ac], th_q[ac], r_q[ac], line, design, cfg.arches)
    tm.mark("arches")

    # thin objects hanging off the rock inside the band (a cable, a pipe) are not lining: lining
    # clearly in front of the rock right behind it, not on a found arch, whose returns lie on a
    # line, where the rest of the arches' flanges and sides and the mesh are sheets or lie on the
    # rock. The rock behind: a high quantile of the offsets from the design line (smooth along
    # the surface, where the horseshoe's radius is not) in cells along the surface (station,
    # arc), the median of a cell and its neighbours (rock fills most of them; the denoise bins
    # are too coarse for a few centimetres on rough rock)
    lin = np.flatnonzero(cls == PART_LINING)
    if dn.thin_width_m > 0 and lin.size:
        # arc length from the floor's middle: the angles' seam lies under the floor
        arc = np.mod(th_q[lin] + 0.5 * np.pi, 2 * np.pi) * (r_q - res_q)[lin]
        cell = np.column_stack([(s_q[lin] - s0) / dn.thin_cell_m, arc / dn.thin_cell_m]
                               ).astype(np.int64)
        off = r_q[lin] - design.shape_radius(th_q[lin])
        shape = (int(cell[:, 0].max()) + 1, int(cell[:, 1].max()) + 1)
        key = cell[:, 0] * shape[1] + cell[:, 1]
        # the rock's quantiles from an even sample of at most about 100 000 points (the sort is
        # the step's cost; a cell keeps tens of them)
        every = max(1, lin.size // 100_000)
        k_s, o_s = key[::every], off[::every]
        n_c = np.bincount(k_s, minlength=shape[0] * shape[1])
        rock = np.full(n_c.size, -np.inf)
        full = np.flatnonzero(n_c >= dn.thin_rock_min_points)
        at = (np.cumsum(n_c) - n_c)[full] + (dn.thin_rock_quantile * (n_c[full] - 1)).astype(int)
        rock[full] = o_s[np.lexsort((o_s, k_s))][at]
        rock = ndimage.median_filter(rock.reshape(shape), size=3)
        ahead = rock[cell[:, 0], cell[:, 1]] - off > dn.thin_front_m
        ahead[ahead] = ~steel_mask(s_q[lin[ahead]], th_q[lin[ahead]], r_q[lin[ahead]], arches,
                                   line, design, cfg.arches.label_margin_m)
        front = lin[ahead]
        wide = narrow(np.column_stack([s_q[front], arc[ahead], res_q[front]]), dn.thin_cell_m)
        thin = front[wide < dn.thin_width_m]
        if thin.size:
            comp_t, size_t = components(slu_q[thin], ob.grid_m)
            cls[thin[size_t[comp_t] >= dn.thin_min_points]] = NOISE
    tm.mark("thin")
    obstacles = None
    if sensor is not None:
        # what is not surface (objects, and whatever hangs off the lining outside its band: the
        # duct on its hangers) is an obstacle where it is solid: its returns lie on a surface with
        # their neighbours in the scan, while dust and stray returns float alone in the air
        cand = np.flatnonzero(((cls == OBJECT) | (cls == NOISE)) & ~speck_q)
        obstacles = np.zeros((0, 3))
        if cand.size:
            ray_spacing = spacing
            if sensors is not None:
                # one scan's own angular spacing (the merged cloud is denser than any one scan)
                ray_spacing = scan_spacing(ray_dir[scan_of == 0])
            is_cand = np.zeros(len(q), dtype=bool)
            is_cand[cand] = True
            mine = np.flatnonzero(is_cand[vox])
            on_surface = supported(ray_dir[mine], scan_of[mine], ray_spacing,
                                   ob.support_spacings, ob.support_range_m,
                                   ob.support_min_returns)
            # a voxel is solid if any of its returns is
            solid_q = np.bincount(vox[mine], weights=on_surface, minlength=len(q)) > 0
            if sensors is not None and len(sensors) > 1:
                # a solid-looking voxel another scan's rays passed through is free space (dust
                # near one sensor that the other scan saw the lining beyond)
                for j in range(len(sensors)):
                    check = cand[solid_q[cand]]
                    check = check[np.bincount(vox[scan_of != j], minlength=len(q))[check] > 0]
                    if check.size:
                        free = seen_through(q[check] + origin, sensors[j], p[scan_of == j] + origin,
                                            ray_spacing, ob.solid_cell_spacings, ob.free_space_m)
                        solid_q[check[free]] = False
            obstacles = q[cand[solid_q[cand]]] + origin
    lining_frac = np.count_nonzero(cls == PART_LINING) / len(q)
    if lining_frac < 0.2:
        raise PerceptionError(f"no tunnel found: only {100 * lining_frac:.0f} % of the points lie "
                              "on a tunnel surface matching the design profile")

    # the axis again, on the cleaned surface
    kept_frac_p = np.bincount(pt.of_point, weights=(cls <= PART_FLOOR), minlength=len(w_p)) / w_p
    fin = reliable & (kept_frac_p > 0.5)  # lining and floor: the floor completes the ring
    if ax.centreline:
        marks = np.array([a.centre for a in arches]).reshape(-1, 3)
        line, delta = fit_centreline(pt.centroid[fin], w_p[fin], line, design, ax, passes=1,
                                     start_scale=0.25, marks=marks,
                                     mark_sigma=np.full(len(marks), cfg.arches.sigma_m))
    else:
        a1 = axis_direction(pt.normal[fin], w_p[fin], ax)
        fin = planar & (kept_frac_p > 0.5) & (np.abs(pt.normal @ a1) < sin_rel)
        line, delta = straight_axis(pt.centroid[fin], w_p[fin], a1, design, ax, zero)
    if abs(delta) > dn.max_overbreak_m:
        raise PerceptionError(f"no tunnel found: the surface lies {delta:+.2f} m from the design "
                              "profile on average (wrong [design] or not a tunnel)")
    tm.mark("centreline")

    # results on the kept points, with the final centreline
    keep = np.flatnonzero(cls <= PART_FACE)
    qk = q[keep]
    part = cls[keep].astype(np.uint8)
    n_k = pt.normal[pt.of_point[keep]]
    ck = line.local(qk, n_k)
    assert ck.vt is not None and ck.vl is not None and ck.vu is not None
    s_k, th_k, r_k = ck.station, ck.angle, ck.radius
    outward = ck.vl * np.cos(th_k) + ck.vu * np.sin(th_k)
    flip = np.where(part == PART_FACE, ck.vt > 0, outward > 0)
    normals = np.where(flip[:, None], -n_k, n_k).astype(np.float32)
    steel = None
    if cfg.arches.enabled and ax.centreline:
        steel = (part == PART_LINING) & steel_mask(s_k, th_k, r_k, arches, line, design,
                                                   cfg.arches.label_margin_m)
    lo_fit, hi_fit = line.station_range
    wall = (part != PART_FACE) & (s_k >= lo_fit) & (s_k <= hi_fit)
    slices = make_slices(s_k[wall], th_k[wall], r_k[wall], line, design, cfg.slices)
    wall_idx = np.flatnonzero(wall)
    slices = [Slice(sl.station, sl.centre + origin, sl.tangent, sl.angles, sl.radius,
                    sl.overbreak, sl.count, wall_idx[sl.indices]) for sl in slices]
    s_mid = float(np.median(s_k[part == PART_LINING]))
    axis_dir = line.frame(np.array([s_mid]))[0][0]
    base_line = line.shifted(origin)
    floor_normal = None
    if plane is not None:
        t_m, l_m, u_m = (v[0] for v in line.frame(np.array([s_mid])))
        floor_normal = unit(-plane.coef[2] * t_m - plane.coef[1] * l_m + u_m)
    counts = {"input": n_in, "downsampled": len(q), "surface": len(keep),
              "removed_noise": int(np.count_nonzero(cls == NOISE)),
              "removed_objects": int(np.count_nonzero(cls == OBJECT))}
    tm.mark("slices")
    return ScanResult(qk + origin, normals, part, s_k, th_k, r_k, base_line,
                      base_line.point(np.array([s_mid]))[0], axis_dir, slices, design, delta,
                      floor_normal, counts, dict(tm.timings), cls, voxel_of_input,
                      tuple(ArchFit(a.station, a.centre + origin, a.delta, a.used, a.coverage,
                                    a.width) for a in arches), steel,
                      obstacles, where_from)

"""The planner, end to end: target surface in, passes of timed nozzle points with joints and a
predicted thickness map out.

``plan_spray`` = ``plan_geometry`` (the target region; the arc spacing from the deposition model;
the surface grid; the paper's spray points on the middle planes; the arcs and the serpentine
pass) → ``plan_schedule`` (the required thickness under every point, the passes and the nozzle
speeds that lay it) → joints for every point and the clearance check → the holes re-aimed
round obstacles where a tilted spray axis reaches them (daemon/planning/aim.py; the schedule
slowed there for the rebound) → reconfigurations mid-arc taken out where one side's posture
branch can be carried across (daemon/planning/branches.py) → the motion between the points
routed and checked (``_routed``:
transits for the long moves, detours round what they would sweep, the executed spline between
them looked at; daemon/planning/transit.py) → ``lay_layer``
(the time parameterisation, the deposition with the spray off along transits and holes, and the
statistics over the target). Each step is reported to the optional ``on_step`` hook, which the
shell uses to time them; the core reads no clock.

Every pass runs the same points, alternately backwards (the next pass starts where the last one
ended), so each lays the same layer: joints and times are solved once. ``Plan.arc_path`` gives one
arc of one pass as plain arrays (positions, spray axes, times) for a tracking experiment.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import maximum_filter

from daemon.kinematics.chain import Chain
from daemon.kinematics.solve import IKSolver
from daemon.planning.aim import reaim
from daemon.planning.branches import one_branch
from daemon.planning.deposition import (
    Samples,
    Schedule,
    arc_spacing,
    deposit,
    footprint_sigma,
    retained,
    sample_path,
    schedule,
)
from daemon.planning.path import SprayPath, plan_path
from daemon.planning.settings import DepositionConfig, SprayConfig, TrajectoryConfig
from daemon.planning.slicing import arc_stations, spray_points
from daemon.planning.surface import (
    F64,
    LocalSurface,
    Mask,
    PlanningError,
    Region,
    SurfaceGrid,
    TargetSurface,
    build_grid,
    kernels,
    lining_angle,
    target_region,
)
from daemon.planning.timing import Timing, pass_trajectory, time_path
from daemon.planning.trajectory import JointPath, Obstacles, solve_joints, warm_kernels
from daemon.planning.transit import (
    Detours,
    SweepingMove,
    Transit,
    plan_transits,
    route_transits,
    sweeping_pieces,
)

Hook = Callable[[str], None]

# rounds of looking at the executed spline between the transits (each may add transits)
_PIECE_ROUNDS = 3


@dataclass(frozen=True)
class Required:
    """Thickness to add (mm) on a (station, lining angle) grid; NaN or ≤ 0 where none is needed."""

    stations: F64
    angles: F64
    mm: F64

    def at(self, s: F64, a: F64) -> F64:
        """Nearest-cell lookup; NaN outside the grid."""
        i = np.rint((s - self.stations[0]) / (self.stations[1] - self.stations[0])).astype(np.int64)
        j = np.rint((a - self.angles[0]) / (self.angles[1] - self.angles[0])).astype(np.int64)
        inside = (i >= 0) & (i < len(self.stations)) & (j >= 0) & (j < len(self.angles))
        out = np.full(np.shape(s), np.nan)
        out[inside] = self.mm[i[inside], j[inside]]
        return out


@dataclass(frozen=True)
class LayerStats:
    """Thickness over the target: mean (mm), coefficient of variation, share of the area within
    ± tolerance of the required, share covered (at least ``covered_fraction`` of the required),
    target area (m²) and concrete in place per metre of tunnel (m³/m)."""

    mean_mm: float
    cv: float
    within_tolerance: float
    covered: float
    area_m2: float
    m3_per_m: float


def layer_stats(thickness_mm: F64, required_mm: F64, area: F64, tolerance_mm: float,
                covered_fraction: float, length_m: float) -> LayerStats:
    ok = np.isfinite(thickness_mm)
    w = np.where(ok, area, 0.0)
    total = float(w.sum())
    if total <= 0:
        return LayerStats(float("nan"), float("nan"), 0.0, 0.0, 0.0, 0.0)
    t = np.where(ok, thickness_mm, 0.0)
    mean = float(np.sum(w * t) / total)
    sd = float(np.sqrt(np.sum(w * (t - mean) ** 2) / total))
    within = float(np.sum(w * (np.abs(t - required_mm) <= tolerance_mm)) / total)
    covered = float(np.sum(w * (t >= covered_fraction * required_mm)) / float(area.sum()))
    return LayerStats(mean, sd / mean if mean > 0 else float("nan"), within, covered,
                      float(area.sum()), float(np.sum(w * t) / 1000.0 / max(length_m, 1e-9)))


@dataclass
class Plan:
    """A plan: the region, the schedule, pass 1 (path, joints, reachability, timing), the number
    of passes, and the surface grid with the target mask, required and predicted thickness (mm)."""

    region: Region
    schedule: Schedule
    path: SprayPath
    joints: JointPath
    reachable: NDArray[np.bool_]
    reason: list[str | None]
    timing: Timing
    grid: SurfaceGrid
    mask: Mask
    required_mm: F64
    predicted_mm: F64
    stats: LayerStats
    standoff_m: float
    # the long moves between consecutive reachable points, run as transits (spray off), and the
    # approach from the boom's posture at planning time (start −1)
    transits: list[Transit] = field(default_factory=list)
    # what the boom was kept clear of (None: the clearance check was off)
    obstacles: Obstacles | None = None
    # pass 1: the spray is on along the segment from each point to the next (N,; the last False)
    sprays: NDArray[np.bool_] | None = None
    # pieces of the executed spline still sweeping after the routing rounds (reported)
    unrouted: list[SweepingMove] = field(default_factory=list)
    # each point's spray axis tilt from the normal aim, deg (0: along the normal; see aim.py)
    tilt_deg: F64 | None = None

    @property
    def passes(self) -> int:
        return self.schedule.passes

    @property
    def long_moves(self) -> int:
        return len(self.transits)

    @property
    def sweeping(self) -> list[SweepingMove]:
        """The transits whose legs would sweep the boom within the link clearance of the cloud,
        and any piece of the executed spline the routing left sweeping."""
        return [t.sweep for t in self.transits if t.sweep is not None] + self.unrouted

    def pass_points(self, k: int) -> tuple[F64, F64, F64, F64, NDArray[np.bool_], list[str | None], F64]:
        """Pass k (0-based): positions, directions, surface points, joints (NaN rows where not
        reachable), reachable, reasons, times (s from the start of the plan)."""
        fwd = k % 2 == 0
        pick = slice(None) if fwd else slice(None, None, -1)
        q = np.where(self.reachable[:, None], self.joints.q, np.nan)
        duration = float(self.timing.times[-1])
        t = self.timing.times if fwd else duration - self.timing.times[::-1]
        reason = self.reason if fwd else self.reason[::-1]
        return (self.path.positions[pick], self.path.directions[pick], self.path.surface[pick],
                q[pick], self.reachable[pick], reason, t + k * duration)

    def pass_sprays(self, k: int) -> NDArray[np.bool_]:
        """Pass k: whether the spray is on from each point to the next (the last False); every
        other pass runs the segments backwards."""
        on = np.zeros(len(self.path), dtype=bool) if self.sprays is None else self.sprays
        if k % 2 == 0:
            return on.copy()
        return np.append(on[:-1][::-1], False)

    def pass_transits(self, k: int) -> list[Transit]:
        """Pass k's transits (not the approach) in its own point order: every other pass runs the
        path backwards, and its transits backwards with it."""
        inner = [t for t in self.transits if t.start >= 0]
        if k % 2 == 0:
            return inner
        last = len(self.path) - 1
        return [Transit(last - t.end, last - t.start, t.q[::-1], t.seconds[::-1], t.closest_m, t.sweep)
                for t in reversed(inner)]

    def arc_path(self, k: int, arc: int) -> tuple[F64, F64, F64]:
        """One arc of pass k as plain arrays: nozzle positions (M, 3), spray axes (M, 3) and times
        (M,) in s from the arc's first point (for a tracking experiment)."""
        pos, dirs, _, _, _, _, t = self.pass_points(k)
        ids = self.path.arc if k % 2 == 0 else self.path.arc[::-1]
        sel = np.flatnonzero(ids == arc)
        if sel.size == 0:
            raise PlanningError(f"pass {k} has no arc {arc} (arcs 0…{len(self.path.arcs) - 1})")
        return pos[sel], dirs[sel], t[sel] - t[sel[0]]


def required_grid(grid: SurfaceGrid, mask: Mask, cfg: SprayConfig, required: Required | None,
                  design_radius: Callable[[F64], F64] | None) -> F64:
    """Required thickness (mm) on every grid cell; NaN outside the target."""
    if required is not None:
        gs, ga = np.meshgrid(grid.stations, grid.angles, indexing="ij")
        mm = required.at(gs, ga)
        mm = np.where(mm > 0, mm, np.nan)
    else:
        mm = np.full(grid.radius.shape, cfg.target.thickness_mm)
        if cfg.target.fill_overbreak:
            if design_radius is None:
                raise PlanningError("target.fill_overbreak needs a design profile")
            over = grid.radius - design_radius(grid.angles)[None, :]
            mm = mm + 1000.0 * np.maximum(np.nan_to_num(over), 0.0)
    return np.where(mask, mm, np.nan)


def _keep_intervals(req_row: F64, angles: F64, width: int) -> F64:
    """Lining-angle intervals (J, 2) where a grid row needs spraying, widened by ``width`` cells."""
    need = maximum_filter(np.nan_to_num(req_row) > 0, size=2 * width + 1, mode="constant")
    edges = np.flatnonzero(np.diff(np.concatenate([[0], need.astype(np.int8), [0]])))
    starts, ends = edges[0::2], edges[1::2] - 1
    return np.column_stack([angles[starts], angles[ends]])


def nozzle_per_surface(path: SprayPath) -> F64:
    """At every point, the nozzle's path length per metre the spray spot moves on the surface
    (averaged over the two neighbouring segments)."""
    dn = np.linalg.norm(np.diff(path.positions, axis=0), axis=1)
    dsf = np.linalg.norm(np.diff(path.surface, axis=0), axis=1)
    seg = dn / np.maximum(dsf, 1e-6)
    seg = np.clip(seg, 0.2, 5.0)  # a link across an arc end turns on the spot
    node = np.concatenate([seg[:1], 0.5 * (seg[:-1] + seg[1:]), seg[-1:]])
    return node


@dataclass(frozen=True)
class Geometry:
    """The planner's geometric half: the region, the arc spacing, the footprint σ of the normals,
    the surface near the section, its grid, the target mask and required thickness (mm), and
    pass 1's spray path."""

    region: Region
    spacing: float
    sigma_n: float
    surface: TargetSurface
    grid: SurfaceGrid
    mask: Mask
    required_mm: F64
    path: SprayPath


def plan_geometry(surface: TargetSurface, cfg: SprayConfig, required: Required | None = None,
                  design_radius: Callable[[F64], F64] | None = None,
                  on_step: Hook | None = None) -> Geometry:
    """Target region, grid, the paper's spray points and the serpentine path (no joints yet)."""
    step = on_step or (lambda _name: None)
    t, pc, dep = cfg.target, cfg.path, cfg.deposition
    region = target_region(surface, t.start_ahead_m, t.length_m, t.min_height_m, t.face_clearance_m)
    spacing = arc_spacing(pc, dep)
    sigma_n = pc.normal_sigma_m or float(footprint_sigma(dep, pc.standoff_m))
    middles = arc_stations(region.start, region.end, spacing, pc.edge_margin_m)
    pad = spacing + 3.0 * sigma_n
    lo, hi = middles[0] - pad, middles[-1] + pad
    near = (surface.station >= lo) & (surface.station <= hi)
    if not near.any():
        raise PlanningError(f"no surface points between stations {lo:.2f} and {hi:.2f} m")
    local_surface = surface.select(near)
    # the rock to spray: steel arches are left out of its normals and stand-off (they stay
    # obstacles for the clearance check)
    rock = local_surface.rock()
    # the slicing and the rock's neighbour tree do not need the grid: they run beside it (their
    # k-d trees release the GIL), so "grid" is timed with the slicing running and "slicing" is
    # what is left of it once the grid is done
    with ThreadPoolExecutor(max_workers=1) as pool:
        sliced = pool.submit(spray_points, rock, middles, spacing)
        tree = pool.submit(LocalSurface, rock.points, pc.range_sigma_m, pc.range_neighbours)
        grid = build_grid(local_surface, (max(lo, float(local_surface.station.min())),
                                          min(hi, float(local_surface.station.max()))),
                          pc.grid_cell_m, pc.range_sigma_m, sigma_n, pc.protrusion_m, pc.bridge_m)
        mask = grid.mask(region)
        if not mask.any():
            raise PlanningError("no target region: the surface grid has no cell in the section")
        req = required_grid(grid, mask, cfg, required, design_radius)
        mask = mask & np.isfinite(req)
        if not mask.any():
            raise PlanningError("no target region: nothing in the section needs spraying")
        step("grid")
        spray = sliced.result()
        step("slicing")
        local = tree.result()

    keep: list[F64 | None] | None = None
    if required is not None:
        width = int(np.ceil(2.0 * sigma_n / pc.grid_cell_m))
        rows = np.clip(np.rint((middles - grid.stations[0]) / grid.ds).astype(np.int64), 0,
                       len(grid.stations) - 1)
        req_wide = maximum_filter(np.nan_to_num(req), size=(2 * width + 1, 1), mode="constant")
        keep = [_keep_intervals(req_wide[r], grid.angles, width) for r in rows]
    path = plan_path(spray, middles, grid, local, pc, spacing, keep)
    if len(path) < 2:
        raise PlanningError("no spray path: the section has too few surface points on the "
                            "cutting planes")
    step("path")
    return Geometry(region, spacing, sigma_n, local_surface, grid, mask, req, path)


def plan_schedule(geo: Geometry, cfg: SprayConfig, deficits_only: bool, cos_inc: F64 | float = 1.0) -> Schedule:
    """Passes and the speed asked at every path point for the required thickness under its
    footprint (its largest value within 2σ: the nozzle lays what the thickest need there asks).
    ``cos_inc``: the cosine of each point's spray axis to the normal of ``geo``'s path (a
    re-aimed point's rebound is more)."""
    pc, dep, grid, path = cfg.path, cfg.deposition, geo.grid, geo.path
    s_pt, th_pt, _ = grid.frame.coords(path.surface)
    footprint = int(np.ceil(2.0 * geo.sigma_n / pc.grid_cell_m))
    req_fp = maximum_filter(np.nan_to_num(geo.required_mm), size=2 * footprint + 1, mode="constant")
    req_pt = Required(grid.stations, grid.angles, req_fp).at(s_pt, lining_angle(th_pt))
    fallback = 0.0 if deficits_only else float(np.nanmedian(geo.required_mm))
    req_pt = np.where(np.isfinite(req_pt) & (req_pt > 0), req_pt, fallback)
    keep_share = retained(dep, -path.directions, cos_inc)
    return schedule(dep, geo.spacing, np.maximum(req_pt, 1e-3), keep_share,
                    cfg.timing.nozzle_speed_m_s)


def _asked(geo: Geometry, sched: Schedule, cfg: SprayConfig) -> F64:
    """The nozzle speed asked at every point: the schedule's, for the spot on the surface when
    the timing is along the surface (no faster than the configured nozzle speed)."""
    if cfg.timing.speed_along == "surface":
        return np.minimum(sched.speed * nozzle_per_surface(geo.path), cfg.timing.nozzle_speed_m_s)
    return sched.speed


def lay_layer(geo: Geometry, sched: Schedule, q: F64, reachable: NDArray[np.bool_], chain: Chain,
              cfg: SprayConfig, on_step: Hook | None = None, transits: Sequence[Transit] = (),
              timing: Timing | None = None) -> tuple[Timing, F64, LayerStats, NDArray[np.bool_]]:
    """Time the pass (joint rows q, NaN where not reachable; ``transits`` stop the nozzle and
    take their legs' time, spray off; ``timing``: that timing if already made) and predict the
    layer of all passes on the target: (timing, thickness (S, A) mm NaN outside the target,
    statistics, and where the spray is on: the segment from each point to the next, (N,))."""
    step = on_step or (lambda _name: None)
    path, dep, grid, mask = geo.path, cfg.deposition, geo.grid, geo.mask
    asked = _asked(geo, sched, cfg)
    if timing is None:
        timing = time_path(path.positions, np.where(reachable[:, None], q, np.nan), asked,
                           chain.max_speed, chain.max_accel, cfg.timing, transits)
    step("timing")
    ds = np.linalg.norm(np.diff(path.positions, axis=0), axis=1)
    slow = timing.dt > cfg.timing.reconfigure_slowdown * ds / np.maximum(asked[:-1], 1e-9)
    off = np.zeros(len(path), dtype=bool)  # segments (by their first point) a transit spans
    for t in transits:
        if t.start >= 0:
            off[t.start:t.end] = True
    sprays = (path.spraying & reachable & np.append(reachable[1:], False) & ~np.append(slow, False)
              & ~off)
    samples = sample_path(path.positions, path.directions, timing.dt, sprays, dep)
    # the map on every stride-th cell of the grid (each standing for stride² cells)
    stride = max(1, round(dep.map_cell_m / cfg.path.grid_cell_m))
    ii, jj = np.meshgrid(np.arange(mask.shape[0]), np.arange(mask.shape[1]), indexing="ij")
    on_map = mask & (ii % stride == 0) & (jj % stride == 0)
    cells, normals_c, area = grid.cells(on_map)
    one_pass = deposit(samples, cells, normals_c, dep, cfg.path.standoff_m)
    coarse = np.full(mask.shape, np.nan)
    coarse[on_map] = one_pass * 1000.0 * sched.passes
    predicted = np.where(mask, coarse[ii // stride * stride, jj // stride * stride], np.nan)
    stats = layer_stats(coarse[on_map], geo.required_mm[on_map], area * stride ** 2,
                        cfg.target.tolerance_mm, dep.covered_fraction, geo.region.length)
    step("deposition")
    return timing, predicted, stats, sprays


def warm_planner(solver: IKSolver, dep: DepositionConfig) -> None:
    """Load the planner's compiled kernels now (the IK's, see IKSolver.warm, the geometry's and
    the deposition's): their first use in a process loads them from numba's cache or, after an
    install, compiles them (seconds), which a plan should not pay."""
    solver.warm()
    kernels().warm()  # the grid's and the stand-off probe's
    warm_kernels()  # the obstacles' look-up
    one = Samples(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.ones(1))
    deposit(one, np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, -1.0]]), dep, 1.0)


def _obstacles(surface: TargetSurface, cfg: TrajectoryConfig, chain: Chain) -> Obstacles:
    obstacles = Obstacles.of_surface(surface, cfg)
    obstacles.goal(chain)
    return obstacles


def _routed(geo: Geometry, sched: Schedule, cfg: SprayConfig, chain: Chain, obstacles: Obstacles, q: F64,
            reachable: NDArray[np.bool_], reason: list[str | None], seed: F64 | None
            ) -> tuple[list[Transit], NDArray[np.bool_], list[str | None], list[SweepingMove], Timing | None]:
    """The pass's transits routed round the cloud (:func:`route_transits`), then the executed
    spline between them looked at (:func:`sweeping_pieces`, on the pass's timing): a piece that
    would sweep becomes a transit too, and the pass is routed and timed again, up to
    ``_PIECE_ROUNDS`` times. Also returned: the pieces that still sweep after the last (none
    where the rounds settled), for the report, and the timing of the transits returned."""
    tc = cfg.trajectory
    detours = Detours(chain, obstacles)
    also: set[tuple[int, int]] = set()
    seen: dict[bytes, F64] = {}  # the spline pieces looked at, by shape (see sweeping_pieces)
    for _ in range(_PIECE_ROUNDS + 1):
        transits, ok, why = route_transits(detours, q, reachable, reason, tc.max_joint_step,
                                           cfg.timing.limit_fraction, seed, also)
        qq = np.where(ok[:, None], q, np.nan)
        if ok.sum() < 2:
            return transits, ok, why, [], None
        timing = time_path(geo.path.positions, qq, _asked(geo, sched, cfg), chain.max_speed,
                           chain.max_accel, cfg.timing, transits)
        traj, where = pass_trajectory(geo.path.positions, timing.times, qq, [t for t in transits if t.start >= 0])
        left = sweeping_pieces(obstacles, chain, traj, where, ok, transits, seen)
        run = np.flatnonzero(ok)
        # a piece at a hole belongs to the move between the reachable points either side of it
        new = {(int(run[np.searchsorted(run, m.start, side="right") - 1]), int(run[np.searchsorted(run, m.end)]))
               for m in left} - also
        if not new:
            break
        also |= new
    return transits, ok, why, left, timing


def plan_spray(surface: TargetSurface, solver: IKSolver, cfg: SprayConfig,
               seed: F64 | None = None, required: Required | None = None,
               design_radius: Callable[[F64], F64] | None = None,
               on_step: Hook | None = None) -> Plan:
    """Plan the spraying of ``surface`` (see the module docstring). ``required``: thickness to
    add per cell (re-planning deficits) instead of the configured layer; ``design_radius(angles)``
    for ``fill_overbreak``; ``seed``: the boom's joints now (the first point starts near them)."""
    step = on_step or (lambda _name: None)
    with ThreadPoolExecutor(max_workers=1) as pool:
        # the obstacles and the IK's clearance goal on them (thinning, occupancy grid, search cells:
        # mostly outside the interpreter) are built on a worker thread while the geometry is
        # planned
        building = (pool.submit(_obstacles, surface, cfg.trajectory, solver.chain)
                    if cfg.trajectory.clearance else None)
        geo = plan_geometry(surface, cfg, required, design_radius, step)
        sched = plan_schedule(geo, cfg, required is not None)
        step("schedule")
        obstacles = None if building is None else building.result()
        step("obstacles")  # the wait for them, if the geometry was done first
    joints = solve_joints(solver, geo.path, geo.grid.frame, cfg.trajectory, seed, obstacles)
    step("ik")
    reachable = joints.reachable.copy()
    reason = np.array(joints.reason, dtype=object)
    if obstacles is not None and reachable.any():
        clear, why = obstacles.check(solver.chain, joints.q[reachable])
        idx = np.flatnonzero(reachable)
        reason[idx[~clear]] = np.array(why, dtype=object)[~clear]
        reachable[idx[~clear]] = False
    step("clearance")
    unrouted: list[SweepingMove] = []
    timed: Timing | None = None
    tilt = np.zeros(len(geo.path))
    if obstacles is not None:
        aimed = reaim(solver, obstacles, geo.path, joints.q, reachable, list(reason), cfg.trajectory,
                      cfg.path.standoff_m)
        if (aimed.tilt_deg > 0).any():
            # the nozzle slower where it is tilted, for the rebound the tilt adds
            sched = plan_schedule(geo, cfg, required is not None, np.cos(np.radians(aimed.tilt_deg)))
        geo = replace(geo, path=aimed.path)
        joints = replace(joints, q=aimed.q)
        reachable, reason, tilt = aimed.reachable, np.array(aimed.reason, dtype=object), aimed.tilt_deg
    step("aim")
    joints = replace(joints, q=one_branch(solver, obstacles, geo.path.arc, geo.path.positions,
                                          geo.path.directions, joints.q, reachable,
                                          cfg.trajectory.max_joint_step, _asked(geo, sched, cfg),
                                          solver.chain.max_speed * cfg.timing.limit_fraction).q)
    step("branches")
    if obstacles is None:
        transits = plan_transits(None, solver.chain, joints.q, reachable, cfg.trajectory.max_joint_step,
                                 cfg.timing.limit_fraction, seed)
    else:
        transits, reachable, why, unrouted, timed = _routed(geo, sched, cfg, solver.chain, obstacles,
                                                            joints.q, reachable, list(reason), seed)
        reason = np.array(why, dtype=object)
    step("routing")
    timing, predicted, stats, sprays = lay_layer(geo, sched, joints.q, reachable, solver.chain, cfg, step,
                                                 transits, timed)
    return Plan(geo.region, sched, geo.path, joints, reachable, list(reason), timing, geo.grid,
                geo.mask, geo.required_mm, predicted, stats, cfg.path.standoff_m, transits, obstacles,
                sprays, unrouted, tilt)

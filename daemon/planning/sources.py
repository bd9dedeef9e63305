"""Where a :class:`~daemon.planning.surface.TargetSurface` comes from: perception's pipeline result
(:func:`surface_from_scan`, the planner's input in the field) or a simulated world's ground truth
(:func:`surface_from_truth`: the true rock sampled on a grid, for tests and benchmarks).

The truth is read through a small protocol (``centreline``, ``design``, ``rock_radius``,
``face_station``) so that this core does not import the simulator.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from daemon.kinematics.geometry import unit
from daemon.perception.pipeline import PART_FACE, PART_FLOOR, PART_LINING, ScanResult
from daemon.planning.surface import F64, PlanningError, TargetSurface


class _Centreline(Protocol):
    def point(self, s: ArrayLike) -> F64: ...

    def frame(self, s: ArrayLike) -> tuple[F64, F64, F64]: ...

    def station_of(self, p: ArrayLike) -> F64: ...


class TruthFrame:
    """A simulated world's true centreline seen as a :class:`~daemon.planning.surface.TunnelFrame`:
    stations are the foot of the perpendicular (the section plane ⟂ the tangent)."""

    def __init__(self, centreline: _Centreline):
        self.line = centreline

    def coords(self, points: ArrayLike) -> tuple[F64, F64, F64]:
        p = np.atleast_2d(np.asarray(points, dtype=float))
        s = self.line.station_of(p)
        for _ in range(3):  # station_of is the nearest point in plan; step to the perpendicular
            t, _, _ = self.line.frame(s)
            s = s + np.sum((p - self.line.point(s)) * t, axis=-1)
        _, lat, up = self.line.frame(s)
        d = p - self.line.point(s)
        lv, uv = np.sum(d * lat, axis=-1), np.sum(d * up, axis=-1)
        return s, np.arctan2(uv, lv), np.hypot(lv, uv)

    def point(self, station: ArrayLike, angle: ArrayLike = 0.0, radius: ArrayLike = 0.0) -> F64:
        st, th, r = np.broadcast_arrays(np.asarray(station, float), np.asarray(angle, float),
                                        np.asarray(radius, float))
        _, lat, up = self.line.frame(st)
        return (self.line.point(st) + (r * np.cos(th))[..., None] * lat
                + (r * np.sin(th))[..., None] * up)

    def frame(self, station: ArrayLike) -> tuple[F64, F64, F64]:
        return self.line.frame(np.asarray(station, dtype=float))


class _Truth(Protocol):
    @property
    def centreline(self) -> Any: ...

    @property
    def design(self) -> Any: ...

    @property
    def face_station(self) -> float: ...

    def rock_radius(self, s: ArrayLike, theta: ArrayLike) -> F64: ...


def surface_from_truth(truth: _Truth, stations: tuple[float, float], spacing_m: float = 0.03,
                       noise_m: float = 0.0, seed: int = 0) -> TargetSurface:
    """The true rock between ``stations``, sampled every ``spacing_m`` (jittered by a fraction of
    a cell so that no grid aligns with the planner's), with radial noise ``noise_m``, and its true
    inward normals. Points below the floor are left out."""
    rng = np.random.default_rng(seed)
    frame = TruthFrame(truth.centreline)
    lo, hi = truth.design.floor_angles()
    r_mean = float(np.mean(truth.design.shape_radius(np.linspace(lo, hi + 2 * np.pi, 64))))
    s_grid = np.arange(stations[0], stations[1] + spacing_m / 2, spacing_m)
    a_grid = np.arange(lo - 0.02, hi + 2 * np.pi + 0.02, spacing_m / r_mean)
    s, a = (g.reshape(-1) for g in np.meshgrid(s_grid, a_grid, indexing="ij"))
    s = s + rng.uniform(-0.3, 0.3, s.size) * spacing_m
    a = a + rng.uniform(-0.3, 0.3, a.size) * spacing_m / r_mean
    r = truth.rock_radius(s, a)
    h_s, h_a = 0.01, 0.01 / r_mean
    d_s = frame.point(s + h_s, a, truth.rock_radius(s + h_s, a)) - frame.point(
        s - h_s, a, truth.rock_radius(s - h_s, a))
    d_a = frame.point(s, a + h_a, truth.rock_radius(s, a + h_a)) - frame.point(
        s, a - h_a, truth.rock_radius(s, a - h_a))
    normals = unit(np.cross(d_s, d_a))
    pts = frame.point(s, a, r)
    normals = np.where((np.sum(normals * (frame.point(s) - pts), axis=1) < 0)[:, None],
                       -normals, normals)
    pts = pts + rng.normal(0.0, noise_m, s.size)[:, None] * unit(pts - frame.point(s)) \
        if noise_m > 0 else pts
    keep = r * np.sin(a) + truth.design.floor_depth >= 0.0
    if not keep.any():
        raise PlanningError("the true surface has no points above the floor in these stations")
    boom = float(frame.coords(np.zeros((1, 3)))[0][0])
    return TargetSurface(pts[keep], frame, float(truth.design.floor_depth), boom,
                         float(truth.face_station), normals[keep])


def surface_from_scan(result: ScanResult) -> TargetSurface:
    """The lining of perception's result (walls, crown, arches and mesh; floor and face left out)
    with its inward normals, the points on found steel arches, perception's solid objects as
    obstacles for the clearance check with the scans' sensor positions, the floor and the face
    as bounds the boom keeps clear of, and the centreline. The floor depth
    is the floor points' median height below the centreline (the design's floor depth if no floor
    was found); the face station is where the face points start (none if the face was not
    seen)."""
    lining = result.part == PART_LINING
    if not lining.any():
        raise PlanningError("the scan has no lining points (walls and crown) to spray")
    up = result.radius * np.sin(result.angle)
    floor = result.part == PART_FLOOR
    depth = float(-np.median(up[floor])) if floor.any() else float(result.design.floor_depth)
    face = result.part == PART_FACE
    face_station = float(np.percentile(result.station[face], 5.0)) if face.any() else None
    boom = float(result.centreline.coords(np.zeros((1, 3)))[0][0])
    steel = None if result.steel is None else np.asarray(result.steel[lining], dtype=bool)
    # into the tunnel: up from the floor, back from the face
    up_n = result.floor_normal if result.floor_normal is not None else np.array([0.0, 0.0, 1.0])
    back = -np.asarray(result.axis_direction, dtype=float)
    bounds = None
    if (floor | face).any():
        bounds = (np.vstack([result.points[floor], result.points[face]]),
                  np.vstack([np.tile(up_n, (int(floor.sum()), 1)), np.tile(back, (int(face.sum()), 1))]))
    return TargetSurface(result.points[lining], result.centreline, depth, boom, face_station,
                         np.asarray(result.normals[lining], dtype=np.float64), steel,
                         result.obstacles, result.sensors, bounds)

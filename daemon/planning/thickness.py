"""Measured thickness: a scan before and a scan after spraying, differenced along the normals of
the surface before, as a map over the target with the buyers' statistics, and the deficits that
a new plan should cover.

Each cell of the before-surface grid (see :class:`~daemon.planning.surface.SurfaceGrid`) looks
along its inward normal for both surfaces, each the Gaussian-weighted mean offset along the normal
of the nearest scan points (σ ``lateral_m`` across the normal line); the thickness is the
distance between them, so the estimator's own bias cancels (the same scan twice gives 0). A cell with no
after-scan point within ``lateral_m`` of its normal line, or a change beyond ``max_thickness_m``
(an object, a person, missing data), has no measurement. Statistics are area-weighted over the
cells measured; the map's "covered" share counts unmeasured cells as not covered.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from daemon.planning.deposition import footprint_sigma
from daemon.planning.plan import LayerStats, Required, layer_stats
from daemon.planning.settings import SprayConfig
from daemon.planning.surface import (
    F64,
    LocalSurface,
    Mask,
    PlanningError,
    Region,
    SurfaceGrid,
    TargetSurface,
    build_grid,
    check_cloud,
    target_region,
)


@dataclass(frozen=True)
class ThicknessMap:
    """Thickness (mm) on the before-surface grid (NaN where not measured or not in the target),
    the target mask, the statistics and the share of the target area measured."""

    region: Region
    grid: SurfaceGrid
    mask: Mask
    thickness_mm: F64
    target_mm: float
    stats: LayerStats
    measured: float

    def deficits(self, min_deficit_mm: float) -> Required:
        """What is missing (mm) where the layer is thinner than the target by more than
        ``min_deficit_mm``; unmeasured target cells count as fully missing."""
        t = np.where(self.mask & ~np.isfinite(self.thickness_mm), 0.0, self.thickness_mm)
        short = self.target_mm - t
        mm = np.where(self.mask & (short > min_deficit_mm), short, np.nan)
        return Required(self.grid.stations, self.grid.angles, mm)

    def to_json(self) -> dict[str, Any]:
        def num(x: float, nd: int = 4) -> float | None:
            return round(float(x), nd) if np.isfinite(x) else None
        grid = [[num(v, 1) for v in row] for row in self.thickness_mm]
        st = self.stats
        return {"region": {"start_station_m": num(self.region.start),
                           "end_station_m": num(self.region.end),
                           "min_height_m": num(self.region.min_height)},
                "target_mm": self.target_mm,
                "stats": {"mean_mm": num(st.mean_mm, 2), "cv": num(st.cv),
                          "within_tolerance": num(st.within_tolerance),
                          "covered": num(st.covered), "measured": num(self.measured),
                          "area_m2": num(st.area_m2, 3), "m3_per_m": num(st.m3_per_m)},
                "map": {"stations_m": [num(v) for v in self.grid.stations],
                        "angles_deg": [num(np.degrees(v), 3) for v in self.grid.angles],
                        "thickness_mm": grid}}


def required_from_json(obj: Any, min_deficit_mm: float) -> Required:
    """The deficits of a map written by :meth:`ThicknessMap.to_json`; PlanningError if it is not
    one."""
    try:
        m = obj["map"]
        target = float(obj["target_mm"])
        stations = np.asarray(m["stations_m"], dtype=float)
        angles = np.radians(np.asarray(m["angles_deg"], dtype=float))
        t = np.asarray([[np.nan if v is None else v for v in row] for row in m["thickness_mm"]],
                       dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanningError(f"not a thickness map ({exc})") from None
    if t.shape != (len(stations), len(angles)) or len(stations) < 2 or len(angles) < 2:
        raise PlanningError(f"thickness map: {t.shape} values for {len(stations)} stations × "
                            f"{len(angles)} angles")
    short = target - t
    mm = np.where(np.isfinite(t) & (short > min_deficit_mm), short, np.nan)
    return Required(stations, angles, mm)


def measure_thickness(before: TargetSurface, after_points: F64, cfg: SprayConfig) -> ThicknessMap:
    """The layer between ``before`` (the target surface before spraying) and the after-scan's
    points (base frame, same boom pose), over the configured target region."""
    after = check_cloud(after_points, "after scan")
    t, pc, ms = cfg.target, cfg.path, cfg.measure
    region = target_region(before, t.start_ahead_m, t.length_m, t.min_height_m, t.face_clearance_m)
    sigma_n = pc.normal_sigma_m or float(footprint_sigma(cfg.deposition, pc.standoff_m))
    grid = build_grid(before, (region.start, region.end), pc.grid_cell_m, pc.range_sigma_m,
                      sigma_n, pc.protrusion_m, pc.bridge_m)
    mask = grid.mask(region)
    if not mask.any():
        raise PlanningError("no target region: the before scan has no cell in the section")
    cells, normals, area = grid.cells(mask)
    # both surfaces by the same estimator along the same lines, so that its bias cancels
    base, lat0 = LocalSurface(before.points, ms.lateral_m, ms.neighbours).probe(cells, normals)
    hit, lateral = LocalSurface(after, ms.lateral_m, ms.neighbours).probe(base, normals)
    depth = np.einsum("ij,ij->i", hit - base, normals)
    ok = (lat0 <= ms.lateral_m) & (lateral <= ms.lateral_m) & (np.abs(depth) <= ms.max_thickness_m)
    values = np.where(ok, depth * 1000.0, np.nan)
    thickness = np.full(mask.shape, np.nan)
    thickness[mask] = values
    stats = layer_stats(values, np.full(len(values), t.thickness_mm), area, t.tolerance_mm,
                        cfg.deposition.covered_fraction, region.length)
    measured = float(area[ok].sum() / area.sum())
    return ThicknessMap(region, grid, mask, thickness, t.thickness_mm, stats, measured)

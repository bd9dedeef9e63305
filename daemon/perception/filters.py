"""Cleaning the cloud in tunnel coordinates (station s, lateral l, up u about the centreline):
the floor plane, connected components on a voxel grid, the footprint of removed objects on the
floor, and the working face.

Why this order (brief §3): people and vehicles stand on the floor, so the floor joins them to the
lining and "keep the largest cluster" keeps 28–37 % of them; with the floor set aside first they
are separate components. Components are found on an occupancy grid with ``scipy.ndimage.label``
(0.1 s for millions of cells) rather than DBSCAN on a million points (tens of seconds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Mask = NDArray[np.bool_]

_MAX_CELLS = 60_000_000


class FilterError(ValueError):
    """The cloud cannot be cleaned (e.g. it spans too large a grid)."""


@dataclass(frozen=True)
class FloorPlane:
    """u = c0 + c1·l + c2·s in tunnel coordinates."""

    coef: F64

    def height(self, slu: F64) -> F64:
        """Height of points (N, 3) as (s, l, u) above the plane."""
        return slu[:, 2] - (self.coef[0] + self.coef[1] * slu[:, 1] + self.coef[2] * slu[:, 0])


def fit_floor(slu: F64, weights: F64, scale: float = 0.05, iterations: int = 6
              ) -> FloorPlane | None:
    """Robust plane through candidate floor patches (s, l, u); None with fewer than 10."""
    if len(slu) < 10:
        return None
    A = np.column_stack([np.ones(len(slu)), slu[:, 1], slu[:, 0]])
    w = np.asarray(weights, dtype=float)
    coef = np.zeros(3)
    for k in range(iterations):
        sw = np.sqrt(w if k == 0 else w / (1.0 + ((slu[:, 2] - A @ coef) / scale) ** 2))
        coef = np.linalg.lstsq(A * sw[:, None], slu[:, 2] * sw, rcond=None)[0]
    return FloorPlane(coef)


def grid_cells(slu: F64, size: float) -> tuple[I64, tuple[int, int, int]]:
    """Integer cells (N, 3) of points on a grid and its shape."""
    cells = np.floor(slu / size).astype(np.int64)
    cells -= cells.min(axis=0)
    shape = tuple(int(v) for v in cells.max(axis=0) + 1)
    if np.prod(np.array(shape, dtype=float)) > _MAX_CELLS:
        raise FilterError(f"the cloud spans {shape} cells of {size} m: crop it (max_range_m) or "
                          "use a coarser objects.grid_m")
    return cells, shape  # type: ignore[return-value]


def components(slu: F64, size: float) -> tuple[I64, I64]:
    """Connected components (26-neighbourhood) of the occupied cells of a grid: the component of
    every point and the number of points in each component."""
    cells, shape = grid_cells(slu, size)
    occ = np.zeros(shape, dtype=np.uint8)
    occ[cells[:, 0], cells[:, 1], cells[:, 2]] = 1
    lab, n = ndimage.label(occ, structure=np.ones((3, 3, 3), dtype=np.uint8))
    comp = lab[cells[:, 0], cells[:, 1], cells[:, 2]].astype(np.int64) - 1
    return comp, np.bincount(comp, minlength=n)


def footprint(objects_sl: F64, floor_sl: F64, size: float) -> Mask:
    """Floor points (s, l) within one cell of the ground footprint of removed objects."""
    if len(objects_sl) == 0 or len(floor_sl) == 0:
        return np.zeros(len(floor_sl), dtype=bool)
    lo = np.minimum(objects_sl.min(axis=0), floor_sl.min(axis=0))
    oc = np.floor((objects_sl - lo) / size).astype(np.int64)
    fc = np.floor((floor_sl - lo) / size).astype(np.int64)
    shape = np.maximum(oc.max(axis=0), fc.max(axis=0)) + 1
    if np.prod(shape.astype(float)) > _MAX_CELLS:
        raise FilterError("floor footprint grid too large")
    occ = np.zeros(tuple(shape), dtype=bool)
    occ[oc[:, 0], oc[:, 1]] = True
    occ = ndimage.binary_dilation(occ, structure=np.ones((3, 3), dtype=bool))
    return occ[fc[:, 0], fc[:, 1]]


def face_station(lining_station: F64, face_station: F64, min_patches: int, band: float
                 ) -> float | None:
    """Where the working face begins: the last station of the lining (99.5 % quantile of its
    patches) less ``band``, if at least ``min_patches`` patches there face along the axis and lie
    inside the section; else None (no face in the scan)."""
    if len(lining_station) == 0:
        return None
    start = float(np.quantile(lining_station, 0.995)) - band
    if int(np.count_nonzero(face_station >= start)) < min_patches:
        return None
    return start


def angular_spacing(directions: F64) -> float:
    """The scan's mean angular spacing (rad) from the directions (N, 3) of its points from the
    sensor: the solid angle they cover (occupied cells of an equal-area sphere grid) over N."""
    n = len(directions)
    if n == 0:
        return float("inf")
    norm = np.linalg.norm(directions, axis=1)
    z = np.clip(directions[:, 2] / np.maximum(norm, 1e-12), -1.0, 1.0)
    az = np.arctan2(directions[:, 1], directions[:, 0])
    nz, naz = 100, 360
    cell = (np.minimum(((z + 1.0) * (nz / 2.0)).astype(np.int64), nz - 1) * naz
            + np.minimum(((az + np.pi) * (naz / (2 * np.pi))).astype(np.int64), naz - 1))
    occupied = np.count_nonzero(np.bincount(cell, minlength=nz * naz))
    return float(np.sqrt(occupied * (4 * np.pi / (nz * naz)) / n))


def ray_cells(directions: F64, spacing: float, cell_spacings: float) -> tuple[I64, int]:
    """The angular cell of each direction (N, 3) from a sensor, cells ``cell_spacings`` × the
    scan's angular ``spacing`` wide and of about equal solid angle (rows of elevation, each cut
    into fewer azimuth cells towards the poles: equal-angle cells there hold too few rays), and
    the number of cells."""
    norm = np.maximum(np.linalg.norm(directions, axis=1), 1e-12)
    el = np.arcsin(np.clip(directions[:, 2] / norm, -1.0, 1.0))
    az = np.arctan2(directions[:, 1], directions[:, 0])
    step = max(cell_spacings * spacing, 1e-6)
    n_rows = int(np.ceil(np.pi / step))
    row = np.minimum(((el + np.pi / 2) / step).astype(np.int64), n_rows - 1)
    centre = -np.pi / 2 + (np.arange(n_rows) + 0.5) * step
    per_row = np.maximum(1, np.ceil(2 * np.pi * np.cos(centre) / step)).astype(np.int64)
    first = np.concatenate([[0], np.cumsum(per_row)[:-1]])
    col = np.minimum(((az + np.pi) / (2 * np.pi) * per_row[row]).astype(np.int64), per_row[row] - 1)
    return first[row] + col, int(first[-1] + per_row[-1])


def seen_through(points: F64, sensor: F64, returns: F64, spacing: float, cell_spacings: float,
                 beyond_m: float) -> NDArray[np.bool_]:
    """Points (K, 3) that a scan from ``sensor`` saw through: nine in ten of that scan's returns
    (N, 3, at least 3) in a point's angular cell lie more than ``beyond_m`` farther than the
    point, so its rays passed where the point is (free space: dust another scan caught, not a
    solid object; at an object's silhouette some of the cell's rays stop at it, so its edge
    stays)."""
    cell_r, n_cells = ray_cells(returns - sensor, spacing, cell_spacings)
    rng_r = np.linalg.norm(returns - sensor, axis=1)
    cell_p, _ = ray_cells(points - sensor, spacing, cell_spacings)
    rng_p = np.linalg.norm(points - sensor, axis=1)
    # returns sorted by (cell, range): the count beyond a range in a cell by one search
    reach = float(max(rng_r.max(initial=0.0), rng_p.max(initial=0.0))) + beyond_m + 1.0
    keys = np.sort(cell_r * reach + rng_r)
    in_cell = np.bincount(cell_r, minlength=n_cells)[cell_p]
    end = np.searchsorted(keys, (cell_p + 1) * reach)
    beyond = end - np.searchsorted(keys, cell_p * reach + rng_p + beyond_m)
    return (in_cell >= 3) & (beyond >= 0.9 * in_cell)

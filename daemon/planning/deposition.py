"""The deposition model: from a timed nozzle path to a thickness map on the surface.

The concrete flux is Gaussian about the spray axis: a nozzle at p spraying along d delivers, to a
surface point x with inward normal n, the areal volume

    dV/dA = Q·dt · exp(−ρ²/2σ²) / (2πσ²·(1 − e^(−c²/2))) · cos β · (1 − R)

where h = (x − p)·d is the distance along the axis, ρ the distance from it, σ = σ₀ + h·tan α the
footprint growing with stand-off, c the cut-off in σ (the truncated Gaussian keeps all the
concrete), β the angle between the surface normal and the axis (a tilted surface catches the jet
on a larger area), i the incidence angle between the ray p→x and the normal, and R the rebound:
``rebound_wall`` on a vertical wall, rising to ``rebound_overhead`` where the surface faces
straight down (weighted by the downward component of the normal), plus
``rebound_incidence``·(1 − cos i) off the normal (ACI 506 ranges in config). What rebounds is lost.

Arc spacing, passes and nozzle speed follow from the same model: the jet diameter is the
footprint's full width at half maximum; 'uniform' spacing keeps the ripple between neighbouring
arcs (first Fourier harmonic of a row of Gaussians) below ``max_ripple_cv``; a pass of parallel
arcs at spacing w and speed v lays Q·(1 − R)/(v·w) on average.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.geometry import unit
from daemon.planning.settings import DepositionConfig, PathConfig
from daemon.planning.surface import F64, PlanningError

_FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))
_PARALLEL_CELLS = 2000  # fewer cells than this per thread are laid on one


def flow_m3_s(cfg: DepositionConfig) -> float:
    return cfg.flow_m3_h / 3600.0


def footprint_sigma(cfg: DepositionConfig, standoff: F64 | float) -> F64:
    """σ (m) of the flux on a plane ⟂ the axis at distance ``standoff``."""
    return sigma_at(cfg.exit_sigma_m, _tan_spread(cfg), standoff)


def _tan_spread(cfg: DepositionConfig) -> float:
    return float(np.tan(np.radians(cfg.spread_half_angle_deg)))


def sigma_at(exit_sigma_m: float, tan_spread: float, standoff: F64 | float) -> F64:
    """footprint_sigma's formula on plain numbers (arrays or scalars; the compiled deposition
    kernel runs this same function)."""
    return exit_sigma_m + np.maximum(standoff, 0.0) * tan_spread


def jet_diameter(cfg: DepositionConfig, standoff: float) -> float:
    """The jet's diameter at the surface: full width at half maximum of the footprint."""
    return float(_FWHM * footprint_sigma(cfg, standoff))


def ripple_cv(sigma: float, spacing: float) -> float:
    """Coefficient of variation across a row of equal Gaussian stripes ``spacing`` apart (first
    harmonic of the Poisson sum; the higher ones are smaller by orders of magnitude)."""
    return float(np.sqrt(2.0) * np.exp(-2.0 * (np.pi * sigma / spacing) ** 2))


def arc_spacing(path: PathConfig, dep: DepositionConfig) -> float:
    """The distance between cutting planes: the jet diameter (the paper), that or less for a
    ripple below ``max_ripple_cv`` ('uniform'), or the configured number."""
    jet = jet_diameter(dep, path.standoff_m)
    if path.spacing_m == "jet":
        return jet
    if path.spacing_m == "uniform":
        sigma = float(footprint_sigma(dep, path.standoff_m))
        # invert ripple_cv: spacing = πσ·√(2 / ln(√2 / cv))
        uniform = np.pi * sigma * np.sqrt(2.0 / np.log(np.sqrt(2.0) / dep.max_ripple_cv))
        return float(min(jet, uniform))
    return float(path.spacing_m)


def retained(cfg: DepositionConfig, normals: F64, cos_inc: F64 | float = 1.0) -> F64:
    """Share of the concrete that stays (1 − rebound) on surfaces with inward normals (…, 3)."""
    return kept_share(cfg.rebound_wall, cfg.rebound_overhead, cfg.rebound_incidence, cfg.rebound_max,
                      -normals[..., 2], np.asarray(cos_inc))


def kept_share(wall: float, overhead: float, incidence: float, most: float, down: F64 | float,
               cos_inc: F64 | float) -> F64:
    """retained's formula on plain numbers: ``down`` the downward component of the inward normal
    (the compiled deposition kernel runs this same function)."""
    over = np.minimum(np.maximum(down, 0.0), 1.0)
    r = wall + (overhead - wall) * over + incidence * (1.0 - cos_inc)
    return 1.0 - np.minimum(np.maximum(r, 0.0), most)


@dataclass(frozen=True)
class Schedule:
    """How the layer is built: arc spacing (m), passes, and the nozzle speed (m/s) asked at every
    path point (slower where more rebounds if compensating)."""

    spacing: float
    passes: int
    speed: F64
    layer_per_pass_mm: float


def schedule(dep: DepositionConfig, spacing: float, required_mm: F64, keep: F64,
             max_speed: float) -> Schedule:
    """Passes and speeds so that passes × Q·keep/(v·spacing) = required at every path point
    (``keep`` = retained share there; without compensation its mean is used everywhere); at
    least as many passes as the layer limit per pass needs; speeds capped at ``max_speed``."""
    req = np.asarray(required_mm, dtype=float) / 1000.0
    k = keep if dep.compensate_rebound else np.full_like(keep, float(np.mean(keep)))
    passes = max(1, int(np.ceil(float(np.max(req)) * 1000.0 / dep.max_layer_per_pass_mm - 1e-9)))
    speed = flow_m3_s(dep) * k * passes / (spacing * np.maximum(req, 1e-6))
    return Schedule(spacing, passes, np.minimum(speed, max_speed),
                    float(np.max(req)) * 1000.0 / passes)


@dataclass(frozen=True)
class Samples:
    """The sprayed path, finely sampled: nozzle positions, axes and the volume sprayed at each."""

    positions: F64
    directions: F64
    volume: F64


def sample_path(positions: F64, directions: F64, dt: F64, spraying: NDArray[np.bool_],
                cfg: DepositionConfig) -> Samples:
    """Split every spraying segment i (point i to i + 1, taking dt[i] s) into pieces no longer
    than ``step_m``, each carrying its share of the flow."""
    seg = np.flatnonzero(spraying[:-1])
    if seg.size == 0:
        return Samples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    a, b = positions[seg], positions[seg + 1]
    length = np.linalg.norm(b - a, axis=1)
    m = np.maximum(1, np.ceil(length / cfg.step_m).astype(np.int64))
    which = np.repeat(np.arange(seg.size), m)
    first = np.concatenate([[0], np.cumsum(m)[:-1]])
    f = ((np.arange(which.size) - first[which]) + 0.5) / m[which]
    pos = a[which] + f[:, None] * (b - a)[which]
    da, db = directions[seg], directions[seg + 1]
    dirs = unit(da[which] + f[:, None] * (db - da)[which])
    vol = flow_m3_s(cfg) * dt[seg][which] / m[which]
    return Samples(pos, dirs, vol)


def deposit(samples: Samples, cells: F64, normals: F64, cfg: DepositionConfig,
            standoff: float) -> F64:
    """Thickness (m) laid on surface cells (C, 3) with inward normals (C, 3) by the samples.
    Only pairs within ``cutoff_sigma`` footprint σ of a sample's nominal aim point are summed
    (all of them: no other pair lays anything)."""
    if len(samples.volume) == 0 or len(cells) == 0:
        return np.zeros(len(cells))
    for name, arr in (("sample positions", samples.positions), ("spray directions", samples.directions),
                      ("sample volumes", samples.volume), ("cells", cells), ("cell normals", normals)):
        if not np.isfinite(arr).all():
            raise PlanningError(f"deposition: the {name} must be finite")
    # compiled (deposition_jit.py), imported on first use: numba takes ~0.5 s to import
    from daemon.planning.deposition_jit import lay

    sigma_max = float(footprint_sigma(cfg, 1.5 * standoff))
    radius = cfg.cutoff_sigma * sigma_max
    aims = np.ascontiguousarray(samples.positions + standoff * samples.directions)
    pos, dirs = np.ascontiguousarray(samples.positions), np.ascontiguousarray(samples.directions)
    vol = np.ascontiguousarray(samples.volume, dtype=float)
    c, n = np.ascontiguousarray(cells, dtype=float), np.ascontiguousarray(normals, dtype=float)
    par = np.array([cfg.exit_sigma_m, _tan_spread(cfg), cfg.cutoff_sigma,
                    1.0 - np.exp(-0.5 * cfg.cutoff_sigma ** 2), cfg.rebound_wall, cfg.rebound_overhead,
                    cfg.rebound_incidence, cfg.rebound_max])

    def part(sel: slice) -> F64:
        return lay(aims, pos, dirs, vol, c[sel], n[sel], par, radius)

    # the cells in two halves on two threads: the kernel releases the GIL
    half = (len(cells) + 1) // 2
    if half < _PARALLEL_CELLS:
        return part(slice(None))
    with ThreadPoolExecutor(max_workers=2) as pool:
        return np.concatenate(list(pool.map(part, [slice(0, half), slice(half, None)])))

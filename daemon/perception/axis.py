"""Step 7: the tunnel axis (direction, point) and the centreline.

The direction from surface normals, three ways (``[axis] direction_method``):

- ``eigen`` (default): the smallest eigenvector of the normals' scatter Σ wᵢ nᵢnᵢᵀ. On a
  generalised cylinder every normal is perpendicular to the axis, so the axis is the direction
  the normals avoid; normals need no consistent sign. Robust weights (Cauchy in n·a) are
  re-estimated a few rounds so that the face, clutter and rough patches lose their pull.
- ``cross_product``: the paper's method, made to work: cross products of random pairs of normals
  (each ≈ parallel to the axis), near-parallel pairs dropped, signs aligned, averaged, products
  far from the mean (pairs with the face or clutter) dropped and the rest averaged again.
- ``cross_naive``: the paper's method taken literally (raw cross products averaged) — kept to
  show why it fails: normals have no consistent sign, so the products cancel.

Inputs are patch normals (N, 3) and weights (points per patch). The sign of the result is fixed
so that it points along +x of the frame (the boom's forward direction), or +y if perpendicular.

The axis point: the design profile fitted to the section (``profile_fit``: robust, 0.5–7 mm on
synthetic sections) or the paper's centroid (``centroid``: biased by the floor, 0.4–0.5 m). The
centreline: per-slice profile fits along the current line, a robust polynomial through their
centres, and a second pass slicing perpendicular to that polynomial's tangent.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.geometry import least_per_group, unit
from daemon.perception.centreline import AxisError, Centreline, fit_offsets, reference_frame
from daemon.perception.design import DesignProfile
from daemon.perception.profile import angle_bin, fit_section
from daemon.perception.settings import AxisConfig

F64 = NDArray[np.float64]


def _oriented(a: F64) -> F64:
    a = unit(a)
    key = a[0] if abs(a[0]) > 1e-6 else a[1]
    return a if key >= 0 else -a


def eigen_direction(normals: F64, weights: F64, reliable_deg: float, iterations: int) -> F64:
    w = np.asarray(weights, dtype=float)
    a = np.zeros(3)
    sin_rel = np.sin(np.radians(reliable_deg))
    for k in range(iterations):
        wk = w if k == 0 else w / (1.0 + ((normals @ a) / sin_rel) ** 2)
        S = (normals * wk[:, None]).T @ normals
        a = np.linalg.eigh(S)[1][:, 0]
    return _oriented(a)


def _pairs(n: int, count: int, seed: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    rng = np.random.default_rng(seed)
    return rng.integers(0, n, count), rng.integers(0, n, count)


def cross_product_direction(normals: F64, min_angle_deg: float, pairs: int, seed: int) -> F64:
    i, j = _pairs(len(normals), pairs, seed)
    c = np.cross(normals[i], normals[j])
    s = np.linalg.norm(c, axis=1)
    c = c[s > np.sin(np.radians(min_angle_deg))] / s[s > np.sin(np.radians(min_angle_deg)), None]
    if len(c) == 0:
        raise ValueError("no pair of normals is far enough from parallel")
    # align the signs to the most common direction (the principal axis of the products), then
    # average, dropping products far from the current mean: pairs with a face, clutter or a
    # rough patch give products that are not along the axis at all
    ref = np.linalg.eigh(c.T @ c)[1][:, -1]
    keep = np.ones(len(c), dtype=bool)
    for _ in range(4):
        c = c * np.where(c @ ref < 0, -1.0, 1.0)[:, None]
        ref = unit(c[keep].mean(axis=0))
        ang = np.arccos(np.clip(c @ ref, -1.0, 1.0))
        keep = ang < max(3.0 * float(np.median(ang)), np.radians(1.0))
    return _oriented(ref)


def cross_naive_direction(normals: F64, pairs: int, seed: int) -> F64:
    i, j = _pairs(len(normals), pairs, seed)
    m = np.cross(normals[i], normals[j]).mean(axis=0)
    if np.linalg.norm(m) < 1e-12:
        return np.array([1.0, 0.0, 0.0])
    return _oriented(m)


def axis_direction(normals: F64, weights: F64, cfg: AxisConfig) -> F64:
    """The axis direction by the configured method."""
    if len(normals) < 3:
        raise ValueError("too few surface patches to find the axis direction")
    if cfg.direction_method == "eigen":
        return eigen_direction(normals, weights, cfg.reliable_angle_deg, cfg.iterations)
    if cfg.direction_method == "cross_product":
        return cross_product_direction(normals, cfg.cross_min_angle_deg, cfg.cross_pairs, cfg.seed)
    return cross_naive_direction(normals, cfg.cross_pairs, cfg.seed)


# --- the axis point and the centreline ---------------------------------------------------------

def straight_axis(points: F64, weights: F64, direction: F64, design: DesignProfile,
                  cfg: AxisConfig, station_zero: F64) -> tuple[Centreline, float]:
    """The axis line along ``direction`` through the centre of the design profile fitted to all
    the points projected along it (``point_method = profile_fit``), or through their centroid
    (``centroid``, the paper's formula 1). Station 0 is at the foot of ``station_zero``.
    Returns the line and the fitted mean overbreak δ (0 for the centroid)."""
    a, el, eu = reference_frame(direction)
    along = (points - station_zero) @ a
    seen = (float(along.min()), float(along.max()))
    if cfg.point_method == "centroid":
        c = np.average(points, axis=0, weights=weights)
        return Centreline.straight(c + ((station_zero - c) @ a) * a, a, seen), 0.0
    d = points - station_zero
    lu = np.column_stack([d @ el, d @ eu])
    lo_l, hi_l = np.quantile(lu[:, 0], [0.02, 0.98])
    guess = np.array([0.5 * (lo_l + hi_l),
                      float(np.quantile(lu[:, 1], 0.98)) - float(design.radius(np.pi / 2))])
    fit = fit_section(lu, design, cfg.fit_scale_m, cfg.fit_iterations, guess, weights)
    if fit is None:
        raise AxisError("no tunnel profile found: too few surface points on walls and crown")
    c = station_zero + fit.centre[0] * el + fit.centre[1] * eu
    return Centreline.straight(c, a, seen), fit.delta


def outermost(bins: NDArray[np.int64], radius: F64) -> NDArray[np.int64]:
    """Index of the largest radius in each bin."""
    return least_per_group(bins, -radius)


def slice_centres(points: F64, weights: F64, line: Centreline, design: DesignProfile,
                  cfg: AxisConfig, start_scale: float = 1.0) -> tuple[F64, F64, F64]:
    """Per-slice design-profile fits along ``line``: slice centres (K, 3), their weights (points
    used) and δ per slice. Each slice is cut perpendicular to the local tangent. With
    ``envelope_deg`` only the outermost point of each angle bin of a slice takes part: the rock,
    not the steel arches and mesh in front of it, which would pull the crown down."""
    co = line.local(points)
    s = co.sigma
    k = np.floor(s / cfg.centreline_slice_m).astype(np.int64)
    if cfg.envelope_deg > 0:
        n_a = round(360.0 / cfg.envelope_deg)
        top = outermost((k - k.min()) * n_a + angle_bin(co.angle, n_a), co.radius)
        co = replace(co, angle=co.angle[top], radius=co.radius[top])
        k, s, weights = k[top], s[top], weights[top]
    lu = np.column_stack([co.radius * np.cos(co.angle), co.radius * np.sin(co.angle)])
    order = np.argsort(k, kind="stable")
    ks, starts = np.unique(k[order], return_index=True)
    ends = np.append(starts[1:], len(order))
    centres, wts, deltas = [], [], []
    for kk, a0, a1 in zip(ks, starts, ends, strict=True):
        if a1 - a0 < cfg.min_slice_points:
            continue
        idx = order[a0:a1]
        fit = fit_section(lu[idx], design, cfg.fit_scale_m, cfg.fit_iterations, None, weights[idx],
                          start_scale)
        if fit is None or fit.used < cfg.min_slice_points:
            continue
        sk = (kk + 0.5) * cfg.centreline_slice_m
        _, lk, uk = line.frame_at(np.array([sk]))
        centres.append(line.at(np.array([sk]))[0] + fit.centre[0] * lk[0] + fit.centre[1] * uk[0])
        wts.append(float(np.sum(weights[idx])))
        deltas.append(fit.delta)
    return np.array(centres).reshape(-1, 3), np.array(wts), np.array(deltas)


def fit_centreline(points: F64, weights: F64, line: Centreline, design: DesignProfile,
                   cfg: AxisConfig, passes: int = 2, start_scale: float = 1.0,
                   marks: F64 | None = None, mark_sigma: F64 | None = None
                   ) -> tuple[Centreline, float]:
    """A centreline through per-slice profile centres, re-sliced along its own tangent
    ``passes`` times (later passes start near the answer: a short annealing from 0.25 m), and
    within ``mark_sigma`` of ``marks`` (design-axis points, e.g. from steel arches; see
    :func:`~daemon.perception.centreline.fit_offsets`). Returns it and the median δ; the input
    line if too few slices fit."""
    delta = 0.0
    for k in range(passes):
        centres, wts, deltas = slice_centres(points, weights, line, design, cfg,
                                             start_scale if k == 0 else 0.25)
        if len(centres) < 3:
            break
        line = fit_offsets(centres, wts, line, cfg.centreline_degree, marks=marks,
                           mark_sigma=mark_sigma)
        delta = float(np.median(deltas))
    return line, delta

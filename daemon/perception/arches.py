"""Steel arches as marks of the design axis (step 7, the centreline).

Why: drill-and-blast rock is overbroken at random, and a shift of the section's centre looks
exactly like the first harmonic (cos θ, sin θ) of the overbreak around the lining. Fitted to the
*exact* rock of the benchmark's circular scene over the 26 m that the scan covers, the design
profile is 3.1 cm off the design axis; the rock alone cannot do better than that field's
low-order content. Steel arches carry what the rock lacks: they are erected to the design profile
(set out by survey, within a tolerance: ``sigma_m``), so an arch's inner flange is the design line
shrunk by the section depth, concentric with the design axis. This module finds the arches in the
cleaned lining and fits the design profile to each; the centreline fit
(:func:`daemon.perception.centreline.fit_offsets`) weighs their centres (variance ``sigma_m²``)
beside the rock's slice centres (variance from their own scatter).

Finding them: lining points at least ``gap_m`` inside the rock profile (arches stand in front of
the overbroken rock, mesh lies on it) whose local plane on a fine grid (``voxel_m``) faces the
axis within ``flange_angle_deg``: the inner flange. The I-beam's sides face along the axis; left
in, they pull a fit outwards by up to 1.5 cm on arches seen from 6 m. The flange points are
binned by station (``station_bin_m``) and angle (``angle_bin_deg``); a window of ``width_m``
whose points cover at least ``min_coverage`` of the lining's angle bins holds an arch. An arch is
kept if the design profile (its centre and offset free) fits at least ``min_inliers`` of its points
within ``inlier_m``: a ring, not a stripe of rock. Its width along the axis is measured from
the spread of the flange's points.

Labelling them (:func:`steel_mask`): the kept points of an arch, its flange and its sides, are
those within ``label_margin_m`` of its station window (the measured width) and between its flange
and the design line (the beam's outer edge, where it is erected), with the same margin. They are
steel, not the rock to be sprayed at its own normal: the planner leaves them out of the rock's
surface (and keeps them as obstacles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import maximum_filter1d

from daemon.perception.centreline import Centreline
from daemon.perception.design import DesignProfile
from daemon.perception.profile import angle_bin, fit_section, lining_mask
from daemon.perception.settings import ArchesConfig
from daemon.perception.voxel import patches

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ArchFit:
    station: float
    centre: F64  # (3,) the design axis point the arch marks, in the frame of the input points
    delta: float  # the flange's offset from the design line (about minus the section depth)
    used: int  # flange points in the fit
    coverage: float  # share of the lining's angle bins the flange covers
    width: float = 0.0  # the flange's width along the axis, from its points' spread


def find_arches(points: F64, station: F64, angle: F64, radius: F64, line: Centreline,
                design: DesignProfile, cfg: ArchesConfig) -> list[ArchFit]:
    """Arches among ``points`` (N, 3) of the lining that lie at least ``gap_m`` inside the rock
    profile, given their ``station``, ``angle`` and ``radius`` about ``line``; each with the
    design centre it marks."""
    if len(points) < cfg.min_points:
        return []
    pt = patches(points, cfg.voxel_m)
    cp = line.local(pt.centroid, pt.normal)
    assert cp.vt is not None
    facing = np.abs(cp.vt) < np.sin(np.radians(cfg.flange_angle_deg))
    flange = pt.planar(cfg.plane_min_points, cfg.plane_max_flatness) & facing
    fl = np.flatnonzero(flange[pt.of_point])
    fl = fl[lining_mask(angle[fl], design)]
    if len(fl) < cfg.min_points:
        return []
    s, th, r = station[fl], angle[fl], radius[fl]

    n_a = round(360.0 / cfg.angle_bin_deg)
    centres = np.asarray(-np.pi + (np.arange(n_a) + 0.5) * (2 * np.pi / n_a), dtype=np.float64)
    lining_bins = lining_mask(centres, design)
    s0 = float(s.min())
    k = np.floor((s - s0) / cfg.station_bin_m).astype(np.int64)
    occ = np.zeros((int(k.max()) + 1, n_a), dtype=bool)
    occ[k, angle_bin(th, n_a)] = True
    win = max(1, round(cfg.width_m / cfg.station_bin_m))
    coverage = maximum_filter1d(occ, win, axis=0)[:, lining_bins].mean(axis=1)
    # runs of station bins whose window covers enough of the ring: one arch each
    edges = np.diff(np.concatenate([[0], (coverage >= cfg.min_coverage).astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)

    order = np.argsort(s, kind="stable")
    s_sorted = s[order]
    fits = []
    for b0, b1 in zip(starts, ends, strict=True):
        run = order[np.searchsorted(s_sorted, s0 + (b0 - win / 2) * cfg.station_bin_m):
                    np.searchsorted(s_sorted, s0 + (b1 + win / 2) * cfg.station_bin_m)]
        if len(run) < cfg.min_points:
            continue
        sa = float(np.median(s[run]))
        idx = run[np.abs(s[run] - sa) <= cfg.width_m / 2]
        idx = idx[:: max(1, len(idx) // cfg.fit_points)]
        lu = np.column_stack([r[idx] * np.cos(th[idx]), r[idx] * np.sin(th[idx])])
        fit = fit_section(lu, design, cfg.fit_scale_m, cfg.fit_iterations, None, None, 0.25)
        if fit is None or fit.used < cfg.min_points:
            continue
        ql, qu = lu[:, 0] - fit.centre[0], lu[:, 1] - fit.centre[1]
        res = np.hypot(ql, qu) - design.shape_radius(np.arctan2(qu, ql)) - fit.delta
        inlier = np.abs(res) <= cfg.inlier_m
        if np.mean(inlier) >= cfg.min_inliers:
            # a flange evenly covered over width w spreads 0.9·w between its 5th and 95th
            # percentiles of station
            width = float(np.subtract(*np.percentile(s[idx[inlier]], [95.0, 5.0]))) / 0.9
            fits.append((sa, fit, float(coverage[b0:b1].max()), width))
    if not fits:
        return []
    st = np.array([f[0] for f in fits])
    _, lat, up = line.frame(st)
    foot = line.point(st)
    return [ArchFit(sa, foot[i] + fit.centre[0] * lat[i] + fit.centre[1] * up[i], fit.delta,
                    fit.used, cov, width) for i, (sa, fit, cov, width) in enumerate(fits)]


def steel_mask(station: F64, angle: F64, radius: F64, arches: list[ArchFit], line: Centreline,
               design: DesignProfile, margin: float) -> NDArray[np.bool_]:
    """Which points (their ``station``, ``angle``, ``radius`` about ``line``) lie on one of
    ``arches`` (their centres in the frame of ``line``): within ``margin`` of its flange's station
    window and between its flange and the design line."""
    out = np.zeros(len(station), dtype=bool)
    if not arches:
        return out
    at = line.coords(np.array([a.centre for a in arches]))[0]
    off = radius - design.shape_radius(angle)  # offset from the design line
    for a, s_a in zip(arches, at, strict=True):
        out |= ((np.abs(station - s_a) <= 0.5 * a.width + margin) & (off >= a.delta - margin)
                & (off <= margin))
    return out

"""Scans as the LiDAR took them to one perception result: into the base frame (FK × mount, range
crop), merged (FK, then ICP), then the pipeline. The one way every caller (``scan process``,
``plan``, ``thickness``, the daemon's jobs) turns scans into a :class:`ScanResult`."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from daemon.kinematics.chain import F64, Chain
from daemon.kinematics.settings import MountConfig
from daemon.perception.design import DesignProfile
from daemon.perception.frame import pose_of, transform
from daemon.perception.merge import merge_scans
from daemon.perception.pipeline import ScanResult, process_scan
from daemon.perception.settings import PerceptionConfig


def scans_to_base(clouds: Sequence[F64], chain: Chain, mount: MountConfig,
                  poses: Sequence[ArrayLike] | None, frame_range_m: tuple[float, float],
                  rpy_correction_deg: ArrayLike = (0.0, 0.0, 0.0)) -> tuple[list[F64], F64 | None]:
    """Clouds in the LiDAR's frame, taken at joints ``poses[i]``, in the base frame with returns
    outside ``frame_range_m`` (min, max from the sensor) dropped; and the sensor positions (K, 3).
    Without poses the clouds are already in the base frame and pass unchanged."""
    if not poses:
        return list(clouds), None
    lo, hi = frame_range_m
    out, sensors = [], []
    for pts, q in zip(clouds, poses, strict=True):
        T = pose_of(chain, mount, q, rpy_correction_deg)
        r2 = np.einsum("ij,ij->i", pts, pts)
        out.append(transform(pts[(r2 >= lo ** 2) & (r2 <= hi ** 2)], T))
        sensors.append(T[:3, 3])
    return out, np.array(sensors)


def perceive(clouds: Sequence[F64], cfg: PerceptionConfig, design: DesignProfile, chain: Chain,
             mount: MountConfig, poses: Sequence[ArrayLike] | None = None,
             rpy_correction_deg: ArrayLike = (0.0, 0.0, 0.0),
             clock: Callable[[], float] | None = None) -> ScanResult:
    """One result from one or more scans (see the module docstring). ``clock`` times the steps
    (merge included) into ``ScanResult.timings``; perception's errors pass through."""
    fr = cfg.frame
    base, sensors = scans_to_base(clouds, chain, mount, poses, (fr.min_range_m, fr.max_range_m),
                                  rpy_correction_deg)
    t0 = clock() if clock else 0.0
    rays = None
    if len(base) > 1:
        points, corrections = merge_scans(base, cfg.merge)
        if sensors is not None:
            # each point's own sensor (moved with its scan's correction): the solid-object test
            # follows each scan's rays
            moved = np.array([T[:3, :3] @ s + T[:3, 3] for T, s in zip(corrections, sensors, strict=True)])
            rays = moved, np.repeat(np.arange(len(base)), [len(b) for b in base])
    else:
        points = base[0]
    merge_s = (clock() - t0) if clock and len(base) > 1 else None
    result = process_scan(points, cfg, design, None if sensors is None else sensors[0], clock=clock,
                          rays=rays)
    if merge_s is not None:
        result.timings_s["merge"] = merge_s
    return result

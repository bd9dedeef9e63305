"""Step 3: several scans taken at different boom poses into one cloud.

Each scan is first put in the base frame by FK × mount (daemon/perception/frame.py); the rest is
the boom's joint-sensor error, which ICP refines: every scan after the first is registered
point-to-plane onto the first (Open3D, on voxel-downsampled copies about a local origin, because
coordinates far from the origin lose precision). ICP in a tunnel is weakly constrained along the
axis (a cylinder slides into itself), so it starts from FK, takes few iterations and a tight
correspondence gate: it refines FK, it does not replace it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from daemon.perception.frame import transform
from daemon.perception.settings import MergeConfig
from daemon.perception.voxel import downsample

F64 = NDArray[np.float64]
_DIGITS = 12  # the ICP correction's rounding (m, and unitless rotation entries)


def _cloud(points: F64, voxel: float, normals: bool) -> Any:
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(downsample(points, voxel)[0]))
    if normals:
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * voxel, max_nn=30))
    return pc


def icp_refine(source: F64, target: F64, cfg: MergeConfig) -> F64:
    """The 4×4 correction (base frame) that moves ``source`` onto ``target``."""
    import open3d as o3d

    origin = np.round(np.median(target[:: max(1, len(target) // 10000)], axis=0))
    tgt = _cloud(target - origin, cfg.voxel_m, True)
    src = _cloud(source - origin, cfg.voxel_m, False)
    reg = o3d.pipelines.registration.registration_icp(
        src, tgt, cfg.max_distance_m, np.eye(4),
        o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=cfg.iterations))
    local = np.asarray(reg.transformation)
    shift, back = np.eye(4), np.eye(4)
    shift[:3, 3], back[:3, 3] = -origin, origin
    # Open3D sums the correspondences on several threads, in an order that changes from run to
    # run: the same scans gave corrections differing by 1e-17, and downstream plans that differed
    # (the planner's choices are discrete). Rounded far below anything measurable, the same scans
    # merge the same way every time.
    return np.round(back @ local @ shift, _DIGITS)


def merge_scans(clouds: list[F64], cfg: MergeConfig) -> tuple[F64, list[F64]]:
    """One cloud from scans already in the base frame, and the correction applied to each (the
    first is the reference: identity)."""
    corrections = [np.eye(4)]
    out = [clouds[0]]
    for c in clouds[1:]:
        T = icp_refine(c, clouds[0], cfg) if cfg.icp else np.eye(4)
        corrections.append(T)
        out.append(transform(c, T))
    return np.concatenate(out), corrections

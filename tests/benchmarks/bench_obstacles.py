"""Obstacles benchmark: the planner's obstacle build (Obstacles.of_surface, then its IK clearance
goal: what plan_spray's worker thread builds while the geometry is planned) and each compiled
part of it against the straightforward library formulation it replaced, on the same input in the
same process, every answer checked equal.

The scene: perception's surface of two simulated scans of the generated tunnel (config/sim.toml,
world seed [world] seed, 400 000 rays each; the first at [sim.lidar] joints with scan seed 7, the
second at (0, 0.25, 2.8, -0.25, 0, 1.8, 0, 0) with scan seed 8), merged by ``perceive``; the
obstacles' settings of config/spray.toml [trajectory]. Parts and their baselines:

- median rule (floating lining returns): np.lexsort by (cell, radius), each cell's lower median;
- isolation (lone returns and obstacle points): np.unique counts of the voxels, searchsorted;
- shadows' march from the other sensor (both sensors): the same kernel looking at every point of
  every line (skip=False), checked against numpy's plain march on 2000 lines a sensor;
- the obstacles' rock cloud (one point per voxel, search cells, occupied cells, the screen's ball
  dilation): np.unique of linear keys, a stable np.argsort with np.bincount, np.unique, the ball
  as the union of its columns (scipy.ndimage.maximum_filter1d along z, shifted); without --quick
  the dilation also checked against scipy.ndimage.binary_dilation by the ball (its time printed);
- the IK goal's subset: the same, its dilation of the shared grid again (the subset now shares
  its superset's).

Printed: each part's fastest of 3 (--quick: 2) runs, compiled and baseline, and their ratio; the
whole build, and the build with every part at its baseline's time (the measured build less the
parts' compiled times plus their baselines' times).

Run: .venv/bin/python tests/benchmarks/bench_obstacles.py [--quick]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
from scipy.ndimage import binary_dilation, maximum_filter1d

from daemon.config import load_config
from daemon.kinematics import clearance
from daemon.kinematics.chain import Chain
from daemon.kinematics.clearance import RockCloud
from daemon.kinematics.solve import IKSolver
from daemon.perception.design import load_design
from daemon.perception.scans import perceive
from daemon.planning import surface as surface_mod
from daemon.planning.geometry_jit import seen_from
from daemon.planning.plan import warm_planner
from daemon.planning.sources import surface_from_scan
from daemon.planning.surface import TargetSurface
from daemon.planning.trajectory import Obstacles
from drivers.sim.lidar import SimLidar, lidar_poses
from drivers.sim.world import generate_world

SECOND_POSE = (0.0, 0.25, 2.8, -0.25, 0.0, 1.8, 0.0, 0.0)


def fastest(fn: Callable[[], Any], runs: int) -> tuple[float, Any]:
    """The fastest of ``runs`` calls (s; the VM's speed varies) and the last answer."""
    best, out = np.inf, None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def two_scans(cfg: Any, chain: Chain, rays: int) -> TargetSurface:
    """Perception's surface of the two scans (see the module docstring)."""
    wc = cfg.sim.world
    world = generate_world(wc, wc.seed, cfg.directory)
    lc = cfg.sim.lidar.model_copy(update={"points": rays})
    lidar = SimLidar(world, lc)
    poses = [np.array(lc.joints), np.array(SECOND_POSE)]
    clouds = [lidar.scan(lidar_poses(chain, cfg.machine.lidar_mount, lc, q)[0], seed=seed).points
              for q, seed in zip(poses, (7, 8), strict=True)]
    design = load_design(cfg.perception.design, cfg.directory)
    res = perceive(clouds, cfg.perception, design, chain, cfg.machine.lidar_mount, poses,
                   lc.mount_error_rpy_deg)
    return surface_from_scan(res)


def lexsort_median_rule(s: TargetSurface, offset: float, cell: float, min_points: int) -> np.ndarray:
    """Baseline: the rock sorted by (cell, radius) with np.lexsort, each cell's lower median."""
    rock = np.flatnonzero(np.ones(len(s.points), bool) if s.steel is None else ~s.steel)
    r = s.radius[rock]
    along = np.floor(s.station[rock] / cell).astype(np.int64)
    across = np.floor(s.angle[rock] * float(np.median(r)) / cell).astype(np.int64)
    flat = np.ravel_multi_index((along - along.min(), across - across.min()),
                                (int(np.ptp(along)) + 1, int(np.ptp(across)) + 1))
    _, group, count = np.unique(flat, return_inverse=True, return_counts=True)
    group = group.ravel()
    by = np.lexsort((r, group))
    median = r[by][np.cumsum(count) - count + (count - 1) // 2]  # each cell's lower median
    out = np.zeros(len(s.points), dtype=bool)
    out[rock] = (count[group] >= min_points) & (median[group] - r > offset)
    return out


def counted_isolation(points: np.ndarray, cand: np.ndarray, cell: float) -> np.ndarray:
    """Baseline: the points of each voxel counted (np.unique), the 27 voxels round each
    candidate's looked up (searchsorted)."""
    vox = np.floor(points / cell).astype(np.int64)
    vox += 1 - vox.min(axis=0)
    size = vox.max(axis=0) + 2
    flat = np.ravel_multi_index(tuple(vox.T), tuple(size))
    voxels, count = np.unique(flat, return_counts=True)
    ring = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    look = flat[cand][:, None] + ((ring[:, 0] * size[1] + ring[:, 1]) * size[2] + ring[:, 2])[None, :]
    at = np.minimum(np.searchsorted(voxels, look), len(voxels) - 1)
    return np.sum(np.where(voxels[at] == look, count[at], 0), axis=1) == 1


def plain_march(occupied: np.ndarray, origin: np.ndarray, cell: float, sensor: np.ndarray,
                targets: np.ndarray, short_m: float, step_m: float, chunk: int = 1500) -> np.ndarray:
    """Baseline: every point sensor + (m·step / length)·(target − sensor), m = 0 … ⌊(length −
    short) / step⌋, of every line looked up in the grid (numpy, lines in chunks)."""
    out = np.ones(len(targets), dtype=bool)
    for lo in range(0, len(targets), chunk):
        d = targets[lo:lo + chunk] - sensor
        length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        steps = ((length - short_m) / step_m).astype(np.int64)
        m = np.arange(max(int(steps.max()), 0) + 1)
        f = m[None, :] * step_m / np.maximum(length, 1e-12)[:, None]
        c = np.floor((sensor + f[:, :, None] * d[:, None, :] - origin) / cell).astype(np.int64)
        inside = np.all((c >= 0) & (c < occupied.shape), axis=2) & (m[None, :] <= steps[:, None])
        c = np.where(inside[:, :, None], c, 0)
        out[lo:lo + chunk] = ~np.any(inside & occupied[c[..., 0], c[..., 1], c[..., 2]], axis=1)
    return out


def numpy_build(rock: RockCloud, pts: np.ndarray, nrm: np.ndarray, voxel: float,
                occupied: np.ndarray | None = None) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
    """Baseline of a rock cloud's build, on the search cells and grid the compiled build chose:
    one point per voxel (np.unique of the voxels' linear keys), the points sorted into the
    search's cells (stable argsort, bincount), the occupied cells (np.unique again; ``occupied``:
    a superset's, shared) and their dilation (:func:`column_dilation`)."""
    _, first = np.unique(linear(np.floor(pts / voxel).astype(np.int64)), return_index=True)
    points = pts[first]
    normals = nrm[first] / np.linalg.norm(nrm[first], axis=1, keepdims=True)
    base, h, dims = rock._search_args[:3]
    cells = np.minimum(np.floor((points - base) / h).astype(np.int64), dims - 1)
    flat = np.ravel_multi_index(tuple(cells.T), tuple(dims))
    order = np.argsort(flat, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=int(np.prod(dims))))])
    if occupied is None:
        cells = np.floor((points - rock.grid[0]) / clearance._CELL_M).astype(np.int64)
        occupied = cells[np.unique(linear(cells), return_index=True)[1]]
    dense = np.zeros(tuple(rock.grid[1]), dtype=bool)
    dense[tuple(occupied.T)] = True
    return (points, normals, order, start, points[order], occupied), column_dilation(dense, rock.bound)


def linear(cells: np.ndarray) -> np.ndarray:
    """Integer cells (M, 3) as keys in their rows' lexicographic order (np.ravel_multi_index over
    their box)."""
    low = cells.min(axis=0)
    return np.ravel_multi_index(tuple((cells - low).T), tuple(cells.max(axis=0) - low + 1))


def column_dilation(dense: np.ndarray, bound: float) -> np.ndarray:
    """Baseline of the ball dilation: the ball as the union of its columns along z, each the
    grid dilated along z by the column's reach (scipy.ndimage.maximum_filter1d, once per reach)
    shifted by the column's (dx, dy). (scipy.ndimage.binary_dilation with the 13³ ball takes
    ~17 s on the two scans' grid, printed once without --quick.)"""
    cost, limit = clearance._ball(bound)
    r = len(cost) - 1
    out = np.zeros_like(dense)
    along_z: dict[int, np.ndarray] = {}
    nx, ny = dense.shape[:2]
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            room = limit - cost[abs(dx)] - cost[abs(dy)]
            if room < 0:
                continue
            h = int(np.flatnonzero(cost <= room).max())
            if h not in along_z:
                along_z[h] = maximum_filter1d(dense.view(np.uint8), 2 * h + 1, axis=2, mode="constant").view(bool)
            src = along_z[h][max(-dx, 0):nx - max(dx, 0), max(-dy, 0):ny - max(dy, 0)]
            out[max(dx, 0):nx + min(dx, 0), max(dy, 0):ny + min(dy, 0)] |= src
    return out


def ball(bound: float) -> np.ndarray:
    """The screen's ball of cells for ``bound`` as a structuring element."""
    cost, limit = clearance._ball(bound)
    d = np.abs(np.arange(1 - len(cost), len(cost)))
    return cost[d][:, None, None] + cost[d][None, :, None] + cost[d][None, None, :] <= limit


def same_build(rock: RockCloud, want: tuple[tuple[np.ndarray, ...], np.ndarray], what: str) -> None:
    arrays, near = want
    got = (rock.points, rock.normals, rock._search_args[5], rock._search_args[3], rock._search_args[4],
           rock.grid[2])
    assert all(np.array_equal(a, b) for a, b in zip(got, arrays, strict=True)), f"{what}: not the baseline's"
    assert np.array_equal(rock.near, near), f"{what}: the dilation is not scipy's"


def report(name: str, new: float, old: float, note: str = "") -> None:
    print(f"  {name:52s} compiled {new * 1e3:8.1f} ms   baseline {old * 1e3:8.1f} ms   "
          f"ratio {old / new:6.2f}×{note}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    runs = 2 if args.quick else 3
    cfg = load_config()
    chain = Chain.from_config(cfg.machine)
    tc = cfg.spray.trajectory
    warm_planner(IKSolver(chain, cfg.machine.ik), cfg.spray.deposition)
    rays = 400_000
    surf = two_scans(cfg, chain, rays)
    assert surf.obstacles is not None and surf.sensors is not None
    print(f"scene: two simulated scans (config/sim.toml world seed {cfg.sim.world.seed}, {rays} rays "
          f"each, scan seeds 7 and 8, second pose {SECOND_POSE}), perceive: {len(surf.points)} lining "
          f"points, {len(surf.obstacles)} obstacle points, {len(surf.sensors)} sensors; "
          f"fastest of {runs}")

    def build() -> Obstacles:
        obstacles = Obstacles.of_surface(surf, tc)
        obstacles.goal(chain)
        return obstacles

    t_all, obst = fastest(build, runs)
    floating = (tc.floating_offset_m, tc.floating_cell_m, tc.floating_min_points)
    t_cloud, cloud = fastest(lambda: Obstacles.cloud_of(surf, tc), runs)
    rows: list[tuple[str, float, float, str]] = []

    t_new, got = fastest(lambda: surf._in_front(*floating), runs)
    t_old, want = fastest(lambda: lexsort_median_rule(surf, *floating), runs)
    assert np.array_equal(got, want), "median rule: not the baseline's"
    rows.append(("median rule (floating lining returns)", t_new, t_old, f"  ({int(got.sum())} flagged)"))

    every = surf._every()
    cand = np.concatenate([np.flatnonzero(got), len(surf.points) + np.arange(len(surf.obstacles))])
    t_new, got = fastest(lambda: surface_mod._alone(every, cand, tc.floating_alone_m), runs)
    t_old, want = fastest(lambda: counted_isolation(every, cand, tc.floating_alone_m), runs)
    assert np.array_equal(got, want), "isolation: not the baseline's"
    rows.append(("isolation (lone returns, obstacle specks)", t_new, t_old, f"  ({len(cand)} candidates)"))

    # the shadows' march as _shadows sets it up: the obstacle points (less lone specks) one per
    # voxel, lines from the other sensor to every step behind them along this sensor's rays
    step = tc.shadow_step_m
    obs = surf.obstacles[~surf.floating_obstacles(tc.floating_alone_m)]
    obs = obs[np.unique(np.floor(obs / step).astype(np.int64), axis=0, return_index=True)[1]]
    origin = obs.min(axis=0) - step
    vox = np.floor((obs - origin) / step).astype(np.int64)
    occupied = np.zeros(tuple(vox.max(axis=0) + 2), dtype=bool)
    occupied[tuple(vox.T)] = True
    depths = step * np.arange(1, int(np.ceil(tc.shadow_m / step)) + 1)
    t_new = t_old = t_numpy = 0.0
    lines = 0
    rng = np.random.default_rng(0)
    for i, j in ((0, 1), (1, 0)):
        ray = (obs - surf.sensors[i]) / np.linalg.norm(obs - surf.sensors[i], axis=1, keepdims=True)
        targets = (obs[:, None] + ray[:, None] * depths[None, :, None]).reshape(-1, 3)
        sensor = surf.sensors[j]
        march = (occupied, origin, step, sensor, targets, 0.5 * step, 0.5 * step)
        t, got = fastest(partial(seen_from, *march), runs)
        t_b, want = fastest(partial(seen_from, *march, False), runs)
        assert np.array_equal(got, want), "march: not the plain march's"
        sample = np.sort(rng.choice(len(targets), min(len(targets), 2000), replace=False))
        t_np, spec = fastest(partial(plain_march, occupied, origin, step, sensor, targets[sample],
                                     0.5 * step, 0.5 * step), 1)
        assert np.array_equal(got[sample], spec), "march: not numpy's plain march"
        t_new, t_old, lines = t_new + t, t_old + t_b, lines + len(targets)
        t_numpy += t_np * len(targets) / len(sample)
    rows.append(("shadows' march from the other sensor (both)", t_new, t_old,
                 f"  ({lines} lines; baseline: the same kernel marching every point, skip=False; numpy's "
                 f"plain march ~{t_numpy:.1f} s, from 2000 lines a sensor)"))

    pts, nrm = cloud
    rock = obst.rock
    t_new, fresh = fastest(lambda: RockCloud(pts, nrm, 0.05, rock.bound), runs)
    t_old, want = fastest(lambda: numpy_build(fresh, pts, nrm, 0.05), runs)
    same_build(fresh, want, "obstacles' rock cloud")
    rows.append(("obstacles' rock cloud (5 cm; grid, dilation)", t_new, t_old,
                 f"  ({len(pts)} -> {len(fresh.points)} points, grid {'x'.join(map(str, rock.grid[1]))})"))
    goal = obst.goal(chain)
    assert goal.rock.near is rock.near, "the IK goal's subset does not share the dilation"
    t_new, sub = fastest(lambda: rock.subset(0.1, goal.bound), runs)
    t_old, want = fastest(lambda: numpy_build(sub, rock.points, rock.normals, 0.1, rock.grid[2]), runs)
    same_build(sub, want, "IK goal's subset")
    rows.append(("IK goal's subset (10 cm; dilation shared / again)", t_new, t_old,
                 f"  ({len(sub.points)} points)"))
    cost, limit = clearance._ball(rock.bound)
    t_new, got = fastest(lambda: clearance._built().dilate_ball(rock.grid[2], rock.grid[1], cost, limit), runs)
    dense = np.zeros(tuple(rock.grid[1]), dtype=bool)
    dense[tuple(rock.grid[2].T)] = True
    t_old, _ = fastest(lambda: column_dilation(dense, rock.bound), runs)
    t_scipy = None
    if not args.quick:
        t_scipy, want = fastest(lambda: binary_dilation(dense, structure=ball(rock.bound)), 1)
        assert np.array_equal(got, want), "dilation: not scipy's binary_dilation"

    print(f"obstacle build (Obstacles.of_surface + goal): {t_all * 1e3:.1f} ms, of it the clearance "
          f"cloud {t_cloud * 1e3:.1f} ms ({len(pts)} points)")
    for row in rows:
        report(*row)
    scipy = "" if t_scipy is None else f"; scipy's binary_dilation by the ball {t_scipy:.1f} s"
    print(f"    (of these, the ball dilation alone: compiled {t_new * 1e3:.1f} ms, by columns "
          f"{t_old * 1e3:.1f} ms, ratio {t_old / t_new:.2f}×{scipy})")
    parts_new = sum(row[1] for row in rows)
    parts_old = sum(row[2] for row in rows)
    report("whole build (parts at the baselines' times)", t_all, t_all - parts_new + parts_old)


if __name__ == "__main__":
    main()

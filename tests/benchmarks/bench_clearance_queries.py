"""Rock queries benchmark: RockCloud.nearest (occupancy screen, then the compiled search over
columns of cells) against the path it replaced (the same screen, then scipy's cKDTree bounded
query, leaf 32, sliding midpoint, on two workers above 4000 candidates), on the same queries in
the same process.

The rock: perception's cloud of one simulated scan of the generated tunnel (config/sim.toml, world
seed [world] seed; LiDAR at [sim.lidar] joints, 400 000 rays, scan seed 7), as the planner's
obstacles (Obstacles: thinned to 5 cm, bound 0.5 m) and the IK clearance goal's subset of it. The
queries: the link samples (link_sample_m apart, nozzle tip included) of 20 000 postures, a plan's
postures on that cloud perturbed by 3 % of each joint's range (σ), as a real workload; and points
uniform in the cloud's bounding box. Printed: µs per query for both, the ratio, the share of
queries the screen passes to the search (the tree) and the share with rock within the bound;
every answer is checked equal (distances to 1e-12, indices where they differ only at ties).

Run: .venv/bin/python tests/benchmarks/bench_clearance_queries.py [--quick]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from daemon.config import load_config
from daemon.kinematics import clearance
from daemon.kinematics.chain import F64, Chain
from daemon.kinematics.clearance import LinkSampler, RockCloud
from daemon.kinematics.clearance_jit import near_points
from daemon.kinematics.solve import IKSolver
from daemon.perception.design import load_design
from daemon.perception.frame import pose_of, transform
from daemon.perception.pipeline import process_scan
from daemon.planning.plan import plan_spray, warm_planner
from daemon.planning.sources import surface_from_scan
from daemon.planning.trajectory import Obstacles
from drivers.sim.lidar import SimLidar, lidar_poses
from drivers.sim.world import generate_world

Query = Callable[[F64], tuple[F64, np.ndarray]]


def tree_query(rock: RockCloud) -> Query:
    """The replaced path: the screen, then the k-d tree for the candidates."""
    tree = cKDTree(rock.points, leafsize=32, balanced_tree=False)

    def nearest(x: F64) -> tuple[F64, np.ndarray]:
        d = np.full(len(x), np.inf)
        idx = np.full(len(x), len(rock.points), dtype=np.int64)
        cand = near_points(x, rock.origin, 1.0 / clearance._CELL_M, rock._last, rock._strides, rock._near_flat)
        if cand.size:
            d[cand], idx[cand] = tree.query(x[cand], distance_upper_bound=rock.bound,
                                            workers=2 if cand.size > 4000 else 1)
        return d, idx

    return nearest


def best_time(fn: Query, batches: list[F64], runs: int) -> float:
    """The fastest of ``runs`` passes over the batches (s); the VM's speed varies."""
    best = np.inf
    for _ in range(runs):
        t0 = time.perf_counter()
        for b in batches:
            fn(b)
        best = min(best, time.perf_counter() - t0)
    return best


def compare(name: str, rock: RockCloud, x: F64, batch: int, runs: int) -> None:
    old, new = tree_query(rock), rock.nearest
    d0, i0 = old(x)
    d1, i1 = new(x)
    assert np.array_equal(np.isinf(d0), np.isinf(d1)), f"{name}: a different set of queries within the bound"
    f = np.isfinite(d0)
    np.testing.assert_allclose(d1[f], d0[f], rtol=1e-12, atol=0.0)
    differ = np.flatnonzero(i0 != i1)
    # a different index only where it is as near (a tie)
    if differ.size:
        other = np.linalg.norm(rock.points[np.minimum(i1[differ], len(rock.points) - 1)] - x[differ], axis=1)
        np.testing.assert_allclose(other, d0[differ], rtol=1e-12)
    cand = near_points(x, rock.origin, 1.0 / clearance._CELL_M, rock._last, rock._strides, rock._near_flat)
    batches = [x[k:k + batch] for k in range(0, len(x), batch)]
    t_old, t_new = best_time(old, batches, runs), best_time(new, batches, runs)
    n = len(x)
    print(f"  {name:44s} {n:8d} queries in batches of {batch:6d}: to the search {len(cand) / n * 100:5.1f} %, "
          f"within the bound {f.mean() * 100:5.1f} %;  tree {t_old / n * 1e6:6.3f} µs, "
          f"cells {t_new / n * 1e6:6.3f} µs a query, ratio tree / cells {t_old / t_new:5.2f}×"
          f"  (index ties {differ.size})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    cfg = load_config()
    chain = Chain.from_config(cfg.machine)
    sc = cfg.spray
    solver = IKSolver(chain, cfg.machine.ik)
    warm_planner(solver, sc.deposition)
    wc = cfg.sim.world
    world = generate_world(wc, wc.seed, cfg.directory)
    lc = cfg.sim.lidar.model_copy(update={"points": 400_000})
    q0 = np.array(lc.joints)
    pose, _ = lidar_poses(chain, cfg.machine.lidar_mount, lc, q0)
    scan = SimLidar(world, lc).scan(pose, seed=7)
    T = pose_of(chain, cfg.machine.lidar_mount, q0, lc.mount_error_rpy_deg)
    surf = surface_from_scan(process_scan(transform(scan.points, T), cfg.perception,
                                          load_design(cfg.perception.design, cfg.directory), T[:3, 3]))
    plan = plan_spray(surf, solver, sc, seed=q0)
    t0 = time.perf_counter()
    obst = Obstacles(*surf.clearance_cloud(), sc.trajectory)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    obst.rock.tree  # noqa: B018 (built for its time)
    t_tree = time.perf_counter() - t0
    goal = obst.goal(chain).rock
    n_post = 5000 if args.quick else 20000
    runs = 2 if args.quick else 5
    rng = np.random.default_rng(0)
    q = plan.joints.q[plan.reachable]
    Q = chain.clip(q[rng.integers(0, len(q), n_post)] + rng.normal(0.0, 0.03, (n_post, chain.n)) * chain.range)
    links = LinkSampler.along(chain, sc.trajectory.link_sample_m, tip=True)
    samples = np.ascontiguousarray(np.transpose(links(Q), (1, 0, 2)).reshape(-1, 3))
    lo, hi = obst.rock.points.min(axis=0), obst.rock.points.max(axis=0)
    uniform = rng.uniform(lo, hi, (len(samples), 3))
    S = len(links.seg)
    print(f"rock: perception's cloud of one simulated scan (config/sim.toml world seed {wc.seed}, "
          f"{lc.points} rays, scan seed 7): {len(obst.rock.points)} points at 5 cm (bound "
          f"{obst.rock.bound} m; its screen and cells built in {t_build * 1e3:.0f} ms with the rest of "
          f"Obstacles, a k-d tree of it {t_tree * 1e3:.0f} ms), the IK goal's subset {len(goal.points)} "
          f"points (bound {goal.bound} m)")
    print(f"queries: {S} link samples of each of {n_post} postures (a plan's, perturbed σ 3 % of each "
          f"range), and as many points uniform in the cloud's box; best of {runs} runs")
    compare("obstacles, link samples, one batch", obst.rock, samples, len(samples), runs)
    compare("obstacles, link samples, 64 postures a batch", obst.rock, samples, 64 * S, runs)
    compare("obstacles, link samples, 1 posture a batch", obst.rock, samples[:200 * S], S, runs)
    compare("obstacles, uniform in the box, one batch", obst.rock, uniform, len(uniform), runs)
    compare("IK goal's subset, link samples, one batch", goal, samples, len(samples), runs)
    compare("IK goal's subset, link samples, 8 postures a batch", goal, samples[:2000 * S], 8 * S, runs)


if __name__ == "__main__":
    main()

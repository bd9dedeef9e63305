"""The planner's surface model on clouds like a LiDAR's: the stand-off's local surface estimate on
sparse, noisy planes with a layer of returns in front of them (wire mesh), and the footprint
normals where the cloud samples the rock unevenly or not at all."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.kinematics.geometry import angle_between
from daemon.planning.sources import surface_from_truth
from daemon.planning.surface import LocalSurface, SurfaceGrid, TargetSurface, build_grid
from tests.unit.test_planning_scene import world

DOWN = np.array([0.0, 0.0, -1.0])


def plane_cloud(n: int, noise_m: float, mesh_share: float, seed: int) -> np.ndarray:
    """Points on z = 0 over 2 × 2 m with range noise along z; a share of them 3 cm in front
    (z = +0.03: wire mesh seen on the rock)."""
    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, noise_m, n) + np.where(rng.random(n) < mesh_share, 0.03, 0.0)
    return np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), z])


def probes(k: int, seed: int) -> np.ndarray:
    """Line origins 2 cm off the plane (the planner starts from its smoothed profile)."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.7, 0.7, k), rng.uniform(-0.7, 0.7, k), np.full(k, 0.02)])


def test_returns_in_front_of_the_rock_do_not_pull_the_robust_estimate_in() -> None:
    """A plane with 12 % of its returns 3 cm in front of it and 8 mm of noise (returns averaged
    in voxels): the plain weighted mean stands ~2.7 mm in front of the rock, the biweight (cut
    4.5 cm) at most 70 % of that; without outliers it costs no accuracy."""
    local = LocalSurface(plane_cloud(20000, 0.008, 0.12, 1), 0.03)
    origin = probes(400, 2)
    down = np.tile(DOWN, (len(origin), 1))
    plain = local.probe(origin, down, 4)[0][:, 2]
    robust = local.probe(origin, down, 4, 0.045)[0][:, 2]
    assert np.mean(plain) > 0.002
    assert abs(np.mean(robust)) < 0.7 * np.mean(plain)
    clean = LocalSurface(plane_cloud(20000, 0.008, 0.0, 3), 0.03)
    z = clean.probe(origin, down, 4, 0.045)[0][:, 2]
    assert abs(np.mean(z)) < 0.001 and np.std(z) < 0.003


def test_a_sparse_cloud_widens_the_local_estimate_beyond_its_nearest_point() -> None:
    """About one point per 6 × 6 cm, 1.5 cm noise: a fixed σ of 3 cm leaves the estimate to the
    nearest point or two; grown to hold 4 points it scatters much less and stays unbiased."""
    local = LocalSurface(plane_cloud(1100, 0.015, 0.0, 4), 0.03)
    origin = probes(400, 5)
    down = np.tile(DOWN, (len(origin), 1))
    fixed = local.probe(origin, down, 0)[0][:, 2]
    grown = local.probe(origin, down, 4)[0][:, 2]
    assert np.std(grown) < 0.75 * np.std(fixed)
    assert np.std(grown) < 0.011
    assert abs(np.mean(grown)) < 0.002
    # on a dense cloud σ stays as configured: the estimate is the one of a fixed σ
    dense = LocalSurface(plane_cloud(20000, 0.0, 0.0, 6), 0.03)
    assert np.allclose(dense.probe(origin, down, 4)[0], dense.probe(origin, down, 0)[0],
                       atol=1e-12)


@pytest.fixture(scope="module")
def rock(cfg: Config) -> TargetSurface:
    w = world(cfg, rough=True)
    assert w.truth is not None
    return surface_from_truth(w.truth, (8.0, 12.0), 0.03)


def _normal_error(g: SurfaceGrid, truth: TargetSurface, cells: np.ndarray) -> np.ndarray:
    """Angle (°) between ``g``'s normals on ``cells`` and the footprint normals of the exact,
    evenly sampled rock (its own grid, read at the same stations and angles)."""
    ref = build_grid(truth, (8.5, 11.5), 0.05, 0.03, 0.15)
    s, a = np.meshgrid(g.stations, g.angles, indexing="ij")
    return np.degrees(angle_between(g.normal[cells], ref.normal_at(s[cells], a[cells])))


def test_normals_do_not_lean_towards_a_densely_sampled_patch(rock: TargetSurface) -> None:
    """The rock sampled 8× more densely on one side of a station, with 1.5 cm range noise on
    every point: the footprint normals near the boundary follow the rock (within 1° of the evenly
    sampled rock's on 95 % of the cells), not the dense side."""
    rng = np.random.default_rng(7)
    dense = np.abs(rock.station - 9.9) < 0.4
    rep = np.where(dense, 8, 1)
    s = np.repeat(rock.station, rep) + rng.uniform(-0.015, 0.015, rep.sum())
    a = np.repeat(rock.angle, rep) + rng.uniform(-0.015, 0.015, rep.sum()) / 5.6
    r = np.repeat(rock.radius, rep) + rng.normal(0.0, 0.015, rep.sum())
    pts = rock.frame.point(s, a, r)
    uneven = TargetSurface(pts, rock.frame, rock.floor_depth, rock.boom_station, rock.face_station)
    g = build_grid(uneven, (8.5, 11.5), 0.05, 0.03, 0.15)
    near = (np.abs(g.stations - 10.3) < 0.15)[:, None] & np.isfinite(g.normal).all(-1)
    near &= (g.angles > 0.3)[None, :] & (g.angles < 2.8)[None, :]
    err = _normal_error(g, rock, near)
    assert np.percentile(err, 95) < 1.0


def test_a_missing_strip_is_bridged_by_both_sides(rock: TargetSurface) -> None:
    """A 0.2 m strip of the rock unseen (an arch's strip or shadow): its cells keep normals and an
    envelope from the rock on both sides, bridged by straight lines: normals within 1.3° (p95) of
    the fully seen rock's footprint normals (a plane fitted to the seen rock alone, bridge_m 0:
    1.8°), the envelope within 1 cm."""
    seen = rock.select(np.abs(rock.station - 10.0) > 0.1)
    g = build_grid(seen, (8.5, 11.5), 0.05, 0.03, 0.15, bridge_m=1.0)
    one_sided = build_grid(seen, (8.5, 11.5), 0.05, 0.03, 0.15, bridge_m=0.0)
    full = build_grid(rock, (8.5, 11.5), 0.05, 0.03, 0.15)
    strip = (np.abs(g.stations - 10.0) < 0.08)[:, None] & (g.angles > 0.3)[None, :] \
        & (g.angles < 2.8)[None, :]
    assert np.isfinite(g.normal[strip]).all() and np.isfinite(g.smooth[strip]).all()
    bridged = np.percentile(_normal_error(g, rock, strip), 95)
    assert bridged < 1.3
    assert bridged < 0.8 * np.percentile(_normal_error(one_sided, rock, strip), 95)
    assert np.max(np.abs(g.smooth[strip] - full.smooth[strip])) < 0.01


def test_a_lone_return_far_from_the_rest_is_no_target_cell(rock: TargetSurface) -> None:
    """A wall seen only in a few scattered returns (as a full scan sees the edges of its view):
    cells with too little rock around them for a footprint fit have no normal, and the target
    mask leaves them out (the deposition cannot lay concrete on a cell without one)."""
    from daemon.planning.surface import Region

    keep = (rock.station < 9.5) | (np.arange(len(rock.station)) % 997 == 0)
    sparse = rock.select(keep)
    g = build_grid(sparse, (8.5, 11.5), 0.05, 0.03, 0.15)
    mask = g.mask(Region(8.5, 11.5, 0.0))
    lone = g.has_data & ~np.isfinite(g.normal[..., 0])
    assert lone.any()  # such cells exist in the grid
    assert not (mask & lone).any() and np.isfinite(g.normal[mask]).all()
    assert mask[g.stations < 9.4].any()  # the densely seen rock is still a target

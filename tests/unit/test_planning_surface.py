"""The planner's surface model on clouds like a LiDAR's: the stand-off's local surface estimate on
sparse, noisy planes with a layer of returns in front of them (wire mesh), and the footprint
normals where the cloud samples the rock unevenly or not at all; its compiled kernels against the
numpy and scipy code they replaced."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import percentile_filter

from daemon.config import Config
from daemon.kinematics.geometry import angle_between, unit
from daemon.planning.sources import surface_from_truth
from daemon.planning.surface import (
    LocalSurface,
    SurfaceGrid,
    TargetSurface,
    _alone,
    build_grid,
    kernels,
)
from daemon.planning.trajectory import Obstacles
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


def _probe_reference(points: np.ndarray, sigma: float, origin: np.ndarray, direction: np.ndarray,
                     min_points: int, outlier_m: float) -> tuple[np.ndarray, np.ndarray]:
    """LocalSurface.probe as numpy (N, k) arrays: what the compiled per-line kernel replaced."""
    from scipy.spatial import cKDTree

    tree, k = cKDTree(points), min(24, len(points))
    x, m = origin.copy(), min(min_points, k)
    lateral = np.zeros(len(x))
    for last in (False, True):
        dist, idx = tree.query(x, k=k)
        along = np.sum((points[idx] - x[:, None, :]) * direction[:, None, :], axis=2)
        lateral2 = np.maximum(dist ** 2 - along ** 2, 0.0)
        sigma2 = np.full((len(x), 1), sigma ** 2)
        if m > 0:
            sigma2 = np.maximum(sigma2, np.sort(lateral2, axis=1)[:, m - 1:m])
        w = np.exp(-0.5 * lateral2 / sigma2) + 1e-12
        est = np.sum(w * along, axis=1) / np.sum(w, axis=1)
        if last and outlier_m > 0:
            for _ in range(3):
                wr = w * np.maximum(1.0 - ((along - est[:, None]) / outlier_m) ** 2, 0.0) ** 2
                total = np.sum(wr, axis=1)
                est = np.where(total > 1e-9, np.sum(wr * along, axis=1) / np.maximum(total, 1e-300),
                               est)
        x = x + est[:, None] * direction
        lateral = np.sqrt(lateral2.min(axis=1))
    return x, lateral


@pytest.mark.parametrize(("n", "min_points", "outlier_m"),
                         [(3000, 0, 0.0), (3000, 4, 0.0), (3000, 4, 0.045), (150, 4, 0.045)])
def test_the_compiled_probe_is_the_numpy_estimate(n: int, min_points: int, outlier_m: float) -> None:
    """The probe's compiled search and estimate give what a k-d tree's neighbours and (N, k) numpy
    arrays gave (fixed and grown σ, with and without the biweight), on a noisy plane with mesh
    returns (one point per 4 × 4 cm, and per 16 × 16 cm: the neighbours many cells away) and
    tilted lines, one far from any point."""
    pts = plane_cloud(n, 0.01, 0.1, 11)
    rng = np.random.default_rng(12)
    origin = np.vstack([probes(300, 13), [[5.0, 5.0, 0.3]]])
    direction = np.tile(DOWN, (len(origin), 1)) + rng.normal(0.0, 0.2, (len(origin), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    hit, lateral = LocalSurface(pts, 0.03).probe(origin, direction, min_points, outlier_m)
    ref_hit, ref_lateral = _probe_reference(pts, 0.03, origin, direction, min_points, outlier_m)
    assert np.allclose(hit, ref_hit, rtol=0.0, atol=1e-12)
    assert np.allclose(lateral, ref_lateral, rtol=0.0, atol=1e-12)
    assert lateral[-1] > 1.0  # the far line: no point near it


@settings(max_examples=30, deadline=None)
@given(rows=st.integers(1, 40), cols=st.integers(1, 5), size=st.sampled_from([1, 3, 7, 15]),
       percentile=st.sampled_from([10.0, 50.0, 75.0]), seed=st.integers(0, 2 ** 16))
def test_the_compiled_rank_filter_is_scipys(rows: int, cols: int, size: int, percentile: float,
                                            seed: int) -> None:
    """The envelope's rank filter along the stations is scipy's percentile_filter with footprint
    (size, 1) and mode "nearest", ties (values on a coarse lattice) and windows longer than the
    column included."""
    x = np.round(np.random.default_rng(seed).normal(5.0, 0.1, (rows, cols)), 2)
    rank = int(size * percentile / 100.0)
    got = kernels().rank_along_rows(x, size, rank)
    assert np.array_equal(got, percentile_filter(x, percentile, size=(size, 1), mode="nearest"))


def test_the_compiled_grid_geometry_is_the_frames_central_differences(rock: TargetSurface) -> None:
    """Positions, normals and areas of the compiled grid kernel are those of the frame's points:
    tangents as central differences of frame.point over a cell, their cross product turned towards
    the centre line, about an axis with heading and grade, with uneven radii and slopes."""
    frame, rng = rock.frame, np.random.default_rng(21)
    stations, angles = np.linspace(9.0, 10.0, 7), np.linspace(-1.0, 4.0, 9)
    ds, da = 0.05, 0.01
    shape = (len(stations), len(angles))
    r_pos, r_fit = rng.uniform(5.0, 6.0, shape), rng.uniform(5.0, 6.0, shape)
    g_s, g_a = rng.normal(0.0, 0.02, shape), rng.normal(0.0, 0.05, shape)

    def at(st_: np.ndarray, an: np.ndarray, r: np.ndarray) -> np.ndarray:
        s, a = np.meshgrid(st_, an, indexing="ij")
        return frame.point(s, a, r)

    t_s = (at(stations + ds / 2, angles, r_fit + 0.5 * g_s)
           - at(stations - ds / 2, angles, r_fit - 0.5 * g_s)) / ds
    t_a = (at(stations, angles + da / 2, r_fit + 0.5 * g_a)
           - at(stations, angles - da / 2, r_fit - 0.5 * g_a)) / da
    n = np.cross(t_s, t_a)
    inward = np.sum(n * (frame.point(stations)[:, None, :] - at(stations, angles, r_fit)), axis=-1)
    n = np.where((inward < 0)[..., None], -n, n)
    frames = np.stack([np.stack([frame.point(s), *frame.frame(s)[1:]])
                       for s in (stations, stations + ds / 2, stations - ds / 2)])
    trig = np.stack([(np.cos(angles + h), np.sin(angles + h)) for h in (0.0, da / 2, -da / 2)])
    pos, nrm, area = kernels().grid_geometry(frames, trig, r_pos, r_fit, g_s, g_a, ds, da)
    assert np.allclose(pos, at(stations, angles, r_pos), rtol=0.0, atol=1e-12)
    assert np.allclose(nrm, n / np.linalg.norm(n, axis=-1, keepdims=True), rtol=0.0, atol=1e-12)
    assert np.allclose(area, np.linalg.norm(n, axis=-1) * ds * da, rtol=1e-12, atol=0.0)
    # the normals point into the tunnel
    centre = frame.point(stations)[:, None, :]
    assert (np.sum(nrm * (centre - pos), axis=-1) > 0).all()


def _local_plane_reference(values: np.ndarray, weights: np.ndarray, sigma: float,
                           ridge: float = 0.05) -> tuple[np.ndarray, ...]:
    """The footprint plane fit by nine scipy Gaussian filters: what the compiled kernel replaced."""
    from scipy.ndimage import gaussian_filter

    ii, jj = np.meshgrid(np.arange(values.shape[0], dtype=float),
                         np.arange(values.shape[1], dtype=float), indexing="ij")
    ref = float(np.sum(np.where(weights > 0, values * weights, 0.0)) / max(weights.sum(), 1e-12))
    v = np.where(weights > 0, values - ref, 0.0)

    def g(x: np.ndarray) -> np.ndarray:
        return gaussian_filter(x, sigma, mode="constant", truncate=3.0)

    w = g(weights)
    ok = w > 1e-9 * max(float(w.max()), 1e-300)
    inv = np.where(ok, 1.0 / np.where(ok, w, 1.0), 0.0)
    mi, mj, mv = g(weights * ii) * inv, g(weights * jj) * inv, g(weights * v) * inv
    cii, cjj = g(weights * ii * ii) * inv - mi * mi, g(weights * jj * jj) * inv - mj * mj
    cij = g(weights * ii * jj) * inv - mi * mj
    civ, cjv = g(weights * ii * v) * inv - mi * mv, g(weights * jj * v) * inv - mj * mv
    a, b, d = cii + ridge * sigma ** 2, cij, cjj + ridge * sigma ** 2
    det = a * d - b * b
    det = np.where(det > 1e-12, det, np.inf)
    gi, gj = (d * civ - b * cjv) / det, (a * cjv - b * civ) / det
    return np.where(ok, mv + gi * (ii - mi) + gj * (jj - mj) + ref, np.nan), gi, gj, w


@pytest.mark.parametrize("sigma", [0.7, 3.06])
def test_the_compiled_footprint_plane_is_scipys_normalised_convolution(sigma: float) -> None:
    """The footprint planes (value, slopes, weight) of the compiled moments are those of scipy's
    Gaussian filters, on a sloping, noisy field with empty cells, an empty block (no plane: NaN)
    and cells of half weight, to within rounding."""
    from daemon.planning.surface import _local_plane

    rng = np.random.default_rng(31)
    ii, jj = np.meshgrid(np.arange(40.0), np.arange(70.0), indexing="ij")
    values = 5.5 + 0.01 * ii - 0.004 * jj + rng.normal(0.0, 0.01, ii.shape)
    weights = np.where(rng.random(ii.shape) < 0.2, 0.0, np.where(rng.random(ii.shape) < 0.3, 0.5, 1.0))
    weights[5:25, 30:60] = 0.0
    got, expected = _local_plane(values, weights, sigma), _local_plane_reference(values, weights, sigma)
    assert np.array_equal(np.isnan(got[0]), np.isnan(expected[0])) and np.isnan(got[0]).any()
    for g, e in zip(got, expected, strict=True):
        f = np.isfinite(e)
        assert np.allclose(g[f], e[f], rtol=1e-9, atol=1e-12)


def _with_points(s: TargetSurface, extra: np.ndarray) -> TargetSurface:
    return TargetSurface(np.vstack([s.points, extra]), s.frame, s.floor_depth, s.boom_station,
                         s.face_station)


def test_returns_floating_alone_in_front_of_the_rock_are_no_obstacle(rock: TargetSurface) -> None:
    """Weak returns' range noise: single points 0.15–0.3 m in front of the rock, in the air, are
    found floating and left out of the clearance cloud; a small object of its own returns the
    same distance in front of the rock (a patch a few centimetres across), and the rock itself,
    are not. With the filter off (offset 0) nothing is left out."""
    rng = np.random.default_rng(3)
    inward = rock.inward_normals()
    pick = rng.choice(len(rock.points), 40, replace=False)
    lone = rock.points[pick] + rng.uniform(0.15, 0.3, (40, 1)) * inward[pick]
    centre = rock.points[pick[0] + 1] + 0.2 * inward[pick[0] + 1]
    patch = centre + rng.normal(0.0, 0.01, (30, 3))
    s = _with_points(rock, np.vstack([lone, patch]))
    n = len(rock.points)
    got = s.floating(0.08, 0.2, 5, 0.05)
    assert got[n:n + 40].mean() >= 0.9  # a lone point may fall in a cell too thin for a median
    assert not got[n + 40:].any() and not got[:n].any()
    cloud, normals = s.clearance_cloud(0.08, 0.2, 5, 0.05)
    assert len(cloud) == len(s.points) - int(got.sum()) and normals.shape == cloud.shape
    assert not s.floating(0.0, 0.2, 5, 0.05).any()
    assert len(s.clearance_cloud()[0]) == len(s.points)


def test_an_obstacle_speck_alone_in_the_air_is_dropped_and_a_cable_is_kept(rock: TargetSurface) -> None:
    """Perception's obstacle points: a dust speck alone in the air (no return within a few
    centimetres) is left out of the clearance cloud; a cable's returns, 3 cm apart along a line
    in front of the rock, and the lining are kept."""
    rng = np.random.default_rng(5)
    centre = rock.frame.point(np.array([10.0]))[0]
    specks = centre + rng.uniform(-1.5, 1.5, (20, 3))
    start = rock.points[100] + 0.3 * rock.inward_normals()[100]
    cable = start + np.linspace(0.0, 1.5, 51)[:, None] * np.array([[1.0, 0.0, 0.0]])
    s = TargetSurface(rock.points, rock.frame, rock.floor_depth, rock.boom_station, rock.face_station,
                      obstacles=np.vstack([specks, cable]))
    got = s.floating_obstacles(0.05)
    assert got[:20].all() and not got[20:].any()
    cloud, _ = s.clearance_cloud(0.08, 0.2, 5, 0.05)
    assert len(cloud) == len(rock.points) + len(cable)
    assert len(s.clearance_cloud()[0]) == len(rock.points) + 20 + len(cable)  # the filter off


def test_an_obstacles_unseen_far_side_and_the_floor_are_kept_clear_of(rock: TargetSurface) -> None:
    """An obstacle seen from a sensor: points behind it along the sensor's rays, up to the
    shadow depth, join the clearance cloud; the floor and the face given as bounds join it with
    their own normals; with the shadow depth 0 only the obstacle."""
    centre = rock.frame.point(np.array([10.0]))[0]
    obstacle = centre + np.array([[0.0, 1.0, 1.0]])
    sensor = centre[None]
    floor = (centre + np.array([[0.0, 0.0, -2.0]]), np.array([[0.0, 0.0, 1.0]]))
    s = TargetSurface(rock.points, rock.frame, rock.floor_depth, rock.boom_station, rock.face_station,
                      obstacles=obstacle, sensors=sensor, bounds=floor)
    cloud, normals = s.clearance_cloud(shadow_m=0.5, shadow_step_m=0.1)
    n = len(rock.points)
    assert np.allclose(cloud[n], floor[0][0]) and np.allclose(normals[n], floor[1][0])
    extra = cloud[n + 1 + len(obstacle):]
    assert len(extra) == 5  # 5 steps of 0.1 m to 0.5 m
    ray = extra - sensor[0]
    assert np.allclose(unit(ray), unit(obstacle[0] - sensor[0]), atol=1e-9)
    beyond = np.linalg.norm(ray, axis=1) - np.linalg.norm(obstacle[0] - sensor[0])
    np.testing.assert_allclose(beyond, 0.1 * np.arange(1, 6), atol=1e-9)
    assert len(s.clearance_cloud(shadow_m=0.0)[0]) == n + 1 + len(obstacle)


def test_a_shadow_another_scan_saw_through_is_free(rock: TargetSurface) -> None:
    """Two sensors 1.5 m apart, 2 m in front of a plate 1.2 m wide: behind the plate's middle
    neither sees, and its shadow is kept there; behind a lone point beside the plate, each
    sensor's shadow is seen by the other (its lines there pass no obstacle) and dropped, but for
    the voxel right behind the point; with one sensor all of it is kept."""
    centre = rock.frame.point(np.array([10.0]))[0]
    side = np.linspace(-0.6, 0.6, 25)
    u, v = np.meshgrid(side, side)
    plate = centre + np.column_stack([u.ravel(), np.full(u.size, 2.0), v.ravel()])
    sensors = centre + np.array([[-0.75, 0.0, 0.0], [0.75, 0.0, 0.0]])
    lone = centre + np.array([[3.0, 1.0, 0.0]])
    s = TargetSurface(rock.points, rock.frame, rock.floor_depth, rock.boom_station, rock.face_station,
                      obstacles=np.vstack([plate, lone]), sensors=sensors)
    cloud, _ = s.clearance_cloud(shadow_m=0.5, shadow_step_m=0.1)
    extra = cloud[len(rock.points) + len(plate) + 1:]
    # right behind the plate's middle (hidden from both): kept
    middle = centre + np.array([0.0, 2.3, 0.0])
    assert np.min(np.linalg.norm(extra - middle, axis=1)) < 0.1
    # behind the lone point the sensors' shadows part: seen past the point by the other sensor,
    # at least half of them go (those within a voxel of the other's line through the point stay:
    # the point's voxel hides them from it)
    near_lone = np.linalg.norm(extra - lone[0], axis=1) < 0.6
    assert near_lone.sum() <= 5  # of 2 × 5
    one = TargetSurface(rock.points, rock.frame, rock.floor_depth, rock.boom_station, rock.face_station,
                        obstacles=np.vstack([plate, lone]), sensors=sensors[:1])
    alone = one.clearance_cloud(shadow_m=0.5, shadow_step_m=0.1)[0][len(rock.points) + len(plate) + 1:]
    assert np.sum(np.linalg.norm(alone - lone[0], axis=1) < 0.6) == 5  # one sensor: all kept


def plain_march(occupied: np.ndarray, origin: np.ndarray, cell: float, sensor: np.ndarray,
                targets: np.ndarray, short_m: float, step_m: float) -> np.ndarray:
    """seen_from's specification, every point of every line looked at (numpy, the same
    arithmetic): the points sensor + f·(target − sensor), f = m·step / length, m = 0 … ⌊(length −
    short) / step⌋, none in an occupied cell (outside the grid is free)."""
    d = targets - sensor
    length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    steps = ((length - short_m) / step_m).astype(np.int64)
    out = np.ones(len(targets), dtype=bool)
    for k in range(len(targets)):
        if steps[k] < 0:
            continue
        f = np.arange(steps[k] + 1) * step_m / max(length[k], 1e-12)
        cells = np.floor((sensor + f[:, None] * d[k] - origin) / cell).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < occupied.shape), axis=1)
        out[k] = not occupied[tuple(cells[inside].T)].any()
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), fill=st.floats(0.0, 0.02), clumps=st.integers(0, 4),
       short=st.sampled_from([0.0, 0.05, 0.3]), step=st.sampled_from([0.05, 0.1, 0.13]))
def test_the_march_that_skips_empty_space_looks_where_the_plain_march_does(
        seed: int, fill: float, clumps: int, short: float, step: float) -> None:
    """Random occupancy (scattered cells and clumps, some empty grids), sensors and targets
    inside and outside the grid (lines that cross it, miss it, start or end beyond it, run
    along an axis or lie in a cell face): the compiled march answers what the plain march of
    every point answers, skipping empty space or not."""
    rng = np.random.default_rng(seed)
    cell = 0.1
    shape = tuple(rng.integers(3, 40, 3))
    occupied = rng.uniform(size=shape) < fill
    for _ in range(clumps):
        c = rng.integers(0, shape)
        occupied[c[0]:c[0] + 3, c[1]:c[1] + 4, c[2]:c[2] + 2] = True
    origin = rng.uniform(-1.0, 1.0, 3)
    size = np.array(shape) * cell
    lo, hi = origin - 0.5 * size, origin + 1.5 * size
    targets = rng.uniform(lo, hi, (300, 3))
    for sensor in (rng.uniform(origin, origin + size), rng.uniform(lo, hi), origin - 0.3):
        axis = targets[:60].copy()
        axis[:, 1:] = sensor[1:]  # lines along x
        faces = targets[60:90].copy()
        faces[:, 2] = origin[2] + cell * 3  # points on a face between cells
        lines = np.vstack([targets, axis, faces, sensor[None]])
        want = plain_march(occupied, origin, cell, sensor, lines, short, step)
        for skip in (True, False):
            got = kernels().seen_from(occupied, origin, cell, sensor, lines, short, step, skip)
            np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("shift", [0, 1, 2])
def test_the_empty_blocks_distance_is_scipys_chessboard_distance(shift: int) -> None:
    """Blocks of 2^shift cells: their chessboard distance (in blocks, capped) to the nearest block
    holding an occupied cell is scipy's chamfer distance transform of the block occupancy."""
    from scipy.ndimage import distance_transform_cdt

    rng = np.random.default_rng(shift)
    occupied = rng.uniform(size=(41, 30, 19)) < 0.002
    got = kernels().empty_blocks(occupied, shift, 6)
    size = 1 << shift
    grid = np.zeros(tuple(np.array(got.shape) * size), dtype=bool)
    grid[:41, :30, :19] = occupied
    blocks = grid.reshape(got.shape[0], size, got.shape[1], size, got.shape[2], size).any(axis=(1, 3, 5))
    assert 0 < blocks.sum() < blocks.size // 4
    np.testing.assert_array_equal(got, np.minimum(distance_transform_cdt(~blocks, metric="chessboard"), 6))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cell=st.sampled_from([0.05, 0.2, 0.5]), offset=st.floats(0.001, 0.3),
       min_points=st.integers(1, 8), steel=st.floats(0.0, 0.5))
def test_the_compiled_median_rule_is_the_sorted_cells_median(rock: TargetSurface, seed: int, cell: float,
                                                             offset: float, min_points: int, steel: float) -> None:
    """The median rule of floating returns on the rough rock with returns strewn in front of it
    and some points steel (left out of the medians): the points numpy flags by sorting the rock
    by (cell, radius) and reading each cell's lower median, no other."""
    rng = np.random.default_rng(seed)
    inward = rock.inward_normals()
    pick = rng.choice(len(rock.points), 400, replace=False)
    front = rock.points[pick] + rng.uniform(0.0, 0.4, (400, 1)) * inward[pick]
    pts = np.vstack([rock.points, front])
    s = TargetSurface(pts, rock.frame, rock.floor_depth, rock.boom_station, rock.face_station,
                      steel=rng.uniform(size=len(pts)) < steel)
    assert s.steel is not None
    idx = np.flatnonzero(~s.steel)
    r = s.radius[idx]
    arc = s.angle[idx] * float(np.median(r))
    key = np.floor(s.station[idx] / cell).astype(np.int64) * (1 << 32) + np.floor(arc / cell).astype(np.int64)
    order = np.lexsort((r, key))
    k = key[order]
    start = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
    count = np.diff(np.append(start, len(k)))
    group = np.repeat(np.arange(len(start)), count)
    want = np.zeros(len(pts), dtype=bool)
    want[idx[order]] = (count[group] >= min_points) & (r[order][start + (count - 1) // 2][group] - r[order] > offset)
    got = s._in_front(offset, cell, min_points)
    np.testing.assert_array_equal(got, want)
    assert offset > 0.1 or min_points > 4 or got.any()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 4000), cell=st.sampled_from([0.02, 0.05, 0.3]),
       lattice=st.booleans())
def test_the_compiled_isolation_is_the_sorted_voxels_count(seed: int, n: int, cell: float, lattice: bool) -> None:
    """Points alone in their 27 voxels, on random clouds (on a lattice: many points on voxel
    faces and sharing voxels): the candidates numpy finds by counting the points of each voxel
    (np.unique) and looking up the 27 round each candidate's (searchsorted), no other."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1.0, 1.0, (n, 3)) * rng.uniform(0.1, 3.0)
    if lattice:
        pts = np.round(pts / cell) * cell
    cand = rng.choice(n, min(n, 500), replace=False)
    vox = np.floor(pts / cell).astype(np.int64)
    vox -= vox.min(axis=0) - 1
    span = vox.max(axis=0) + 2
    keys = (vox[:, 0] * span[1] + vox[:, 1]) * span[2] + vox[:, 2]
    uniq, counts = np.unique(keys, return_counts=True)
    step = np.array([(a * span[1] + b) * span[2] + c for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
    around = keys[cand][:, None] + step[None, :]
    at = np.clip(np.searchsorted(uniq, around), 0, len(uniq) - 1)
    want = np.where(uniq[at] == around, counts[at], 0).sum(axis=1) == 1
    np.testing.assert_array_equal(_alone(pts, cand, cell), want)


@pytest.fixture(scope="module")
def holed(rock: TargetSurface) -> tuple[TargetSurface, np.ndarray]:
    """The rock with a 1 m × 1.5 m patch no ray reached (as behind the duct), and that patch."""
    hole = (np.abs(rock.station - 10.0) < 0.5) & (np.abs(rock.angle - 1.2) < 0.75 / 5.6)
    return rock.select(~hole), hole


def test_lining_no_ray_reached_is_filled_in_front_of_the_rock(rock: TargetSurface,
                                                             holed: tuple[TargetSurface, np.ndarray]) -> None:
    """A patch of the lining without returns gets clearance points over it (every point of the
    patch more than 0.3 m in from its edge within 0.1 m of one), none more than half the link
    clearance behind the true rock there (the rough rock bulging between the returns round it)
    and none more than the largest bulge (0.3 m) in front of it; the seen rock, 3 cm apart, gets
    none."""
    seen, hole = holed
    assert len(rock.clearance_cloud(unseen_cell_m=0.1, unseen_gap_m=0.2)[0]) == len(rock.points)
    cloud, normals = seen.clearance_cloud(unseen_cell_m=0.1, unseen_gap_m=0.2)
    fill, fill_n = cloud[len(seen.points):], normals[len(seen.points):]
    assert len(fill) > 20
    s, th, r = rock.frame.coords(fill)
    a = np.where(th <= -np.pi / 2, th + 2 * np.pi, th)
    assert np.all(np.abs(s - 10.0) < 0.5) and np.all(np.abs(a - 1.2) < 0.75 / 5.6)
    # the true rock's radius at each fill point: the nearest hidden return (stations and arc)
    hid = np.column_stack([rock.station[hole], rock.angle[hole] * 5.6])
    near = np.argmin(np.linalg.norm(hid[None] - np.column_stack([s, a * 5.6])[:, None], axis=2), axis=1)
    depth = rock.radius[hole][near] - r  # how far in front of the rock
    assert depth.min() > -0.05 and depth.max() < 0.3
    # the patch 0.3 m in from its edge (a gap up to 0.2 m from the seen rock is left: narrower gaps
    # need no fill)
    inner = hid[(np.abs(rock.station[hole] - 10.0) < 0.2) & (np.abs(rock.angle[hole] - 1.2) * 5.6 < 0.45)]
    gap = np.min(np.linalg.norm(inner[:, None] - np.column_stack([s, a * 5.6])[None], axis=2), axis=1)
    assert gap.max() < 0.1
    assert np.all(np.einsum("ij,ij->i", fill_n, rock.frame.point(s) - fill) > 0)  # towards the centreline


def test_a_link_behind_unseen_rock_is_behind_the_fill(cfg: Config, rock: TargetSurface,
                                                      holed: tuple[TargetSurface, np.ndarray]) -> None:
    """A point 0.3 m behind the rock in the middle of the unseen patch: with the fill it lies
    behind the cloud (a negative gap: the check fails); without, no cloud point is within the
    search bound and it counts as clear."""
    seen, _ = holed
    tc = cfg.spray.trajectory
    x = rock.frame.point(np.array([10.0]), np.array([1.2]), np.array([float(np.median(rock.radius)) + 0.3]))
    with_fill = Obstacles(*seen.clearance_cloud(unseen_cell_m=0.1, unseen_gap_m=0.2), tc)
    without = Obstacles(*seen.clearance_cloud(), tc)
    assert with_fill._gaps(x[None])[1][0, 0] < -0.1
    assert without._gaps(x[None])[1][0, 0] == without.bound


def test_a_sparsely_seen_wall_and_the_floor_get_no_fill(rock: TargetSurface) -> None:
    """Returns 0.15 m apart (a far wall): narrower gaps than unseen_gap_m, no fill; and a wall
    foot unseen from the floor up to 1.5 m is filled only from 0.5 m over the floor up."""
    cell = np.floor(np.column_stack([rock.station, rock.angle * 5.6]) / 0.15).astype(np.int64)
    _, first = np.unique(cell, axis=0, return_index=True)
    sparse = rock.select(np.isin(np.arange(len(rock.points)), first))
    assert len(sparse.clearance_cloud(unseen_cell_m=0.1, unseen_gap_m=0.2)[0]) == len(sparse.points)
    foot = (np.abs(rock.station - 10.0) < 0.5) & (rock.height < 1.5) & (rock.angle < np.pi / 2)
    seen = rock.select(~foot)
    cloud, _ = seen.clearance_cloud(unseen_cell_m=0.1, unseen_gap_m=0.2)
    fill = cloud[len(seen.points):]
    s, th, r = rock.frame.coords(fill)
    h = r * np.sin(th) + rock.floor_depth
    assert h.min() > 0.5 and h.max() < 1.5 and np.all(np.abs(s - 10.0) < 0.5)
    assert h.min() < 0.7  # down to the wall foot's limit


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 2000), st.integers(1, 50), st.integers(0, 2**31 - 1))
def test_the_compiled_least_per_cell_is_numpys_minimum_at(n: int, cells: int, seed: int) -> None:
    """The innermost return per cell: np.minimum.at from inf, exactly."""
    rng = np.random.default_rng(seed)
    cell = rng.integers(0, cells, n)
    values = rng.normal(5.0, 1.0, n)
    ref = np.full(cells, np.inf)
    np.minimum.at(ref, cell, values)
    np.testing.assert_array_equal(kernels().least_per_cell(cell, values, cells), ref)


def test_a_link_behind_unseen_rock_next_to_the_seen_edge_is_behind_the_fill(
        cfg: Config, rock: TargetSurface, holed: tuple[TargetSurface, np.ndarray]) -> None:
    """0.2 m into the unseen patch from its edge, within twice the gap of the seen rock, a point
    0.2 m behind the rock: the patch is filled up to its edge, so the point is behind the fill
    (a fill of the patch's core alone left it 0.3 m clear)."""
    seen, _ = holed
    x = rock.frame.point(np.array([9.7]), np.array([1.2]), np.array([float(np.median(rock.radius)) + 0.2]))
    obst = Obstacles(*seen.clearance_cloud(unseen_cell_m=0.1, unseen_gap_m=0.2), cfg.spray.trajectory)
    assert obst._gaps(x[None])[1][0, 0] < -0.1


@pytest.mark.parametrize("station", [9.55, 9.6, 9.65, 9.7, 9.8])
@pytest.mark.parametrize("behind", [0.09, 0.19, 0.29])
def test_every_point_behind_the_unseen_rock_is_behind_the_fill(
        cfg: Config, rock: TargetSurface, holed: tuple[TargetSurface, np.ndarray], station: float,
        behind: float) -> None:
    """From the patch's edge (9.5 m) inwards, points 0.09–0.29 m behind the true rock read behind
    the cloud (negative gaps), as they do on the fully seen rock; with the fill 5 cm in front of
    the rock, 0.1 m in from the edge, 0.09 m behind it read 0.16 m clear."""
    seen, _ = holed
    near = (np.abs(rock.station - station) < 0.03) & (np.abs(rock.angle - 1.2) * 5.6 < 0.03)
    x = rock.frame.point(np.array([station]), np.array([1.2]), np.array([float(rock.radius[near].mean()) + behind]))
    obst = Obstacles(*seen.clearance_cloud(unseen_cell_m=0.1, unseen_gap_m=0.2), cfg.spray.trajectory)
    assert obst._gaps(x[None])[1][0, 0] < 0.0

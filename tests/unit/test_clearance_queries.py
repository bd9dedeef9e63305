"""RockCloud.nearest (daemon/kinematics/clearance.py: the occupancy screen, then the compiled
search over columns of cells) answers exactly what a k-d tree's bounded query does: the same
distance (to rounding), inf and len(points) beyond the bound, and the same index where the nearest
point is unique (of tied points, one of them)."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from daemon.kinematics import clearance
from daemon.kinematics.clearance import RockCloud


def assert_as_tree(rock: RockCloud, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cloud's answer for queries q equals the tree's; returns it."""
    d, idx = rock.nearest(q)
    ref_d, ref_i = cKDTree(rock.points).query(q, distance_upper_bound=rock.bound)
    far = np.isinf(ref_d)
    np.testing.assert_array_equal(np.isinf(d), far)
    np.testing.assert_array_equal(idx[far], len(rock.points))
    np.testing.assert_allclose(d[~far], ref_d[~far], rtol=1e-12, atol=0.0)
    # another index only for a point as near (a tie)
    other = ~far & (idx != ref_i)
    got = np.linalg.norm(rock.points[idx[other]] - q[other], axis=1)
    np.testing.assert_allclose(got, ref_d[other], rtol=1e-12, atol=1e-15)
    return d, idx


def cloud(points: np.ndarray, voxel: float, bound: float) -> RockCloud:
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    return RockCloud(points, normals, voxel, bound)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 400), bound=st.sampled_from([0.05, 0.3, 0.5, 1.7]),
       lattice=st.booleans(), voxel=st.sampled_from([0.002, 0.01, 0.2]))
def test_random_clouds_answer_as_the_tree(seed: int, n: int, bound: float, lattice: bool, voxel: float) -> None:
    """Clouds of 1–400 points, scattered or on a 0.1 m lattice (many queries then tie between
    points), thinned finely or coarsely (search cells of a third of the bound, or of 2.5 voxels,
    larger than the bound); queries near the rock, far beyond the bound, outside the grid and at
    rock points."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1.0, 1.0, (n, 3))
    if lattice:
        pts = np.round(pts, 1)
    rock = cloud(pts, voxel, bound)
    q = np.vstack([rng.uniform(-1.5, 1.5, (300, 3)),
                   np.round(rng.uniform(-1.2, 1.2, (100, 3)) * 20) / 20,  # on the lattice's midpoints
                   rng.uniform(-40.0, 40.0, (50, 3)),  # mostly outside the grid
                   rock.points[rng.integers(0, len(rock.points), 20)]])
    d, _ = assert_as_tree(rock, q)
    assert (d[-20:] == 0.0).all()


def test_a_query_at_a_rock_point_finds_that_point() -> None:
    """Queries exactly at rock points: distance 0, and that point's index."""
    rng = np.random.default_rng(3)
    rock = cloud(rng.uniform(0.0, 2.0, (2000, 3)), 0.02, 0.5)
    d, idx = assert_as_tree(rock, rock.points.copy())
    assert (d == 0.0).all() and (idx == np.arange(len(rock.points))).all()


def test_a_single_point_cloud() -> None:
    """One rock point: within the bound its distance and index 0, beyond it inf and 1, at the
    point itself 0."""
    rock = cloud(np.array([[1.0, 2.0, 3.0]]), 0.05, 0.5)
    q = np.array([[1.0, 2.0, 3.0], [1.3, 2.0, 3.0], [1.0, 2.0, 3.6], [1.2, 2.2, 3.2], [50.0, 0.0, 0.0]])
    d, idx = assert_as_tree(rock, q)
    np.testing.assert_allclose(d[:2], [0.0, 0.3], rtol=1e-12)
    assert list(idx) == [0, 0, 1, 0, 1] and np.isinf(d[2]) and np.isinf(d[4])


def test_duplicate_points_are_thinned_and_still_answer_as_the_tree() -> None:
    """A cloud given every point three times holds each once and answers as its tree."""
    rng = np.random.default_rng(8)
    pts = rng.uniform(0.0, 1.0, (300, 3))
    rock = cloud(np.vstack([pts, pts, pts]), 0.001, 0.3)
    assert len(rock.points) == 300
    assert_as_tree(rock, rng.uniform(-0.5, 1.5, (3000, 3)))


def test_queries_at_the_bound_exactly() -> None:
    """A query exactly the bound from its only rock point, along an axis and along a diagonal
    whose squared length rounds: the same side of the bound as the tree."""
    rock = cloud(np.array([[0.0, 0.0, 0.0]]), 0.05, 0.5)
    s = 0.5 / np.sqrt(3.0)
    q = np.array([[0.5, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.5], [s, s, s], [-s, s, -s],
                  [np.nextafter(0.5, 0.0), 0.0, 0.0]])
    assert_as_tree(rock, q)


def test_large_batches_on_two_threads_answer_as_small_ones() -> None:
    """A tunnel-like shell: a batch large enough to be split over two threads, and the same
    queries a few at a time, both as the tree; also a subset of the cloud with another bound
    (sharing the occupancy grid) and a bound beyond the grid's padding."""
    rng = np.random.default_rng(5)
    a = rng.uniform(0.0, 2.0 * np.pi, 20000)
    s = rng.uniform(0.0, 5.0, 20000)
    shell = np.column_stack([s, 4.0 * np.cos(a), 4.0 * np.sin(a)])
    rock = RockCloud(shell, -shell * [0.0, 1.0, 1.0], 0.05, 0.5)
    q = np.vstack([shell[:8000] * [1.0, 0.9, 0.9] + rng.normal(0.0, 0.05, (8000, 3)),
                   rng.uniform([-1.0, -5.0, -5.0], [6.0, 5.0, 5.0], (8000, 3))])
    for r in (rock, rock.subset(0.1, 0.8), rock.subset(0.1, 2.5)):
        big, _ = assert_as_tree(r, q)
        cand = clearance._screen()(q, r.origin, 1.0 / clearance._CELL_M, r._last, r._strides, r._near_flat)
        assert len(cand) > 2 * clearance._PARALLEL_QUERIES  # the split is taken
        small = np.concatenate([r.nearest(q[k:k + 37])[0] for k in range(0, len(q), 37)])
        np.testing.assert_array_equal(big, small)


def test_a_large_batch_with_the_second_thread_busy_is_answered_whole() -> None:
    """While the search's second thread is held by another task, a large batch's second half is
    searched on the caller's thread: every query is still answered, as the tree does."""
    rng = np.random.default_rng(4)
    pts = rng.uniform(0.0, 3.0, (20000, 3))
    rock = cloud(pts, 0.02, 0.5)
    q = rng.uniform(0.0, 3.0, (3 * clearance._PARALLEL_QUERIES, 3))
    gate = threading.Event()
    held = clearance._pool().submit(gate.wait)
    try:
        d, _ = assert_as_tree(rock, q)
    finally:
        gate.set()
        held.result()
    assert np.isfinite(d).all()


def test_a_small_bound_on_a_wide_cloud_answers_as_the_tree() -> None:
    """A 1 cm bound over a 20 m cloud would need 10¹¹ cells of a third of it: the cells grow and
    the answer is still the tree's."""
    rng = np.random.default_rng(2)
    pts = np.vstack([rng.uniform(0.0, 20.0, (3000, 3)), [[0.0, 0.0, 0.0], [20.0, 20.0, 20.0]]])
    rock = cloud(pts, 0.001, 0.01)
    assert rock._search_args[1] > 0.01 / 3
    q = np.vstack([rock.points + rng.normal(0.0, 0.006, rock.points.shape), rng.uniform(0.0, 20.0, (2000, 3))])
    d, _ = assert_as_tree(rock, q)
    assert np.isfinite(d).sum() > 1000


def test_a_bound_that_is_not_positive_or_too_large_is_an_error() -> None:
    """A zero, negative, NaN, infinite or too large (beyond the dilation's 16-bit sums) search
    bound is refused with a message naming it."""
    for bad in (0.0, -0.5, float("nan"), float("inf"), clearance._MAX_BOUND_M * 1.01):
        with pytest.raises(ValueError, match="search bound"):
            cloud(np.zeros((1, 3)), 0.05, bad)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 3000), voxel=st.sampled_from([0.01, 0.05, 0.1, 0.3]),
       scale=st.sampled_from([0.2, 2.0, 6.0]), lattice=st.booleans())
def test_the_compiled_build_is_the_numpy_formulation(seed: int, n: int, voxel: float, scale: float,
                                                      lattice: bool) -> None:
    """Thinning, search cells and occupancy grid as numpy's sorts define them, on clouds with
    many points per voxel (and points on voxel faces): the first point of each voxel in order of
    the voxels' linear key (np.unique's first index), unit normals as np.linalg.norm scales
    them, the points in a stable argsort of their search cells with each cell's start, and the
    occupied grid cells as np.unique's rows."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-scale, scale, (n, 3))
    if lattice:
        pts = np.round(pts / voxel) * voxel
    nrm = rng.normal(size=(n, 3)) * rng.uniform(0.01, 100.0, (n, 1))
    rock = RockCloud(pts, nrm, voxel, 0.5)
    cell = np.floor(pts / voxel).astype(np.int64)
    cell -= cell.min(axis=0)
    span = cell.max(axis=0) + 1
    _, first = np.unique((cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2], return_index=True)
    np.testing.assert_array_equal(rock.points, pts[first])
    np.testing.assert_array_equal(rock.normals, nrm[first] / np.linalg.norm(nrm[first], axis=1, keepdims=True))
    base, h, dims, start, ordered, order = rock._search_args[:6]
    np.testing.assert_array_equal(base, rock.points.min(axis=0))
    cells = np.minimum(np.floor((rock.points - base) / h).astype(np.int64), dims - 1)
    flat = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    np.testing.assert_array_equal(order, np.argsort(flat, kind="stable"))
    np.testing.assert_array_equal(ordered, rock.points[order])
    counts = np.bincount(flat, minlength=int(np.prod(dims)))
    np.testing.assert_array_equal(start, np.concatenate([[0], np.cumsum(counts)]))
    origin, shape, occupied, pad = rock.grid
    grid_cells = np.floor((rock.points - origin) / clearance._CELL_M).astype(np.int64)
    np.testing.assert_array_equal(shape, grid_cells.max(axis=0) + pad + 1)
    np.testing.assert_array_equal(occupied, np.unique(grid_cells, axis=0))


def test_a_cloud_that_is_not_finite_or_has_a_zero_normal_is_an_error() -> None:
    """A NaN or infinite coordinate of a point or a normal, or a zero normal, is refused with a
    message naming it (a non-finite value first, wherever the zero normal is)."""
    pts, nrm = np.zeros((4, 3)), np.tile([0.0, 0.0, 1.0], (4, 1))
    for arr, value in ((pts, np.nan), (nrm, np.inf)):
        bad = arr.copy()
        bad[3, 1] = value
        args = (bad, nrm) if arr is pts else (pts, bad)
        with pytest.raises(ValueError, match="finite"):
            RockCloud(*args, 0.05, 0.5)
    zero = nrm.copy()
    zero[0] = 0.0
    with pytest.raises(ValueError, match="zero vector"):
        RockCloud(pts, zero, 0.05, 0.5)
    worse = pts.copy()
    worse[3, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        RockCloud(worse, zero, 0.05, 0.5)

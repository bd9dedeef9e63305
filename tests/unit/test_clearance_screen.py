"""The rock screen's ball of cells (daemon/kinematics/clearance.py): no cell that can hold a point
within the bound of a rock point is left out, and the box's far corners are; the compiled
separable dilation is scipy's binary dilation by that ball; a subset with the same ball shares
its superset's dilation and screens exactly as one dilated afresh."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import binary_dilation

from daemon.kinematics import clearance
from daemon.kinematics.clearance import RockCloud, _ball
from daemon.kinematics.clearance_jit import dilate_ball


def ball_element(bound: float) -> np.ndarray:
    """The ball as a structuring element, from the per-column reach along z written out in
    floating point (|dz| − 1 within the room the column's gaps leave), independently of _ball's
    integer sums."""
    h = clearance._CELL_M
    r = int(np.floor(bound / h)) + 1
    gap = np.maximum(np.arange(r + 1) - 1, 0) ** 2
    room = (bound / h) ** 2 * (1.0 + 1e-9) - (gap[:, None] + gap[None, :])
    reach = np.where(room >= 0.0, 1 + np.floor(np.sqrt(np.maximum(room, 0.0))), -1)
    d = np.abs(np.arange(-r, r + 1))
    return d[None, None, :] <= reach[d][:, d][:, :, None]


@pytest.mark.parametrize("bound", [0.05, 0.1, 0.25, 0.5, 0.83])
def test_every_cell_offset_within_the_bound_is_in_the_ball(bound: float) -> None:
    """Pairs of points less than the bound apart, anywhere in their cells: the second's cell is
    within the ball of the first's (column reach at |dx|, |dy| covers |dz|)."""
    h = clearance._CELL_M
    rng = np.random.default_rng(11)
    a = rng.uniform(0.0, 3.0, (200000, 3))
    d = rng.normal(size=a.shape)
    radius = bound * rng.uniform(0.0, 1.0, (len(a), 1)) ** (1 / 3)  # uniform in the ball
    b = a + d / np.linalg.norm(d, axis=1, keepdims=True) * radius
    off = np.abs(np.floor(b / h).astype(np.int64) - np.floor(a / h).astype(np.int64))
    cost, limit = _ball(bound)
    assert off.max() < len(cost)
    assert (cost[off].sum(axis=1) <= limit).all()
    # beyond a cell or two the ball is smaller than the box of the same reach: its corner is out
    r = len(cost) - 1
    assert 3 * cost[r] > limit or bound < 2 * h


def test_the_screen_passes_fewer_queries_to_the_tree_than_the_box_and_drops_none() -> None:
    """On a tunnel-like shell: every query with rock within the bound is a candidate, and fewer
    are candidates than a box dilation of the same reach passes."""
    from scipy.ndimage import maximum_filter

    from daemon.kinematics.clearance_jit import near_points

    rng = np.random.default_rng(5)
    a = rng.uniform(0.0, 2.0 * np.pi, 30000)
    s = rng.uniform(0.0, 6.0, 30000)
    shell = np.column_stack([s, 4.0 * np.cos(a), 4.0 * np.sin(a)])
    rock = RockCloud(shell, -shell * [0.0, 1.0, 1.0], 0.05, 0.5)
    q = rng.uniform([-1.0, -5.0, -5.0], [7.0, 5.0, 5.0], (40000, 3))
    cand = near_points(q, rock.origin, 1.0 / clearance._CELL_M, rock._last, rock._strides, rock._near_flat)
    d, _ = rock.tree.query(q, distance_upper_bound=rock.bound)
    within = np.flatnonzero(np.isfinite(d))
    assert within.size > 2000 and np.isin(within, cand).all()
    occupied = np.zeros(rock.near.shape, dtype=np.uint8)
    occupied[tuple(rock.grid[2].T)] = 1
    box = maximum_filter(occupied, size=2 * (len(_ball(rock.bound)[0]) - 1) + 1).view(bool).ravel()
    boxed = near_points(q, rock.origin, 1.0 / clearance._CELL_M, rock._last, rock._strides, box)
    assert np.isin(cand, boxed).all() and len(cand) < 0.9 * len(boxed)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), bound=st.floats(0.05, 0.9), fill=st.floats(0.0005, 0.05),
       dims=st.tuples(st.integers(1, 14), st.integers(1, 14), st.integers(1, 30)))
def test_the_compiled_dilation_is_scipys_binary_dilation_by_the_ball(
        seed: int, bound: float, fill: float, dims: tuple[int, int, int]) -> None:
    """Random occupancy (a few cells to a few per cent, clumps included), the interior of a grid
    padded beyond the ball's reach: the compiled separable dilation marks exactly the cells
    scipy's binary dilation by the ball marks."""
    cost, limit = _ball(bound)
    pad = len(cost) + 1
    shape = np.array(dims) + 2 * pad
    rng = np.random.default_rng(seed)
    occ = np.zeros(tuple(shape), dtype=bool)
    inner = rng.uniform(size=dims) < fill
    inner[tuple(rng.integers(0, dims))] = True  # at least one
    occ[pad:-pad, pad:-pad, pad:-pad] = inner
    cells = np.argwhere(occ).astype(np.int64)
    got = dilate_ball(cells, shape.astype(np.int64), cost, limit)
    want = binary_dilation(occ, structure=ball_element(bound))
    np.testing.assert_array_equal(got, want)


def test_a_subset_with_the_same_ball_shares_the_dilation_and_screens_exactly() -> None:
    """The IK goal's subset (10 cm voxels, the same 0.5 m bound) reuses its superset's dilated
    grid, which is the subset's own dilation computed afresh; with another bound it dilates
    its own (a larger ball: more cells)."""
    rng = np.random.default_rng(3)
    a = rng.uniform(0.0, 2.0 * np.pi, 20000)
    s = rng.uniform(0.0, 5.0, 20000)
    shell = np.column_stack([s, 4.0 * np.cos(a), 4.0 * np.sin(a)])
    rock = RockCloud(shell, -shell * [0.0, 1.0, 1.0], 0.05, 0.5)
    sub = rock.subset(0.1, 0.5)
    assert sub.near is rock.near
    fresh = RockCloud(sub.points, sub.normals, 0.1, 0.5, rock.grid)
    assert fresh.near is not rock.near
    np.testing.assert_array_equal(fresh.near, sub.near)
    wider = rock.subset(0.1, 0.8)
    assert wider.near is not rock.near and wider.near.sum() > rock.near.sum()
    np.testing.assert_array_equal(wider.near, RockCloud(sub.points, sub.normals, 0.1, 0.8, rock.grid).near)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_dilation_at_the_largest_bound_stays_within_its_16_bits(axis: int) -> None:
    """At the largest search bound the ball's sums of squared gaps come nearest the kernel's 16
    bits: along a line of cells from one occupied cell, exactly those whose gap² is within the
    limit are marked (a sum that wrapped round would mark cells beyond the ball)."""
    cost, limit = _ball(clearance._MAX_BOUND_M)
    shape = np.ones(3, dtype=np.int64)
    shape[axis] = len(cost) + 40
    got = dilate_ball(np.zeros((1, 3), dtype=np.int64), shape, cost, limit).ravel()
    d = np.arange(shape[axis])
    want = np.zeros(len(d), dtype=bool)
    want[:len(cost)] = cost <= limit
    np.testing.assert_array_equal(got, want)
    assert want.sum() == len(cost) and len(cost) > 150

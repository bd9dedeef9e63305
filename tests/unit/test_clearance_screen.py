"""The rock screen's ball of cells (daemon/kinematics/clearance.py): no cell that can hold a point
within the bound of a rock point is left out, and the box's far corners are."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.kinematics import clearance
from daemon.kinematics.clearance import RockCloud, _ball_reach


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
    reach = _ball_reach(bound)
    assert off[:, :2].max() < len(reach)
    assert (off[:, 2] <= reach[off[:, 0], off[:, 1]]).all()
    # beyond a cell or two the ball is smaller than the box of the same reach: its corner is out
    r = len(reach) - 1
    assert reach[r, r] < r or bound < 2 * h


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
    box = maximum_filter(occupied, size=2 * (len(_ball_reach(rock.bound)) - 1) + 1).view(bool).ravel()
    boxed = near_points(q, rock.origin, 1.0 / clearance._CELL_M, rock._last, rock._strides, box)
    assert np.isin(cand, boxed).all() and len(cand) < 0.9 * len(boxed)

"""The clearance check's look at a posture (daemon/planning/trajectory.py Obstacles): a thin
object across a link between two of its samples is seen."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.geometry import unit
from daemon.planning.trajectory import Obstacles


@pytest.mark.parametrize("off", [0.06, 0.09])
def test_a_cable_across_a_link_between_two_samples_fails_the_check(cfg: Config, chain: Chain, off: float) -> None:
    """A cable (a line of cloud points) crossing the main boom half-way between two link
    samples, ``off`` from it: the samples are farther than the link clearance from it, the link
    is not. The check says so, names the link and measures the gap to within a few mm; looked
    at only at the samples (pieces as long as the samples' spacing) it would pass."""
    tc = cfg.spray.trajectory
    q = chain.mid[None].copy()
    obst = Obstacles(np.zeros((1, 3)) + 100.0, np.array([[0.0, 0.0, 1.0]]), tc)
    pts = obst._sampler(chain)(q)[:, 0]  # (S, 3)
    seg = obst._sampler(chain).seg
    # the longest piece between consecutive samples on one segment
    same = seg[1:] == seg[:-1]
    ell = np.where(same, np.linalg.norm(np.diff(pts, axis=0), axis=1), 0.0)
    k = int(np.argmax(ell))
    assert ell[k] > 0.2
    a, b = pts[k], pts[k + 1]
    along = unit(b - a)
    side = unit(np.cross(along, [0.0, 0.0, 1.0]))
    across = np.cross(along, side)
    mid = 0.5 * (a + b) + off * side
    cable = mid + np.linspace(-0.3, 0.3, 61)[:, None] * across
    normals = np.tile(-side, (len(cable), 1))  # facing the link: it is in front, not behind
    samples_gap = np.min(np.linalg.norm(pts[:, None] - cable[None], axis=2))
    assert samples_gap > tc.link_clearance_m  # the samples alone keep the clearance
    seen = Obstacles(cable, normals, tc)
    clear, reason = seen.check(chain, q)
    assert not clear[0] and chain.links[seg[k + 1]].name in (reason[0] or "")
    _, gap, _ = seen.margins(chain, q)
    # the cloud is thinned to a point per voxel: the link's true gap to what is kept of the cable
    dense = a + np.linspace(0.0, 1.0, 2001)[:, None] * (b - a)
    true = np.min(np.linalg.norm(dense[:, None] - seen.rock.points[None], axis=2))
    assert off - 1e-9 <= true < tc.link_clearance_m
    assert true - 1e-6 <= gap[0] <= np.hypot(true, 0.5 * tc.link_piece_m) + 1e-9
    coarse = Obstacles(cable, normals, tc.model_copy(update={"link_piece_m": float(ell[k]) + 0.01}))
    assert coarse.check(chain, q)[0][0]


def test_the_gap_of_a_point_passing_behind_the_rock_and_out_of_the_bound_has_no_jumps(cfg: Config) -> None:
    """A point moved in 1 mm steps past a rock point (normal up): from in front of it, round
    its side, under it (behind: the gap goes negative) and on out past the search bound. Its
    gap changes gradually everywhere (no step larger than a few mm), is −distance well behind,
    +distance in front, and the bound beyond it."""
    tc = cfg.spray.trajectory
    obst = Obstacles(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), tc)
    # a half circle of radius 0.3 m from above the point round to below it, then straight down
    angle = np.linspace(0.0, np.pi, 943)
    arc = 0.3 * np.column_stack([np.sin(angle), np.zeros_like(angle), np.cos(angle)])
    down = np.column_stack([np.zeros(400), np.zeros(400), -0.3 - 0.001 * np.arange(1, 401)])
    x = np.vstack([arc, down])
    d, gap = (a[0] for a in obst._gaps(x[None])[:2])
    step = np.linalg.norm(np.diff(x, axis=0), axis=1)
    assert step.max() < 0.0011
    assert np.max(np.abs(np.diff(gap))) < 12 * 0.0011
    np.testing.assert_allclose(gap[0], 0.3)  # straight above: in front
    np.testing.assert_allclose(gap[len(arc) - 1], -0.3)  # straight below: behind
    assert np.isinf(d[-1]) and gap[-1] == obst.bound  # beyond the bound: clear

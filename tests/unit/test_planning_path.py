"""The paper's planner: cutting planes, mutually nearest pairs on the middle planes, arcs 1 m in
along the normal, evenly spaced, right to left and serpentine."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from daemon.config import Config
from daemon.kinematics.geometry import angle_between
from daemon.planning.path import assemble, plan_path, slice_arcs
from daemon.planning.slicing import arc_stations, spray_points
from daemon.planning.sources import surface_from_truth
from daemon.planning.surface import LocalSurface, SurfaceGrid, TargetSurface, build_grid, lining_angle
from drivers.sim.world import World
from tests.unit.test_planning_scene import spray, world


@pytest.fixture(scope="module")
def smooth(cfg: Config) -> World:
    return world(cfg, rough=False)


@pytest.fixture(scope="module")
def rough(cfg: Config) -> World:
    return world(cfg, rough=True)


def _setup(w: World, cfg: Config, lo: float = 9.0, hi: float = 10.0
           ) -> tuple[TargetSurface, np.ndarray, list[np.ndarray], SurfaceGrid, LocalSurface]:
    assert w.truth is not None
    surf = surface_from_truth(w.truth, (lo - 0.8, hi + 0.8), 0.031)
    mid = arc_stations(lo, hi, 0.33, 0.05)
    grid = build_grid(surf, (lo - 0.8, hi + 0.8), 0.05, 0.03, 0.153)
    return surf, mid, spray_points(surf, mid, 0.33), grid, LocalSurface(surf.points, 0.03)


@settings(max_examples=40, deadline=None)
@given(start=st.floats(0, 20), length=st.floats(0.1, 10), spacing=st.floats(0.1, 0.8),
       margin=st.floats(0, 0.5))
def test_arc_stations_are_even_centred_and_cover_the_section(start: float, length: float,
                                                             spacing: float, margin: float) -> None:
    m = arc_stations(start, start + length, spacing, margin)
    assert np.allclose(np.diff(m), spacing)
    assert m[0] <= start - margin + 1e-9 and m[-1] >= start + length + margin - 1e-9
    assert (m[0] + m[-1]) / 2 == pytest.approx(start + length / 2)
    assert m[-1] - m[0] < length + 2 * margin + spacing + 1e-9


def test_spray_points_lie_on_the_middle_planes_and_on_the_surface(smooth: World, cfg: Config) -> None:
    surf, mid, pts, _, _ = _setup(smooth, cfg)
    assert smooth.truth is not None
    for m, p in zip(mid, pts, strict=True):
        assert len(p) > 200
        s, th, r = surf.frame.coords(p)
        assert np.max(np.abs(s - m)) < 1e-9  # on the plane ⟂ the axis at the middle station
        # joining lines of neighbours 3 cm apart: within a millimetre of the smooth rock
        assert np.max(np.abs(r - smooth.truth.rock_radius(s, lining_angle(th)))) < 0.002


def test_mutual_pairs_are_not_every_pair(smooth: World, cfg: Config) -> None:
    """Each point of the two slices takes part in at most one pair."""
    surf, mid, pts, _, _ = _setup(smooth, cfg)
    near = np.abs(surf.station - mid[1]) < 0.33
    assert len(pts[1]) < near.sum() / 2


def test_arcs_stand_off_along_the_axis_evenly_spaced_right_to_left(smooth: World, cfg: Config) -> None:
    surf, mid, pts, grid, local = _setup(smooth, cfg)
    pc = cfg.spray.path
    path = plan_path(pts, mid, grid, local, pc, 0.33)
    assert len(path.arcs) == len(mid)
    for k, arc in enumerate(path.arcs):
        gaps = np.linalg.norm(np.diff(arc.positions, axis=0), axis=1)
        assert gaps.max() <= pc.point_spacing_m + 1e-9 and gaps.min() > 0.8 * pc.point_spacing_m
        assert np.allclose(np.linalg.norm(arc.directions, axis=1), 1.0)
        standoff = np.einsum("ij,ij->i", arc.surface - arc.positions, arc.directions)
        assert np.allclose(standoff, pc.standoff_m, atol=0.002)
        ang = arc.angles
        # first arc right to left (decreasing angle), then alternating
        assert (ang[0] > ang[-1]) == (k % 2 == 0)
    # the arcs reach down the walls to arc_min_height above the floor
    _, th, r = surf.frame.coords(path.arcs[0].surface[[0, -1]])
    heights = r * np.sin(lining_angle(th)) + surf.floor_depth
    assert np.all(heights < pc.arc_min_height_m + 0.1)


def test_serpentine_links_spray_and_reversing_a_pass_keeps_its_segments(smooth: World,
                                                                       cfg: Config) -> None:
    _surf, mid, pts, grid, local = _setup(smooth, cfg)
    path = plan_path(pts, mid, grid, local, cfg.spray.path, 0.33)
    link = path.arc < 0
    assert link.any() and path.spraying[link].all()
    assert not path.spraying[-1]
    back = path.reversed()
    assert np.array_equal(back.positions, path.positions[::-1])
    assert back.spraying[:-1].sum() == path.spraying[:-1].sum()
    # the segment i→i+1 forwards is the segment n-2-i→n-1-i backwards
    assert np.array_equal(back.spraying[:-1], path.spraying[:-1][::-1])


def test_without_serpentine_every_arc_runs_right_to_left_and_returns_dry(smooth: World,
                                                                         cfg: Config) -> None:
    _surf, mid, pts, grid, local = _setup(smooth, cfg)
    pc = spray(cfg.spray, path={"serpentine": False}).path
    path = plan_path(pts, mid, grid, local, pc, 0.33)
    assert all(a.angles[0] > a.angles[-1] for a in path.arcs)
    ends = np.flatnonzero(np.diff(path.arc) != 0)
    assert not path.spraying[ends].any()  # the move back across the tunnel does not spray


def test_directions_follow_the_footprint_normal_not_every_bump(rough: World, cfg: Config) -> None:
    """On rough rock the spray axis stays near the footprint-averaged normal, far smoother than
    the raw normal under it, and the stand-off follows the rock along the axis."""
    surf, mid, pts, grid, local = _setup(rough, cfg)
    assert rough.truth is not None
    path = plan_path(pts, mid, grid, local, cfg.spray.path, 0.33)
    arc = path.arcs[1]
    s, th, _ = surf.frame.coords(arc.surface)
    r_true = rough.truth.rock_radius(s, lining_angle(th))
    _, _, r_hit = surf.frame.coords(arc.surface)
    assert np.percentile(np.abs(r_hit - r_true), 95) < 0.01
    turn = np.degrees(angle_between(arc.directions[1:], arc.directions[:-1]))
    raw = surface_from_truth(rough.truth, (float(mid[1]) - 0.02, float(mid[1]) + 0.02), 0.01)
    nearest = np.argmin(np.linalg.norm(raw.points[None, :, :] - arc.surface[:, None, :], axis=2),
                        axis=1)
    normals = raw.inward_normals()[nearest]
    raw_turn = np.degrees(angle_between(normals[1:], normals[:-1]))
    assert np.median(turn) < 0.25 * np.median(raw_turn)


def test_a_gap_in_the_cloud_splits_an_arc_only_where_the_surface_is_unknown(smooth: World,
                                                                            cfg: Config) -> None:
    surf, mid, pts, grid, local = _setup(smooth, cfg)
    pc = cfg.spray.path
    _, th, _ = surf.frame.coords(pts[1])
    th = lining_angle(th)
    narrow = (th > 1.5) & (th < 1.5 + 0.1 / 5.6)  # 10 cm without spray points: filled
    assert len(slice_arcs(pts[1][~narrow], float(mid[1]), grid, local, pc)) == 1
    # a wide gap in the cloud itself (the grid does not bridge it either): two arcs, and the
    # move across the gap does not spray
    wide = (surf.angle > 1.2) & (surf.angle < 1.2 + 2.5 / 5.6)
    cut = TargetSurface(surf.points[~wide], surf.frame, surf.floor_depth, surf.boom_station)
    grid2 = build_grid(cut, (8.2, 10.8), 0.05, 0.03, 0.153)
    pts2 = spray_points(cut, mid, 0.33)
    arcs = slice_arcs(pts2[1], float(mid[1]), grid2, LocalSurface(cut.points, 0.03), pc)
    assert len(arcs) == 2
    joined = assemble([arcs], grid2, LocalSurface(cut.points, 0.03), pc, 0.33)
    assert not joined.spraying[np.flatnonzero(np.diff(joined.arc) != 0)].any()


def _mutual_crossings(surf: TargetSurface, mid: np.ndarray, spacing: float) -> list[np.ndarray]:
    """The spray points by the full search: every point's nearest in the other slice, both ways."""
    from scipy.spatial import cKDTree

    tangents, _, _ = surf.frame.frame(mid)
    out = []
    for m, t, c in zip(mid, tangents, surf.frame.point(mid), strict=True):
        a = surf.points[(surf.station >= m - spacing) & (surf.station < m)]
        b = surf.points[(surf.station >= m) & (surf.station < m + spacing)]
        ab, ba = cKDTree(b).query(a)[1], cKDTree(a).query(b)[1]
        mutual = np.flatnonzero(ba[ab] == np.arange(len(a)))
        pa, pb = a[mutual], b[ab[mutual]]
        f = ((c - pa) @ t) / ((pb - pa) @ t)
        out.append(pa + f[:, None] * (pb - pa))
    return out


def test_spray_points_miss_no_pair_beside_a_gap_or_a_hole(cfg: Config) -> None:
    """Only the points near a middle plane and those that could still be in a pair are searched:
    on a curved tunnel, with unseen bands across one middle plane (16 cm: an arch left out) and
    beside another, a hole in a slice from its middle plane on with a few lone points in it (the
    nearest of a point in front of it lies beyond the near ones), the spray points are exactly the
    full search's."""
    w = world(cfg, rough=True, curve_radius_m=150.0)
    assert w.truth is not None
    surf = surface_from_truth(w.truth, (8.4, 10.6), 0.03)
    mid = arc_stations(9.0, 10.0, 0.33, 0.05)
    hole = (surf.station >= mid[3]) & (surf.station < mid[3] + 0.25) & (np.abs(surf.angle - 1.2) < 0.04)
    cut = (np.abs(surf.station - mid[1]) < 0.08) | (np.abs(surf.station - mid[2] - 0.1) < 0.05) | hole
    lone = np.flatnonzero(hole)[::50]
    cut[lone] = False
    seen = surf.select(~cut)
    got, expected = spray_points(seen, mid, 0.33), _mutual_crossings(seen, mid, 0.33)
    assert [len(p) for p in got] == [len(p) for p in expected]
    assert min(len(p) for p in got) > 100
    for p, e in zip(got, expected, strict=True):
        assert np.array_equal(p, e)


def test_spray_points_are_every_mutually_nearest_pair_of_neighbouring_slices(rough: World,
                                                                           cfg: Config) -> None:
    # the search skips the b points that are no a point's nearest: the pairs must be exactly
    # those of the full definition (all distances between the slices, both ways)
    assert rough.truth is not None
    surf = surface_from_truth(rough.truth, (8.5, 10.0), 0.08)  # coarse: all distances are taken
    mid = arc_stations(9.0, 9.4, 0.33, 0.05)
    pts = spray_points(surf, mid, 0.33)
    tangents, _, _ = surf.frame.frame(mid)
    centres = surf.frame.point(mid)
    for m, p, t, c in zip(mid, pts, tangents, centres, strict=True):
        a = surf.points[(surf.station >= m - 0.33) & (surf.station < m)]
        b = surf.points[(surf.station >= m) & (surf.station < m + 0.33)]
        d = cdist(a, b)
        ab, ba = d.argmin(axis=1), d.argmin(axis=0)
        mutual = np.flatnonzero(ba[ab] == np.arange(len(a)))
        pa, pb = a[mutual], b[ab[mutual]]
        f = ((c - pa) @ t) / ((pb - pa) @ t)
        expected = pa + f[:, None] * (pb - pa)
        assert len(p) == len(expected) > 50
        assert np.allclose(np.sort(p, axis=0), np.sort(expected, axis=0), atol=1e-12)

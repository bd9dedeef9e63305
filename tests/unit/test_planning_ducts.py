"""Round ducts among the obstacle points (daemon/planning/ducts.py): what is fitted, what is not,
and the solid the planner keeps clear of."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from daemon.perception.centreline import Centreline
from daemon.planning.ducts import Duct, duct_cloud, fit_ducts, near_ducts
from daemon.planning.settings import TrajectoryConfig
from daemon.planning.surface import PlanningError
from daemon.planning.trajectory import Obstacles

# a straight tunnel along x: lateral = +y, up = +z
FRAME = Centreline.straight([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], (-5.0, 15.0))
CENTRE = np.array([1.5, 3.0])  # the duct's axis, (lateral, up) off the centreline
RADIUS = 0.6


def half_duct(rng: np.random.Generator, centre: np.ndarray = CENTRE, radius: float = RADIUS,
              arc_deg: tuple[float, float] = (180.0, 360.0), length_m: float = 6.0,
              noise_m: float = 0.01) -> np.ndarray:
    """Points on an arc of the duct (lower half by default) every ~3 cm, radial noise."""
    n = int(length_m / 0.03) * int(np.radians(arc_deg[1] - arc_deg[0]) * radius / 0.03)
    s = rng.uniform(0.0, length_m, n)
    psi = np.radians(rng.uniform(*arc_deg, n))
    rho = radius + rng.normal(0.0, noise_m, n)
    return np.column_stack([s, centre[0] + rho * np.cos(psi), centre[1] + rho * np.sin(psi)])


def person(rng: np.random.Generator) -> np.ndarray:
    """The near half of a standing person: a vertical cylinder of 0.22 m on the floor."""
    n = 600
    a = np.radians(rng.uniform(90.0, 270.0, n))
    return np.column_stack([3.0 + 0.22 * np.cos(a), -2.0 + 0.22 * np.sin(a),
                            rng.uniform(-2.0, -0.3, n)])


def scene(rng: np.random.Generator) -> tuple[np.ndarray, slice, slice, slice]:
    duct = half_duct(rng)
    noise = rng.uniform([0.0, -4.0, -2.0], [6.0, 4.0, 4.5], (400, 3))
    rho = np.hypot(noise[:, 1] - CENTRE[0], noise[:, 2] - CENTRE[1])
    noise = noise[rho > RADIUS + 0.2][:60]  # stray returns, none on the duct or inside it
    pts = np.vstack([duct, person(rng), noise])
    n_d, n_p = len(duct), 600
    return pts, slice(0, n_d), slice(n_d, n_d + n_p), slice(n_d + n_p, len(pts))


def test_half_seen_duct_is_fitted_to_millimetres_and_the_person_and_noise_are_left_alone() -> None:
    pts, duct, man, noise = scene(np.random.default_rng(1))
    ducts, explained = fit_ducts(pts, FRAME)
    assert len(ducts) == 1
    d = ducts[0]
    assert abs(d.radius - RADIUS) < 0.004
    s = np.linspace(d.start, d.end, 50)
    assert np.abs(d.offset_at(s) - CENTRE).max() < 0.005
    # the axis in the base frame: along x through (·, 1.5, 3.0)
    assert np.abs(d.axis(FRAME, s)[:, 1:] - CENTRE).max() < 0.005
    assert d.start < 0.1 and d.end > 5.9  # it ends where its points end
    assert explained[duct].mean() > 0.97
    assert not explained[man].any()
    assert not explained[noise].any()


@settings(max_examples=8, deadline=None)
@given(lat=st.floats(-3.0, 3.0), up=st.floats(1.0, 4.0), radius=st.floats(0.2, 0.9),
       seen_from=st.floats(0.0, 360.0))
def test_any_duct_seen_over_half_its_round_gives_its_radius_and_axis(
        lat: float, up: float, radius: float, seen_from: float) -> None:
    centre = np.array([lat, up])
    pts = half_duct(np.random.default_rng(2), centre, radius, (seen_from, seen_from + 180.0),
                    length_m=3.0)
    ducts, explained = fit_ducts(pts, FRAME)
    assert len(ducts) == 1
    assert abs(ducts[0].radius - radius) < 0.005
    assert np.abs(ducts[0].offset - centre).max() < 0.006
    assert explained.mean() > 0.97


def test_a_flat_plate_and_a_narrow_arc_are_not_ducts() -> None:
    rng = np.random.default_rng(3)
    plate = np.column_stack([rng.uniform(0.0, 6.0, 4000), rng.uniform(0.0, 1.5, 4000),
                             4.0 + 0.3 * rng.uniform(0.0, 1.5, 4000) + rng.normal(0.0, 0.01, 4000)])
    # 60° of a duct cannot pin its radius: a wide range of circles fit it as well
    arc = half_duct(rng, arc_deg=(250.0, 310.0))
    for pts in (plate, arc):
        ducts, explained = fit_ducts(pts, FRAME)
        assert ducts == []
        assert not explained.any()


def test_duct_cloud_leaves_no_point_inside_the_solid_clear_and_no_point_outside_blocked() -> None:
    margin, fill = 0.05, 0.1
    d = Duct(np.array([0.0, 6.0]), np.array([CENTRE, CENTRE + np.array([0.1, 0.0])]), RADIUS, 0.5, 5.5, 0.01)
    cloud, normals = duct_cloud([d], FRAME, margin, spacing_m=0.05, fill_m=fill)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    rng = np.random.default_rng(4)
    outer = RADIUS + margin
    n = 4000
    s = rng.uniform(d.start - margin, d.end + margin, n)
    rho = outer * np.sqrt(rng.uniform(0.0, 1.0, n))
    psi = rng.uniform(0.0, 2 * np.pi, n)
    off = d.offset_at(s)
    inside = np.column_stack([s, off[:, 0] + rho * np.cos(psi), off[:, 1] + rho * np.sin(psi)])
    # every point inside has a cloud point within fill_m whose outward normal puts it behind
    # (on the far side of that point's tangent plane)
    dist, idx = cKDTree(cloud).query(inside, k=64, distance_upper_bound=fill)
    near = np.isfinite(dist)
    j = np.where(near, idx, 0)
    diff = inside[:, None, :] - cloud[j]
    behind = np.einsum("ijk,ijk->ij", diff, normals[j]) < 0.0
    assert (near & behind).any(axis=1).all()
    # and the planner's look-up finds each nearer than the link clearance, or behind a point
    cfg = TrajectoryConfig()
    obstacles = Obstacles(cloud, normals, cfg)
    _, gap_in = obstacles._gaps(inside)
    assert (gap_in < cfg.link_clearance_m).all()
    # a point 0.15 m or more outside the solid (round it or beyond its ends) is clear of it
    rho_out = outer + rng.uniform(0.15, 0.45, n)
    around = np.column_stack([s, off[:, 0] + rho_out * np.cos(psi), off[:, 1] + rho_out * np.sin(psi)])
    past = np.where(rng.uniform(size=n) < 0.5, d.start - margin - 0.15 - s, d.end + margin + 0.15 - s)
    beyond = inside + past[:, None] * np.array([1.0, 0.0, 0.0])
    for pts in (around, beyond):
        assert (obstacles._gaps(pts)[1] >= cfg.link_clearance_m).all()


def test_duct_cloud_normals_point_away_from_the_axis() -> None:
    d = Duct(np.array([0.0]), np.array([CENTRE]), RADIUS, 0.0, 2.0, 0.01)
    cloud, normals = duct_cloud([d], FRAME, 0.05)
    radial = cloud[:, 1:] - CENTRE
    rho = np.linalg.norm(radial, axis=1)
    surface = np.abs(rho - (RADIUS + 0.05)) < 1e-9  # the caps stop inside the surface's end rings
    assert surface.sum() > 1000
    out = np.einsum("ij,ij->i", normals[surface][:, 1:], radial[surface] / rho[surface, None])
    assert (out > 0.999).all()
    # the end caps: at each end, points across the section with normals out along the axis
    for end, sign in ((d.start - 0.05, -1.0), (d.end + 0.05, 1.0)):
        at = np.abs(cloud[:, 0] - end) < 1e-9
        cap = at & (normals[:, 0] == sign)
        assert cap.sum() > 300 and rho[cap].min() < 0.05
        assert not (at & (normals[:, 0] == -sign)).any()


def test_near_ducts_is_the_solid_grown_by_the_distance_round_and_past_its_ends() -> None:
    d = Duct(np.array([1.0, 5.0]), np.array([CENTRE, CENTRE]), RADIUS, 1.0, 5.0, 0.01)
    s = np.array([3.0, 3.0, 3.0, 3.0, 0.75, 0.65, 5.25, 5.35])
    rho = np.array([0.0, 0.85, 0.95, 2.0, 0.3, 0.3, 0.3, 0.3])
    pts = np.column_stack([s, CENTRE[0] + rho, np.full(len(s), CENTRE[1])])
    assert near_ducts(pts, [d], FRAME, 0.3).tolist() == [True, True, False, False, True, False, True,
                                                          False]
    assert not near_ducts(pts, [], FRAME, 0.3).any()


def test_bad_input_is_a_clear_error_and_empty_input_an_empty_answer() -> None:
    pts, *_ = scene(np.random.default_rng(5))
    pts[7, 1] = np.nan
    with pytest.raises(PlanningError, match="NaN"):
        fit_ducts(pts, FRAME)
    with pytest.raises(PlanningError, match=r"\(K, 3\)"):
        fit_ducts(np.zeros((4, 2)), FRAME)
    ducts, explained = fit_ducts(np.zeros((0, 3)), FRAME)
    assert ducts == [] and explained.shape == (0,)
    cloud, normals = duct_cloud([], FRAME, 0.05)
    assert cloud.shape == (0, 3) and normals.shape == (0, 3)
    with pytest.raises(PlanningError, match="margin"):
        duct_cloud([], FRAME, -0.1)

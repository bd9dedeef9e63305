"""The axis (direction from normals, point from a profile fit) and the centreline, on synthetic
sections with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from daemon.kinematics.geometry import angle_between, unit
from daemon.perception.axis import (
    axis_direction,
    cross_naive_direction,
    cross_product_direction,
    eigen_direction,
    fit_centreline,
    straight_axis,
)
from daemon.perception.centreline import AxisError, Centreline, fit_offsets
from daemon.perception.design import load_design
from daemon.perception.profile import fit_section
from daemon.perception.settings import AxisConfig, DesignConfig

DESIGN = load_design(DesignConfig())
CFG = AxisConfig()


def tunnel_normals(axis: np.ndarray, n: int, seed: int, noise_deg: float = 3.0,
                   clutter: float = 0.1) -> np.ndarray:
    """Normals of a generalised cylinder along ``axis``: perpendicular to it, random signs, a
    few degrees of roughness, and a fraction of clutter (random directions)."""
    rng = np.random.default_rng(seed)
    a = unit(axis)
    e1 = unit(np.cross(a, [0.0, 0.0, 1.0]))
    e2 = np.cross(a, e1)
    phi = rng.uniform(0, 2 * np.pi, n)
    nrm = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    nrm = nrm + np.radians(noise_deg) * rng.normal(size=(n, 3))
    k = int(clutter * n)
    nrm[:k] = rng.normal(size=(k, 3))
    return unit(nrm) * rng.choice([-1.0, 1.0], n)[:, None]


@settings(max_examples=25, deadline=None)
@given(yaw=st.floats(-180, 180), pitch=st.floats(-8, 8), seed=st.integers(0, 10_000))
def test_eigen_direction_finds_the_axis_whatever_its_heading(yaw: float, pitch: float,
                                                             seed: int) -> None:
    axis = Rotation.from_euler("zy", [yaw, -pitch], degrees=True).apply([1.0, 0.0, 0.0])
    n = tunnel_normals(axis, 4000, seed)
    a = eigen_direction(n, np.ones(len(n)), 15.0, 4)
    # 4,000 normals with 3° roughness and 10 % clutter: median error 0.10°, 99th percentile
    # 0.26°, the worst of 2,000 seeds 0.37°; a broken estimate is degrees off
    assert np.degrees(angle_between(a, axis * np.sign(a @ axis))) < 0.5
    assert a[0] > 0 or (abs(a[0]) < 1e-6 and a[1] > 0)  # points along +x


def test_paper_cross_products_need_aligned_signs() -> None:
    axis = unit(np.array([0.9, 0.3, 0.02]))
    n = tunnel_normals(axis, 4000, 1)
    aligned = cross_product_direction(n, 30.0, 20000, 0)
    naive = cross_naive_direction(n, 20000, 0)
    assert np.degrees(angle_between(aligned, axis)) < 0.5
    assert np.degrees(angle_between(naive, axis * np.sign(naive @ axis))) > 3.0


def test_axis_direction_dispatches_on_the_method() -> None:
    axis = np.array([1.0, 0.0, 0.0])
    n = tunnel_normals(axis, 2000, 2, clutter=0.0)
    for method in ("eigen", "cross_product"):
        a = axis_direction(n, np.ones(len(n)), CFG.model_copy(update={"direction_method": method}))
        assert np.degrees(angle_between(a, axis)) < 0.5
    with pytest.raises(ValueError, match="too few"):
        axis_direction(n[:2], np.ones(2), CFG)


def section_points(centre: np.ndarray, overbreak: float, n: int, seed: int,
                   arches: float = 0.2) -> np.ndarray:
    """Points of a horseshoe section about ``centre`` dilated by ``overbreak`` with 2 cm noise,
    a share of them on arches 0.35 m inside, and a flat floor."""
    rng = np.random.default_rng(seed)
    lo, hi = DESIGN.floor_angles()
    th = rng.uniform(lo, hi + 2 * np.pi, n)
    r = DESIGN.shape_radius(th) + overbreak + rng.normal(0, 0.02, n)
    r[: int(arches * n)] -= 0.35
    wall = np.column_stack([r * np.cos(th), r * np.sin(th)])
    floor = np.column_stack([rng.uniform(-5, 5, n // 3), np.full(n // 3, -2.0)])
    return np.concatenate([wall, floor]) + centre


def test_profile_fit_finds_the_centre_where_the_centroid_does_not() -> None:
    c = np.array([0.7, -0.4])
    lu = section_points(c, 0.15, 5000, 3)
    fit = fit_section(lu, DESIGN, 0.05, 8, centre0=c + np.array([0.8, -0.6]))
    assert fit is not None
    assert np.linalg.norm(fit.centre - c) < 0.01
    assert abs(fit.delta - 0.15) < 0.02
    assert np.linalg.norm(lu.mean(axis=0) - c) > 0.3  # the paper's formula (1) is biased


def test_straight_axis_point_by_method() -> None:
    rng = np.random.default_rng(4)
    c = np.array([0.0, 0.5, 0.3])
    lu = section_points(np.array([0.5, 0.3]), 0.1, 4000, 5)
    s = rng.uniform(-5, 5, len(lu))
    pts = np.column_stack([s, lu])
    line, _delta = straight_axis(pts, np.ones(len(pts)), np.array([1.0, 0, 0]), DESIGN, CFG,
                                np.zeros(3))
    assert np.linalg.norm(line.at(np.array([0.0]))[0] - c) < 0.01
    cen, _ = straight_axis(pts, np.ones(len(pts)), np.array([1.0, 0, 0]), DESIGN,
                           CFG.model_copy(update={"point_method": "centroid"}), np.zeros(3))
    assert np.linalg.norm(cen.at(np.array([0.0]))[0] - c) > 0.3
    with pytest.raises(AxisError, match=r"horizontal"):
        straight_axis(pts, np.ones(len(pts)), np.array([0.0, 0.1, 1.0]), DESIGN, CFG, np.zeros(3))


@settings(max_examples=30, deadline=None)
@given(c2=st.floats(-0.004, 0.004), cu=st.floats(-0.02, 0.02), s=st.floats(-10, 10),
       ang=st.floats(-3.1, 3.1), r=st.floats(0.5, 8.0))
def test_station_angle_radius_round_trip(c2: float, cu: float, s: float, ang: float,
                                         r: float) -> None:
    line = Centreline(np.array([1.0, 2.0, 0.5]), unit(np.array([0.9, 0.4, 0.02])),
                      np.array([0.1, 0.02, c2]), np.array([0.0, cu]), (-12.0, 12.0))
    p = line.point(np.array([s]), np.array([ang]), np.array([r]))
    st_, th, rr = line.coords(p)
    assert abs(st_[0] - s) < 1e-6 and abs(rr[0] - r) < 1e-6
    assert abs((th[0] - ang + np.pi) % (2 * np.pi) - np.pi) < 1e-6
    t, lat, up = line.frame(np.array([s]))
    np.testing.assert_allclose([t[0] @ lat[0], t[0] @ up[0], lat[0][2]], 0.0, atol=1e-12)


def test_centreline_is_straight_for_noise_and_curved_for_a_curve() -> None:
    rng = np.random.default_rng(6)
    ref = Centreline.straight(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    s = np.arange(-12.0, 16.0, 1.0)
    noise = rng.normal(0, 0.04, (len(s), 2))
    straight = np.column_stack([s, 0.3 + 0.01 * s + noise[:, 0], noise[:, 1]])
    line = fit_offsets(straight, np.ones(len(s)), ref, 2)
    assert line.coef_l.size == 2  # noise is not fitted as curvature
    R = 150.0
    curved = np.column_stack([s, R - np.sqrt(R * R - s * s) + 0.01 * noise[:, 0], 0 * s])
    line = fit_offsets(curved, np.ones(len(s)), ref, 2)
    assert line.coef_l.size == 3
    assert abs(2 * line.coef_l[2] - 1 / R) < 1e-4
    # outside the fitted stations the curve continues straight along its end tangent
    far = line.at(np.array([40.0, 41.0]))
    end = line.derivative(np.array([line.sigma_range[1]]))[0]
    np.testing.assert_allclose(far[1] - far[0], end, atol=1e-9)


def test_fit_centreline_through_slices_of_a_curved_tunnel() -> None:
    rng = np.random.default_rng(7)
    R = 150.0
    s = rng.uniform(-10, 15, 30000)
    lo, hi = DESIGN.floor_angles()
    th = rng.uniform(lo, hi + 2 * np.pi, len(s))
    r = DESIGN.shape_radius(th) + 0.1 + rng.normal(0, 0.02, len(s))
    truth = Centreline(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1 / (2 * R)]),
                       np.zeros(1), (-20.0, 20.0))
    pts = truth.point(s, th, r)
    start = Centreline.straight(np.array([0.0, 0.3, 0.0]), np.array([1.0, 0.02, 0.0]))
    line, delta = fit_centreline(pts, np.ones(len(pts)), start, DESIGN, CFG)
    probe = np.linspace(-8, 13, 15)
    err = np.linalg.norm(line.point(probe) - truth.point(probe), axis=1)
    assert err.max() < 0.01
    assert 0.1 <= delta < 0.15  # fitted to the envelope: the outer tail of the 2 cm noise

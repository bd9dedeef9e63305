"""Steel arches as marks of the design axis: found among the points inside the rock, fitted to
the design centre (the beam's sides left out), weighed beside the rock's slice centres in the
centreline fit, a misplaced one dropped; its points labelled steel (not the rock beside or
behind it); and the closed-form eigen-solver of the local planes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from daemon.perception.arches import ArchFit, find_arches, steel_mask
from daemon.perception.centreline import Centreline, fit_offsets
from daemon.perception.design import load_design
from daemon.perception.settings import ArchesConfig, DesignConfig
from daemon.perception.voxel import smallest_eigen

DESIGN = load_design(DesignConfig())
CFG = ArchesConfig()
CENTRE = np.array([0.03, -0.04])  # the design axis, lateral and up of the reference line


def arch_points(rng: np.random.Generator, station: float, coverage: float = 1.0,
                radial_sigma: float = 0.01) -> np.ndarray:
    """(s, θ, r) about the design axis of an I-beam arch 0.2 m deep and wide erected to the
    design line: its inner flange and the side facing −s, over ``coverage`` of the lining."""
    lo, hi = DESIGN.floor_angles()
    span = (hi + 2 * np.pi - lo) * coverage
    n = int(6000 * coverage)
    th = rng.uniform(lo, lo + span, n)
    r_in = DESIGN.shape_radius(th) - 0.2
    flange = np.column_stack([station + rng.uniform(-0.1, 0.1, n), th,
                              r_in + rng.normal(0, radial_sigma, n)])
    side = np.column_stack([np.full(n, station - 0.1) + rng.normal(0, 0.01, n), th,
                            r_in + rng.uniform(0, 0.2, n)])
    return np.concatenate([flange, side])


def to_reference(sthr: np.ndarray) -> tuple[np.ndarray, Centreline]:
    """Points (N, 3) of (s, θ, r) about the design axis, and the reference line along x that the
    design axis is ``CENTRE`` away from."""
    s, th, r = sthr.T
    pts = np.column_stack([s, CENTRE[0] + r * np.cos(th), CENTRE[1] + r * np.sin(th)])
    return pts, Centreline.straight(np.zeros(3), np.array([1.0, 0.0, 0.0]), (-1.0, 8.0))


def run(sthr: np.ndarray) -> list[ArchFit]:
    pts, line = to_reference(sthr)
    co = line.local(pts)
    return find_arches(pts, co.station, co.angle, co.radius, line, DESIGN, CFG)


def test_each_arch_marks_the_design_centre_without_the_pull_of_its_sides() -> None:
    rng = np.random.default_rng(1)
    stations = [1.0, 2.0, 3.0]
    clutter = np.column_stack([rng.uniform(0, 4, 3000), rng.uniform(-np.pi, np.pi, 3000),
                               rng.uniform(4.0, 5.5, 3000)])
    found = run(np.concatenate([arch_points(rng, s) for s in stations] + [clutter]))
    assert len(found) == 3
    for arch, s in zip(found, stations, strict=True):
        assert abs(arch.station - s) < 0.06
        np.testing.assert_allclose(arch.centre, [arch.station, *CENTRE], atol=0.003)
        assert abs(arch.delta + 0.2) < 0.005  # the flange, not the sides further out
        assert arch.coverage > 0.9


def test_a_partial_ring_or_a_stripe_of_rock_is_not_an_arch() -> None:
    rng = np.random.default_rng(2)
    partial = arch_points(rng, 1.0, coverage=0.3)
    rough = arch_points(rng, 3.0, radial_sigma=0.07)  # full ring, but as rough as overbreak
    assert run(np.concatenate([partial, rough])) == []


def test_marks_pull_the_centreline_to_the_design_axis_and_a_misplaced_one_is_dropped() -> None:
    rng = np.random.default_rng(3)
    ref = Centreline.straight(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    s = np.arange(-10.0, 16.0, 1.0)
    # slice centres of rock whose overbreak puts them 3 cm low on average, with scatter
    slices = np.column_stack([s, rng.normal(0, 0.02, len(s)), -0.03 + rng.normal(0, 0.02, len(s))])
    marks = np.column_stack([np.arange(8.0, 16.0), np.zeros(8), np.zeros(8)])
    sigma = np.full(8, 0.005)
    rock_only = fit_offsets(slices, np.ones(len(s)), ref, 1)
    with_marks = fit_offsets(slices, np.ones(len(s)), ref, 1, marks=marks, mark_sigma=sigma)
    near = np.arange(8.0, 16.0)
    assert np.abs(rock_only.at(near)[:, 2]).mean() > 0.015
    assert np.abs(with_marks.at(near)[:, 2]).mean() < 0.004  # the far slices still tilt it a little
    assert np.abs(with_marks.at(near)[:, 2]).max() < 0.01
    bad = marks.copy()
    bad[3, 2] = 0.3
    without = fit_offsets(slices, np.ones(len(s)), ref, 1, marks=np.delete(marks, 3, 0),
                          mark_sigma=sigma[:7]).at(near)
    dropped = fit_offsets(slices, np.ones(len(s)), ref, 1, marks=bad, mark_sigma=sigma).at(near)
    kept = fit_offsets(slices, np.ones(len(s)), ref, 1, marks=bad, mark_sigma=sigma,
                       mark_reject=1e6).at(near)
    assert np.abs(dropped - without).max() < 5e-4
    assert np.abs(kept - without).max() > 10 * np.abs(dropped - without).max()


def test_an_arch_is_labelled_steel_over_its_width_and_the_rock_beside_it_is_not() -> None:
    rng = np.random.default_rng(4)
    steel = np.concatenate([arch_points(rng, s) for s in (1.0, 2.0, 3.0)])
    # rock: the design line give or take 8 cm of overbreak, everywhere along the section
    n = 20000
    lo, hi = DESIGN.floor_angles()
    th = rng.uniform(lo, hi + 2 * np.pi, n)
    rock = np.column_stack([rng.uniform(0.0, 4.0, n), th,
                            DESIGN.shape_radius(th) + rng.uniform(0.0, 0.08, n)])
    sthr = np.concatenate([steel, rock])
    truth = np.r_[np.ones(len(steel), bool), np.zeros(n, bool)]
    pts, line = to_reference(sthr)
    co = line.local(pts)
    found = find_arches(pts, co.station, co.angle, co.radius, line, DESIGN, CFG)
    assert len(found) == 3
    for arch in found:
        # the flange is 0.2 m wide; patches straddling its edges are not planar, so a little less
        assert 0.15 < arch.width < 0.23
    # the mask works in the arches' own frame: the design axis, as find_arches fitted it
    axis = Centreline.straight(np.array([0.0, *CENTRE]), np.array([1.0, 0.0, 0.0]), (-1.0, 8.0))
    ca = axis.local(pts)
    got = steel_mask(ca.station, ca.angle, ca.radius, found, axis, DESIGN, CFG.label_margin_m)
    assert got[truth].mean() > 0.99
    # rock between the arches is never steel; rock just behind a flange (within its window and
    # the margin of the design line) is, which the planner then bridges over
    between = ~truth & np.all(np.abs(sthr[:, 0][:, None] - [1.0, 2.0, 3.0]) > 0.2, axis=1)
    assert not got[between].any()
    # within the three windows (about a fifth of the section) the rock less than the margin
    # outside the design line (5 of its 8 cm of overbreak): about 12 %
    assert got[~truth].mean() < 0.15
    assert not steel_mask(ca.station, ca.angle, ca.radius, [], axis, DESIGN, 0.05).any()


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (3, 3), elements=st.floats(-2.0, 2.0)), st.floats(1e-4, 1.0),
       st.sampled_from([1e-12, 1.0, 1e6]))
def test_closed_form_eigen_matches_numpy(a: np.ndarray, flat: float, unit: float) -> None:
    c = unit * (a @ np.diag([1.0, 1.0, flat]) @ a.T)
    w, v = smallest_eigen(c[None])
    ref_w, ref_v = np.linalg.eigh(c)
    scale = max(float(ref_w[-1]), 1e-12)
    # the trigonometric solution loses half the digits at a double root: √ε of the scale
    np.testing.assert_allclose(w[0], ref_w, atol=1e-7 * scale)
    assert w[0, 0] >= 0.0
    assert abs(np.linalg.norm(v[0]) - 1.0) < 1e-12
    # an eigenvector of the smallest eigenvalue (unique or not)
    assert np.linalg.norm(c @ v[0] - ref_w[0] * v[0]) < 1e-6 * scale
    if ref_w[1] - ref_w[0] > 1e-3 * scale:
        assert abs(abs(v[0] @ ref_v[:, 0]) - 1.0) < 1e-6


def test_closed_form_eigen_of_points_on_a_line_or_one_point() -> None:
    d = np.array([1.0, 2.0, 0.5])
    c = np.stack([np.zeros((3, 3)), np.outer(d, d)])
    w, v = smallest_eigen(c)
    np.testing.assert_allclose(w[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)
    assert abs(v[1] @ d) < 1e-9  # perpendicular to the line

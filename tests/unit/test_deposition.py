"""The deposition model: Gaussian flux conserved, footprint growing with stand-off, rebound by
gravity and incidence within ACI 506, arc spacing, passes and speeds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.solve import IKSolver
from daemon.planning.deposition import (
    Samples,
    arc_spacing,
    deposit,
    flow_m3_s,
    footprint_sigma,
    jet_diameter,
    retained,
    ripple_cv,
    sample_path,
    schedule,
)
from daemon.planning.settings import DepositionConfig
from tests.unit.test_planning_scene import spray


def _line(cfg: DepositionConfig, height: float, speed: float, y: np.ndarray,
          tilt_deg: float = 0.0) -> np.ndarray:
    """Thickness (m) across a straight pass at ``speed`` over the plane z = 0, the nozzle
    ``height`` above it, the axis tilted along the pass by ``tilt_deg``."""
    x = np.arange(-3.0, 3.0, 0.01)
    t = np.radians(tilt_deg)
    pos = np.column_stack([x, np.zeros_like(x), np.full_like(x, height)])
    dirs = np.tile([np.sin(t), 0.0, -np.cos(t)], (len(x), 1))
    s = Samples(pos, dirs, np.full(len(x), flow_m3_s(cfg) * 0.01 / speed))
    cells = np.column_stack([np.full_like(y, height * np.tan(t)), y, np.zeros_like(y)])
    return deposit(s, cells, np.tile([0.0, 0.0, 1.0], (len(y), 1)), cfg, height / np.cos(t))


def test_a_pass_lays_the_flow_that_stays(cfg: Config) -> None:
    """∫ thickness across one pass = Q·(1 − R)/v: the truncated Gaussian keeps all the concrete
    (rays off the axis rebound a little more: left out here)."""
    dep = spray(cfg.spray, deposition={"rebound_incidence": 0.0}).deposition
    y = np.arange(-0.8, 0.81, 0.005)
    t = _line(dep, 1.0, 0.25, y)
    keep = float(retained(dep, np.array([0.0, 0.0, 1.0])))
    assert t.sum() * 0.005 == pytest.approx(flow_m3_s(dep) * keep / 0.25, rel=0.005)
    # and the profile across is the footprint's Gaussian, cut at c·σ from the axis
    sigma = float(footprint_sigma(dep, 1.0))
    half_c2 = 0.5 * dep.cutoff_sigma ** 2
    truncated = 1.0 - half_c2 * np.exp(-half_c2) / (1.0 - np.exp(-half_c2))
    assert np.sum(t * y ** 2) / np.sum(t) == pytest.approx(sigma ** 2 * truncated, rel=0.01)


def test_footprint_grows_with_standoff(cfg: Config) -> None:
    dep = cfg.spray.deposition
    y = np.arange(-1.0, 1.01, 0.01)
    near, far = _line(dep, 0.8, 0.25, y), _line(dep, 1.6, 0.25, y)
    width = [np.sqrt(np.sum(t * y ** 2) / np.sum(t)) for t in (near, far)]
    assert width[1] > 1.5 * width[0]
    assert far.max() < near.max()


def test_rebound_is_higher_overhead_and_off_normal_within_aci_ranges(cfg: Config) -> None:
    dep = cfg.spray.deposition
    wall, crown = retained(dep, np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))
    assert 0.70 <= wall <= 0.85 and 0.50 <= crown <= 0.75 and crown < wall
    off = retained(dep, np.array([1.0, 0.0, 0.0]), np.cos(np.radians(30)))
    assert off < wall
    # a tilted jet on a wall lays less where it rebounds more, but conserves what stays
    y = np.arange(-0.8, 0.81, 0.005)
    tilted = _line(dep, 1.0, 0.25, y, tilt_deg=20.0)
    assert tilted.sum() < _line(dep, 1.0, 0.25, y).sum()


@settings(max_examples=30, deadline=None)
@given(sigma=st.floats(0.05, 0.3), ratio=st.floats(1.0, 3.0))
def test_ripple_between_arcs_matches_a_row_of_gaussians(sigma: float, ratio: float) -> None:
    spacing = ratio * sigma
    y = np.linspace(0, spacing, 200, endpoint=False)
    k = np.arange(-40, 41)[:, None]
    row = np.exp(-0.5 * ((y[None, :] - k * spacing) / sigma) ** 2).sum(axis=0)
    cv = row.std() / row.mean()
    assert ripple_cv(sigma, spacing) == pytest.approx(cv, abs=2e-4 + 0.02 * cv)


def test_arc_spacing_jet_uniform_or_given(cfg: Config) -> None:
    pc, dep = cfg.spray.path, cfg.spray.deposition
    jet = jet_diameter(dep, pc.standoff_m)
    assert jet == pytest.approx(2.3548 * float(footprint_sigma(dep, pc.standoff_m)), rel=1e-4)
    assert arc_spacing(spray(cfg.spray, path={"spacing_m": "jet"}).path, dep) == jet
    uniform = arc_spacing(pc, dep)
    assert uniform <= jet
    assert ripple_cv(float(footprint_sigma(dep, pc.standoff_m)), uniform) <= dep.max_ripple_cv + 1e-9
    assert arc_spacing(spray(cfg.spray, path={"spacing_m": 0.25}).path, dep) == 0.25


def test_schedule_builds_the_layer_in_passes_no_thicker_than_allowed(cfg: Config) -> None:
    dep = cfg.spray.deposition
    keep = np.array([0.8, 0.7, 0.65])
    sch = schedule(dep, 0.33, np.full(3, 100.0), keep, 0.3)
    assert sch.passes == int(np.ceil(100.0 / dep.max_layer_per_pass_mm))
    assert sch.layer_per_pass_mm <= dep.max_layer_per_pass_mm
    laid = flow_m3_s(dep) * keep * sch.passes / (sch.speed * 0.33) * 1000.0
    assert np.allclose(laid, 100.0)
    assert sch.speed[2] < sch.speed[0]  # slower where more rebounds
    flat = schedule(spray(cfg.spray, deposition={"compensate_rebound": False}).deposition, 0.33,
                    np.full(3, 100.0), keep, 0.3)
    assert np.ptp(flat.speed) == 0.0
    capped = schedule(dep, 0.33, np.full(3, 1.0), keep, 0.3)
    assert capped.speed.max() == 0.3


def test_sampling_a_path_keeps_its_volume_and_skips_dry_segments(cfg: Config) -> None:
    dep = cfg.spray.deposition
    pos = np.array([[0.0, 0, 1], [0.3, 0, 1], [0.6, 0, 1], [2.0, 0, 1]])
    dirs = np.tile([0.0, 0, -1], (4, 1))
    dt = np.array([1.0, 1.2, 5.0])
    spraying = np.array([True, True, False, False])
    s = sample_path(pos, dirs, dt, spraying, dep)
    assert s.volume.sum() == pytest.approx(flow_m3_s(dep) * 2.2)
    assert s.positions[:, 0].max() < 0.6


@pytest.mark.parametrize("narrow", [False, True])
def test_the_compiled_kernel_sums_every_pair_within_the_cut_off(cfg: Config, narrow: bool) -> None:
    """Samples scattered over a curved patch and cells on and off it (beyond the samples' reach
    too): each cell's thickness is the formula summed over all sample pairs by brute force; also
    for a narrow jet whose cut-off radius is small against the samples' spread (the kernel's
    buckets then follow the samples, not the radius)."""
    dep = cfg.spray.deposition
    if narrow:
        dep = dep.model_copy(update={"exit_sigma_m": 0.0, "spread_half_angle_deg": 2.0,
                                     "cutoff_sigma": 1.5})
    rng = np.random.default_rng(4)
    pos = rng.uniform([-1.0, -1.0, 0.8], [1.0, 1.0, 1.3], (300, 3))
    dirs = pos * 0.0 + [0.0, 0.0, -1.0] + rng.normal(0.0, 0.2, (300, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    s = Samples(pos, dirs, rng.uniform(1e-5, 3e-5, 300))
    xy = rng.uniform(-2.5, 2.5, (400, 2))
    cells = np.column_stack([xy, 0.05 * xy[:, 0] ** 2 + rng.normal(0.0, 0.02, 400)])
    normals = np.tile([0.0, 0.0, 1.0], (400, 1)) + rng.normal(0.0, 0.1, (400, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    got = deposit(s, cells, normals, dep, 1.0)
    # brute force over all 300 × 400 pairs
    radius = dep.cutoff_sigma * float(footprint_sigma(dep, 1.5))
    v = cells[None, :, :] - pos[:, None, :]
    h = np.einsum("ijk,ik->ij", v, dirs)
    dist2 = np.sum(v * v, axis=2)
    rho2 = np.maximum(dist2 - h * h, 0.0)
    sigma = footprint_sigma(dep, h)
    aim = pos + dirs
    near = np.linalg.norm(aim[:, None, :] - cells[None, :, :], axis=2) <= radius
    use = near & (h > 0) & (rho2 < (dep.cutoff_sigma * sigma) ** 2)
    cos_inc = np.clip(-np.einsum("ijk,jk->ij", v, normals) / np.sqrt(dist2), 0.0, 1.0)
    cos_proj = np.clip(-dirs @ normals.T, 0.0, 1.0)
    kept = 1.0 - np.exp(-0.5 * dep.cutoff_sigma ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):  # σ = 0 behind a narrow jet's nozzle: not used
        dens = np.exp(-0.5 * rho2 / sigma ** 2) / (2 * np.pi * sigma ** 2 * kept)
    w = s.volume[:, None] * dens * cos_proj * retained(dep, np.broadcast_to(normals, v.shape), cos_inc)
    ref = np.sum(np.where(use, w, 0.0), axis=0)
    assert np.count_nonzero(ref) > (5 if narrow else 50) and np.count_nonzero(ref == 0) > 50
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-18)
    bad = Samples(np.vstack([pos[:-1], [np.nan, 0.0, 1.0]]), dirs, s.volume)
    with pytest.raises(ValueError, match="sample positions must be finite"):
        deposit(bad, cells, normals, dep, 1.0)


def test_warm_planner_loads_the_deposition_and_geometry_kernels(cfg: Config, chain: Chain,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    from daemon.planning import deposition_jit, geometry_jit
    from daemon.planning.plan import warm_planner

    called: list[int] = []
    lay = deposition_jit.lay

    def spy(*args):  # type: ignore[no-untyped-def]
        called.append(len(args[0]))
        return lay(*args)

    warmed: list[bool] = []
    geometry_warm = geometry_jit.warm
    monkeypatch.setattr(deposition_jit, "lay", spy)
    monkeypatch.setattr(geometry_jit, "warm", lambda: warmed.append(True) or geometry_warm())
    warm_planner(IKSolver(chain, cfg.machine.ik), cfg.spray.deposition)
    assert called and warmed == [True]

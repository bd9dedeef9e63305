"""Small generated tunnels with ground truth for the planning tests, and tests of the truth and
the surface model they feed (frame round trips, target region, grid, local surface)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.config import Config
from daemon.planning.settings import SprayConfig
from daemon.planning.sources import TruthFrame, surface_from_truth
from daemon.planning.surface import (
    LocalSurface,
    PlanningError,
    TargetSurface,
    build_grid,
    lining_angle,
    target_region,
)
from drivers.sim.scene_settings import RockConfig, WorldConfig
from drivers.sim.world import World, generate_world


def world(cfg: Config, rough: bool, **extra: Any) -> World:
    """A short tunnel (stations 5…16, face at 16) without clutter; ``rough``: the configured
    overbreak and roughness, else smooth rock 0.1 m outside the design line."""
    rock = cfg.sim.world.rock if rough else RockConfig(overbreak_mean_m=0.1, overbreak_sigma_m=0.0,
                                                       roughness_sigma_m=0.0)
    wc: WorldConfig = cfg.sim.world.model_copy(update={
        "start_station_m": 5.0, "face_station_m": 16.0, "rock": rock, "people": [], "vehicles": [],
        "duct": cfg.sim.world.duct.model_copy(update={"radius_m": 0.0}),
        "arches": cfg.sim.world.arches.model_copy(update={"count": 0}),
        "wire_mesh": cfg.sim.world.wire_mesh.model_copy(update={"length_m": 0.0}), **extra})
    return generate_world(wc, 3)


def spray(cfg: SprayConfig, **sections: dict[str, Any]) -> SprayConfig:
    """The spray config with some keys of some sections replaced."""
    return cfg.model_copy(update={name: getattr(cfg, name).model_copy(update=values)
                                  for name, values in sections.items()})


def bridge_spy(monkeypatch: pytest.MonkeyPatch, module: Any) -> list[float | None]:
    """The ``bridge_m`` of every build_grid call made through ``module`` (the grid is still built)."""
    seen: list[float | None] = []
    build = module.build_grid

    def spy(*args: Any, **kwargs: Any) -> Any:
        seen.append(args[6] if len(args) > 6 else kwargs.get("bridge_m"))
        return build(*args, **kwargs)

    monkeypatch.setattr(module, "build_grid", spy)
    return seen


def cube(centres: np.ndarray, half_m: float, n: int) -> np.ndarray:
    """n × n × n lattices of points filling cubes of half-side ``half_m`` about each centre (3,) or
    (K, 3), all in one (K·n³, 3) array: small solid obstacles."""
    side = np.linspace(-half_m, half_m, n)
    lattice = np.stack(np.meshgrid(side, side, side), -1).reshape(-1, 3)
    return (np.asarray(centres, dtype=float).reshape(-1, 1, 3) + lattice).reshape(-1, 3)


@pytest.fixture(scope="module")
def smooth(cfg: Config) -> World:
    return world(cfg, rough=False)


def test_truth_frame_round_trip(smooth: World) -> None:
    assert smooth.truth is not None
    frame = TruthFrame(smooth.truth.centreline)
    s = np.array([6.0, 9.5, 13.0])
    a = np.radians([10.0, 90.0, 200.0])
    p = frame.point(s, a, np.array([5.0, 5.6, 4.0]))
    s2, th, r = frame.coords(p)
    assert np.allclose(s2, s, atol=1e-9)
    assert np.allclose(lining_angle(th), a, atol=1e-9)
    assert np.allclose(r, [5.0, 5.6, 4.0], atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(heading=st.floats(-40, 40), grade=st.floats(-8, 8), s=st.floats(6, 14), a=st.floats(-20, 200))
def test_truth_frame_inverts_on_any_heading_and_grade(cfg: Config, heading: float, grade: float,
                                                      s: float, a: float) -> None:
    from drivers.sim.world import TrueCentreline
    line = TrueCentreline(np.array([0.0, 0.4, 0.5]), np.radians(heading), grade / 100.0, 0.0)
    frame = TruthFrame(line)
    p = frame.point(np.array([s]), np.radians([a]), np.array([5.5]))
    s2, th, r = frame.coords(p)
    assert abs(s2[0] - s) < 1e-9 and abs(r[0] - 5.5) < 1e-9
    assert abs(np.degrees(lining_angle(th))[0] - a) < 1e-7


def test_truth_surface_lies_on_the_rock_with_inward_normals(smooth: World) -> None:
    assert smooth.truth is not None
    surf = surface_from_truth(smooth.truth, (8.0, 9.0), 0.05)
    r_true = smooth.truth.rock_radius(surf.station, surf.angle)
    assert np.max(np.abs(surf.radius - r_true)) < 1e-6
    centre = surf.frame.point(surf.station)
    assert np.all(np.sum(surf.inward_normals() * (centre - surf.points), axis=1) > 0)
    assert surf.height.min() >= 0.0
    assert abs(surf.boom_station) < 0.1 and surf.face_station == 16.0


def test_target_surface_rejects_bad_clouds(smooth: World) -> None:
    assert smooth.truth is not None
    frame = TruthFrame(smooth.truth.centreline)
    with pytest.raises(PlanningError, match="empty"):
        TargetSurface(np.zeros((0, 3)), frame, 2.0, 0.0)
    with pytest.raises(PlanningError, match=r"NaN or infinite \(first at index 1\)"):
        TargetSurface(np.array([[9.0, 5.0, 0.0], [np.nan, 0.0, 0.0]]), frame, 2.0, 0.0)
    with pytest.raises(PlanningError, match=r"\(N, 3\)"):
        TargetSurface(np.zeros((4, 2)), frame, 2.0, 0.0)


def test_target_region_stops_before_the_face_and_says_why(smooth: World) -> None:
    assert smooth.truth is not None
    surf = surface_from_truth(smooth.truth, (6.0, 16.0), 0.1)
    r = target_region(surf, 12.0, 6.0, 0.3, 0.5)
    assert r.start == pytest.approx(12.0, abs=0.1) and r.end == pytest.approx(15.5)
    with pytest.raises(PlanningError, match=r"no target region.*face is at station 16.00"):
        target_region(surf, 15.8, 2.0, 0.3, 0.5)


def test_grid_recovers_the_rock_and_its_normals(smooth: World) -> None:
    assert smooth.truth is not None
    surf = surface_from_truth(smooth.truth, (8.0, 10.0), 0.03)
    grid = build_grid(surf, (8.5, 9.5), 0.05, 0.03, 0.15)
    s, a = np.meshgrid(grid.stations, grid.angles, indexing="ij")
    inner = np.isfinite(grid.radius) & (s > 8.7) & (s < 9.3) & (grid.height > 0.5)
    err = np.abs(grid.radius - smooth.truth.rock_radius(s, a))[inner]
    assert err.max() < 0.003
    # smooth rock at a constant offset from the design: the normals are the design's
    _, dirs, rock = smooth.truth.surface_arc(9.0, 1.0, 40, 10.0)
    _, th, _ = surf.frame.coords(rock)
    n_grid = grid.normal_at(np.full(40, 9.0), lining_angle(th))
    assert np.degrees(np.arccos(np.clip(np.sum(n_grid * -dirs, axis=1), -1, 1))).max() < 0.5
    # cell areas: r·√(1 + (dr/dθ / r)²)·ds·dθ of the true surface
    r = smooth.truth.rock_radius(s, a)
    drda = (smooth.truth.rock_radius(s, a + 1e-4) - smooth.truth.rock_radius(s, a - 1e-4)) / 2e-4
    exact = r * np.sqrt(1 + (drda / r) ** 2) * grid.ds * grid.da
    assert grid.area[inner].sum() == pytest.approx(exact[inner].sum(), rel=0.003)


def test_local_surface_finds_the_plane_along_a_line() -> None:
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-1, 1, 4000), rng.uniform(-1, 1, 4000), np.zeros(4000)])
    local = LocalSurface(pts, 0.03)
    origin = np.array([[0.1, 0.2, 0.7], [-0.3, 0.0, 0.2]])
    hit, lateral = local.probe(origin, np.tile([0.0, 0.0, -1.0], (2, 1)))
    assert np.allclose(hit, [[0.1, 0.2, 0.0], [-0.3, 0.0, 0.0]], atol=1e-9)
    assert lateral.max() < 0.05
    _far, lat_far = local.probe(np.array([[3.0, 3.0, 0.5]]), np.array([[0.0, 0.0, -1.0]]))
    assert lat_far[0] > 1.0


def test_a_selected_surface_keeps_the_tunnel_coordinates_of_its_points(smooth: World) -> None:
    assert smooth.truth is not None
    surf = surface_from_truth(smooth.truth, (9.0, 10.0), 0.05)
    keep = surf.angle > 1.0
    part = surf.select(keep)
    s, th, r = surf.frame.coords(part.points)
    assert np.allclose(part.station, s, atol=1e-12) and np.allclose(part.radius, r, atol=1e-12)
    assert np.allclose(part.angle, lining_angle(th), atol=1e-12)
    assert part.normals is not None and surf.normals is not None
    assert np.array_equal(part.normals, surf.normals[keep])
    with pytest.raises(PlanningError, match="empty"):
        surf.select(np.zeros(len(surf.points), dtype=bool))

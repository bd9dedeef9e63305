"""Measured thickness from a scan before and after spraying: along the normals, the buyers'
statistics, unmeasured cells and objects, deficits for re-planning, the map file."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.planning.sources import surface_from_truth
from daemon.planning.surface import PlanningError, TargetSurface
from daemon.planning.thickness import measure_thickness, required_from_json
from drivers.sim.world import World
from tests.unit.test_planning_scene import bridge_spy, spray, world


@pytest.fixture(scope="module")
def rough(cfg: Config) -> World:
    return world(cfg, rough=True)


@pytest.fixture(scope="module")
def before(rough: World) -> TargetSurface:
    assert rough.truth is not None
    return surface_from_truth(rough.truth, (9.5, 12.5), 0.04, seed=1)


def _after(rough: World, layer_m: float, noise_m: float = 0.0) -> TargetSurface:
    assert rough.truth is not None
    s = surface_from_truth(rough.truth, (9.5, 12.5), 0.04, noise_m=noise_m, seed=2)
    return TargetSurface(s.points + layer_m * s.inward_normals(), s.frame, s.floor_depth,
                         s.boom_station, s.face_station)


def test_a_uniform_layer_is_measured_with_its_statistics(rough: World, before: TargetSurface,
                                                         cfg: Config) -> None:
    sc = spray(cfg.spray, target={"start_ahead_m": 10.0, "length_m": 2.0})
    m = measure_thickness(before, _after(rough, 0.100, noise_m=0.01).points, sc)
    st = m.stats
    assert st.mean_mm == pytest.approx(100.0, abs=2.0)
    assert st.within_tolerance > 0.99 and m.measured > 0.99
    # m³ per tunnel metre: the layer times the lining's arc length
    assert st.m3_per_m == pytest.approx(0.1 * st.area_m2 / 2.0, rel=0.03)
    assert st.cv < 0.05


def test_missing_after_data_and_objects_are_not_measured_and_become_deficits(
        rough: World, before: TargetSurface, cfg: Config) -> None:
    sc = spray(cfg.spray, target={"start_ahead_m": 10.0, "length_m": 2.0})
    after = _after(rough, 0.085)
    hole = (after.station > 10.8) & (after.station < 11.2) & (after.angle > 1.3) & (after.angle < 1.8)
    person = np.random.default_rng(0).uniform([10.9, -1.0, -1.5], [11.3, -0.6, 0.3], (3000, 3))
    m = measure_thickness(before, np.vstack([after.points[~hole], person]), sc)
    assert m.measured < 0.99
    assert m.stats.mean_mm == pytest.approx(85.0, abs=2.0)  # the person is not shotcrete
    assert m.stats.within_tolerance > m.measured - 0.03  # 85 is within 100 ± 20
    need = m.deficits(sc.measure.min_deficit_mm)
    s, a = np.meshgrid(need.stations, need.angles, indexing="ij")
    in_hole = (s > 10.85) & (s < 11.15) & (a > 1.35) & (a < 1.75) & m.mask
    assert np.allclose(need.mm[in_hole], 100.0)  # unmeasured: all of it is missing
    # 15 mm short elsewhere: not a deficit (a few cells where the test's layer, laid along the
    # rough rock's raw normals, measures thinner along the footprint normals)
    assert np.isfinite(need.mm[m.mask & ~in_hole & (s < 10.6)]).mean() < 0.01
    # the map file round trip gives the same deficits
    again = required_from_json(m.to_json(), sc.measure.min_deficit_mm)
    assert np.allclose(again.stations, need.stations, atol=1e-4)
    assert np.allclose(again.angles, need.angles, atol=1e-4)
    measured = np.isfinite(m.thickness_mm)
    differ = np.isnan(again.mm[measured]) != np.isnan(need.mm[measured])
    assert differ.mean() < 0.001  # the file keeps 0.1 mm: cells at the threshold may flip


def test_bad_inputs_are_clear_errors(before: TargetSurface, cfg: Config) -> None:
    with pytest.raises(PlanningError, match="after scan: the cloud is empty"):
        measure_thickness(before, np.zeros((0, 3)), cfg.spray)
    with pytest.raises(PlanningError, match="not a thickness map"):
        required_from_json({"map": {}}, 20.0)
    with pytest.raises(PlanningError, match="values for 2 stations"):
        required_from_json({"target_mm": 100, "map": {"stations_m": [1, 2], "angles_deg": [0, 1],
                                                      "thickness_mm": [[1.0]]}}, 20.0)


def test_the_measurement_grid_uses_the_configured_bridge(rough: World, before: TargetSurface, cfg: Config,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import daemon.planning.thickness as thickness

    seen = bridge_spy(monkeypatch, thickness)
    sc = spray(cfg.spray, target={"start_ahead_m": 10.0, "length_m": 2.0}, path={"bridge_m": 0.42})
    measure_thickness(before, _after(rough, 0.100).points, sc)
    assert seen == [0.42]

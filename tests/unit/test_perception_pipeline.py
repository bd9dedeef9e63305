"""The whole pipeline on small simulated scans with ground truth: the axis and centreline where
the truth is, the lining kept, people, vehicles, the duct and dust gone; and bad scans refused
with a reason instead of a wrong axis."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.geometry import angle_between
from daemon.perception.design import load_design
from daemon.perception.filters import angular_spacing, seen_through
from daemon.perception.frame import transform
from daemon.perception.pipeline import (
    NOISE,
    OBJECT,
    PART_FACE,
    PART_FLOOR,
    PART_LINING,
    PerceptionError,
    process_scan,
    scan_spacing,
    supported,
)
from drivers.lidar.scan import CLUTTER_LABELS, LABEL, LINING_LABELS
from drivers.sim.lidar import SimLidar, lidar_poses
from drivers.sim.scene_settings import PersonConfig, VehicleConfig
from drivers.sim.world import _cylinder, generate_world

SCENE = {"start_station_m": -2.0, "face_station_m": 16.0, "station_step_m": 0.2,
         "angle_step_deg": 1.0,
         "people": [PersonConfig(station_m=12.0, lateral_m=-2.5),
                    PersonConfig(station_m=6.0, lateral_m=3.0)],
         "vehicles": [VehicleConfig(station_m=2.0, lateral_m=2.2, length_m=5.0)]}


def simulate(cfg: Config, chain: Chain, seed: int, **world: object):  # type: ignore[no-untyped-def]
    w = generate_world(cfg.sim.world.model_copy(update={**SCENE, **world}), seed)
    lc = cfg.sim.lidar.model_copy(update={"points": 250_000})
    pose, _ = lidar_poses(chain, cfg.machine.lidar_mount, lc, lc.joints)
    scan = SimLidar(w, lc).scan(pose, seed)
    return w, transform(scan.points, pose), scan.labels, pose[:3, 3]


@pytest.fixture(scope="module")
def straight(cfg: Config, chain: Chain):  # type: ignore[no-untyped-def]
    return simulate(cfg, chain, 11)


@pytest.fixture(scope="module")
def curved(cfg: Config, chain: Chain):  # type: ignore[no-untyped-def]
    return simulate(cfg, chain, 12, curve_radius_m=-150.0, heading_deg=-3.0)


def input_class(result, n: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    v = result.voxel_of_input
    return np.where(v < 0, -1, result.voxel_class[np.maximum(v, 0)])


@pytest.mark.parametrize("scene", ["straight", "curved"])
def test_axis_centreline_and_cleaning_against_ground_truth(cfg: Config, scene: str,
                                                           request: pytest.FixtureRequest) -> None:
    world, points, labels, sensor = request.getfixturevalue(scene)
    r = process_scan(points, cfg.perception, load_design(cfg.perception.design), sensor)
    line = world.truth.centreline
    s = line.station_of(r.axis_point)
    # an 18 m tunnel and a quarter of the benchmark's rays: looser than the benchmark's targets
    assert np.degrees(angle_between(r.axis_direction, line.tangent(s))) < 0.4
    assert line.distance(r.axis_point) < 0.05
    assert line.distance(r.centreline_points(1.0)).max() < 0.08
    # the steel arches near the face (8 in the world, the far ones thinly sampled here) mark
    # the design axis
    assert len(r.arches) >= 4
    assert all(line.distance(a.centre) < 0.01 and abs(a.delta + 0.2) < 0.01 for a in r.arches)
    cls = input_class(r, len(points))
    kept = (cls >= 0) & (cls <= PART_FACE)
    lining = np.isin(labels, LINING_LABELS)
    clutter = np.isin(labels, CLUTTER_LABELS)
    assert kept[lining].mean() > 0.97
    assert clutter[kept].mean() < 0.005
    assert not kept[labels == LABEL["person"]].any()
    assert (cls[labels == LABEL["floor"]] == PART_FLOOR).mean() > 0.9
    assert (cls[labels == LABEL["face"]] == PART_FACE).mean() > 0.6
    c = r.counts
    assert c["surface"] + c["removed_noise"] + c["removed_objects"] == c["downsampled"]
    assert c["input"] == len(points) and c["surface"] == len(r.points)
    assert c["removed_objects"] == int((r.voxel_class == OBJECT).sum())
    assert c["removed_noise"] == int((r.voxel_class == NOISE).sum())
    # what stops the rays stays as obstacles for the boom (people, the duct), dust does not
    assert r.obstacles is not None and len(r.obstacles) > 0
    tree = cKDTree(r.obstacles)
    for name in ("person", "duct"):
        d, _ = tree.query(points[labels == LABEL[name]])
        assert np.mean(d < 0.15) > 0.9, name
    _, nearest = cKDTree(points).query(r.obstacles)
    assert np.mean(labels[nearest] == LABEL["dust"]) < 0.02


# a hanging cable (2 cm) and a pipe (3 cm) along the tunnel, free in the air near the sensor
CABLES = [((12.0, -2.0, 2.5), (0.0, 0.0, 1.0), 0.01, 2.0), ((11.0, -3.0, 2.0), (1.0, 0.0, 0.0), 0.015, 4.0)]


def test_dust_near_the_sensor_is_no_obstacle_and_a_thin_cable_is(cfg: Config, chain: Chain
                                                                  ) -> None:
    """The sim's dust (2 % of the rays, 0.5–6 m from the sensor) leaves no obstacle point away
    from a real object, and a thin cable and pipe seen as lines of points stay obstacles. (Before
    the solid test looked at each return's neighbours: 2–4 dust obstacles 0.3 m or more from any
    object on this scene and seeds 12, 13, and 37 % of the cable, 70 % of the pipe kept.)"""
    w = generate_world(cfg.sim.world.model_copy(update=SCENE), 11)
    verts, tris, labs = [w.vertices], [w.triangles], [w.labels]
    n = len(w.vertices)
    for base, axis, radius, length in CABLES:
        v, f = _cylinder(np.array(base), np.array(axis), radius, length)
        verts.append(v.astype(np.float32))
        tris.append(f + n)
        labs.append(np.full(len(f), LABEL["vehicle"], np.uint8))
        n += len(v)
    w = dataclasses.replace(w, vertices=np.vstack(verts), triangles=np.vstack(tris).astype(np.int32),
                            labels=np.concatenate(labs))
    lc = cfg.sim.lidar.model_copy(update={"points": 250_000})
    pose, _ = lidar_poses(chain, cfg.machine.lidar_mount, lc, lc.joints)
    scan = SimLidar(w, lc).scan(pose, 11)
    points, labels = transform(scan.points, pose), scan.labels
    r = process_scan(points, cfg.perception, load_design(cfg.perception.design), pose[:3, 3])
    assert r.obstacles is not None
    tree = cKDTree(r.obstacles)
    for base, axis, radius, length in CABLES:
        along = (points - base) @ np.array(axis)
        off = np.linalg.norm(points - base - along[:, None] * np.array(axis), axis=1)
        on = (along > 0) & (along < length) & (off < radius + 0.06)
        assert on.sum() > 40
        assert np.mean(tree.query(points[on])[0] < 0.05) > 0.85
    real = np.isin(labels, [LABEL["person"], LABEL["vehicle"], LABEL["duct"]])
    to_real, _ = cKDTree(points[real]).query(r.obstacles)
    _, nearest = cKDTree(points).query(r.obstacles)
    assert not np.any((to_real > 0.3) & (labels[nearest] == LABEL["dust"]))


def test_supported_tells_a_thin_line_of_returns_from_dust() -> None:
    """Rays in a cone reach a wall 10 m away, except a strip half a ray spacing wide (a cable)
    that stops them at 5 m; 2 % of the rays return from dust at random depths. The cable's
    returns lie on a surface with their neighbours along it, dust returns do not."""
    rng = np.random.default_rng(9)
    d = rng.normal(size=(100_000, 3))
    d[:, 0] = np.abs(d[:, 0]) + 3.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    spacing = scan_spacing(d)
    cable = np.abs(d[:, 1]) < 0.25 * spacing
    dust = ~cable & (rng.random(len(d)) < 0.02)
    rng_m = np.where(cable, 5.0, np.where(dust, rng.uniform(0.5, 6.0, len(d)), 10.0))
    rng_m += rng.normal(0.0, 0.015, len(d))
    on = supported(d * rng_m[:, None], np.zeros(len(d), dtype=np.int64), spacing, 3.0, 0.12, 2)
    assert cable.sum() > 50 and on[cable].mean() > 0.9
    assert on[dust].mean() < 0.01
    assert on[~cable & ~dust].mean() > 0.99


def test_the_scan_spacing_of_a_large_scan_is_its_own_not_its_samples() -> None:
    """The spacing is estimated on a thinned sample of a large scan; the figure is the scan's."""
    rng = np.random.default_rng(10)
    d = rng.normal(size=(600_000, 3))
    assert abs(scan_spacing(d) / np.sqrt(4 * np.pi / len(d)) - 1.0) < 0.05


def test_a_point_another_scan_saw_through_is_free_space() -> None:
    """A scan from the origin whose rays reach a wall 10 m away, except where a plate 5 m away
    stops them: a point 5 m out where the wall was seen is free space, one on the plate is not."""
    rng = np.random.default_rng(8)
    d = rng.normal(size=(60_000, 3))
    d[:, 0] = np.abs(d[:, 0]) + 2.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    plate = d[:, 1] > 0.05
    returns = d * np.where(plate, 5.0, 10.0)[:, None]
    probe = np.array([[5.0, -0.5, 0.0], [5.0, 0.8, 0.1]])  # beside the plate, on the plate
    free = seen_through(probe, np.zeros(3), returns, angular_spacing(d), 3.0, 0.3)
    assert free.tolist() == [True, False]


def test_result_parametrises_the_surface_and_its_normals_face_inward(cfg: Config, straight
                                                                      ) -> None:  # type: ignore[no-untyped-def]
    _world, points, _labels, sensor = straight
    r = process_scan(points, cfg.perception, load_design(cfg.perception.design), sensor)
    lining = r.part == PART_LINING
    back = r.centreline.point(r.station[lining], r.angle[lining], r.radius[lining])
    np.testing.assert_allclose(back, r.points[lining], atol=1e-6)
    inward = r.centreline.point(r.station) - r.points
    assert (np.einsum("ij,ij->i", r.normals[lining], inward[lining]) > 0).mean() > 0.99
    lo, hi = r.station_range
    assert all(lo <= sl.station <= hi for sl in r.slices) and len(r.slices) > 10
    out = r.to_json()
    assert set(out) == {"axis", "centreline", "slices", "counts", "timings_s"}
    assert set(out["slices"][0]) == {"station", "centre", "profile", "overbreak_m"}
    mid = r.slices[len(r.slices) // 2]
    seen = np.isfinite(mid.overbreak) & (np.sin(mid.angles) > 0.3)
    assert 0.05 < np.median(mid.overbreak[seen]) < 0.3  # the world's mean overbreak is 0.15


def test_the_papers_largest_cluster_keeps_what_stands_on_the_floor(cfg: Config, straight
                                                                   ) -> None:  # type: ignore[no-untyped-def]
    _world, points, labels, sensor = straight
    design = load_design(cfg.perception.design)
    # the objects step alone: no residual filter behind it
    pc = cfg.perception.model_copy(update={
        "denoise": cfg.perception.denoise.model_copy(update={"enabled": False})})
    paper = pc.model_copy(update={
        "objects": pc.objects.model_copy(update={"method": "largest_cluster"}),
        "floor": pc.floor.model_copy(update={"remove_first": False})})
    ours = input_class(process_scan(points, pc, design, sensor), len(points))
    theirs = input_class(process_scan(points, paper, design, sensor), len(points))
    standing = np.isin(labels, [LABEL["person"], LABEL["vehicle"]])
    assert ((theirs >= 0) & (theirs <= PART_FACE))[standing].mean() > \
        ((ours >= 0) & (ours <= PART_FACE))[standing].mean() + 0.1


def test_arches_are_marks_only_when_enabled(cfg: Config, straight) -> None:  # type: ignore[no-untyped-def]
    world, points, _labels, sensor = straight
    off = cfg.perception.model_copy(update={
        "arches": cfg.perception.arches.model_copy(update={"enabled": False})})
    r = process_scan(points, off, load_design(cfg.perception.design), sensor)
    assert r.arches == ()
    assert world.truth.centreline.distance(r.axis_point) < 0.05  # the rock alone still works


def test_timings_come_from_the_callers_clock(cfg: Config, straight) -> None:  # type: ignore[no-untyped-def]
    _, points, _, sensor = straight
    ticks = iter(range(1000))
    r = process_scan(points, cfg.perception, load_design(cfg.perception.design), sensor,
                     clock=lambda: float(next(ticks)))
    assert set(r.timings_s) >= {"downsample", "normals", "axis", "objects", "slices"}
    assert all(v == 1.0 for v in r.timings_s.values())
    r = process_scan(points, cfg.perception, load_design(cfg.perception.design), sensor)
    assert r.timings_s == {}


def test_scans_without_a_tunnel_are_refused(cfg: Config) -> None:
    design = load_design(cfg.perception.design)
    rng = np.random.default_rng(0)
    with pytest.raises(PerceptionError, match="needs at least"):
        process_scan(rng.normal(size=(100, 3)), cfg.perception, design)
    with pytest.raises(PerceptionError, match=r"no surface|no tunnel|not a tunnel"):
        process_scan(rng.uniform(-10, 10, (50_000, 3)), cfg.perception, design)
    xy = rng.uniform(-10, 10, (50_000, 2))
    with pytest.raises(PerceptionError):
        process_scan(np.column_stack([xy, 0.01 * rng.normal(size=50_000)]), cfg.perception,
                     design)
    far = rng.normal(size=(50_000, 3)) * 0.1 + [500.0, 0, 0]
    with pytest.raises(PerceptionError, match="within"):
        process_scan(far, cfg.perception, design, sensor=np.zeros(3))

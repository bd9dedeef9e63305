"""Thin objects hanging off the lining inside the denoise band (daemon/perception/pipeline.py,
[denoise] thin_*): a cable near the rock is no lining but an obstacle; steel arches and the mesh,
also in front of the rock, stay lining."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.perception.design import load_design
from daemon.perception.frame import transform
from daemon.perception.pipeline import NOISE, PART_FLOOR, PART_LINING, ScanResult, process_scan
from drivers.lidar.scan import LABEL
from drivers.sim.lidar import SimLidar, lidar_poses
from drivers.sim.world import World, _cylinder, generate_world

# the pipeline tests' short tunnel; the arches stand at 15.2, 14.2, … m
SCENE = {"start_station_m": -2.0, "face_station_m": 16.0, "station_step_m": 0.2,
         "angle_step_deg": 1.0}
STATION_M, ANGLE_DEG, RADIUS_M, HANG_M = 10.7, 95.0, 0.01, 1.5  # a 2 cm cable from the crown


def _cable(world: World) -> tuple[np.ndarray, np.ndarray]:
    """The cable's ends: fixed 5 cm deep in the rock, hanging radially into the tunnel."""
    assert world.truth is not None
    line, th = world.truth.centreline, np.radians(ANGLE_DEG)
    rock = float(world.truth.rock_radius(np.array([STATION_M]), np.array([th]))[0])
    _, lat, up = line.frame(np.array([STATION_M]))
    radial = np.cos(th) * lat[0] + np.sin(th) * up[0]
    centre = line.point(np.array([STATION_M]))[0]
    return centre + (rock + 0.05) * radial, centre + (rock - HANG_M) * radial


def _scan(cfg: Config, chain: Chain, cable: bool
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, ScanResult, np.ndarray]:
    w = generate_world(cfg.sim.world.model_copy(update=SCENE), 11)
    top, bottom = _cable(w)
    if cable:
        v, f = _cylinder(top, (bottom - top) / np.linalg.norm(bottom - top), RADIUS_M,
                         float(np.linalg.norm(bottom - top)))
        w = dataclasses.replace(
            w, vertices=np.vstack([w.vertices, v.astype(np.float32)]),
            triangles=np.vstack([w.triangles, f + len(w.vertices)]).astype(np.int32),
            labels=np.concatenate([w.labels, np.full(len(f), LABEL["vehicle"], np.uint8)]))
    lc = cfg.sim.lidar.model_copy(update={"points": 250_000})
    pose, _ = lidar_poses(chain, cfg.machine.lidar_mount, lc, lc.joints)
    scan = SimLidar(w, lc).scan(pose, 11)
    points = transform(scan.points, pose)
    r = process_scan(points, cfg.perception, load_design(cfg.perception.design), pose[:3, 3])
    v = r.voxel_of_input
    cls = np.where(v < 0, -1, r.voxel_class[np.maximum(v, 0)])
    # how far in front of the rock each return lies along the cable (negative: not on it)
    axis = (bottom - top) / np.linalg.norm(bottom - top)
    along = (points - top) @ axis
    off = np.linalg.norm(points - top - along[:, None] * axis, axis=1)
    front = np.where((scan.labels == LABEL["vehicle"]) & (off < RADIUS_M + 0.05), along - 0.05,
                     -1.0)
    return points, scan.labels, cls, front, r, pose[:3, 3]


@pytest.fixture(scope="module")
def with_cable(cfg: Config, chain: Chain):  # type: ignore[no-untyped-def]
    return _scan(cfg, chain, True)


def test_a_cable_hanging_in_the_band_in_front_of_the_rock_is_an_obstacle(with_cable) -> None:  # type: ignore[no-untyped-def]
    """The cable's returns 0.2–0.6 m in front of the rock (inside [denoise] inside_m: before, all
    of them were lining and sprayed as rock) are mostly not lining, and are obstacles."""
    points, _, cls, front, r, _ = with_cable
    near = (front > 0.2) & (front < 0.6)
    assert near.sum() >= 10
    assert np.mean(cls[near] == PART_LINING) < 0.2
    assert r.obstacles is not None
    d, _ = cKDTree(r.obstacles).query(points[near])
    assert np.mean(d < 0.05) > 0.75
    # the part further out was an obstacle before and still is
    far = front > 0.7
    assert far.sum() >= 10 and np.mean(cKDTree(r.obstacles).query(points[far])[0] < 0.05) > 0.8


def test_steel_arches_and_mesh_stay_lining_beside_a_cable(cfg: Config, with_cable  # type: ignore[no-untyped-def]
                                                          ) -> None:
    """Arches (20 cm proud of the design line) and the mesh lie in front of the rock too: they
    stay lining (or floor at its edge), none of them becomes an obstacle, and the rock loses no
    more than 0.05 % of its returns to the thin-object test (against the test switched off)."""
    points, labels, cls, _, r, sensor = with_cable
    assert r.obstacles is not None
    _, nearest = cKDTree(points).query(r.obstacles)
    for name in ("arch", "mesh"):
        on = labels == LABEL[name]
        assert on.sum() > 1000
        assert np.isin(cls[on], [PART_LINING, PART_FLOOR]).mean() > 0.999, name
        assert np.count_nonzero(labels[nearest] == LABEL[name]) <= 0.0005 * on.sum(), name
    off_cfg = cfg.perception.model_copy(
        update={"denoise": cfg.perception.denoise.model_copy(update={"thin_width_m": 0.0})})
    rock = labels == LABEL["surface"]
    r0 = process_scan(points, off_cfg, load_design(cfg.perception.design), sensor)
    v = r0.voxel_of_input
    cls0 = np.where(v < 0, -1, r0.voxel_class[np.maximum(v, 0)])
    lost = np.count_nonzero(rock & (cls == NOISE)) - np.count_nonzero(rock & (cls0 == NOISE))
    assert lost <= 0.0005 * rock.sum()


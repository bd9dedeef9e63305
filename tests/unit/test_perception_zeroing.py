"""Zeroing (paper §2.1), the mount estimate from one scan, and merging scans by FK then ICP."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.mount import mount_matrix
from daemon.perception.frame import transform
from daemon.perception.merge import merge_scans
from daemon.perception.zeroing import CalibrationError, from_scan, from_two_scans, paper_yaw
from drivers.sim.lidar import SimLidar, lidar_poses
from drivers.sim.world import generate_world

REF = np.array([1.5, 0.0, -0.35])


@settings(max_examples=30, deadline=None)
@given(yaw=st.floats(-170, 170))
def test_paper_yaw_undoes_a_pure_yaw_error(yaw: float) -> None:
    seen = Rotation.from_euler("z", -yaw, degrees=True).apply(REF)
    np.testing.assert_allclose(paper_yaw(seen, REF), [0.0, 0.0, yaw], atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(roll=st.floats(-2, 2), pitch=st.floats(-2, 2), yaw=st.floats(-3, 3),
       slew=st.floats(-0.5, 0.5), lift=st.floats(0.0, 0.6))
def test_one_scan_and_the_picked_point_give_all_three_angles(cfg: Config, chain: Chain,
                                                             roll: float, pitch: float,
                                                             yaw: float, slew: float,
                                                             lift: float) -> None:
    m = cfg.machine.lidar_mount
    e = np.array([roll, pitch, yaw])
    q = np.array([slew, lift, 0.5, -lift, 0.0, 0.3, 0.0, 0.0])
    L = chain.link_pose(q, m.link)
    Rt = L[:3, :3] @ mount_matrix(m, e)[:3, :3]
    Rn = L[:3, :3] @ mount_matrix(m)[:3, :3]
    axis = np.array([np.cos(0.1), np.sin(0.1), 0.02])
    seen_floor, seen_axis = Rn @ Rt.T @ np.array([0.0, 0.0, 1.0]), Rn @ Rt.T @ axis
    picked = mount_matrix(m, e)[:3, :3].T @ mount_matrix(m)[:3, :3] @ REF
    np.testing.assert_allclose(from_scan(picked, REF, m, L, seen_floor, seen_axis), e, atol=0.02)


@pytest.fixture(scope="module")
def two_scans(cfg: Config, chain: Chain):  # type: ignore[no-untyped-def]
    w = generate_world(cfg.sim.world.model_copy(update={
        "start_station_m": -4.0, "station_step_m": 0.2, "angle_step_deg": 1.0}), 8)
    lc = cfg.sim.lidar.model_copy(update={"points": 120_000})
    sim = SimLidar(w, lc)
    q1 = np.array(lc.joints)
    q2 = q1 + np.array([0.15, 0.1, 0.0, -0.25, 0.0, 0.0, 0.0, 0.0])
    out = []
    for q, seed in ((q1, 1), (q2, 2)):
        true, _ = lidar_poses(chain, cfg.machine.lidar_mount, lc, q)
        out.append((q, sim.scan(true, seed).points, true))
    return out


def test_merging_refines_a_wrong_pose_by_icp(cfg: Config, two_scans) -> None:  # type: ignore[no-untyped-def]
    (_, s1, T1), (_, s2, T2) = two_scans
    err = np.eye(4)
    err[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.2, 0.4], degrees=True).as_matrix()
    err[:3, 3] = [0.05, -0.04, 0.03]
    base1, base2 = transform(s1, T1), transform(s2, err @ T2)
    merged, (eye, corr) = merge_scans([base1, base2], cfg.perception.merge)
    assert len(merged) == len(s1) + len(s2)
    np.testing.assert_allclose(eye, np.eye(4))
    fixed = transform(base2, corr)
    truth = transform(s2, T2)
    before = np.linalg.norm(base2 - truth, axis=1).mean()
    after = np.linalg.norm(fixed - truth, axis=1).mean()
    assert before > 0.05 and after < 0.3 * before
    # the same scans merge the same way every time (Open3D's threaded sums rounded away)
    np.testing.assert_array_equal(corr, np.round(corr, 12))
    again, (_, corr2) = merge_scans([base1, base2], cfg.perception.merge)
    np.testing.assert_array_equal(corr2, corr)
    np.testing.assert_array_equal(again, merged)


def test_scans_that_do_not_overlap_cannot_calibrate(cfg: Config, chain: Chain,
                                                       two_scans) -> None:  # type: ignore[no-untyped-def]
    (q1, s1, _), _ = two_scans
    m = cfg.machine.lidar_mount
    L = chain.link_pose(q1, m.link)
    far = L.copy()
    far[:3, 3] += [50.0, 0.0, 0.0]
    with pytest.raises(CalibrationError, match="overlap"):
        from_two_scans(s1, s1, L, far, m, cfg.perception.calibration)


def test_merged_scans_keep_each_scans_returns_within_range_of_its_own_sensor(
        cfg: Config, chain: Chain, two_scans) -> None:  # type: ignore[no-untyped-def]
    """Each scan is cropped by its own sensor's range; the merged cloud is not cropped again by
    the first sensor's (which would drop the second scan's far returns)."""
    from daemon.perception.design import load_design
    from daemon.perception.scans import perceive

    (q1, s1, _), (q2, s2, _) = two_scans
    pc = cfg.perception.model_copy(update={"frame": cfg.perception.frame.model_copy(update={"max_range_m": 10.0})})
    r = perceive([s1, s2], pc, load_design(pc.design, cfg.directory), chain, cfg.machine.lidar_mount, [q1, q2])
    assert r.counts["input"] > 0.5 * (len(s1) + len(s2))
    assert (r.voxel_of_input >= 0).all()

"""The scan job with a further scan pose: the boom moves there with the spray off (planned clear of
the first scan's cloud), scans again and the scans are merged; an abort while it moves is a
controlled stop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from daemon.config import Config
from tests.integration.conftest import Daemon

# tele1 and tele2 out by 0.4 m and 0.2 m from [sim] start_joints: a move of a few seconds
POSE = [0.0, 0.2, 0.9, -0.2, 0.0, 0.5, 0.0, 0.0]


@pytest.fixture
def test_cfg(test_cfg: Config) -> Config:
    jobs = test_cfg.daemon.jobs.model_copy(update={"scan_poses": [POSE]})
    return dataclasses.replace(test_cfg, daemon=test_cfg.daemon.model_copy(update={"jobs": jobs}))


def _start_joints(daemon: Daemon) -> list[float]:
    """The boom's joints at start-up ([sim] start_joints)."""
    return list(daemon.service.cfg.daemon.sim.start_joints)


async def test_a_scan_from_two_poses_is_merged_and_leaves_the_boom_at_the_second(daemon: Daemon) -> None:
    assert (await daemon.post("/api/jobs/scan")).status_code == 202
    s = await daemon.wait("the move", lambda s: s["job"] is not None and s["job"]["phase"].startswith("moving"))
    assert s["state"] == "scanning" and s["valves"] == "active"
    s = await daemon.wait("the scan", lambda s: s["state"] == "idle" and s["scan"] is not None)
    assert s["valves"] == "hold" and not s["faults"]
    measured = np.array([j["measured"] for j in s["joints"]], dtype=float)
    metres = np.array([j["unit"] == "m" for j in s["joints"]])
    target = np.where(metres, POSE, np.degrees(POSE))
    assert (np.abs(measured - target) < np.where(metres, 0.02, 0.5)).all()  # at the pose, held there
    start = _start_joints(daemon)
    assert abs(measured[2] - start[2]) > 0.3  # tele1 went out 0.4 m to get there
    events = (await daemon.client.get("/api/events")).json()
    done = [e["message"] for e in events if "done:" in e["message"] and "scan" in e["message"]]
    assert done and "from 2 poses (merged)" in done[0]


async def test_an_abort_while_the_boom_moves_to_a_scan_pose_stops_it_first(daemon: Daemon) -> None:
    assert (await daemon.post("/api/jobs/scan")).status_code == 202
    await daemon.wait("the move", lambda s: s["job"] is not None and s["job"]["phase"].startswith("moving"))
    r = await daemon.post("/api/abort")
    assert r.status_code == 200 and r.json()["state"] == "stopping"
    s = await daemon.wait("the stop", lambda s: s["state"] == "idle")
    assert s["scan"] is None and s["valves"] == "hold" and not s["faults"]
    assert (await daemon.post("/api/jobs/scan")).status_code == 202  # the machine takes jobs again

"""Trajectory timing and joint trajectories, null-space smoothing, and the executor's pause,
resume, abort and fault (a controlled stop along the path, never a step)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.control.executor import Executor, ExecutorError
from daemon.control.settings import ExecutorConfig
from daemon.control.trajectory import JointTrajectory, TrajectoryError, path_times
from daemon.kinematics.chain import Chain

LINE = np.stack([np.linspace(0, 3, 31), np.zeros(31), np.zeros(31)], axis=1)


@settings(max_examples=30, deadline=None)
@given(speed=st.floats(0.05, 1.0), lead=st.floats(0.0, 1.0))
def test_path_times_give_constant_speed_between_the_leads(speed: float, lead: float) -> None:
    t = path_times(LINE, speed, lead, lead)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    s = LINE[:, 0]
    mid = (s >= lead + 1e-9) & (s <= 3 - lead - 1e-9)
    if mid.sum() >= 2:
        assert np.allclose(np.diff(s[mid]) / np.diff(t[mid]), speed)
    assert t[-1] == pytest.approx((3 - 2 * lead) / speed + 4 * lead / speed)


def test_path_times_reject_leads_longer_than_the_path() -> None:
    with pytest.raises(TrajectoryError, match="no longer than the path"):
        path_times(LINE, 0.3, 2.0, 2.0)


def test_trajectory_passes_its_knots_and_rests_at_both_ends(chain: Chain) -> None:
    t = np.array([0.0, 1.0, 2.5, 4.0])
    q = np.linspace(chain.mid, chain.mid + 0.2, 4)
    traj = JointTrajectory.through(t, q)
    for ti, qi in zip(t, q, strict=True):
        assert np.allclose(traj.position(ti), qi)
    assert np.allclose(traj.velocity(0.0), 0) and np.allclose(traj.velocity(4.0), 0)
    assert np.allclose(traj.velocity(9.0), 0) and np.allclose(traj.position(9.0), q[-1])
    per_joint = traj.velocity(np.linspace(0.5, 3.5, 8))
    assert per_joint.shape == (8,)


def test_limit_factor_and_scaling_bring_a_fast_move_within_the_limits(chain: Chain) -> None:
    traj = JointTrajectory.through([0.0, 0.5], [chain.mid, chain.mid + 0.3])
    f = traj.limit_factor(chain)
    assert f > 1
    assert traj.scaled(f).limit_factor(chain) == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("times, q", [([0.0, 0.0], [[0] * 8, [1] * 8]),
                                      ([0.0, 1.0], [[0] * 8, [np.nan] * 8])])
def test_bad_trajectories_are_rejected(times: list[float], q: list[list[float]]) -> None:
    with pytest.raises(TrajectoryError):
        JointTrajectory.through(times, q)


def executor(chain: Chain, cfg: ExecutorConfig | None = None) -> Executor:
    traj = JointTrajectory.through([0.0, 10.0], [chain.mid, chain.mid + 0.5])
    return Executor(traj, cfg or ExecutorConfig())


def test_pause_slows_to_a_stop_along_the_path_and_resume_continues(chain: Chain) -> None:
    ex = executor(chain)
    ex.start()
    preview = np.zeros(8)
    for _ in range(300):
        ex.tick(0.01, preview)
    tau_at_pause = ex.tau
    ex.pause()
    vs = []
    for _ in range(150):
        vs.append(ex.tick(0.01, preview).v)
    vs = np.array(vs)
    assert ex.phase == "paused" and ex.rate == 0.0
    assert np.allclose(vs[-1], 0.0)
    # the reference velocity falls smoothly: no step larger than one tick's share of the stop
    v_full = np.abs(ex.trajectory.velocity(tau_at_pause)).max()
    assert np.abs(np.diff(vs, axis=0)).max() <= v_full * 0.01 / ex.cfg.stop_time_s * 1.5
    frozen = ex.tau
    for _ in range(50):
        ex.tick(0.01, preview)
    assert ex.tau == frozen
    ex.resume()
    for _ in range(150):
        ex.tick(0.01, preview)
    assert ex.phase == "running" and ex.tau > frozen


def test_abort_stops_along_the_path_then_holds(chain: Chain) -> None:
    ex = executor(chain)
    ex.start()
    for _ in range(300):
        ex.tick(0.01, np.zeros(8))
    ex.abort()
    for _ in range(200):
        r = ex.tick(0.01, np.zeros(8))
    assert ex.phase == "aborted" and ex.finished
    assert np.allclose(r.v, 0.0)
    assert np.allclose(r.q, ex.trajectory.position(ex.tau))
    assert 3.0 < ex.tau < 5.0


def test_fault_stops_at_once_and_deactivates(chain: Chain) -> None:
    ex = executor(chain)
    ex.start()
    ex.tick(0.01, np.zeros(8))
    ex.fault()
    assert ex.phase == "faulted" and not ex.active and ex.finished


def test_end_of_path_waits_for_the_joints_to_settle(chain: Chain) -> None:
    ex = executor(chain)
    ex.start()
    end = ex.trajectory.position(10.0)
    for _ in range(1001):
        ex.tick(0.01, np.zeros(8), end + 0.01)
    assert ex.phase == "settling"
    ex.tick(0.01, np.zeros(8), end)
    assert ex.phase == "done"
    assert ex.progress().fraction == pytest.approx(1.0)


def test_commands_that_do_not_apply_are_refused(chain: Chain) -> None:
    ex = executor(chain)
    with pytest.raises(ExecutorError, match="cannot pause"):
        ex.pause()
    ex.start()
    with pytest.raises(ExecutorError, match="cannot start"):
        ex.start()
    with pytest.raises(ExecutorError, match="cannot resume"):
        ex.resume()


def test_the_reference_stays_within_the_joint_limits(chain: Chain) -> None:
    """A spline through knots on tele1's upper limit overshoots it between them; with the limits
    given, the executor's reference stops at the limit and feeds no speed past it."""
    j = chain.index("tele1")
    q = np.tile(chain.mid, (4, 1))
    q[:, j] = [chain.upper[j] - 0.5, chain.upper[j], chain.upper[j], chain.upper[j] - 0.5]
    traj = JointTrajectory.through([0.0, 1.0, 1.4, 2.4], q)
    t = np.linspace(0.0, traj.duration, 481)
    assert np.asarray(traj.spline(t))[:, j].max() > chain.upper[j] + 1e-3  # the overshoot
    ex = Executor(traj, ExecutorConfig(), (chain.lower, chain.upper))
    ex.start()
    refs = [ex.tick(0.005, np.zeros(8)) for _ in range(480)]
    top = np.array([r.q[j] for r in refs])
    assert top.max() <= chain.upper[j] and np.isclose(top.max(), chain.upper[j])
    assert all(r.v[j] <= 0.0 for r in refs if r.q[j] >= chain.upper[j])

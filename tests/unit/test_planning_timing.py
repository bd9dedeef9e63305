"""Time parameterisation: the asked nozzle speed, at rest at both ends, slower wherever a joint
would exceed its speed or acceleration limit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.config import Config
from daemon.control.trajectory import rest_to_rest_s
from daemon.planning.timing import _forward, _segment_shares, pass_trajectory, time_path
from daemon.planning.transit import Transit


def _along_x(x: np.ndarray) -> np.ndarray:
    """Nozzle positions on the x axis at x (N,) m."""
    return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])


def test_min_plus_closed_form_equals_the_recursion() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        n = int(rng.integers(2, 60))
        limit2 = rng.uniform(0, 1, n)
        gain = rng.uniform(0, 0.3, n - 1)
        w = np.empty(n)
        w[0] = limit2[0]
        for i in range(1, n):
            w[i] = min(limit2[i], w[i - 1] + gain[i - 1])
        assert np.allclose(_forward(limit2, gain), w)


def test_free_joints_give_the_asked_speed_between_rest_at_the_ends(cfg: Config) -> None:
    x = np.arange(0.0, 10.0, 0.1)
    pos = _along_x(x)
    q = np.zeros((len(x), 8))
    tm = time_path(pos, q, np.full(len(x), 0.3), np.ones(8), np.ones(8), cfg.spray.timing)
    assert tm.speed[0] == 0.0 and tm.speed[-1] == 0.0
    assert np.allclose(tm.speed[1:-1], 0.3)
    assert np.all(np.diff(tm.times) > 0)
    # from rest and to rest over one segment each (at the mean speed 0.15), cruise in between
    assert tm.times[-1] == pytest.approx(9.7 / 0.3 + 2 * 0.1 / 0.15, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(gain=st.floats(0.1, 20.0), speed=st.floats(0.05, 0.6), wiggle=st.floats(0.0, 0.3))
def test_joint_limits_are_kept_and_the_nozzle_slows_only_where_needed(cfg: Config, gain: float,
                                                                      speed: float,
                                                                      wiggle: float) -> None:
    """A joint that moves ``gain`` rad per metre of path, wiggling: the executed spline through
    the points (sampled within every piece) keeps the joint's speed and acceleration limits, and
    the nozzle never exceeds the ask."""
    tc = cfg.spray.timing
    s = np.arange(0.0, 6.0, 0.1)
    pos = _along_x(s)
    q = np.zeros((len(s), 8))
    q[:, 0] = gain * s / 10.0 + wiggle * np.sin(4.0 * s)
    vmax, amax = np.full(8, 0.3), np.full(8, 0.6)
    tm = time_path(pos, q, np.full(len(s), speed), vmax, amax, tc)
    traj, _ = pass_trajectory(pos, tm.times, q, [])
    v_share, a_share = _segment_shares(traj, vmax * tc.limit_fraction, amax * tc.limit_fraction, 16)
    assert v_share.max() <= 1.02 and a_share.max() <= 1.02
    assert tm.speed.max() <= speed + 1e-12
    assert tm.speed_ratio <= 1.0 and tm.accel_ratio <= 1.0


def test_holes_are_timed_by_the_joints_running_straight_across_them(cfg: Config) -> None:
    """Points 10–14 have no joints and a joint turns 3 rad from point 9 to point 15: the nozzle is
    slowed over the hole so that the executed spline keeps the joint's limits (timed by the
    nozzle alone, the hole's 0.6 m would take 3 s, the joint asks 3.3 s at 0.9 rad/s); away from
    the hole, where the joints hold still, the nozzle keeps the asked speed."""
    tc = cfg.spray.timing
    x = np.arange(0.0, 4.0, 0.1)
    pos = _along_x(x)
    q = np.zeros((len(x), 8))
    q[15:, 0] = 3.0
    q[10:15] = np.nan
    tm = time_path(pos, q, np.full(len(x), 0.2), np.ones(8), np.ones(8), tc)
    assert tm.times[15] - tm.times[9] >= 3.0 / tc.limit_fraction
    traj, _ = pass_trajectory(pos, tm.times, q, [])
    v_share, a_share = _segment_shares(traj, np.full(8, tc.limit_fraction), np.full(8, tc.limit_fraction), 16)
    assert v_share.max() <= 1.02 and a_share.max() <= 1.02
    assert np.allclose(tm.speed[2:5], 0.2) and np.allclose(tm.speed[-5:-2], 0.2)


def _transit(q: np.ndarray, start: int, end: int, via: np.ndarray) -> Transit:
    legs = np.stack([q[start], via, q[end]])
    return Transit(start, end, legs, rest_to_rest_s(legs, np.ones(8), np.ones(8)), 1.0)


def test_a_transit_stops_the_nozzle_and_runs_straight_legs_through_its_via(cfg: Config) -> None:
    """A long move from point 9 to point 12 (holes between) through a via posture: the nozzle is
    at rest at both ends, the span takes the legs' least time, and the executed trajectory runs
    each leg along the straight line between its postures, at rest at the via."""
    tc = cfg.spray.timing
    x = np.arange(0.0, 3.0, 0.1)
    pos = _along_x(x)
    q = np.zeros((len(x), 8))
    q[12:, 0] = 1.0
    q[10:12] = np.nan
    via = np.zeros(8)
    via[1] = 0.8  # out of the way and back: not on the line from point 9 to point 12
    tr = _transit(q, 9, 12, via)
    tm = time_path(pos, q, np.full(len(x), 0.2), np.ones(8), np.ones(8), tc, [tr])
    assert tm.speed[9] == 0.0 and tm.speed[12] == 0.0 and tm.speed[8] > 0.0
    assert tm.times[12] - tm.times[9] == pytest.approx(tr.duration)
    traj, where = pass_trajectory(pos, tm.times, q, [tr])
    assert list(where[8:12]) == [8, 9, -1, 12]
    k = int(np.flatnonzero(where == -1)[0])
    assert traj.rest[k - 1:k + 2].all()
    for a, b in ((k - 1, k), (k, k + 1)):
        mid = np.linspace(traj.times[a], traj.times[b], 7)
        qs = traj.spline(mid)
        f = (qs - traj.q[a]) @ (traj.q[b] - traj.q[a]) / np.sum((traj.q[b] - traj.q[a]) ** 2)
        assert np.allclose(qs, traj.q[a] + f[:, None] * (traj.q[b] - traj.q[a]), atol=1e-12)
    assert np.allclose(traj.spline(traj.times[k - 1:k + 2], 1), 0.0)

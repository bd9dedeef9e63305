"""Time-parameterised joint trajectories: a nozzle path's timing and the joint motion through it.

A path of nozzle points gets its times from a speed profile along its length (accelerate from rest
over a lead-in distance, constant spraying speed, decelerate over a lead-out); the joint solutions
at those times are joined by a cubic spline, at rest at both ends. Knots marked at rest split it
into pieces, each its own clamped spline: a piece of two knots is a straight joint-space move from
rest to rest, which is how a planned transit (spray off, via postures) runs exactly along the legs
its clearance check looked at.
``limit_factor`` says how much slower the motion must be to respect every joint's speed and
acceleration limits, and ``scaled`` slows it down uniformly, so a path that asks too much is
slowed (and reported), never executed beyond the machine's limits.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from daemon.kinematics.chain import F64, Chain


class TrajectoryError(ValueError):
    """Times or joint values that cannot make a trajectory."""


def path_times(positions: ArrayLike, speed_m_s: float, lead_in_m: float, lead_out_m: float) -> F64:
    """Times (N,) at which a nozzle moving along the polyline ``positions`` (N, 3) passes each
    point: constant acceleration from rest over the first ``lead_in_m`` metres, ``speed_m_s``, then
    constant deceleration to rest over the last ``lead_out_m`` metres."""
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or not np.isfinite(p).all():
        raise TrajectoryError("path positions must be (N ≥ 2, 3) finite numbers")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    length = s[-1]
    if not speed_m_s > 0 or lead_in_m < 0 or lead_out_m < 0 or lead_in_m + lead_out_m > length:
        raise TrajectoryError(f"speed must be positive and the leads ({lead_in_m:.3f} + "
                              f"{lead_out_m:.3f} m) no longer than the path ({length:.3f} m)")
    v = speed_m_s
    t_in = 2 * lead_in_m / v
    cruise_end = length - lead_out_m
    t_cruise_end = t_in + (cruise_end - lead_in_m) / v
    t_out = 2 * lead_out_m / v
    t = np.empty_like(s)
    a_in = s <= lead_in_m
    t[a_in] = t_in * np.sqrt(s[a_in] / lead_in_m) if lead_in_m > 0 else 0.0
    mid = (s > lead_in_m) & (s <= cruise_end)
    t[mid] = t_in + (s[mid] - lead_in_m) / v
    end = s > cruise_end
    # decelerating: remaining distance r = v·τ²/(2·t_out) for time τ before the end
    remaining = length - s[end]
    t[end] = t_cruise_end + t_out - t_out * np.sqrt(np.clip(remaining / lead_out_m, 0, 1))
    return t


def rest_to_rest_s(q: ArrayLike, max_speed: F64, max_accel: F64) -> F64:
    """The least durations (K−1,) of the straight moves between consecutive postures q (K, n),
    each from rest to rest as a two-knot piece runs it (q = a + (b − a)·(3σ² − 2σ³): peak speed
    1.5·Δ/T, peak acceleration 6·Δ/T²), within every joint's limits."""
    d = np.abs(np.diff(np.asarray(q, dtype=float), axis=0))
    return np.max(np.maximum(1.5 * d / max_speed, np.sqrt(6.0 * d / max_accel)), axis=1)


@dataclass(frozen=True)
class JointTrajectory:
    """Joint positions as a function of trajectory time, at rest at both ends and at the knots
    marked ``rest``."""

    times: F64  # (N,) knot times, from 0
    q: F64  # (N, n) knot positions
    rest: NDArray[np.bool_]  # (N,) knots where the joints stop (always the first and last)
    spline: CubicHermiteSpline

    @classmethod
    def through(cls, times: ArrayLike, q: ArrayLike, rest: ArrayLike | None = None) -> JointTrajectory:
        """The clamped cubic spline through the knots, one piece between each two knots at rest
        (a piece of two knots: the straight joint-space move, rest to rest)."""
        t = np.asarray(times, dtype=float)
        qq = np.asarray(q, dtype=float)
        if t.ndim != 1 or qq.ndim != 2 or len(t) != len(qq) or len(t) < 2:
            raise TrajectoryError("need N ≥ 2 times and an (N, n) array of joint positions")
        if not (np.isfinite(t).all() and np.isfinite(qq).all()):
            raise TrajectoryError("trajectory times and joint positions must be finite "
                                  "(unreachable points have no joint solution)")
        if np.any(np.diff(t) <= 0):
            raise TrajectoryError("trajectory times must increase strictly")
        stop = np.zeros(len(t), dtype=bool) if rest is None else np.array(rest, dtype=bool)
        if stop.shape != t.shape:
            raise TrajectoryError(f"rest marks must be one per knot ({len(t)}), got {stop.shape}")
        stop[[0, -1]] = True
        t = t - t[0]
        slope = np.zeros_like(qq)
        ends = np.flatnonzero(stop)
        for a, b in itertools.pairwise(ends):
            if b - a > 1:
                piece = slice(a, b + 1)
                slope[piece] = CubicSpline(t[piece], qq[piece], bc_type="clamped", axis=0)(t[piece], 1)
        slope[stop] = 0.0
        return cls(t, qq, stop, CubicHermiteSpline(t, qq, slope, axis=0))

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def position(self, t: float) -> F64:
        return self.spline(min(max(t, 0.0), self.duration))

    def velocity(self, t: ArrayLike) -> F64:
        """Velocity at time t, or per joint at its own time when t is (n,); zero outside."""
        tt = np.asarray(t, dtype=float)
        inside = (tt >= 0.0) & (tt <= self.duration)
        v = self.spline(np.minimum(np.maximum(tt, 0.0), self.duration), 1)
        if tt.ndim == 0:
            return v if inside else np.zeros_like(v)
        return np.where(inside, np.diagonal(v), 0.0)

    def acceleration(self, t: float) -> F64:
        return self.spline(min(max(t, 0.0), self.duration), 2)

    def limit_factor(self, chain: Chain, samples_per_knot: int = 8) -> float:
        """How many times longer the motion must take to respect every joint's speed and
        acceleration limit (≤ 1: it already does)."""
        t = np.linspace(0.0, self.duration, samples_per_knot * len(self.times))
        v = np.abs(self.spline(t, 1)).max(axis=0)
        a = np.abs(self.spline(t, 2)).max(axis=0)
        return float(max(np.max(v / chain.max_speed), np.sqrt(np.max(a / chain.max_accel))))

    def scaled(self, factor: float) -> JointTrajectory:
        """The same path, ``factor`` times slower."""
        return JointTrajectory.through(self.times * factor, self.q, self.rest)

    def within_limits(self, chain: Chain, margin: float = 1.02) -> tuple[JointTrajectory, float]:
        """This trajectory, or the same path slowed uniformly until every joint keeps its speed
        and acceleration limits (with ``margin`` to spare); and the slowdown (1: unchanged)."""
        factor = self.limit_factor(chain)
        if factor <= 1.0:
            return self, 1.0
        return self.scaled(factor * margin), factor * margin

    @classmethod
    def legs(cls, chain: Chain, q: ArrayLike, slowdown: float = 1.0) -> JointTrajectory:
        """Straight moves from rest to rest through the postures q (K ≥ 2, n), each taking
        ``slowdown`` times the least time the joint limits allow (at least a second)."""
        qq = np.asarray(q, dtype=float)
        seconds = np.maximum(rest_to_rest_s(qq, chain.max_speed, chain.max_accel) * slowdown, 1.0)
        return cls.through(np.concatenate([[0.0], np.cumsum(seconds)]), qq, np.ones(len(qq), dtype=bool))

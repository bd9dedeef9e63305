"""Time parameterisation: the nozzle at the asked speed along the path, slower wherever a joint
would exceed its speed or acceleration limit, at rest at both ends of a pass.

On the polyline of path points (arc length S, joints q) every segment has dq/ds = g. A node's
speed is capped by each joint's speed limit (v·|g| ≤ v̇max on both adjacent segments) and, for the
turns of the path, by the change of g across the node (|Δg/ΔS|·v² ≤ (1 − share)·amax); speeding
up and slowing down along a segment may use share·amax / |g|. The forward and backward passes of
v² ≤ v_prev² + 2·a·Δs are min-plus recursions with an exact closed form
(``np.minimum.accumulate``), so no loop over points is needed. The resulting joint speeds and
accelerations are checked by finite differences and the caps tightened where the discretisation
still exceeds a limit.

Holes (points without joints) are timed as if the joints ran straight across them (the executed
spline does, through the reachable points on either side), so the joints' limits also pace the
nozzle over a hole. A transit (a long move, spray off, run as rest-to-rest legs) stops the nozzle
at both its ends and takes the duration its legs need over the segments it spans.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from daemon.control.trajectory import JointTrajectory, TrajectoryError
from daemon.planning.settings import TimingConfig
from daemon.planning.surface import F64
from daemon.planning.transit import Transit


@dataclass(frozen=True)
class Timing:
    """times (N,) s from the start of the pass, node speeds (N,) m/s, segment durations (N−1,),
    and the largest joint speed and acceleration as shares of their limits."""

    times: F64
    speed: F64
    dt: F64
    speed_ratio: float
    accel_ratio: float


def _forward(limit2: F64, gain: F64) -> F64:
    """w_i = min(limit2_i, w_{i−1} + gain_{i−1}) for all i, in closed form."""
    acc = np.concatenate([[0.0], np.cumsum(gain)])
    return acc + np.minimum.accumulate(limit2 - acc)


def _profile(limit: F64, a_seg: F64, ds: F64) -> F64:
    lim2 = limit ** 2
    lim2[0] = lim2[-1] = 0.0
    gain = 2.0 * a_seg * ds
    w = _forward(lim2, gain)
    w = np.minimum(w, _forward(w[::-1], gain[::-1])[::-1])
    return np.sqrt(np.maximum(w, 0.0))


def _durations(v: F64, ds: F64, a_seg: F64) -> F64:
    vs = v[:-1] + v[1:]
    rest = 2.0 * np.sqrt(ds / np.maximum(a_seg, 1e-9))  # rest to rest over one segment
    return np.where(vs > 1e-12, 2.0 * ds / np.maximum(vs, 1e-12), rest)


def bridged(q: F64, s: F64) -> F64:
    """Joint rows q (N, n) with the NaN rows (holes) filled by straight lines along ``s`` (N,)
    between the reachable rows on either side (held at the first or last reachable row beyond
    them; zeros if none is reachable)."""
    ok = ~np.isnan(q[:, 0])
    if not ok.any():
        return np.zeros_like(q)
    return np.column_stack([np.interp(s, s[ok], q[ok, j]) for j in range(q.shape[1])])


def _arc_length(positions: F64) -> F64:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])


def pass_trajectory(positions: F64, times: F64, q: F64, transits: Sequence[Transit]
                    ) -> tuple[JointTrajectory, NDArray[np.int64]]:
    """A pass's executed joint trajectory, from its first reachable point to its last, and each
    knot's path index (−1: a via posture). The knots: every point of ``positions`` (N, 3) at
    ``times`` (N,), with the joints of holes in ``q`` (NaN rows) bridged along the path
    (:func:`bridged`), except the points inside a transit's span; between a transit's ends, its
    via postures. The ends and vias are at rest (straight rest-to-rest legs), the vias at times
    that share the transit's time in proportion to its legs' least durations."""
    ok = np.flatnonzero(~np.isnan(q[:, 0]))
    if len(ok) < 2:
        raise TrajectoryError(f"a pass needs two reachable points, it has {len(ok)}")
    transits = [t for t in transits if t.start >= 0]  # the approach is not part of a pass
    qb = bridged(q, _arc_length(positions))
    keep = np.zeros(len(q), dtype=bool)
    keep[ok[0]:ok[-1] + 1] = True
    rest = np.zeros(len(q), dtype=bool)
    for tr in transits:
        keep[tr.start + 1:tr.end] = False
        rest[[tr.start, tr.end]] = True
    idx = np.flatnonzero(keep)
    t_k, q_k, r_k, i_k = [times[idx]], [qb[idx]], [rest[idx]], [idx]
    for tr in transits:
        if len(tr.q) > 2:
            span = times[tr.end] - times[tr.start]
            t_k.append(times[tr.start] + span * np.cumsum(tr.seconds)[:-1] / tr.duration)
            q_k.append(tr.q[1:-1])
            r_k.append(np.ones(len(tr.q) - 2, dtype=bool))
            i_k.append(np.full(len(tr.q) - 2, -1))
    tt = np.concatenate(t_k)
    order = np.argsort(tt, kind="stable")
    traj = JointTrajectory.through(tt[order] - tt[order][0], np.vstack(q_k)[order],
                                   np.concatenate(r_k)[order])
    return traj, np.concatenate(i_k)[order]


def _segment_shares(traj: JointTrajectory, max_speed: F64, max_accel: F64, samples: int = 8
                    ) -> tuple[F64, F64]:
    """The largest joint speed and acceleration, as shares of the limits, on each piece between
    consecutive knots of ``traj`` (K−1,), sampled ``samples`` times per piece and at its ends."""
    t = traj.times
    u = np.linspace(0.0, 1.0, samples + 1)
    ts = (t[:-1, None] + np.diff(t)[:, None] * u[None, :]).reshape(-1)
    v = np.abs(traj.spline(ts, 1)).reshape(len(t) - 1, samples + 1, -1) / max_speed
    a = np.abs(traj.spline(ts, 2)).reshape(len(t) - 1, samples + 1, -1) / max_accel
    return v.max(axis=(1, 2)), a.max(axis=(1, 2))


def time_path(positions: F64, q: F64, speed: F64, max_speed: F64, max_accel: F64,
              cfg: TimingConfig, transits: Sequence[Transit] = (), iterations: int = 8) -> Timing:
    """Times for a pass through ``positions`` (N, 3) with joints ``q`` (N, n; NaN rows where
    unreachable), asking ``speed`` (N,) m/s; ``transits``: the pass's transits (path indices,
    start < end; the approach, start −1, is not part of a pass). The joint speeds and
    accelerations are checked on the executed trajectory (:func:`pass_trajectory`), sampled
    within every piece, and the caps tightened where it exceeds a limit."""
    transits = [t for t in transits if t.start >= 0]
    n = len(positions)
    if n < 2:
        return Timing(np.zeros(n), np.zeros(n), np.zeros(0), 0.0, 0.0)
    ds = np.maximum(np.linalg.norm(np.diff(positions, axis=0), axis=1), 1e-9)
    vmax = max_speed * cfg.limit_fraction
    amax = max_accel * cfg.limit_fraction
    held = np.zeros(n - 1, dtype=bool)  # segments a transit spans
    stops = np.zeros(n, dtype=bool)  # the nozzle is at rest there or not on the path
    for tr in transits:
        held[tr.start:tr.end] = True
        stops[tr.start:tr.end + 1] = True
    qb = bridged(q, _arc_length(positions))
    dq = np.where(held[:, None], 0.0, np.diff(qb, axis=0))
    g = np.abs(dq) / ds[:, None]  # (N−1, n)
    g_node = np.maximum(np.vstack([g[:1], g]), np.vstack([g, g[-1:]]))  # (N, n)
    with np.errstate(divide="ignore"):
        limit = np.minimum(speed, np.min(vmax / g_node, axis=1))
        curv = np.zeros_like(g_node)
        dS = 0.5 * (ds[:-1] + ds[1:])
        curv[1:-1] = np.abs(np.diff(dq / ds[:, None], axis=0)) / dS[:, None]
        limit = np.minimum(limit, np.sqrt(np.min((1 - cfg.tangential_share) * amax / curv, axis=1)))
        a_seg = np.min(cfg.tangential_share * amax / g, axis=1)
    a_seg = np.where(np.isfinite(a_seg), a_seg, 1e3)
    limit[stops] = 0.0
    free = ~held
    # a transit's duration over the segments it spans, shared by their lengths
    allot = np.zeros(n - 1)
    for tr in transits:
        a, b = tr.start, tr.end
        allot[a:b] = tr.duration * ds[a:b] / ds[a:b].sum()

    def durations(v: F64, a_seg: F64) -> F64:
        return np.where(held, allot, _durations(v, ds, a_seg))

    v = _profile(limit.copy(), a_seg, ds)
    dt = durations(v, a_seg)
    sr = ar = 0.0
    reach = np.flatnonzero(~np.isnan(q[:, 0]))
    for _ in range(iterations):
        if len(reach) < 2:
            break
        traj, where = pass_trajectory(positions, np.concatenate([[0.0], np.cumsum(dt)]), q, transits)
        v_k, a_k = _segment_shares(traj, vmax, amax)
        # the pieces between consecutive path points off the transits, by their first point
        on = (where[:-1] >= 0) & (where[1:] == where[:-1] + 1)
        on[on] = free[where[:-1][on]]
        s_share = np.zeros(n - 1)
        a_share = np.zeros(n - 1)
        s_share[where[:-1][on]] = v_k[on]
        a_share[where[:-1][on]] = a_k[on]
        sr = float(s_share.max(initial=0.0))
        ar = float(a_share.max(initial=0.0))
        if sr <= 1.0 + 1e-6 and ar <= 1.0 + 1e-6:
            break
        # tighten the caps where the check still finds an excess
        grow = np.maximum(s_share, np.sqrt(a_share))
        excess = np.ones(n)
        excess[:-1] = np.maximum(excess[:-1], grow)
        excess[1:] = np.maximum(excess[1:], grow)
        limit = np.where(excess > 1.0, np.minimum(limit, v / excess * 0.98), limit)
        seg = np.maximum(excess[:-1], excess[1:])
        a_seg = np.where(seg > 1.0, a_seg / (seg ** 2 * 1.02), a_seg)
        v = _profile(limit.copy(), a_seg, ds)
        dt = durations(v, a_seg)
    times = np.concatenate([[0.0], np.cumsum(dt)])
    return Timing(times, v, dt, sr * cfg.limit_fraction, ar * cfg.limit_fraction)

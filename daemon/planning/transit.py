"""Transits: the long moves of a pass, checked along the way and run with the spray off.

The clearance check (:class:`~daemon.planning.trajectory.Obstacles`) covers the postures at the
path points, not the motion between them. Where the joints step far between consecutive reachable
points (next to a hole, where the clearance goal has bent the boom into another posture family,
or the approach from the boom's posture at planning time), a straight joint-space move can swing a
link through an obstacle. Each such long move (a joint stepping more than ``max_joint_step`` of
its range) is a :class:`Transit`: the nozzle stops at both ends, the spray is off, and the joints
run straight legs from rest to rest through its postures (the executed trajectory's two-knot
pieces, :class:`~daemon.control.trajectory.JointTrajectory`), so what runs is exactly what was
checked. Every leg is looked at at postures interpolated in joint space, so many that no link
point moves more than the link clearance between two (``_sweep_postures``); a leg that would come
within the link clearance of the cloud or behind the rock is reported (:class:`SweepingMove`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from daemon.control.trajectory import rest_to_rest_s
from daemon.kinematics.chain import Chain
from daemon.planning.surface import F64
from daemon.planning.trajectory import Obstacles, link_gap, link_points


@dataclass(frozen=True)
class SweepingMove:
    """A transit (``start`` → ``end``, path indices; ``start`` −1: the approach from the boom's
    posture when planned) whose legs would sweep the boom within the link clearance of the cloud
    on the way."""

    start: int
    end: int
    step: float  # the largest joint step, as a share of that joint's range
    closest_m: float  # the smallest clearance on the way (negative: behind the rock surface)
    what: str


@dataclass(frozen=True)
class Transit:
    """A long move between consecutive reachable points ``start`` → ``end`` (path indices of
    the pass; ``start`` −1: the approach from the boom's posture when planned), run with the
    spray off as straight joint-space legs from rest to rest through the postures ``q`` (K ≥ 2:
    the start's, any via postures, the end's); ``seconds``: the legs' least durations within
    the joints' limits (K−1,); ``closest_m``: the smallest clearance along the legs (capped at
    the obstacles' search bound); ``sweep``: set where that is within the link clearance."""

    start: int
    end: int
    q: F64
    seconds: F64
    closest_m: float
    sweep: SweepingMove | None = None

    @property
    def duration(self) -> float:
        return float(self.seconds.sum())


def _sweep_postures(chain: Chain, qa: F64, qb: F64, limit: float, sample_m: float
                    ) -> tuple[NDArray[np.int64], F64]:
    """(move, fraction) of postures along each joint-space move qa[k] → qb[k] (K, n): at least
    one every π/8 of any revolute joint's turn, then intervals halved until no link point moves
    more than ``limit`` between two consecutive postures of a move (the chord is then within a
    few per cent of the arc: a near full turn of the roll is looked at along its circle)."""
    d = np.abs(qb - qa)
    turn = np.max(np.where(chain.revolute, d, 0.0), axis=1)
    m0 = np.maximum(2, np.ceil(turn / (np.pi / 8))).astype(np.int64)
    which = np.repeat(np.arange(len(qa)), m0 + 1)
    f = np.concatenate([np.linspace(0.0, 1.0, k + 1) for k in m0])
    for _ in range(16):
        pts, _ = link_points(chain, qa[which] + f[:, None] * (qb - qa)[which], sample_m)
        chord = np.max(np.linalg.norm(np.diff(pts, axis=0), axis=2), axis=1)
        split = (which[1:] == which[:-1]) & (chord > limit)
        if not split.any():
            break
        f = np.concatenate([f, 0.5 * (f[:-1] + f[1:])[split]])
        which = np.concatenate([which, which[:-1][split]])
        order = np.lexsort((f, which))
        which, f = which[order], f[order]
    return which, f




def leg_clearance(obstacles: Obstacles, chain: Chain, qa: F64, qb: F64
                  ) -> tuple[F64, F64, F64, NDArray[np.int64]]:
    """For straight joint-space legs qa[k] → qb[k] (K, n): the smallest clearance on each (K,:
    the nozzle's distance to the cloud or a link's signed gap, whichever is smaller) and, at the
    posture where it is smallest, the nozzle's distance, the links' gap and which link that is."""
    c = obstacles.cfg
    which, f = _sweep_postures(chain, qa, qb, c.link_clearance_m, c.link_sample_m)
    tip, gap, link = obstacles.margins(chain, qa[which] + f[:, None] * (qb - qa)[which])
    worst = np.minimum(tip, gap)
    # the posture of each leg where the clearance is smallest (rows of a leg are contiguous)
    order = np.lexsort((worst, which))
    first = order[np.searchsorted(which[order], np.arange(len(qa)))]
    return worst[first], tip[first], gap[first], link[first]


def plan_transits(obstacles: Obstacles | None, chain: Chain, q: F64, reachable: NDArray[np.bool_],
                  max_step: float, limit_fraction: float, start: F64 | None = None
                  ) -> list[Transit]:
    """The transits of a pass with joints ``q`` (N, n; rows used where ``reachable``): every
    move between consecutive reachable points where a joint steps more than ``max_step`` of its
    range, and, with ``start`` (the boom's joints now), the approach from there to the first
    point (start −1). Their legs run at ``limit_fraction`` of the joints' speed and acceleration
    limits. Without ``obstacles`` (the clearance check off) nothing is looked at along them."""
    run = np.flatnonzero(reachable)
    q = np.asarray(q, dtype=float)
    if start is not None and len(run):
        # the approach: the boom's posture now as point −1 (q[-1] is then that posture)
        q = np.vstack([q, np.asarray(start, dtype=float)[None]])
        run = np.concatenate([[len(q) - 1], run])
    if len(run) < 2:
        return []
    rel = np.abs(np.diff(q[run], axis=0)) / chain.range
    long = np.flatnonzero(rel.max(axis=1) > max_step)
    if long.size == 0:
        return []
    names = [lk.name for lk in chain.links]
    qa, qb = q[run[long]], q[run[long + 1]]
    if obstacles is None:
        limit, worst = 0.0, np.full(len(qa), np.inf)
        tip = gap = worst
        link = np.zeros(len(qa), dtype=np.int64)
    else:
        limit = obstacles.cfg.link_clearance_m
        worst, tip, gap, link = leg_clearance(obstacles, chain, qa, qb)
    vmax, amax = chain.max_speed * limit_fraction, chain.max_accel * limit_fraction
    out: list[Transit] = []
    for g, k in enumerate(long):
        approach = start is not None and k == 0
        src, dst = (-1 if approach else int(run[k])), int(run[k + 1])
        legs = np.stack([qa[g], qb[g]])
        sweep = None
        if worst[g] < limit:
            j = int(np.argmax(rel[k]))
            what = (f"the nozzle {tip[g]:.2f} m from the cloud" if tip[g] <= gap[g]
                    else f"link {link_gap(names[link[g]], gap[g])}")
            origin = "the boom's posture now" if approach else f"point {src}"
            sweep = SweepingMove(src, dst, float(rel[k, j]), float(worst[g]),
                                 f"the move from {origin} to point {dst} ({chain.names[j]} "
                                 f"{rel[k, j] * 100:.0f} % of its range) would sweep {what}")
        out.append(Transit(src, dst, legs, rest_to_rest_s(legs, vmax, amax), float(worst[g]), sweep))
    return out

"""One posture branch along each arc: reconfigurations mid-arc taken out where the path allows.

The IK solves a pass in pieces (a template arc, a batch from it, arcs again from a neighbour, the
clearance repairs, the re-aimed holes), and a piece can settle on another posture branch than the
piece next to it on the same arc: a wrist flipped by half a turn, the swing on the other side.
Between two such pieces the joints jump (a step of more than ``max_joint_step`` of a range
between consecutive reachable points), and that move becomes a transit, spray off, in the middle
of an arc. For each jump, the posture on one side is carried across it: the points on the other
side, up to the next jump or the end of the arc, are solved again in order, each from the
previous one's solution (the redundant solver's chained solve). Where the carried postures
converge everywhere, step no more than ``max_joint_step`` anywhere, pass the clearance check
(those that come near the cloud first solved again with the clearance goal) and do not pace the
nozzle slower than the postures they replace (the time each step takes at the asked speed or at
the joints' speed limits, whichever is longer: a branch whose joints run at their limits slows
the nozzle, and a slower nozzle lays a thicker strip), they replace the old ones; of the two
sides, the one that changes fewer points is tried first. A jump the path needs (a joint limit,
the way round the duct) stays: neither side can be carried across it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.solve import IKSolver
from daemon.planning.surface import F64
from daemon.planning.trajectory import Obstacles

_ROUNDS = 4  # jumps looked at per arc, at most
_REPAIRABLE = 5  # postures of a carried run that fail the clearance check, at most, to repair


@dataclass(frozen=True)
class Branches:
    """The joints after (N, n) and how many jumps inside arcs were taken out and left."""

    q: F64
    removed: int
    left: int


def one_branch(solver: IKSolver, obstacles: Obstacles | None, arc: NDArray[np.int64], positions: F64,
               directions: F64, q: F64, reachable: NDArray[np.bool_], max_step: float,
               asked: F64, max_speed: F64) -> Branches:
    """Take out the jumps inside arcs that can be (see the module docstring): ``arc`` (N,) each
    point's arc (negative: a link between arcs), targets (N, 3) and axes (N, 3), joints (N, n)
    valid where ``reachable``; ``obstacles``: the clearance check (None: none); ``asked`` (N,)
    the nozzle speed asked at each point (m/s) and ``max_speed`` (n,) the joints' speed limits
    the timing keeps to."""
    chain = solver.chain
    out = np.array(q, dtype=float, copy=True)
    removed = left = 0
    ok = np.asarray(reachable, dtype=bool)
    for a in np.unique(arc[arc >= 0]):
        r = np.flatnonzero((arc == a) & ok)
        if r.size < 2:
            continue
        stuck: set[int] = set()
        for _ in range(_ROUNDS):
            rel = np.max(np.abs(np.diff(out[r], axis=0)) / chain.range, axis=1)
            every = np.flatnonzero(rel > max_step)
            jumps = [int(k) for k in every if int(r[k]) not in stuck]
            if not jumps:
                break
            k = jumps[0]
            before, after = every[every < k], every[every > k]
            lo = int(before[-1]) + 1 if before.size else 0
            hi = int(after[0]) if after.size else r.size - 1
            right = r[k + 1:hi + 1]  # carried forward from r[k]
            back = r[lo:k + 1][::-1]  # carried backward from r[k + 1]
            sides = sorted([(right, r[k]), (back, r[k + 1])], key=lambda s: len(s[0]))
            for seg, frm in sides:
                new = _carry(solver, obstacles, positions[seg], directions[seg], out[frm], max_step)
                rows = np.concatenate([[frm], seg])
                # the jump itself runs as a transit: in the old plan its step counts at the
                # speed asked, in the new one it is an ordinary step
                was = (_pace(positions[seg], out[seg], asked[seg], max_speed)
                       + _pace(positions[rows[:2]], out[[frm, frm]], asked[rows[:2]], max_speed))
                if new is not None and _pace(positions[rows], np.vstack([out[frm][None], new]),
                                             asked[rows], max_speed) <= was:
                    out[seg] = new
                    removed += 1
                    break
            else:
                stuck.add(int(r[k]))
        rel = np.max(np.abs(np.diff(out[r], axis=0)) / chain.range, axis=1)
        left += int(np.count_nonzero(rel > max_step))
    return Branches(out, removed, left)


def _carry(solver: IKSolver, obstacles: Obstacles | None, P: F64, D: F64, start: F64,
           max_step: float) -> F64 | None:
    """Targets P, D solved in order from ``start``'s posture: the joints, or None where one does
    not converge, a step exceeds ``max_step`` of a range or a posture fails the clearance check
    (cheapest test first: most carries fail)."""
    chain = solver.chain
    qs, m = solver.redundant.solve_chain(P, D, start)
    if m < len(P):
        return None
    # the chained solve's null-space goals let the joints drift point to point: smoothed along
    # the run as the path solver's are
    qs = solver.smooth_path(P, D, chain.clip(qs))
    if _largest_step(chain.range, start, qs) > max_step:
        return None
    if obstacles is None:
        return qs
    clear = obstacles.check(chain, qs)[0]
    if clear.all():
        return qs
    if np.count_nonzero(~clear) > _REPAIRABLE:
        return None  # the branch runs into an obstacle, not just past it
    # those near the cloud solved again with the clearance goal, from where they are
    qs, _ = solver.clear_path(P, D, qs, obstacles.goal(chain))
    if not obstacles.check(chain, qs)[0].all():
        return None
    return qs if _largest_step(chain.range, start, qs) <= max_step else None


def _largest_step(span: F64, start: F64, qs: F64) -> float:
    return float(np.max(np.abs(np.diff(np.vstack([start[None], qs]), axis=0)) / span))


def _pace(P: F64, q: F64, asked: F64, max_speed: F64) -> float:
    """The time the steps between consecutive rows take: at the asked nozzle speed, or longer
    where a joint would run faster than its limit."""
    ds = np.linalg.norm(np.diff(P, axis=0), axis=1)
    joint = np.max(np.abs(np.diff(q, axis=0)) / max_speed, axis=1, initial=0.0)
    return float(np.sum(np.maximum(ds / np.maximum(asked[:-1], 1e-9), joint)))

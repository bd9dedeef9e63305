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
point moves more than ``sweep_step_share`` of the link clearance between two (:func:`leg_clearance`).
A transit whose straight leg would come within the clearance of the cloud (or behind the rock)
gets via postures from a joint-space search (:class:`Detours`), or costs points, or is reported
(:class:`SweepingMove`; :func:`route_transits`). The executed spline between the transits is
looked at too (:func:`sweeping_pieces`): a piece of it that would sweep becomes a transit.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from daemon.control.trajectory import JointTrajectory, rest_to_rest_s
from daemon.kinematics.chain import Chain
from daemon.kinematics.clearance import LinkSampler
from daemon.kinematics.geometry import least_per_group
from daemon.planning.surface import F64
from daemon.planning.trajectory import Obstacles, link_gap


@dataclass(frozen=True)
class SweepingMove:
    """A transit (``start`` → ``end``, path indices; ``start`` −1: the approach from the boom's
    posture when planned) whose legs would sweep the boom within the link clearance of the cloud
    on the way."""

    start: int
    end: int
    step: float  # the largest joint step, as a share of that joint's range
    closest_m: float  # the smallest clearance on the way (negative: behind the rock surface)
    what: str  # the whole sentence: which move would sweep what
    swept: str = ""  # what it would sweep: "the nozzle 0.12 m from the cloud", "link tilt 0.20 m …"


def _swept(chain: Chain, worst: float, tip: float, gap: float, link: int) -> str:
    """What a move would sweep at its worst posture: the nozzle or the link that comes nearest."""
    if worst < gap:
        return f"the nozzle {tip:.2f} m from the cloud"
    return f"link {link_gap(chain.links[link].name, gap)}"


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


def _sweep_postures(chain: Chain, at: Callable[[NDArray[np.int64], F64], F64], m0: NDArray[np.int64],
                    limit: float) -> tuple[NDArray[np.int64], F64]:
    """(move, fraction) of postures along K moves, ``at(move, fraction)`` giving the postures:
    ``m0`` (K,) intervals to start with, then intervals halved until no link point moves more
    than ``limit`` between two consecutive postures of a move (the chord is then within a few
    per cent of the arc: a near full turn of the roll is looked at along its circle). A point
    along a link moves no farther than the farther of the link's two frame origins, so the
    origins measure it."""
    frame_origins = _origins(chain)

    def origins_at(w: NDArray[np.int64], f: F64) -> F64:
        return np.transpose(frame_origins(at(w, f)), (1, 0, 2))

    which = np.repeat(np.arange(len(m0)), m0 + 1)
    f = np.concatenate([np.linspace(0.0, 1.0, k + 1) for k in m0])
    origins = origins_at(which, f)
    for _ in range(16):
        chord = np.max(np.linalg.norm(np.diff(origins, axis=0), axis=2), axis=1)
        split = (which[1:] == which[:-1]) & (chord > limit)
        if not split.any():
            break
        mid_w = which[:-1][split]
        mid_f = 0.5 * (f[:-1] + f[1:])[split]
        which = np.concatenate([which, mid_w])
        f = np.concatenate([f, mid_f])
        origins = np.concatenate([origins, origins_at(mid_w, mid_f)])
        order = np.lexsort((f, which))
        which, f, origins = which[order], f[order], origins[order]
    return which, f


_COARSE_SHARE = 2.0  # the detour search's first look: link travel between postures, in link
# clearances (its path is then looked at as finely as every transit; on the benchmark's plans 2.0 found
# the same detours as 1.0 in 0.17 s of searching against 0.22–0.30 s, 3.0 had to search again finely)

_ORIGINS: dict[int, tuple[Chain, LinkSampler]] = {}


def _origins(chain: Chain) -> LinkSampler:
    """The compiled walk to every frame origin of ``chain`` (built once per chain)."""
    got = _ORIGINS.get(id(chain))
    if got is None or got[0] is not chain:
        got = _ORIGINS[id(chain)] = chain, LinkSampler.origins(chain)
    return got[1]


def _worst(obstacles: Obstacles, chain: Chain, which: NDArray[np.int64], f: F64, q: F64, moves: int,
           share: float) -> tuple[F64, F64, F64, NDArray[np.int64]]:
    """Per move (``which``: the move of each posture q, at fraction ``f`` of it): the smallest
    clearance margin (the nozzle's distance less what it keeps over the link clearance, or a
    link's signed gap) and, where it is smallest, the nozzle's distance, the links' gap and which
    link. Between two postures ``share`` of the link clearance of link travel apart a point may
    pass a rock point at L from both at about L / √(1 + share²/4): the postures inside a move
    (not its two ends, which are the postures themselves) keep that much more."""
    c = obstacles.cfg
    tip, gap, link = obstacles.margins(chain, q)
    between = (f > 0.0) & (f < 1.0)
    slack = np.where(between, c.link_clearance_m * (np.sqrt(1.0 + 0.25 * share ** 2) - 1.0), 0.0)
    worst = np.minimum(tip - (c.nozzle_clearance_m - c.link_clearance_m), gap) - slack
    pick = least_per_group(which, worst)  # every move has postures: one per move, in order
    return worst[pick], tip[pick], gap[pick], link[pick]


def leg_clearance(obstacles: Obstacles, chain: Chain, qa: F64, qb: F64, step_share: float | None = None
                  ) -> tuple[F64, F64, F64, NDArray[np.int64]]:
    """For straight joint-space legs qa[k] → qb[k] (K, n), looked at at postures at least one
    every π/8 of any revolute joint's turn and so many that no link point moves more than
    ``sweep_step_share`` of the link clearance between two (the behind-the-rock test changes
    within centimetres where a link passes the edge of a point's cone: a 3.5 cm sliver 0.29 m
    inside the duct was stepped over at a whole link clearance): the smallest clearance margin
    on each (K,; clear where it is at least ``link_clearance_m``: the links keep that, the
    nozzle ``nozzle_clearance_m``) and, at the posture where it is smallest, the nozzle's
    distance, the links' gap and which link.

    Every posture is looked up: a link point's signed gap jumps where it comes within the search
    bound of a point it lies behind, so a posture's clearance says nothing about its neighbours'
    (a bubble certification tried here passed postures 0.49 m behind the rock). ``step_share``:
    another share than ``sweep_step_share`` (the detour search's coarser first look)."""
    if len(qa) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
    turn = np.max(np.where(chain.revolute, np.abs(qb - qa), 0.0), axis=1)
    m0 = np.maximum(2, np.ceil(turn / (np.pi / 8))).astype(np.int64)

    def at(w: NDArray[np.int64], f: F64) -> F64:
        return qa[w] + f[:, None] * (qb - qa)[w]

    c = obstacles.cfg
    share = c.sweep_step_share if step_share is None else step_share
    which, f = _sweep_postures(chain, at, m0, share * c.link_clearance_m)
    return _worst(obstacles, chain, which, f, at(which, f), len(qa), share)


def sweeping_pieces(obstacles: Obstacles, chain: Chain, traj: JointTrajectory, where: NDArray[np.int64],
                    reachable: NDArray[np.bool_], transits: Sequence[Transit],
                    seen: dict[bytes, F64] | None = None) -> list[SweepingMove]:
    """The pieces of a pass's executed trajectory (``traj``, its knots' path indices ``where``;
    :func:`daemon.planning.timing.pass_trajectory`) between consecutive path points, other than
    the transits' legs (looked at already), that would come within the clearance, looked at at
    postures along the spline itself: every piece that starts or ends at a hole (a point of the
    path without ``reachable`` joints, which the spline crosses on bridged joints), every piece
    along which a link point travels more than ``spline_check_travel_m``, and a shorter piece
    where an end keeps less than the link clearance plus that travel (the rest stay farther from
    everything than they can move). ``seen``: the pieces looked at before (by their shape: the
    ends' joints and velocities × duration, to 1e-9), whose margins are taken from it, not looked
    at again; the routing's later rounds change the spline only round the new transits."""
    legs = {(t.start, t.end) for t in transits if len(t.q) == 2}
    a, b = where[:-1], where[1:]
    spline = (a >= 0) & (b >= 0) & np.array([(int(x), int(y)) not in legs for x, y in zip(a, b, strict=True)],
                                            dtype=bool)
    hole = spline & (~reachable[np.maximum(a, 0)] | ~reachable[np.maximum(b, 0)])
    origins = chain.frames(traj.q)[:, :, :3, 3]
    travel = np.max(np.linalg.norm(np.diff(origins, axis=0), axis=2), axis=1)
    c = obstacles.cfg
    long = spline & (travel > c.spline_check_travel_m)
    short = spline & ~hole & ~long
    if short.any():
        tip, gap, _ = obstacles.margins(chain, traj.q)
        knot = np.minimum(tip - (c.nozzle_clearance_m - c.link_clearance_m), gap)
        short &= np.minimum(knot[:-1], knot[1:]) < c.link_clearance_m + travel
    look = np.flatnonzero(hole | long | short)
    if look.size == 0:
        return []
    memo = {} if seen is None else seen
    dt_all = np.diff(traj.times)
    slope = np.asarray(traj.spline(traj.times, 1))  # a cubic Hermite piece: its ends and their slopes
    span = dt_all[look, None]
    shape = np.round(np.hstack([traj.q[look], traj.q[look + 1], slope[look] * span, slope[look + 1] * span]), 9)
    keys = [row.tobytes() for row in shape]
    new = np.array([k not in memo for k in keys], dtype=bool)
    if new.any():
        fresh = look[new]
        t0, dt = traj.times[fresh], dt_all[fresh]

        def at(w: NDArray[np.int64], f: F64) -> F64:
            return np.asarray(traj.spline(t0[w] + f * dt[w]))

        which, f = _sweep_postures(chain, at, np.full(len(fresh), 2), c.sweep_step_share * c.link_clearance_m)
        got = np.column_stack(_worst(obstacles, chain, which, f, at(which, f), len(fresh), c.sweep_step_share))
        for k, row in zip((k for k, n in zip(keys, new, strict=True) if n), got, strict=True):
            memo[k] = row
    table = np.array([memo[k] for k in keys])
    worst, tip, gap, link = table[:, 0], table[:, 1], table[:, 2], table[:, 3].astype(np.int64)
    out = []
    for g in np.flatnonzero(worst < obstacles.cfg.link_clearance_m):
        i, j = int(a[look[g]]), int(b[look[g]])
        what = _swept(chain, worst[g], tip[g], gap[g], link[g])
        out.append(SweepingMove(i, j, 0.0, float(min(tip[g], gap[g])),
                                f"the spline from point {i} to point {j} would sweep {what}", what))
    return out


def plan_transits(obstacles: Obstacles | None, chain: Chain, q: F64, reachable: NDArray[np.bool_],
                  max_step: float, limit_fraction: float, start: F64 | None = None,
                  also: Collection[tuple[int, int]] = ()) -> list[Transit]:
    """The transits of a pass with joints ``q`` (N, n; rows used where ``reachable``): every
    move between consecutive reachable points where a joint steps more than ``max_step`` of its
    range or that ``also`` names (start, end: pieces of the executed spline that would come too
    near the cloud), and, with ``start`` (the boom's joints now), the approach from there to the
    first point (start −1). Their legs run at ``limit_fraction`` of the joints' speed and
    acceleration limits. Without ``obstacles`` (the clearance check off) nothing is looked at
    along them."""
    run = np.flatnonzero(reachable)
    q = np.asarray(q, dtype=float)
    if start is not None and len(run):
        # the approach: the boom's posture now as point −1 (q[-1] is then that posture)
        q = np.vstack([q, np.asarray(start, dtype=float)[None]])
        run = np.concatenate([[len(q) - 1], run])
    if len(run) < 2:
        return []
    src = np.where(run[:-1] == len(q) - 1, -1, run[:-1]) if start is not None else run[:-1]
    dst = run[1:]
    rel = np.abs(np.diff(q[run], axis=0)) / chain.range
    forced = set(also)
    named = np.array([(int(a), int(b)) in forced for a, b in zip(src, dst, strict=True)], dtype=bool)
    long = np.flatnonzero((rel.max(axis=1) > max_step) | named)
    if long.size == 0:
        return []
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
        a, b = int(src[k]), int(dst[k])
        legs = np.stack([qa[g], qb[g]])
        closest = float(min(tip[g], gap[g]))
        sweep = None
        if worst[g] < limit:
            j = int(np.argmax(rel[k]))
            what = _swept(chain, worst[g], tip[g], gap[g], link[g])
            origin = "the boom's posture now" if a < 0 else f"point {a}"
            sweep = SweepingMove(a, b, float(rel[k, j]), closest,
                                 f"the move from {origin} to point {b} ({chain.names[j]} "
                                 f"{rel[k, j] * 100:.0f} % of its range) would sweep {what}", what)
        out.append(Transit(a, b, legs, rest_to_rest_s(legs, vmax, amax), closest, sweep))
    return out


class Detours:
    """Via postures for a transit whose straight leg would sweep the boom near the cloud.

    A search in joint space (bidirectional rapidly-exploring random trees, RRT-Connect, grown
    from both ends): each round every tree grows by up to ``batch`` steps of at most ``step``
    (joints scaled by their ranges) towards random postures, half of them near the other tree
    (about a step from one of its postures),
    the steps' legs checked in one batch (:func:`leg_clearance`); a new posture within
    ``connect`` of the other tree tries the straight leg to it. The random postures come from a
    generator seeded with ``seed``: the same plan gives the same detours. The path found is
    thinned: each posture is joined to the farthest later one it has a clear leg to.

    (Tried first and dropped, on a one-scan plan's 8 sweeping transits: one group of joints at
    a time in every order cleared 5; the nozzle backed off the rock along its axis with the IK's
    clearance goal cleared 6; this search clears all 8.)
    """

    def __init__(self, chain: Chain, obstacles: Obstacles):
        """The search's settings are the obstacles' (``[trajectory] detour_*``)."""
        c = obstacles.cfg
        self.chain = chain
        self.obstacles = obstacles
        self.limit = c.link_clearance_m
        self.rounds = c.detour_rounds
        self.batch = c.detour_batch
        self.step = c.detour_step
        self.connect = c.detour_join
        self.seed = c.detour_seed
        self._found: dict[bytes, F64 | None] = {}

    def find(self, qa: F64, qb: F64) -> F64 | None:
        """Postures (K ≥ 3, n) from qa to qb with every straight leg clear, or None (each pair
        searched once)."""
        key = qa.tobytes() + qb.tobytes()
        if key not in self._found and not self._posture_clear(np.stack([qa, qb])).all():
            self._found[key] = None  # an end itself is within the clearance: no leg from it is clear
        if key not in self._found:
            # first with every leg looked at _COARSE_SHARE link clearances of travel apart (a
            # quarter of the postures), the path found then looked at as finely as every transit;
            # where that finds a sliver the coarse look stepped over, the search runs again at
            # full fineness
            found = None
            for share in (_COARSE_SHARE, None):
                path = self._search(qa, qb, share)
                if path is None:
                    break
                path = self._thinned(path, share)
                if self._clear(path[:-1], path[1:]).all():
                    found = path
                    break
            self._found[key] = found
        return self._found[key]

    def _posture_clear(self, q: F64) -> NDArray[np.bool_]:
        c = self.obstacles.cfg
        tip, gap, _ = self.obstacles.margins(self.chain, q)
        return (tip >= c.nozzle_clearance_m) & (gap >= c.link_clearance_m)

    def _clear(self, a: F64, b: F64, share: float | None = None) -> NDArray[np.bool_]:
        """Whether each leg a[k] → b[k] is clear, looked at at ``share`` of the link clearance of
        travel between postures (None: the check's own ``sweep_step_share``)."""
        return leg_clearance(self.obstacles, self.chain, a, b, share)[0] >= self.limit

    def _search(self, qa: F64, qb: F64, share: float | None) -> F64 | None:
        ch = self.chain
        rng = np.random.default_rng(self.seed)
        lo, span = ch.lower, ch.range
        trees = [qa[None].copy(), qb[None].copy()]
        parents = [np.array([-1]), np.array([-1])]
        half = self.batch // 2
        for _ in range(self.rounds):
            for side in (0, 1):
                grow, other = trees[side], trees[1 - side]
                aim = lo + rng.random((self.batch, ch.n)) * span
                near_other = other[rng.integers(len(other), size=half)]
                aim[:half] = ch.clip(near_other + rng.normal(0.0, self.step, near_other.shape) * span)
                dist = np.linalg.norm((grow[None] - aim[:, None]) / span, axis=2)
                src = np.argmin(dist, axis=1)
                length = dist[np.arange(self.batch), src]
                new = grow[src] + (aim - grow[src]) * (np.minimum(length, self.step)
                                                       / np.maximum(length, 1e-12))[:, None]
                # the steps' end postures first (one look-up each), their legs only where those are clear
                ok = self._posture_clear(new)
                ok[ok] = self._clear(grow[src[ok]], new[ok], share)
                if not ok.any():
                    continue
                new, src = new[ok], src[ok]
                first = len(grow)
                trees[side] = np.vstack([grow, new])
                parents[side] = np.concatenate([parents[side], src])
                gap = np.linalg.norm((other[None] - new[:, None]) / span, axis=2)
                to = np.argmin(gap, axis=1)
                cand = np.flatnonzero(gap[np.arange(len(new)), to] < self.connect)
                if cand.size == 0:
                    continue
                joined = cand[self._clear(new[cand], other[to[cand]], share)]
                if joined.size:
                    k = int(joined[0])
                    mine = self._branch(trees[side], parents[side], first + k)
                    theirs = self._branch(trees[1 - side], parents[1 - side], int(to[k]))
                    path = np.vstack([mine[::-1], theirs])  # this tree's root … the other's root
                    return path if side == 0 else path[::-1]
        return None

    @staticmethod
    def _branch(nodes: F64, parents: NDArray[np.int64], k: int) -> F64:
        """The postures from node k back to the tree's root."""
        out = [k]
        while parents[out[-1]] >= 0:
            out.append(int(parents[out[-1]]))
        return nodes[out]

    def _thinned(self, Q: F64, share: float | None) -> F64:
        keep, i = [0], 0
        while i < len(Q) - 1:
            later = np.arange(i + 2, len(Q))
            ok = self._clear(np.tile(Q[i], (len(later), 1)), Q[later], share) if later.size else later
            i = int(later[ok][-1]) if later.size and ok.any() else i + 1
            keep.append(i)
        return Q[keep]


def route_transits(detours: Detours, q: F64, reachable: NDArray[np.bool_], reason: list[str | None],
                   max_step: float, limit_fraction: float, start: F64 | None = None,
                   also: Collection[tuple[int, int]] = ()
                   ) -> tuple[list[Transit], NDArray[np.bool_], list[str | None]]:
    """The pass's transits (:func:`plan_transits`) with a detour (:class:`Detours`) wherever the
    straight leg would sweep; and the reachability and reasons after it.

    Where no detour is found, the transit's end point becomes a hole (with the reason) and the
    move to the next reachable point is tried, up to ``detour_drops`` points; if none of those
    helps, the points are given back and the transit stays as it was, reported as sweeping. The
    approach (start −1) never costs points: the spray job plans its own from wherever the boom
    is when it starts."""
    chain = detours.chain
    max_drops = detours.obstacles.cfg.detour_drops
    ok = np.array(reachable, dtype=bool, copy=True)
    why = list(reason)
    found: dict[tuple[int, int], F64 | None] = {}
    dropped: dict[int, list[int]] = {}
    vmax, amax = chain.max_speed * limit_fraction, chain.max_accel * limit_fraction

    def posture(i: int) -> F64:
        return q[i] if i >= 0 else np.asarray(start, dtype=float)

    def searched() -> list[Transit]:
        transits = plan_transits(detours.obstacles, chain, q, ok, max_step, limit_fraction, start, also)
        for t in transits:
            if t.sweep is not None and (t.start, t.end) not in found:
                found[(t.start, t.end)] = detours.find(posture(t.start), q[t.end])
        return transits

    while True:
        transits = searched()
        stuck = [t for t in transits if t.sweep is not None and found[(t.start, t.end)] is None]
        more = [t for t in stuck if t.start >= 0 and len(dropped.get(t.start, [])) < max_drops]
        if not more:
            break
        # one at a time, in order: dropping a point also takes away the move that leaves it
        t = more[0]
        dropped.setdefault(t.start, []).append(t.end)
        ok[t.end] = False
        why[t.end] = f"transit: {t.sweep.what if t.sweep else ''}, and no clear way round was found"
    # a start whose drops did not help (still stuck, or no point left after it) gets its points back
    last = int(np.flatnonzero(ok)[-1]) if ok.any() else -1
    failed = {t.start for t in stuck} | {k for k in dropped if k >= last}
    restored = False
    for k in failed & set(dropped):
        for i in dropped.pop(k):
            ok[i], why[i] = True, reason[i]
            restored = True
    if restored:
        transits = searched()
    out = []
    for t in transits:
        via = found.get((t.start, t.end)) if t.sweep is not None else None
        if via is not None:
            # looked at once more as the legs of this transit (the same points as in the search)
            w, tip, gap, _ = leg_clearance(detours.obstacles, chain, via[:-1], via[1:])
            if w.min() >= detours.limit:
                t = Transit(t.start, t.end, via, rest_to_rest_s(via, vmax, amax),
                            float(np.minimum(tip, gap).min()))
        out.append(t)
    return out, ok, why

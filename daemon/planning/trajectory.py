"""Joints for every point of a pass, continuous from point to point and from arc to arc, and a
clearance check of the nozzle and the boom's links against the cleaned cloud.

Arcs are solved in order. The first (and any arc that fails the checks below) goes through the
kinematics path solver (``IKSolver.solve_path``: the 5-D redundant solver by default, the paper's
fixed-joint method selectable), seeded with the previous solution. A later arc is first solved in
one batch by the least-motion solver (``IKSolver.polish``), each point seeded with the previous
arc's joints at the same lining angle (neighbouring arcs are a spacing apart, so their postures are close), and accepted
only if every point converged and no joint steps more than ``max_joint_step`` of its range
between neighbouring points (within the arc and from the previous arc's end). This keeps the
posture family the same across the section and costs a fraction of the point-by-point solve.

Near the boom (sections less than about 9.5 m ahead) a posture chosen without regard to the rock
lifts the main boom towards the crown and sweeps the second boom through or along it. So the
cleaned cloud is also handed to the IK as a clearance goal in its null space
(``daemon.kinematics.clearance``): the links bend away from the rock while the nozzle stays on
target. A posture whose link is still through the rock after that (deep behind the crown, where
the goal's descent has no way out) is solved once more from the nearest clear posture of its arc.
The clearance check (:class:`Obstacles`) still has the last word: postures that fail it become
holes with the reason.

The joints of each run of reachable points are then smoothed along the pass in the redundant
directions and put back on their targets (``IKSolver.smooth_path``), so the acceleration limits
do not turn null-space kinks into slowdowns and slowdowns into thick spots.

Points the boom cannot reach, or reaches only too close to the rock, keep their place in the path
with ``reachable = False`` and a reason: they are holes in the coverage, never dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.chain import Chain
from daemon.kinematics.clearance import Clearance, LinkSampler, RockCloud
from daemon.kinematics.solve import IKSolver
from daemon.planning.path import SprayPath
from daemon.planning.settings import TrajectoryConfig
from daemon.planning.surface import F64, TargetSurface, TunnelFrame, lining_angle

_CLEARANCE_BUFFER = 1.25
# behind a cloud point: its offset against the point's inward normal, as a share of the distance,
# from _BEHIND_FROM (not behind) to _BEHIND_TO (behind); and the last share of the search bound
# over which being behind fades out
_BEHIND_FROM, _BEHIND_TO, _BEHIND_FADE = 0.6, 0.8, 0.3


def _kernels() -> ModuleType:
    """The look-up's compiled kernels (obstacles_jit.py), imported on first use (numba takes
    ~0.5 s to import)."""
    from daemon.planning import obstacles_jit

    return obstacles_jit


def warm_kernels() -> None:
    """Load the look-up's compiled kernels now (see plan.warm_planner)."""
    _kernels().warm()


@dataclass
class JointPath:
    """q (N, n) with NaN rows where unreachable; reachable (N,); reason per point; largest joint
    step between neighbouring reachable points (n,); arcs solved by the batch and by the path
    solver."""

    q: F64
    reachable: NDArray[np.bool_]
    reason: list[str | None]
    max_step: F64
    batched: int = 0
    sequential: int = 0


def _chunks(arc: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """Point indices per arc, each link (−1) joined to the arc after it."""
    change = np.flatnonzero(arc[1:] != arc[:-1]) + 1
    starts = change[~((arc[change - 1] < 0) & (arc[change] >= 0))]
    return np.split(np.arange(len(arc)), starts)


def _steps(chain: Chain, q: F64, prev: F64 | None) -> float:
    full = q if prev is None else np.vstack([prev[None], q])
    full = full[~np.isnan(full[:, 0])]
    if len(full) < 2:
        return 0.0
    return float(np.max(np.abs(np.diff(full, axis=0)) / chain.range))


def link_gap(name: str, gap: float, verb: str = "") -> str:
    """'tilt is 0.05 m from the rock' / 'tilt 0.20 m behind the rock surface' for a link's
    signed clearance."""
    where = "behind the rock surface" if gap < 0 else "from the rock"
    return f"{name} {verb + ' ' if verb else ''}{abs(gap):.2f} m {where}"


class Obstacles:
    """The cleaned cloud as obstacles: a bounded nearest-point search over it (voxel-thinned to
    ``voxel_m``) with inward normals, and the clearance of the nozzle and of points sampled along
    the boom's links (and, where a link passes near the cloud, between its samples)."""

    def __init__(self, cloud: F64, normals: F64, cfg: TrajectoryConfig, voxel_m: float = 0.05):
        self.cfg = cfg
        self.bound = max(0.5, 2.0 * cfg.link_clearance_m, cfg.nozzle_clearance_m)
        self.rock = RockCloud(cloud, normals, voxel_m, self.bound)
        self._goal: tuple[Chain, Clearance] | None = None
        self._links: LinkSampler | None = None
        self._memo: dict[bytes, int] = {}  # a posture's row in _known
        self._known = np.zeros((0, 3))  # nozzle distance, link gap, link of the postures looked up
        self._memo_chain: Chain | None = None

    @classmethod
    def of_surface(cls, surface: TargetSurface, cfg: TrajectoryConfig) -> Obstacles:
        """The obstacles a target surface makes (:meth:`TargetSurface.clearance_cloud`: without
        the returns floating in the air, with the obstacles' unseen far sides and the lining no
        ray reached)."""
        return cls(*cls.cloud_of(surface, cfg), cfg)

    @staticmethod
    def cloud_of(surface: TargetSurface, cfg: TrajectoryConfig) -> tuple[F64, F64]:
        """The clearance cloud (points, normals) ``surface`` makes with the settings ``cfg``."""
        return surface.clearance_cloud(cfg.floating_offset_m, cfg.floating_cell_m, cfg.floating_min_points,
                                       cfg.floating_alone_m, cfg.shadow_m, cfg.shadow_step_m,
                                       cfg.unseen_cell_m, cfg.unseen_gap_m)

    def goal(self, chain: Chain) -> Clearance:
        """The IK's clearance goal for ``chain`` on this cloud (built once: it thins the cloud
        again and builds its own search cells, which plan_spray does on its worker thread). The links
        keep a little more than the checked clearance (this object's ``link_clearance_m``), so
        that the check passes."""
        if self._goal is None or self._goal[0] is not chain:
            self._goal = chain, Clearance(chain, self.rock, _CLEARANCE_BUFFER * self.cfg.link_clearance_m)
        return self._goal[1]

    def margins(self, chain: Chain, q: F64) -> tuple[F64, F64, NDArray[np.int64]]:
        """For joint rows q (N, n, no NaN): the nozzle tip's distance to the cloud (N,), the
        smallest signed gap of any link point (N,; negative behind the rock) and which link it is
        (capped at the search bound: farther is simply clear). A posture looked up before is not
        looked up again (the planner asks for the same ones: a point's posture, then the legs and
        spline pieces from it, a search's tree nodes, then legs from them)."""
        q = np.ascontiguousarray(q, dtype=float)
        if self._memo_chain is not chain:
            self._memo, self._memo_chain = {}, chain
            self._known = np.zeros((0, 3))
        memo = self._memo
        keys = [row.tobytes() for row in q]
        new = [i for i, k in enumerate(keys) if k not in memo]
        if new:
            rows = np.array(new)
            first = len(self._known)
            self._known = np.vstack([self._known, np.column_stack(self._look_up(chain, q[rows]))])
            for n, i in enumerate(new):
                memo.setdefault(keys[i], first + n)  # a row asked twice in one call: its first look-up
        got = self._known[np.fromiter((memo[k] for k in keys), dtype=np.int64, count=len(keys))]
        return got[:, 0].copy(), got[:, 1].copy(), got[:, 2].astype(np.int64)

    def _look_up(self, chain: Chain, q: F64) -> tuple[F64, F64, NDArray[np.int64]]:
        """The margins of postures q (N, n) looked up (see :meth:`margins`): the signed gaps at
        the link samples (:meth:`_gaps`), then the links between their samples where they pass
        near the cloud (distances there, not signed: whether a point lies behind the rock is the
        samples' to say; at points that depend on how near the ends are it would come and go
        with the posture, and a move looked at posture by posture would step over it).

        A point of a piece of length ℓ is within ℓ/2 of an end, so it keeps at least the nearer
        end's distance less ℓ/2 from every cloud point: a piece whose ends are both farther than
        1.5 link clearances plus ℓ/2 stays clear of anything a check compares (the link
        clearance, with a posture sampling's slack: at most 1.42 of it), and is not looked at;
        nor is one that could not come nearer than the posture's smallest gap so far. The others
        are looked up at points at most ``link_piece_m`` apart along them: a thin object (a
        cable, a bolt) across a link between two samples, at L from it, is then at most
        √(L² + (link_piece_m / 2)²) from a point looked at (0.103 m for L = 0.1 m at 0.05 m)."""
        k = _kernels()
        sampler = self._sampler(chain)
        pts = np.ascontiguousarray(np.transpose(sampler(q), (1, 0, 2)))  # (N, S, 3), the nozzle tip last
        d, _, low, worst = self._gaps(pts)
        between, owner, piece = k.piece_points(pts, d, low, self.cfg.link_piece_m,
                                               1.5 * self.cfg.link_clearance_m)
        if len(between):
            g = np.minimum(self.rock.nearest(between)[0], self.bound)
            k.lower_by_pieces(g, owner, piece, low, worst)  # a piece lies on the segment of the sample it ends at
        return np.minimum(d[:, -1], self.bound), low, sampler.seg[worst]

    def _gaps(self, pts: F64) -> tuple[F64, F64, F64, NDArray[np.int64]]:
        """Points pts (N, S, 3; S per posture): the distance d (N, S) to the cloud (inf beyond
        the bound) and the signed gap (N, S), capped at the bound: −d where the point lies behind
        its nearest cloud point (its offset from it against that point's inward normal, at least
        0.8 d), +d where it does not (at most 0.6 d), and in between, and between 70 % of the
        search bound and the bound, the gap goes over from one to the other in proportion
        (obstacles_jit.sample_gaps); and each posture's smallest gap and its point. (A sign that
        flipped at one angle and at the bound made slivers a few millimetres wide where a point
        0.4–0.5 m from the duct counted as behind it; a move looked at posture by posture, 5 cm
        of link travel apart, stepped over them. Gradual, they are as wide as the move is
        long.)"""
        pts = np.ascontiguousarray(pts, dtype=float)
        n, S = pts.shape[:2]
        d, idx = self.rock.nearest(pts.reshape(-1, 3))
        d, idx = d.reshape(n, S), idx.reshape(n, S)
        gap, low, worst = _kernels().sample_gaps(pts, d, idx, self.rock.points, self.rock.normals,
                                                 self.bound, _BEHIND_FROM, _BEHIND_TO, _BEHIND_FADE)
        return d, gap, low, worst

    def _sampler(self, chain: Chain) -> LinkSampler:
        """The points looked at along ``chain``'s links (``link_sample_m`` apart at most), the same
        for a posture whatever else is in the batch, and the nozzle tip last."""
        if self._links is None or self._links.chain is not chain:
            self._links = LinkSampler.along(chain, self.cfg.link_sample_m, tip=True)
        return self._links

    def check(self, chain: Chain, q: F64) -> tuple[NDArray[np.bool_], list[str | None]]:
        """(clear (N,), reason per point) for joint rows q (N, n) without NaN: the nozzle tip keeps
        ``nozzle_clearance_m`` from every cloud point; every link point keeps ``link_clearance_m``
        from the cloud and does not lie behind the rock (its offset from the nearest cloud point
        mostly against that point's inward normal)."""
        c = self.cfg
        tip, gap, link = self.margins(chain, q)
        clear = (tip >= c.nozzle_clearance_m) & (gap >= c.link_clearance_m)
        reason = np.full(len(q), None, dtype=object)
        names = [lk.name for lk in chain.links]
        for i in np.flatnonzero(~clear):
            if tip[i] < c.nozzle_clearance_m:
                reason[i] = (f"clearance: the nozzle is {tip[i]:.2f} m from the cloud (minimum "
                             f"{c.nozzle_clearance_m:.2f} m)")
            else:
                reason[i] = (f"clearance: link {link_gap(names[link[i]], gap[i], 'is')} "
                             f"(minimum {c.link_clearance_m:.2f} m)")
        return clear, list(reason)

    def failures(self, chain: Chain, q: F64) -> int:
        """How many of the joint rows q (NaN rows skipped) fail the clearance check."""
        ok = ~np.isnan(q[:, 0])
        if not ok.any():
            return 0
        tip, gap, _ = self.margins(chain, q[ok])
        return int(np.sum((tip < self.cfg.nozzle_clearance_m) | (gap < self.cfg.link_clearance_m)))


def solve_joints(solver: IKSolver, path: SprayPath, frame: TunnelFrame, cfg: TrajectoryConfig,
                 seed: F64 | None = None, obstacles: Obstacles | None = None) -> JointPath:
    """Joints for every point of ``path`` (one pass); with ``obstacles`` the links are kept off
    the rock (the IK's clearance goal).

    redundant: one template arc (the one nearest the middle of the section) through the path
    solver, then every point of the pass in one batch by least motion from the template's joints
    at the same lining angle; an arc that does not converge or jumps is solved again by the path
    solver from its neighbour's end. fixed: arc by arc through the path solver."""
    chain = solver.chain
    n = len(path)
    q = np.full((n, chain.n), np.nan)
    reason = np.full(n, None, dtype=object)
    _, th, _ = frame.coords(path.surface)
    angle = lining_angle(th)
    start = None if seed is None else np.asarray(seed, dtype=float)
    clear = None if obstacles is None else obstacles.goal(chain)
    chunks = _chunks(path.arc)
    P, D = path.positions, path.directions
    batched = sequential = 0
    if cfg.ik_mode == "redundant":
        mid = np.median(path.positions, axis=0)
        t = int(np.argmin([np.linalg.norm(P[c].mean(axis=0) - mid) - 1e-3 * len(c) for c in chunks]))
        tpl = chunks[t]
        r = solver.solve_path(P[tpl], D[tpl], seed=start, clearance=clear)
        q[tpl], reason[tpl] = r.q, r.reason
        sequential += 1
        ref = tpl[~np.isnan(r.q[:, 0])]
        rest = np.setdiff1d(np.arange(n), tpl)
        if len(ref) >= 2 and rest.size:
            order = ref[np.argsort(angle[ref])]
            seeds = np.column_stack([np.interp(angle[rest], angle[order], q[order, j])
                                     for j in range(chain.n)])
            res = solver.polish.solve(P[rest], D[rest], seeds)
            q[rest] = np.where(res.converged[:, None], chain.clip(res.q), np.nan)
        # arcs the batch could not do, outwards from the template: first by least motion from
        # the neighbour arc's joints at the same lining angle, then by the path solver
        for k in sorted(range(len(chunks)), key=lambda k: abs(k - t)):
            c = chunks[k]
            if k == t or not (np.isnan(q[c, 0]).any() or _steps(chain, q[c], None) > cfg.max_joint_step):
                batched += k != t
                continue
            nb = chunks[k - 1] if k > t else chunks[k + 1]
            good = nb[~np.isnan(q[nb, 0])]
            if len(good) >= 2:
                order = good[np.argsort(angle[good])]
                seeds = np.column_stack([np.interp(angle[c], angle[order], q[order, j]) for j in range(chain.n)])
                res = solver.polish.solve(P[c], D[c], seeds)
                if res.converged.all() and _steps(chain, res.q, None) <= cfg.max_joint_step:
                    q[c] = chain.clip(res.q)
                    batched += 1
                    continue
            end = nb[-1] if k > t else nb[0]
            prev = None if np.isnan(q[end, 0]) else q[end]
            flip = slice(None) if k > t else slice(None, None, -1)  # solve outwards from the neighbour
            # no clearance goal here: the whole pass's clearance round below covers this arc too
            r = solver.solve_path(P[c][flip], D[c][flip], seed=prev)
            q[c], reason[c] = r.q[flip], np.array(r.reason, dtype=object)[flip]
            sequential += 1
            solved = c[~np.isnan(q[c, 0])]
            if solved.size and _steps(chain, q[c], None) > cfg.max_joint_step:
                # the arc reconfigures on the way (its wrist sweep ran into a limit): solved
                # again from its far end, from the posture the sweep arrived at there, it often
                # fits one branch, and the reconfiguration moves to the link before it (the step
                # where the chunk meets its neighbour is on that link, spray off, and is left
                # out of the comparison on purpose)
                back = slice(None, None, -1) if k > t else slice(None)
                far = solved[-1] if k > t else solved[0]
                r2 = solver.solve_path(P[c][back], D[c][back], seed=q[far])
                q2 = r2.q[back]
                if (np.count_nonzero(r2.reachable) >= solved.size
                        and _steps(chain, q2, None) < _steps(chain, q[c], None)):
                    q[c], reason[c] = q2, np.array(r2.reason, dtype=object)[back]
                sequential += 1
        q = solver.smooth_path(P, D, q)
        if clear is not None and obstacles is not None:
            ok = ~np.isnan(q[:, 0])
            gap = clear.path_gap(q)
            # a target the nozzle itself cannot reach clear of the cloud (under the duct, beside
            # a person) is a hole whatever the links do: no posture is searched for it
            # (looked up only where a posture comes nearer than the margin: _clear_from_neighbours
            # reads it where the gap is below the link clearance, which those include)
            cand = np.flatnonzero(ok & (gap < clear.margin))
            fixable = np.ones(n, dtype=bool)
            fixable[cand] = obstacles.rock.nearest(P[cand])[0] >= cfg.nozzle_clearance_m
            near = cand[fixable[cand]]
            if near.size:
                q[near], gap[near] = solver.clear_path(P[near], D[near], q[near], clear, gap[near])
            q = _clear_from_neighbours(solver, P, D, q, chunks, clear, cfg.link_clearance_m, gap=gap,
                                       fixable=fixable)
            q = solver.smooth_path(P, D, q)
    else:
        prev = start
        for c in chunks:
            r = solver.solve_path(P[c], D[c], mode="fixed", seed=prev)
            q[c], reason[c] = r.q, r.reason
            sequential += 1
            good = np.flatnonzero(~np.isnan(r.q[:, 0]))
            if good.size:
                prev = r.q[good[-1]]
    ok = ~np.isnan(q[:, 0])
    reason[~ok & (reason == None)] = "out of reach: no joint solution"  # noqa: E711
    good = q[ok]
    step = np.max(np.abs(np.diff(good, axis=0)), axis=0) if len(good) > 1 else np.zeros(chain.n)
    return JointPath(q, ok, list(reason), step, batched, sequential)


def _clear_from_neighbours(solver: IKSolver, P: F64, D: F64, q_path: F64,
                           chunks: list[NDArray[np.int64]], clear: Clearance, limit_m: float,
                           rounds: int = 2, gap: F64 | None = None,
                           fixable: NDArray[np.bool_] | None = None) -> F64:
    """Points whose links still come nearer the rock than ``limit_m`` (the checked clearance),
    solved again with the clearance goal from the nearest clear posture of the same arc.

    The clearance goal only descends from where a posture is: a posture whose link has gone deep
    behind the rock (the second boom through the crown near the boom) has no way out nearby, while
    a neighbour a few points along the arc reaches almost the same target clear of it. A new
    solution is kept where it converged and is clearer; each round starts from the last.
    ``gap``: each posture's clearance (inf for NaN rows) if known; ``fixable``: the points worth
    solving again (default all)."""
    q = np.array(q_path, dtype=float, copy=True)
    ok = ~np.isnan(q[:, 0])
    gap = clear.path_gap(q, gap)
    worth = np.ones(len(q), dtype=bool) if fixable is None else fixable
    for _ in range(rounds):
        fails = ok & (gap < limit_m)
        bad = fails & worth
        seeds = q.copy()
        for c in chunks:
            good, b = c[ok[c] & ~fails[c]], c[bad[c]]
            if good.size and b.size:
                seeds[b] = q[good[np.argmin(np.abs(b[:, None] - good[None, :]), axis=1)]]
        todo = np.flatnonzero(bad & np.any(seeds != q, axis=1))
        if todo.size == 0:
            break
        res = solver.redundant.solve(P[todo], D[todo], seeds[todo], clearance=clear)
        new_gap = clear.gap(res.q)
        better = res.converged & (new_gap > gap[todo])
        q[todo[better]] = res.q[better]
        gap[todo[better]] = new_gap[better]
    return q

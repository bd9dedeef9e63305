"""One entry point for inverse kinematics: a target in, solutions, a choice and a reason out.

Modes
- ``fixed``: the paper's fixed-joint method (real joints 5 and 6 frozen), closed form, every
  branch verified by FK, one chosen by the paper's rules. A 5-D target (tip + spray axis) leaves
  the roll free: ``roll_samples`` rolls are tried and the best branch over all of them is chosen.
- ``redundant``: all 8 joints by damped least squares with null-space goals (5-D by default,
  6-D for a full pose), seeded from the given seed or from the closed form.

Unreachable targets come back with ``chosen = None`` and a reason; never a silently wrong answer.
"""

from __future__ import annotations

import itertools
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from daemon.kinematics.chain import F64, Chain
from daemon.kinematics.clearance import Clearance, RockCloud, warm_kernels
from daemon.kinematics.fixed_ik import FixedJointIK, FixedSolutions, axis_poses
from daemon.kinematics.geometry import unit, wrap_angle
from daemon.kinematics.redundant_ik import RedundantIK, RedundantResult
from daemon.kinematics.selection import choose, nearest_equivalent
from daemon.kinematics.settings import IKConfig

Mode = Literal["fixed", "redundant"]
_RANDOM_SEEDS = 8
_PATH_SEEDS = 4
_WRIST_MARGIN = 0.05  # a path whose roll or tilt comes closer to a limit (fraction of range) tries the other branch
_SEED_MEMO = 256  # targets whose closed-form seeds are remembered (a hole of a path is tried again and again)

# Extra frozen settings of (swing, tele2), as fractions of their ranges from the lower limit, used
# only to seed the redundant solver when the paper's frozen values cannot reach a target; tried in
# this order, lazily, so a target the first seed reaches costs nothing more.
_SEED_FREEZES = tuple((fs, ft) for fs in (0.5, 0.25, 0.75, 0.05, 0.95) for ft in (0.0, 0.5, 1.0)
                      if (fs, ft) != (0.5, 0.0))


@dataclass
class IKResult:
    """solutions: (K, n) verified solutions; chosen: (n,) or None; reason: why None, else None;
    condition: 5-D conditioning of the chosen posture; pos_err m / ang_err rad of the chosen."""

    solutions: F64
    chosen: F64 | None
    reason: str | None
    condition: float | None = None
    pos_err: float | None = None
    ang_err: float | None = None


@dataclass
class PathResult:
    """Joint trajectory for a path: q (N, n), NaN rows where unreachable; reachable (N,);
    reason per point (None where reachable); largest joint step between neighbouring reachable
    points, per joint (n,); ``condition`` (N,, NaN where unreachable) on first access."""

    q: F64
    reachable: NDArray[np.bool_]
    reason: list[str | None]
    max_step: F64
    conditioning: Callable[[F64], F64] = field(repr=False, compare=False)

    @cached_property
    def condition(self) -> F64:
        cond = np.full(len(self.q), np.nan)
        if self.reachable.any():
            cond[self.reachable] = self.conditioning(self.q[self.reachable])
        return cond


@dataclass
class _Branches:
    """One target's closed-form seeds so far: its poses over the roll samples and, per seeder
    asked so far, the in-limit branches."""

    poses: tuple[F64, int, int]
    found: list[F64]
    lock: threading.Lock = field(default_factory=threading.Lock)


class IKSolver:
    """Closed-form and redundant IK for one machine; reusable, thread-safe. Its one state is a
    memo of the closed-form seeds of the last ``_SEED_MEMO`` targets (they depend on the target
    alone), which changes no answer."""

    def __init__(self, chain: Chain, cfg: IKConfig):
        self.chain = chain
        self.cfg = cfg
        self.frozen = dict(zip(cfg.frozen_joints, cfg.frozen_values, strict=True))
        self.fixed = FixedJointIK(chain, self.frozen)
        # the tilt lines the spray axis up with the roll axis where θ = q + offset = π/2
        singular = (self.fixed.idx["tilt"], float(np.pi / 2 - self.fixed.off11))
        self.redundant = RedundantIK(chain, cfg.redundant, cfg.swing_joint, singular)
        # least-motion Newton from a seed, no null-space goals: for points between solved ones
        self.polish = RedundantIK(chain, cfg.redundant.model_copy(update={"null_iterations": 0}),
                                  cfg.swing_joint)
        self.rolls = np.linspace(-np.pi, np.pi, cfg.roll_samples, endpoint=False)
        # the wrist (roll, tilt, tilt offset) of the fixed-joint structure, for branch flips
        fx = self.fixed
        self.wrist: tuple[int, int, float] | None = (fx.idx["roll"], fx.idx["tilt"], fx.off11)
        names = list(self.frozen)
        self._seeders = [self.fixed]
        if len(names) == 2:
            ja, jb = (chain.index(n) for n in names)
            for fa, fb in _SEED_FREEZES:
                vals = (chain.lower[ja] + fa * chain.range[ja], chain.lower[jb] + fb * chain.range[jb])
                self._seeders.append(FixedJointIK(chain, dict(zip(names, vals, strict=True))))
        self._branches: OrderedDict[bytes, _Branches] = OrderedDict()
        self._branches_lock = threading.Lock()

    def warm(self) -> None:
        """Load the compiled IK kernels now (their first use in a process loads them from numba's
        cache, ~0.5 s, or compiles them, seconds, after an install), so that a plan does not:
        the redundant solver's without and with a clearance goal (a rock point above the tip)
        and the closed form's for one pose and for a few, the redundant solver's run along a
        path, and the rock queries' screen and link samples."""
        ch = self.chain
        T = ch.fk(ch.mid)
        tip, axis = T[None, :3, 3], T[None, :3, 0]
        self.polish.solve(tip, axis, ch.mid[None])
        self.redundant.solve_chain(tip, axis, ch.mid)
        warm_kernels(ch)
        rock = RockCloud(tip + np.array([0.0, 0.0, 0.5]), np.array([[0.0, 0.0, -1.0]]), 0.1, 0.5)
        self.redundant.solve(tip, axis, ch.mid[None], clearance=Clearance(ch, rock, 0.1))
        self.fixed.solve(T)
        self.fixed.solve(np.stack([T, T]))

    # ------------------------------------------------------------------ single targets
    def solve_pose(self, T: ArrayLike, mode: Mode = "fixed", seed: ArrayLike | None = None,
                   prev_delta: ArrayLike | None = None) -> IKResult:
        """A full 6-D nozzle pose (4, 4)."""
        Tm = _checked_pose(T)
        if mode == "fixed":
            sol = self.fixed.solve(Tm)
            return self._pick(sol, 0, Tm[:3, 3], seed, prev_delta, "the pose")
        seeds = self._seed_list(Tm[None, :3, 3], Tm[None, :3, 0], seed)
        return self._refine(Tm[:3, 3], Tm[:3, 0], seeds, Tm[:3, :3])

    def solve_axis(self, position: ArrayLike, direction: ArrayLike, mode: Mode = "redundant",
                   seed: ArrayLike | None = None, roll: float | None = None,
                   prev_delta: ArrayLike | None = None) -> IKResult:
        """A 5-D target: tip position (3,) and spray axis (3,); roll fixed only if given."""
        p, d = _checked_axis(position, direction)
        if mode == "fixed":
            rolls = self.rolls if roll is None else np.array([roll])
            sol = self.fixed.solve_axis(p, d, rolls)
            return self._pick(sol, 0, p, seed, prev_delta, "the tip and spray axis")
        seeds = self._seed_list(p[None], d[None], seed)
        return self._refine(p, d, seeds, None)

    def _pick(self, sol: FixedSolutions, i: int, target: F64, seed: ArrayLike | None,
              prev_delta: ArrayLike | None, what: str) -> IKResult:
        ok = sol.ok[i]
        sols = sol.q[i][ok]
        idx, moved = choose(self.chain, self.cfg.selection, sol.q[i], sol.in_limits[i], seed, prev_delta)
        if idx is None:
            far = self.chain.beyond_reach(target)
            if far:
                reason = far
            elif sol.degenerate[i]:
                reason = ("singular: the wrist is on the slew axis or the tilt axis is normal to "
                          "the boom plane; the closed form has no unique solution")
            elif ok.any():
                reason = (f"joint limit: {int(ok.sum())} branch(es) reach {what} but none within "
                          f"the joint limits ({self._worst_limit(sols)})")
            else:
                reason = "out of reach: no branch of the fixed-joint arm reaches " + what
            return IKResult(sols, None, reason)
        q = self.chain.clip(moved[idx])  # removes round-off just outside a limit
        cond = float(self.chain.conditioning(q, self.cfg.redundant.rotation_scale_m))
        return IKResult(sols, q, None, cond, float(sol.pos_err[i, idx]), float(sol.ang_err[i, idx]))

    def _worst_limit(self, sols: F64) -> str:
        ch = self.chain
        over = np.maximum(ch.lower - sols, 0) + np.maximum(sols - ch.upper, 0)
        frac = over / ch.range
        best = int(np.argmin(frac.sum(axis=1)))
        parts = [f"{ch.names[j]} {self._fmt(j, sols[best, j])} outside "
                 f"[{self._fmt(j, ch.lower[j])}, {self._fmt(j, ch.upper[j])}]"
                 for j in map(int, np.flatnonzero(over[best] > 0))]
        return "; ".join(parts) if parts else "limits"

    def _fmt(self, j: int, v: float) -> str:
        return f"{v:.3f} m" if self.chain.prismatic[j] else f"{np.degrees(v):.1f}°"

    def _seed_list(self, p: F64, d: F64, seed: ArrayLike | None) -> Iterator[F64]:
        """Seeds for the redundant solver, best first, made only when asked for: the caller's,
        then in-limit closed-form branches with the paper's frozen values, then with the frozen
        joints elsewhere in their ranges, then mid-range, then a few fixed pseudo-random
        postures (the same ones every call, so results are repeatable)."""
        if seed is not None:
            yield np.asarray(seed, dtype=float)
        ref = self.chain.mid if seed is None else np.asarray(seed, dtype=float)
        for k in range(len(self._seeders)):
            cands = self._in_limit_branches(p, d, k)
            if len(cands):
                idx, moved = choose(self.chain, self.cfg.selection, cands, np.ones(len(cands), dtype=bool), ref)
                assert idx is not None
                yield moved[idx]
        yield self.chain.mid.copy()
        rng = np.random.default_rng(0)
        yield from rng.uniform(self.chain.lower, self.chain.upper, size=(_RANDOM_SEEDS, self.chain.n))

    def _in_limit_branches(self, p: F64, d: F64, k: int) -> F64:
        """The in-limit closed-form branches (K, n) of seeder k (its frozen setting) for the
        target p, d (1, 3) over every other roll sample; remembered per target, seeder by seeder
        as they are asked for (a target the first seeder reaches costs one)."""
        key = p.tobytes() + d.tobytes()
        with self._branches_lock:
            entry = self._branches.get(key)
            if entry is not None:
                self._branches.move_to_end(key)
        if entry is None:
            # the same poses for every frozen setting
            entry = _Branches(axis_poses(p, d, self.rolls[::2]), [])
            with self._branches_lock:
                self._branches[key] = entry
                while len(self._branches) > _SEED_MEMO:
                    self._branches.popitem(last=False)
        with entry.lock:
            for seeder in self._seeders[len(entry.found):k + 1]:
                sol = seeder.solve_axis_poses(*entry.poses)
                entry.found.append(sol.q[0][sol.in_limits[0]])
            return entry.found[k]

    def _first_converged(self, p: F64, d: F64, seeds: Iterable[F64], R: F64 | None
                         ) -> tuple[RedundantResult | None, str]:
        """The redundant solve of target p, d (rotation R) from the first of ``seeds`` that
        converges, and None with the last one's reason if none does."""
        last = None
        for s in seeds:
            last = self.redundant.solve(p[None], d[None], s[None], None if R is None else R[None])
            if last.converged[0]:
                return last, ""
        assert last is not None
        reason = last.reason[0]
        assert reason is not None
        return None, reason

    def _refine(self, p: F64, d: F64, seeds: Iterable[F64], R: F64 | None) -> IKResult:
        res, reason = self._first_converged(p, d, seeds, R)
        if res is None:
            return IKResult(np.zeros((0, self.chain.n)), None, reason)
        q = res.q[0]
        return IKResult(q[None], q, None, float(res.condition[0]), float(res.pos_err[0]),
                        float(res.ang_err[0]))

    # ------------------------------------------------------------------ paths
    def solve_path(self, positions: ArrayLike, directions: ArrayLike, mode: Mode = "redundant",
                   seed: ArrayLike | None = None, clearance: Clearance | None = None) -> PathResult:
        """Joints for a sequence of 5-D targets, continuous along the path.

        fixed: every point's closed-form branches over all rolls, chosen by the paper's rules
        against the previous point. redundant: a coarse pass solves points about
        ``path_coarse_spacing_m`` apart in order, each from the previous solution; the points in
        between are solved in one batch, each seeded by interpolating its coarse neighbours; any
        point that fails, or a step larger than ``path_max_step`` of a joint's range, is solved
        again in order from its neighbour. Points that cannot be reached keep NaN joints and a
        reason."""
        P, D = _checked_path(positions, directions)
        start = None if seed is None else np.asarray(seed, dtype=float)
        if start is not None and (start.shape != (self.chain.n,) or not np.isfinite(start).all()):
            raise ValueError(f"a path's seed must be {self.chain.n} finite joint values, got "
                             f"{np.array2string(start, precision=3)}")
        if mode == "fixed":
            q, reason = self._fixed_path(P, D, start)
        else:
            q, reason = self._redundant_path(P, D, start, clearance)
        ok = ~np.isnan(q[:, 0])
        good = q[ok]
        step = np.max(np.abs(np.diff(good, axis=0)), axis=0) if len(good) > 1 else np.zeros(self.chain.n)
        return PathResult(q, ok, reason, step, self.redundant.conditioning)

    def _fixed_path(self, P: F64, D: F64, prev: F64 | None) -> tuple[F64, list[str | None]]:
        n = P.shape[0]
        q = np.full((n, self.chain.n), np.nan)
        reason: list[str | None] = [None] * n
        sol = self.fixed.solve_axis(P, D, self.rolls)
        prev_delta = None
        for i in range(n):
            r = self._pick(sol, i, P[i], prev, prev_delta, "the tip and spray axis")
            if r.chosen is None:
                reason[i] = r.reason
                continue
            if prev is not None:
                prev_delta = r.chosen - prev
            q[i] = prev = r.chosen
        return q, reason

    def _sequential(self, P: F64, D: F64, idx: list[int], q: F64, reason: list[str | None],
                    prev: F64 | None) -> F64 | None:
        """Solve points idx in order, each from the previous solution with the null-space goals
        (they keep the joints off their limits and the swing near 0 as the path goes on), then
        from fresh seeds; returns the last one. The runs from the previous solution go through
        the redundant solver's chained solve (one kernel call for a run, not one per point)."""
        pos = 0
        while pos < len(idx):
            if prev is not None:
                run = idx[pos:]
                qs, m = self.redundant.solve_chain(P[run], D[run], prev)
                for k in range(m):
                    q[run[k]] = qs[k]
                    reason[run[k]] = None
                if m:
                    prev = qs[m - 1]
                pos += m
                if pos == len(idx):
                    break
            i = idx[pos]
            pos += 1
            far = self.chain.beyond_reach(P[i])
            # a point of a path gets a few fresh seeds, not every one a lone target gets: an
            # unreachable point must not cost seconds (the previous solution, first of them, has
            # just failed)
            seeds = itertools.islice(self._seed_list(P[i:i + 1], D[i:i + 1], prev),
                                     0 if prev is None else 1, _PATH_SEEDS)
            res, why = (None, far) if far else self._first_converged(P[i], D[i], seeds, None)
            if res is None:
                q[i] = np.nan
                reason[i] = why
                continue
            qi = res.q[0] if prev is None else nearest_equivalent(self.chain, res.q[0], prev)
            q[i] = prev = qi
            reason[i] = None
        return prev

    def _redundant_path(self, P: F64, D: F64, start: F64 | None, clearance: Clearance | None
                        ) -> tuple[F64, list[str | None]]:
        ch, cfg = self.chain, self.cfg
        n = P.shape[0]
        q = np.full((n, ch.n), np.nan)
        reason: list[str | None] = [None] * n
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        marks = np.floor(s / cfg.path_coarse_spacing_m)
        coarse = sorted({0, n - 1, *np.flatnonzero(np.diff(marks) > 0) + 1})
        self._sequential(P, D, coarse, q, reason, start)
        first = next((i for i in coarse if not np.isnan(q[i, 0])), None)
        score = self._coarse_score(q[coarse]) if self.wrist is not None else None
        if first is not None and score is not None and (score[0] or score[1] or -score[2] < _WRIST_MARGIN):
            # the same path on the other wrist branch (roll + π, tilt mirrored): a sweep of the
            # roll that runs into its limit on one branch fits on the other
            q2 = np.full_like(q, np.nan)
            reason2: list[str | None] = [None] * n
            self._sequential(P, D, coarse, q2, reason2, self._flip(q[first]))
            if self._coarse_score(q2[coarse]) < score:
                q, reason = q2, reason2
        # the points between two solved coarse points, in one batch, each by the least motion
        # from the interpolation of its coarse neighbours (no null-space goals: those would
        # settle each point somewhere else in the null space and the joints would zigzag)
        c = np.array(coarse)
        a, b = c[:-1], c[1:]
        use = (b - a >= 2) & ~np.isnan(q[a, 0]) & ~np.isnan(q[b, 0])
        a, b = a[use], b[use]
        if a.size:
            pair = np.repeat(np.arange(a.size), b - a - 1)  # the coarse pair each inner point is in
            ii = np.concatenate([np.arange(lo + 1, hi) for lo, hi in zip(a, b, strict=True)])
            qa, qb = q[a][pair], nearest_equivalent(ch, q[b], q[a])[pair]
            f = ((s[ii] - s[a][pair]) / np.maximum(s[b] - s[a], 1e-12)[pair])[:, None]
            res = self.polish.solve(P[ii], D[ii], (1 - f) * qa + f * qb)
            q[ii[res.converged]] = res.q[res.converged]
        self._repair(P, D, q, reason, start, coarse)
        q = self.smooth_path(P, D, q)
        if clearance is not None:
            # the links are kept off the rock afterwards, in one batch, then smoothed again
            q = self.smooth_path(P, D, self.clear_path(P, D, q, clearance)[0])
        return q, reason

    def clear_path(self, P: F64, D: F64, q_path: F64, clearance: Clearance,
                   gap: F64 | None = None) -> tuple[F64, F64]:
        """Points of a solved path (NaN rows are holes) whose links come nearer the rock than the
        clearance margin, solved again in one batch with the clearance goal; a new solution is
        kept where it converged and is clearer. ``gap``: each row's clearance if known. Returns
        the joints and each row's clearance after (inf for NaN rows)."""
        q = np.array(q_path, dtype=float, copy=True)
        gap = clearance.path_gap(q, gap)
        near = np.flatnonzero(gap < clearance.margin)
        if near.size:
            res = self.redundant.solve(P[near], D[near], q[near], clearance=clearance)
            new_gap = clearance.gap(res.q)
            better = res.converged & (new_gap > gap[near])
            q[near[better]] = res.q[better]
            gap[near[better]] = new_gap[better]
        return q, gap

    def _flip(self, q: F64) -> F64:
        """The other wrist branch: roll + π and tilt mirrored, the spray axis unchanged."""
        assert self.wrist is not None
        roll, tilt, tilt_offset = self.wrist
        out = q.copy()
        out[roll] = wrap_angle(q[roll] + np.pi)
        out[tilt] = wrap_angle(np.pi - 2.0 * tilt_offset - q[tilt])
        return self.chain.clip(out)

    def _coarse_score(self, qc: F64) -> tuple[int, int, float]:
        """Lower is better: unsolved points, jumps, then closeness of the wrist to its limits."""
        assert self.wrist is not None
        ok = ~np.isnan(qc[:, 0])
        good = qc[ok]
        if len(good) == 0:
            return (len(qc), 0, 0.0)
        w = list(self.wrist[:2])
        rel = (good[:, w] - self.chain.lower[w]) / self.chain.range[w]
        margin = float(np.min(np.minimum(rel, 1.0 - rel)))
        jumps = 0
        if len(good) > 1:
            jumps = int(np.sum(np.max(np.abs(np.diff(good, axis=0)) / self.chain.range, axis=1)
                               > 4 * self.cfg.path_max_step))
        return (int((~ok).sum()), jumps, -round(margin, 3))

    def _repair(self, P: F64, D: F64, q: F64, reason: list[str | None], start: F64 | None,
                coarse: list[int]) -> None:
        """A stretch with an unsolved point or a jump is solved again in order from its left
        neighbour, up to the next coarse point; unless the two coarse points around it already
        differ by a jump (a reconfiguration the path itself needs, such as a wrist flip at a
        joint limit): solving the points between them again in order cannot remove that."""
        ch, n = self.chain, P.shape[0]
        coarse_after = np.searchsorted(coarse, np.arange(n), side="right")
        done_upto = -1
        while done_upto < n - 1:
            # the first point after the last stretch that is unsolved or jumps from its left
            # neighbour (the start for the first; a step with a NaN end compares false), from the
            # joints as the stretches before it left them
            if done_upto >= 0:
                full = q[done_upto:]
            else:
                full = np.vstack([q[:1] if start is None else start[None], q])
            steps = np.max(np.abs(np.diff(full, axis=0)) / ch.range, axis=1) > self.cfg.path_max_step
            todo = np.flatnonzero(np.isnan(q[done_upto + 1:, 0]) | steps)
            if todo.size == 0:
                break
            i = done_upto + 1 + int(todo[0])
            left = q[i - 1] if i > 0 else start
            jump = bool(steps[todo[0]])
            end = coarse[coarse_after[i]] if coarse_after[i] < len(coarse) else n - 1
            begin = coarse[coarse_after[i] - 1] if coarse_after[i] > 0 else 0
            if jump and not np.isnan(q[begin, 0]) and not np.isnan(q[end, 0]):
                span = np.max(np.abs(q[end] - q[begin]) / ch.range)
                if span > self.cfg.path_max_step * max(end - begin, 1):
                    done_upto = end
                    continue
            prev = left if left is not None and not np.isnan(left[0]) else None
            self._sequential(P, D, list(range(i, end + 1)), q, reason, prev)
            done_upto = end

    def smooth_path(self, P: F64, D: F64, q_path: F64) -> F64:
        """Joint solutions (N, n) of a 5-D path, smoothed along it in the redundant directions.

        A redundant arm can meet consecutive targets with solutions that zigzag through its null
        space (two telescopes trading length point to point). Each run of solved points (NaN rows
        are holes) is smoothed (quadratic Savitzky-Golay over ``path_smooth_window`` points), then
        every point is put back on its target by the least joint motion; a point that cannot be
        put back keeps its unsmoothed solution."""
        q = np.array(q_path, dtype=float, copy=True)
        w = self.cfg.path_smooth_window
        if w < 3:
            return q
        ok = ~np.isnan(q[:, 0])
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a < w:
                continue
            run = q[a:b].copy()
            for _ in range(self.cfg.path_smooth_rounds):
                smooth = self.chain.clip(savgol_quadratic(run, w))
                res = self.polish.solve(P[a:b], D[a:b], smooth)
                run = np.where(res.converged[:, None], res.q, run)
            q[a:b] = run
        return q

def savgol_quadratic(x: F64, window: int) -> F64:
    """Quadratic Savitzky-Golay smoothing of the rows of x (N, k) over an odd ``window`` ≤ N, the
    first and last half-windows from the quadratic fitted to the first and last window (scipy's
    ``savgol_filter(x, window, 2, axis=0, mode="interp")``; scipy.signal imports scipy.stats,
    two seconds that a plan should not pay on its first call)."""
    half = window // 2
    V = np.vander(np.arange(-half, half + 1, dtype=float), 3, increasing=True)  # (w, 3)
    fit = np.linalg.pinv(V)  # (3, w): window values -> quadratic coefficients
    out = np.empty_like(x)
    windows = np.lib.stride_tricks.sliding_window_view(x, window, axis=0)  # (N − w + 1, k, w)
    out[half:len(x) - half] = windows @ fit[0]
    out[:half] = V[:half] @ (fit @ x[:window])
    out[len(x) - half:] = V[half + 1:] @ (fit @ x[-window:])
    return out


def _checked_path(positions: ArrayLike, directions: ArrayLike) -> tuple[F64, F64]:
    P = np.atleast_2d(np.asarray(positions, dtype=float))
    D = np.atleast_2d(np.asarray(directions, dtype=float))
    if P.shape != D.shape or P.shape[1:] != (3,) or P.shape[0] == 0:
        raise ValueError(f"positions and directions must both be (N, 3), got {P.shape} and {D.shape}")
    if not (np.isfinite(P).all() and np.isfinite(D).all()):
        raise ValueError("positions and directions must be finite")
    if (np.linalg.norm(D, axis=1) < 1e-9).any():
        raise ValueError("a spray direction is the zero vector")
    return P, unit(D)


def _checked_pose(T: ArrayLike) -> F64:
    Tm = np.asarray(T, dtype=float)
    if Tm.shape != (4, 4):
        raise ValueError(f"a pose must be a 4×4 matrix, got shape {Tm.shape}")
    if not np.isfinite(Tm).all():
        raise ValueError("the pose has non-finite entries")
    R = Tm[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError("the pose's rotation part is not a rotation (orthonormal, det +1)")
    if np.abs(Tm[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError("the pose's last row must be [0, 0, 0, 1]")
    return Tm


def _checked_axis(position: ArrayLike, direction: ArrayLike) -> tuple[F64, F64]:
    p = np.asarray(position, dtype=float).reshape(-1)
    d = np.asarray(direction, dtype=float).reshape(-1)
    if p.shape != (3,) or d.shape != (3,):
        raise ValueError("position and direction must have 3 numbers each")
    if not (np.isfinite(p).all() and np.isfinite(d).all()):
        raise ValueError("position and direction must be finite")
    norm = float(np.linalg.norm(d))
    if norm < 1e-9:
        raise ValueError("the spray direction must not be the zero vector")
    return p, d / norm

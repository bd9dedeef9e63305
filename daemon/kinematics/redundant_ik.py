"""5-D redundant IK: all 8 joints, damped least squares, null-space goals, joint limits. Batched.

The nozzle task is 5-D (tip position and spray axis; roll about the axis is free), so the 8-joint
boom has 3 redundant degrees of freedom. Damped least squares solves the task in joint-range units
(u = q / range, so a metre of telescope and a radian of slew are weighed by how much of their
travel they use) and spends the redundancy, in the task's null space, on

- staying near mid-range,
- keeping real joint 5 (the second-boom swing) near 0, as the paper's operators do,
- staying near the seed (smooth motion along a path),
- keeping away from the joint limits (a quadratic push inside ``limit_margin`` of each end),

and never leaves the limits: a joint at a limit whose step would push it further is taken out of the
solve for that iteration. A target that is not met within the iteration budget is reported with a
reason: a joint held at a limit, a singular posture, or out of reach.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from daemon.kinematics.chain import F64, Chain
from daemon.kinematics.clearance import Clearance
from daemon.kinematics.geometry import angle_between, unit, wrap_angle
from daemon.kinematics.selection import nearest_equivalent
from daemon.kinematics.settings import RedundantConfig
from daemon.kinematics.workers import lazy_pool

_STALL_WINDOW = 25
_PLANE_MOVE = 2.0  # compiled clearance goal: a sample this far (× margin) from its look-up looks again
_CLEAR_PATIENCE = 15  # clearance-goal iterations without a millimetre's gain before it gives up
_PARALLEL_TARGETS = 500  # a compiled batch gets a thread per this many targets, up to _WORKERS
# a round of the clearance goal (the rock looked up for every link sample, then an iteration or a
# few per target) gets a thread per this many targets
_PARALLEL_CLEAR_TARGETS = 100
_WORKERS = max(1, min(4, os.cpu_count() or 1))


@dataclass(frozen=True)
class RedundantResult:
    """Per target: q (N, n), converged (N,), pos_err (N,) m, ang_err (N,) rad, iterations (N,);
    on first access ``condition`` (N,) and ``reason`` (N,, text or None where converged): most
    callers never ask (a failed seed that another seed replaces), and the conditioning behind
    them costs more than a least-motion solve."""

    q: F64
    converged: NDArray[np.bool_]
    pos_err: F64
    ang_err: F64
    iterations: NDArray[np.int64]
    targets: F64 = field(repr=False, compare=False)
    solver: RedundantIK = field(repr=False, compare=False)

    @cached_property
    def condition(self) -> F64:
        return np.atleast_1d(self.solver.conditioning(self.q))

    @cached_property
    def reason(self) -> list[str | None]:
        reason: list[str | None] = [None] * len(self.q)
        bad = np.flatnonzero(~self.converged)
        if bad.size:
            cond = np.atleast_1d(self.solver.conditioning(self.q[bad]))
            for i, ci in zip(bad, cond, strict=True):
                reason[i] = self.solver.why(self.q[i], self.targets[i], self.pos_err[i], self.ang_err[i], ci)
        return reason


def _split(n: int, per_thread: int = 0) -> list[tuple[int, int]]:
    """Row ranges of a batch of n targets, one per worker thread (one range below ``per_thread``,
    default ``_PARALLEL_TARGETS``, targets: a thread hand-off costs more than it saves there)."""
    k = min(_WORKERS, max(1, n // (per_thread or _PARALLEL_TARGETS)))
    edges = np.linspace(0, n, k + 1).astype(int)
    return list(itertools.pairwise(edges.tolist()))


_pool = lazy_pool(_WORKERS, "ik")


class RedundantIK:
    def __init__(self, chain: Chain, cfg: RedundantConfig, swing_joint: str,
                 wrist: tuple[int, float] | None = None):
        """``wrist``: (joint, value) where that joint lines the spray axis up with the roll axis
        (the wrist singularity, repeating every π); the null space keeps it
        ``wrist_clearance_deg`` away."""
        self.chain = chain
        self.cfg = cfg
        self.swing = chain.index(swing_joint)
        self.wrist = wrist
        # solve in u = q / scale: fractions of each joint's range, the swing made "stiffer" so that
        # least-motion steps leave it alone unless the task needs it (the paper's operators
        # barely move it)
        mobility = np.ones(chain.n)
        mobility[self.swing] = cfg.swing_mobility
        self.mobility = mobility
        self.scale = chain.range * mobility
        self.step_limit = np.where(chain.prismatic, cfg.max_step_m, cfg.max_step_rad) / self.scale
        # 5-D targets without a clearance goal go through the compiled kernel (redundant_jit.py);
        # False keeps them on the numpy path (the kernel's tests compare the two)
        self.compiled = True
        self._jit: tuple[Any, tuple[Any, ...]] | None = None  # the kernel module and its constants
        self._joint_link = np.ascontiguousarray(chain.joint_link, dtype=np.int64)

    def _task(self, q: F64, pt: F64, xt: F64, Rt: F64 | None) -> tuple[F64, F64, F64, F64]:
        """Task Jacobian in range units (N,m,n), error (N,m), position and angle errors.

        m = 5 (tip and spray axis) or, with target rotations Rt, m = 6 (full pose)."""
        ch, s = self.chain, self.cfg.rotation_scale_m
        if Rt is not None:
            J, R, p = ch.geometric(q)
            # rotation vector of Rt·Rᵀ, the turn that takes the nozzle frame to the target
            rv = Rotation.from_matrix(Rt @ np.swapaxes(R, 1, 2)).as_rotvec()
            e = np.concatenate([pt - p, s * rv], axis=1)
            J = J.copy()
            J[:, 3:] *= s
            return J * self.scale, e, np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(rv, axis=1)
        J5, p, R = ch.task_jacobian(q, s)
        x = R[:, :, 0]
        ang = angle_between(x, xt)
        # the direction to turn the spray axis, in the tangent plane at x, with length = angle
        tangent = unit(xt - np.sum(x * xt, axis=1, keepdims=True) * x) * ang[:, None]
        e = np.empty((q.shape[0], 5))
        e[:, :3] = pt - p
        e[:, 3] = s * np.sum(tangent * R[:, :, 1], axis=1)
        e[:, 4] = s * np.sum(tangent * R[:, :, 2], axis=1)
        return J5 * self.scale, e, np.linalg.norm(e[:, :3], axis=1), ang

    def _null_gradient(self, q: F64, seed: F64) -> F64:
        """Gradient of the secondary cost with respect to u, (N, n)."""
        ch, c = self.chain, self.cfg
        u = (q - ch.mid) / ch.range
        g = c.weight_mid_range * 2.0 * u
        g = g + c.weight_seed * 2.0 * (q - seed) / ch.range
        g[:, self.swing] += c.weight_swing_zero * 2.0 * q[:, self.swing] / ch.range[self.swing]
        lo = (q - ch.lower) / ch.range
        hi = (ch.upper - q) / ch.range
        m = max(c.limit_margin, 1e-9)
        g = g - c.weight_limits * 2.0 * np.maximum(m - lo, 0.0) / m
        g = g + c.weight_limits * 2.0 * np.maximum(m - hi, 0.0) / m
        if self.wrist is not None and c.weight_wrist > 0:
            j, singular = self.wrist
            off = wrap_angle(2.0 * (q[:, j] - singular)) / 2.0  # signed distance to the nearest one
            band = np.radians(c.wrist_clearance_deg)
            g[:, j] -= c.weight_wrist * 2.0 * np.sign(off) * np.maximum(band - np.abs(off), 0.0) / band * ch.range[j]
        return g * self.mobility  # the gradient above is per unit of range; u is per unit of scale

    def solve(self, positions: ArrayLike, directions: ArrayLike, seeds: ArrayLike,
              rotations: ArrayLike | None = None, use_limits: bool = True,
              clearance: Clearance | None = None) -> RedundantResult:
        """Solve N targets (tip positions (N,3), spray axes (N,3)) from seeds (N, n); with
        ``rotations`` (N,3,3) the full nozzle orientation is imposed (6-D); with ``clearance``
        the links are also kept off the rock (a null-space goal, pursued for up to
        ``clearance_iterations`` while a link is nearer than its margin)."""
        ch, c = self.chain, self.cfg
        pt = np.atleast_2d(np.asarray(positions, dtype=float))
        xt = unit(np.atleast_2d(np.asarray(directions, dtype=float)))
        Rt = None if rotations is None else np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
        m = 5 if Rt is None else 6
        seed = np.atleast_2d(np.asarray(seeds, dtype=float)).copy()
        if use_limits:
            seed = ch.clip(seed)
        n = pt.shape[0]
        if pt.shape[1:] != (3,) or xt.shape != pt.shape or seed.shape != (n, ch.n):
            raise ValueError(f"targets (N, 3), axes (N, 3) and seeds (N, {ch.n}) must agree, got "
                             f"{pt.shape}, {xt.shape} and {seed.shape}")
        if not (np.isfinite(pt).all() and np.isfinite(xt).all() and np.isfinite(seed).all()):
            raise ValueError("targets, axes and seeds must be finite")
        if Rt is None and use_limits and self.compiled:
            return self._solve_compiled(pt, xt, seed, clearance)
        q = seed.copy()
        iters = np.zeros(n, dtype=np.int64)
        done = np.zeros(n, dtype=bool)
        # error a stall window ago: a target whose error has not halved since is given up early
        # (an unreachable target would otherwise use the whole iteration budget)
        window_err = np.full(n, np.inf)
        best_gap = np.full(n, -np.inf)  # the clearance goal's best gap so far, and iterations since
        since_best = np.zeros(n, dtype=np.int64)
        eye = np.eye(m)
        for it in range(c.max_iterations):
            act = np.flatnonzero(~done)
            if act.size == 0:
                break
            qa = q[act]
            Ju, e, perr, aerr = self._task(qa, pt[act], xt[act], None if Rt is None else Rt[act])
            met = (perr < c.position_tol_m) & (aerr < c.angle_tol_rad)
            # the secondary goals act for the first null_iterations (longer while a link is too
            # near the rock), then Newton polishes the task
            shaping = np.full(act.size, it < c.null_iterations and c.null_gain > 0)
            grad = self._null_gradient(qa, seed[act]) if shaping.any() else np.zeros_like(qa)
            if clearance is not None and c.null_gain > 0 and it < c.clearance_iterations:
                # a posture whose clearance has stopped improving is left to converge where it is
                # (a target under the duct has no clear posture; its gradient would cost the rest)
                live = np.flatnonzero(since_best[act] < _CLEAR_PATIENCE)
                if live.size:
                    gq, gap = clearance.gradient(qa[live])
                    k = act[live]
                    better = gap > best_gap[k] + 1e-3
                    since_best[k] = np.where(better, 0, since_best[k] + 1)
                    best_gap[k] = np.maximum(best_gap[k], gap)
                    shaping[live] |= gap < clearance.margin
                    grad[live] += c.weight_clearance * gq * self.scale
            grad = grad * shaping[:, None]
            fin = met & ~shaping
            err = np.linalg.norm(e, axis=1)
            if it > 0 and it % _STALL_WINDOW == 0:
                stalled = (err > 0.5 * window_err[act]) & ~met
                done[act[stalled]] = True
                window_err[act] = err
            elif it == 0:
                window_err[act] = err
            damping = np.where(shaping, c.damping, c.damping * 1e-3)
            lam2 = (damping ** 2 * np.minimum(1.0, err))[:, None, None] + 1e-14
            free = np.ones_like(qa, dtype=bool)
            for _ in range(2):  # second pass without the joints that would cross a limit
                Jf = Ju * free[:, None, :]
                Jt = np.swapaxes(Jf, 1, 2)
                Jpinv = Jt @ np.linalg.inv(Jf @ Jt + lam2 * eye)  # (N, n, m), damped
                du = np.einsum("nij,nj->ni", Jpinv, e)
                if shaping.any():
                    # null space of the task: (I − J⁺J)·(−k·∇h), only in the free joints
                    gf = grad * free
                    du -= c.null_gain * (gf - np.einsum("nij,nj->ni", Jpinv,
                                                        np.einsum("nij,nj->ni", Jf, gf)))
                if not use_limits:
                    break
                qn = qa + du * self.scale
                pushing = ((qn < ch.lower) & (du < 0)) | ((qn > ch.upper) & (du > 0))
                at_limit = pushing & ((qa <= ch.lower + 1e-12) | (qa >= ch.upper - 1e-12))
                if not at_limit.any():
                    break
                free &= ~at_limit
            scale = np.max(np.abs(du) / self.step_limit, axis=1)
            du = du / np.maximum(scale, 1.0)[:, None]
            qnew = qa + du * self.scale
            if use_limits:
                qnew = ch.clip(qnew)
            q[act] = np.where(fin[:, None], qa, qnew)
            iters[act] = it + 1
            done[act[fin]] = True
        _, _, perr, aerr = self._task(q, pt, xt, Rt)
        return self._result(q, pt, perr, aerr, iters)

    def solve_chain(self, positions: ArrayLike, directions: ArrayLike, start: ArrayLike
                    ) -> tuple[F64, int]:
        """5-D targets in order, each from the previous one's solution (the first from
        ``start``), stopping at the first that does not converge: (joints (N, n), how many leading
        rows converged). Each solution is moved by whole turns nearest the previous one. The
        compiled kernel does the whole run in one call; without it, one :meth:`solve` per target."""
        pt = np.atleast_2d(np.asarray(positions, dtype=float))
        xt = unit(np.atleast_2d(np.asarray(directions, dtype=float)))
        q0 = np.asarray(start, dtype=float)
        if pt.shape[1:] != (3,) or xt.shape != pt.shape or q0.shape != (self.chain.n,):
            raise ValueError(f"targets (N, 3), axes (N, 3) and a start ({self.chain.n},) must agree, "
                             f"got {pt.shape}, {xt.shape} and {q0.shape}")
        if not (np.isfinite(pt).all() and np.isfinite(xt).all() and np.isfinite(q0).all()):
            raise ValueError("targets, axes and start must be finite")
        if self.compiled:
            rj, (links, par, jt, c, ci) = self._kernel()
            q, m = rj.solve_chain(np.ascontiguousarray(pt), np.ascontiguousarray(xt),
                                  q0.copy(), self._joint_link, links, par, jt, c, ci)
            return q, int(m)
        out = np.full((len(pt), self.chain.n), np.nan)
        prev = q0
        for k in range(len(pt)):
            res = self.solve(pt[k:k + 1], xt[k:k + 1], prev[None])
            if not res.converged[0]:
                return out, k
            out[k] = prev = nearest_equivalent(self.chain, res.q[0], prev)
        return out, len(pt)

    def _kernel(self) -> tuple[Any, tuple[Any, ...]]:
        if self._jit is None:
            # imported on first use: numba takes ~0.5 s to import, which start-up should not pay
            from daemon.kinematics import redundant_jit

            self._jit = redundant_jit, redundant_jit.constants(self)
        return self._jit

    def _solve_compiled(self, pt: F64, xt: F64, seed: F64, clearance: Clearance | None) -> RedundantResult:
        """5-D targets through the compiled kernel (redundant_jit.py): the same iterations as the
        numpy loop of :meth:`solve`. With ``clearance`` the rock's nearest points to every link
        sample are looked up, and the kernel runs on with each sample's rock taken as the tangent
        plane at its nearest point, until a sample has moved more than ``_PLANE_MOVE`` × the margin
        from where it was looked up (a step can move a link's far end by decimetres); then the
        rock is looked up again for the targets that stopped."""
        rj, (links, par, jt, c, ci) = self._kernel()
        cfg, n = self.cfg, pt.shape[0]
        P, X = np.ascontiguousarray(pt), np.ascontiguousarray(xt)
        jl = self._joint_link
        if clearance is None or cfg.null_gain <= 0:
            Q0 = np.ascontiguousarray(seed, dtype=float)
            parts = _split(n)
            if len(parts) == 1:
                out = rj.solve_batch(P, X, Q0, jl, links, par, jt, c, ci)
            else:  # the kernel releases the GIL: a large batch is solved on several threads
                pieces = list(_pool().map(lambda ab: rj.solve_batch(P[ab[0]:ab[1]], X[ab[0]:ab[1]],
                                                                    Q0[ab[0]:ab[1]], jl, links, par, jt, c,
                                                                    ci),
                                          parts))
                out = tuple(np.concatenate([d[i] for d in pieces]) for i in range(4))
            q, perr, aerr, iters = out
            return self._result(q, pt, perr, aerr, iters)
        q = np.ascontiguousarray(seed, dtype=float).copy()
        seed_c = q.copy()
        done = np.zeros(n, dtype=bool)
        iters = np.zeros(n, dtype=np.int64)
        window = np.full(n, np.inf)
        best = np.full(n, -np.inf)
        since = np.zeros(n, dtype=np.int64)
        perr, aerr, fresh = np.empty(n), np.empty(n), np.zeros(n, dtype=bool)
        end = min(cfg.clearance_iterations, cfg.max_iterations)
        goal = np.array([clearance.margin, clearance.bound, cfg.weight_clearance, end, _CLEAR_PATIENCE,
                         _PLANE_MOVE * clearance.margin], dtype=float)
        seg = np.ascontiguousarray(clearance.seg, dtype=np.int64)
        frac = np.ascontiguousarray(clearance.frac, dtype=float)

        def advance(rows: NDArray[np.int64]) -> None:
            """The targets ``rows`` looked up and advanced until they stop (done, or a sample's
            plane is stale); the kernel reads the planes in the (S, A, 3) layout they come in."""
            ref, foot, nrm = (np.ascontiguousarray(a, dtype=float) for a in clearance.planes(q[rows]))
            rj.iterate(P, X, seed_c, q, done, iters, window, best, since, perr, aerr, fresh, end, rows,
                       0, foot, nrm, ref, goal, seg, frac, jl, links, par, jt, c, ci)

        for _ in range(end):  # each round advances every active target by at least one iteration
            act = np.flatnonzero(~done & (iters < end))
            if act.size == 0:
                break
            # the rock look-ups (the k-d tree's queries) and the kernel release the GIL: the
            # targets of a large round are looked up and advanced on several threads (each
            # writes only its own rows of the state)
            parts = _split(act.size, _PARALLEL_CLEAR_TARGETS)
            if len(parts) == 1:
                advance(act)
            else:
                list(_pool().map(advance, [act[lo:hi] for lo, hi in parts]))
        none3 = np.zeros((0, 0, 3))
        rj.iterate(P, X, seed_c, q, done, iters, window, best, since, perr, aerr, fresh,
                   cfg.max_iterations, np.flatnonzero(~done), 0, none3, none3, none3, np.zeros(0),
                   np.zeros(0, dtype=np.int64), np.zeros(0), jl, links, par, jt, c, ci)
        rj.finish(P, X, q, links, par, c, perr, aerr, fresh)
        return self._result(q, pt, perr, aerr, iters)

    def _result(self, q: F64, pt: F64, perr: F64, aerr: F64, iters: NDArray[np.int64]) -> RedundantResult:
        c = self.cfg
        converged = (perr < c.position_tol_m * 10) & (aerr < c.angle_tol_rad * 10)
        return RedundantResult(q, converged, perr, aerr, iters, pt, self)

    def conditioning(self, q: F64) -> F64:
        """Chain.conditioning with this solver's rotation scale."""
        return self.chain.conditioning(q, self.cfg.rotation_scale_m)

    def why(self, q: F64, target: F64, perr: float, aerr: float, cond: float) -> str:
        """Why posture q (n,) misses ``target`` (3,) by perr m and aerr rad, at conditioning cond."""
        ch = self.chain
        far = ch.beyond_reach(target)
        if far:
            return far
        tol = 1e-6 * ch.range
        pinned = [ch.names[j] for j in range(ch.n)
                  if q[j] <= ch.lower[j] + tol[j] or q[j] >= ch.upper[j] - tol[j]]
        miss = f"misses by {perr * 1000:.1f} mm, {np.degrees(aerr):.2f}°"
        if cond < self.cfg.min_condition:
            return f"singular: the boom is near a singular posture (conditioning {cond:.1e}); {miss}"
        if pinned:
            return f"joint limit: {', '.join(pinned)} held at a limit; {miss}"
        return f"out of reach: {miss}"

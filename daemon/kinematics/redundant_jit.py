"""Compiled kernel of the 5-D redundant IK (daemon/kinematics/redundant_ik.py), one target after
another.

:func:`solve_batch` is ``RedundantIK.solve`` for 5-D targets without a clearance goal (the
least-motion polish, the smoothing's put-back); :func:`solve_chain` is the path solver's
point-by-point refinement in one call (each target from the last solution); :func:`iterate` with
planes is the clearance goal; :func:`link_samples` the clearance goal's points along the links.
The solves follow the numpy solver iteration by iteration, the same maths: task Jacobian in
joint-range units, damped least squares with the damping reduced once the null-space goals stop,
null-space gradient of mid-range, seed, swing-near-zero, limit and wrist goals, joints that would
cross a limit taken out of the step, the step scaled to the per-iteration limit, the stall test
every 25 iterations
(tests/unit/test_redundant_jit.py checks both against each other). numpy pays its per-call cost on
~60 small array operations per iteration whatever the batch size (~0.1 ms per iteration for one
target); compiled, one iteration of one target is about a microsecond.

Importing this module imports numba (~0.5 s), so redundant_ik.py imports it on first use. The
first call in a process with an empty cache compiles (seconds); ``cache=True`` keeps the result in
__pycache__. Everything the kernel reads comes in as arguments (numba's cache freezes globals).
The D-H link step and the chain's tables are fixed_ik_jit's (one walk of the chain for both
kernels); numba's cache does not see changes to a function another module's kernel calls, so a
change to ``link_step`` needs this module's cache files deleted.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.chain import F64
from daemon.kinematics.fixed_ik_jit import link_step, link_tables

if TYPE_CHECKING:
    from daemon.kinematics.redundant_ik import RedundantIK

I64 = NDArray[np.int64]
B1 = NDArray[np.bool_]

# layout of the joint table ``jt`` (rows): lower, upper, range, mid, scale, mobility, step limit,
# 1 for a revolute joint
J_LO, J_HI, J_RANGE, J_MID, J_SCALE, J_MOB, J_STEP, J_REV = range(8)
# layout of the scalar settings ``c``
(C_DAMP, C_PTOL, C_ATOL, C_ROT, C_GAIN, C_W_MID, C_W_SEED, C_W_SWING, C_W_LIM, C_MARGIN,
 C_W_WRIST, C_BAND, C_SINGULAR) = range(13)
# integer settings ``ci``: max iterations, null iterations, swing joint, wrist joint (−1: none)
I_MAX_IT, I_NULL_IT, I_SWING, I_WRIST = range(4)
_STALL_WINDOW = 25


def constants(ik: RedundantIK) -> tuple[I64, F64, F64, F64, I64]:
    """A solver's constants as :func:`solve_batch` takes them after the targets: links, par, jt,
    c, ci (see the layouts above)."""
    ch, cfg = ik.chain, ik.cfg
    links, par = link_tables(ch)
    jt = np.stack([ch.lower, ch.upper, ch.range, ch.mid, ik.scale, ik.mobility, ik.step_limit,
                   ch.revolute.astype(float)])
    wj, singular = ik.wrist if ik.wrist is not None and cfg.weight_wrist > 0 else (-1, 0.0)
    c = np.array([cfg.damping, cfg.position_tol_m, cfg.angle_tol_rad, cfg.rotation_scale_m,
                  cfg.null_gain, cfg.weight_mid_range, cfg.weight_seed, cfg.weight_swing_zero,
                  cfg.weight_limits, max(cfg.limit_margin, 1e-9), cfg.weight_wrist,
                  math.radians(cfg.wrist_clearance_deg), singular])
    ci = np.array([cfg.max_iterations, cfg.null_iterations, ik.swing, wj], dtype=np.int64)
    return links, par, jt, c, ci


@numba.njit(cache=True)
def _pose_error(q: F64, pt: F64, xt: F64, links: I64, par: F64, rot: float, e: F64, Z: F64,
                Og: F64, R: F64, t: F64, Ol: F64) -> tuple[float, float]:
    """The walk along the chain and the task error into e (5,); returns the position and angle
    errors. Z, Og (n, 3): joint axes and origins; Ol (L+1, 3): the origin of every D-H frame
    (base first, the tip last); R (3, 3) columns, t (3,): the nozzle frame (what
    :func:`_jacobian` needs after it)."""
    R[:, :] = 0.0
    R[0, 0] = R[1, 1] = R[2, 2] = 1.0
    t[:] = 0.0
    for i in range(links.shape[0]):
        joint = links[i, 1]
        for m in range(3):
            Ol[i, m] = t[m]
        if joint >= 0:
            for m in range(3):
                Z[joint, m] = R[2, m]
                Og[joint, m] = t[m]
        link_step(R, t, links[i, 0], q[joint] if joint >= 0 else 0.0, par, i)
    for m in range(3):
        Ol[links.shape[0], m] = t[m]
    e[0], e[1], e[2] = pt[0] - t[0], pt[1] - t[1], pt[2] - t[2]
    x0, x1, x2 = R[0, 0], R[0, 1], R[0, 2]
    cx0, cx1, cx2 = x1 * xt[2] - x2 * xt[1], x2 * xt[0] - x0 * xt[2], x0 * xt[1] - x1 * xt[0]
    dot = x0 * xt[0] + x1 * xt[1] + x2 * xt[2]
    ang = math.atan2(math.sqrt(cx0 * cx0 + cx1 * cx1 + cx2 * cx2), dot)
    g0, g1, g2 = xt[0] - dot * x0, xt[1] - dot * x1, xt[2] - dot * x2
    gn = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    if gn > 0:
        g0, g1, g2 = g0 / gn * ang, g1 / gn * ang, g2 / gn * ang
    else:
        g0, g1, g2 = g0 * ang, g1 * ang, g2 * ang
    e[3] = rot * (g0 * R[1, 0] + g1 * R[1, 1] + g2 * R[1, 2])
    e[4] = rot * (g0 * R[2, 0] + g1 * R[2, 1] + g2 * R[2, 2])
    return math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2), ang


@numba.njit(cache=True)
def _jacobian(jt: F64, rot: float, Z: F64, Og: F64, R: F64, t: F64, Ju: F64) -> None:
    """Task Jacobian in range units into Ju (5, n) at the posture :func:`_pose_error` walked
    (a target found met needs no Jacobian: its last iteration only looks)."""
    for j in range(Ju.shape[1]):
        z0, z1, z2 = Z[j, 0], Z[j, 1], Z[j, 2]
        if jt[J_REV, j] > 0:
            r0, r1, r2 = t[0] - Og[j, 0], t[1] - Og[j, 1], t[2] - Og[j, 2]
            v0, v1, v2 = z1 * r2 - z2 * r1, z2 * r0 - z0 * r2, z0 * r1 - z1 * r0
            w0, w1, w2 = z0, z1, z2
        else:
            v0, v1, v2 = z0, z1, z2
            w0, w1, w2 = 0.0, 0.0, 0.0
        s = jt[J_SCALE, j]
        Ju[0, j] = v0 * s
        Ju[1, j] = v1 * s
        Ju[2, j] = v2 * s
        Ju[3, j] = rot * (R[2, 0] * w0 + R[2, 1] * w1 + R[2, 2] * w2) * s
        Ju[4, j] = -rot * (R[1, 0] * w0 + R[1, 1] * w1 + R[1, 2] * w2) * s


@numba.njit(cache=True)
def _null_gradient(q: F64, seed: F64, jt: F64, c: F64, ci: I64, g: F64) -> None:
    """Gradient of the secondary cost with respect to u into g (n,), as RedundantIK._null_gradient."""
    n = q.shape[0]
    m = c[C_MARGIN]
    for j in range(n):
        rng = jt[J_RANGE, j]
        u = (q[j] - jt[J_MID, j]) / rng
        gj = c[C_W_MID] * 2.0 * u + c[C_W_SEED] * 2.0 * (q[j] - seed[j]) / rng
        if j == ci[I_SWING]:
            gj += c[C_W_SWING] * 2.0 * q[j] / rng
        lo = (q[j] - jt[J_LO, j]) / rng
        hi = (jt[J_HI, j] - q[j]) / rng
        gj -= c[C_W_LIM] * 2.0 * max(m - lo, 0.0) / m
        gj += c[C_W_LIM] * 2.0 * max(m - hi, 0.0) / m
        if j == ci[I_WRIST]:
            x = 2.0 * (q[j] - c[C_SINGULAR])
            off = (x - 2.0 * math.pi * np.round(x / (2.0 * math.pi))) / 2.0
            band = c[C_BAND]
            sgn = 1.0 if off > 0 else (-1.0 if off < 0 else 0.0)
            gj -= c[C_W_WRIST] * 2.0 * sgn * max(band - abs(off), 0.0) / band * rng
        g[j] = gj * jt[J_MOB, j]


@numba.njit(cache=True)
def _cholesky(A: F64, L: F64) -> None:
    """The Cholesky factor L (5, 5) of a symmetric positive definite A, of which only the lower
    triangle is read."""
    k = A.shape[0]
    for i in range(k):
        for j in range(i + 1):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = math.sqrt(max(s, 1e-300)) if i == j else s / L[j, j]


@numba.njit(cache=True)
def _cholesky_solve(L: F64, b: F64, y: F64) -> None:
    """y = A⁻¹·b from the Cholesky factor L of A (the task step and the null-space projection
    solve with the same A: it is factored once)."""
    k = L.shape[0]
    for i in range(k):
        s = b[i]
        for p in range(i):
            s -= L[i, p] * y[p]
        y[i] = s / L[i, i]
    for i in range(k - 1, -1, -1):
        s = y[i]
        for p in range(i + 1, k):
            s -= L[p, i] * y[p]
        y[i] = s / L[i, i]


@numba.njit(cache=True)
def _clear_gradient(Z: F64, Og: F64, Ol: F64, jl: I64, jt: F64, seg: I64, frac: F64, foot: F64,
                    nrm: F64, ref: F64, col: int, margin: float, bound: float, g: F64
                    ) -> tuple[float, float]:
    """The clearance goal's gradient in joint units into g (n,), as Clearance.gradient for one
    posture, each link sample's rock taken as the tangent plane at its nearest rock point found
    earlier (foot[:, col], nrm[:, col] of (S, A, 3); a zero normal: no rock within the bound, the sample is clear) for
    the sample then at ref[:, col]. Returns the smallest clearance of any sample and the farthest
    any sample has moved from its ref."""
    n = g.shape[0]
    for j in range(n):
        g[j] = 0.0
    gap = np.inf
    moved = 0.0
    for s_ in range(seg.shape[0]):
        k, f = seg[s_], frac[s_]
        x0 = Ol[k, 0] + f * (Ol[k + 1, 0] - Ol[k, 0])
        x1 = Ol[k, 1] + f * (Ol[k + 1, 1] - Ol[k, 1])
        x2 = Ol[k, 2] + f * (Ol[k + 1, 2] - Ol[k, 2])
        moved = max(moved, (x0 - ref[s_, col, 0]) ** 2 + (x1 - ref[s_, col, 1]) ** 2 + (x2 - ref[s_, col, 2]) ** 2)
        n0, n1, n2 = nrm[s_, col, 0], nrm[s_, col, 1], nrm[s_, col, 2]
        if n0 == 0.0 and n1 == 0.0 and n2 == 0.0:
            val = bound
        else:
            val = (x0 - foot[s_, col, 0]) * n0 + (x1 - foot[s_, col, 1]) * n1 + (x2 - foot[s_, col, 2]) * n2
        gap = min(gap, val)
        push = margin - val
        if push <= 0.0:
            continue
        coef = -2.0 * push
        for j in range(n):
            li = jl[j]
            if li > k:
                continue  # a joint after the sample's segment does not move it
            z0, z1, z2 = Z[j, 0], Z[j, 1], Z[j, 2]
            # a joint before the segment moves the sample rigidly; the segment's own joint moves
            # only its far end, so the sample by its fraction along it
            w = 1.0 if li < k else f
            if jt[J_REV, j] > 0:
                e0, e1, e2 = (x0, x1, x2) if li < k else (Ol[k + 1, 0], Ol[k + 1, 1], Ol[k + 1, 2])
                r0, r1, r2 = e0 - Og[j, 0], e1 - Og[j, 1], e2 - Og[j, 2]
                v0, v1, v2 = z1 * r2 - z2 * r1, z2 * r0 - z0 * r2, z0 * r1 - z1 * r0
            else:
                v0, v1, v2 = z0, z1, z2
            g[j] += coef * w * (n0 * v0 + n1 * v1 + n2 * v2)
    return gap, math.sqrt(moved)


@numba.njit(cache=True, nogil=True)
def iterate(P: F64, X: F64, seed: F64, q: F64, done: B1, iters: I64, window_err: F64,
            best_gap: F64, since_best: I64, perr_o: F64, aerr_o: F64, fresh: B1, it1: int,
            rows: I64, col0: int, foot: F64, nrm: F64, ref: F64, clear: F64, seg: I64, frac: F64,
            jl: I64, links: I64, par: F64, jt: F64, c: F64, ci: I64) -> None:
    """RedundantIK.solve's iterations for the targets ``rows`` not done, each from its own
    ``iters`` up to it1 − 1, in place on the state (q (N, n), done, iters, window_err, the
    clearance goal's best_gap and since_best (N,); perr_o, aerr_o (N,) the errors last measured,
    ``fresh`` where they are those of q as it is, for :func:`finish`); seed (N, n) clipped. With
    ``clear`` = (margin, bound, weight, last iteration, patience, move) and the samples' planes
    foot, nrm (S, A, 3) found for the samples at ref (S, A, 3), those of rows[i] in column
    col0 + i (as Clearance.planes gives them for a slice of the rows, not copied into a
    per-target layout), the clearance goal takes part as in the numpy solver, and a target stops
    early (after at least one iteration) once a sample has moved more than ``move`` from where
    its plane was found, for the caller to look the rock up again; an empty ``clear`` leaves the
    goal out. Runs without the GIL: disjoint rows may advance on several threads."""
    n = q.shape[1]
    Ju, Jf = np.empty((5, n)), np.empty((5, n))
    e, y, b = np.empty(5), np.empty(5), np.empty(5)
    A, L = np.empty((5, 5)), np.zeros((5, 5))
    Z, Og = np.empty((n, 3)), np.empty((n, 3))
    Ol = np.empty((links.shape[0] + 1, 3))
    R, t = np.empty((3, 3)), np.empty(3)
    grad, gc, gf, du, qn = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    free = np.empty(n, dtype=np.bool_)
    rot = c[C_ROT]
    use_clear = clear.shape[0] > 0
    for i in range(rows.shape[0]):
        k = rows[i]
        qk, sk = q[k], seed[k]
        start = iters[k]
        for it in range(start, it1):
            if done[k]:
                break
            perr, aerr = _pose_error(qk, P[k], X[k], links, par, rot, e, Z, Og, R, t, Ol)
            perr_o[k], aerr_o[k], fresh[k] = perr, aerr, True
            met = perr < c[C_PTOL] and aerr < c[C_ATOL]
            shaping = it < ci[I_NULL_IT] and c[C_GAIN] > 0
            if shaping:
                _null_gradient(qk, sk, jt, c, ci, grad)
            else:
                grad[:] = 0.0
            if use_clear and c[C_GAIN] > 0 and it < clear[3] and since_best[k] < clear[4]:
                gap, moved = _clear_gradient(Z, Og, Ol, jl, jt, seg, frac, foot, nrm, ref, col0 + i,
                                             clear[0], clear[1], gc)
                if moved > clear[5] and it > start:
                    break  # the planes are stale here: the caller looks the rock up again
                since_best[k] = 0 if gap > best_gap[k] + 1e-3 else since_best[k] + 1
                best_gap[k] = max(best_gap[k], gap)
                shaping = shaping or gap < clear[0]
                for j in range(n):
                    grad[j] += clear[2] * gc[j] * jt[J_SCALE, j]
            if met and not shaping:  # met: the posture stays as it is
                iters[k] = it + 1
                done[k] = True
                break
            _jacobian(jt, rot, Z, Og, R, t, Ju)
            err = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2 + e[4] ** 2)
            stalled = False
            if it > 0 and it % _STALL_WINDOW == 0:
                stalled = err > 0.5 * window_err[k] and not met
                window_err[k] = err
            elif it == 0:
                window_err[k] = err
            damping = c[C_DAMP] if shaping else c[C_DAMP] * 1e-3
            lam2 = damping * damping * min(1.0, err) + 1e-14
            for j in range(n):
                free[j] = True
            for _ in range(2):  # second pass without the joints that would cross a limit
                for r in range(5):
                    for j in range(n):
                        Jf[r, j] = Ju[r, j] if free[j] else 0.0
                for r in range(5):
                    for s in range(r + 1):  # the lower triangle: all the factorisation reads
                        acc = 0.0
                        for j in range(n):
                            acc += Jf[r, j] * Jf[s, j]
                        A[r, s] = acc + (lam2 if r == s else 0.0)
                _cholesky(A, L)
                _cholesky_solve(L, e, y)
                for j in range(n):
                    acc = 0.0
                    for r in range(5):
                        acc += Jf[r, j] * y[r]
                    du[j] = acc
                if shaping:
                    # null space of the task: (I − J⁺J)·(−k·∇h), only in the free joints
                    for j in range(n):
                        gf[j] = grad[j] if free[j] else 0.0
                    for r in range(5):
                        acc = 0.0
                        for j in range(n):
                            acc += Jf[r, j] * gf[j]
                        b[r] = acc
                    _cholesky_solve(L, b, y)
                    for j in range(n):
                        acc = 0.0
                        for r in range(5):
                            acc += Jf[r, j] * y[r]
                        du[j] -= c[C_GAIN] * (gf[j] - acc)
                any_limit = False
                for j in range(n):
                    qn[j] = qk[j] + du[j] * jt[J_SCALE, j]
                    pushing = (qn[j] < jt[J_LO, j] and du[j] < 0) or (qn[j] > jt[J_HI, j] and du[j] > 0)
                    at = qk[j] <= jt[J_LO, j] + 1e-12 or qk[j] >= jt[J_HI, j] - 1e-12
                    if pushing and at:
                        free[j] = False
                        any_limit = True
                if not any_limit:
                    break
            scale = 0.0
            for j in range(n):
                scale = max(scale, abs(du[j]) / jt[J_STEP, j])
            scale = max(scale, 1.0)
            for j in range(n):
                qk[j] = min(max(qk[j] + du[j] / scale * jt[J_SCALE, j], jt[J_LO, j]), jt[J_HI, j])
            fresh[k] = False
            iters[k] = it + 1
            if stalled:
                done[k] = True


@numba.njit(cache=True)
def finish(P: F64, X: F64, q: F64, links: I64, par: F64, c: F64, perr: F64, aerr: F64,
           fresh: B1) -> None:
    """Position and angle errors (N,) of the postures q (N, n) into perr, aerr, measured where
    not ``fresh`` (a target that stopped met was measured at its last iteration). (The
    conditioning is left to Chain.conditioning, where it is asked for: an eigen-decomposition
    per target cost more than the iterations of a least-motion batch.)"""
    N, n = q.shape
    e = np.empty(5)
    Z, Og = np.empty((n, 3)), np.empty((n, 3))
    Ol = np.empty((links.shape[0] + 1, 3))
    R, t = np.empty((3, 3)), np.empty(3)
    for k in range(N):
        if not fresh[k]:
            perr[k], aerr[k] = _pose_error(q[k], P[k], X[k], links, par, c[C_ROT], e, Z, Og, R, t, Ol)


@numba.njit(cache=True, nogil=True)
def solve_batch(P: F64, X: F64, seeds: F64, jl: I64, links: I64, par: F64, jt: F64, c: F64,
                ci: I64) -> tuple[F64, F64, F64, I64]:
    """The whole solve without the clearance goal in one call (a call into the kernel costs
    ~10 µs, the point-by-point path solver makes hundreds): seeds (N, n) clipped to the limits
    here; returns q, position and angle errors and iterations. It runs without
    the GIL, so that a large batch can be split over threads."""
    N, n = seeds.shape
    q = np.empty((N, n))
    for k in range(N):
        for j in range(n):
            q[k, j] = min(max(seeds[k, j], jt[J_LO, j]), jt[J_HI, j])
    seed = q.copy()
    done = np.zeros(N, dtype=np.bool_)
    iters = np.zeros(N, dtype=np.int64)
    window = np.full(N, np.inf)
    best = np.full(N, -np.inf)
    since = np.zeros(N, dtype=np.int64)
    perr, aerr, fresh = np.empty(N), np.empty(N), np.zeros(N, dtype=np.bool_)
    none3 = np.zeros((0, 0, 3))
    iterate(P, X, seed, q, done, iters, window, best, since, perr, aerr, fresh, ci[I_MAX_IT],
            np.arange(N), 0, none3, none3, none3, np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0),
            jl, links, par, jt, c, ci)
    finish(P, X, q, links, par, c, perr, aerr, fresh)
    return q, perr, aerr, iters


@numba.njit(cache=True, nogil=True)
def solve_chain(P: F64, X: F64, start: F64, jl: I64, links: I64, par: F64, jt: F64, c: F64,
                ci: I64) -> tuple[F64, int]:
    """Targets in order, each solved from the previous one's solution (the first from
    ``start``), as the path solver's point-by-point refinement does with one kernel call per
    point: stops at the first target that does not converge (for the caller's fresh seeds).
    Each solution is turned by whole turns nearest the previous one where its limits allow
    (selection.nearest_equivalent). Returns the joints (N, n) and how many leading targets
    converged (their rows are valid)."""
    N, n = P.shape[0], start.shape[0]
    out = np.empty((N, n))
    one_q, one_seed = np.empty((1, n)), np.empty((1, n))
    done, iters = np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.int64)
    window, best, since = np.full(1, np.inf), np.full(1, -np.inf), np.zeros(1, dtype=np.int64)
    perr, aerr, fresh = np.empty(1), np.empty(1), np.zeros(1, dtype=np.bool_)
    none3, row = np.zeros((0, 0, 3)), np.zeros(1, dtype=np.int64)
    prev = start.copy()
    for k in range(N):
        for j in range(n):
            one_q[0, j] = min(max(prev[j], jt[J_LO, j]), jt[J_HI, j])
            one_seed[0, j] = one_q[0, j]
        done[0], iters[0], window[0], best[0], since[0], fresh[0] = False, 0, np.inf, -np.inf, 0, False
        iterate(P[k:k + 1], X[k:k + 1], one_seed, one_q, done, iters, window, best, since, perr,
                aerr, fresh, ci[I_MAX_IT], row, 0, none3, none3, none3, np.zeros(0),
                np.zeros(0, dtype=np.int64), np.zeros(0), jl, links, par, jt, c, ci)
        finish(P[k:k + 1], X[k:k + 1], one_q, links, par, c, perr, aerr, fresh)
        if not (perr[0] < c[C_PTOL] * 10 and aerr[0] < c[C_ATOL] * 10):
            return out, k
        for j in range(n):
            v = one_q[0, j]
            if jt[J_REV, j] > 0:  # selection.nearest_equivalent: the 2π turn nearest the last one
                w = v + 2.0 * math.pi * np.round((prev[j] - v) / (2.0 * math.pi))
                if jt[J_LO, j] <= w <= jt[J_HI, j]:
                    v = w
            out[k, j] = v
            prev[j] = v
    return out, N


@numba.njit(cache=True, nogil=True)
def link_samples(q: F64, links: I64, par: F64, seg: I64, frac: F64) -> F64:
    """Points along the links of postures q (N, n), (S, N, 3): sample s on the segment from
    D-H frame origin seg[s] to seg[s] + 1 at fraction frac[s] (Clearance's samples, without
    building every 4×4 frame as Chain.frames does)."""
    N, L, S = q.shape[0], links.shape[0], seg.shape[0]
    out = np.empty((S, N, 3))
    R, t = np.empty((3, 3)), np.empty(3)
    Ol = np.empty((L + 1, 3))
    for k in range(N):
        R[:, :] = 0.0
        R[0, 0] = R[1, 1] = R[2, 2] = 1.0
        t[:] = 0.0
        for i in range(L):
            for m in range(3):
                Ol[i, m] = t[m]
            joint = links[i, 1]
            link_step(R, t, links[i, 0], q[k, joint] if joint >= 0 else 0.0, par, i)
        for m in range(3):
            Ol[L, m] = t[m]
        for s_ in range(S):
            a, f = seg[s_], frac[s_]
            for m in range(3):
                out[s_, k, m] = Ol[a, m] + f * (Ol[a + 1, m] - Ol[a, m])
    return out

"""Compiled kernel of the 5-D redundant IK (daemon/kinematics/redundant_ik.py), one target after
another.

:func:`solve_batch` is ``RedundantIK.solve`` for 5-D targets without a clearance goal (the
least-motion polish, the path solver's point-by-point refinement, the smoothing's put-back),
iteration by iteration the same maths: task Jacobian in joint-range units, damped least squares
with the damping reduced once the null-space goals stop, null-space gradient of mid-range, seed,
swing-near-zero, limit and wrist goals, joints that would cross a limit taken out of the step, the
step scaled to the per-iteration limit, the stall test every 25 iterations
(tests/unit/test_redundant_jit.py checks both against each other). numpy pays its per-call cost on
~60 small array operations per iteration whatever the batch size (~0.1 ms per iteration for one
target); compiled, one iteration of one target is about a microsecond.

Importing this module imports numba (~0.5 s), so redundant_ik.py imports it on first use. The
first call in a process with an empty cache compiles (seconds); ``cache=True`` keeps the result in
__pycache__. Everything the kernel reads comes in as arguments (numba's cache freezes globals).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.chain import F64, PRISMATIC, REVOLUTE

if TYPE_CHECKING:
    from daemon.kinematics.redundant_ik import RedundantIK

I64 = NDArray[np.int64]
B1 = NDArray[np.bool_]

K_REVOLUTE, K_PRISMATIC, K_FIXED = range(3)
L_CT, L_ST, L_D, L_A, L_CA, L_SA, L_OFF = range(7)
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
    kinds = {REVOLUTE: K_REVOLUTE, PRISMATIC: K_PRISMATIC}
    links = np.array([[kinds.get(lk.kind, K_FIXED), lk.joint] for lk in ch.links], dtype=np.int64)
    par = np.array([[math.cos(lk.theta), math.sin(lk.theta), lk.d, lk.a, math.cos(lk.alpha),
                     math.sin(lk.alpha), lk.offset] for lk in ch.links])
    # D-H zeros stay zeros, as in Chain (cos 90° is 6e-17 otherwise)
    par[:, [L_CT, L_ST, L_CA, L_SA]] = np.round(par[:, [L_CT, L_ST, L_CA, L_SA]], 15)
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
def _task(q: F64, pt: F64, xt: F64, links: I64, par: F64, jt: F64, rot: float, Ju: F64, e: F64,
          Z: F64, Og: F64, R: F64, t: F64) -> tuple[float, float]:
    """Task Jacobian in range units into Ju (5, n) and the error into e (5,); returns the
    position and angle errors. Z, Og (n, 3): joint axes and origins; R (3, 3) columns, t (3,)."""
    n = q.shape[0]
    R[:, :] = 0.0
    R[0, 0] = R[1, 1] = R[2, 2] = 1.0
    t[:] = 0.0
    for i in range(links.shape[0]):
        kind, joint = links[i, 0], links[i, 1]
        if joint >= 0:
            for m in range(3):
                Z[joint, m] = R[2, m]
                Og[joint, m] = t[m]
        if kind == K_REVOLUTE:
            th = q[joint] + par[i, L_OFF]
            ct, st = math.cos(th), math.sin(th)
            d = par[i, L_D]
        else:
            ct, st = par[i, L_CT], par[i, L_ST]
            d = q[joint] + par[i, L_OFF] if kind == K_PRISMATIC else par[i, L_D]
        a, ca, sa = par[i, L_A], par[i, L_CA], par[i, L_SA]
        for m in range(3):
            c0 = R[0, m] * ct + R[1, m] * st
            c1 = R[1, m] * ct - R[0, m] * st
            c2 = R[2, m]
            t[m] += c2 * d + c0 * a
            R[0, m] = c0
            R[1, m] = c1 * ca + c2 * sa
            R[2, m] = c2 * ca - c1 * sa
    for j in range(n):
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
def _cholesky_solve(A: F64, b: F64, L: F64, y: F64) -> None:
    """y = A⁻¹·b for a symmetric positive definite A (5, 5); L is scratch."""
    k = A.shape[0]
    for i in range(k):
        for j in range(i + 1):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = math.sqrt(max(s, 1e-300)) if i == j else s / L[j, j]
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
def solve_batch(P: F64, X: F64, seeds: F64, links: I64, par: F64, jt: F64, c: F64, ci: I64
                ) -> tuple[F64, F64, F64, I64, F64]:
    """Targets (N, 3) tip positions and unit spray axes from seeds (N, n): q (N, n), position
    and angle errors (N,) of the result, iterations (N,), conditioning (N,) of the result."""
    N, n = seeds.shape
    out = np.empty((N, n))
    perr_out = np.empty(N)
    aerr_out = np.empty(N)
    iters = np.zeros(N, dtype=np.int64)
    cond = np.empty(N)
    Ju, Jf = np.empty((5, n)), np.empty((5, n))
    e, y, b = np.empty(5), np.empty(5), np.empty(5)
    A, L = np.empty((5, 5)), np.zeros((5, 5))
    Z, Og = np.empty((n, 3)), np.empty((n, 3))
    R, t = np.empty((3, 3)), np.empty(3)
    grad, gf, du, qn, qnew = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    free = np.empty(n, dtype=np.bool_)
    seed, q = np.empty(n), np.empty(n)
    rot = c[C_ROT]
    for k in range(N):
        for j in range(n):
            seed[j] = min(max(seeds[k, j], jt[J_LO, j]), jt[J_HI, j])
            q[j] = seed[j]
        window_err = np.inf
        for it in range(ci[I_MAX_IT]):
            perr, aerr = _task(q, P[k], X[k], links, par, jt, rot, Ju, e, Z, Og, R, t)
            met = perr < c[C_PTOL] and aerr < c[C_ATOL]
            shaping = it < ci[I_NULL_IT] and c[C_GAIN] > 0
            if shaping:
                _null_gradient(q, seed, jt, c, ci, grad)
            fin = met and not shaping
            err = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2 + e[4] ** 2)
            stalled = False
            if it > 0 and it % _STALL_WINDOW == 0:
                stalled = err > 0.5 * window_err and not met
                window_err = err
            elif it == 0:
                window_err = err
            damping = c[C_DAMP] if shaping else c[C_DAMP] * 1e-3
            lam2 = damping * damping * min(1.0, err) + 1e-14
            for j in range(n):
                free[j] = True
            for _ in range(2):  # second pass without the joints that would cross a limit
                for r in range(5):
                    for j in range(n):
                        Jf[r, j] = Ju[r, j] if free[j] else 0.0
                for r in range(5):
                    for s in range(5):
                        acc = 0.0
                        for j in range(n):
                            acc += Jf[r, j] * Jf[s, j]
                        A[r, s] = acc + (lam2 if r == s else 0.0)
                _cholesky_solve(A, e, L, y)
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
                    _cholesky_solve(A, b, L, y)
                    for j in range(n):
                        acc = 0.0
                        for r in range(5):
                            acc += Jf[r, j] * y[r]
                        du[j] -= c[C_GAIN] * (gf[j] - acc)
                any_limit = False
                for j in range(n):
                    qn[j] = q[j] + du[j] * jt[J_SCALE, j]
                    pushing = (qn[j] < jt[J_LO, j] and du[j] < 0) or (qn[j] > jt[J_HI, j] and du[j] > 0)
                    at = q[j] <= jt[J_LO, j] + 1e-12 or q[j] >= jt[J_HI, j] - 1e-12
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
                qnew[j] = min(max(q[j] + du[j] / scale * jt[J_SCALE, j], jt[J_LO, j]), jt[J_HI, j])
            if not fin:
                for j in range(n):
                    q[j] = qnew[j]
            iters[k] = it + 1
            if fin or stalled:
                break
        perr, aerr = _task(q, P[k], X[k], links, par, jt, rot, Ju, e, Z, Og, R, t)
        for j in range(n):
            out[k, j] = q[j]
        perr_out[k] = perr
        aerr_out[k] = aerr
        # conditioning as Chain.conditioning: σmin/σmax of the task Jacobian times the ranges,
        # from the eigenvalues of its 5×5 Gram matrix
        for r in range(5):
            for s in range(5):
                acc = 0.0
                for j in range(n):
                    acc += Ju[r, j] * Ju[s, j] / (jt[J_MOB, j] * jt[J_MOB, j])
                A[r, s] = acc
        lam = np.linalg.eigvalsh(A)
        cond[k] = math.sqrt(max(lam[0], 0.0) / max(lam[4], 1e-300))
    return out, perr_out, aerr_out, iters, cond

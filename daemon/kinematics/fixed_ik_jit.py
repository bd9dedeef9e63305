"""Compiled single-pose kernel of the fixed-joint closed form (daemon/kinematics/fixed_ik.py).

:func:`solve_pose` is ``FixedJointIK._solve`` followed by ``FixedJointIK._check`` for one pose,
branch by branch. For one pose the batched numpy path pays numpy's per-call cost on each of its
~150 small array operations (~0.6 ms, ~0.9 ms with the FK check) and plain CPython ~70 ns per float
operation (the former pure-Python path: ~0.1 ms without the check); compiled, the work takes a few
µs and the call into it about as much again, which is why there is one entry point and the
constants come packed in a few arrays (tests/benchmarks/bench_kinematics.py measures all of this).

Importing this module imports numba (~0.5 s), so fixed_ik.py imports it on the first single-pose
solve, not at start-up. The first call in a process with no cache compiles (6-7 s measured on the
loaded 2-core development machine); ``cache=True`` keeps the result in __pycache__, and later
processes load it in ~0.1 s. numba's cache is keyed on this file alone and freezes the globals it
reads, so everything the kernel reads from elsewhere (the chain, tolerances, link kinds) comes in
as arguments.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.chain import F64, PRISMATIC, REVOLUTE, Chain
from daemon.kinematics.fixed_ik import LIMIT_TOL

if TYPE_CHECKING:
    from daemon.kinematics.fixed_ik import FixedJointIK

I64 = NDArray[np.int64]
B1 = NDArray[np.bool_]

# layout of the constants vector ``c``: scalars, then v, w, t0, s, R_GM (row-major), frozen values
A11, D11, D1, HS, S1, SA10, CA10, SA11, CA11, OFF1, OFF2, OFF5, OFF10, OFF11, BETA = range(15)
V, W, T0, SV, G, FROZEN = 15, 18, 21, 23, 25, 34  # v (3), w (3), t0 (2), s (2), R_GM (9), frozen (k)
# layout of a row of the link table ``par``, and the link kinds of ``links``
L_CT, L_ST, L_D, L_A, L_CA, L_SA, L_OFF = range(7)
K_REVOLUTE, K_PRISMATIC, K_FIXED = range(3)
N_BRANCHES = 8  # 2 slew × 2 ψ × 2 telescope roots, numbered i1·4 + i2·2 + i3 as in fixed_ik.py

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI


def link_tables(chain: Chain) -> tuple[I64, F64]:
    """The chain for the kernels: links (L, 2) kind (K_*) and joint (−1 for fixed links) of each
    link; par (L, 7) cos θ, sin θ of the constant θ, d, a, cos α, sin α, offset (D-H zeros exact,
    as in Chain: cos 90° would be 6e-17)."""
    kinds = {REVOLUTE: K_REVOLUTE, PRISMATIC: K_PRISMATIC}
    links = np.array([(kinds.get(lk.kind, K_FIXED), lk.joint) for lk in chain.links], dtype=np.int64)
    par = np.array([(math.cos(lk.theta), math.sin(lk.theta), lk.d, lk.a, math.cos(lk.alpha),
                     math.sin(lk.alpha), lk.offset) for lk in chain.links], dtype=np.float64)
    par[:, [L_CT, L_ST, L_CA, L_SA]] = np.round(par[:, [L_CT, L_ST, L_CA, L_SA]], 15)
    return links, par


@numba.njit(cache=True, inline="always")  # inlined: a call per link costs more than the link
def link_step(R: F64, t: F64, kind: int, q: float, par: F64, i: int) -> None:
    """D-H link i applied in place to a frame kept as columns (R[j] = column j) and origin t, as
    Chain._walk does it; q: the link's joint value (unused for a fixed link), par: the table of
    :func:`link_tables`."""
    if kind == K_REVOLUTE:
        th = q + par[i, L_OFF]
        ct, st = math.cos(th), math.sin(th)
        d = par[i, L_D]
    else:
        ct, st = par[i, L_CT], par[i, L_ST]
        d = q + par[i, L_OFF] if kind == K_PRISMATIC else par[i, L_D]
    a, ca, sa = par[i, L_A], par[i, L_CA], par[i, L_SA]
    for m in range(3):
        c0 = R[0, m] * ct + R[1, m] * st
        c1 = R[1, m] * ct - R[0, m] * st
        c2 = R[2, m]
        t[m] += c2 * d + c0 * a
        R[0, m] = c0
        R[1, m] = c1 * ca + c2 * sa
        R[2, m] = c2 * ca - c1 * sa


def constants(ik: FixedJointIK) -> tuple[F64, I64, I64, F64, F64, F64]:
    """A solver's constants as :func:`solve_pose` takes them after T: c, idx, links, par, lim, tol.

    idx: the 6 free joints' indices in q (slew, lift, tele, pitch, roll, tilt), then the frozen
    ones'; links (L, 2): kind (K_*) and joint (−1 for fixed links) of each link; par (L, 7):
    cos θ, sin θ of the constant θ, d, a, cos α, sin α, offset; lim (2, n): lower and upper joint
    limits; tol: FK position (m) and angle (rad) tolerances and the joint-limit tolerance."""
    scalars = (ik.a11, ik.d11, ik.d1, ik.h * ik.s1, ik.s1, ik.sa10, ik.ca10, ik.z10_in_11[1],
               ik.z10_in_11[2], ik.off1, ik.off2, ik.off5, ik.off10, ik.off11, ik.beta)
    c = np.concatenate([scalars, ik.v, ik.w, ik.t0[:2], ik.s[:2], ik.R_GM.ravel(), ik.frozen_val])
    idx = np.array(ik.free + ik.frozen_idx, dtype=np.int64)
    ch = ik.chain
    links, par = link_tables(ch)
    lim = np.stack([ch.lower, ch.upper]).astype(np.float64)
    return c, idx, links, par, lim, np.array([ik.tol_pos, ik.tol_ang, LIMIT_TOL])


@numba.njit(cache=True)
def _wrap(x: float) -> float:
    return x - _TWO_PI * np.rint(x * _INV_TWO_PI)


@numba.njit(cache=True)
def _clip1(x: float) -> float:
    return max(-1.0, min(1.0, x))


@numba.njit(cache=True)
def _branches(T: F64, c: F64, idx: I64, q: F64, exists: B1) -> bool:
    """The closed form (derivation in fixed_ik.py): fills q (8, n) and exists (8,) for the
    branches that exist, leaves the rest; returns whether the pose is degenerate."""
    sa11, ca11 = c[SA11], c[CA11]
    # col[j] = column j of R·Rx(α11)ᵀ: x11, the rotated y11, and z10
    col = np.empty((3, 3))
    for i in range(3):
        col[0, i] = T[i, 0]
        col[1, i] = ca11 * T[i, 1] - sa11 * T[i, 2]
        col[2, i] = sa11 * T[i, 1] + ca11 * T[i, 2]
    wx = T[0, 3] - c[A11] * col[0, 0] - c[D11] * col[2, 0]
    wy = T[1, 3] - c[A11] * col[0, 1] - c[D11] * col[2, 1]
    wz = T[2, 3] - c[A11] * col[0, 2] - c[D11] * col[2, 2] - c[D1]
    # 1. slew: sα1·(Wx sin φ − Wy cos φ) = h
    r = math.hypot(wx, wy)
    if r < 1e-9:
        return True
    ratio = c[HS] / r
    if abs(ratio) > 1.0 + 1e-12:
        return False
    gamma, asn = math.atan2(wy, wx), math.asin(_clip1(ratio))
    sa1 = c[S1]
    t0x, t0y, sx, sy = c[T0], c[T0 + 1], c[SV], c[SV + 1]
    ts = t0x * sx + t0y * sy
    tt = t0x * t0x + t0y * t0y
    v0, v1, v2 = c[V], c[V + 1], c[V + 2]
    w0, w1 = c[W], c[W + 1]
    sa = c[SA10]
    degenerate = False
    Y = np.empty((3, 3))  # Y[j] = col[j] in frame 1
    for i1 in range(2):
        phi1 = gamma + asn if i1 == 0 else gamma + math.pi - asn
        c1, s1 = math.cos(phi1), math.sin(phi1)
        # frame 1: x1 = (c, s, 0), y1 = (0, 0, sα1), z1 = sα1·(s, −c, 0)
        w1x = c1 * wx + s1 * wy
        w1y = sa1 * wz
        for j in range(3):
            x, y, z = col[j, 0], col[j, 1], col[j, 2]
            Y[j, 0] = c1 * x + s1 * y
            Y[j, 1] = sa1 * z
            Y[j, 2] = sa1 * (s1 * x - c1 * y)
        # 2. ψ: (Rz(ψ)·v)·z10 = cos α10
        A = v0 * Y[2, 0] + v1 * Y[2, 1]
        B = v0 * Y[2, 1] - v1 * Y[2, 0]
        C = v2 * Y[2, 2] - c[CA10]
        rho = math.hypot(A, B)
        if rho < 1e-9:
            degenerate = True
            continue
        if abs(C / rho) > 1.0 + 1e-12:
            continue
        acs, delta = math.acos(_clip1(-C / rho)), math.atan2(B, A)
        for i2 in range(2):
            psi = delta + acs if i2 == 0 else delta - acs
            cp, sp = math.cos(psi), math.sin(psi)
            qx = w1x - (cp * w0 - sp * w1)
            qy = w1y - (sp * w0 + cp * w1)
            # 3. telescope: |t0 + d·s|² = |Q|² in the boom plane
            disc = ts * ts - tt + qx * qx + qy * qy
            if disc < -1e-12:
                continue
            # 4. wrist: X = R_GMᵀ·Rz(ψ)ᵀ·Y; z0_j, z1_j are the first two rows of Rz(ψ)ᵀ·Y
            z0_0 = cp * Y[0, 0] + sp * Y[0, 1]
            z0_1 = cp * Y[1, 0] + sp * Y[1, 1]
            z0_2 = cp * Y[2, 0] + sp * Y[2, 1]
            z1_0 = cp * Y[0, 1] - sp * Y[0, 0]
            z1_1 = cp * Y[1, 1] - sp * Y[1, 0]
            z1_2 = cp * Y[2, 1] - sp * Y[2, 0]
            x20 = c[G + 2] * z0_0 + c[G + 5] * z1_0 + c[G + 8] * Y[0, 2]
            x21 = c[G + 2] * z0_1 + c[G + 5] * z1_1 + c[G + 8] * Y[1, 2]
            x02 = c[G + 0] * z0_2 + c[G + 3] * z1_2 + c[G + 6] * Y[2, 2]
            x12 = c[G + 1] * z0_2 + c[G + 4] * z1_2 + c[G + 7] * Y[2, 2]
            th11 = _wrap(math.atan2(x20 / sa, x21 / sa) - c[OFF11])
            th10 = _wrap(math.atan2(x02 / sa, -x12 / sa) - c[OFF10])
            root = math.sqrt(max(disc, 0.0))
            base = math.atan2(qy, qx)
            for i3 in range(2):
                dtel = -ts + root if i3 == 0 else -ts - root
                phi2 = base - math.atan2(t0y + dtel * sy, t0x + dtel * sx)
                k = i1 * 4 + i2 * 2 + i3
                q[k, idx[0]] = _wrap(phi1 - c[OFF1])
                q[k, idx[1]] = _wrap(phi2 - c[OFF2])
                q[k, idx[2]] = dtel
                q[k, idx[3]] = _wrap(psi - phi2 - c[BETA] - c[OFF5])
                q[k, idx[4]] = th10
                q[k, idx[5]] = th11
                for m in range(6, idx.shape[0]):
                    q[k, idx[m]] = c[FROZEN + m - 6]
                exists[k] = True
    return degenerate


@numba.njit(cache=True)
def _fk_error(qk: F64, T: F64, links: I64, par: F64, R: F64, t: F64) -> tuple[float, float]:
    """Position (m) and rotation (rad) error of FK(qk) against T, FK as Chain._walk does it on
    columns; R (3, 3) and t (3,) are scratch."""
    R[:] = 0.0
    R[0, 0] = R[1, 1] = R[2, 2] = 1.0  # R[j] = column j
    t[:] = 0.0
    for i in range(links.shape[0]):
        joint = links[i, 1]
        link_step(R, t, links[i, 0], qk[joint] if joint >= 0 else 0.0, par, i)
    pe = 0.0
    chord2 = 0.0
    for m in range(3):
        pe += (t[m] - T[m, 3]) ** 2
        for j in range(3):
            chord2 += (R[j, m] - T[m, j]) ** 2
    # rotation angle from the chord ‖Ra − Rb‖_F = 2√2·sin(θ/2), as FixedJointIK._check
    return math.sqrt(pe), 2.0 * math.asin(min(math.sqrt(chord2) / (2.0 * math.sqrt(2.0)), 1.0))


@numba.njit(cache=True)
def solve_pose(T: F64, c: F64, idx: I64, links: I64, par: F64, lim: F64, tol: F64, verify: bool
               ) -> tuple[F64, B1, B1, B1, F64, F64, bool, bool]:
    """All branches of one pose T (4, 4), checked: the fields of ``FixedSolutions`` for a batch of
    one (q (1, 8, n) with NaN rows where a branch does not exist; exists, ok, in_limits, pos_err,
    ang_err (1, 8)), whether the pose is degenerate, and whether T was finite (if not, no branch
    is computed). The constants are those of :func:`constants`."""
    q, exists, ok, in_limits, pos_err, ang_err, degenerate, finite = solve_poses(
        T.reshape(1, 4, 4), c, idx, links, par, lim, tol, verify)
    return q, exists, ok, in_limits, pos_err, ang_err, degenerate[0], finite[0]


@numba.njit(cache=True)
def solve_poses(Ts: F64, c: F64, idx: I64, links: I64, par: F64, lim: F64, tol: F64, verify: bool
                ) -> tuple[F64, B1, B1, B1, F64, F64, B1, B1]:
    """:func:`solve_pose` for poses Ts (N, 4, 4): the fields for a batch of N, degenerate (N,) and
    finite (N,) (a pose with a non-finite entry gets no branch)."""
    N, n = Ts.shape[0], idx.shape[0]
    q = np.full((N, N_BRANCHES, n), np.nan)
    exists = np.zeros((N, N_BRANCHES), dtype=np.bool_)
    ok = np.zeros((N, N_BRANCHES), dtype=np.bool_)
    in_limits = np.zeros((N, N_BRANCHES), dtype=np.bool_)
    pos_err = np.full((N, N_BRANCHES), np.inf)
    ang_err = np.full((N, N_BRANCHES), np.inf)
    degenerate = np.zeros(N, dtype=np.bool_)
    finite = np.ones(N, dtype=np.bool_)
    R = np.empty((3, 3))
    t = np.empty(3)
    for m in range(N):
        T = Ts[m]
        for i in range(4):
            for j in range(4):
                if not math.isfinite(T[i, j]):
                    finite[m] = False
        if not finite[m]:
            continue
        degenerate[m] = _branches(T, c, idx, q[m], exists[m])
        for k in range(N_BRANCHES):
            if not exists[m, k]:
                continue
            if verify:
                pos_err[m, k], ang_err[m, k] = _fk_error(q[m, k], T, links, par, R, t)
                ok[m, k] = pos_err[m, k] < tol[0] and ang_err[m, k] < tol[1]
            else:
                pos_err[m, k] = ang_err[m, k] = 0.0
                ok[m, k] = True
            inside = ok[m, k]
            for j in range(n):
                inside = inside and lim[0, j] - tol[2] <= q[m, k, j] <= lim[1, j] + tol[2]
            in_limits[m, k] = inside
    return q, exists, ok, in_limits, pos_err, ang_err, degenerate, finite

"""Closed-form inverse kinematics by the paper's fixed-joint method (paper §1.2), batched.

Real joints 5 and 6 (second-boom swing and second telescope) are frozen at given values; the
remaining six joints are solved in closed form.

Why 8 branches and not the paper's 16
-------------------------------------
With the frozen block constant, lift (link 2) and pitch (link 5) rotate about parallel axes (both
along z1, the normal of the boom plane), and roll (link 10) and tilt (link 11) intersect (a10 = 0).
So the wrist point W = o10 follows from the target pose alone,

    W = p − a11·x11 − d11·z10,   z10 = R·(0, sin α11, cos α11)  (= y11 for α11 = 90°),

and the rest separates:

1. slew θ1: W's distance from the boom plane is a constant h (0 for the reference boom with the
   swing frozen at 0): Wx·sin φ − Wy·cos φ = h, **2** roots;
2. ψ = θ2 + θ5 (+ offsets): the tilt axis z10 must make the angle α10 with the roll axis z9,
   which depends on θ1 and ψ only: A·cos ψ + B·sin ψ + C = 0, **2** roots;
3. main telescope: |W − (pitch-to-wrist offset)| in the boom plane fixes the boom length,
   ℓ = −(t0·s) ± √(…), **2** roots (the minus root is a negative, mirrored boom);
4. roll θ10 and tilt θ11: Rz(θ10)·Rx(α10)·Rz(θ11) equals a known rotation, **unique**.

That is 2·2·2 = 8 branches for a full 6-D pose: always all 8 with the swing frozen at 0 (the arm is
planar, h = 0), at most 8 with it frozen elsewhere (a root of step 1 or 2 can be complex); a
multi-start numerical search finds no other solution (tests/unit/test_fixed_ik.py). The
paper's 16 appear if only the tip position and spray axis are checked: the wrist flip
(θ10 + π, −θ11) leaves the spray axis unchanged and moves W by 2·d11·z10, which is invisible only
if d11 = 0. With d11 = 0.15 m the flipped solutions miss the tip by 0.30 m, so FK rejects them
(``tests/unit/test_fixed_ik.py`` checks both facts).

A batch of poses is whole-array numpy; the branch tree is expanded level by level so each level's
work is shared by the branches below it. A single pose goes through compiled kernels of the same
maths instead (fixed_ik_jit.py, numba; imported and compiled on the first single-pose call), since
numpy's per-call cost would dominate at n = 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from daemon.kinematics.chain import F64, PRISMATIC, REVOLUTE, Chain, Link
from daemon.kinematics.geometry import (
    matrix_from_axis_roll,
    transform,
    wrap_angle,
)

N_BRANCHES = 8
CHUNK = 4096
COMPILED_MAX = 64  # batches up to this many poses go through the compiled kernel
LIMIT_TOL = 1e-9  # a branch this far outside a joint limit still counts as inside (round-off)


class StructureError(ValueError):
    """The machine's D-H table does not have the structure the closed form relies on."""


class PoseError(ValueError):
    """A pose given to the solver is malformed: wrong shape or non-finite entries."""


def _link_transform(lk: Link, q: float = 0.0, skip_rz: bool = False) -> F64:
    if lk.kind == REVOLUTE:
        theta, d = q + lk.offset, lk.d
    elif lk.kind == PRISMATIC:
        theta, d = lk.theta, q + lk.offset
    else:
        theta, d = lk.theta, lk.d
    return transform(0.0 if skip_rz else theta, d, lk.a, lk.alpha)


@dataclass(frozen=True)
class FixedSolutions:
    """All branches for a batch of N poses.

    q: (N, 8, n) joint vectors (NaN where a branch does not exist); exists: (N, 8) the branch is
    real; ok: (N, 8) exists and FK reproduces the pose; in_limits: (N, 8) ok and inside the joint
    limits; pos_err (N, 8) m and ang_err (N, 8) rad from FK; degenerate: (N,) the pose is singular
    for the closed form (wrist on the slew axis, or tilt axis normal to the boom plane).
    """

    q: F64
    exists: NDArray[np.bool_]
    ok: NDArray[np.bool_]
    in_limits: NDArray[np.bool_]
    pos_err: F64
    ang_err: F64
    degenerate: NDArray[np.bool_]


class FixedJointIK:
    """Closed-form IK with the frozen joints at given values (default: the config's, 0 and 0)."""

    def __init__(self, chain: Chain, frozen: dict[str, float], tol_pos_m: float = 1e-6,
                 tol_ang_rad: float = 1e-6):
        self.chain = chain
        self.tol_pos = tol_pos_m
        self.tol_ang = tol_ang_rad
        self.frozen_idx = [chain.index(k) for k in frozen]
        self.frozen_val = [float(v) for v in frozen.values()]
        free = [j for j in range(chain.n) if j not in self.frozen_idx]
        if len(free) != 6:
            raise StructureError(f"the fixed-joint method needs 6 free joints, this leaves {len(free)}")
        self.free = free
        self._setup()

    # ------------------------------------------------------------------ structure
    def _setup(self) -> None:
        ch = self.chain
        links = ch.links
        jl = [int(x) for x in ch.joint_link]
        sl, li, te, pi, ro, ti = (jl[j] for j in self.free)
        kinds = [links[k].kind for k in (sl, li, te, pi, ro, ti)]
        want = [REVOLUTE, REVOLUTE, PRISMATIC, REVOLUTE, REVOLUTE, REVOLUTE]
        if kinds != want or sl != 0 or ti != len(links) - 1 or ro != ti - 1:
            raise StructureError(
                "the fixed-joint closed form needs free joints slew(R, first link), lift(R), "
                "telescope(P), pitch(R), then a frozen block, then roll(R) and tilt(R) as the last "
                "two links")
        L0 = links[sl]
        if L0.a != 0.0 or abs(abs(np.sin(L0.alpha)) - 1.0) > 1e-12:
            raise StructureError(f"link '{L0.name}': the closed form needs a = 0 and α = ±90°")
        self.d1 = L0.d
        self.s1 = float(np.sign(np.sin(L0.alpha)))
        self.off1 = L0.offset
        # F(d): from frame 1 (after slew) and lift's Rz, up to pitch's Rz; lift's Rz is left out
        Lli = links[li]
        self.off2 = Lli.offset

        def F(dval: float) -> F64:
            T = _link_transform(Lli, skip_rz=True)
            for k in range(li + 1, pi):
                T = T @ _link_transform(links[k], dval if k == te else 0.0)
            return T

        F0, F1 = F(0.0), F(1.0)
        s = F1[:3, 3] - F0[:3, 3]
        R_F = F0[:3, :3]
        if abs(np.linalg.norm(s) - 1.0) > 1e-9 or abs(s[2]) > 1e-9 or abs(R_F[2, 2] - 1.0) > 1e-9:
            raise StructureError("lift and pitch must rotate about parallel axes, with the "
                                 "telescope moving in the plane normal to them")
        self.beta = float(np.arctan2(R_F[1, 0], R_F[0, 0]))
        self.t0 = F0[:3, 3].copy()
        self.s = s
        Lpi = links[pi]
        self.off5 = Lpi.offset
        # G·M: from pitch (after its Rz) to the frame before roll, frozen joints at their values
        qfull = np.zeros(ch.n)
        qfull[self.frozen_idx] = self.frozen_val
        GM = _link_transform(Lpi, skip_rz=True)
        for k in range(pi + 1, ro):
            GM = GM @ _link_transform(links[k], qfull[links[k].joint] if links[k].joint >= 0 else 0.0)
        Lro, Lti = links[ro], links[ti]
        if Lro.a != 0.0 or abs(np.sin(Lro.alpha)) < 1e-6:
            raise StructureError(f"link '{Lro.name}': roll and tilt axes must intersect (a = 0, α ≠ 0)")
        self.R_GM = GM[:3, :3]
        self.v = self.R_GM[:, 2]
        self.w = GM[:3, 3] + Lro.d * self.R_GM[:, 2]
        self.h = float(self.t0[2] + self.w[2])
        self.ca10, self.sa10 = float(np.cos(Lro.alpha)), float(np.sin(Lro.alpha))
        self.off10, self.off11 = Lro.offset, Lti.offset
        self.d11, self.a11 = Lti.d, Lti.a
        self.z10_in_11 = np.array([0.0, np.sin(Lti.alpha), np.cos(Lti.alpha)])
        self.idx = dict(zip(("slew", "lift", "tele", "pitch", "roll", "tilt"), self.free, strict=True))
        self._jit: tuple[Any, tuple[NDArray[Any], ...]] | None = None  # fixed_ik_jit and its constants

    # ------------------------------------------------------------------ solve
    def _in_frame1(self, vec: F64, c1: F64, s1: F64) -> F64:
        """Base-frame vectors (n, 3) in frame-1 coordinates for both slew roots: (n, 2, 3).

        Frame 1's axes are x1 = (c, s, 0), y1 = (0, 0, sα1), z1 = sα1·(s, −c, 0)."""
        vb = vec[:, None, :]
        return np.stack([c1 * vb[..., 0] + s1 * vb[..., 1],
                         self.s1 * np.broadcast_to(vb[..., 2], c1.shape),
                         self.s1 * (s1 * vb[..., 0] - c1 * vb[..., 1])], axis=-1)

    def solve(self, T: ArrayLike, verify: bool = True) -> FixedSolutions:
        """All branches for poses T of shape (4, 4) or (N, 4, 4); PoseError for another shape or
        a non-finite entry."""
        T = np.asarray(T, dtype=float)
        if T.ndim == 2:
            T = T[None]
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise PoseError(f"poses must be (4, 4) or (N, 4, 4), got shape {T.shape}")
        if T.shape[0] == 1:
            q, exists, ok, in_limits, pos_err, ang_err, degenerate = self._compiled(T[0], verify)
            return FixedSolutions(q, exists, ok, in_limits, pos_err, ang_err, np.array([degenerate]))
        if T.shape[0] <= COMPILED_MAX:
            return self._compiled_batch(T, verify)
        if not np.isfinite(T).all():
            bad = np.flatnonzero(~np.isfinite(T).all(axis=(1, 2)))
            raise PoseError(f"{bad.size} pose(s) have non-finite entries, the first is pose {bad[0]}")
        if T.shape[0] > CHUNK:
            # chunks keep every intermediate array in cache: ~1.5× the throughput at 100 k poses
            parts = [self._solve(T[i:i + CHUNK], verify) for i in range(0, T.shape[0], CHUNK)]
            return FixedSolutions(*(np.concatenate([getattr(p, f) for p in parts])
                                    for f in FixedSolutions.__dataclass_fields__))
        return self._solve(T, verify)

    def _solve(self, T: F64, verify: bool) -> FixedSolutions:
        n = T.shape[0]
        R = T[:, :3, :3]
        p = T[:, :3, 3]
        z10 = self.z10_in_11[1] * R[:, :, 1] + self.z10_in_11[2] * R[:, :, 2]
        W = p - self.a11 * R[:, :, 0] - self.d11 * z10
        # 1. slew: sα1·(Wx sin φ − Wy cos φ) = h
        Wr = W - np.array([0.0, 0.0, self.d1])
        r = np.hypot(Wr[:, 0], Wr[:, 1])
        gamma = np.arctan2(Wr[:, 1], Wr[:, 0])
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = self.h * self.s1 / r
        degenerate = r < 1e-9
        asn = np.arcsin(np.clip(ratio, -1.0, 1.0))
        phi1 = np.stack([gamma + asn, gamma + np.pi - asn], axis=1)  # (n, 2)
        exists1 = np.broadcast_to((np.abs(ratio) <= 1.0 + 1e-12)[:, None], (n, 2))
        c1, s1 = np.cos(phi1), np.sin(phi1)
        W1 = self._in_frame1(Wr, c1, s1)  # (n, 2, 3)
        nz = self._in_frame1(z10, c1, s1)
        # 2. ψ: (Rz(ψ)·v)·n = cos α10
        v = self.v
        A = v[0] * nz[..., 0] + v[1] * nz[..., 1]
        B = v[0] * nz[..., 1] - v[1] * nz[..., 0]
        C = v[2] * nz[..., 2] - self.ca10
        rho = np.hypot(A, B)
        degenerate = degenerate | np.any(rho < 1e-9, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cval = -C / rho
        acs = np.arccos(np.clip(cval, -1.0, 1.0))
        delta = np.arctan2(B, A)
        psi = np.stack([delta + acs, delta - acs], axis=-1)  # (n, 2, 2)
        exists2 = exists1[..., None] & (np.abs(cval) <= 1.0 + 1e-12)[..., None]
        cp, sp = np.cos(psi), np.sin(psi)
        w = self.w
        Qx = W1[..., 0][..., None] - (cp * w[0] - sp * w[1])
        Qy = W1[..., 1][..., None] - (sp * w[0] + cp * w[1])
        # 3. telescope: |t0 + d·s|² = |Q|² in the boom plane
        ts = self.t0[0] * self.s[0] + self.t0[1] * self.s[1]
        tt = self.t0[0] ** 2 + self.t0[1] ** 2
        disc = ts * ts - tt + Qx * Qx + Qy * Qy
        root = np.sqrt(np.maximum(disc, 0.0))
        dtel = np.stack([-ts + root, -ts - root], axis=-1)  # (n, 2, 2, 2)
        exists3 = np.broadcast_to((exists2 & (disc >= -1e-12))[..., None], dtel.shape)
        bx = self.t0[0] + dtel * self.s[0]
        by = self.t0[1] + dtel * self.s[1]
        phi2 = np.arctan2(Qy, Qx)[..., None] - np.arctan2(by, bx)
        th5p = psi[..., None] - phi2 - self.beta
        # 4. wrist: X = R9ᵀ·R·Rx(α11)ᵀ = Rz(θ10')·Rx(α10)·Rz(θ11'), R9 = R01·Rz(ψ)·R_GM.
        # Rows of Y = R01ᵀ·R' are R' seen from frame 1; Z = Rz(ψ)ᵀ·Y; X = R_GMᵀ·Z, of which the
        # four entries that fix θ10 and θ11 are formed directly.
        ca11, sa11 = self.z10_in_11[2], self.z10_in_11[1]
        cols = (R[:, :, 0], ca11 * R[:, :, 1] - sa11 * R[:, :, 2], z10)  # columns of R·Rx(α11)ᵀ
        Y = np.stack([self._in_frame1(col, c1, s1) for col in cols], axis=-1)  # (n, 2, 3, 3)
        Y0, Y1, Y2 = Y[..., 0, :][:, :, None], Y[..., 1, :][:, :, None], Y[..., 2, :][:, :, None]
        cpe, spe = cp[..., None], sp[..., None]
        Z0 = cpe * Y0 + spe * Y1
        Z1 = cpe * Y1 - spe * Y0
        G = self.R_GM
        row2 = G[0, 2] * Z0 + G[1, 2] * Z1 + G[2, 2] * Y2  # X[2, :], (n, 2, 2, 3)
        X02 = G[0, 0] * Z0[..., 2] + G[1, 0] * Z1[..., 2] + G[2, 0] * Y2[..., 2]
        X12 = G[0, 1] * Z0[..., 2] + G[1, 1] * Z1[..., 2] + G[2, 1] * Y2[..., 2]
        sa = self.sa10
        th11p = np.arctan2(row2[..., 0] / sa, row2[..., 1] / sa)
        th10p = np.arctan2(X02 / sa, -X12 / sa)

        qj = np.empty((self.chain.n, n, 2, 2, 2))  # joint-major while filling, contiguous writes
        qj[self.idx["slew"]] = wrap_angle(phi1 - self.off1)[:, :, None, None]
        qj[self.idx["lift"]] = wrap_angle(phi2 - self.off2)
        qj[self.idx["tele"]] = dtel
        qj[self.idx["pitch"]] = wrap_angle(th5p - self.off5)
        qj[self.idx["roll"]] = wrap_angle(th10p - self.off10)[..., None]
        qj[self.idx["tilt"]] = wrap_angle(th11p - self.off11)[..., None]
        for j, val in zip(self.frozen_idx, self.frozen_val, strict=True):
            qj[j] = val
        q = np.moveaxis(qj, 0, -1).reshape(n, N_BRANCHES, self.chain.n)
        exists = exists3.reshape(n, N_BRANCHES).copy()
        q[~exists] = np.nan
        return self._check(q, exists, T, degenerate, verify)

    def solve_one(self, T: ArrayLike) -> tuple[F64, NDArray[np.bool_], bool]:
        """All branches of one pose (4, 4), unchecked: q (8, n) with NaN rows where a branch does
        not exist, the exists mask, and whether the pose is degenerate."""
        q, exists, *_, degenerate = self._compiled(T, verify=False)
        return q[0], exists[0], degenerate

    def _kernel(self) -> tuple[Any, tuple[NDArray[Any], ...]]:
        """The compiled kernels' module (fixed_ik_jit) and this solver's constants for them."""
        if self._jit is None:
            # imported on first use: numba takes ~0.5 s to import, which start-up should not pay
            from daemon.kinematics import fixed_ik_jit

            self._jit = fixed_ik_jit, fixed_ik_jit.constants(self)
        return self._jit

    def _compiled(self, T: ArrayLike, verify: bool) -> tuple[F64, NDArray[np.bool_], NDArray[np.bool_],
                                                            NDArray[np.bool_], F64, F64, bool]:
        """One pose by the compiled kernel, fixed_ik_jit.solve_pose: the same maths as
        :meth:`_solve` and :meth:`_check`, branch by branch (tests/unit/test_fixed_ik.py checks that
        both give the same branches), since numpy's per-call cost would dominate at n = 1.
        Returns the fields of FixedSolutions for a batch of one, the degenerate flag a bool."""
        jit, consts = self._kernel()
        Tm = np.ascontiguousarray(T, dtype=np.float64)
        if Tm.shape != (4, 4):
            raise PoseError(f"a pose must be a 4×4 matrix, got shape {Tm.shape}")
        q, exists, ok, in_limits, pos_err, ang_err, degenerate, finite = jit.solve_pose(Tm, *consts, verify)
        if not finite:
            raise PoseError("the pose has non-finite entries")
        return q, exists, ok, in_limits, pos_err, ang_err, degenerate

    def _compiled_batch(self, T: F64, verify: bool) -> FixedSolutions:
        """A few poses (N, 4, 4) by the compiled kernel fixed_ik_jit.solve_poses (below
        ``COMPILED_MAX`` poses numpy's per-call cost outweighs its vectorisation); PoseError for a
        non-finite entry."""
        jit, consts = self._kernel()
        q, exists, ok, in_limits, pos_err, ang_err, degenerate, finite = jit.solve_poses(
            np.ascontiguousarray(T, dtype=np.float64), *consts, verify)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise PoseError(f"{bad.size} pose(s) have non-finite entries, the first is pose {bad[0]}")
        return FixedSolutions(q, exists, ok, in_limits, pos_err, ang_err, degenerate)

    def _check(self, q: F64, exists: NDArray[np.bool_], T: F64, degenerate: NDArray[np.bool_],
               verify: bool) -> FixedSolutions:
        n = q.shape[0]
        if verify:
            Rc, t = self.chain.fk_columns(np.nan_to_num(q.reshape(-1, self.chain.n)))
            t = t.reshape(3, n, N_BRANCHES)
            pos_err = np.sqrt(np.sum((t - T[:, :3, 3].T[:, :, None]) ** 2, axis=0))
            # rotation angle from the chord ‖Ra − Rb‖_F = 2√2·sin(θ/2); Rc is [column][component]
            Rt = np.transpose(T[:, :3, :3], (2, 1, 0))[..., None]
            chord2 = np.sum((Rc.reshape(3, 3, n, N_BRANCHES) - Rt) ** 2, axis=(0, 1))
            ang_err = 2.0 * np.arcsin(np.minimum(np.sqrt(chord2) / (2.0 * np.sqrt(2.0)), 1.0))
            pos_err[~exists] = np.inf
            ang_err[~exists] = np.inf
            ok = exists & (pos_err < self.tol_pos) & (ang_err < self.tol_ang)
        else:
            pos_err = np.where(exists, 0.0, np.inf)
            ang_err = pos_err.copy()
            ok = exists.copy()
        in_limits = ok & self.chain.within_limits(q, tol=LIMIT_TOL)  # NaN compares False
        return FixedSolutions(q, exists, ok, in_limits, pos_err, ang_err, degenerate)

    # ------------------------------------------------------------------ 5-D
    def solve_axis(self, position: ArrayLike, direction: ArrayLike, rolls: ArrayLike,
                   verify: bool = True) -> FixedSolutions:
        """Branches for tip positions and spray axes (N, 3) at each of R rolls: q (N, R·8, n)."""
        T, n, m = axis_poses(position, direction, rolls)
        return self.solve_axis_poses(T, n, m, verify)

    def solve_axis_poses(self, T: F64, n: int, m: int, verify: bool = True) -> FixedSolutions:
        """:meth:`solve_axis` on the poses :func:`axis_poses` made (n targets × m rolls), so that
        several frozen settings can solve the same targets without making the poses again."""
        sol = self.solve(T, verify=verify)
        k = m * N_BRANCHES
        return FixedSolutions(
            sol.q.reshape(n, k, -1), sol.exists.reshape(n, k), sol.ok.reshape(n, k),
            sol.in_limits.reshape(n, k), sol.pos_err.reshape(n, k), sol.ang_err.reshape(n, k),
            np.asarray(sol.degenerate.reshape(n, m).any(axis=1)))


def axis_poses(position: ArrayLike, direction: ArrayLike, rolls: ArrayLike) -> tuple[F64, int, int]:
    """Nozzle poses (n·m, 4, 4) for tip positions and spray axes (n, 3) at each of m rolls, with
    n and m."""
    p = np.atleast_2d(np.asarray(position, dtype=float))
    d = np.atleast_2d(np.asarray(direction, dtype=float))
    rl = np.atleast_1d(np.asarray(rolls, dtype=float))
    n, m = p.shape[0], rl.shape[0]
    return matrix_from_axis_roll(np.repeat(p, m, axis=0), np.repeat(d, m, axis=0), np.tile(rl, n)), n, m


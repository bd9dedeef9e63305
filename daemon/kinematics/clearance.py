"""Keeping the boom off the rock: a clearance goal for the redundant IK's null space.

The rock is a cloud of surface points with inward normals (from perception). Points are sampled
along every link (the segments between consecutive D-H frame origins); a sample's clearance is its
signed offset from the nearest rock point along that point's inward normal, so a link that has gone
behind the surface is pushed back in, not further out. The goal is

    h(q) = Σ over samples  max(0, margin − clearance)²,

and its gradient, through each sample's point Jacobian, is what the redundant solver follows in the
task's null space: the nozzle stays on its target while the boom bends away from the rock.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from daemon.kinematics.chain import F64, REVOLUTE, Chain
from daemon.kinematics.workers import lazy_pool

_CELL_M = 0.1  # cell of the occupancy grid that answers "no rock within the bound"
_PARALLEL_QUERIES = 1000  # more candidates than this go on two threads (fewer: handing half to the
# other thread costs more than the second core gains)
_GRID_PAD_M = 1.5  # the grid reaches at least this far beyond the rock
_SEARCH_CELLS = 3  # cells of the nearest-point search per search bound at most (a candidate query
# of a plan's link samples on a one-scan cloud at 5 cm: 1.6–1.9 µs at 2.5–3, 2.5 at 1.5 and at 5, 4 at 8)
_SEARCH_VOXELS = 2.5  # and a search cell at least this many of the thinning's cells (the IK goal's
# 10 cm subset: 0.8–1.0 µs at 2–2.5 cells per bound, 1.2 at 3 and at 4)
_MAX_CELLS = 2_000_000  # at most this many search cells (16 MB of offsets)
_MAX_BOUND_M = 18.0  # the ball's squared gaps in cells then stay within the dilation's 16 bits (the
# IK goal's bound is at most 15 m: 4 × 1.25 × [trajectory] link_clearance_m ≤ 3 m)
_LEAF = 32  # k-d tree leaf size (the tree is only built for callers that ask for it)


def _screen() -> Callable[..., NDArray[np.int64]]:
    """The compiled cell screen (clearance_jit.py), imported on first use (numba takes ~0.5 s to
    import)."""
    from daemon.kinematics.clearance_jit import near_points

    return near_points


def _search() -> Callable[..., None]:
    """The compiled nearest-point search (clearance_jit.py), imported on first use."""
    from daemon.kinematics.clearance_jit import nearest_in_columns

    return nearest_in_columns


# the second thread of a large batch's search (the caller's thread is the first)
_pool = lazy_pool(1, "rock")


def _built() -> ModuleType:
    """The compiled kernels that build a cloud (clearance_jit.py: thinning, search cells,
    occupancy grid and its dilation), imported on first use."""
    from daemon.kinematics import clearance_jit

    return clearance_jit


def _ball(bound: float) -> tuple[NDArray[np.int64], int]:
    """The ball of cells that can hold a point within ``bound`` of a point in the centre cell:
    the offsets (dx, dy, dz) with cost[|dx|] + cost[|dy|] + cost[|dz|] ≤ limit, the cost along an
    axis the squared least gap in cells (two cells whose indices differ by d along an axis are at
    least |d| − 1 cells apart along it) and the limit the squared bound in cells (less rounding)."""
    r = int(np.floor(bound / _CELL_M)) + 1
    limit = int(np.floor((bound / _CELL_M) ** 2 * (1.0 + 1e-9)))
    return np.maximum(np.arange(r + 1) - 1, 0) ** 2, limit


def warm_kernels(chain: Chain) -> None:
    """Load the compiled screen, search, cloud building (a one-point cloud's), the clearance
    cloud's screens of floating returns and voxel thinning, and the link samples now (see
    IKSolver.warm)."""
    _screen()(np.zeros((1, 3)), np.zeros(3), 1.0, np.zeros(3, dtype=np.int64),
              np.zeros(3, dtype=np.int64), np.zeros(1, dtype=bool))
    _built().in_front_of_median(np.zeros(1), np.zeros(1), np.ones(1), 0.2, 0.1, 1)
    _built().alone_in_voxels(np.zeros((1, 3)), np.zeros(1, dtype=np.int64), 0.05)
    _built().first_of_each(np.zeros(1, dtype=np.int64), 1)
    one = np.zeros((1, 3))
    rock = RockCloud(one, np.array([[0.0, 0.0, 1.0]]), 0.1, 0.5)
    rock.nearest(one)
    Clearance(chain, rock, 0.1)._samples(chain.mid[None])


class RockCloud:
    """Rock points (M, 3), thinned to one per ``voxel_m`` cell, with unit inward normals, and
    nearest-point queries bounded to ``bound_m``.

    Most queries (the boom inside the tunnel, metres from the rock) have no rock point within the
    bound, and a KD-tree still walks deep into a tunnel-shaped shell to find that out (8–14 µs a
    query beyond half a metre, against 2 µs near the rock). A coarse grid of the cells that hold
    rock answers those first: two cells whose indices differ by d along an axis are at least
    |d| − 1 cells apart along it, so a point can lie within the bound of a rock point only in a
    cell whose gap to that point's cell, √Σ(|d| − 1)², is within the bound. The occupied cells
    dilated by that ball (compiled: the least sum of the gaps² is a separable minimum, one pass
    along each axis) mark every cell a query must look further from; the others are beyond the
    bound, exactly. (The box of cells within reach along each
    axis, a separable maximum filter, is cheaper to build but passes the box's corners: on a
    one-scan plan's 1.07 M queries of the IK's goal, 250 k went to the tree with 0.15 m cells
    and a box, 165 k with 0.1 m cells and the ball, of which 124 k have rock within the bound.)
    ``grid``: the occupancy grid (origin, shape, occupied cells, padding) of a cloud these points
    are a subset of (a superset's cells screen a subset as well), instead of computing one;
    ``near``: that grid's dilation by this bound's ball, where known (a subset with the same
    ball shares it).

    The queries the screen passes search the points sorted into cells of a third of the bound or
    2.5 voxels (compiled, clearance_jit.nearest_in_columns): columns of cells along z, nearest first, each
    one run of points, until the next column is farther than the nearest point found. It answers
    what the k-d tree's bounded query did (``tree``, still built for callers that ask), about
    twice as fast on a plan's link samples (tests/benchmarks/bench_clearance_queries.py).
    """

    def __init__(self, points: ArrayLike, normals: ArrayLike, voxel_m: float, bound_m: float,
                 grid: tuple[F64, NDArray[np.int64], NDArray[np.int64], int] | None = None,
                 near: NDArray[np.bool_] | None = None):
        pts = np.asarray(points, dtype=float)
        nrm = np.asarray(normals, dtype=float)
        if pts.ndim != 2 or pts.shape[1:] != (3,) or nrm.shape != pts.shape or len(pts) == 0:
            raise ValueError("the rock needs points and normals of the same shape (M, 3), "
                             f"got {pts.shape} and {nrm.shape}")
        if not (np.isfinite(voxel_m) and voxel_m > 0.0):
            raise ValueError(f"the rock's voxel must be positive and finite, got {voxel_m}")
        jit = _built()
        status, self.points, self.normals = jit.thin_cloud(np.ascontiguousarray(pts),
                                                           np.ascontiguousarray(nrm), float(voxel_m))
        if status == 1:
            raise ValueError("the rock's points and normals must be finite")
        if status == 2:
            raise ValueError("a rock normal is the zero vector")
        self.bound = float(bound_m)
        if not (np.isfinite(self.bound) and 0.0 < self.bound <= _MAX_BOUND_M):
            raise ValueError(f"the rock's search bound must be positive and at most {_MAX_BOUND_M} m, "
                             f"got {bound_m}")
        self._cells(max(self.bound / _SEARCH_CELLS, _SEARCH_VOXELS * float(voxel_m)))
        self._ball = ball = _ball(self.bound)
        if grid is None or grid[3] <= len(ball[0]):
            near = None
            # padding beyond the reach keeps the grid's border cells never near; a point outside
            # the grid is clipped into it, which only brings it nearer every rock point, so the
            # screen stays exact for any bound
            pad = max(int(np.ceil(_GRID_PAD_M / _CELL_M)), len(ball[0])) + 1
            origin = jit.box(self.points)[0] - pad * _CELL_M
            cells, shape = jit.occupied_cells(self.points, origin, _CELL_M, pad)
            grid = origin, shape, cells, pad
        self.grid = grid
        self.origin = np.ascontiguousarray(grid[0], dtype=float)
        if near is not None and near.shape != tuple(int(n) for n in grid[1]):
            raise ValueError(f"the shared screen's shape {near.shape} is not the grid's {tuple(grid[1])}")
        self.near = jit.dilate_ball(grid[2], grid[1], *ball) if near is None else near
        self._near_flat = self.near.ravel()
        self._strides = np.array([self.near.shape[1] * self.near.shape[2], self.near.shape[2], 1],
                                 dtype=np.int64)
        self._last = np.array(self.near.shape, dtype=np.int64) - 1

    def _cells(self, h: float) -> None:
        """The search's cells of ``h`` (larger where the cloud would need more than _MAX_CELLS of
        them): the points sorted by cell, x major and z minor, the first point of each cell, and
        the columns of cells (dx, dy) within the bound of a query's cell, nearest first by a lower
        bound on the squared distance to them."""
        base, top = _built().box(self.points)
        span = top - base
        while np.prod(np.floor(span / h) + 1) > _MAX_CELLS:
            h *= 1.25
        dims = np.floor(span / h).astype(np.int64) + 1
        order, start, ordered = _built().sort_into_cells(self.points, base, h, dims)
        r = int(np.floor(self.bound / h)) + 1
        off = np.stack(np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij"), -1).reshape(-1, 2)
        # a cell |d| cells away along an axis is at least |d| − 1 cells away from anywhere in the
        # query's cell; shrunk by 1e-9 against rounding
        key = np.sum(np.maximum(np.abs(off) - 1, 0) ** 2, axis=1) * h * h * (1.0 - 1e-9)
        keep = np.flatnonzero(key < self.bound ** 2)
        keep = keep[np.argsort(key[keep], kind="stable")]
        self._search_args = (base, h, dims, start, ordered, order,
                             np.ascontiguousarray(off[keep]), key[keep], self.bound ** 2)

    @cached_property
    def tree(self) -> cKDTree:
        """A k-d tree of the points, built on first use (the queries here do not use it)."""
        # the sliding-midpoint rule builds in half the time of a median split, queries as fast
        return cKDTree(self.points, leafsize=_LEAF, balanced_tree=False)

    def subset(self, voxel_m: float, bound_m: float) -> RockCloud:
        """The same rock thinned to ``voxel_m`` with another search bound, sharing the occupancy
        grid, and its dilation where the bounds' balls are the same (the planner's obstacles and
        the IK's clearance goal both search 0.5 m)."""
        cost, limit = _ball(bound_m)
        same = limit == self._ball[1] and np.array_equal(cost, self._ball[0])
        return RockCloud(self.points, self.normals, voxel_m, bound_m, self.grid,
                         self.near if same else None)

    def offsets(self, x: F64, idx: NDArray[np.int64]) -> F64:
        """For points x (K, 3) and their nearest rock points idx (K,, all within the bound): the
        offset along the nearest point's inward normal (K,; negative: behind it)."""
        return np.einsum("ij,ij->i", x - self.points[idx], self.normals[idx])

    def nearest(self, x: F64) -> tuple[F64, NDArray[np.int64]]:
        """Distance (K,) to the nearest rock point of points x (K, 3), inf beyond the bound, and
        its index (len(points) where beyond): the same as a k-d tree's bounded query (the
        distance to rounding; of points tied for the nearest, any one)."""
        x = np.ascontiguousarray(x, dtype=float)
        d = np.full(len(x), np.inf)
        idx = np.full(len(x), len(self.points), dtype=np.int64)
        # a point outside the grid is clipped into its padding, which is never near
        cand = _screen()(x, self.origin, 1.0 / _CELL_M, self._last, self._strides, self._near_flat)
        if cand.size == 0:
            return d, idx
        xc = x[cand]
        dc = np.empty(len(cand))
        ic = np.empty(len(cand), dtype=np.int64)
        search = _search()
        if len(cand) > _PARALLEL_QUERIES:
            # a large batch (a whole pass's postures) on both cores: planning runs while the boom
            # stands still, beside a control loop that needs little
            half = len(cand) // 2
            other = _pool().submit(search, xc, half, len(cand), dc, ic, *self._search_args)
            search(xc, 0, half, dc, ic, *self._search_args)
            # the other half not started yet (the thread is busy with another caller's): done here
            if other.cancel():
                search(xc, half, len(cand), dc, ic, *self._search_args)
            else:
                other.result()
        else:
            search(xc, 0, len(cand), dc, ic, *self._search_args)
        d[cand], idx[cand] = dc, ic
        return d, idx


class LinkSampler:
    """Points along the boom's links, the same points for a posture whatever else is in the
    batch: each segment between consecutive D-H frame origins sampled at fixed fractions, at most
    ``sample_m`` apart at the segment's longest (over the joints' limits; a telescope's samples
    spread as it extends). ``tip``: include the nozzle tip (the last origin)."""

    def __init__(self, chain: Chain, seg: NDArray[np.int64], frac: F64):
        """Sample s on the segment from frame origin ``seg[s]`` to the next, at fraction
        ``frac[s]`` (see :meth:`along` and :meth:`origins`)."""
        self.chain = chain
        self.seg = np.ascontiguousarray(seg, dtype=np.int64)
        self.frac = np.ascontiguousarray(frac, dtype=float)
        self._kernel: tuple[Any, ...] | None = None

    @classmethod
    def along(cls, chain: Chain, sample_m: float, tip: bool = False) -> LinkSampler:
        """Samples at most ``sample_m`` apart along every segment at its longest."""
        F = chain.frames(np.stack([chain.lower, chain.upper]))[:, :, :3, 3]
        longest = np.linalg.norm(np.diff(F, axis=1), axis=2).max(axis=0)
        last = len(chain.links) - 1
        samples = [(k, np.linspace(0.0, 1.0, int(np.ceil(L / sample_m)) + 1)[1:])
                   for k, L in enumerate(longest) if L > 1e-9]
        if not tip:
            samples = [(k, f[f < 0.999] if k == last else f) for k, f in samples]
        return cls(chain, np.concatenate([np.full(len(f), k) for k, f in samples if len(f)]),
                   np.concatenate([f for _, f in samples if len(f)]))

    @classmethod
    def origins(cls, chain: Chain) -> LinkSampler:
        """Every D-H frame origin, the base's first and the nozzle tip last (L + 1 points)."""
        n = len(chain.links)
        return cls(chain, np.append(np.arange(n), n - 1), np.append(np.zeros(n), 1.0))

    def __call__(self, q: F64) -> F64:
        """The samples (S, N, 3) of postures q (N, n), by the compiled kernel (one walk of the
        chain per posture)."""
        if self._kernel is None:
            # imported on first use: numba takes ~0.5 s to import
            from daemon.kinematics.fixed_ik_jit import link_tables
            from daemon.kinematics.redundant_jit import link_samples

            self._kernel = link_samples, *link_tables(self.chain)
        fn, links, par = self._kernel
        return fn(np.ascontiguousarray(q, dtype=float), links, par, self.seg, self.frac)


class Clearance:
    """Rock points (M, 3) with unit inward normals (M, 3) that the links keep ``margin_m`` from."""

    def __init__(self, chain: Chain, rock: RockCloud, margin_m: float, sample_m: float = 0.25,
                 voxel_m: float = 0.1):
        """``rock``: the cloud, thinned again to ``voxel_m`` here (its occupancy grid is shared)."""
        if margin_m <= 0:
            raise ValueError(f"clearance margin must be positive, got {margin_m}")
        # a sample farther than this from every rock point counts as clear, even behind the rock:
        # a link through the rock has samples nearer the surface where it crosses it
        self.bound = max(4.0 * float(margin_m), 0.5)
        self.rock = rock.subset(voxel_m, self.bound)
        self.chain = chain
        self.margin = float(margin_m)
        # the last segment ends at the nozzle tip, which the task puts at its stand-off
        self.sampler = LinkSampler.along(chain, sample_m)
        self.seg, self.frac = self.sampler.seg, self.sampler.frac

    def _points(self, q: F64) -> tuple[F64, F64]:
        """Sample points (S, N, 3) and every D-H frame (N, L+1, 4, 4)."""
        F = self.chain.frames(q)
        if F.ndim == 3:
            F = F[None]
        o = F[:, :, :3, 3]
        a = o[:, self.seg]
        pts = a + self.frac[None, :, None] * (o[:, self.seg + 1] - a)
        return np.transpose(pts, (1, 0, 2)), F

    def _samples(self, q: F64) -> F64:
        """The link samples (S, N, 3) of postures q (N, n) (the same points as :meth:`_points`)."""
        return self.sampler(q)

    def gap(self, q: ArrayLike) -> F64:
        """Smallest clearance of any link sample, (N,) m (negative: behind the rock)."""
        arr, _ = self.chain.as_batch(q)
        return np.min(self._signed(self._samples(arr))[0], axis=0)

    def path_gap(self, q: F64, gap: F64 | None = None) -> F64:
        """Each row's clearance for joint rows q (N, n) of a path, inf for NaN rows (holes);
        ``gap``: the rows' clearance already known (copied, not measured again)."""
        if gap is not None:
            return np.array(gap, dtype=float, copy=True)
        ok = ~np.isnan(q[:, 0])
        out = np.full(len(q), np.inf)
        if ok.any():
            out[ok] = self.gap(q[ok])
        return out

    def planes(self, q: ArrayLike) -> tuple[F64, F64, F64]:
        """For postures q: each link sample (S, N, 3), its nearest rock point (S, N, 3) and that
        point's inward normal (S, N, 3), zero where no rock point is within the bound (the sample
        is clear)."""
        arr, _ = self.chain.as_batch(q)
        pts = self._samples(arr)
        return (pts, *self._planes(pts))

    def _planes(self, pts: F64) -> tuple[F64, F64]:
        S, N, _ = pts.shape
        flat = pts.reshape(-1, 3)
        d, idx = self.rock.nearest(flat)
        near = np.isfinite(d)
        foot = np.zeros_like(flat)
        nrm = np.zeros_like(flat)
        foot[near] = self.rock.points[idx[near]]
        nrm[near] = self.rock.normals[idx[near]]
        return foot.reshape(S, N, 3), nrm.reshape(S, N, 3)

    def _signed(self, pts: F64) -> tuple[F64, F64]:
        """Signed clearance (S, N) of sample points (S, N, 3): the offset from each sample's
        nearest rock point along that point's inward normal, the bound where no rock point is
        within it; and the normals (S, N, 3; zero there)."""
        foot, nrm = self._planes(pts)
        near = np.any(nrm != 0.0, axis=2)
        return np.where(near, np.einsum("snk,snk->sn", pts - foot, nrm), self.bound), nrm

    def gradient(self, q: F64) -> tuple[F64, F64]:
        """∇q h (N, n) and each posture's smallest clearance (N,)."""
        ch = self.chain
        pts, F = self._points(q)
        s, nrm = self._signed(pts)
        push = np.maximum(self.margin - s, 0.0)  # (S, N)
        g = np.zeros((q.shape[0], ch.n))
        act = np.flatnonzero(push.max(axis=1) > 0)
        if act.size == 0:
            return g, np.min(s, axis=0)
        k = self.seg[act][:, None, None]  # segment of each active sample
        f = self.frac[act][:, None, None]
        p, n_in, coef = pts[act], nrm[act], -2.0 * push[act]  # dh/d(clearance), 0 where clear
        far = F[:, :, :3, 3][:, np.minimum(k[:, 0, 0] + 1, F.shape[1] - 1)].transpose(1, 0, 2)
        for j, li in enumerate(ch.joint_link):
            z, o = F[:, li, :3, 2][None], F[:, li, :3, 3][None]
            if ch.links[li].kind == REVOLUTE:
                whole, own = np.cross(z, p - o), f * np.cross(z, far - o)
            else:
                whole, own = np.broadcast_to(z, p.shape), f * z
            # a joint before a sample's segment moves it rigidly; the segment's own joint moves
            # only its far end; joints after it do not move it
            v = np.where(li < k, whole, np.where(li == k, own, 0.0))
            g[:, j] = np.sum(coef * np.sum(n_in * v, axis=2), axis=0)
        return g, np.min(s, axis=0)

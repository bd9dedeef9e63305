"""Compiled parts of :meth:`daemon.planning.trajectory.Obstacles.margins`' look-up: each
posture's signed gaps at its link samples and the smallest, and the points between samples to
look at where a link passes near the cloud (and, once their distances are known, the smallest
of those per posture).

The planner looks up 6 000–15 000 postures a plan (its points, the legs and spline pieces between
them, the detour search's nodes), 79 samples each. In numpy the steps between the two nearest-point
searches (the signed gap's cone and fade, each posture's least, the pieces' lengths, the test of
which to look at, their points) were a dozen passes over (N, S) arrays with their temporaries,
about as long as the searches themselves; here each is one pass, with the same operations in the
same order (the look-ups give the same margins to the bit). Importing this module imports numba,
so trajectory.py imports it on first use.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@numba.njit(cache=True, nogil=True)
def sample_gaps(pts: F64, d: F64, idx: I64, rock_pts: F64, rock_nrm: F64, bound: float,
                cone_from: float, cone_to: float, fade: float) -> tuple[F64, F64, I64]:
    """For link samples pts (N, S, 3) at distances d (N, S; inf beyond the bound) from their
    nearest rock points idx (N, S): the signed gaps (N, S; see Obstacles._gaps), each posture's
    smallest and its sample (the first where several are equal)."""
    N, S = d.shape
    gap = np.empty((N, S))
    low = np.empty(N)
    worst = np.zeros(N, dtype=np.int64)
    span = cone_to - cone_from
    for n in range(N):
        best = np.inf
        w = 0
        for s in range(S):
            dd = d[n, s]
            into = 0.0
            dist = bound
            if math.isfinite(dd):
                i = idx[n, s]
                off = ((pts[n, s, 0] - rock_pts[i, 0]) * rock_nrm[i, 0]
                       + (pts[n, s, 1] - rock_pts[i, 1]) * rock_nrm[i, 1]
                       + (pts[n, s, 2] - rock_pts[i, 2]) * rock_nrm[i, 2])
                into = -off / max(dd, 1e-12)
                dist = dd
            cone = min(max((into - cone_from) / span, 0.0), 1.0)
            depth = min(max((bound - dist) / (fade * bound), 0.0), 1.0)
            g = min(dd * (1.0 - 2.0 * cone * depth), bound)
            gap[n, s] = g
            if g < best:
                best = g
                w = s
        low[n] = best
        worst[n] = w
    return gap, low, worst


@numba.njit(cache=True, nogil=True, inline="always")
def _pieces(pts: F64, d: F64, low: F64, n: int, s: int, step: float, near_m: float) -> int:
    """Into how many pieces the link between samples s and s + 1 of posture n is looked at (see
    :func:`piece_points`); 1: not looked at between its ends."""
    dx = pts[n, s + 1, 0] - pts[n, s, 0]
    dy = pts[n, s + 1, 1] - pts[n, s, 1]
    dz = pts[n, s + 1, 2] - pts[n, s, 2]
    ell = math.sqrt(dx * dx + dy * dy + dz * dz)
    end = min(d[n, s], d[n, s + 1])
    if ell > step and end < near_m + 0.5 * ell and end - 0.5 * ell < low[n]:
        return math.ceil(ell / step)
    return 1


@numba.njit(cache=True, nogil=True)
def piece_points(pts: F64, d: F64, low: F64, step: float, near_m: float) -> tuple[F64, I64, I64]:
    """The points looked at between consecutive samples pts (N, S, 3) (distances d, (N, S)): on
    each piece of length ℓ > ``step`` whose nearer end is within ``near_m`` + ℓ/2 of the cloud
    and could come nearer than the posture's smallest gap ``low`` (N,), the ⌈ℓ/step⌉ − 1 points
    dividing it evenly. Returns the points (P, 3), each one's posture and piece (its first
    sample), posture by posture, piece by piece."""
    N, S = d.shape
    count = 0
    for n in range(N):
        for s in range(S - 1):
            count += _pieces(pts, d, low, n, s, step, near_m) - 1
    out = np.empty((count, 3))
    owner = np.empty(count, dtype=np.int64)
    piece = np.empty(count, dtype=np.int64)
    m = 0
    for n in range(N):
        for s in range(S - 1):
            k_all = _pieces(pts, d, low, n, s, step, near_m)
            for k in range(1, k_all):
                f = k / k_all
                for a in range(3):
                    out[m, a] = pts[n, s, a] + f * (pts[n, s + 1, a] - pts[n, s, a])
                owner[m] = n
                piece[m] = s
                m += 1
    return out, owner, piece


@numba.njit(cache=True, nogil=True)
def lower_by_pieces(g: F64, owner: I64, piece: I64, low: F64, worst: I64) -> None:
    """Where a posture's least piece distance g (its points, posture by posture) is below its
    smallest sample gap ``low``, that distance and the piece's segment (the sample it ends at)
    replace them, in place (the first point where several are equal)."""
    P = g.shape[0]
    k = 0
    while k < P:
        n = owner[k]
        best = g[k]
        which = piece[k]
        k += 1
        while k < P and owner[k] == n:
            if g[k] < best:
                best = g[k]
                which = piece[k]
            k += 1
        if best < low[n]:
            low[n] = best
            worst[n] = which + 1


def warm() -> None:
    """Compile (or load from the cache) every kernel on tiny inputs."""
    pts = np.zeros((1, 2, 3))
    pts[0, 1, 0] = 0.2
    d = np.array([[0.05, np.inf]])
    _, low, worst = sample_gaps(pts, d, np.zeros((1, 2), dtype=np.int64), np.ones((1, 3)), np.ones((1, 3)),
                                  0.5, 0.6, 0.8, 0.3)
    got, owner, piece = piece_points(pts, d, low, 0.05, 0.15)
    lower_by_pieces(np.zeros(len(got)), owner, piece, low, worst)

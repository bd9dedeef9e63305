"""Re-aiming the points the boom cannot spray along the surface normal.

Next to an obstacle (the ventilation duct 0.35 m off the wall, a person) the nozzle's place 1 m
off the rock along the normal can be inside the obstacle, or the boom's links cannot hold it
clear of the cloud: those points are holes after the clearance check. Many of them can still be
sprayed from beside the obstacle, with the spray axis tilted from the normal about the same
surface point, at the same stand-off.

Candidate aims per hole: the normal itself (from another seed), then tilts of
``reaim_step_deg``, 2·``reaim_step_deg``, … up to ``reaim_max_tilt_deg`` at ``reaim_azimuths``
azimuths round the normal. An aim fits where the nozzle keeps ``nozzle_clearance_m`` from the
cloud and the jet, from the nozzle to within ``jet_clearance_m``·2 of the surface, keeps
``jet_clearance_m`` from it (nothing between the nozzle and its spot). A posture for it is kept
where the IK converges (least motion from the seed posture, or where that leaves a link too near,
the redundant solver with the clearance goal), it passes the clearance check, and no joint steps
more than a limit of its range from the seed.

The holes are filled in two ways, in turn:
- **Grown along a run of holes** from the reachable points either side, one point at a time, each
  from the posture of the point before it: the aim that turns least from that point's (then the
  least tilt), with no joint stepping more than ``max_joint_step`` (``reaim_max_step`` if
  smaller). The aim turns gradually along the run and the joints follow it without a long move,
  which would stop the spray.
- **One hole of a run on its own** where growing stopped or cannot start (a run with no reachable
  point beside it): from the nearest reachable point's posture, the least tilt that fits, the
  posture nearest that point's, stepping at most ``reaim_max_step`` (another posture family would
  swing there and back); the rest of the run is then grown from it. Re-aiming each hole this way
  alone stepped up to 0.2–0.3 of a range between neighbours, long moves with the spray off.

The deposition model then accounts for the tilt (rebound grows with the incidence angle), so the
predicted layer shows what the tilt costs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from daemon.kinematics.geometry import least_per_group, unit
from daemon.kinematics.solve import IKSolver
from daemon.planning.path import SprayPath
from daemon.planning.settings import TrajectoryConfig
from daemon.planning.surface import F64
from daemon.planning.trajectory import Obstacles

_TRIES = 3  # candidates per hole (and tilt) handed to the IK
_SEED_ROUNDS = 8  # holes re-aimed on their own, then grown from, at most
_TILT_WEIGHT = 0.25  # growing along a run: degrees of turn one degree of tilt is worth


@dataclass(frozen=True)
class Reaimed:
    """The pass after re-aiming: its path (re-aimed points' positions and directions changed),
    joints, reachability and reasons, and each point's tilt from its normal aim (deg, 0: not
    re-aimed)."""

    path: SprayPath
    q: F64
    reachable: NDArray[np.bool_]
    reason: list[str | None]
    tilt_deg: F64


def tilted(directions: F64, tilt: float, azimuths: int) -> F64:
    """Each unit direction (H, 3) tilted by ``tilt`` (rad) towards ``azimuths`` evenly spaced
    sides round it: (H, A, 3) unit vectors."""
    up = np.where(np.abs(directions[:, 2:3]) > 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    e1 = unit(np.cross(directions, up))
    e2 = np.cross(directions, e1)
    phi = 2.0 * np.pi * np.arange(azimuths) / azimuths
    side = np.cos(phi)[None, :, None] * e1[:, None] + np.sin(phi)[None, :, None] * e2[:, None]
    return np.cos(tilt) * directions[:, None] + np.sin(tilt) * side


def reaim(solver: IKSolver, obstacles: Obstacles, path: SprayPath, q: F64, reachable: NDArray[np.bool_],
          reason: list[str | None], cfg: TrajectoryConfig, standoff: float) -> Reaimed:
    """Re-aim the holes of a pass (see the module docstring); a point that stays a hole keeps its
    reason, and is told why re-aiming did not help: no aim leans clear, or no posture holds one."""
    n = len(path)
    q = np.array(q, dtype=float, copy=True)
    ok = np.array(reachable, dtype=bool, copy=True)
    why = list(reason)
    pos, dirs = path.positions.copy(), path.directions.copy()
    tilt_deg = np.zeros(n)
    left = np.flatnonzero(~ok)
    if not ok.any() or left.size == 0 or cfg.reaim_max_tilt_deg <= 0.0:
        return Reaimed(path, q, ok, why, tilt_deg)
    aims = _Aims(obstacles, path, left, cfg, standoff)
    state = (q, ok, why, pos, dirs, tilt_deg)
    smooth = min(cfg.max_joint_step, cfg.reaim_max_step)
    _grow(solver, obstacles, path, aims, state, smooth)
    # a run of holes with no reachable point beside it (between the duct and a person) or one
    # that growing stopped in: one hole of it re-aimed on its own, then grown from
    for _ in range(_SEED_ROUNDS):
        if not _each(solver, obstacles, path, aims, state, cfg.reaim_max_step):
            break
        _grow(solver, obstacles, path, aims, state, smooth)
    for i in np.flatnonzero((aims.slot >= 0) & ~ok):
        clear = int(np.count_nonzero(aims.fit[aims.slot[i]]))
        why[i] = (f"{why[i] or 'unreachable'}; re-aimed up to {cfg.reaim_max_tilt_deg:g}°: "
                  + (f"no aim keeps the nozzle {cfg.nozzle_clearance_m:g} m and the jet "
                     f"{cfg.jet_clearance_m:g} m from the cloud" if clear == 0 else
                     f"{clear} aims are clear, no posture reaches one clear of the cloud near its "
                     f"neighbours' postures"))
    return Reaimed(replace(path, positions=pos, directions=dirs), q, ok, why, tilt_deg)


class _Aims:
    """Every hole's candidate aims: the normal, then each tilt at each azimuth (tilts ascending),
    with the nozzle's place at the stand-off from the same spot, and which of them fit (the
    nozzle keeps its clearance from the cloud and the jet its line of sight)."""

    def __init__(self, obstacles: Obstacles, path: SprayPath, holes: NDArray[np.int64],
                 cfg: TrajectoryConfig, standoff: float):
        levels = np.arange(0.0, cfg.reaim_max_tilt_deg + 1e-9, cfg.reaim_step_deg)
        d0 = path.directions[holes]
        d = np.concatenate([d0[:, None]] + [tilted(d0, np.radians(t), cfg.reaim_azimuths) for t in levels[1:]],
                           axis=1)  # (H, C, 3)
        self.tilt = np.concatenate([[0.0], np.repeat(levels[1:], cfg.reaim_azimuths)])  # (C,)
        self.slot = np.full(len(path), -1)
        self.slot[holes] = np.arange(len(holes))
        spot = path.surface[holes][:, None]
        self.d, self.nozzle = d, spot - standoff * d
        H, C = d.shape[:2]
        self.room = np.minimum(obstacles.rock.nearest(self.nozzle.reshape(-1, 3))[0], obstacles.bound).reshape(H, C)
        # the jet, from the nozzle to 2·jet_clearance_m short of the spot
        jet = np.arange(2.0 * cfg.jet_clearance_m, standoff + 1e-9, 0.5 * cfg.jet_clearance_m)
        beam = spot[:, :, None] - jet[None, None, :, None] * d[:, :, None]
        sight = obstacles.rock.nearest(beam.reshape(-1, 3))[0].reshape(H, C, -1).min(axis=2)
        self.fit = (self.room >= cfg.nozzle_clearance_m) & (sight >= cfg.jet_clearance_m)
        # what has been tried and failed, not to be tried again: growing into a hole from the
        # point before it (whose posture no longer changes), by side (0: from the point after);
        # re-aiming a hole on its own from the reachable point nearest it (-1: not yet)
        self.failed_from = np.zeros((H, 2), dtype=bool)
        self.tried_near = np.full(H, -1)


_State = tuple[F64, NDArray[np.bool_], list[str | None], F64, F64, F64]


def _take(aims: _Aims, state: _State, i: NDArray[np.int64], c: NDArray[np.int64], sol: F64) -> None:
    q, ok, why, pos, dirs, tilt_deg = state
    k = aims.slot[i]
    q[i], ok[i] = sol, True
    pos[i], dirs[i] = aims.nozzle[k, c], aims.d[k, c]
    tilt_deg[i] = aims.tilt[c]
    for j in i:
        why[j] = None


def _solve(solver: IKSolver, obstacles: Obstacles, P: F64, D: F64, seed: F64,
           group: NDArray[np.int64], max_step: float) -> tuple[F64, NDArray[np.bool_]]:
    """Postures for targets P, D (rows grouped by hole or front, each group's rows in order of
    preference): least motion from ``seed`` first (no clearance goal: its look-ups are most of
    the cost); then, in a group with no posture yet, the clearance goal for its rows (those whose
    links least motion leaves too near, or that did not converge). (joints, kept: converged,
    clear, and no joint more than ``max_step`` of its range from the seed)."""
    chain = solver.chain

    res = solver.polish.solve(P, D, seed)
    sol = chain.clip(res.q)
    win = res.converged & (np.max(np.abs(sol - seed) / chain.range, axis=1) <= max_step)
    if win.any():
        win[win] = obstacles.check(chain, sol[win])[0]
    redo = np.flatnonzero(~win & ~np.isin(group, group[win]))
    if redo.size:
        res = solver.redundant.solve(P[redo], D[redo], seed[redo], clearance=obstacles.goal(chain))
        new = chain.clip(res.q)
        again = res.converged & (np.max(np.abs(new - seed[redo]) / chain.range, axis=1) <= max_step)
        if again.any():
            again[again] = obstacles.check(chain, new[again])[0]
        sol[redo[again]] = new[again]
        win[redo[again]] = True
    return sol, win


def _grow(solver: IKSolver, obstacles: Obstacles, path: SprayPath, aims: _Aims, state: _State,
          max_step: float) -> None:
    """Holes filled in order outwards from the reachable points beside them along an arc, each
    from the posture of the point before it: the aim that turns least from that point's (then the
    least tilt), whose posture steps at most ``max_step`` of a range from it. The aim then turns
    gradually along a run of holes and the joints follow without a long move (which would stop
    the spray)."""
    q, ok, _why, _pos, dirs, _tilt = state
    n, arc = len(path), path.arc
    holes = np.flatnonzero(aims.slot >= 0)
    cur = np.concatenate([holes, holes])
    prev = np.concatenate([holes - 1, holes + 1])
    inside = (prev >= 0) & (prev < n)
    cur, prev = cur[inside], prev[inside]
    keep = ok[prev] & ~ok[cur] & (arc[prev] == arc[cur])
    cur, prev = cur[keep], prev[keep]
    keep = ~aims.failed_from[aims.slot[cur], (cur > prev).astype(np.int64)]
    cur, prev = cur[keep], prev[keep]
    while cur.size:
        k = aims.slot[cur]
        turn = np.degrees(np.arccos(np.clip(np.sum(aims.d[k] * dirs[prev][:, None], axis=2), -1.0, 1.0)))
        cost = np.where(aims.fit[k], turn + _TILT_WEIGHT * aims.tilt[None], np.inf)
        rank = np.argsort(cost, axis=1)[:, :_TRIES]
        f, r = np.nonzero(np.isfinite(np.take_along_axis(cost, rank, axis=1)))
        c = rank[f, r]
        won = np.zeros(cur.size, dtype=bool)
        if f.size:
            seed = q[prev[f]]
            sol, win = _solve(solver, obstacles, aims.nozzle[k[f], c], aims.d[k[f], c], seed, f, max_step)
            if win.any():
                best = least_per_group(f, np.where(win, r, np.inf))
                best = best[win[best]]
                # a hole two fronts reach in the same round: the first one's
                _, once = np.unique(cur[f[best]], return_index=True)
                best = best[once]
                _take(aims, state, cur[f[best]], c[best], sol[best])
                won[f[best]] = True
        aims.failed_from[k[~won], (cur > prev).astype(np.int64)[~won]] = True
        step = np.where(cur > prev, 1, -1)[won]
        prev, cur = cur[won], cur[won] + step
        inside = (cur >= 0) & (cur < n)
        prev, cur = prev[inside], cur[inside]
        keep = (aims.slot[cur] >= 0) & ~ok[cur] & (arc[cur] == arc[prev])
        prev, cur = prev[keep], cur[keep]


def _each(solver: IKSolver, obstacles: Obstacles, path: SprayPath, aims: _Aims, state: _State,
          max_step: float) -> bool:
    """One hole of each run of holes that growing left, from the nearest reachable point's
    posture: the least tilt that fits, the posture nearest its neighbour's, stepping at most
    ``max_step`` of a range from it (another posture family would swing there and back), and of
    a run's holes the one whose posture is nearest. Whether any was re-aimed."""
    q, ok, _why, _pos, _dirs, _tilt = state
    chain = solver.chain
    left = np.flatnonzero((aims.slot >= 0) & ~ok)
    if left.size == 0:
        return False
    # runs of consecutive holes on one arc
    run = np.cumsum(np.concatenate([[1], (np.diff(left) != 1) | (path.arc[left[1:]] != path.arc[left[:-1]])]))
    good = np.flatnonzero(ok)
    near_all = good[np.argmin(np.abs(left[:, None] - good[None, :]), axis=1)]
    # a hole tried from the same neighbour before fails again
    fresh = aims.tried_near[aims.slot[left]] != near_all
    left, run, near_all = left[fresh], run[fresh], near_all[fresh]
    taken = False
    for level in np.unique(aims.tilt):
        if left.size == 0:
            break
        k = aims.slot[left]
        cols = np.flatnonzero(aims.tilt == level)
        fit, room = aims.fit[k][:, cols], aims.room[k][:, cols]
        # the few with the most room per hole
        rank = np.argsort(np.where(fit, -room, np.inf), axis=1)[:, :_TRIES]
        h, a = np.nonzero(np.take_along_axis(fit, rank, axis=1))
        if h.size == 0:
            continue
        c = cols[rank[h, a]]
        idx = left[h]
        seed = q[near_all[h]]
        sol, win = _solve(solver, obstacles, aims.nozzle[k[h], c], aims.d[k[h], c], seed, h, max_step)
        far = np.max(np.abs(sol - seed) / chain.range, axis=1)
        if not win.any():
            continue
        # per run: the posture nearest its neighbour's; the runs re-aimed wait for growing
        first = least_per_group(run[h], np.where(win, far, np.inf))
        first = first[win[first]]
        _take(aims, state, idx[first], c[first], sol[first])
        taken = True
        rest = ~np.isin(run, run[h[first]])
        left, run, near_all = left[rest], run[rest], near_all[rest]
    aims.tried_near[aims.slot[left]] = near_all  # every tilt tried from these neighbours
    return taken

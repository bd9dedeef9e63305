"""Re-aiming the points the boom cannot spray along the surface normal.

Next to an obstacle (the ventilation duct 0.35 m off the wall, a person) the nozzle's place 1 m
off the rock along the normal can be inside the obstacle, or the boom's links cannot hold it
clear of the cloud: those points are holes after the clearance check. Many of them can still be
sprayed from beside the obstacle, with the spray axis tilted from the normal about the same
surface point, at the same stand-off. For each hole, tilts of ``reaim_step_deg``,
2·``reaim_step_deg``, … up to ``reaim_max_tilt_deg`` (first the normal itself, from another seed)
are tried at ``reaim_azimuths`` azimuths round the normal; a candidate is kept where the nozzle
keeps ``nozzle_clearance_m`` from the cloud, the jet from the nozzle to within
``jet_clearance_m``·2 of the surface keeps ``jet_clearance_m`` from it (nothing between the
nozzle and its spot), the IK converges (least motion from the nearest reachable point's posture,
or where that leaves a link too near, the redundant solver with the clearance goal), the posture
passes the clearance check, and no joint steps more than ``reaim_max_step`` of its range from the
neighbour's posture it was solved from (another posture family would swing there and back). Per
hole the least tilt wins, and of those the posture nearest its neighbour's (continuity). The
deposition model then accounts for the tilt (rebound grows with the incidence angle), so the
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

_TRIES = 3  # candidates per hole and tilt handed to the IK: those whose nozzle keeps most clearance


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
    """Re-aim the holes of a pass (see the module docstring); points that stay holes keep their
    reason."""
    chain = solver.chain
    n = len(path)
    q = np.array(q, dtype=float, copy=True)
    ok = np.array(reachable, dtype=bool, copy=True)
    why = list(reason)
    pos, dirs = path.positions.copy(), path.directions.copy()
    tilt_deg = np.zeros(n)
    good = np.flatnonzero(ok)
    left = np.flatnonzero(~ok)
    if good.size == 0 or left.size == 0 or cfg.reaim_max_tilt_deg <= 0.0:
        return Reaimed(path, q, ok, why, tilt_deg)
    goal = obstacles.goal(chain)
    levels = np.arange(0.0, cfg.reaim_max_tilt_deg + 1e-9, cfg.reaim_step_deg)
    jet = np.arange(2.0 * cfg.jet_clearance_m, standoff + 1e-9, 0.5 * cfg.jet_clearance_m)
    for level in levels:
        if left.size == 0:
            break
        A = 1 if level == 0.0 else cfg.reaim_azimuths
        d = tilted(path.directions[left], np.radians(level), A)  # (H, A, 3)
        spot = path.surface[left][:, None]
        nozzle = spot - standoff * d
        flat = nozzle.reshape(-1, 3)
        room = np.minimum(obstacles.rock.nearest(flat)[0], obstacles.bound).reshape(len(left), A)
        # the jet, from the nozzle to jet[0] short of the spot
        beam = spot[:, :, None] - jet[None, None, :, None] * d[:, :, None]
        sight = obstacles.rock.nearest(beam.reshape(-1, 3))[0].reshape(len(left), A, -1).min(axis=2)
        fit = (room >= cfg.nozzle_clearance_m) & (sight >= cfg.jet_clearance_m)
        # the few with the most room per hole
        rank = np.argsort(np.where(fit, -room, np.inf), axis=1)[:, :_TRIES]
        h, a = np.nonzero(np.take_along_axis(fit, rank, axis=1))
        a = rank[h, a]
        if h.size == 0:
            continue
        idx = left[h]
        near = good[np.argmin(np.abs(idx[:, None] - good[None, :]), axis=1)]
        seed = q[near]
        # least motion from the neighbour's posture first (no clearance goal: its look-ups are
        # most of the cost), the clearance goal only for those whose links that leaves too near
        res = solver.polish.solve(nozzle[h, a], d[h, a], seed)
        sol = chain.clip(res.q)
        win = res.converged.copy()
        if win.any():
            win[win] = obstacles.check(chain, sol[win])[0]
        redo = np.flatnonzero(~win)
        if redo.size:
            res = solver.redundant.solve(nozzle[h[redo], a[redo]], d[h[redo], a[redo]], seed[redo],
                                         clearance=goal)
            again = res.converged.copy()
            if again.any():
                again[again] = obstacles.check(chain, chain.clip(res.q[again]))[0]
            sol[redo[again]] = chain.clip(res.q[again])
            win[redo[again]] = True
        far = np.max(np.abs(sol - seed) / chain.range, axis=1)
        # a posture of another family than its neighbour's is a long swing there and back
        win &= far <= cfg.reaim_max_step
        if not win.any():
            continue
        # per hole: the posture nearest its neighbour's
        first = least_per_group(h, np.where(win, far, np.inf))
        first = first[win[first]]
        i = idx[first]
        q[i], ok[i] = sol[first], True
        pos[i], dirs[i] = nozzle[h[first], a[first]], d[h[first], a[first]]
        tilt_deg[i] = level
        for k in i:
            why[k] = None
        left = np.setdiff1d(left, i)
    return Reaimed(replace(path, positions=pos, directions=dirs), q, ok, why, tilt_deg)


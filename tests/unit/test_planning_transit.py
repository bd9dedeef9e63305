"""Transits: the long moves of a pass, checked along their legs (the sweep report) and timed."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.planning.settings import SprayConfig
from daemon.planning.trajectory import Obstacles
from daemon.planning.transit import SweepingMove, plan_transits
from tests.unit.test_planning_scene import cube


@pytest.fixture(scope="module")
def short(cfg: Config) -> SprayConfig:
    return cfg.spray


def sweeping_moves(obst: Obstacles, chain: Chain, q: np.ndarray, ok: np.ndarray, max_step: float,
                   start: np.ndarray | None = None) -> tuple[int, list[SweepingMove]]:
    """(how many transits, the sweeping ones) of a pass."""
    transits = plan_transits(obst, chain, q, ok, max_step, 0.9, start)
    return len(transits), [t.sweep for t in transits if t.sweep is not None]


def test_a_long_move_that_would_sweep_a_link_through_an_obstacle_is_reported(
        chain: Chain, short: SprayConfig) -> None:
    """Postures A, B far from A in joint space, then one next to B. Both postures clear a block
    that the boom's head passes through half-way from A to B: that move is reported with the
    link and how deep; the short move after it is not; without the block nothing is."""
    a = chain.mid.copy()
    b = a.copy()
    b[chain.index("slew")] += 0.5 * chain.range[chain.index("slew")]
    q = np.stack([a, b, b + 0.01 * chain.range])
    head = chain.frames(0.5 * (a + b))[5, :3, 3]
    block = cube(head, 0.15, 7)
    down = np.tile([0.0, 0.0, -1.0], (len(block), 1))
    cfg = short.trajectory
    obst = Obstacles(block, down, cfg)
    assert obst.check(chain, q)[0].all()  # each posture is clear: only the move between is not
    n_long, moves = sweeping_moves(obst, chain, q, np.ones(3, dtype=bool), cfg.max_joint_step)
    assert n_long == 1 and [(m.start, m.end) for m in moves] == [(0, 1)]
    assert moves[0].closest_m < cfg.link_clearance_m and "slew 50 %" in moves[0].what
    far = Obstacles(block + 30.0, down, cfg)
    assert sweeping_moves(far, chain, q, np.ones(3, dtype=bool), cfg.max_joint_step) == (1, [])
    # a hole between them: the move is between the reachable points on either side
    n_long, moves = sweeping_moves(obst, chain, np.stack([a, a, b]), np.array([True, False, True]),
                                   cfg.max_joint_step)
    assert [(m.start, m.end) for m in moves] == [(0, 2)]


def test_a_near_full_turn_of_the_roll_is_looked_at_along_its_sweep(chain: Chain, short: SprayConfig) -> None:
    """The roll turned from −0.98π to +0.98π: the nozzle ends near where it began, but half-way it
    is across its circle, where a small block sits; the move is reported (its postures are
    counted by how far a link point can travel, not by the straight line between its ends)."""
    r = chain.index("roll")
    a, b, half = chain.mid.copy(), chain.mid.copy(), chain.mid.copy()
    a[r], b[r], half[r] = -0.98 * np.pi, 0.98 * np.pi, 0.0
    tips = chain.nozzle(np.stack([a, half]))[0]
    assert np.linalg.norm(tips[1] - tips[0]) > 0.25  # the nozzle swings out on the way
    block = cube(tips[1], 0.05, 3)
    cfg = short.trajectory
    obst = Obstacles(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), cfg)
    q = np.stack([a, b])
    tip, gap, _ = obst.margins(chain, q)
    assert (tip > cfg.link_clearance_m).all() and (gap > cfg.link_clearance_m).all()
    n_long, moves = sweeping_moves(obst, chain, q, np.ones(2, dtype=bool), cfg.max_joint_step)
    assert n_long == 1 and len(moves) == 1 and "nozzle" in moves[0].what


def test_the_approach_from_the_boom_now_is_looked_at_too(chain: Chain, short: SprayConfig) -> None:
    """With the boom's joints now given, the approach to the first point is a move like any other:
    reported (from point −1) when it would sweep the boom through the block half-way."""
    a = chain.mid.copy()
    b = a.copy()
    b[chain.index("slew")] += 0.5 * chain.range[chain.index("slew")]
    head = chain.frames(0.5 * (a + b))[5, :3, 3]
    block = cube(head, 0.15, 7)
    cfg = short.trajectory
    obst = Obstacles(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), cfg)
    q = np.stack([b, b + 0.01 * chain.range])
    assert sweeping_moves(obst, chain, q, np.ones(2, dtype=bool), cfg.max_joint_step) == (0, [])
    n_long, moves = sweeping_moves(obst, chain, q, np.ones(2, dtype=bool), cfg.max_joint_step, start=a)
    assert n_long == 1 and [(m.start, m.end) for m in moves] == [(-1, 0)]
    assert moves[0].what.startswith("the move from the boom's posture now to point 0")

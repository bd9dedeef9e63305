"""Transits: the long moves of a pass, checked along their legs (the sweep report) and timed."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.control.trajectory import rest_to_rest_s
from daemon.kinematics.chain import Chain
from daemon.planning.settings import SprayConfig
from daemon.planning.trajectory import Obstacles
from daemon.planning.transit import (
    Detours,
    SweepingMove,
    leg_clearance,
    plan_transits,
    route_transits,
    sweeping_pieces,
)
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


def _slew_through_block(chain: Chain, cfg: SprayConfig) -> tuple[np.ndarray, np.ndarray, Obstacles]:
    """Postures A and B half the slew's range apart, both clear of a block that the boom's head
    passes through half-way along the straight move."""
    a = chain.mid.copy()
    b = a.copy()
    b[chain.index("slew")] += 0.5 * chain.range[chain.index("slew")]
    head = chain.frames(0.5 * (a + b))[5, :3, 3]
    block = cube(head, 0.15, 7)
    return a, b, Obstacles(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), cfg.trajectory)


def _blind(obst: Obstacles) -> Obstacles:
    """The same obstacles with a search of no rounds (it never finds a detour)."""
    return Obstacles(obst.rock.points, obst.rock.normals, obst.cfg.model_copy(update={"detour_rounds": 0}))


def test_a_detour_goes_round_what_the_straight_move_sweeps(chain: Chain, short: SprayConfig) -> None:
    """The search finds via postures from A to B whose every straight leg keeps the link
    clearance (looked at as the check looks at any leg), and the same ones again (seeded)."""
    a, b, obst = _slew_through_block(chain, short)
    limit = short.trajectory.link_clearance_m
    assert leg_clearance(obst, chain, a[None], b[None])[0][0] < limit
    via = Detours(chain, obst).find(a, b)
    assert via is not None and len(via) >= 3
    assert np.array_equal(via[0], a) and np.array_equal(via[-1], b)
    assert (leg_clearance(obst, chain, via[:-1], via[1:])[0] >= limit).all()
    assert np.all((via >= chain.lower - 1e-12) & (via <= chain.upper + 1e-12))
    again = Detours(chain, obst).find(a, b)
    assert again is not None and np.array_equal(again, via)


def test_routed_transits_take_the_detour_and_are_timed_by_its_legs(chain: Chain, short: SprayConfig) -> None:
    a, b, obst = _slew_through_block(chain, short)
    q = np.stack([a, b, b + 0.01 * chain.range])
    ok = np.ones(3, dtype=bool)
    transits, reach, why = route_transits(Detours(chain, obst), q, ok, [None] * 3, short.trajectory.max_joint_step,
                                          0.9)
    assert reach.all() and why == [None] * 3
    (t,) = transits
    assert (t.start, t.end) == (0, 1) and t.sweep is None and len(t.q) >= 3
    assert t.closest_m >= short.trajectory.link_clearance_m
    assert np.allclose(t.seconds, rest_to_rest_s(t.q, 0.9 * chain.max_speed, 0.9 * chain.max_accel))


def test_without_a_way_round_the_next_point_is_tried_and_otherwise_all_is_given_back(
        chain: Chain, short: SprayConfig) -> None:
    """No search (no rounds): from A the move to B sweeps; B becomes a hole with the reason when
    the next point C is a short move from A; when every later point is as far, none is dropped
    and the move stays reported as sweeping."""
    a, b, obst = _slew_through_block(chain, short)
    blind = Detours(chain, _blind(obst))
    step = short.trajectory.max_joint_step
    q = np.stack([a, b, a + 0.01 * chain.range])
    transits, reach, why = route_transits(blind, q, np.ones(3, dtype=bool), [None] * 3, step, 0.9)
    assert list(reach) == [True, False, True] and transits == []
    assert why[1] is not None and why[1].startswith("transit: the move from point 0 to point 1")
    q = np.stack([a, b, b + 0.01 * chain.range, b + 0.02 * chain.range])
    transits, reach, why = route_transits(blind, q, np.ones(4, dtype=bool), [None] * 4, step, 0.9)
    assert reach.all() and why == [None] * 4
    assert [(t.start, t.end) for t in transits] == [(0, 1)] and transits[0].sweep is not None


def test_a_hole_the_spline_crosses_through_an_obstacle_is_found(chain: Chain, short: SprayConfig) -> None:
    """A short slew (8 % of its range: no transit) across a hole, with a block where the head is
    half-way: the executed spline's pieces at the hole are found sweeping; without the block,
    none is."""
    from daemon.planning.timing import pass_trajectory, time_path

    s = chain.index("slew")
    a = chain.mid.copy()
    b = a.copy()
    b[s] += 0.08 * chain.range[s]
    q = np.stack([a, a, 0.5 * (a + b), b, b])
    q[2] = np.nan  # the hole
    ok = ~np.isnan(q[:, 0])
    pos = np.column_stack([0.1 * np.arange(5), np.zeros((5, 2))])
    cfg = short.trajectory
    tm = time_path(pos, q, np.full(5, 0.3), chain.max_speed, chain.max_accel, short.timing)
    traj, where = pass_trajectory(pos, tm.times, q, [])
    head = chain.frames(np.asarray(traj.spline(0.5 * (tm.times[1] + tm.times[3]))))[5, :3, 3]
    block = cube(head, 0.15, 7)
    obst = Obstacles(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), cfg)
    assert obst.check(chain, q[ok])[0].all()  # the points themselves are clear
    found = sweeping_pieces(obst, chain, traj, where, ok, [])
    assert {(m.start, m.end) for m in found} & {(1, 2), (2, 3)}
    assert all(m.closest_m < cfg.link_clearance_m for m in found)
    far = Obstacles(block + 30.0, np.tile([0.0, 0.0, -1.0], (len(block), 1)), cfg)
    assert sweeping_pieces(far, chain, traj, where, ok, []) == []
    # pieces remembered by their shape: the same answer, and a second look needs no look-up
    seen: dict[bytes, np.ndarray] = {}
    assert sweeping_pieces(obst, chain, traj, where, ok, [], seen) == found and seen
    fresh = Obstacles(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), cfg)
    looked: list[int] = []
    original = fresh._look_up
    fresh._look_up = lambda c, qq: looked.append(len(qq)) or original(c, qq)  # type: ignore[method-assign]
    assert sweeping_pieces(fresh, chain, traj, where, ok, [], seen) == found
    assert sum(looked) <= len(traj.q)  # the knots only (to pick the short pieces), no piece's postures


def test_the_approach_never_costs_points(chain: Chain, short: SprayConfig) -> None:
    """No search: the approach from A to the first point B sweeps, and B stays reachable (the
    spray job plans its own approach from wherever the boom then is); it is reported."""
    a, b, obst = _slew_through_block(chain, short)
    q = np.stack([b, b + 0.01 * chain.range, b + 0.02 * chain.range])
    transits, reach, why = route_transits(Detours(chain, _blind(obst)), q, np.ones(3, dtype=bool), [None] * 3,
                                          short.trajectory.max_joint_step, 0.9, start=a)
    assert reach.all() and why == [None] * 3
    assert [(t.start, t.end) for t in transits] == [(-1, 0)] and transits[0].sweep is not None


def test_every_posture_of_a_leg_is_looked_at(chain: Chain, short: SprayConfig) -> None:
    """One rock point with its normal up, 0.3 m above the nozzle tip at the middle posture of a
    slew: only the postures near the middle lie behind it; the leg is found sweeping (a bubble
    certification from the clear postures either side had passed it)."""
    a, b, _ = _slew_through_block(chain, short)
    above = chain.nozzle(0.5 * (a + b))[0] + np.array([0.0, 0.0, 0.3])
    obst = Obstacles(above[None], np.array([[0.0, 0.0, 1.0]]), short.trajectory)
    assert leg_clearance(obst, chain, a[None], b[None])[0][0] < short.trajectory.link_clearance_m


def test_no_detour_starts_from_a_posture_inside_the_clearance(chain: Chain, short: SprayConfig) -> None:
    """From the posture half-way, whose head is in the block, no leg can be clear: the search
    says so without growing a tree (its rounds would all fail)."""
    a, b, obst = _slew_through_block(chain, short)
    det = Detours(chain, obst)
    calls: list[int] = []
    original = det._search
    det._search = lambda qa, qb, share: calls.append(1) or original(qa, qb, share)  # type: ignore[method-assign]
    assert det.find(0.5 * (a + b), b) is None and calls == []

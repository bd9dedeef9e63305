"""One posture branch along each arc (daemon/planning/branches.py): a reconfiguration mid-arc is
taken out where the postures on one side of it can be carried across."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.solve import IKSolver
from daemon.planning.branches import one_branch
from daemon.planning.plan import Plan, plan_spray
from daemon.planning.settings import SprayConfig
from daemon.planning.sources import surface_from_truth
from daemon.planning.trajectory import Obstacles
from tests.unit.test_planning_scene import cube, spray, world


@pytest.fixture(scope="module")
def short(cfg: Config) -> SprayConfig:
    return spray(cfg.spray, target={"start_ahead_m": 11.0, "length_m": 0.6},
                 path={"point_spacing_m": 0.2}, trajectory={"clearance": False})


@pytest.fixture(scope="module")
def plan(cfg: Config, chain: Chain, short: SprayConfig) -> Plan:
    w = world(cfg, rough=True)
    assert w.truth is not None
    return plan_spray(surface_from_truth(w.truth, (5.0, 15.0), 0.04), IKSolver(chain, cfg.machine.ik), short)


def _flipped_tail(plan: Plan, solver: IKSolver) -> tuple[np.ndarray, np.ndarray]:
    """The plan's joints with the second half of its longest arc on another posture of the
    redundant boom (the swing turned 0.5 rad and the other joints put the nozzle back, then the
    rest of the half solved in order from there: the same nozzle places), and that arc's
    reachable points."""
    chain = solver.chain
    arcs = [np.flatnonzero((plan.path.arc == a) & plan.reachable) for a in np.unique(plan.path.arc[plan.path.arc >= 0])]
    r = max(arcs, key=len)
    tail = r[len(r) // 2:]
    P, D = plan.path.positions[tail], plan.path.directions[tail]
    q = plan.joints.q.copy()
    seed = q[tail[:1]].copy()
    seed[0, chain.names.index("swing")] += 0.5
    first = solver.polish.solve(P[:1], D[:1], chain.clip(seed))
    assert first.converged.all()
    qs, m = solver.redundant.solve_chain(P, D, chain.clip(first.q[0]))
    assert m == len(tail)
    q[tail] = chain.clip(qs)
    return q, r


def test_a_reconfiguration_mid_arc_is_taken_out(plan: Plan, chain: Chain, cfg: Config, short: SprayConfig) -> None:
    """Half an arc moved to another posture (the nozzle where it was): one jump of more than
    max_joint_step inside the arc. one_branch carries one side across it: no step inside
    the arc exceeds max_joint_step, every posture is still on its target, the other points keep
    their joints."""
    solver = IKSolver(chain, cfg.machine.ik)
    q, r = _flipped_tail(plan, solver)
    step = short.trajectory.max_joint_step
    tip, axis = chain.nozzle(q[r])
    assert np.max(np.linalg.norm(tip - plan.path.positions[r], axis=1)) < 1e-3
    before = np.max(np.abs(np.diff(q[r], axis=0)) / chain.range, axis=1)
    assert np.count_nonzero(before > step) == 1
    n = len(plan.path)
    out = one_branch(solver, None, plan.path.arc, plan.path.positions, plan.path.directions, q,
                     plan.reachable, step, np.full(n, 0.3), chain.max_speed)
    assert out.removed == 1 and out.left == 0
    after = np.max(np.abs(np.diff(out.q[r], axis=0)) / chain.range, axis=1)
    assert after.max() <= step
    tip, axis = chain.nozzle(out.q[r])
    assert np.max(np.linalg.norm(tip - plan.path.positions[r], axis=1)) < 0.01
    assert np.min(np.sum(axis * plan.path.directions[r], axis=1)) > np.cos(np.radians(1.0))
    others = np.setdiff1d(np.flatnonzero(plan.reachable), r)
    np.testing.assert_array_equal(out.q[others], q[others])


def test_a_jump_no_side_can_be_carried_across_stays(plan: Plan, chain: Chain, cfg: Config,
                                                     short: SprayConfig) -> None:
    """The same jump, with the cloud round every nozzle place of the arc: no carried posture
    passes the clearance check, so the joints stay as they were and the jump is counted left."""
    solver = IKSolver(chain, cfg.machine.ik)
    q, r = _flipped_tail(plan, solver)
    tc = short.trajectory.model_copy(update={"clearance": True})
    block = cube(plan.path.positions[r], 0.05, 3)
    obst = Obstacles(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), tc)
    n = len(plan.path)
    out = one_branch(solver, obst, plan.path.arc, plan.path.positions, plan.path.directions, q,
                     plan.reachable, tc.max_joint_step, np.full(n, 0.3), chain.max_speed)
    assert out.removed == 0 and out.left == 1
    np.testing.assert_array_equal(out.q, q)

"""Re-aiming the holes (daemon/planning/aim.py): a point whose nozzle place along the normal is
inside an obstacle is sprayed from beside it, its axis tilted about the same spot."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.solve import IKSolver
from daemon.planning.aim import reaim, tilted
from daemon.planning.plan import Plan, plan_spray
from daemon.planning.settings import SprayConfig, TrajectoryConfig
from daemon.planning.sources import surface_from_truth
from daemon.planning.surface import TargetSurface
from daemon.planning.trajectory import Obstacles
from tests.unit.test_planning_scene import cube, spray, world


@pytest.fixture(scope="module")
def short(cfg: Config) -> SprayConfig:
    return spray(cfg.spray, target={"start_ahead_m": 11.0, "length_m": 0.6},
                 path={"point_spacing_m": 0.2}, trajectory={"clearance": False})


@pytest.fixture(scope="module")
def surface(cfg: Config) -> TargetSurface:
    w = world(cfg, rough=True)
    assert w.truth is not None
    return surface_from_truth(w.truth, (5.0, 15.0), 0.04)


@pytest.fixture(scope="module")
def plan(surface: TargetSurface, chain: Chain, cfg: Config, short: SprayConfig) -> Plan:
    return plan_spray(surface, IKSolver(chain, cfg.machine.ik), short)


def _with_block(surface: TargetSurface, block: np.ndarray, tc: TrajectoryConfig) -> Obstacles:
    """The surface's clearance cloud with a block of points (normals down) added."""
    cloud, normals = surface.clearance_cloud()
    return Obstacles(np.vstack([cloud, block]), np.vstack([normals, np.tile([0.0, 0.0, -1.0], (len(block), 1))]), tc)


def _in_block(plan: Plan, holes: Sequence[int] | np.ndarray) -> list[str | None]:
    """The plan's reasons, the holes' said to be in the block."""
    inside = {int(i) for i in np.atleast_1d(holes)}
    return ["clearance: the nozzle is in the block" if i in inside else r for i, r in enumerate(plan.reason)]


def test_tilted_axes_are_unit_at_the_tilt_and_spread_round_the_axis() -> None:
    d = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.6, 0.0, 0.8]])
    t = tilted(d, np.radians(20.0), 8)
    assert t.shape == (3, 8, 3)
    np.testing.assert_allclose(np.linalg.norm(t, axis=2), 1.0)
    np.testing.assert_allclose(np.degrees(np.arccos(np.sum(t * d[:, None], axis=2))), 20.0)
    # opposite azimuths lean to opposite sides
    np.testing.assert_allclose(t[:, 0] + t[:, 4], 2.0 * np.cos(np.radians(20.0)) * d, atol=1e-12)


@pytest.mark.parametrize(("max_tilt", "max_step"), [(30.0, 0.3), (0.0, 0.3), (30.0, 1e-3)])
def test_a_point_whose_nozzle_place_is_in_an_obstacle_is_sprayed_from_beside_it(
        plan: Plan, surface: TargetSurface, chain: Chain, cfg: Config, short: SprayConfig,
        max_tilt: float, max_step: float) -> None:
    """A block round the nozzle places of three points: they are holes; re-aimed, they are
    reachable with the axis tilted (by a tried step), the nozzle at the stand-off from the same
    spot along the new axis, the jet and the nozzle clear of the block, the posture passing the
    check and on its target. With re-aiming off (0°), or no posture allowed to step from its
    neighbour's, nothing changes."""
    tc = short.trajectory.model_copy(update={"clearance": True, "reaim_max_tilt_deg": max_tilt,
                                             "reaim_max_step": max_step})
    P, D, S, q = plan.path.positions, plan.path.directions, plan.path.surface, plan.joints.q
    ok = plan.reachable.copy()
    holes = np.flatnonzero(ok)[[20, 21, 22]]
    block = cube(P[holes], 0.15, 7)
    obst = _with_block(surface, block, tc)
    assert not obst.check(chain, q[holes])[0].any()
    ok[holes] = False
    reason = _in_block(plan, holes)
    solver = IKSolver(chain, cfg.machine.ik)
    out = reaim(solver, obst, plan.path, q, ok, reason, tc, plan.standoff_m)
    others = np.setdiff1d(np.arange(len(P)), holes)
    np.testing.assert_array_equal(out.q[others], q[others])
    np.testing.assert_array_equal(out.path.positions[others], P[others])
    if max_tilt == 0.0:
        assert not out.reachable[holes].any() and out.reason[holes[0]] == reason[holes[0]]
        return
    if max_step < 0.01:
        # aims lean clear of the block, but no posture may step to one: the reason says so
        assert not out.reachable[holes].any()
        why = out.reason[holes[0]]
        assert why is not None and why.startswith(str(reason[holes[0]]) + "; re-aimed up to 30°: ")
        assert "aims are clear, no posture reaches one" in why
        return
    fixed = holes[out.reachable[holes]]
    assert len(fixed) >= 2
    tilt = out.tilt_deg[fixed]
    assert np.all(tilt > 0) and np.all(tilt <= max_tilt) and np.allclose(tilt % tc.reaim_step_deg, 0.0)
    newd, newp = out.path.directions[fixed], out.path.positions[fixed]
    np.testing.assert_allclose(np.degrees(np.arccos(np.clip(np.sum(newd * D[fixed], axis=1), -1, 1))), tilt,
                               atol=1e-6)
    np.testing.assert_allclose(newp, S[fixed] - plan.standoff_m * newd, atol=1e-9)
    beam = S[fixed][:, None] - np.linspace(2 * tc.jet_clearance_m, plan.standoff_m, 50)[None, :, None] * newd[:, None]
    assert np.min(np.linalg.norm(beam.reshape(-1, 1, 3) - block[None], axis=2)) >= tc.jet_clearance_m - 0.01
    assert obst.check(chain, out.q[fixed])[0].all()
    tip, axis = chain.nozzle(out.q[fixed])
    assert np.max(np.linalg.norm(tip - newp, axis=1)) < 0.01
    assert np.min(np.sum(axis * newd, axis=1)) > np.cos(np.radians(1.0))
    assert all(out.reason[i] is None for i in fixed)


def test_a_run_of_holes_is_re_aimed_gradually_from_its_ends(
        plan: Plan, surface: TargetSurface, chain: Chain, cfg: Config, short: SprayConfig) -> None:
    """A block round the nozzle places of six points in a row: re-aimed, the run is filled in
    order from a reachable point beside it, each hole from the posture before it, so inside the
    run no joint steps more than max_joint_step of its range (no long move, which would stop the
    spray; re-aiming each hole on its own from its nearest reachable point stepped up to 0.28 of
    a range here). Only onto the run's ends may the aim swing, by at most reaim_max_step."""
    tc = short.trajectory.model_copy(update={"clearance": True})
    P, q = plan.path.positions, plan.joints.q
    ok = plan.reachable.copy()
    run = np.flatnonzero(ok)[20:26]
    assert np.all(np.diff(run) == 1) and len(set(plan.path.arc[run[0] - 1:run[-1] + 2])) == 1
    block = cube(P[run], 0.1, 7)
    obst = _with_block(surface, block, tc)
    assert not obst.check(chain, q[run])[0].any()
    ok[run] = False
    reason = _in_block(plan, run)
    out = reaim(IKSolver(chain, cfg.machine.ik), obst, plan.path, q, ok, reason, tc, plan.standoff_m)
    assert out.reachable[run].all() and np.all(out.tilt_deg[run] > 0)
    span = np.arange(run[0] - 1, run[-1] + 2)
    steps = np.max(np.abs(np.diff(out.q[span], axis=0)) / chain.range, axis=1)
    assert steps[1:-1].max() <= tc.max_joint_step, steps
    assert steps.max() <= tc.reaim_max_step, steps
    assert obst.check(chain, out.q[run])[0].all()


def test_a_hole_no_aim_leans_clear_of_says_so(plan: Plan, surface: TargetSurface, chain: Chain,
                                             cfg: Config, short: SprayConfig) -> None:
    """A block so large round a point's spot that every aim within the tilt limit has its nozzle
    or its jet in it: the point stays a hole, and its reason says that no aim is clear."""
    tc = short.trajectory.model_copy(update={"clearance": True})
    P, S, q = plan.path.positions, plan.path.surface, plan.joints.q
    ok = plan.reachable.copy()
    hole = int(np.flatnonzero(ok)[20])
    block = cube((P[hole] + S[hole]) / 2.0, 0.6, 13)
    obst = _with_block(surface, block, tc)
    ok[hole] = False
    reason = _in_block(plan, [hole])
    out = reaim(IKSolver(chain, cfg.machine.ik), obst, plan.path, q, ok, reason, tc, plan.standoff_m)
    assert not out.reachable[hole]
    assert out.reason[hole] == ("clearance: the nozzle is in the block; re-aimed up to 30°: no aim keeps "
                                "the nozzle 0.3 m and the jet 0.15 m from the cloud")

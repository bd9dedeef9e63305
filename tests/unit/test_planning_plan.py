"""The planner end to end on a short generated section: coverage, stand-off on the true rock,
predicted layer, continuity, limits, holes with reasons, deficits only, bad input, the JSON."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.solve import IKSolver
from daemon.planning.deposition import deposit, sample_path
from daemon.planning.plan import Plan, Required, plan_spray
from daemon.planning.report import plan_json, plan_summary
from daemon.planning.settings import SprayConfig
from daemon.planning.sources import surface_from_truth
from daemon.planning.surface import PlanningError, TargetSurface
from drivers.lidar.scan import LABEL
from drivers.sim.world import World
from tests.unit.test_planning_scene import bridge_spy, cube, spray, world


@pytest.fixture(scope="module")
def solver(chain: Chain, cfg: Config) -> IKSolver:
    return IKSolver(chain, cfg.machine.ik)


@pytest.fixture(scope="module")
def rough(cfg: Config) -> World:
    return world(cfg, rough=True)


@pytest.fixture(scope="module")
def short(cfg: Config) -> SprayConfig:
    """A 0.6 m section 11 m ahead, points 0.2 m apart to keep the test quick. The clearance check
    is off here: which postures the kinematics picks for the redundant boom (not always clear of
    the rock) is not the planner's to test; a test below checks that the check makes holes."""
    return spray(cfg.spray, target={"start_ahead_m": 11.0, "length_m": 0.6},
                 path={"point_spacing_m": 0.2}, trajectory={"clearance": False})


@pytest.fixture(scope="module")
def surface(rough: World) -> TargetSurface:
    assert rough.truth is not None
    return surface_from_truth(rough.truth, (5.0, 15.0), 0.04)


@pytest.fixture(scope="module")
def plan(surface: TargetSurface, solver: IKSolver, short: SprayConfig) -> Plan:
    return plan_spray(surface, solver, short)


def _standoff(w: World, pos: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    rock = w.labels == LABEL["surface"]
    scene.add_triangles(o3d.core.Tensor(w.vertices), o3d.core.Tensor(w.triangles[rock].astype(np.uint32)))
    rays = o3d.core.Tensor(np.hstack([pos, dirs]).astype(np.float32))
    return scene.cast_rays(rays)["t_hit"].numpy()


def test_plan_covers_the_section_with_an_even_layer(plan: Plan, short: SprayConfig) -> None:
    assert plan.reachable.mean() >= 0.99
    st = plan.stats
    assert st.covered >= 0.99
    assert abs(st.mean_mm - short.target.thickness_mm) <= 0.05 * short.target.thickness_mm
    assert st.cv <= 0.10
    assert st.area_m2 == pytest.approx(0.6 * 21.5, rel=0.1)  # 0.6 m of a 21 m lining arc
    assert plan.passes == 2 and plan.schedule.layer_per_pass_mm <= 50.0


def test_nozzle_stands_off_the_true_rock_along_its_axis(plan: Plan, rough: World) -> None:
    t = _standoff(rough, plan.path.positions, plan.path.directions)
    assert np.all(np.abs(t - 1.0) <= 0.02)


def test_joints_reach_every_point_continuously_within_limits(plan: Plan, chain: Chain,
                                                             short: SprayConfig) -> None:
    q = plan.joints.q
    p, _x = chain.nozzle(q)
    assert np.max(np.linalg.norm(p - plan.path.positions, axis=1)) < 1e-5
    assert np.all(chain.within_limits(q))
    assert np.max(plan.joints.max_step / chain.range) <= short.trajectory.max_joint_step
    assert plan.timing.speed_ratio <= 1.0 and plan.timing.accel_ratio <= 1.0


def test_passes_alternate_direction_and_continue_in_time(plan: Plan) -> None:
    p0, _, _, _, _, _, t0 = plan.pass_points(0)
    p1, _, _, _, _, _, t1 = plan.pass_points(1)
    assert np.allclose(p1[0], p0[-1]) and np.allclose(p1[-1], p0[0])
    assert t1[0] == pytest.approx(t0[-1]) and np.all(np.diff(np.concatenate([t0, t1[1:]])) > 0)


def test_one_arc_as_plain_arrays_for_a_tracking_experiment(plan: Plan) -> None:
    pos, dirs, t = plan.arc_path(0, 1)
    assert pos.shape == dirs.shape and pos.shape[1] == 3 and t.shape == (len(pos),)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert np.allclose(pos, plan.path.arcs[1].positions)
    with pytest.raises(PlanningError, match="no arc 99"):
        plan.arc_path(0, 99)


def test_json_has_exactly_the_documented_fields(plan: Plan, chain: Chain) -> None:
    doc = plan_json(plan, {"point": [0, 0, 0], "direction": [1, 0, 0]}, "plan.png", {"ik": 1.0})
    assert set(doc) == {"axis", "passes", "coverage", "thickness", "transits", "timings_s"}
    assert len(doc["transits"]) == len(plan.transits)
    for t, row in zip(plan.transits, doc["transits"], strict=True):
        assert set(row) == {"from", "to", "joints", "duration_s", "closest_m", "sweeps"}
        assert (row["from"], row["to"]) == (t.start, t.end) and len(row["joints"]) == len(t.q) >= 2
    assert len(doc["passes"]) == plan.passes
    pt = doc["passes"][0]["points"][0]
    assert set(pt) == {"t", "position", "direction", "surface_point", "joints", "reachable", "reason",
                       "spray", "tilt_deg"}
    assert len(pt["joints"]) == 8 and pt["reachable"] is True and pt["reason"] is None
    assert pt["tilt_deg"] == 0.0  # nothing re-aimed without the clearance check
    assert set(doc["coverage"]) == {"target_area_m2", "covered_fraction"}
    assert set(doc["thickness"]) == {"target_mm", "predicted_mean_mm", "predicted_cv", "map"}
    assert doc["thickness"]["map"] == "plan.png"
    summary = plan_summary(plan, chain)
    assert summary["passes"] == plan.passes and 0 < summary["largest_joint_step"]["of_range"] < 1
    assert summary["sweeping_moves"] == len(plan.sweeping) <= summary["long_moves"] == plan.long_moves


def test_every_other_pass_runs_its_transits_and_spray_backwards(plan: Plan) -> None:
    """Pass 2 is pass 1 backwards: each transit from the mirrored end to the mirrored start,
    its postures reversed; the spray on the same segments, counted from the other end."""
    from daemon.planning.transit import Transit

    last = len(plan.path) - 1
    q = plan.joints.q
    via = 0.5 * (q[10] + q[14]) + 0.01
    inner = [Transit(10, 14, np.stack([q[10], via, q[14]]), np.array([1.0, 2.0]), 0.5),
             Transit(40, 41, q[40:42], np.array([3.0]), 0.4)]
    plan = replace(plan, transits=[Transit(-1, 0, q[:1].repeat(2, axis=0), np.array([1.0]), 1.0), *inner])
    back = plan.pass_transits(1)
    assert len(back) == 2
    assert [(t.start, t.end) for t in back] == [(last - t.end, last - t.start) for t in reversed(inner)]
    for f, b in zip(reversed(inner), back, strict=True):
        assert np.array_equal(b.q, f.q[::-1]) and np.array_equal(b.seconds, f.seconds[::-1])
    on, on_back = plan.pass_sprays(0), plan.pass_sprays(1)
    assert on.any() and not on[-1] and not on_back[-1]
    assert np.array_equal(on_back[:-1], on[:-1][::-1])


def test_no_spray_is_laid_along_a_transit(plan: Plan, surface: TargetSurface, short: SprayConfig,
                                          chain: Chain) -> None:
    """A transit over two points in the middle of the pass: the spray is off over its span (on
    without it), and the nozzle stops at both its ends."""
    from daemon.control.trajectory import rest_to_rest_s
    from daemon.planning.plan import lay_layer, plan_geometry, plan_schedule
    from daemon.planning.transit import Transit

    geo = plan_geometry(surface, short)
    sched = plan_schedule(geo, short, False)
    q, ok = plan.joints.q, plan.reachable
    run = np.flatnonzero(ok)
    a, b = int(run[len(run) // 2]), int(run[len(run) // 2 + 2])
    legs = np.stack([q[a], q[b]])
    tr = Transit(a, b, legs, rest_to_rest_s(legs, chain.max_speed, chain.max_accel), 1.0)
    _, _, _, free = lay_layer(geo, sched, q, ok, chain, short)
    timing, _, _, held = lay_layer(geo, sched, q, ok, chain, short, transits=[tr])
    assert free[a:b].all() and not held[a:b].any()
    assert timing.speed[a] == 0.0 and timing.speed[b] == 0.0


def _with_extra(surface: TargetSurface, extra: np.ndarray) -> TargetSurface:
    """The surface with ``extra`` as obstacles (as perception hands over its removed objects):
    kept clear of, not sprayed."""
    return TargetSurface(surface.points, surface.frame, surface.floor_depth, surface.boom_station,
                         surface.face_station, surface.normals, surface.steel, extra)


def test_the_boom_bends_around_an_obstacle_next_to_it(
        surface: TargetSurface, solver: IKSolver, short: SprayConfig, plan: Plan,
        chain: Chain) -> None:
    """Something next to the main boom's head (a pipe: an obstacle, not to be sprayed): the
    IK's clearance goal moves the boom off it while the nozzle stays on its targets."""
    elbow = chain.frames(plan.joints.q[40:43])[:, 5, :3, 3]  # the main boom's head
    extra = cube(elbow + np.array([0.0, 0.0, 0.06]), 0.02, 3)
    cfg = spray(short, trajectory={"clearance": True})
    p = plan_spray(_with_extra(surface, extra), solver, cfg)
    assert p.reachable[40:43].all()
    heads = chain.frames(p.joints.q[40:43])[:, 5, :3, 3]
    gap = np.min(np.linalg.norm(heads[:, None, :] - extra[None], axis=2), axis=1)
    assert np.all(gap > cfg.trajectory.link_clearance_m)


def test_postures_too_close_to_an_obstacle_become_holes_with_a_reason(
        surface: TargetSurface, solver: IKSolver, short: SprayConfig, plan: Plan) -> None:
    """An object in front of the nozzle where it must spray (nearer than the nozzle clearance):
    no posture along the normal helps, so with re-aiming off those points stay in the plan,
    unreachable, with the reason, and the map shows less there. With it on (the default) they
    are sprayed from beside the object, tilted about the same spots."""
    tip = plan.path.positions[40:43]
    extra = cube(tip + np.array([0.0, 0.0, 0.15]), 0.02, 3)
    aimed = plan_spray(_with_extra(surface, extra), solver, spray(short, trajectory={"clearance": True}))
    assert aimed.tilt_deg is not None and (aimed.tilt_deg[40:43] > 0).all() and aimed.reachable[40:43].all()
    np.testing.assert_array_equal(aimed.path.surface, plan.path.surface)
    normal = aimed.tilt_deg == 0
    np.testing.assert_array_equal(aimed.path.positions[normal], plan.path.positions[normal])
    # slower where tilted (more rebounds), as asked elsewhere
    assert np.all(aimed.schedule.speed[40:43] < plan.schedule.speed[40:43])
    np.testing.assert_allclose(aimed.schedule.speed[normal], plan.schedule.speed[normal])
    p = plan_spray(_with_extra(surface, extra), solver,
                   spray(short, trajectory={"clearance": True, "reaim_max_tilt_deg": 0.0}))
    # every point is either reachable or says why not
    assert all((r is None) == ok for r, ok in zip(p.reason, p.reachable, strict=True))
    assert len(p.path) == len(plan.path)
    # an obstacle is kept clear of, not sprayed: the path on the rock is the same
    np.testing.assert_array_equal(p.path.positions, plan.path.positions)
    assert not p.reachable[40:43].any()
    assert all(p.reason[i].startswith("clearance: the nozzle") for i in range(40, 43))
    assert p.stats.mean_mm < plan.stats.mean_mm


def test_deficits_only_are_sprayed(surface: TargetSurface, solver: IKSolver, short: SprayConfig,
                                   plan: Plan) -> None:
    g = plan.grid
    mm = np.full(g.radius.shape, np.nan)
    patch = (g.angles > 1.2) & (g.angles < 1.9)
    mm[:, patch] = 40.0
    p = plan_spray(surface, solver, short, required=Required(g.stations, g.angles, mm))
    _, th, _ = g.frame.coords(p.path.surface)
    from daemon.planning.surface import lining_angle
    a = lining_angle(th)
    assert a.min() > 1.2 - 0.1 and a.max() < 1.9 + 0.1  # footprint margin, no more
    assert len(p.path) < 0.5 * len(plan.path)
    assert p.passes == 1
    assert abs(p.stats.mean_mm - 40.0) <= 4.0


def test_bad_input_gets_a_clear_error(surface: TargetSurface, solver: IKSolver,
                                      short: SprayConfig) -> None:
    far = spray(short, target={"start_ahead_m": 40.0})
    with pytest.raises(PlanningError, match="no target region"):
        plan_spray(surface, solver, far)
    low = surface.select(surface.height < 0.2)
    with pytest.raises(PlanningError, match="no target region"):
        plan_spray(low, solver, spray(short, target={"min_height_m": 0.5}))
    with pytest.raises(PlanningError, match="fill_overbreak needs a design profile"):
        plan_spray(surface, solver, spray(short, target={"fill_overbreak": True}))


def test_postures_through_an_obstacle_are_solved_again_from_clear_neighbours(
        solver: IKSolver, plan: Plan, chain: Chain) -> None:
    """A block around the main boom's head at three points of an arc (its postures go through
    it): the postures nearer it than the clearance are solved again with the clearance goal from
    the nearest clear posture of the arc; none comes out less clear, those deep in the block come
    out of it, most clear it, all stay on their targets; the clear postures are left alone."""
    from daemon.kinematics.clearance import Clearance, RockCloud
    from daemon.planning.trajectory import _chunks, _clear_from_neighbours

    P, D, q = plan.path.positions, plan.path.directions, plan.joints.q
    heads = chain.frames(q[40:43])[:, 5, :3, 3]
    block = cube(heads, 0.1, 5)
    clear = Clearance(chain, RockCloud(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), 0.02, 0.5), 0.125,
                      voxel_m=0.02)
    before = clear.gap(q)
    bad = before < 0.1
    assert bad[40:43].all() and not bad.all()
    out = _clear_from_neighbours(solver, P, D, q, _chunks(plan.path.arc), clear, 0.1)
    after = clear.gap(out)
    assert np.all(after[bad] >= before[bad])
    deep = before < -0.05  # through the block, not grazing it
    assert deep.sum() >= 3 and np.all(after[deep] > 0.0)
    assert np.mean(after[bad] >= 0.1) > 0.8
    np.testing.assert_array_equal(out[~bad], q[~bad])
    tip, axis = chain.nozzle(out[bad])
    assert np.max(np.linalg.norm(tip - P[bad], axis=1)) < 0.01
    assert np.min(np.sum(axis * D[bad], axis=1)) > np.cos(np.radians(1.0))


def test_each_cells_predicted_thickness_does_not_depend_on_the_other_cells(plan: Plan,
                                                                          short: SprayConfig
                                                                          ) -> None:
    # the map is deposited in parts (on two threads): a cell's thickness must be the same
    # whichever cells it is computed with
    dep = short.deposition
    samples = sample_path(plan.path.positions, plan.path.directions, plan.timing.dt,
                          plan.path.spraying, dep)
    cells, normals, _ = plan.grid.cells(plan.mask)
    whole = deposit(samples, cells, normals, dep, plan.standoff_m)
    assert np.count_nonzero(whole) > 0.9 * len(cells)
    cut = len(cells) // 3
    parts = [deposit(samples, cells[sel], normals[sel], dep, plan.standoff_m)
             for sel in (slice(0, cut), slice(cut, None))]
    assert np.allclose(np.concatenate(parts), whole, rtol=1e-12, atol=0.0)
    assert np.array_equal(deposit(samples, cells[:1], normals[:1], dep, plan.standoff_m),
                          whole[:1])


def test_obstacles_that_are_not_finite_points_are_refused(surface: TargetSurface) -> None:
    for bad, match in ((np.array([[1.0, 2.0, np.nan]]), "NaN or infinite"), (np.ones((4, 2)), "must be")):
        with pytest.raises(PlanningError, match=match):
            TargetSurface(surface.points, surface.frame, surface.floor_depth, surface.boom_station,
                          surface.face_station, surface.normals, surface.steel, bad)


def test_the_configured_bridge_reaches_the_surface_grid(surface: TargetSurface, short: SprayConfig,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """[path] bridge_m is what the planner's surface grid is built with (not its default)."""
    import daemon.planning.plan as planning

    seen = bridge_spy(monkeypatch, planning)
    planning.plan_geometry(surface, spray(short, path={"bridge_m": 0.37}))
    assert seen == [0.37]


def test_an_arc_left_with_a_jump_is_solved_again_from_its_far_end(
        surface: TargetSurface, short: SprayConfig, chain: Chain, cfg: Config,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Every arc but the template goes to the path solver (the batch is made to fail), whose
    first answer for each is given a jump half-way; the solve from the arc's far end has none
    and is taken instead: no arc keeps the jump."""
    from daemon.kinematics.solve import PathResult
    from daemon.planning.plan import plan_geometry
    from daemon.planning.trajectory import _chunks, solve_joints

    geo = plan_geometry(surface, short)
    solver = IKSolver(chain, cfg.machine.ik)
    real_polish, real_path = solver.polish.solve, solver.solve_path
    calls: list[int] = []

    def failing_polish(P, D, seeds, *a, **k):  # type: ignore[no-untyped-def]
        res = real_polish(P, D, seeds, *a, **k)
        return replace(res, converged=np.zeros_like(res.converged)) if len(P) > 30 else res

    def jumpy_path(P, D, *a, **k):  # type: ignore[no-untyped-def]
        res = real_path(P, D, *a, **k)
        calls.append(len(P))
        if len(calls) % 2 == 0 and len(calls) > 1:  # each arc's first answer (the template is call 1)
            q = res.q.copy()
            q[len(q) // 2:, chain.index("roll")] += 0.5 * chain.range[chain.index("roll")]
            return PathResult(q, res.reachable, res.reason, res.max_step, res.conditioning)
        return res

    monkeypatch.setattr(solver.polish, "solve", failing_polish)
    monkeypatch.setattr(solver, "solve_path", jumpy_path)
    jp = solve_joints(solver, geo.path, geo.grid.frame, short.trajectory)
    arcs = _chunks(geo.path.arc)
    assert len(calls) >= 3  # the template, then a first answer and a re-solve per arc
    for c in arcs:
        good = c[~np.isnan(jp.q[c, 0])]
        step = np.max(np.abs(np.diff(jp.q[good], axis=0)) / chain.range) if len(good) > 1 else 0.0
        assert step < 0.4  # the injected jump (half the roll's range) is gone

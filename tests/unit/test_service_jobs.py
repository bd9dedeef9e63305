"""The spray job on the control loop (simulated machine, simulated clock): approach, hold and
passes in order, pause between and within segments, abort with a controlled stop, the tracking
report; and a plan's passes turned into trajectories through their reachable points only."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest

from daemon.config import Config
from daemon.control.trajectory import JointTrajectory, rest_to_rest_s
from daemon.kinematics.chain import F64, Chain
from daemon.planning.trajectory import Obstacles
from daemon.planning.transit import Detours, Transit, leg_clearance
from daemon.service.jobs import JobError, SprayProgram, SprayRun, drift_m
from tests.unit.test_planning_scene import cube
from tests.unit.test_service_loop import Rig


def _program(chain: Chain, q0: F64) -> SprayProgram:
    """Two short passes back and forth on the slew (1.5° each way, 2 s)."""
    q1 = q0.copy()
    q1[0] += np.radians(1.5)
    there = JointTrajectory.through([0.0, 2.0], np.stack([q0, q1]))
    back = JointTrajectory.through([0.0, 2.0], np.stack([q1, q0]))
    return SprayProgram([there, back], [1.0, 1.0], [2, 2], 4)


@pytest.fixture
def rig(cfg: Config, chain: Chain) -> Rig:
    r = Rig(cfg, chain)
    r.run(20)
    return r


def _spray(rig: Rig, cfg: Config, chain: Chain) -> SprayRun:
    assert rig.loop.last is not None and rig.loop.last.measured is not None
    q = rig.loop.last.measured.q
    start = q.copy()
    start[1] += np.radians(0.5)  # a short approach
    run = SprayRun("j", "p", _program(chain, start), chain, q, cfg.daemon.jobs, cfg.control.executor)
    rig.loop.start_motion(run)
    return run


def test_a_job_runs_its_segments_in_order_and_reports_each_pass(rig: Rig, cfg: Config, chain: Chain) -> None:
    run = _spray(rig, cfg, chain)
    seen: list[str] = []
    fractions: list[float] = []
    for _ in range(3000):
        rig.run(1)
        if not seen or seen[-1] != run.segment.name:
            seen.append(run.segment.name)
        fractions.append(run.progress()["fraction"])
        if run.finished:
            break
    assert seen == ["approach", "settle", "pass 1/2", "pass 2/2"]
    assert run.outcome == "done" and rig.ended == [(run, "done")] and not rig.latch.latched
    assert np.all(np.diff(fractions) >= 0) and fractions[-1] == 1.0
    rep = run.report()
    assert [p["name"] for p in rep["passes"]] == ["pass 1/2", "pass 2/2"]
    assert all(p["ticks"] > 100 for p in rep["passes"])
    assert 0 < rep["overall"]["position_error_mm"]["mean"] < 50 and rep["settled"]


def _until(rig: Rig, what: str, done: Callable[[], bool], limit: int = 5000) -> None:
    """Tick until ``done()``; a clear failure, not a hang, if it never is."""
    for _ in range(limit):
        if done():
            return
        rig.run(1)
    pytest.fail(f"{what} not reached in {limit} ticks")


def test_pause_holds_the_path_and_resume_continues_it(rig: Rig, cfg: Config, chain: Chain) -> None:
    run = _spray(rig, cfg, chain)
    _until(rig, "pass 1", lambda: run.segment.name.startswith("pass 1"))
    rig.run(50)
    run.pause()
    rig.run(150)  # the 1 s stop ramp, then standing
    assert run.executor.phase == "paused"
    held = run.progress()["elapsed_s"]
    rig.run(100)
    assert run.progress()["elapsed_s"] == held and not run.finished
    run.resume()
    rig.run(3000)
    assert run.outcome == "done"


def test_a_pause_at_the_end_of_a_pass_holds_before_the_next(rig: Rig, cfg: Config, chain: Chain) -> None:
    run = _spray(rig, cfg, chain)
    _until(rig, "the last 50 ms of pass 1", lambda: run.segment.name == "pass 1/2"
           and run.executor.tau >= run.segment.trajectory.duration - 0.05)
    run.pause()
    rig.run(200)
    assert run.segment.name == "pass 1/2" and run.executor.phase == "paused" and not run.finished
    run.resume()
    _until(rig, "pass 2", lambda: run.segment.name == "pass 2/2", limit=500)
    assert not rig.latch.latched


def test_abort_ends_the_job_after_a_controlled_stop(rig: Rig, cfg: Config, chain: Chain) -> None:
    run = _spray(rig, cfg, chain)
    rig.run(30)
    run.abort()
    assert run.executor.phase == "stopping"
    rig.run(200)
    assert run.outcome == "aborted" and rig.ended == [(run, "aborted")]
    assert rig.hw.valve_mode == "hold" and not rig.latch.latched


@dataclass
class FakePlan:
    """What SprayProgram reads of a plan: passes of (…, joints, reachable, …, times)."""

    q: F64
    ok: np.ndarray
    passes: int = 1
    times: F64 | None = None
    transits: list[Transit] = field(default_factory=list)
    obstacles: None = None

    @property
    def path(self) -> list[int]:
        return list(range(len(self.q)))

    def pass_points(self, k: int) -> tuple[object, ...]:
        base = np.arange(len(self.q), dtype=float) if self.times is None else self.times
        t = base + 10.0 * k
        q = np.where(self.ok[:, None], self.q, np.nan)
        pos = np.column_stack([0.1 * np.arange(len(self.q)), np.zeros((len(self.q), 2))])
        return pos, None, None, q, self.ok, None, t

    def pass_transits(self, k: int) -> list[Transit]:
        return self.transits

    def pass_sprays(self, k: int) -> np.ndarray:
        return np.append(self.ok[:-1] & self.ok[1:], False)


def test_a_pass_runs_through_its_reachable_points_and_straight_across_its_holes(chain: Chain) -> None:
    q = np.tile(chain.mid, (6, 1))
    q[:, 0] += np.radians(np.arange(6) * 2.0)
    ok = np.array([True, True, False, False, True, True])
    prog = SprayProgram.from_plan(FakePlan(q, ok, passes=2), chain)  # type: ignore[arg-type]
    assert prog.points == [4, 4] and prog.planned_points == 12
    traj = prog.passes[1]
    assert np.allclose(traj.times, np.arange(6.0))  # the plan's times
    assert np.allclose(traj.q[2:4], q[2:4])  # the holes' joints on the line between their neighbours
    # the spray on from point 0 to 1 and from 4 to 5 (pass 2: from 0 to 1 of its own, slowed alike)
    assert np.allclose(prog.spray[0], [[0.0, 1.0], [4.0, 5.0]])
    assert np.isfinite(traj.q).all() and prog.start == pytest.approx(q[0])
    assert all(p.limit_factor(chain) <= 1.0 + 1e-9 for p in prog.passes)


def test_a_long_move_runs_as_its_transit_without_slowing_the_pass(chain: Chain) -> None:
    """The slew turns 60° between points 2 and 3. Through one spline at the nozzle's pace the
    whole pass would be slowed for it; as a transit (at rest at both ends, the time its straight
    leg needs, which the plan's timing gives it) the pass keeps its times."""
    s = chain.index("slew")
    q = np.tile(chain.mid, (6, 1))
    q[:, s] += np.radians(np.arange(6) * 0.5)
    q[3:, s] += np.radians(60.0)
    ok = np.ones(6, dtype=bool)
    slow = SprayProgram.from_plan(FakePlan(q, ok), chain)  # type: ignore[arg-type]
    assert slow.slowdown[0] > 2.0
    legs = q[2:4]
    seconds = rest_to_rest_s(legs, chain.max_speed, chain.max_accel)
    times = np.arange(6.0)
    times[3:] += seconds.sum() - 1.0
    tr = Transit(2, 3, legs, seconds, 1.0)
    prog = SprayProgram.from_plan(FakePlan(q, ok, times=times, transits=[tr]), chain)  # type: ignore[arg-type]
    assert prog.slowdown == [1.0]
    traj = prog.passes[0]
    assert np.allclose(traj.times, times) and traj.rest[[2, 3]].all() and not traj.rest[[1, 4]].any()


def test_a_pass_with_fewer_than_two_reachable_points_cannot_be_sprayed(chain: Chain) -> None:
    q = np.tile(chain.mid, (3, 1))
    with pytest.raises(JobError, match="pass 1 has 1 reachable points"):
        SprayProgram.from_plan(FakePlan(q, np.array([False, True, False])), chain)  # type: ignore[arg-type]


def test_the_approach_from_where_the_boom_is_goes_round_what_it_would_sweep(
        chain: Chain, cfg: Config) -> None:
    """A block sits half-way along a slew from A to the plan's first point B: the approach from A
    is a detour whose every leg keeps the link clearance, and the spray job runs it leg by leg;
    from next to B it is the straight move; without a cloud nothing is checked."""
    a = chain.mid.copy()
    b = a.copy()
    b[chain.index("slew")] += 0.5 * chain.range[chain.index("slew")]
    head = chain.frames(0.5 * (a + b))[5, :3, 3]
    block = cube(head, 0.15, 7)
    obst = Obstacles(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), cfg.spray.trajectory)
    there = JointTrajectory.through([0.0, 1.0], np.stack([b, b + 0.01 * chain.range]))
    prog = SprayProgram([there], [1.0], [2], 2, obst)
    limit = cfg.spray.trajectory.link_clearance_m
    assert leg_clearance(obst, chain, a[None], b[None])[0][0] < limit
    via = prog.approach(chain, a)
    assert len(via) > 2 and np.array_equal(via[0], a) and np.allclose(via[-1], b)
    assert (leg_clearance(obst, chain, via[:-1], via[1:])[0] >= limit).all()
    run = SprayRun("j", "p", prog, chain, a, cfg.daemon.jobs, cfg.control.executor, via)
    approach = run.segments[0].trajectory
    assert np.allclose(approach.q, via) and approach.rest.all()
    near = b - 0.01 * chain.range
    assert np.array_equal(prog.approach(chain, near), np.stack([near, b]))
    assert len(SprayProgram([there], [1.0], [2], 2).approach(chain, a)) == 2


def test_an_approach_with_no_clear_way_is_refused_with_what_it_would_sweep(
        chain: Chain, cfg: Config, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same block, and the search finds nothing: the job is refused, saying what the straight
    approach would sweep and what to do."""
    a = chain.mid.copy()
    b = a.copy()
    b[chain.index("slew")] += 0.5 * chain.range[chain.index("slew")]
    block = cube(chain.frames(0.5 * (a + b))[5, :3, 3], 0.15, 7)
    obst = Obstacles(block, np.tile([0.0, 0.0, -1.0], (len(block), 1)), cfg.spray.trajectory)
    there = JointTrajectory.through([0.0, 1.0], np.stack([b, b + 0.01 * chain.range]))
    prog = SprayProgram([there], [1.0], [2], 2, obst)
    monkeypatch.setattr(Detours, "find", lambda self, qa, qb: None)
    with pytest.raises(JobError, match=r"the move from the boom's posture now to the plan's first point "
                                       r"would sweep .* no clear way round was found; move the boom clear"):
        prog.approach(chain, a)


def test_drift_is_how_far_a_link_moved_not_a_share_of_a_range(chain: Chain, cfg: Config) -> None:
    """1 % of the slew's range moves the boom's far end by about a quarter of a metre: far more
    than the 25 mm a checked move may start away from its plan; a tenth of a millimetre of
    telescope is well within it."""
    q = chain.mid.copy()
    slewed = q.copy()
    slewed[chain.index("slew")] += 0.01 * chain.range[chain.index("slew")]
    assert drift_m(chain, slewed, q) > 0.2 > cfg.daemon.jobs.approach_drift_m
    crept = q.copy()
    crept[chain.index("tele1")] += 1e-4
    assert drift_m(chain, crept, q) == pytest.approx(1e-4, abs=1e-9)
    assert drift_m(chain, q, q) == 0.0


def test_the_spray_is_on_only_inside_a_pass_window_while_the_path_runs(rig: Rig, cfg: Config,
                                                                      chain: Chain) -> None:
    """Pass 1 sprays from 0.5 s to 1.5 s of its 2 s, pass 2 not at all: the run says so, tick by
    tick, and never during the approach, the settle or a pause."""
    assert rig.loop.last is not None and rig.loop.last.measured is not None
    q = rig.loop.last.measured.q
    prog = _program(chain, q)
    prog = SprayProgram(prog.passes, prog.slowdown, prog.points, prog.planned_points, None,
                        [np.array([[0.5, 1.5]]), np.zeros((0, 2))])
    run = SprayRun("j", "p", prog, chain, q, cfg.daemon.jobs, cfg.control.executor)
    rig.loop.start_motion(run)
    on: dict[str, list[tuple[float, bool]]] = {}
    for _ in range(3000):
        rig.run(1)
        on.setdefault(run.segment.name, []).append((run.executor.tau, run.spraying))
        if run.finished:
            break
    assert run.outcome == "done"
    assert not any(s for _, s in on["approach"] + on["settle"] + on["pass 2/2"])
    first = [(t, s) for t, s in on["pass 1/2"] if t < 2.0]
    assert any(s for _, s in first) and all(s == (0.5 <= t < 1.5) for t, s in first)

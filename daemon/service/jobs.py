"""The jobs: scan, plan and spray.

- **Scan** (worker thread): the LiDAR's scan, taken where the boom is, into the base frame by the
  estimated joints and the mount (with the zeroing correction of ``[jobs] mount_rpy_deg``), then
  perception's pipeline (:func:`perceive`). With ``[jobs] scan_poses`` the boom then moves to
  each further pose (a :class:`MoveRun`, spray off, planned clear of the first scan's cloud by
  :func:`approach_legs`) and scans again there, and the scans are merged: more of the rock seen
  (a single view leaves arch shadows).
- **Plan** (worker thread): the scan's lining through the planner (:func:`make_plan`), seeded
  with the boom's joints now; the result carries the plan file (the format ``shotcrete plan``
  writes), its summary and the :class:`SprayProgram` that executes it. Cancelled at the next
  planning step when the job is aborted.
- **Spray** (on the control loop, :class:`SprayRun`): a move to the plan's first point, a
  closed-loop hold there, then each pass, one :class:`~daemon.control.executor.Executor` at a
  time, through the loop's estimator and controller (``control_step``). Pause, resume and abort
  act on the running executor (a controlled stop along the path); the nozzle's pose from the
  estimated joints is compared with the planned pose every tick, and the passes' errors make the
  tracking part of the job's report.

A pass is executed through its reachable points only (its holes keep their place in the plan
file, with their reason); its joint trajectory is slowed uniformly where the spline through them
would exceed a joint's limits, and the slowdown is reported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from daemon.config import Config
from daemon.control.estimator import JointState
from daemon.control.executor import Executor
from daemon.control.identify import OnlineGain
from daemon.control.lockstep import control_step
from daemon.control.pid import JointController, Reference
from daemon.control.settings import ExecutorConfig
from daemon.control.trajectory import JointTrajectory
from daemon.kinematics.chain import F64, Chain
from daemon.kinematics.geometry import angle_between
from daemon.kinematics.solve import IKSolver
from daemon.perception import scans
from daemon.perception.design import load_design
from daemon.perception.pipeline import ScanResult
from daemon.planning.plan import Plan, plan_spray
from daemon.planning.report import plan_json, plan_summary
from daemon.planning.settings import SprayConfig
from daemon.planning.sources import surface_from_scan
from daemon.planning.surface import PlanningError
from daemon.planning.timing import pass_trajectory
from daemon.planning.trajectory import Obstacles
from daemon.planning.transit import Detours, plan_transits
from daemon.service.settings import JobsConfig
from drivers.lidar.scan import Scan

# the planner's steps in the order plan_spray reports them (for the progress bar)
PLAN_STEPS = ("grid", "slicing", "path", "schedule", "obstacles", "ik", "clearance", "aim", "branches", "routing",
              "timing", "deposition")


class JobError(ValueError):
    """A job that cannot run or complete; the message says why."""


class Cancelled(Exception):
    """The job was aborted while it ran."""


def perceive(cfg: Config, chain: Chain, taken: list[Scan], q: list[F64]) -> ScanResult:
    """Scans in the LiDAR's frame, each taken with the boom at its joints in ``q``, through
    perception (more than one: merged, :func:`daemon.perception.scans.perceive`)."""
    design = load_design(cfg.perception.design, cfg.directory)
    return scans.perceive([s.points for s in taken], cfg.perception, design, chain,
                          cfg.machine.lidar_mount, q, cfg.daemon.jobs.mount_rpy_deg)


def scan_obstacles(cfg: Config, result: ScanResult) -> Obstacles:
    """What a move of the boom keeps clear of, from a scan: its surface and solid objects, as
    the planner's clearance check sees them."""
    return Obstacles.of_surface(surface_from_scan(result), cfg.spray.trajectory)


def drift_m(chain: Chain, q: F64, q_checked: F64) -> float:
    """How far (m) the boom's links are from where a checked move starts: the largest
    displacement of a D-H frame origin between the postures (a point along a link moves no
    farther than the farther of its two origins)."""
    o = chain.frames(np.stack([q, q_checked]))[:, :, :3, 3]
    return float(np.max(np.linalg.norm(o[0] - o[1], axis=1)))


def approach_legs(chain: Chain, obstacles: Obstacles | None, q_from: F64, q_to: F64, target: str,
                  cloud: str) -> F64:
    """Postures (K ≥ 2, n) for a move from ``q_from`` to ``q_to`` (``target``, for the message)
    with the spray off: the straight move where it is clear of ``obstacles`` (or there are none
    to check), otherwise a detour round what it would sweep (:class:`Detours`); a
    :class:`JobError` says what it would sweep (in ``cloud``) where no clear way is found."""
    moves = plan_transits(obstacles, chain, q_to[None], np.ones(1, dtype=bool), -1.0, 1.0, q_from)
    sweep = moves[0].sweep if moves else None
    if sweep is None or obstacles is None:
        return np.stack([q_from, q_to])
    via = Detours(chain, obstacles).find(q_from, q_to)
    if via is None:
        raise JobError(f"the move from the boom's posture now to {target} would sweep {sweep.swept} "
                       f"({cloud}), and no clear way round was found; move the boom clear first")
    return via


@dataclass(frozen=True)
class SprayProgram:
    """What a spray job executes: one joint trajectory per pass (from its first reachable point
    to its last, its transits as rest-to-rest legs), the slowdown each needed to keep the joint
    limits, the points it runs / the plan has, and the plan's obstacles (the approach from
    wherever the boom is when the job starts is checked against them)."""

    passes: list[JointTrajectory]
    slowdown: list[float]
    points: list[int]
    planned_points: int
    obstacles: Obstacles | None = None
    # per pass: the intervals (W, 2) of its trajectory's time with the spray on
    spray: list[F64] = field(default_factory=list)

    def approach(self, chain: Chain, q_now: F64) -> F64:
        """The postures (K ≥ 2, n) of the approach from ``q_now`` to the first point
        (:func:`approach_legs` on the plan's cloud)."""
        return approach_legs(chain, self.obstacles, q_now, self.start, "the plan's first point",
                             "the plan's cloud")

    @property
    def start(self) -> F64:
        return self.passes[0].position(0.0)

    @property
    def duration(self) -> float:
        return float(sum(p.duration for p in self.passes))

    @classmethod
    def from_plan(cls, plan: Plan, chain: Chain) -> SprayProgram:
        passes, slowdown, points, windows = [], [], [], []
        for k in range(plan.passes):
            pos, _, _, q, ok, _, t = plan.pass_points(k)
            if ok.sum() < 2:
                raise JobError(f"pass {k + 1} has {int(ok.sum())} reachable points: nothing to spray")
            traj, factor = pass_trajectory(pos, t, q, plan.pass_transits(k))[0].within_limits(chain)
            passes.append(traj)
            slowdown.append(factor)
            points.append(int(ok.sum()))
            # the spray's on-times in the pass trajectory's own clock (from its first reachable point)
            on = np.flatnonzero(plan.pass_sprays(k)[:-1])
            t0 = t[np.flatnonzero(ok)[0]]
            windows.append(factor * np.column_stack([t[on] - t0, t[on + 1] - t0]))
        return cls(passes, slowdown, points, len(plan.path) * plan.passes, plan.obstacles, windows)


@dataclass
class PlanResult:
    """A finished plan job: the plan, its file document and summary, and its program."""

    plan: Plan
    doc: dict[str, Any]
    summary: dict[str, Any]
    program: SprayProgram


def make_plan(cfg: Config, chain: Chain, result: ScanResult, q_now: F64, spray: SprayConfig,
              progress: Callable[[str, float], None], cancelled: Callable[[], bool],
              clock: Callable[[], float]) -> PlanResult:
    """Plan the spraying of the scanned section in front of the boom (worker thread)."""
    timings: dict[str, float] = {}
    last = [clock()]

    def step(name: str) -> None:
        now = clock()
        timings[name] = now - last[0]
        last[0] = now
        if cancelled():
            raise Cancelled(f"planning aborted after step '{name}'")
        done = PLAN_STEPS.index(name) + 1 if name in PLAN_STEPS else 0
        progress(name, done / (len(PLAN_STEPS) + 1))

    try:
        surface = surface_from_scan(result)
        plan = plan_spray(surface, IKSolver(chain, cfg.machine.ik), spray, q_now, None,
                          result.design.shape_radius, step)
        program = SprayProgram.from_plan(plan, chain)
    except PlanningError as exc:
        raise JobError(str(exc)) from None
    timings["planning"] = sum(timings.values())
    doc = plan_json(plan, result.to_json()["axis"], "", timings)
    return PlanResult(plan, doc, plan_summary(plan, chain), program)


@dataclass
class ErrorStats:
    """Nozzle position (mm) and spray-axis angle (°) errors against the plan, accumulated."""

    count: int = 0
    pos_sum: float = 0.0
    pos_max: float = 0.0
    ang_sum: float = 0.0
    ang_max: float = 0.0

    def add(self, pos_mm: float, ang_deg: float) -> None:
        self.count += 1
        self.pos_sum += pos_mm
        self.pos_max = max(self.pos_max, pos_mm)
        self.ang_sum += ang_deg
        self.ang_max = max(self.ang_max, ang_deg)

    @classmethod
    def merged(cls, parts: list[ErrorStats]) -> ErrorStats:
        return cls(sum(p.count for p in parts), sum(p.pos_sum for p in parts),
                   max((p.pos_max for p in parts), default=0.0), sum(p.ang_sum for p in parts),
                   max((p.ang_max for p in parts), default=0.0))

    def to_json(self) -> dict[str, Any]:
        n = max(self.count, 1)
        return {"ticks": self.count,
                "position_error_mm": {"mean": round(self.pos_sum / n, 2), "max": round(self.pos_max, 2)},
                "angle_error_deg": {"mean": round(self.ang_sum / n, 3), "max": round(self.ang_max, 3)}}


@dataclass
class Segment:
    name: str
    trajectory: JointTrajectory
    is_pass: bool
    stats: ErrorStats = field(default_factory=ErrorStats)
    spray: F64 | None = None  # (W, 2) intervals of the trajectory's time with the spray on

    def spraying(self, tau: float) -> bool:
        """Whether the spray is on at trajectory time ``tau``."""
        if self.spray is None or len(self.spray) == 0:
            return False
        k = int(np.searchsorted(self.spray[:, 0], tau, side="right")) - 1
        return k >= 0 and tau < self.spray[k, 1]


class SegmentRun:
    """Segments of joint motion on the control loop, one :class:`Executor` at a time, each
    starting on the tick the last one ends (so a pause always finds a running executor and stops
    the boom along the path), the last held closed-loop until settled. The nozzle's pose from
    the estimated joints is compared with the reference every tick; the errors along the
    segments marked ``is_pass`` are kept."""

    def __init__(self, job_id: str, segments: list[Segment], chain: Chain, jobs: JobsConfig,
                 executor: ExecutorConfig):
        self.id = job_id
        self.chain = chain
        self.jobs = jobs
        self.executor_cfg = executor
        self.segments = segments
        self.index = 0
        self.executor = Executor(segments[0].trajectory, executor, (chain.lower, chain.upper))
        self.executor.start()
        self.settling_s = 0.0
        self.settled = True
        self.outcome: str | None = None
        self.position_error_mm: float | None = None
        self.angle_error_deg: float | None = None

    # ------------------------------------------------------------------ loop side
    @property
    def finished(self) -> bool:
        return self.outcome is not None

    @property
    def segment(self) -> Segment:
        return self.segments[self.index]

    def tick(self, dt: float, measured: JointState, controller: JointController,
             online: OnlineGain | None) -> tuple[Reference, F64]:
        ex = self.executor
        ref, u = control_step(controller, ex, measured, dt, online)
        (tip, axis), (tip_ref, axis_ref) = (self.chain.nozzle(measured.q), self.chain.nozzle(ref.q))
        pos = float(np.linalg.norm(tip - tip_ref)) * 1000.0
        ang = float(np.degrees(angle_between(axis, axis_ref)))
        self.position_error_mm, self.angle_error_deg = pos, ang
        if self.segment.is_pass and ex.phase in ("running", "pausing", "resuming"):
            self.segment.stats.add(pos, ang)
        self._advance(dt)
        return ref, u

    def _advance(self, dt: float) -> None:
        ex = self.executor
        last = self.index == len(self.segments) - 1
        if ex.phase == "aborted":
            self.outcome = "aborted"
        elif last and ex.phase == "done":
            self.outcome = "done"
        elif last and ex.phase == "settling":
            self.settling_s += dt
            if self.settling_s > self.jobs.settle_timeout_s:
                self.settled = False
                self.outcome = "done"
        elif not last and ex.phase in ("settling", "done"):
            self.index += 1
            self.executor = Executor(self.segment.trajectory, self.executor_cfg, (self.chain.lower, self.chain.upper))
            self.executor.start()

    def fault(self) -> None:
        self.executor.fault()
        self.outcome = "fault"

    # ------------------------------------------------------------------ operator side
    def pause(self) -> None:
        ex = self.executor
        if ex.phase in ("running", "resuming"):
            ex.pause()

    def resume(self) -> None:
        ex = self.executor
        if ex.phase in ("paused", "pausing"):
            ex.resume()

    def abort(self) -> None:
        self.executor.abort()

    @property
    def spraying(self) -> bool:
        """Whether the spray should be on now: inside a pass's spray window while its executor
        runs the path (not while it pauses, stops or holds)."""
        ex = self.executor
        return ex.phase == "running" and self.segment.spraying(ex.tau)

    def progress(self) -> dict[str, Any]:
        total = sum(s.trajectory.duration for s in self.segments)
        done = sum(s.trajectory.duration for s in self.segments[: self.index]) + self.executor.tau
        return {"phase": self.segment.name, "executor": self.executor.phase, "spraying": self.spraying,
                "fraction": round(min(done / total, 1.0), 4) if total > 0 else 1.0,
                "elapsed_s": round(done, 1), "remaining_s": round(max(total - done, 0.0), 1),
                "segment": self.index + 1, "segments": len(self.segments)}


class MoveRun(SegmentRun):
    """A move of the boom with the spray off (the scan job's move to another scan pose): straight
    legs from rest to rest through the postures ``legs`` (K ≥ 2, n; planned clear of the cloud,
    :func:`approach_legs`), held until settled."""

    def __init__(self, job_id: str, legs: F64, chain: Chain, jobs: JobsConfig, executor: ExecutorConfig):
        super().__init__(job_id, [Segment("move", JointTrajectory.legs(chain, legs, jobs.approach_slowdown),
                                          False)], chain, jobs, executor)


class SprayRun(SegmentRun):
    """A spray job on the control loop: approach, hold, passes (see the module docstring)."""

    def __init__(self, job_id: str, plan_id: str, program: SprayProgram, chain: Chain,
                 q_now: F64, jobs: JobsConfig, executor: ExecutorConfig, approach: F64 | None = None):
        """``approach``: postures (K, n) from near ``q_now`` to the program's start, run as
        straight legs from rest to rest (:meth:`SprayProgram.approach`); default the straight
        move."""
        self.plan_id = plan_id
        self.program = program
        start = program.start
        legs = np.stack([q_now, start]) if approach is None else np.vstack([q_now, approach[1:]])
        segs = [Segment("approach", JointTrajectory.legs(chain, legs, jobs.approach_slowdown), False)]
        if jobs.settle_s > 0:
            segs.append(Segment("settle", JointTrajectory.through([0.0, jobs.settle_s], [start, start]), False))
        n = len(program.passes)
        on: list[F64 | None] = list(program.spray) or [None] * n
        segs += [Segment(f"pass {k + 1}/{n}", traj, True, spray=on[k]) for k, traj in enumerate(program.passes)]
        super().__init__(job_id, segs, chain, jobs, executor)

    def report(self) -> dict[str, Any]:
        """The tracking part of the job's report: per pass and over all passes."""
        passes = [s for s in self.segments if s.is_pass]
        total = ErrorStats.merged([s.stats for s in passes])
        return {"measured_on": "the estimated joints (FK) against the planned joints, every tick "
                               "along the passes",
                "overall": total.to_json(),
                "passes": [{"name": s.name, **s.stats.to_json()} for s in passes],
                "slowdown": [round(f, 3) for f in self.program.slowdown],
                "points": self.program.points, "planned_points": self.program.planned_points,
                "settled": self.settled}

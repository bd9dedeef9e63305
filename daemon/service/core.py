"""The service: the hardware, the control loop, the state machine, the fault latch, the jobs, the
store, the event log and the 3D view, composed; and the operations the API offers on them.

The control loop ticks in its own thread (daemon/service/loop.py); the API's handlers run on the
asyncio event loop's thread. Every operation here that touches the machine's state holds the
loop's lock, so it runs between two ticks, never during one (a command waits at most one tick,
and nothing slow happens under the lock). Scans and plans run in worker threads on immutable
inputs (``asyncio.to_thread``; their progress is written back as plain attributes); their results
are applied under the lock, and only if the job is still the current one. Disk writes go to one
I/O thread, in order. The E-stop trips the latch inside the request that asks for it: the valves
are safe before the response is sent.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import itertools
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Concatenate, ParamSpec, TypeVar

import numpy as np
from pydantic import ValidationError

from daemon.config import Config, format_validation_error
from daemon.kinematics.chain import F64, Chain
from daemon.kinematics.solve import IKSolver
from daemon.perception.pipeline import PART_LINING, ScanResult
from daemon.planning.plan import warm_planner
from daemon.planning.settings import SprayConfig, TargetConfig
from daemon.planning.trajectory import Obstacles
from daemon.service.events import Event, EventLog, Level
from daemon.service.faults import AckRefused, Fault, FaultLatch
from daemon.service.hardware import Hardware, SimHardware
from daemon.service.jobs import (
    Cancelled,
    JobError,
    MoveRun,
    PlanResult,
    SprayRun,
    approach_legs,
    drift_m,
    make_plan,
    perceive,
    scan_obstacles,
)
from daemon.service.loop import ControlLoop, Motion, tracking_error
from daemon.service.machine import Command, Machine, Refused
from daemon.service.store import Store, data_dir
from daemon.service.view import ViewFactory, ViewFeed, scene_view

T = TypeVar("T")
P = ParamSpec("P")
R = TypeVar("R")




def locked(method: Callable[Concatenate[Service, P], R]) -> Callable[Concatenate[Service, P], R]:
    """Run a Service method holding the control loop's lock (so never during a tick)."""

    @functools.wraps(method)
    def wrapper(self: Service, *args: P.args, **kwargs: P.kwargs) -> R:
        with self.lock:
            return method(self, *args, **kwargs)

    return wrapper


class InvalidRequest(ValueError):
    """A request whose values cannot be used (the API answers 422)."""


class Unavailable(Exception):
    """The daemon is starting or shutting down (the API answers 503)."""


@dataclass
class Job:
    """A running job: its id and kind, when it started (wall clock), its step and progress."""

    id: str
    kind: str
    started: float
    step: str = "starting"
    fraction: float = 0.0
    cancel: threading.Event = field(default_factory=threading.Event)

    def progress(self, step: str, fraction: float) -> None:
        """Called from the job's worker thread (attribute writes are atomic)."""
        self.step, self.fraction = step, fraction


@dataclass(frozen=True)
class ScanRecord:
    id: str
    result: ScanResult
    joints: F64
    time: float
    points_in: int


@dataclass(frozen=True)
class PlanRecord:
    id: str
    scan_id: str
    result: PlanResult
    path: Path
    time: float
    target: dict[str, Any]


def _round(values: F64, chain: Chain) -> list[float]:
    shown = np.where(chain.prismatic, values, np.degrees(values))
    return [round(float(v), 4 if p else 3) for v, p in zip(shown, chain.prismatic, strict=True)]


class Service:
    """The daemon's machine side. ``start()`` / ``make_safe()`` / ``stop()`` are its lifecycle."""

    def __init__(self, cfg: Config, hardware: Hardware | None = None,
                 view_factory: ViewFactory | None = scene_view,
                 wall: Callable[[], float] = time.time):
        self.cfg = cfg
        self.chain = Chain.from_config(cfg.machine)
        self.hw = hardware if hardware is not None else SimHardware(self.chain, cfg)
        self.wall = wall
        self.events = EventLog(cfg.daemon.store.events_kept, wall)
        self.latch = FaultLatch()
        self.machine = Machine()
        self.loop = ControlLoop(self.chain, cfg, self.hw, self.latch, self._motion_ended)
        self.lock = self.loop.lock
        self.latch.on_trip("state", self._tripped)
        self.view = ViewFeed(self.events)
        self.view_factory = view_factory
        self.store: Store | None = None
        self._io = ThreadPoolExecutor(1, thread_name_prefix="shotcrete-io")
        self._ids = itertools.count(1)
        self.job: Job | None = None
        self.scan: ScanRecord | None = None
        self.plan: PlanRecord | None = None
        self.run: SprayRun | None = None
        self.move: MoveRun | None = None  # the scan job's move to a further scan pose
        self.reports: list[dict[str, Any]] = []
        self._started: dict[str, float] = {}
        self.closing = False
        self.started = False
        self._tasks: set[asyncio.Task[Any]] = set()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        """Store, hardware, loop, view; then idle (or the latch from before a restart)."""
        root = data_dir(self.cfg)
        self.store = await self._in_io(Store, root)
        store = self.store
        def keep(ev: Event) -> None:
            self._io.submit(store.append_event, ev.to_json())

        self.events.subscribe(keep)
        self.reports = await self._in_io(store.recent_reports, 50)
        restored = await self._in_io(store.load_latch)
        # the planner's compiled kernels (IK, deposition) are loaded before the control loop runs:
        # loading them (or, after an install, compiling) holds the interpreter for up to seconds
        t0 = time.monotonic()
        try:
            await asyncio.to_thread(warm_planner, IKSolver(self.chain, self.cfg.machine.ik),
                                    self.cfg.spray.deposition)
            self.events.add("info", "state", f"planner's compiled IK, geometry and deposition kernels ready in "
                            f"{time.monotonic() - t0:.1f} s (compiled on the first start after an "
                            "install, then loaded from their cache)")
        except Exception as exc:  # the planner loads them on first use instead
            self.events.add("warning", "state", f"planner's compiled kernels not loaded at start-up "
                            f"({type(exc).__name__}: {exc}); the first plan will load them")
        with self.lock:
            self.hw.configure()
            self.hw.activate()
        self._thread = threading.Thread(target=self.loop.run, name="control-loop", daemon=True)
        self._thread.start()
        dc = self.cfg.daemon
        if dc.view.enabled and self.view_factory is not None:
            await self.view.start(self.view_factory, self.chain, dc.view.host, dc.view.port)
            if self.view.view is not None:
                self._spawn(self._feed_view())
        with self.lock:
            self.machine.apply("started")
            self.started = True
            self.events.add("info", "state", f"started on the {self.hw.backend} machine; data in {root}")
            for f in restored:
                self.latch.trip(Fault(str(f["code"]), f"{f['message']} (latched before the restart)",
                                      time.monotonic()))

    async def make_safe(self, reason: str) -> None:
        """Stop taking commands, stop any motion at once and make every valve safe."""
        with self.lock:
            self.closing = True
            if self.job is not None:
                self.job.cancel.set()
            self.loop.halt("shutdown")
            self.hw.deactivate()
            self.events.add("info", "state", f"{reason}: valves safe")

    async def stop(self) -> None:
        """After :meth:`make_safe`: the loop, the view, the jobs' threads and the I/O thread."""
        if not self.closing:
            await self.make_safe("stopping")
        self.loop.stop()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join)
        for task in list(self._tasks):
            task.cancel()
        for task in list(self._tasks):
            with contextlib.suppress(asyncio.CancelledError):
                await task
        await self.view.stop()
        self.events.add("info", "state", "stopped")
        await asyncio.get_running_loop().run_in_executor(None, self._io.shutdown, True)

    def _spawn(self, coro: Any) -> None:
        task = asyncio.create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _in_io(self, fn: Callable[..., T], *args: Any) -> T:
        return await asyncio.get_running_loop().run_in_executor(self._io, fn, *args)

    # ------------------------------------------------------------------ what the loop reports
    def _tripped(self, fault: Fault) -> None:
        self.machine.apply("estop" if fault.estop else "fault")
        self.events.add("error", "fault", fault.message)
        self._save_latch()

    def _save_latch(self) -> None:
        if self.store is not None:
            faults = [{"code": f.code, "message": f.message} for f in self.latch.faults]
            self._io.submit(self.store.save_latch, faults)

    def _motion_ended(self, motion: Motion, outcome: str) -> None:
        if isinstance(motion, MoveRun):
            # the scan job's move: the job goes on (or fails) on its own; an abort's stop is over
            if self.machine.state in ("scanning", "stopping", "fault", "estop"):
                self.machine.apply("move_done")
            return
        run = self.run
        self.run = None
        if run is None or run is not motion:
            return
        self.machine.apply("spray_done")
        if self.job is not None and self.job.id == run.id:
            self.job = None
        report = self._spray_report(run, outcome)
        self.reports.insert(0, report)
        del self.reports[50:]
        if self.store is not None:
            self._io.submit(self.store.write_report, run.id, report)
        level: Level = "info" if outcome == "done" else "warning"
        tr = report["tracking"]["overall"]
        self.events.add(level, "job", f"spray job {run.id} {outcome}: nozzle error mean "
                        f"{tr['position_error_mm']['mean']} mm, max {tr['position_error_mm']['max']} mm")

    def _spray_report(self, run: SprayRun, outcome: str) -> dict[str, Any]:
        plan = self.plan if self.plan is not None and self.plan.id == run.plan_id else None
        started = self._started.pop(run.id, None)
        return {"id": run.id, "kind": "spray", "outcome": outcome, "plan_id": run.plan_id,
                "plan_file": str(plan.path) if plan else None,
                "started": started, "ended": self.wall(), "progress": run.progress(),
                "tracking": run.report(),
                "thickness": {"source": "predicted by the plan's deposition model",
                              **{k: plan.result.summary.get(k) for k in (
                                  "predicted_mean_mm", "predicted_cv", "within_tolerance",
                                  "covered_fraction", "m3_per_m")}} if plan else None,
                "plan_summary": plan.result.summary if plan else None}

    async def _feed_view(self) -> None:
        period = 1.0 / self.cfg.daemon.view.pose_hz
        while True:
            await asyncio.sleep(period)
            with self.lock:
                rec, run = self.loop.last, self.run
                errors = (run.position_error_mm, run.angle_error_deg) if run else (None, None)
            if rec is None or rec.measured is None:
                continue
            q_ref = rec.reference.q if rec.reference is not None else None
            self.view.pose(rec.measured.q, q_ref, *errors)

    # ------------------------------------------------------------------ commands
    def _guard(self, cmd: Command) -> None:
        if self.closing or not self.started:
            raise Unavailable("the daemon is " + ("shutting down" if self.closing else "starting"))
        self.machine.check(cmd)

    def _joints_now(self, what: str) -> F64:
        rec = self.loop.last
        if rec is None or rec.measured is None:
            raise Refused(f"cannot {what}: the boom's joint state is not known (check the sensors)")
        return rec.measured.q.copy()

    def _new_job(self, kind: str) -> Job:
        stamp = datetime.fromtimestamp(self.wall(), UTC).strftime("%Y%m%d-%H%M%S")
        job = Job(f"{stamp}-{next(self._ids):03d}-{kind}", kind, self.wall())
        self.job = job
        return job

    def _current(self, job: Job) -> bool:
        return self.job is job and not job.cancel.is_set()

    @locked
    def start_scan(self) -> Job:
        self._guard("scan")
        q = self._joints_now("scan")
        capture = self.hw.lidar_capture()
        self.machine.apply("scan")
        job = self._new_job("scan")
        self.events.add("info", "job", f"scan {job.id} started")
        self._spawn(self._scan_job(job, capture, q))
        return job

    async def _scan_job(self, job: Job, capture: Callable[[], Any], q: F64) -> None:
        error: Exception | None = None
        poses = self.cfg.daemon.jobs.scan_poses
        steps = 2 + 3 * len(poses)
        try:
            job.progress("capturing", 0.5 / steps)
            taken, where = [await asyncio.to_thread(capture)], [q]
            if poses:
                job.progress("perception of the first scan", 1.0 / steps)
                first = await asyncio.to_thread(perceive, self.cfg, self.chain, taken, where)
                obstacles = await asyncio.to_thread(scan_obstacles, self.cfg, first)
                for k, pose in enumerate(poses):
                    q_next, shot = await self._scan_from(job, k, pose, obstacles, (2 + 3 * k) / steps)
                    taken.append(await asyncio.to_thread(shot))
                    where.append(q_next)
            job.progress("perception", (steps - 1) / steps)
            result = await asyncio.to_thread(perceive, self.cfg, self.chain, taken, where)
        except Exception as exc:
            error = exc
        with self.lock:
            if not self._current(job):
                self.events.add("info", "job", f"scan {job.id} discarded (aborted)")
                return
            self.job = None
            if error is not None:
                self.machine.apply("scan_failed")
                self.events.add("error", "job", f"scan {job.id} failed: {error}")
                return
            points = sum(len(t) for t in taken)
            self.scan = ScanRecord(job.id, result, q, self.wall(), points)
            self.machine.apply("scan_done")
            lining = int(np.count_nonzero(result.part == PART_LINING))
            views = f" from {len(taken)} poses (merged)" if len(taken) > 1 else ""
            self.events.add("info", "job", f"scan {job.id} done: {points} points{views}, {lining} on "
                            "the lining")
            self.view.send("show_cloud", result.points)
            self.view.send("show_obstacles", np.zeros((0, 3)) if result.obstacles is None else result.obstacles)

    async def _scan_from(self, job: Job, k: int, pose: list[float], obstacles: Obstacles, at: float
                         ) -> tuple[F64, Callable[[], Any]]:
        """Move the boom to further scan pose ``k`` clear of the first scan's cloud and take the
        scan there: (the joints it was taken at, the capture to run)."""
        target = np.asarray(pose, dtype=float)  # its length and limits checked when the config loaded
        name = f"scan pose {k + 2}"
        clear, why = obstacles.check(self.chain, target[None])
        if not clear[0]:
            raise JobError(f"{name} itself is too near the first scan's cloud ({why[0]}); change "
                           "daemon.toml [jobs] scan_poses")
        with self.lock:
            q_now = self._joints_now("scan")
        job.progress(f"planning the move to {name}", at)
        legs = await asyncio.to_thread(approach_legs, self.chain, obstacles, q_now, target, name,
                                       "the first scan's cloud")
        with self.lock:
            if not self._current(job):
                raise Cancelled(f"scan aborted before the move to {name}")
            moved = drift_m(self.chain, self._joints_now("scan"), legs[0])
            if moved > self.cfg.daemon.jobs.approach_drift_m:
                raise JobError(f"the boom moved ({moved * 1000:.0f} mm at a link) while the move to {name} "
                               "was planned")
            move = MoveRun(job.id, legs, self.chain, self.cfg.daemon.jobs, self.cfg.control.executor)
            self.loop.start_motion(move)
            self.move = move
        job.progress(f"moving to {name}", at + 1.0 / (2 + 3 * len(self.cfg.daemon.jobs.scan_poses)))
        while not move.finished:
            await asyncio.sleep(0.05)
        with self.lock:
            self.move = None
            if move.outcome != "done" or not self._current(job):
                raise Cancelled(f"the move to {name} ended {move.outcome}")
            if not move.settled:
                raise JobError(f"the boom did not settle at {name} within "
                               f"{self.cfg.daemon.jobs.settle_timeout_s:g} s")
            return self._joints_now("scan"), self.hw.lidar_capture()

    def _spray_config(self, target: dict[str, Any]) -> SprayConfig:
        base = self.cfg.spray
        if not target:
            return base
        try:
            tc = TargetConfig.model_validate({**base.target.model_dump(), **target})
        except ValidationError as exc:
            raise InvalidRequest("; ".join(format_validation_error("target", exc))) from None
        return base.model_copy(update={"target": tc})

    @locked
    def start_plan(self, target: dict[str, Any]) -> Job:
        self._guard("plan")
        spray = self._spray_config(target)
        scan = self.scan
        if scan is None:
            raise Refused("cannot plan: there is no scan yet; scan first (POST /api/jobs/scan)")
        q = self._joints_now("plan")
        self.machine.apply("plan")
        job = self._new_job("plan")
        self.events.add("info", "job", f"plan {job.id} started from scan {scan.id}")
        self._spawn(self._plan_job(job, scan, q, spray, target))
        return job

    async def _plan_job(self, job: Job, scan: ScanRecord, q: F64, spray: SprayConfig,
                        target: dict[str, Any]) -> None:
        error: Exception | None = None
        try:
            result = await asyncio.to_thread(make_plan, self.cfg, self.chain, scan.result, q, spray,
                                             job.progress, job.cancel.is_set, time.perf_counter)
            assert self.store is not None
            path = await self._in_io(self.store.write_plan, job.id, result.doc)
        except Exception as exc:
            error = exc
        with self.lock:
            if not self._current(job) or isinstance(error, Cancelled):
                self.events.add("info", "job", f"plan {job.id} discarded (aborted)")
                return
            self.job = None
            if error is not None:
                self.machine.apply("plan_failed")
                self.events.add("error", "job", f"plan {job.id} failed: {error}")
                return
            self.plan = PlanRecord(job.id, scan.id, result, path, self.wall(), target)
            self.machine.apply("plan_done")
            s = result.summary
            self.events.add("info", "job", f"plan {job.id} ready: {s['arcs']} arcs, {s['passes']} "
                            f"passes, {s['duration_s']} s, {round(100 * (s['reachable'] or 0), 1)} % "
                            f"reachable; {path}")
            p = result.plan
            if p.sweeping:
                worst = min(p.sweeping, key=lambda m: m.closest_m)
                self.events.add("warning", "job", f"plan {job.id}: {len(p.sweeping)} of its "
                                f"{p.long_moves} transits (long moves, spray off) would sweep the boom "
                                f"within the link clearance of the cloud on the way and no clear way "
                                f"round was found; the worst: {worst.what}. Watch the boom there")
            self.view.send("show_path", p.path.positions, p.path.directions, p.reachable)
            shown = p.mask & np.isfinite(p.predicted_mm)
            self.view.send("show_thickness", p.grid.position[shown], p.predicted_mm[shown])

    @locked
    def _spray_request(self, plan_id: str | None) -> tuple[PlanRecord, F64]:
        self._guard("spray")
        plan = self.plan
        if plan is None or not self.machine.has_plan:
            raise Refused("cannot spray: no plan is loaded; plan first (POST /api/jobs/plan)")
        if plan_id is not None and plan_id != plan.id:
            raise Refused(f"cannot spray: plan {plan_id} is not the loaded plan ({plan.id})")
        return plan, self._joints_now("spray")

    async def start_spray(self, plan_id: str | None) -> Job:
        """Start spraying the loaded plan. The approach from where the boom is to the plan's
        first point is checked against the plan's cloud, with a detour round what the straight
        move would sweep, on a worker thread (not holding the control loop's lock: a search can
        take longer than a tick)."""
        plan, q = self._spray_request(plan_id)
        try:
            approach = await asyncio.to_thread(plan.result.program.approach, self.chain, q)
        except JobError as exc:
            raise Refused(f"cannot spray: {exc}") from None
        return self._start_spray(plan, approach)

    @locked
    def _start_spray(self, plan: PlanRecord, approach: F64) -> Job:
        self._guard("spray")
        if self.plan is not plan or not self.machine.has_plan:
            raise Refused("cannot spray: the loaded plan changed while its approach was checked")
        q = self._joints_now("spray")
        moved = drift_m(self.chain, q, approach[0])
        if moved > self.cfg.daemon.jobs.approach_drift_m:
            raise Refused(f"cannot spray: the boom moved ({moved * 1000:.0f} mm at a link) while its "
                          "approach was checked; try again with the boom still")
        job = self._new_job("spray")
        run = SprayRun(job.id, plan.id, plan.result.program, self.chain, q, self.cfg.daemon.jobs,
                       self.cfg.control.executor, approach)
        self.loop.start_motion(run)
        self.run = run
        self._started[job.id] = self.wall()
        self.machine.apply("spray")
        detour = f" (approach round an obstacle, {len(approach) - 2} via postures)" if len(approach) > 2 else ""
        self.events.add("info", "job", f"spray job {job.id} started: plan {plan.id}, "
                        f"{run.progress()['remaining_s']} s{detour}")
        return job

    @locked
    def pause(self) -> None:
        self._guard("pause")
        assert self.run is not None
        self.run.pause()
        self.machine.apply("pause")
        self.events.add("info", "job", "paused (slowing to a stop along the path)")

    @locked
    def resume(self) -> None:
        self._guard("resume")
        assert self.run is not None
        self.run.resume()
        self.machine.apply("resume")
        self.events.add("info", "job", "resumed")

    @locked
    def abort(self) -> None:
        self._guard("abort")
        state = self.machine.state
        if state in ("spraying", "paused"):
            assert self.run is not None
            self.run.abort()
            self.events.add("warning", "job", "aborted: controlled stop along the path")
        elif self.job is not None:
            self.job.cancel.set()
            self.events.add("warning", "job", f"{self.job.kind} {self.job.id} aborted")
            self.job = None
        if state == "scanning" and self.move is not None and not self.move.finished:
            self.move.abort()
            self.events.add("warning", "job", "aborted while moving to a scan pose: controlled stop")
            self.machine.apply("halt")
            return
        self.machine.apply("abort")

    @locked
    def estop(self, source: str) -> None:
        """The software E-stop: never refused, not even while shutting down."""
        self.latch.trip(Fault("estop", f"software E-stop ({source})", time.monotonic()))

    @locked
    def ack(self) -> list[Fault]:
        self._guard("ack")
        try:
            cleared = self.latch.ack(self.loop.conditions)
        except AckRefused as exc:
            raise Refused(str(exc)) from None
        self.hw.set_valves("hold")  # back from disabled: idle holds the boom
        self.machine.apply("ack")
        self._save_latch()
        self.events.add("info", "fault", "acknowledged: " + "; ".join(f.message for f in cleared))
        return cleared

    # ------------------------------------------------------------------ what the API shows
    def machine_info(self) -> dict[str, Any]:
        c = self.chain
        return {"name": c.title, "backend": self.hw.backend, "rate_hz": 1.0 / self.loop.period,
                "joints": [{"name": n, "unit": "m" if p else "deg", "lower": lo, "upper": hi,
                            "max_speed": v}
                           for n, p, lo, hi, v in zip(c.names, c.prismatic, _round(c.lower, c),
                                                      _round(c.upper, c), _round(c.max_speed, c),
                                                      strict=True)]}

    def _job_json(self) -> dict[str, Any] | None:
        if self.run is not None:
            return {"id": self.run.id, "kind": "spray", "plan_id": self.run.plan_id,
                    "started": self._started.get(self.run.id), **self.run.progress()}
        job = self.job
        if job is None:
            return None
        return {"id": job.id, "kind": job.kind, "started": job.started, "phase": job.step,
                "fraction": round(job.fraction, 3)}

    @locked
    def recent_reports(self, limit: int) -> list[dict[str, Any]]:
        return self.reports[:limit]

    @locked
    def plan_json(self) -> dict[str, Any] | None:
        p = self.plan
        if p is None:
            return None
        prog = p.result.program
        return {"id": p.id, "scan_id": p.scan_id, "file": str(p.path), "created": p.time,
                "loaded": self.machine.has_plan, "target": p.target, "summary": p.result.summary,
                "execution": {"duration_s": round(prog.duration, 1), "passes": len(prog.passes),
                              "points": prog.points,
                              "slowdown": [round(f, 3) for f in prog.slowdown]}}

    @locked
    def status(self) -> dict[str, Any]:
        rec = self.loop.last
        c = self.chain
        joints: list[dict[str, Any]] = []
        if rec is not None and rec.measured is not None:
            meas = _round(rec.measured.q, c)
            plan = _round(rec.reference.q, c) if rec.reference is not None else [None] * c.n
            err = (_round(tracking_error(c, rec.reference.q, rec.measured.q), c)
                   if rec.reference is not None else [None] * c.n)
            joints = [{"name": n, "unit": "m" if pr else "deg", "measured": m, "planned": pl,
                       "error": e}
                      for n, pr, m, pl, e in zip(c.names, c.prismatic, meas, plan, err, strict=True)]
        run = self.run
        scan = self.scan
        return {
            "state": self.machine.state,
            "backend": self.hw.backend,
            "valves": self.hw.valve_mode,
            "job": self._job_json(),
            "joints": joints,
            "nozzle": {"position_error_mm": None if run is None or run.position_error_mm is None
                       else round(run.position_error_mm, 1),
                       "angle_error_deg": None if run is None or run.angle_error_deg is None
                       else round(run.angle_error_deg, 2)},
            "faults": [{"code": f.code, "message": f.message} for f in self.latch.faults],
            "conditions": dict(self.loop.conditions),
            "handler_errors": list(self.latch.handler_errors),
            "loop": {**self.loop.stats.summary(), "healthy": self.loop.healthy(time.monotonic())},
            "scan": None if scan is None else {"id": scan.id, "points": scan.points_in,
                                               "time": scan.time},
            "plan": None if self.plan is None else {"id": self.plan.id,
                                                    "loaded": self.machine.has_plan},
            "events": {"last": self.events.seq},
            "view_url": self.view.url,
        }

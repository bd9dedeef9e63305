"""The paper's tracking experiment (§5) on the simulated machine.

A path of nozzle points (right to left across the target surface, 1 m stand-off, the nozzle
normal to the surface, at spraying speed) is solved by IK into a joint trajectory and executed
on the simulated boom by the chosen controllers. At each point's planned time the nozzle's actual
pose (the plant's true state, bending included, through FK) is compared with the planned one:
position error in mm and spray-axis angle error in degrees, as in the paper's figures 9 and 10
(paper: 80 points, 36 / 79 mm, 1.45 / 2.6° on the real machine).

Sequence on the machine, as a job would run: identification probe at a posture near the path's
start (every controller gets the same probe; only the ``ff-*`` modes use what it finds), a
closed-loop move to the start, a hold, then the path.

Until the planner exists the path is an arc on a circular tunnel section (:func:`arc_path`), with
lead-in and lead-out arcs so that all measured points are at full speed; any planner output with
positions, directions and times fits :class:`TimedPath`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from daemon.config import Config
from daemon.control.estimator import Estimator
from daemon.control.executor import Executor
from daemon.control.feedforward import ModeEstimate, ValveModel
from daemon.control.identify import OnlineGain, Probe, ProbeResult, fit_probe, probe_posture
from daemon.control.lockstep import Log, SimMachine, run_executor, run_open_loop
from daemon.control.pid import JointController, joint_modes
from daemon.control.settings import ExperimentConfig, Mode
from daemon.control.trajectory import JointTrajectory, path_times
from daemon.kinematics.chain import F64, Chain
from daemon.kinematics.geometry import angle_between
from daemon.kinematics.solve import IKSolver


class ExperimentError(ValueError):
    """A path that cannot be run (unreachable points, a bad geometry)."""


@dataclass(frozen=True)
class TimedPath:
    """Nozzle targets (M, 3) and spray directions (M, 3) with their times (M,); ``measured``
    marks the points the errors are reported at (the lead-in and lead-out are not)."""

    positions: F64
    directions: F64
    times: F64
    measured: NDArray[np.bool_]


def arc_path(cfg: ExperimentConfig) -> TimedPath:
    """``points`` nozzle targets on an arc of a circular section, right (−y) to left (+y), at
    ``standoff_m`` inside the surface, pointing along its normal at it, at ``speed_m_s``; extended
    at both ends by the arcs the nozzle needs to reach that speed from rest in ``lead_s``."""
    r = cfg.radius_m - cfg.standoff_m
    if r <= 0.5:
        raise ExperimentError(f"stand-off {cfg.standoff_m} m leaves no room inside radius {cfg.radius_m} m")
    phi = np.radians(np.linspace(cfg.arc_deg[0], cfg.arc_deg[1], cfg.points))
    step = phi[1] - phi[0]
    lead = 0.5 * cfg.speed_m_s * cfg.lead_s
    k = int(np.ceil(lead / (r * step))) if lead > 0 else 0
    phis = np.concatenate([phi[0] - step * np.arange(k, 0, -1), phi, phi[-1] + step * np.arange(1, k + 1)])
    normal = np.stack([np.zeros_like(phis), -np.cos(phis), np.sin(phis)], axis=1)
    centre = np.array([cfg.distance_m, 0.0, cfg.centre_height_m])
    positions = centre + r * normal
    lead_m = k * 2 * r * np.sin(step / 2)
    times = path_times(positions, cfg.speed_m_s, lead_m, lead_m)
    measured = np.zeros(len(phis), dtype=bool)
    measured[k: k + cfg.points] = True
    return TimedPath(positions, normal, times, measured)


@dataclass(frozen=True)
class Plan:
    """The path, its joint solutions (M, n) and the joint trajectory through them; ``slowdown``:
    how much slower than planned the joint limits made it (1: as planned)."""

    path: TimedPath
    q: F64
    trajectory: JointTrajectory
    slowdown: float

    @property
    def speed_m_s(self) -> float:
        """The nozzle's speed over the measured points, as executed."""
        p = self.path.positions[self.path.measured]
        t = self.path.times[self.path.measured] * self.slowdown
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) / (t[-1] - t[0]))


def plan_path(cfg: Config, chain: Chain, path: TimedPath) -> Plan:
    """IK for every point, continuous along the path (the redundant path solver smooths its
    solutions in the null space); a trajectory within the joint limits."""
    ex = cfg.control.experiment
    solver = IKSolver(chain, cfg.machine.ik)
    res = solver.solve_path(path.positions, path.directions, mode=ex.ik_mode)
    if not res.reachable.all():
        bad = np.flatnonzero(~res.reachable)
        raise ExperimentError(f"{len(bad)} of {len(res.reachable)} path points are unreachable "
                              f"({ex.ik_mode} IK); point {bad[0]}: {res.reason[bad[0]]}")
    q = res.q
    trajectory, slowdown = JointTrajectory.through(path.times, q).within_limits(chain)
    return Plan(path, q, trajectory, slowdown)


@dataclass
class TrackResult:
    """The errors at the measured points and what they were measured on."""

    controller: str
    seed: int
    randomised: bool
    position_error_mm: F64
    angle_error_deg: F64
    speed_m_s: float
    slowdown: float
    plant: dict[str, object]
    identified: ProbeResult
    log: Log = field(repr=False)

    def summary(self) -> dict[str, Any]:
        """The experiment's JSON (issue 5)."""
        return {
            "points": len(self.position_error_mm),
            "position_error_mm": {"mean": round(float(self.position_error_mm.mean()), 3),
                                  "max": round(float(self.position_error_mm.max()), 3)},
            "angle_error_deg": {"mean": round(float(self.angle_error_deg.mean()), 4),
                                "max": round(float(self.angle_error_deg.max()), 4)},
            "controller": self.controller,
            "seed": self.seed,
        }


def nozzle_errors(chain: Chain, log: Log, plan: Plan) -> tuple[F64, F64]:
    """Position (mm) and angle (deg) errors at the measured points' planned (path) times, from
    the true link coordinates interpolated between ticks."""
    t = plan.path.times[plan.path.measured] * plan.slowdown
    if log.tau[-1] < t[-1] - 1e-9:
        raise ExperimentError(f"the run stopped at path time {log.tau[-1]:.2f} s, before the last "
                              f"point ({t[-1]:.2f} s)")
    tau, first = np.unique(log.tau, return_index=True)
    q = np.stack([np.interp(t, tau, log.q_true[first, j]) for j in range(chain.n)], axis=1)
    tip, axis = chain.nozzle(q)
    pos = np.linalg.norm(tip - plan.path.positions[plan.path.measured], axis=1) * 1000.0
    ang = np.degrees(angle_between(axis, plan.path.directions[plan.path.measured]))
    return pos, ang


def run_track(cfg: Config, chain: Chain, controller: Mode | None, seed: int, randomise: bool = False,
              plan: Plan | None = None) -> TrackResult:
    """Probe, approach, hold and track on one simulated machine (nominal, or drawn from the
    configured ranges with ``seed``); sensor noise from ``seed``. ``controller`` sets every
    joint's mode; None keeps the config's, per-joint exceptions included."""
    cc = cfg.control
    dt = 1.0 / cc.rate_hz
    plan = plan if plan is not None else plan_path(cfg, chain, arc_path(cc.experiment))
    traj = plan.trajectory
    q_start = traj.position(0.0)
    q_probe = probe_posture(chain, q_start, cc.identify.margin)
    machine = SimMachine.build(chain, cfg, q_probe, seed, randomise)
    estimator = Estimator(chain, cc.estimator)
    estimator.reset(machine.read(), q_probe)
    probe = Probe.for_posture(chain, cc.identify, q_probe)
    plog = run_open_loop(machine, estimator, probe.command, probe.duration, dt)
    prior = ValveModel.from_config(chain, cc.valves)
    found = fit_probe(probe, plog.t, plog.q_est, prior)
    modes = joint_modes(chain, cc.controller, controller)
    ff = np.array([m.startswith("ff-") for m in modes])
    valve = found.valve.where(ff, prior)
    bending = found.mode or ModeEstimate(cc.identify.fallback_mode_hz, 0.05)
    controls = JointController(chain, cc.controller, modes, valve, dt, bending if ff.any() else None)
    # to the start, then hold there
    here = estimator.state.position if estimator.state is not None else q_probe
    approach = JointTrajectory.legs(chain, np.stack([here, q_start]), cc.experiment.approach_slowdown)
    to_start = Executor(approach, cc.executor)
    to_start.start()
    run_executor(machine, estimator, controls, to_start, dt, approach.duration + 10.0)
    run_executor(machine, estimator, controls, to_start, dt, cc.experiment.settle_s, until_finished=False)
    executor = Executor(traj, cc.executor)
    executor.start()
    online = OnlineGain(cc.identify, valve, dt) if cc.identify.online and ff.any() else None
    log = run_executor(machine, estimator, controls, executor, dt, traj.duration + 10.0, online)
    pos, ang = nozzle_errors(chain, log, plan)
    return TrackResult(controller=controller or cc.controller.mode, seed=seed, randomised=randomise,
                       position_error_mm=pos, angle_error_deg=ang, speed_m_s=plan.speed_m_s,
                       slowdown=plan.slowdown, plant=machine.plant.p.describe(chain),
                       identified=found, log=log)


def plot(result: TrackResult, path: str | Path) -> Path:
    """Position and angle error per point (the paper's figures 9 and 10) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(path)
    n = np.arange(1, len(result.position_error_mm) + 1)
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    s = result.summary()
    title = (f"{result.controller}, seed {result.seed}, "
             f"{'randomised' if result.randomised else 'nominal'} plant, {result.speed_m_s:.2f} m/s")
    a.plot(n, result.position_error_mm, "o-", ms=3)
    a.set_ylabel("position error (mm)")
    a.set_title(f"{title}\nmean {s['position_error_mm']['mean']:.2f} mm, max "
                f"{s['position_error_mm']['max']:.2f} mm; mean {s['angle_error_deg']['mean']:.3f}°, "
                f"max {s['angle_error_deg']['max']:.3f}°", fontsize=9)
    b.plot(n, result.angle_error_deg, "o-", ms=3, color="C1")
    b.set_ylabel("angle error (°)")
    b.set_xlabel("trajectory point")
    for ax in (a, b):
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out

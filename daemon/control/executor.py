"""The trajectory executor: gives each joint its target every tick, reports progress, and pauses,
resumes and aborts without ever stepping a valve.

It plays a :class:`daemon.control.trajectory.JointTrajectory` on a path clock τ that advances at a
rate σ ∈ [0, 1] of real time. Running, σ = 1. Pausing and aborting ramp σ down to 0 over
``stop_time_s`` (a controlled stop *along the path*: the reference decelerates smoothly and the
controllers bring the valves back to centre with it); resuming ramps σ back up over
``resume_time_s``. After an abort the executor holds the position it stopped at. Only a fault
stops at once (``fault()``): the caller then closes the valves, the one case where a step to zero
at speed is right.

States: ``idle`` → ``running`` ⇄ ``pausing`` → ``paused`` → ``resuming`` → ``running`` …
→ ``settling`` (path over, joints converging) → ``done``; ``stopping`` → ``aborted`` from any
moving state; ``faulted`` from anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from daemon.control.pid import Reference
from daemon.control.settings import ExecutorConfig
from daemon.control.trajectory import JointTrajectory
from daemon.kinematics.chain import F64

Phase = Literal["idle", "running", "pausing", "paused", "resuming", "settling", "done",
                "stopping", "aborted", "faulted"]


class ExecutorError(RuntimeError):
    """A command that does not apply in the executor's current state."""


@dataclass(frozen=True)
class Progress:
    """phase; path_time_s / duration_s; fraction of the path done; rate σ of the path clock."""

    phase: Phase
    path_time_s: float
    duration_s: float
    fraction: float
    rate: float


class Executor:
    """One trajectory, ticked by the control loop; the state is explicit (phase, τ, σ)."""

    def __init__(self, trajectory: JointTrajectory, cfg: ExecutorConfig,
                 limits: tuple[F64, F64] | None = None):
        """``limits``: the joints' (lower, upper); the reference never leaves them (a spline
        through knots at a limit overshoots it by millimetres), and no speed is fed forward past
        them."""
        self.trajectory = trajectory
        self.cfg = cfg
        self.limits = limits
        self.phase: Phase = "idle"
        self.tau = 0.0
        self.rate = 0.0
        self.hold_q: F64 | None = None

    # ------------------------------------------------------------------ commands
    def start(self) -> None:
        if self.phase != "idle":
            raise ExecutorError(f"cannot start: the executor is {self.phase}")
        self.phase, self.rate = "running", 1.0

    def pause(self) -> None:
        if self.phase not in ("running", "resuming"):
            raise ExecutorError(f"cannot pause: the executor is {self.phase}")
        self.phase = "pausing"

    def resume(self) -> None:
        if self.phase not in ("paused", "pausing"):
            raise ExecutorError(f"cannot resume: the executor is {self.phase}")
        self.phase = "resuming"

    def abort(self) -> None:
        """Controlled stop along the path, then hold there."""
        if self.phase in ("done", "aborted", "faulted"):
            return
        self.phase = "aborted" if self.phase in ("idle", "paused", "settling") else "stopping"

    def fault(self) -> None:
        """Stop at once; the caller closes the valves."""
        self.phase = "faulted"
        self.rate = 0.0

    @property
    def active(self) -> bool:
        """Whether the controllers should be driving the valves."""
        return self.phase not in ("idle", "faulted")

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "aborted", "faulted")

    # ------------------------------------------------------------------ tick
    def tick(self, dt: float, preview_s: ArrayLike, measured_q: F64 | None = None) -> Reference:
        """Advance the path clock by dt (s) and return this tick's reference; preview_s (n,) is
        how far ahead each joint's feedforward velocity is taken. ``measured_q`` lets the
        executor see when the joints have settled at the end."""
        cfg = self.cfg
        if self.phase in ("pausing", "stopping"):
            self.rate = max(0.0, self.rate - dt / cfg.stop_time_s)
            if self.rate == 0.0:
                self.phase = "paused" if self.phase == "pausing" else "aborted"
        elif self.phase == "resuming":
            self.rate = min(1.0, self.rate + dt / cfg.resume_time_s)
            if self.rate == 1.0:
                self.phase = "running"
        traj = self.trajectory
        if self.phase in ("running", "pausing", "resuming", "stopping"):
            self.tau = min(self.tau + self.rate * dt, traj.duration)
            if self.tau >= traj.duration and self.phase == "running":
                self.phase = "settling"
        if self.phase == "settling" and measured_q is not None:
            if np.max(np.abs(measured_q - traj.position(traj.duration))) <= cfg.hold_tolerance:
                self.phase = "done"
        if self.phase in ("aborted", "faulted"):
            if self.hold_q is None:
                self.hold_q = traj.position(self.tau)
            z = np.zeros_like(self.hold_q)
            return Reference(q=self.hold_q.copy(), v=z, v_ahead=z.copy())
        q = traj.position(self.tau)
        v = traj.velocity(self.tau) * self.rate
        ahead = traj.velocity(self.tau + self.rate * np.asarray(preview_s, dtype=float)) * self.rate
        if self.limits is not None:
            lo, hi = self.limits
            at = ((q <= lo) & (v < 0)) | ((q >= hi) & (v > 0))
            q = np.clip(q, lo, hi)
            v, ahead = np.where(at, 0.0, v), np.where(at, 0.0, ahead)
        return Reference(q=q, v=v, v_ahead=ahead)

    def progress(self) -> Progress:
        d = self.trajectory.duration
        return Progress(self.phase, self.tau, d, self.tau / d if d > 0 else 1.0, self.rate)

"""The real-time control loop: a fixed-period read → estimate → check → control → write cycle,
as ros2_control's controller manager runs it, with its safety checks.

:meth:`ControlLoop.run` wakes on absolute deadlines (next = start + k·period, so it never drifts),
skips the cycles it missed instead of running them in a burst, and passes the measured period to
the hardware, the estimator and the controller. Its lateness statistics are part of the status.

:meth:`ControlLoop.tick` is one cycle and the only code that touches the valves while the machine
runs. It reads the hardware, runs the checks, estimates the joint state and, while a motion (a
spray job) is loaded, lets it compute the valve commands through the same estimator, controller,
executor and on-line identification as the lockstep runner (``control_step``). Each check is a
small object that names what it found; anything found, and any exception in the path, trips the
fault latch before a command is written, and the latch's first handler (registered here) makes
every valve safe. The conditions found on the latest tick are what an acknowledgement is judged
against (refused while one persists). The loop keeps reading while a fault is latched, so the
operator sees the boom and the checks keep judging.

The loop runs in a thread of its own, so that nothing the API or the event loop does can delay a
tick by more than the interpreter's switch interval; each tick holds :attr:`ControlLoop.lock`,
which the service takes for every command and status read (a command waits at most one tick).
The tick is synchronous and takes its time as an argument, so a test can run it, and the runner,
on a simulated clock; the cores stay pure and the loop is their shell.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from daemon.config import Config
from daemon.control.estimator import Estimator, JointState
from daemon.control.feedforward import ModeEstimate, ValveModel
from daemon.control.identify import OnlineGain
from daemon.control.pid import JointController, Reference, joint_modes
from daemon.kinematics.chain import F64, Chain
from daemon.service.faults import Fault, FaultLatch
from daemon.service.hardware import Hardware, Readings
from daemon.service.settings import LoopConfig

# the damping assumed with config/control.toml's fallback bending frequency (as the tracking
# experiment does when its probe measures no mode)
_FALLBACK_DAMPING = 0.05


def joint_value(chain: Chain, j: int, value: float) -> str:
    """A joint value for a message: degrees for revolute joints, metres for prismatic ones."""
    if chain.prismatic[j]:
        return f"{value:.3f} m"
    return f"{np.degrees(value):.2f}°"


@dataclass(frozen=True)
class Sample:
    """What the checks judge on one tick: the loop time and lateness (s), the readings (None if
    the read failed), the estimate and reference (None where there is none) and whether the valves
    are driven."""

    now: float
    lateness: float
    readings: Readings | None
    measured: JointState | None
    reference: Reference | None
    valves_active: bool


class Check(Protocol):
    """A safety check: ``code`` names its kind; calling it returns what it found, or None."""

    code: str

    def __call__(self, s: Sample) -> str | None: ...


def _names(chain: Chain, bad: np.ndarray) -> str:
    """The joints (or, past the joints, the gyros beside the inclinometers) flagged in ``bad``."""
    return ", ".join(chain.names[j] if j < chain.n else f"gyro {j - chain.n + 1}"
                     for j in np.flatnonzero(bad))


class StaleData:
    code = "stale"

    def __init__(self, chain: Chain, limit_s: float):
        self.chain, self.limit = chain, limit_s

    def __call__(self, s: Sample) -> str | None:
        if s.readings is None:
            return None
        age = s.now - s.readings.stamps
        bad = age > self.limit
        if not bad.any():
            return None
        return (f"sensor data stale: {_names(self.chain, bad)} ({age.max() * 1000:.0f} ms old, "
                f"limit {self.limit * 1000:.0f} ms)")


class NotFinite:
    code = "nan"

    def __init__(self, chain: Chain):
        self.chain = chain

    def __call__(self, s: Sample) -> str | None:
        if s.readings is None:
            return None
        bad = ~np.isfinite(s.readings.values)
        return f"sensor reading is not a number: {_names(self.chain, bad)}" if bad.any() else None


class NodeLost:
    code = "node_lost"

    def __init__(self, chain: Chain):
        self.chain = chain

    def __call__(self, s: Sample) -> str | None:
        if s.readings is None:
            return None
        bad = ~s.readings.alive
        return f"node lost (no heartbeat): {_names(self.chain, bad)}" if bad.any() else None


class Overrun:
    code = "overrun"

    def __init__(self, limit_s: float):
        self.limit = limit_s

    def __call__(self, s: Sample) -> str | None:
        if not s.valves_active or s.lateness <= self.limit:
            return None
        return (f"control loop overrun: a tick {s.lateness * 1000:.0f} ms late while the valves "
                f"were driven (limit {self.limit * 1000:.0f} ms)")


class JointLimits:
    code = "limits"

    def __init__(self, chain: Chain, cfg: LoopConfig):
        self.chain = chain
        margin = np.where(chain.prismatic, cfg.limit_margin_m, np.radians(cfg.limit_margin_deg))
        self.lower, self.upper = chain.lower - margin, chain.upper + margin

    def __call__(self, s: Sample) -> str | None:
        if s.measured is None:
            return None
        q = s.measured.q
        bad = (q < self.lower) | (q > self.upper)
        if not bad.any():
            return None
        c, j = self.chain, int(np.flatnonzero(bad)[0])
        return (f"joint {c.names[j]} at {joint_value(c, j, q[j])} is outside its limits "
                f"[{joint_value(c, j, c.lower[j])}, {joint_value(c, j, c.upper[j])}]")


class Tracking:
    code = "tracking"

    def __init__(self, chain: Chain, cfg: LoopConfig):
        self.chain = chain
        self.limit = np.where(chain.prismatic, cfg.max_tracking_error_m,
                              np.radians(cfg.max_tracking_error_deg))

    def __call__(self, s: Sample) -> str | None:
        if s.measured is None or s.reference is None:
            return None
        err = np.abs(tracking_error(self.chain, s.reference.q, s.measured.q))
        bad = err > self.limit
        if not bad.any():
            return None
        c = self.chain
        j = int(np.argmax(np.where(bad, err / self.limit, 0.0)))
        return (f"tracking error: joint {c.names[j]} is {joint_value(c, j, err[j])} from its "
                f"reference (limit {joint_value(c, j, self.limit[j])})")


def tracking_error(chain: Chain, reference: F64, measured: F64) -> F64:
    """reference − measured (n,), revolute joints wrapped to ±π."""
    e = reference - measured
    return np.where(chain.revolute, (e + np.pi) % (2 * np.pi) - np.pi, e)


class Motion(Protocol):
    """What the loop drives: a spray job (daemon/service/jobs.py)."""

    @property
    def finished(self) -> bool: ...

    @property
    def outcome(self) -> str | None: ...

    def tick(self, dt: float, measured: JointState, controller: JointController,
             online: OnlineGain | None) -> tuple[Reference, F64]: ...

    def fault(self) -> None: ...


class LoopStats:
    """Ticks, skipped cycles and the lateness of the last ``window`` ticks."""

    def __init__(self, window: int):
        self.ticks = 0
        self.missed = 0
        self.late: deque[float] = deque(maxlen=window)
        self.periods: deque[float] = deque(maxlen=window)
        self.worst = 0.0

    def add(self, lateness: float, period: float) -> None:
        self.ticks += 1
        self.late.append(lateness)
        self.periods.append(period)
        self.worst = max(self.worst, lateness)

    def summary(self) -> dict[str, float | int]:
        late = np.array(self.late) if self.late else np.zeros(1)
        period = float(np.mean(self.periods)) if self.periods else 0.0
        return {"ticks": self.ticks, "missed": self.missed,
                "period_ms": round(period * 1000, 3),
                "late_p50_ms": round(float(np.percentile(late, 50)) * 1000, 3),
                "late_p99_ms": round(float(np.percentile(late, 99)) * 1000, 3),
                "late_max_ms": round(float(late.max()) * 1000, 3),
                "late_worst_ms": round(self.worst * 1000, 3)}


@dataclass(frozen=True)
class TickRecord:
    """The latest tick: time, readings, estimate, reference and command (None where none)."""

    now: float
    readings: Readings | None
    measured: JointState | None
    reference: Reference | None
    command: F64 | None


class ControlLoop:
    """The loop, its controller objects and its checks, on one hardware interface."""

    def __init__(self, chain: Chain, cfg: Config, hardware: Hardware, latch: FaultLatch,
                 on_motion_end: Callable[[Motion, str], None] | None = None):
        cc, lc = cfg.control, cfg.daemon.loop
        self.chain = chain
        self.cfg = lc
        self.hw = hardware
        self.latch = latch
        self.period = 1.0 / cc.rate_hz
        self.estimator = Estimator(chain, cc.estimator)
        modes = joint_modes(chain, cc.controller)
        ff = np.array([m.startswith("ff-") for m in modes])
        valve = ValveModel.from_config(chain, cc.valves)
        bending = ModeEstimate(cc.identify.fallback_mode_hz, _FALLBACK_DAMPING) if ff.any() else None
        self.controller = JointController(chain, cc.controller, modes, valve, self.period, bending)
        self.online = OnlineGain(cc.identify, valve, self.period) if cc.identify.online and ff.any() else None
        self.reading_checks: list[Check] = [NodeLost(chain), NotFinite(chain),
                                            StaleData(chain, lc.stale_after_s)]
        self.state_checks: list[Check] = [JointLimits(chain, lc), Tracking(chain, lc),
                                          Overrun(lc.max_late_s)]
        self.stats = LoopStats(lc.lateness_window)
        self.motion: Motion | None = None
        self.on_motion_end = on_motion_end
        self.conditions: dict[str, str] = {}
        self.last: TickRecord | None = None
        self._stopping = False
        # held by every tick; whoever else touches the loop, its motion, the latch or the hardware
        # (the service, on the event loop's thread) holds it too
        self.lock = threading.RLock()
        latch.on_trip("valves safe", self._make_safe)

    # ------------------------------------------------------------------ motion
    def start_motion(self, motion: Motion) -> None:
        """Drive ``motion`` from the next tick on (valves to active)."""
        if self.latch.latched:
            raise RuntimeError("cannot start a motion while a fault is latched")
        self.controller.reset()
        self.hw.set_valves("active")
        self.motion = motion

    def _end_motion(self, outcome: str) -> None:
        motion, self.motion = self.motion, None
        if motion is not None and self.on_motion_end is not None:
            self.on_motion_end(motion, outcome)

    def halt(self, outcome: str) -> None:
        """Stop any motion at once and make every valve safe (a fault, or the daemon stopping)."""
        if self.motion is not None:
            self.motion.fault()
        self.controller.stop()
        try:
            self.hw.safe()
        finally:
            self._end_motion(outcome)

    def _make_safe(self, fault: Fault) -> None:
        self.halt("fault")

    # ------------------------------------------------------------------ one cycle
    def _judge(self, checks: list[Check], sample: Sample, found: dict[str, str]) -> None:
        for check in checks:
            problem = check(sample)
            if problem is not None:
                found.setdefault(check.code, problem)

    def tick(self, now: float, period: float, lateness: float = 0.0) -> None:
        """One cycle at loop time ``now``, ``period`` s after the last, ``lateness`` s behind its
        deadline."""
        found: dict[str, str] = {}
        readings: Readings | None = None
        measured: JointState | None = None
        ref: Reference | None = None
        u: F64 | None = None
        active = self.hw.valve_mode == "active"
        try:
            readings = self.hw.read(now, period)
        except Exception as exc:
            found["hardware"] = f"reading the machine failed: {exc}"
        self._judge(self.reading_checks, Sample(now, lateness, readings, None, None, active), found)
        if readings is not None and not found:
            try:
                measured = self.estimator.update(readings.values, period)
            except Exception as exc:
                found["exception"] = f"joint state estimation failed: {type(exc).__name__}: {exc}"
        motion = None if self.latch.latched else self.motion
        if motion is not None and measured is not None and not found:
            try:
                ref, u = motion.tick(period, measured, self.controller, self.online)
                if not np.isfinite(u).all():
                    raise ValueError("the valve command is not finite")
            except Exception as exc:
                found["exception"] = f"control step failed: {type(exc).__name__}: {exc}"
                u = None
        self._judge(self.state_checks, Sample(now, lateness, readings, measured, ref, active), found)
        if not found and u is not None:
            try:
                self.hw.write(u)
            except Exception as exc:
                found["hardware"] = f"commanding the valves failed: {exc}"
        self.conditions = found
        for code, message in found.items():
            self.latch.trip(Fault(code, message, now))
        self.last = TickRecord(now, readings, measured, ref, u)
        if self.motion is not None and self.motion.finished and not self.latch.latched:
            self.hw.set_valves("hold")
            self._end_motion(self.motion.outcome or "done")

    # ------------------------------------------------------------------ real time
    def run(self, clock: Callable[[], float] = time.monotonic,
            sleep: Callable[[float], None] = time.sleep) -> None:
        """Tick every period on absolute deadlines until :meth:`stop` (the loop thread's body);
        each tick holds :attr:`lock`."""
        period = self.period
        start = clock()
        last = start - period
        k = 0
        while not self._stopping:
            k += 1
            deadline = start + k * period
            sleep(max(deadline - clock(), 0.0))
            if self._stopping:
                break
            now = clock()
            behind = int((now - deadline) // period)
            if behind > 0:  # missed cycles are skipped, never run in a burst
                k += behind
                deadline += behind * period
                self.stats.missed += behind
            late = now - deadline
            with self.lock:
                try:
                    self.tick(now, now - last, late)
                except Exception as exc:  # a bug in the shell: the machine still goes safe
                    self.latch.trip(Fault("exception", f"control loop failed: {type(exc).__name__}: "
                                          f"{exc}", now))
                self.stats.add(late, now - last)
            last = now

    def stop(self) -> None:
        """End :meth:`run` (also if it has not begun yet)."""
        self._stopping = True

    def healthy(self, now: float) -> bool:
        """Ticking on time: the last tick within three periods and not later than allowed."""
        if self.last is None or not self.stats.late:
            return False
        return now - self.last.now < 3 * self.period and self.stats.late[-1] <= self.cfg.max_late_s

"""The control loop on a simulated clock: each safety check puts the machine in the safe state
with a latched fault that cannot be acknowledged while its cause persists; the real-time runner
keeps absolute deadlines and skips missed cycles; a finished motion returns the valves to hold."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from daemon.config import Config
from daemon.control.estimator import JointState
from daemon.control.identify import OnlineGain
from daemon.control.pid import JointController, Reference
from daemon.kinematics.chain import F64, Chain
from daemon.service.faults import AckRefused, FaultLatch
from daemon.service.hardware import Readings, SimHardware
from daemon.service.loop import ControlLoop, Motion, NotFinite, Sample

DT = 0.01


@dataclass
class FakeMotion:
    """A motion whose reference is a fixed offset from where the boom is, or that raises."""

    offset: F64
    ticks_left: int = 10_000
    error: Exception | None = None
    outcome: str | None = None
    ticks: int = 0
    faulted: bool = False
    refs: list[F64] = field(default_factory=list)

    @property
    def finished(self) -> bool:
        return self.outcome is not None

    def tick(self, dt: float, measured: JointState, controller: JointController,
             online: OnlineGain | None) -> tuple[Reference, F64]:
        if self.error is not None:
            raise self.error
        self.ticks += 1
        if self.ticks >= self.ticks_left:
            self.outcome = "done"
        z = np.zeros_like(measured.q)
        ref = Reference(q=measured.q + self.offset, v=z, v_ahead=z)
        return ref, np.full_like(z, 0.1)

    def fault(self) -> None:
        self.faulted = True
        self.outcome = "fault"


class Rig:
    """A loop on the simulated machine, ticked by hand on a simulated clock."""

    def __init__(self, cfg: Config, chain: Chain):
        self.hw = SimHardware(chain, cfg)
        self.hw.configure()
        self.hw.activate()
        self.latch = FaultLatch()
        self.ended: list[tuple[Motion, str]] = []
        self.loop = ControlLoop(chain, cfg, self.hw, self.latch, lambda m, o: self.ended.append((m, o)))
        self.t = 0.0

    def run(self, ticks: int, lateness: float = 0.0) -> None:
        for _ in range(ticks):
            self.t += DT
            self.loop.tick(self.t, DT, lateness)


@pytest.fixture
def rig(cfg: Config, chain: Chain) -> Rig:
    r = Rig(cfg, chain)
    r.run(20)
    return r


def test_a_healthy_machine_runs_without_faults(rig: Rig, cfg: Config) -> None:
    assert not rig.latch.latched and rig.loop.conditions == {}
    assert rig.loop.last is not None and rig.loop.last.measured is not None
    assert np.allclose(rig.loop.last.measured.q, cfg.daemon.sim.start_joints, atol=0.01)
    assert rig.hw.valve_mode == "hold"


def test_stale_sensor_data_latches_a_fault_that_waits_for_the_data(rig: Rig) -> None:
    rig.loop.start_motion(FakeMotion(np.zeros(8)))
    rig.hw.inject("stale", "pitch")
    rig.run(10)  # 100 ms: beyond the 50 ms limit
    assert rig.latch.latched and rig.latch.cause is not None
    assert rig.latch.cause.code == "stale" and "pitch" in rig.latch.cause.message
    assert rig.hw.valve_mode == "disabled" and rig.loop.motion is None
    assert [o for _, o in rig.ended] == ["fault"]
    with pytest.raises(AckRefused, match="persists: sensor data stale: pitch"):
        rig.latch.ack(rig.loop.conditions)
    rig.hw.clear()
    rig.run(2)
    assert rig.latch.ack(rig.loop.conditions)[0].code == "stale"


def test_a_nan_reading_is_caught_before_the_estimator(rig: Rig) -> None:
    rig.hw.inject("nan", "lift")
    rig.run(1)
    assert rig.latch.cause is not None and rig.latch.cause.code == "nan"
    assert "lift" in rig.latch.cause.message and rig.hw.valve_mode == "disabled"


def test_a_lost_node_and_a_bus_error_latch_faults(cfg: Config, chain: Chain) -> None:
    for kind, code in (("lost", "node_lost"), ("read_error", "hardware")):
        r = Rig(cfg, chain)
        r.run(5)
        r.hw.inject(kind, "tele1")  # type: ignore[arg-type]
        r.run(1)
        assert r.latch.cause is not None and r.latch.cause.code == code
        assert r.hw.valve_mode == "disabled"
        with pytest.raises(AckRefused):
            r.latch.ack(r.loop.conditions)


def test_an_exception_in_the_control_path_makes_the_valves_safe(rig: Rig) -> None:
    motion = FakeMotion(np.zeros(8), error=ZeroDivisionError("division by zero"))
    rig.loop.start_motion(motion)
    assert rig.hw.valve_mode == "active"
    rig.run(1)
    assert rig.latch.cause is not None and rig.latch.cause.code == "exception"
    assert "ZeroDivisionError" in rig.latch.cause.message
    assert motion.faulted and rig.hw.valve_mode == "disabled"
    # the cause went with the motion: the operator may acknowledge
    rig.run(1)
    assert rig.loop.conditions == {} and rig.latch.ack(rig.loop.conditions)


def test_a_tracking_error_beyond_its_limit_latches(rig: Rig) -> None:
    offset = np.zeros(8)
    offset[1] = np.radians(6.0)  # limit 5°
    rig.loop.start_motion(FakeMotion(offset))
    rig.run(1)
    assert rig.latch.cause is not None and rig.latch.cause.code == "tracking"
    assert "lift" in rig.latch.cause.message and rig.hw.valve_mode == "disabled"


def test_a_late_tick_trips_only_while_the_valves_are_driven(rig: Rig) -> None:
    rig.run(3, lateness=0.2)
    assert not rig.latch.latched  # valves in hold: lateness is recorded, not a fault
    rig.loop.start_motion(FakeMotion(np.zeros(8)))
    rig.run(1, lateness=0.2)
    assert rig.latch.cause is not None and rig.latch.cause.code == "overrun"


def test_a_finished_motion_returns_the_valves_to_hold(rig: Rig) -> None:
    motion = FakeMotion(np.zeros(8), ticks_left=5)
    rig.loop.start_motion(motion)
    rig.run(10)
    assert rig.ended == [(motion, "done")] and rig.hw.valve_mode == "hold" and not rig.latch.latched


def test_no_motion_starts_while_a_fault_is_latched(rig: Rig) -> None:
    rig.hw.inject("nan", "slew")
    rig.run(1)
    with pytest.raises(RuntimeError, match="fault is latched"):
        rig.loop.start_motion(FakeMotion(np.zeros(8)))


class SimClock:
    """Loop time that advances only when the loop sleeps or a tick 'works'."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, d: float) -> None:
        self.t += d


def test_the_runner_keeps_absolute_deadlines_and_skips_missed_cycles(rig: Rig) -> None:
    clock = SimClock()
    loop = rig.loop
    times: list[float] = []
    late: list[float] = []
    periods: list[float] = []
    tick = loop.tick

    def slow_tick(now: float, period: float, lateness: float = 0.0) -> None:
        times.append(now)
        late.append(lateness)
        periods.append(period)
        tick(now, period, lateness)
        if len(times) == 5:
            clock.t += 0.035  # this tick overruns by 3.5 periods
        if len(times) == 20:
            loop.stop()

    loop.tick = slow_tick  # type: ignore[method-assign]
    loop.run(clock=clock, sleep=clock.sleep)
    deadlines = (np.array(times) - np.array(late) - 100.0) / loop.period
    assert np.allclose(deadlines, np.round(deadlines), atol=1e-6)  # absolute deadlines: no drift
    gaps = np.diff(np.round(deadlines))
    assert gaps[4] == 3 and np.all(np.delete(gaps, 4) == 1)  # slots 6 and 7 skipped, not burst
    assert loop.stats.missed == 2 and loop.stats.ticks == 20
    assert late[5] == pytest.approx(0.005) and max(late[6:]) == pytest.approx(0.0)
    assert periods[5] == pytest.approx(0.035)  # the measured period reached the controller
    assert not rig.latch.latched


def test_a_stop_before_the_runner_begins_still_ends_it(rig: Rig) -> None:
    clock = SimClock()
    rig.loop.stop()
    rig.loop.run(clock=clock, sleep=clock.sleep)
    assert rig.loop.stats.ticks == 0


def test_a_nan_gyro_channel_is_named_not_an_index_error(chain: Chain) -> None:
    values = np.zeros(chain.n + 2)
    values[chain.n + 1] = np.nan
    values[1] = np.inf
    r = Readings(values, np.zeros(chain.n), np.ones(chain.n, bool))
    msg = NotFinite(chain)(Sample(0.0, 0.0, r, None, None, True))
    assert msg == f"sensor reading is not a number: {chain.names[1]}, gyro 2"

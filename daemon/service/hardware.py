"""The machine as the control loop sees it: one interface for the real boom (CANopen, a later
backend) and its simulated twin, as ros2_control's hardware interfaces.

Lifecycle: ``unconfigured`` → :meth:`Hardware.configure` → ``configured`` (readable, no motion)
→ :meth:`Hardware.activate` → ``active`` (valve commands accepted) → :meth:`Hardware.deactivate`
→ ``configured``. A read or write error is the caller's to handle: the loop trips the fault latch,
which makes the valves safe.

Valves follow CiA 408's device control modes (brief §6): ``active`` (control word 0x0007, the
setpoint drives the spool), ``hold`` (0x0003, the spool at the hold setpoint: zero flow) and
``disabled`` (0x0001, the spool spring-centred: the fail-safe). :meth:`Hardware.safe` takes every
valve through zero, hold and disabled in that order.

Readings are the sensors' values in SI units in chain order (what the estimator takes), each with
the hardware clock's time of its last update and whether its node is alive (heartbeat); the loop's
checks judge them. A CAN backend maps these onto TPDO timestamps and heartbeat consumers.

:class:`SimHardware` is the simulated boom (the same :class:`~daemon.control.lockstep.SimMachine`
as the lockstep runner: plant and sensors) and the simulated LiDAR in the simulated tunnel: each
read advances the plant by the measured period under the last command, as a real boom moves
between two reads. It can be told to misbehave (:meth:`SimHardware.inject`) so that the loop's
checks can be tested.
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from daemon.config import Config
from daemon.control.lockstep import SimMachine
from daemon.kinematics.chain import F64, Chain
from drivers.lidar.scan import Scan
from drivers.sim.lidar import SimLidar, lidar_poses
from drivers.sim.world import generate_world

Lifecycle = Literal["unconfigured", "configured", "active"]
ValveMode = Literal["disabled", "hold", "active"]
Injection = Literal["stale", "nan", "lost", "read_error"]


class HardwareError(RuntimeError):
    """The machine cannot be read or commanded; the message says which part and why."""


@dataclass(frozen=True)
class Readings:
    """values (n,) or (n + G,): sensor readings, SI, chain order, then the G gyros beside the
    inclinometers (when fitted); stamps (n,): hardware time (s) of each joint's last update;
    alive (n,): the node's heartbeat is being received."""

    values: F64
    stamps: F64
    alive: NDArray[np.bool_]


class Hardware(ABC):
    """The boom's sensors and valves, and the LiDAR on it."""

    backend: str
    names: list[str]

    def __init__(self) -> None:
        self.lifecycle: Lifecycle = "unconfigured"
        self.valve_mode: ValveMode = "disabled"

    @abstractmethod
    def configure(self) -> None:
        """Open the bus, find the nodes; readable afterwards, valves disabled."""

    def activate(self) -> None:
        """Accept valve commands (valves to hold; ``set_valves('active')`` to drive them)."""
        if self.lifecycle != "configured":
            raise HardwareError(f"cannot activate the {self.backend} hardware: it is {self.lifecycle}")
        self.lifecycle = "active"
        self.set_valves("hold")

    def deactivate(self) -> None:
        """Valves safe; readable, no motion."""
        self.safe()
        if self.lifecycle == "active":
            self.lifecycle = "configured"

    @abstractmethod
    def read(self, now: float, period: float) -> Readings:
        """The sensors at loop time ``now``, ``period`` s after the last read."""

    @abstractmethod
    def write(self, command: F64) -> None:
        """Valve setpoints (n,) in [-1, 1]; they move the spools only in mode ``active``."""

    @abstractmethod
    def set_valves(self, mode: ValveMode) -> None:
        """Every valve to ``mode`` (CiA 408 device control)."""

    def safe(self) -> None:
        """Every valve to zero, then hold, then disabled (the spring-centred fail-safe)."""
        self.write(np.zeros(len(self.names)))
        self.set_valves("hold")
        self.set_valves("disabled")

    @abstractmethod
    def lidar_capture(self) -> Callable[[], Scan]:
        """Take a LiDAR scan from where the boom is now; the returned function produces it in
        the sensor's frame (slow: call it in a worker thread)."""

    def describe(self) -> dict[str, object]:
        return {"backend": self.backend, "lifecycle": self.lifecycle, "valves": self.valve_mode}


class SimHardware(Hardware):
    """The simulated boom and LiDAR (config/sim.toml), started at ``[sim] start_joints``."""

    backend = "sim"

    def __init__(self, chain: Chain, cfg: Config):
        super().__init__()
        sc = cfg.daemon.sim
        if len(sc.start_joints) != chain.n:
            raise HardwareError(f"daemon.toml [sim] start_joints: need {chain.n} values (one per "
                                f"joint: {', '.join(chain.names)}), got {len(sc.start_joints)}")
        self.chain = chain
        self.cfg = cfg
        self.names = list(chain.names)
        self.machine: SimMachine | None = None
        self._command = np.zeros(chain.n)
        self._time = 0.0
        self._faults: dict[int, Injection] = {}
        self._frozen: dict[int, tuple[float, float]] = {}
        self._lidar: SimLidar | None = None
        self._lidar_lock = threading.Lock()
        self._scans = 0

    def configure(self) -> None:
        sc = self.cfg.daemon.sim
        self.machine = SimMachine.build(self.chain, self.cfg, np.array(sc.start_joints), sc.seed,
                                        sc.randomise)
        self.lifecycle = "configured"

    def read(self, now: float, period: float) -> Readings:
        m = self.machine
        if m is None:
            raise HardwareError("the simulated machine is not configured")
        if any(kind == "read_error" for kind in self._faults.values()):
            raise HardwareError("simulated bus error")
        if period > 0:
            # the boom moved under the last command since the previous read
            m.advance(self._command if self.valve_mode == "active" else np.zeros(self.chain.n), period)
        self._time = now
        values = m.read()
        stamps = np.full(self.chain.n, now)
        alive = np.ones(self.chain.n, dtype=bool)
        for j, kind in self._faults.items():
            if kind == "stale":
                value, stamp = self._frozen.setdefault(j, (float(values[j]), now))
                values[j], stamps[j] = value, stamp
            elif kind == "nan":
                values[j] = np.nan
            elif kind == "lost":
                alive[j] = False
        return Readings(values, stamps, alive)

    def write(self, command: F64) -> None:
        u = np.asarray(command, dtype=float)
        if u.shape != (self.chain.n,) or not np.isfinite(u).all():
            raise HardwareError(f"valve command must be {self.chain.n} finite numbers")
        self._command = np.clip(u, -1.0, 1.0)

    def set_valves(self, mode: ValveMode) -> None:
        if mode == "active" and self.lifecycle != "active":
            raise HardwareError(f"cannot drive the valves: the hardware is {self.lifecycle}")
        if mode != "active":
            self._command = np.zeros(self.chain.n)
        self.valve_mode = mode

    def inject(self, kind: Injection, joint: str) -> None:
        """Make one joint's sensor misbehave from the next read: ``stale`` (its value and time
        stop changing), ``nan``, ``lost`` (no heartbeat) or ``read_error`` (the whole bus)."""
        j = self.chain.index(joint)
        self._faults[j] = kind
        self._frozen.pop(j, None)

    def clear(self) -> None:
        """Every sensor healthy again."""
        self._faults.clear()
        self._frozen.clear()

    def true_link_q(self) -> F64:
        """Where the simulated structure really is (bending included)."""
        if self.machine is None:
            raise HardwareError("the simulated machine is not configured")
        return self.machine.true_link_q()

    def _scanner(self) -> SimLidar:
        with self._lidar_lock:  # built once, on the first scan, in whichever worker gets there
            if self._lidar is None:
                w = self.cfg.sim.world
                seed = w.seed if self.cfg.daemon.sim.world_seed is None else self.cfg.daemon.sim.world_seed
                world = generate_world(w, seed, self.cfg.directory)
                self._lidar = SimLidar(world, self.cfg.sim.lidar)
            return self._lidar

    def lidar_capture(self) -> Callable[[], Scan]:
        # the pose is taken now, on the loop's thread; the ray casting happens later, elsewhere
        pose, _ = lidar_poses(self.chain, self.cfg.machine.lidar_mount, self.cfg.sim.lidar,
                              self.true_link_q())
        self._scans += 1
        seed = self.cfg.daemon.sim.seed * 1000 + self._scans

        def scan() -> Scan:
            return self._scanner().scan(pose, seed)

        return scan

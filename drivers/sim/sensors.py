"""The simulated joint sensors: inclinometers, angle encoders, draw-wire sensors (pure, steppable).

One sensor per joint, as on the real boom (paper §4, brief §5):

- an **inclinometer** sits on a link and reads that link's gravity-referenced tilt, the angle of its
  ``forward_axis`` above the horizontal, measured in the plane of ``forward_axis`` and ``up_axis``
  (``atan2(f·forward, f·up)`` for the sensed specific force f), from the chain's link frames. It
  sees the boom's bending; the estimator has to turn absolute tilts into joint angles. A MEMS sensor
  reads specific force, gravity minus the sensor point's acceleration (``acceleration_error``),
  and so errs while the boom accelerates (the gyros below let the estimator make up for it);
- an **angle encoder** reads its joint's angle, a **draw-wire sensor** its telescope's extension;
- a **rate gyro** ([sensors.gyro], switchable) beside each inclinometer reads its link's angular
  rate about the inclinometer's side axis s = forward × up, the axis the tilt turns about
  (``ω·s = (dforward/dt)·up``, from the link frames of consecutive integration steps), with a bias
  that walks randomly (a seeded walk carried in the state). Gyro readings follow the joint
  sensors', in the inclinometers' order, so readings have n + G values with G gyros.

Each sensor's signal chain: true value → internal first-order low-pass → latency → zero offset
(what field calibration leaves as residual bias; a gyro's walking bias) → white noise →
quantisation to its resolution. A gyro's white noise per reading is its noise density over its
low-pass's noise bandwidth (π/2 · f_c).
Readings are in SI units (rad, m), in the chain's joint order. The filter and latency run on the
plant's integration steps (the plant's ``trail``); noise and quantisation are applied when read.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from daemon.control.inclination import MountError, Tilt
from daemon.kinematics.chain import F64, Chain
from drivers.sim.machine_settings import GyroConfig, SensorConfig, SensorsConfig

GRAVITY_M_S2 = 9.80665


class SensorConfigError(ValueError):
    """The [sensors] table does not fit the machine (missing joint, wrong kind or unit, link)."""


@dataclass(frozen=True)
class SensorParams:
    """Per-sensor arrays in joint order (SI units): the sensors of one simulated machine."""

    kinds: tuple[str, ...]
    resolution: F64
    noise: F64
    offset: F64
    lowpass_hz: F64
    latency_s: F64
    accel_error: NDArray[np.bool_]
    gyro_bias: F64  # (G,) rad/s at the start, one per inclinometer when the gyros are on, else (0,)


def _si(chain: Chain, name: str, sc: SensorConfig, j: int) -> tuple[float, float, float, F64]:
    """resolution, noise, offset and offset range of one sensor in SI units."""
    if sc.kind == "draw_wire":
        if not chain.prismatic[j]:
            raise SensorConfigError(f"sensors.joints.{name}: draw-wire sensor on a revolute joint")
        assert sc.resolution_m is not None and sc.noise_m is not None and sc.offset_m is not None
        assert sc.offset_range_m is not None
        return sc.resolution_m, sc.noise_m, sc.offset_m, np.array(sc.offset_range_m)
    if chain.prismatic[j]:
        raise SensorConfigError(f"sensors.joints.{name}: prismatic joints need a draw-wire sensor")
    assert sc.resolution_deg is not None and sc.noise_deg is not None and sc.offset_deg is not None
    assert sc.offset_range_deg is not None
    return (
        float(np.radians(sc.resolution_deg)),
        float(np.radians(sc.noise_deg)),
        float(np.radians(sc.offset_deg)),
        np.radians(sc.offset_range_deg),
    )


def _configs(cfg: SensorsConfig, chain: Chain) -> list[SensorConfig]:
    missing = [n for n in chain.names if n not in cfg.joints]
    unknown = [n for n in cfg.joints if n not in chain.names]
    if missing or unknown:
        raise SensorConfigError(
            "sensors.joints must name each joint of the machine once"
            + (f"; missing: {', '.join(missing)}" if missing else "")
            + (f"; unknown: {', '.join(unknown)}" if unknown else "")
        )
    return [cfg.joints[n] for n in chain.names]


def nominal_sensors(cfg: SensorsConfig, chain: Chain) -> SensorParams:
    """The sensors exactly as configured."""
    scs = _configs(cfg, chain)
    si = [_si(chain, n, sc, j) for j, (n, sc) in enumerate(zip(chain.names, scs, strict=True))]
    return SensorParams(
        kinds=tuple(sc.kind for sc in scs),
        resolution=np.array([s[0] for s in si]),
        noise=np.array([s[1] for s in si]),
        offset=np.array([s[2] for s in si]),
        lowpass_hz=np.array([sc.lowpass_hz for sc in scs]),
        latency_s=np.array([sc.latency_s for sc in scs]),
        accel_error=np.array([sc.acceleration_error for sc in scs]),
        gyro_bias=np.full(_gyros(cfg, scs), np.radians(cfg.gyro.bias_deg_s)),
    )


def _gyros(cfg: SensorsConfig, scs: list[SensorConfig]) -> int:
    return sum(sc.kind == "inclinometer" for sc in scs) if cfg.gyro.enabled else 0


def randomised_sensors(cfg: SensorsConfig, chain: Chain, rng: np.random.Generator) -> SensorParams:
    """Offsets drawn from their offset ranges, latencies within ± latency_spread_s."""
    p = nominal_sensors(cfg, chain)
    scs = _configs(cfg, chain)
    ranges = np.array(
        [_si(chain, n, sc, j)[3] for j, (n, sc) in enumerate(zip(chain.names, scs, strict=True))]
    )
    spread = cfg.random.latency_spread_s
    latency = np.maximum(p.latency_s + rng.uniform(-spread, spread, chain.n), 0.0)
    p = replace(p, offset=rng.uniform(ranges[:, 0], ranges[:, 1]), latency_s=latency)
    if len(p.gyro_bias):  # drawn last, and only with gyros, so that a seed keeps its other draws
        lo, hi = np.radians(cfg.gyro.bias_range_deg_s)
        p = replace(p, gyro_bias=rng.uniform(lo, hi, len(p.gyro_bias)))
    return p


@dataclass(frozen=True)
class SensorState:
    """filtered: each channel's low-pass output (n + G,); history: (M, n + G) ring buffer of past
    filter outputs, head: next write index; points: (2, I, 3) the inclinometer points' last two
    positions (for their acceleration); axes: (2, I, 3) their links' last forward and up axes (for
    the gyros' rate); gyro_bias: (G,) the gyros' biases now (rad/s); walks: bias-walk draws so far."""

    filtered: F64
    history: F64
    head: int
    points: F64
    axes: F64
    gyro_bias: F64
    walks: int


class JointSensors:
    """The sensors of one machine on a given parameter set; immutable."""

    def __init__(self, chain: Chain, cfg: SensorsConfig, params: SensorParams, sample_s: float):
        self.chain = chain
        self.p = params
        self.sample_s = sample_s
        scs = _configs(cfg, chain)
        self.incl = np.array([k == "inclinometer" for k in params.kinds])
        self.incl_idx = np.flatnonzero(self.incl)
        try:
            self.tilts = [Tilt.mounted(chain, str(scs[j].link), str(scs[j].forward_axis),
                                       str(scs[j].up_axis), scs[j].position_m)
                          for j in self.incl_idx]
        except MountError as exc:
            raise SensorConfigError(f"sensors.joints: {exc}") from None
        g: GyroConfig = cfg.gyro
        self.gyros = len(params.gyro_bias)
        if self.gyros not in (0, len(self.incl_idx)):
            raise SensorConfigError(f"{self.gyros} gyro biases for {len(self.incl_idx)} inclinometers")
        extra = np.ones(self.gyros)
        # per channel: the n joint sensors, then the G gyros
        self.lowpass_hz = np.concatenate([params.lowpass_hz, g.lowpass_hz * extra])
        self.noise = np.concatenate(
            [params.noise, np.radians(g.noise_density_deg_s_rthz) * np.sqrt(np.pi / 2 * g.lowpass_hz) * extra])
        self.resolution = np.concatenate([params.resolution, np.radians(g.resolution_deg_s) * extra])
        self.wrap = np.concatenate([self.incl, np.zeros(self.gyros, dtype=bool)])
        self.walk = float(np.radians(g.bias_walk_deg_s_rts))
        self.drift_seed = g.drift_seed
        latency = np.concatenate([params.latency_s, g.latency_s * extra])
        self.delay_steps = np.rint(latency / sample_s).astype(np.int64)
        self.depth = int(self.delay_steps.max()) + 1
        self.channels = chain.n + self.gyros
        self._cols = np.arange(self.channels)
        self._accel = params.accel_error[self.incl_idx]

    def true_values(self, joint_q: F64, link_q: F64, specific_force: F64 | None = None) -> F64:
        """What each sensor would read if perfect: (K, n) from joint and link coordinates (K, n).
        specific_force (K, I, 3) replaces gravity for the inclinometers if given."""
        out = joint_q.copy()
        for i, (j, tilt) in enumerate(zip(self.incl_idx, self.tilts, strict=True)):
            out[:, j] = tilt.angle(link_q, None if specific_force is None else specific_force[:, i])
        return out

    def initial_state(self, joint_q: F64, link_q: F64) -> SensorState:
        """Settled at rest at the given coordinates (n,)."""
        val = np.concatenate([self.true_values(joint_q[None], link_q[None])[0], np.zeros(self.gyros)])
        frames = [t.frame(link_q[None]) for t in self.tilts]
        pts = np.array([f[2][0] for f in frames]).reshape(-1, 3)
        axes = np.array([[f[0][0], f[1][0]] for f in frames]).reshape(-1, 2, 3).transpose(1, 0, 2)
        return SensorState(
            filtered=val,
            history=np.repeat(val[None], self.depth, axis=0),
            head=0,
            points=np.stack([pts, pts]),
            axes=axes,
            gyro_bias=self.p.gyro_bias.copy(),
            walks=0,
        )

    def step(self, state: SensorState, joint_trail: F64, link_trail: F64) -> SensorState:
        """Advance over the plant's integration steps (K, n), spaced ``sample_s`` apart."""
        k = joint_trail.shape[0]
        h = self.sample_s
        force = None
        points, axes, bias, walks = state.points, state.axes, state.gyro_bias, state.walks
        x = np.empty((k, self.channels))
        if self._accel.any() or self.gyros:
            frames = [t.frame(link_trail) for t in self.tilts]
        if self._accel.any():
            pts = np.stack([f[2] for f in frames], axis=1)  # (K, I, 3)
            seq = np.concatenate([state.points, pts], axis=0)
            acc = (seq[2:] - 2.0 * seq[1:-1] + seq[:-2]) / (h * h)
            acc[:, ~self._accel] = 0.0
            force = acc + np.array([0.0, 0.0, GRAVITY_M_S2])
            points = seq[-2:]
        x[:, : self.chain.n] = self.true_values(joint_trail, link_trail, force)
        if self.gyros:
            fwd = np.concatenate([state.axes[:1], np.stack([f[0] for f in frames], axis=1)])
            up = np.concatenate([state.axes[1:], np.stack([f[1] for f in frames], axis=1)])
            # ω·(forward × up) = (d forward/dt)·up, up taken midway through the step
            x[:, self.chain.n:] = np.sum(np.diff(fwd, axis=0) / h * 0.5 * (up[1:] + up[:-1]), axis=2)
            axes = np.stack([fwd[-1], up[-1]])
            if self.walk > 0:
                steps = np.random.default_rng([self.drift_seed, walks]).standard_normal((k, self.gyros))
                bias = bias + self.walk * np.sqrt(h) * steps.sum(axis=0)
                walks += 1
        alpha = 1.0 - np.exp(-2.0 * np.pi * self.lowpass_hz * h)
        y = state.filtered
        hist = state.history.copy()
        head = state.head
        for i in range(k):
            # angles are filtered on their wrapped difference so that ±180° does not jump
            d = x[i] - y
            d = np.where(self.wrap, (d + np.pi) % (2 * np.pi) - np.pi, d)
            y = y + alpha * d
            hist[head] = y
            head = (head + 1) % self.depth
        return SensorState(filtered=y, history=hist, head=head, points=points, axes=axes,
                           gyro_bias=bias, walks=walks)

    def read(self, state: SensorState, rng: np.random.Generator) -> F64:
        """The readings (n + G,) the bus would deliver now: delayed, offset, noisy, quantised;
        the joint sensors' first, then the gyros' (rad/s)."""
        last = (state.head - 1 - self.delay_steps) % self.depth
        value = state.history[last, self._cols] + np.concatenate([self.p.offset, state.gyro_bias])
        value = value + self.noise * rng.standard_normal(self.channels)
        return np.round(value / self.resolution) * self.resolution

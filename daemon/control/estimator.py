"""Joint state estimation: sensor readings → joint positions and velocities.

Encoders and draw-wire sensors read their joint directly, less the calibrated offset.
Inclinometers read the absolute, gravity-referenced tilt of the link they sit on, which depends on
every joint below it (the second boom's tilt is lift + pitch when the swing is zero, and a
function of lift, pitch and swing otherwise); the estimator solves the tilt equations for the
inclinometer joints by Newton's method on the chain's link frames, starting from the last
estimate (one iteration per tick is enough at 100 Hz; a reset iterates to convergence).

With gyro fusion ([estimator.fusion]) a single-axis rate gyro sits beside each inclinometer; its
reading is the link's angular rate about the inclinometer's side axis (forward × up), a linear
function of the joint velocities (``G(q)·v``, from the link frames). The inclinometer joints'
velocities are solved from the gyros, the other joints' velocities (encoders) taken from their
filters, and each inclinometer joint runs a complementary filter (:func:`fuse`): the gyro's joint
rate integrated, pulled towards the inclinometer's angle below the crossover 1/τ, with the gyro's
bias estimated by the same loop (ωn = 1/τ). A MEMS inclinometer's acceleration error, fast, is
thereby rejected, and a constant gyro bias leaves no steady error. Its output replaces the
inclinometer angle below. The slow part of the acceleration error (a boom speeding up for half a
second, an arc's centripetal acceleration) would pass the crossover: with
``compensate_acceleration`` the sensor points' acceleration, from the velocities the gyros and
encoders give (not from the fused angles, which would close a loop through the inclinometer), is
taken out of the inclinometer tilts first.

Each joint then runs an α-β tracking filter (the steady-state Kalman filter of a constant-velocity
model: no lag on ramps) and its reading's known latency is made up by extrapolating along the
estimated velocity. The object keeps its state explicitly (``state``); ``update`` is one tick.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from daemon.control.inclination import MountError, Tilt
from daemon.control.settings import EstimatorConfig
from daemon.kinematics.chain import F64, Chain
from daemon.kinematics.geometry import wrap_angle

_EPS = 1e-6
_REST_TOL_RAD = 1e-6  # a start whose Newton meets every tilt to this is taken at once
GRAVITY_M_S2 = 9.80665


class EstimatorConfigError(ValueError):
    """[estimator] does not fit the machine."""


@dataclass(frozen=True)
class JointState:
    """Estimated joint positions (rad / m) and velocities (per s), chain order."""

    q: F64
    v: F64


@dataclass(frozen=True)
class FusionState:
    """Per fused joint (m,): the fused angle (at the gyro's time) and the estimated rate bias."""

    angle: F64
    bias: F64


def fuse(state: FusionState, angle: F64, rate: F64, dt: float, kp: F64, ki: F64,
         lag: F64) -> FusionState:
    """One step of the complementary filter, all joints at once: integrate ``rate`` − bias over
    dt, then correct by the innovation against ``angle``, a measurement ``lag`` s older than the
    rate (compared with the fused angle moved back along the rate by that much). kp = 2ζ/τ,
    ki = 1/τ²: the angle follows ``angle`` below 1/τ and ``rate`` above it."""
    rate = rate - state.bias
    predicted = state.angle + rate * dt
    innovation = wrap_angle(angle - (predicted - rate * lag))
    return FusionState(angle=wrap_angle(predicted + kp * dt * innovation),
                       bias=state.bias - ki * dt * innovation)


@dataclass(frozen=True)
class EstimatorState:
    """filtered: the α-β filter's position (at the readings' time) and velocity; measured: the last
    joint positions solved from the readings (the next Newton start); fusion: the gyro fusion of
    the inclinometer joints (None without gyros); point_velocity (I, 3): the inclinometer points'
    velocity from the gyros and encoders, accel (I, 3): its low-passed rate of change, the points'
    acceleration (None unless compensated)."""

    position: F64
    velocity: F64
    measured: F64
    fusion: FusionState | None = None
    point_velocity: F64 | None = None
    accel: F64 | None = None


class Estimator:
    """Sensor readings (n,) in SI units, chain order → :class:`JointState`."""

    def __init__(self, chain: Chain, cfg: EstimatorConfig):
        self.chain = chain
        self.cfg = cfg
        missing = [n for n in chain.names if n not in cfg.joints]
        unknown = [n for n in cfg.joints if n not in chain.names]
        if missing or unknown:
            raise EstimatorConfigError(
                "estimator.joints must name each joint of the machine once"
                + (f"; missing: {', '.join(missing)}" if missing else "")
                + (f"; unknown: {', '.join(unknown)}" if unknown else ""))
        js = [cfg.joints[n] for n in chain.names]
        for name, jc, prismatic in zip(chain.names, js, chain.prismatic, strict=True):
            if prismatic != (jc.sensor == "draw_wire"):
                raise EstimatorConfigError(
                    f"estimator.joints.{name}: a {'prismatic' if prismatic else 'revolute'} joint "
                    f"cannot be read by a {jc.sensor}")
        self.offset = np.array([float(jc.offset_m) if jc.offset_m is not None
                                else float(np.radians(float(jc.offset_deg or 0.0))) for jc in js])
        self.latency = np.array([jc.latency_s for jc in js])
        self.alpha = np.array([jc.alpha for jc in js])
        self.beta = np.array([jc.beta for jc in js])
        self.incl = np.array([jc.sensor == "inclinometer" for jc in js])
        self.incl_idx = np.flatnonzero(self.incl)
        try:
            self.tilts = [Tilt.mounted(chain, str(js[j].link), str(js[j].forward_axis),
                                       str(js[j].up_axis), js[j].position_m) for j in self.incl_idx]
        except MountError as exc:
            raise EstimatorConfigError(f"estimator.joints: {exc}") from None
        self._probe = np.zeros((len(self.incl_idx) + 1, chain.n))
        fc = cfg.fusion
        self.gyros = len(self.incl_idx) if fc.enabled else 0
        self.channels = chain.n + self.gyros
        self.kp = np.full(self.gyros, 2.0 * fc.damping_ratio / fc.time_constant_s)
        self.ki = np.full(self.gyros, 1.0 / fc.time_constant_s**2)
        self.lag = np.zeros(self.gyros)
        self.compensate = fc.compensate_acceleration and self.gyros > 0
        self.accel_filter_s = fc.acceleration_filter_s
        if self.gyros:
            # the fused joints' angle is as old as the gyro's: latency made up, and the
            # inclinometer's extra age taken out in the filter
            self.lag = np.maximum(self.latency[self.incl_idx] - fc.latency_s, 0.0)
            self.latency[self.incl_idx] = fc.latency_s
        self.state: EstimatorState | None = None

    # ------------------------------------------------------------------ readings → joints
    def _tilts(self, q: F64) -> F64:
        """Tilt of every inclinometer (rows of q, inclinometers): (K, m)."""
        return np.stack([t.gravity_angle(q) for t in self.tilts], axis=1)

    def joints_from_readings(self, readings: F64, guess: F64, iterations: int) -> F64:
        """Joint positions (n,) at the readings' time: offsets removed, tilts solved for the
        inclinometer joints by Newton from ``guess``."""
        z = np.asarray(readings, dtype=float) - self.offset
        q = np.where(self.incl, guess, z)
        if not len(self.incl_idx):
            return q
        target = z[self.incl_idx]
        rows = self._probe
        cols = np.arange(1, len(self.incl_idx) + 1)
        for _ in range(iterations):
            rows[:] = q
            rows[cols, self.incl_idx] += _EPS
            t = self._tilts(rows)
            jac = (t[1:] - t[0]).T / _EPS  # [inclinometer, joint]
            resid = wrap_angle(target - t[0])
            try:
                step = np.linalg.solve(jac, resid)
            except np.linalg.LinAlgError:  # a tilt insensitive to its joint: least squares
                step = np.linalg.lstsq(jac, resid, rcond=None)[0]
            q[self.incl_idx] += step
        q[self.incl_idx] = wrap_angle(q[self.incl_idx])
        return q

    def _solve_from_rest(self, readings: F64, start: F64) -> F64:
        """The joints of one set of readings with no estimate to go on: Newton from ``start``;
        where that does not meet the tilts (from mid-range, with the swing far out, Newton can
        settle on another posture's pitch: found by the round-trip property test), from a grid
        of starts across the inclinometer joints' ranges, keeping the closest fit."""
        n = self.chain.n
        q = self.joints_from_readings(readings, start, 20)
        if not len(self.incl_idx):
            return q
        target = (np.asarray(readings, dtype=float) - self.offset)[self.incl_idx]

        def misfit(x: F64) -> float:
            return float(np.max(np.abs(wrap_angle(target - self._tilts(x[None])[0]))))

        best, err = q, misfit(q)
        if err < _REST_TOL_RAD:
            return q
        ch, idx = self.chain, self.incl_idx
        levels = [ch.lower[idx] + f * ch.range[idx] for f in (0.125, 0.375, 0.625, 0.875)]
        for combo in itertools.product(range(len(levels)), repeat=len(idx)):
            s0 = np.asarray(start, dtype=float).copy()
            s0[idx] = [levels[k][i] for i, k in enumerate(combo)]
            cand = self.joints_from_readings(readings, s0[:n], 20)
            e = misfit(cand)
            if e < err:
                best, err = cand, e
            if err < _REST_TOL_RAD:
                break
        return best

    def gyro_gains(self, q: F64) -> F64:
        """G (G, n): each gyro's reading per unit joint velocity at posture q (n,)."""
        n = self.chain.n
        rows = np.repeat(np.asarray(q, dtype=float)[None], n + 1, axis=0)
        rows[np.arange(1, n + 1), np.arange(n)] += _EPS
        gains = np.empty((self.gyros, n))
        for i, tilt in enumerate(self.tilts):
            fwd, up, _ = tilt.frame(rows)
            gains[i] = (fwd[1:] - fwd[0]) @ up[0] / _EPS
        return gains

    def joint_rates(self, q: F64, rates: F64, velocity: F64) -> F64:
        """The inclinometer joints' velocities (m,) from the gyro readings (G,) at posture q, the
        other joints moving at ``velocity`` (n,)."""
        gains = self.gyro_gains(q)
        rest = np.ones(self.chain.n, dtype=bool)
        rest[self.incl_idx] = False
        rhs = rates - gains[:, rest] @ velocity[rest]
        square = gains[:, self.incl_idx]
        try:
            out: F64 = np.asarray(np.linalg.solve(square, rhs), dtype=float)
        except np.linalg.LinAlgError:  # a gyro insensitive to its joint: least squares
            out = np.asarray(np.linalg.lstsq(square, rhs, rcond=None)[0], dtype=float)
        return out

    def point_velocity(self, q: F64, v: F64) -> F64:
        """The inclinometer points' velocity (I, 3) at posture q (n,), joints moving at v (n,)."""
        h = 1e-3  # s: a central difference along the motion
        rows = np.stack([q + h * v, q - h * v])
        ends = [t.frame(rows)[2] for t in self.tilts]
        return np.stack([(p[0] - p[1]) / (2 * h) for p in ends])

    def acceleration_error(self, q: F64, accel: F64) -> F64:
        """What a MEMS inclinometer's tilt (I,) reads beyond gravity's at posture q (n,) while its
        point accelerates by ``accel`` (I, 3): it senses accel + g·ẑ."""
        force = accel + np.array([0.0, 0.0, GRAVITY_M_S2])
        return np.array([t.angle(q[None], force[i:i + 1])[0] - t.gravity_angle(q[None])[0]
                         for i, t in enumerate(self.tilts)])

    def _checked(self, readings: F64) -> F64:
        r = np.asarray(readings, dtype=float)
        if r.shape != (self.channels,) or not np.isfinite(r).all():
            gyros = f" ({self.chain.n} sensors, then {self.gyros} gyros)" if self.gyros else ""
            raise ValueError(f"estimator readings must be {self.channels} finite numbers{gyros}, "
                             f"got shape {r.shape}")
        return r

    # ------------------------------------------------------------------ filter
    def reset(self, readings: F64, guess: F64 | None = None) -> JointState:
        """Start from one set of readings, at rest (the gyro bias estimate from zero)."""
        r = self._checked(readings)
        start = self.chain.mid.copy() if guess is None else np.asarray(guess, dtype=float).copy()
        q = self._solve_from_rest(r[: self.chain.n], start)
        fusion = None
        if self.gyros:
            fusion = FusionState(angle=q[self.incl_idx].copy(), bias=np.zeros(self.gyros))
        still = accel = None
        if self.compensate:
            still, accel = np.zeros((self.gyros, 3)), np.zeros((self.gyros, 3))
        self.state = EstimatorState(position=q, velocity=np.zeros(self.chain.n), measured=q,
                                    fusion=fusion, point_velocity=still, accel=accel)
        return JointState(q=q.copy(), v=np.zeros(self.chain.n))

    def update(self, readings: F64, dt: float) -> JointState:
        """One tick: new readings (n, then the gyros' G), dt since the last."""
        if self.state is None:
            return self.reset(readings)
        r = self._checked(readings)
        s = self.state
        n = self.chain.n
        if s.accel is not None:
            r = r.copy()
            r[self.incl_idx] -= self.acceleration_error(s.position, s.accel)
        measured = self.joints_from_readings(r[:n], s.measured, self.cfg.newton_iterations)
        z = measured
        fusion = s.fusion
        if fusion is not None:
            rate = self.joint_rates(s.position, r[n:], s.velocity)
            fusion = fuse(fusion, measured[self.incl_idx], rate, dt, self.kp, self.ki, self.lag)
            z = measured.copy()
            z[self.incl_idx] = fusion.angle
        predicted = s.position + s.velocity * dt
        resid = z - predicted
        resid = np.where(self.chain.revolute, wrap_angle(resid), resid)
        position = predicted + self.alpha * resid
        velocity = s.velocity + (self.beta / dt) * resid
        u, accel = s.point_velocity, s.accel
        if u is not None and accel is not None and fusion is not None:
            # from the gyros, not the fused angles: an acceleration taken from the estimate it
            # corrects would close a loop through the inclinometer
            moving = velocity.copy()
            moving[self.incl_idx] = rate - fusion.bias
            u_now = self.point_velocity(position, moving)
            accel = accel + dt / (self.accel_filter_s + dt) * ((u_now - u) / dt - accel)
            u = u_now
        self.state = EstimatorState(position=position, velocity=velocity, measured=measured,
                                    fusion=fusion, point_velocity=u, accel=accel)
        return JointState(q=position + velocity * self.latency, v=velocity.copy())

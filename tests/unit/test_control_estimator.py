"""The estimator: absolute inclinometer tilts back to joint angles (round trips), calibration,
the α-β filter's velocity and the latency compensation, gyro fusion (the complementary filter's
steady state, bias and acceleration rejection; gyro rates back to joint velocities), and its
config checks."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from daemon.config import Config
from daemon.control.estimator import Estimator, EstimatorConfigError, FusionState, fuse
from daemon.control.inclination import Tilt
from daemon.kinematics.chain import Chain
from drivers.sim.sensors import JointSensors, SensorParams, nominal_sensors

Q0 = np.array([0.2, 0.5, 1.0, -0.8, 0.1, 0.5, 0.3, 0.1])
LIFT, PITCH, SWING = 1, 3, 4


def perfect(p: SensorParams) -> SensorParams:
    return replace(p, noise=np.zeros(8), resolution=np.full(8, 1e-12), lowpass_hz=np.full(8, 1000.0),
                   latency_s=np.zeros(8))


@pytest.fixture(scope="module")
def sensors(cfg: Config, chain: Chain) -> JointSensors:
    return JointSensors(chain, cfg.sim.sensors, perfect(nominal_sensors(cfg.sim.sensors, chain)), 0.002)


def calibrated(cfg: Config, chain: Chain, sensors: JointSensors) -> Estimator:
    """An estimator whose calibration matches the simulated sensors' true offsets exactly."""
    joints = {}
    for j, name in enumerate(chain.names):
        jc = cfg.control.estimator.joints[name]
        key = "offset_m" if chain.prismatic[j] else "offset_deg"
        value = sensors.p.offset[j] if chain.prismatic[j] else np.degrees(sensors.p.offset[j])
        joints[name] = jc.model_copy(update={key: float(value), "latency_s": 0.0})
    return Estimator(chain, cfg.control.estimator.model_copy(update={"joints": joints}))


@settings(max_examples=30, deadline=None)
@given(lift=st.floats(-0.3, 1.25), pitch=st.floats(-1.8, 1.8), swing=st.floats(-1.4, 1.4),
       slew=st.floats(-1.5, 1.5))
@example(lift=0.75, pitch=0.75, swing=1.0625, slew=0.0)  # from mid-range Newton found pitch −1.01
def test_tilts_round_trip_to_joint_angles(cfg: Config, chain: Chain, sensors: JointSensors,
                                          lift: float, pitch: float, swing: float, slew: float) -> None:
    """Readings of a posture, turned back into joints, give the posture: with the swing out the
    second boom's tilt depends on lift, pitch and swing together."""
    q = Q0.copy()
    q[[0, LIFT, PITCH, SWING]] = slew, lift, pitch, swing
    est = calibrated(cfg, chain, sensors)
    readings = sensors.read(sensors.initial_state(q, q), np.random.default_rng(0))
    got = est.reset(readings, guess=chain.mid).q
    assert np.allclose(got, q, atol=1e-7)


def test_residual_calibration_error_shows_as_a_bias(cfg: Config, chain: Chain) -> None:
    """With the shipped calibration the nominal plant's inclinometers are 0.02° off."""
    p = perfect(nominal_sensors(cfg.sim.sensors, chain))
    sim = JointSensors(chain, cfg.sim.sensors, p, 0.002)
    est = Estimator(chain, cfg.control.estimator)
    got = est.reset(sim.read(sim.initial_state(Q0, Q0), np.random.default_rng(0)), Q0).q
    assert np.degrees(got[LIFT] - Q0[LIFT]) == pytest.approx(0.02, abs=1e-6)


def test_velocity_converges_and_latency_is_made_up_on_a_ramp(cfg: Config, chain: Chain) -> None:
    """A joint moving at constant speed: the α-β velocity converges to it, and extrapolating by
    the configured latency removes the readings' lag."""
    p = replace(perfect(nominal_sensors(cfg.sim.sensors, chain)), latency_s=np.full(8, 0.010))
    sim = JointSensors(chain, cfg.sim.sensors, p, 0.002)
    base = calibrated(cfg, chain, sim).cfg
    comp = Estimator(chain, base.model_copy(update={"joints": {
        n: jc.model_copy(update={"latency_s": 0.010}) for n, jc in base.joints.items()}}))
    rng = np.random.default_rng(0)
    speed = np.full(8, 0.05)
    q = Q0.copy()
    s = sim.initial_state(q, q)
    comp.reset(sim.read(s, rng), q)
    for _ in range(300):
        trail = q + speed * 0.002 * np.arange(1, 6)[:, None]
        q = trail[-1]
        s = sim.step(s, trail, trail)
        js = comp.update(sim.read(s, rng), 0.01)
    assert np.allclose(js.v, speed, rtol=1e-3)
    assert np.max(np.abs(js.q - q)) < 2e-5


def test_estimator_rejects_a_sensor_that_cannot_read_its_joint(cfg: Config, chain: Chain) -> None:
    joints = dict(cfg.control.estimator.joints)
    joints["tele1"] = joints["slew"]
    with pytest.raises(EstimatorConfigError, match="tele1"):
        Estimator(chain, cfg.control.estimator.model_copy(update={"joints": joints}))


def test_estimator_rejects_non_finite_readings(cfg: Config, chain: Chain, sensors: JointSensors) -> None:
    est = calibrated(cfg, chain, sensors)
    est.reset(sensors.read(sensors.initial_state(Q0, Q0), np.random.default_rng(0)), Q0)
    with pytest.raises(ValueError, match="finite"):
        est.update(np.full(8, np.nan), 0.01)


def test_shipped_inclinometer_mounts_match_the_simulated_ones(cfg: Config) -> None:
    for name, sc in cfg.sim.sensors.joints.items():
        ec = cfg.control.estimator.joints[name]
        assert ec.sensor == sc.kind
        assert (ec.link, ec.forward_axis, ec.up_axis) == (sc.link, sc.forward_axis, sc.up_axis)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_fast_gravity_tilt_equals_the_tilt_from_full_fk(chain: Chain, seed: int) -> None:
    q = np.random.default_rng(seed).uniform(chain.lower, chain.upper, (6, 8))
    for link, fwd_axis, up_axis in (("lift", "+z", "+x"), ("tele2", "+z", "-y"), ("roll", "-x", "+y")):
        tilt = Tilt.mounted(chain, link, fwd_axis, up_axis)
        fwd, up, _ = tilt.frame(q)
        assert np.allclose(tilt.gravity_angle(q), np.arctan2(fwd[:, 2], up[:, 2]), atol=1e-12)


TAU = 2.0
KP, KI = np.full(2, 2.0 / TAU), np.full(2, 1.0 / TAU**2)  # ζ = 1


def run_fuse(angle: np.ndarray, rate: np.ndarray, dt: float = 0.01) -> tuple[np.ndarray, FusionState]:
    """The filter over rows of inclinometer angles and gyro rates (T, 2); fused angles (T, 2)."""
    s = FusionState(angle=angle[0].copy(), bias=np.zeros(2))
    out = []
    for a, r in zip(angle, rate, strict=True):
        s = fuse(s, a, r, dt, KP, KI, np.zeros(2))
        out.append(s.angle)
    return np.array(out), s


def test_fusion_settles_on_the_inclinometer_angle_and_learns_a_constant_gyro_bias() -> None:
    """A boom at rest, gyros biased 0.1 and -0.05 °/s: the fused angle's error stays below the
    loop's bound b·τ/e (ζ = 1) and vanishes; the bias estimate converges to the gyros' bias."""
    bias = np.radians([0.1, -0.05])
    t = 4000  # 40 s = 20 τ
    angle = np.tile([0.3, -0.7], (t, 1))
    fused, s = run_fuse(angle, np.tile(bias, (t, 1)))
    err = np.abs(fused - angle)
    assert np.all(err.max(axis=0) <= np.abs(bias) * TAU / np.e * 1.02)
    assert np.all(err[-1] < 1e-7)
    assert s.bias == pytest.approx(bias, rel=1e-5)


def test_a_burst_of_acceleration_error_hardly_moves_the_fused_angle() -> None:
    """The inclinometers read 5° off for 0.1 s (a jolt of the boom; the gyros see no rotation):
    the fused angle moves by at most δ(2ζT/τ + T²/2τ²), under a sixth of δ, and settles back."""
    delta, burst = np.radians(5.0), 10
    angle = np.zeros((1000, 2))
    angle[100:100 + burst] += delta
    fused, _ = run_fuse(angle, np.zeros((1000, 2)))
    T = burst * 0.01
    bound = delta * (2 * T / TAU + T**2 / (2 * TAU**2))
    assert np.abs(fused).max() <= bound < delta / 6
    assert np.abs(fused[-1]).max() < 0.02 * bound


def test_a_bending_oscillation_in_the_inclinometer_is_attenuated_by_the_crossover() -> None:
    """A 2 Hz, 1° oscillation in the inclinometer reading (the boom's mode through a MEMS sensor)
    leaves at most about kp/ω of it in the fused angle."""
    t = np.arange(3000) * 0.01
    wobble = np.radians(1.0) * np.sin(2 * np.pi * 2.0 * t)
    fused, _ = run_fuse(np.stack([wobble, wobble], axis=1), np.zeros((3000, 2)))
    left = np.abs(fused[1000:]).max() / np.radians(1.0)
    assert left <= 1.2 * KP[0] / (2 * np.pi * 2.0)


def fused_cfg(cfg: Config, chain: Chain, sensors: JointSensors, compensate: bool = False) -> Estimator:
    est = calibrated(cfg, chain, sensors)
    fusion = est.cfg.fusion.model_copy(
        update={"enabled": True, "latency_s": 0.0, "compensate_acceleration": compensate})
    return Estimator(chain, est.cfg.model_copy(update={"fusion": fusion}))


def mems_gyro_sensors(cfg: Config, chain: Chain, mems: bool) -> JointSensors:
    joints = {n: sc.model_copy(update={"acceleration_error": mems}) if sc.kind == "inclinometer"
              else sc for n, sc in cfg.sim.sensors.joints.items()}
    sc = cfg.sim.sensors.model_copy(update={
        "joints": joints, "gyro": cfg.sim.sensors.gyro.model_copy(update={"enabled": True})})
    return JointSensors(chain, sc, perfect(nominal_sensors(sc, chain)), 0.002)


@settings(max_examples=15, deadline=None)
@given(swing=st.floats(-1.2, 1.2), pitch=st.floats(-1.5, 1.5),
       v=st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3))
def test_gyro_rates_round_trip_to_the_inclinometer_joints_velocities(
    cfg: Config, chain: Chain, swing: float, pitch: float, v: list[float]
) -> None:
    """With the swing out the second boom's gyro sees lift, pitch, swing and slew together; the
    estimator solves the lift and pitch velocities back, given the swing's and slew's."""
    sim = mems_gyro_sensors(cfg, chain, mems=False)
    sim = JointSensors(chain, cfg.sim.sensors.model_copy(update={"gyro": cfg.sim.sensors.gyro.model_copy(
        update={"enabled": True, "noise_density_deg_s_rthz": 0.0, "resolution_deg_s": 1e-9,
                "lowpass_hz": 1000.0, "latency_s": 0.0})}),
        replace(sim.p, gyro_bias=np.zeros(2)), 0.002)
    est = fused_cfg(cfg, chain, sim)
    q = Q0.copy()
    q[[PITCH, SWING]] = pitch, swing
    vel = np.zeros(8)
    vel[[0, LIFT, PITCH, SWING]] = 0.1, v[0], v[1], v[2]
    trail = q + vel * 0.002 * np.arange(-1, 2)[:, None]
    s = sim.step(sim.initial_state(trail[0], trail[0]), trail[1:], trail[1:])
    rates = sim.read(s, np.random.default_rng(0))[8:]
    got = est.joint_rates(trail[1], rates, vel)
    # the simulated gyro differences link frames 2 ms apart: O(ω²h) off, 2e-4 rad/s at 0.3 rad/s
    assert got == pytest.approx(vel[[LIFT, PITCH]], abs=5e-4)


def test_fusion_rejects_the_mems_acceleration_error_of_a_lift_start(cfg: Config, chain: Chain) -> None:
    """The lift accelerates at 0.5 rad/s² for 0.3 s, then runs at 0.15 rad/s: a MEMS inclinometer
    3 m out reads about rα/g = 9° off meanwhile, and rω²/g = 0.4° off at speed. Read directly,
    the lift estimate errs by several degrees; fused with the gyro (real noise and 0.05 °/s bias)
    by under a third of that (a 0.3 s acceleration is not short against the 2 s crossover); with
    the acceleration compensated as well, by under a twentieth (what is left comes from the
    instants the acceleration steps: the compensation sees them through the gyro's 8 ms and its
    own 18 ms filter, this inclinometer at once)."""
    rng = np.random.default_rng(0)

    def worst(fusion: bool, compensate: bool = False) -> float:
        sim = mems_gyro_sensors(cfg, chain, mems=True)
        est = fused_cfg(cfg, chain, sim, compensate) if fusion else calibrated(cfg, chain, sim)
        q = Q0.copy()
        s = sim.initial_state(q, q)
        est.reset(sim.read(s, rng)[: est.channels], q)
        v, errs = 0.0, []
        for _ in range(150):
            trail = np.repeat(q[None], 5, axis=0)
            for i in range(5):
                v = min(v + 0.5 * 0.002, 0.15)
                q = q.copy()
                q[LIFT] += v * 0.002
                trail[i] = q
            s = sim.step(s, trail, trail)
            js = est.update(sim.read(s, rng)[: est.channels], 0.01)
            errs.append(js.q[LIFT] - q[LIFT])
        return float(np.degrees(np.max(np.abs(errs))))

    raw, fused, compensated = worst(False), worst(True), worst(True, True)
    assert raw > 3.0
    assert fused < raw / 3
    assert compensated < raw / 20


def test_predicted_acceleration_error_is_what_the_mems_inclinometer_reads(
    cfg: Config, chain: Chain
) -> None:
    """The estimator's model of the MEMS error (tilt under accel + g·ẑ at its lever arm) equals
    the simulated sensor's, the lever arms in control.toml being the ones in sim.toml."""
    sim = mems_gyro_sensors(cfg, chain, mems=True)
    est = fused_cfg(cfg, chain, sim, True)
    q = Q0.copy()
    q[SWING] = 0.4
    accel = np.array([[0.5, -0.3, 1.0], [-1.0, 0.8, 0.4]])
    g = np.array([0.0, 0.0, 9.80665])
    truth = sim.true_values(q[None], q[None], (accel + g)[None])[0] - sim.true_values(q[None], q[None])[0]
    assert est.acceleration_error(q, accel) == pytest.approx(truth[[LIFT, PITCH]], abs=1e-12)
    p_sim = np.array([t.frame(q[None])[2][0] for t in sim.tilts])
    v = np.zeros(8)
    v[LIFT] = 0.2
    p_next = np.array([t.frame((q + v * 1e-6)[None])[2][0] for t in sim.tilts])
    assert est.point_velocity(q, v) == pytest.approx((p_next - p_sim) / 1e-6, abs=1e-5)


def test_fusion_without_gyro_readings_is_an_error(cfg: Config, chain: Chain, sensors: JointSensors) -> None:
    est = fused_cfg(cfg, chain, sensors)
    with pytest.raises(ValueError, match=r"10 finite numbers \(8 sensors, then 2 gyros\)"):
        est.reset(sensors.read(sensors.initial_state(Q0, Q0), np.random.default_rng(0)), Q0)

"""The simulated joint sensors: what each kind reads, its signal chain (low-pass, latency, offset,
noise, resolution), the MEMS acceleration error, randomisation and config checks."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.config import Config
from daemon.kinematics.chain import Chain
from drivers.sim.machine_settings import SensorsConfig
from drivers.sim.sensors import (
    JointSensors,
    SensorConfigError,
    SensorParams,
    nominal_sensors,
    randomised_sensors,
)

SLEW, LIFT, TELE1, PITCH, SWING = 0, 1, 2, 3, 4
STEP = 0.002
Q0 = np.array([0.2, 0.5, 1.0, -0.8, 0.0, 0.5, 0.3, 0.1])


def ideal(p: SensorParams) -> SensorParams:
    """No offset, noise, filter or latency, and a very fine resolution."""
    return replace(
        p,
        offset=np.zeros(8),
        noise=np.zeros(8),
        resolution=np.full(8, 1e-12),
        lowpass_hz=np.full(8, 1000.0),
        latency_s=np.zeros(8),
    )


@pytest.fixture(scope="module")
def params(cfg: Config, chain: Chain) -> SensorParams:
    return nominal_sensors(cfg.sim.sensors, chain)


def test_shipped_sensor_table_equals_the_schema_defaults(cfg: Config) -> None:
    assert cfg.sim.sensors == SensorsConfig()


@settings(max_examples=25, deadline=None)
@given(lift=st.floats(-0.3, 1.3), pitch=st.floats(-1.9, 1.9), slew=st.floats(-1.5, 1.5))
def test_inclinometers_read_the_absolute_tilt_of_their_links(
    cfg: Config, chain: Chain, lift: float, pitch: float, slew: float
) -> None:
    """With the swing at zero the main boom's tilt is the lift angle and the second boom's is
    lift + pitch, whatever the slew (the carrier stands level)."""
    sensors = JointSensors(
        chain, cfg.sim.sensors, ideal(nominal_sensors(cfg.sim.sensors, chain)), STEP
    )
    q = Q0.copy()
    q[[SLEW, LIFT, PITCH, SWING]] = slew, lift, pitch, 0.0
    r = sensors.read(sensors.initial_state(q, q), np.random.default_rng(0))
    assert r[LIFT] == pytest.approx(lift, abs=1e-9)
    wrapped = (lift + pitch + np.pi) % (2 * np.pi) - np.pi
    assert r[PITCH] == pytest.approx(wrapped, abs=1e-9)
    assert r[SLEW] == pytest.approx(slew, abs=1e-9)


def test_inclinometer_sees_bending_the_encoder_does_not(cfg: Config, chain: Chain) -> None:
    sensors = JointSensors(
        chain, cfg.sim.sensors, ideal(nominal_sensors(cfg.sim.sensors, chain)), STEP
    )
    link = Q0.copy()
    link[[LIFT, SLEW]] += 0.01  # the boom's flex, vertical and lateral
    r = sensors.read(sensors.initial_state(Q0, link), np.random.default_rng(0))
    assert r[LIFT] == pytest.approx(Q0[LIFT] + 0.01, abs=1e-9)
    assert r[SLEW] == pytest.approx(Q0[SLEW], abs=1e-9)


def test_reading_is_true_value_plus_offset_quantised(
    cfg: Config, chain: Chain, params: SensorParams
) -> None:
    sensors = JointSensors(chain, cfg.sim.sensors, replace(params, noise=np.zeros(8)), STEP)
    r = sensors.read(sensors.initial_state(Q0, Q0), np.random.default_rng(0))
    truth = sensors.true_values(Q0[None], Q0[None])[0] + params.offset
    assert np.all(np.abs(r - truth) <= params.resolution / 2 + 1e-15)
    assert np.allclose(np.round(r / params.resolution), r / params.resolution, atol=1e-6)


def test_noise_has_the_configured_spread(cfg: Config, chain: Chain, params: SensorParams) -> None:
    p = replace(params, resolution=np.full(8, 1e-12))
    sensors = JointSensors(chain, cfg.sim.sensors, p, STEP)
    s = sensors.initial_state(Q0, Q0)
    rng = np.random.default_rng(1)
    r = np.array([sensors.read(s, rng) for _ in range(4000)])
    assert r.std(axis=0)[LIFT] == pytest.approx(params.noise[LIFT], rel=0.05)


def test_a_change_shows_after_the_latency_and_settles_through_the_lowpass(
    cfg: Config, chain: Chain, params: SensorParams
) -> None:
    p = replace(ideal(params), latency_s=np.full(8, 0.010), lowpass_hz=np.full(8, 20.0))
    sensors = JointSensors(chain, cfg.sim.sensors, p, STEP)
    s = sensors.initial_state(Q0, Q0)
    q1 = Q0.copy()
    q1[TELE1] += 0.1
    trail = np.repeat(q1[None], 1, axis=0)
    seen = []
    for _ in range(60):
        s = sensors.step(s, trail, trail)
        seen.append(sensors.read(s, np.random.default_rng(0))[TELE1] - Q0[TELE1])
    seen = np.array(seen)
    first = int(np.argmax(seen > 1e-9))
    assert first * STEP == pytest.approx(0.010, abs=STEP / 2)
    tau = 1 / (2 * np.pi * 20.0)
    k63 = int(np.argmax(seen > 0.1 * (1 - np.exp(-1))))
    assert (k63 - first + 1) * STEP == pytest.approx(tau, abs=STEP)


def test_mems_inclinometer_errs_while_accelerating_and_not_at_rest(
    cfg: Config, chain: Chain
) -> None:
    joints = dict(cfg.sim.sensors.joints)
    joints["lift"] = joints["lift"].model_copy(update={"acceleration_error": True})
    mems_cfg = cfg.sim.sensors.model_copy(update={"joints": joints})
    p = ideal(nominal_sensors(mems_cfg, chain))
    mems = JointSensors(chain, mems_cfg, p, STEP)
    fused = JointSensors(
        chain, cfg.sim.sensors, ideal(nominal_sensors(cfg.sim.sensors, chain)), STEP
    )
    rng = np.random.default_rng(0)
    sm, sf = mems.initial_state(Q0, Q0), fused.initial_state(Q0, Q0)
    assert mems.read(sm, rng)[LIFT] == pytest.approx(fused.read(sf, rng)[LIFT], abs=1e-12)
    # slew accelerating at 0.5 rad/s²: the point on the boom is pushed sideways and back
    t = np.arange(1, 51) * STEP
    trail = np.repeat(Q0[None], 50, axis=0)
    trail[:, SLEW] += 0.25 * t**2
    trail[:, LIFT] += 0.2 * t**2
    sm, sf = mems.step(sm, trail, trail), fused.step(sf, trail, trail)
    err = mems.read(sm, rng)[LIFT] - fused.read(sf, rng)[LIFT]
    assert abs(np.degrees(err)) > 0.05


def test_randomised_sensors_draw_offsets_from_their_ranges(cfg: Config, chain: Chain) -> None:
    a = randomised_sensors(cfg.sim.sensors, chain, np.random.default_rng(3))
    b = randomised_sensors(cfg.sim.sensors, chain, np.random.default_rng(3))
    assert np.array_equal(a.offset, b.offset)
    lift = cfg.sim.sensors.joints["lift"]
    assert lift.offset_range_deg is not None
    assert lift.offset_range_deg[0] <= np.degrees(a.offset[LIFT]) <= lift.offset_range_deg[1]
    spread = cfg.sim.sensors.random.latency_spread_s
    nominal = nominal_sensors(cfg.sim.sensors, chain)
    assert np.all(np.abs(a.latency_s - nominal.latency_s) <= spread + 1e-12)


def test_a_draw_wire_sensor_on_a_revolute_joint_is_an_error(cfg: Config, chain: Chain) -> None:
    joints = dict(cfg.sim.sensors.joints)
    joints["slew"] = joints["tele1"]
    bad = cfg.sim.sensors.model_copy(update={"joints": joints})
    with pytest.raises(SensorConfigError, match="slew"):
        nominal_sensors(bad, chain)


def test_a_missing_sensor_is_an_error(cfg: Config, chain: Chain) -> None:
    joints = {k: v for k, v in cfg.sim.sensors.joints.items() if k != "roll"}
    bad = cfg.sim.sensors.model_copy(update={"joints": joints})
    with pytest.raises(SensorConfigError, match="missing: roll"):
        nominal_sensors(bad, chain)


def test_inclinometer_keys_on_an_encoder_are_an_error() -> None:
    with pytest.raises(ValueError, match="inclinometers only"):
        SensorsConfig.model_validate(
            {
                "joints": {
                    "slew": {
                        "kind": "encoder",
                        "resolution_deg": 0.01,
                        "noise_deg": 0.0,
                        "offset_deg": 0.0,
                        "offset_range_deg": [0.0, 0.0],
                        "link": "lift",
                    }
                }
            }
        )


def gyro_sensors(cfg: Config, chain: Chain, **gyro: float) -> JointSensors:
    """Ideal joint sensors with the rate gyros on (their parameters as shipped unless given)."""
    sc = cfg.sim.sensors.model_copy(
        update={"gyro": cfg.sim.sensors.gyro.model_copy(update={"enabled": True, **gyro})})
    p = ideal(nominal_sensors(sc, chain))
    if "bias_deg_s" in gyro:
        p = replace(p, gyro_bias=np.full(2, np.radians(gyro["bias_deg_s"])))
    return JointSensors(chain, sc, p, STEP)


IDEAL_GYRO = {"noise_density_deg_s_rthz": 0.0, "bias_deg_s": 0.0, "bias_walk_deg_s_rts": 0.0,
              "resolution_deg_s": 1e-9, "lowpass_hz": 1000.0, "latency_s": 0.0}


def test_shipped_gyros_are_off_and_readings_keep_one_value_per_joint(
    cfg: Config, chain: Chain, params: SensorParams
) -> None:
    assert not cfg.sim.sensors.gyro.enabled
    sensors = JointSensors(chain, cfg.sim.sensors, params, STEP)
    assert sensors.read(sensors.initial_state(Q0, Q0), np.random.default_rng(0)).shape == (8,)


@settings(max_examples=15, deadline=None)
@given(lift=st.floats(-0.3, 1.2), pitch=st.floats(-1.5, 1.5), v_lift=st.floats(-0.3, 0.3),
       v_pitch=st.floats(-0.4, 0.4), v_slew=st.floats(-0.3, 0.3))
def test_gyros_read_the_tilt_rate_of_their_links(
    cfg: Config, chain: Chain, lift: float, pitch: float, v_lift: float, v_pitch: float,
    v_slew: float
) -> None:
    """With the swing straight the gyros' side axes are horizontal: each reads d(tilt)/dt of its
    inclinometer (the lift's = lift rate, the second boom's = lift + pitch rate), slewing aside."""
    sensors = gyro_sensors(cfg, chain, **IDEAL_GYRO)
    q = Q0.copy()
    q[[LIFT, PITCH]] = lift, pitch
    v = np.zeros(8)
    v[[SLEW, LIFT, PITCH]] = v_slew, v_lift, v_pitch
    s = sensors.initial_state(q, q)
    trail = q + v * STEP * np.arange(1, 6)[:, None]
    s = sensors.step(s, trail, trail)
    rates = sensors.read(s, np.random.default_rng(0))[8:]
    assert rates == pytest.approx([v_lift, v_lift + v_pitch], abs=1e-5)


def test_gyro_reading_is_rate_plus_bias_with_its_noise_and_resolution(
    cfg: Config, chain: Chain
) -> None:
    g = cfg.sim.sensors.gyro
    sensors = gyro_sensors(cfg, chain, bias_walk_deg_s_rts=0.0, bias_deg_s=0.05)
    s = sensors.initial_state(Q0, Q0)
    rng = np.random.default_rng(1)
    rates = np.degrees(np.array([sensors.read(s, rng)[8:] for _ in range(4000)]))
    sigma = g.noise_density_deg_s_rthz * np.sqrt(np.pi / 2 * g.lowpass_hz)
    assert rates.mean(axis=0) == pytest.approx([0.05, 0.05], abs=4 * sigma / np.sqrt(4000))
    assert rates.std(axis=0) == pytest.approx([sigma, sigma], rel=0.1)
    steps = rates / g.resolution_deg_s
    assert np.allclose(steps, np.round(steps), atol=1e-6)


def test_gyro_bias_walks_by_its_random_walk_and_repeats_for_a_seed(
    cfg: Config, chain: Chain
) -> None:
    """After T seconds the bias has moved by about walk·√T (spread over seeds); one seed, one walk."""
    walk, seconds = 0.01, 4.0
    trail = np.repeat(Q0[None], 50, axis=0)  # 0.1 s of integration steps at rest

    def bias_after(seed: int) -> np.ndarray:
        sensors = gyro_sensors(cfg, chain, **{**IDEAL_GYRO, "bias_walk_deg_s_rts": walk,
                                              "drift_seed": seed})
        s = sensors.initial_state(Q0, Q0)
        for _ in range(int(seconds / 0.1)):
            s = sensors.step(s, trail, trail)
        return np.degrees(s.gyro_bias)

    moved = np.array([bias_after(seed) for seed in range(40)]).ravel()
    assert moved.std() == pytest.approx(walk * np.sqrt(seconds), rel=0.3)
    assert np.array_equal(bias_after(7), bias_after(7))


def test_randomised_gyro_biases_come_from_their_range_and_leave_other_draws_alone(
    cfg: Config, chain: Chain
) -> None:
    on = cfg.sim.sensors.model_copy(
        update={"gyro": cfg.sim.sensors.gyro.model_copy(update={"enabled": True})})
    a = randomised_sensors(on, chain, np.random.default_rng(5))
    b = randomised_sensors(cfg.sim.sensors, chain, np.random.default_rng(5))
    lo, hi = np.radians(on.gyro.bias_range_deg_s)
    assert a.gyro_bias.shape == (2,) and np.all((lo <= a.gyro_bias) & (a.gyro_bias <= hi))
    assert np.array_equal(a.offset, b.offset) and b.gyro_bias.shape == (0,)


def test_a_gyro_bias_outside_its_range_is_an_error() -> None:
    with pytest.raises(ValueError, match="bias_range_deg_s"):
        SensorsConfig.model_validate({"gyro": {"bias_deg_s": 0.5, "bias_range_deg_s": [-0.1, 0.1]}})

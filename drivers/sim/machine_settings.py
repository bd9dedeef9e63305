"""Schema of the simulated hydraulic machine: tables [plant] and [sensors] of config/sim.toml.

Every parameter of the joint and sensor models lives here with its nominal value (the default plant,
equal to the shipped TOML) and, where a real machine would differ, the range a randomised plant is
drawn from (brief §5's published ranges). Joint tables are keyed by the joint names of
config/machine.toml; revolute joints use ``*_deg`` keys and prismatic joints ``*_m`` keys, which
:mod:`drivers.sim.plant` and :mod:`drivers.sim.sensors` check against the chain.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, Field, model_validator

from daemon.schema import StrictModel


def _ordered(r: tuple[float, float]) -> tuple[float, float]:
    if not r[0] <= r[1]:
        raise ValueError(f"range [{r[0]}, {r[1]}]: the lower bound is above the upper bound")
    return r


Range = Annotated[tuple[float, float], AfterValidator(_ordered)]
AxisName = Literal["+x", "-x", "+y", "-y", "+z", "-z"]


class ValveJointConfig(StrictModel):
    """One joint's drive: valve command → transport delay → spool lag with rate limit → deadband →
    load-dependent flow saturation → actuator lag (acceleration limited by the relief pressure) →
    Coulomb friction."""

    transport_delay_s: float = Field(0.020, ge=0.0, le=0.2)
    spool_lag_s: float = Field(0.050, gt=0.0, le=0.5, description="spool first-order time constant")
    spool_rate_per_s: float = Field(
        10.0, gt=0.0, le=100.0, description="largest spool speed, full strokes per second"
    )
    deadband: float = Field(
        0.12, ge=0.0, le=0.5, description="spool overlap, fraction of full stroke"
    )
    saturation: float = Field(
        0.9, gt=0.1, le=1.0, description="effective opening at which the flow saturates"
    )
    actuator_lag_s: float = Field(0.050, gt=0.0, le=0.5, description="oil compliance and inertia")
    accel_time_s: float = Field(
        0.3, gt=0.01, le=5.0,
        description="time to full speed at the relief pressure: the joint's acceleration limit")
    max_speed_deg_s: float | None = Field(
        None, gt=0.0, le=90.0, description="unloaded full-flow speed, revolute"
    )
    max_speed_m_s: float | None = Field(
        None, gt=0.0, le=2.0, description="unloaded full-flow speed, prismatic"
    )
    load_ratio: float = Field(
        0.0,
        ge=0.0,
        le=0.9,
        description="load pressure / supply pressure when the joint lifts the boom straight up",
    )
    pressure_compensated: bool = Field(
        False, description="flow independent of the load (no lift/lower asymmetry)"
    )
    friction: float = Field(
        0.05, ge=0.0, le=0.5,
        description="Coulomb friction as a fraction of the drive's largest force (at the relief pressure)",
    )

    @model_validator(mode="after")
    def _one_speed(self) -> ValveJointConfig:
        if (self.max_speed_deg_s is None) == (self.max_speed_m_s is None):
            raise ValueError(
                "give exactly one of max_speed_deg_s (revolute) or max_speed_m_s (prismatic)"
            )
        return self


def _joint(speed: float, load: float, prismatic: bool = False) -> ValveJointConfig:
    key = "max_speed_m_s" if prismatic else "max_speed_deg_s"
    return ValveJointConfig.model_validate({key: speed, "load_ratio": load})


def _reference_joints() -> dict[str, ValveJointConfig]:
    return {
        "slew": _joint(20.0, 0.0),
        "lift": _joint(15.0, 0.4),
        "tele1": _joint(0.4, 0.3, True),
        "pitch": _joint(25.0, 0.3),
        "swing": _joint(25.0, 0.1),
        "tele2": _joint(0.5, 0.2, True),
        "roll": _joint(30.0, 0.05),
        "tilt": _joint(30.0, 0.1),
    }


class PlantRandomConfig(StrictModel):
    """Ranges a randomised plant draws each joint's parameters from (uniform, independently)."""

    transport_delay_s: Range = (0.010, 0.040)
    spool_lag_s: Range = (0.030, 0.100)
    spool_rate_per_s: Range = (5.0, 20.0)
    deadband: Range = (0.05, 0.25)
    saturation: Range = (0.8, 1.0)
    actuator_lag_s: Range = (0.020, 0.100)
    accel_time_s: Range = (0.2, 0.5)
    speed_scale: Range = Field((0.8, 1.2), description="factor on the nominal full-flow speed")
    load_scale: Range = Field((0.5, 1.5), description="factor on the nominal load ratio")
    friction: Range = (0.02, 0.10)


class BendingConfig(StrictModel):
    """The boom's first bending mode, vertical and lateral: a damped oscillator per plane, driven by
    the acceleration of the joint that swings the boom in that plane, adding a root rotation."""

    enabled: bool = True
    frequency_hz: float = Field(2.0, gt=0.1, le=20.0)
    damping_ratio: float = Field(0.1, gt=0.0, le=1.0)
    participation: float = Field(
        1.0,
        ge=0.0,
        le=2.0,
        description="flex acceleration per unit joint acceleration (1 = lumped tip mass)",
    )
    vertical_joint: str = "lift"
    lateral_joint: str = "slew"
    frequency_range_hz: Range = (1.0, 3.0)
    damping_range: Range = (0.05, 0.15)


class PlantConfig(StrictModel):
    """The hydraulic joints."""

    step_s: float = Field(
        0.002,
        gt=0.0,
        le=0.01,
        description="integration step; a call's dt is split into steps no longer than this",
    )
    joints: dict[str, ValveJointConfig] = Field(default_factory=_reference_joints)
    random: PlantRandomConfig = PlantRandomConfig()
    bending: BendingConfig = BendingConfig()


class SensorConfig(StrictModel):
    """One joint's sensor. Angles for inclinometers and encoders (``*_deg``), metres for draw-wire
    sensors (``*_m``). ``offset`` is the sensor's true zero error in the nominal plant;
    ``offset_range`` the interval a randomised plant draws it from."""

    kind: Literal["inclinometer", "encoder", "draw_wire"]
    resolution_deg: float | None = Field(None, gt=0.0, le=1.0)
    noise_deg: float | None = Field(
        None, ge=0.0, le=1.0, description="white noise, standard deviation"
    )
    offset_deg: float | None = Field(None, ge=-10.0, le=10.0)
    offset_range_deg: Range | None = None
    resolution_m: float | None = Field(None, gt=0.0, le=0.01)
    noise_m: float | None = Field(None, ge=0.0, le=0.01)
    offset_m: float | None = Field(None, ge=-0.1, le=0.1)
    offset_range_m: Range | None = None
    lowpass_hz: float = Field(20.0, gt=0.1, le=1000.0, description="internal first-order filter")
    latency_s: float = Field(
        0.010, ge=0.0, le=0.1, description="from sampling to the reading on the bus"
    )
    link: str | None = Field(None, description="inclinometer: the link whose frame it sits on")
    forward_axis: AxisName | None = Field(
        None, description="inclinometer: link-frame axis of its sensing direction"
    )
    up_axis: AxisName | None = Field(
        None, description="inclinometer: link-frame axis that points up at zero tilt"
    )
    position_m: float = Field(
        0.0,
        ge=-20.0,
        le=20.0,
        description="inclinometer: distance from the frame origin along forward_axis",
    )
    acceleration_error: bool = Field(
        False,
        description="inclinometer: MEMS, reads specific force, not gravity (errs under acceleration)",
    )

    @model_validator(mode="after")
    def _fields_match_kind(self) -> SensorConfig:
        angle = self.kind != "draw_wire"
        unit, other = ("deg", "m") if angle else ("m", "deg")
        wrong = [
            f"{k}_{other}"
            for k in ("resolution", "noise", "offset", "offset_range")
            if getattr(self, f"{k}_{other}") is not None
        ]
        missing = [
            f"{k}_{unit}"
            for k in ("resolution", "noise", "offset", "offset_range")
            if getattr(self, f"{k}_{unit}") is None
        ]
        if wrong or missing:
            raise ValueError(
                f"a {self.kind} needs {', '.join(missing) or 'no more keys'} and takes "
                f"no {', '.join(wrong) or 'other unit keys'} (angles in *_deg, lengths in *_m)"
            )
        incl = ("link", "forward_axis", "up_axis")
        if self.kind == "inclinometer":
            if any(getattr(self, k) is None for k in incl):
                raise ValueError("an inclinometer needs link, forward_axis and up_axis")
            assert self.forward_axis is not None and self.up_axis is not None
            if self.forward_axis[1] == self.up_axis[1]:
                raise ValueError("forward_axis and up_axis must be different axes")
        elif any(getattr(self, k) is not None for k in incl) or self.acceleration_error:
            raise ValueError(
                "link, forward_axis, up_axis and acceleration_error apply to inclinometers only"
            )
        lo, hi = self.offset_range_deg if angle else self.offset_range_m  # type: ignore[misc]
        off = self.offset_deg if angle else self.offset_m
        assert off is not None
        if not lo <= off <= hi:
            raise ValueError(f"offset {off} is outside its offset_range [{lo}, {hi}]")
        return self


def _encoder(bits: int, offset: float) -> SensorConfig:
    res = 360.0 / 2**bits
    return SensorConfig(
        kind="encoder",
        resolution_deg=res,
        noise_deg=0.0,
        offset_deg=offset,
        offset_range_deg=(round(offset - 0.02, 9), offset),
        lowpass_hz=200.0,
        latency_s=0.005,
    )


def _inclinometer(link: str, up: AxisName, position: float, offset: float) -> SensorConfig:
    return SensorConfig(
        kind="inclinometer",
        resolution_deg=0.01,
        noise_deg=0.01,
        offset_deg=offset,
        offset_range_deg=(round(offset - 0.04, 9), offset),
        lowpass_hz=20.0,
        latency_s=0.010,
        link=link,
        forward_axis="+z",
        up_axis=up,
        position_m=position,
    )


def _draw_wire(offset: float) -> SensorConfig:
    return SensorConfig(
        kind="draw_wire",
        resolution_m=0.0001,
        noise_m=0.0001,
        offset_m=offset,
        offset_range_m=(round(offset - 0.0004, 9), offset),
        lowpass_hz=100.0,
        latency_s=0.005,
    )


def _reference_sensors() -> dict[str, SensorConfig]:
    return {
        "slew": _encoder(16, 0.31),
        "lift": _inclinometer("lift", "+x", 3.0, 0.87),
        "tele1": _draw_wire(0.0032),
        "pitch": _inclinometer("tele2", "-y", -1.0, -0.43),
        "swing": _encoder(16, 0.21),
        "tele2": _draw_wire(0.0022),
        "roll": _encoder(14, -1.19),
        "tilt": _encoder(14, 0.61),
    }


class SensorRandomConfig(StrictModel):
    """What a randomised plant changes in the sensors beyond their offsets."""

    latency_spread_s: float = Field(
        0.002, ge=0.0, le=0.05, description="latency drawn within nominal ± this"
    )


class GyroConfig(StrictModel):
    """A single-axis MEMS rate gyro beside each inclinometer, on the same link: the angular rate
    about the inclinometer's side axis (forward × up), the axis its tilt turns about. Defaults: a
    MEMS IMU gyro at its ±125 °/s range, from the data sheets of BMI160, BMI055, ICM-20602,
    ICM-42688 (noise density 0.003–0.014 °/s/√Hz, bias stability 1.6–10 °/h, zero-rate offset
    ±0.5–3 °/s typical, offset temperature drift 0.005–0.08 °/s/K, 0.004 °/s per LSB) and ADIS16448
    (0.0135 °/s/√Hz). The residual bias after a zero-rate calibration at standstill, ±0.1 °/s, is
    our estimate (the temperature drift over a few kelvin); the low-pass and latency are typical
    settings, not data-sheet figures."""

    enabled: bool = Field(False, description="a gyro on every inclinometer-carrying link")
    noise_density_deg_s_rthz: float = Field(
        0.008, ge=0.0, le=0.1, description="white rate noise, °/s/√Hz")
    bias_deg_s: float = Field(
        0.05, ge=-5.0, le=5.0, description="zero-rate error left after calibration, nominal plant")
    bias_range_deg_s: Range = Field(
        (-0.1, 0.1), description="a randomised plant draws each gyro's bias from this")
    bias_walk_deg_s_rts: float = Field(
        0.0005, ge=0.0, le=0.1, description="bias random walk (rate random walk), °/s/√s")
    resolution_deg_s: float = Field(0.004, gt=0.0, le=1.0)
    lowpass_hz: float = Field(50.0, gt=0.1, le=1000.0, description="internal first-order filter")
    latency_s: float = Field(0.005, ge=0.0, le=0.1, description="sampling to the reading on the bus")
    drift_seed: int = Field(0, ge=0, description="the bias walk's realisation")

    @model_validator(mode="after")
    def _bias_in_range(self) -> GyroConfig:
        lo, hi = self.bias_range_deg_s
        if not lo <= self.bias_deg_s <= hi:
            raise ValueError(f"gyro bias {self.bias_deg_s} is outside bias_range_deg_s [{lo}, {hi}]")
        return self


class SensorsConfig(StrictModel):
    """The joint sensors, one per joint, and the rate gyros beside the inclinometers."""

    joints: dict[str, SensorConfig] = Field(default_factory=_reference_sensors)
    random: SensorRandomConfig = SensorRandomConfig()
    gyro: GyroConfig = GyroConfig()

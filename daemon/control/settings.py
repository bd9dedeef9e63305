"""Schema of config/control.toml: the estimator's calibration, what the controller knows of each
valve, the controllers (plain PID, the paper's fuzzy self-tuning PID, feedforward variants), the
identification probe, the trajectory executor and the paper's tracking experiment.

Joint tables are keyed by the joint names of config/machine.toml; revolute joints take ``*_deg``
keys, prismatic joints ``*_m`` keys (checked against the chain where the cores are built). The
controller's gains are normalised so that one set serves revolute and prismatic joints alike: the
PID's output is a joint *velocity demand* (joint units per second), turned into a valve command by
the valve model, so ``kp`` is in 1/s, ``ki`` in 1/s² and ``kd`` is dimensionless.
"""

from __future__ import annotations

from itertools import pairwise
from typing import Annotated, Literal

from pydantic import AfterValidator, Field, model_validator

from daemon.schema import StrictModel

Mode = Literal["pid", "fuzzy", "ff-pid", "ff-fuzzy"]
AxisName = Literal["+x", "-x", "+y", "-y", "+z", "-z"]
SensorKind = Literal["inclinometer", "encoder", "draw_wire"]


def _ordered(r: tuple[float, float]) -> tuple[float, float]:
    if not r[0] < r[1]:
        raise ValueError(f"range [{r[0]}, {r[1]}]: the lower bound must be below the upper bound")
    return r


Range = Annotated[tuple[float, float], AfterValidator(_ordered)]


class JointEstimateConfig(StrictModel):
    """How one joint's sensor is read: its kind and mounting (inclinometers), its calibration and the
    α-β tracking filter that gives position and velocity."""

    sensor: SensorKind
    link: str | None = Field(None, description="inclinometer: the link it sits on")
    forward_axis: AxisName | None = None
    up_axis: AxisName | None = None
    position_m: float = Field(
        0.0, ge=-20.0, le=20.0,
        description="inclinometer: distance from the frame origin along forward_axis (lever arm)")
    offset_deg: float | None = Field(None, ge=-10.0, le=10.0, description="calibrated zero offset")
    offset_m: float | None = Field(None, ge=-0.1, le=0.1, description="calibrated zero offset")
    latency_s: float = Field(
        0.0, ge=0.0, le=0.2,
        description="sensor latency plus its filter's delay, compensated by extrapolation")
    # 0 < α ≤ 1 and 0 < β ≤ 1 lie inside the α-β filter's stable region (β < 4 − 2α)
    alpha: float = Field(0.5, gt=0.0, le=1.0, description="α-β filter position gain")
    beta: float = Field(0.05, gt=0.0, le=1.0, description="α-β filter velocity gain")

    @model_validator(mode="after")
    def _consistent(self) -> JointEstimateConfig:
        angle = self.sensor != "draw_wire"
        if angle and (self.offset_deg is None or self.offset_m is not None):
            raise ValueError(f"a {self.sensor} is calibrated with offset_deg (not offset_m)")
        if not angle and (self.offset_m is None or self.offset_deg is not None):
            raise ValueError("a draw_wire sensor is calibrated with offset_m (not offset_deg)")
        mount = (self.link, self.forward_axis, self.up_axis)
        if self.sensor == "inclinometer" and any(v is None for v in mount):
            raise ValueError("an inclinometer needs link, forward_axis and up_axis")
        if self.sensor != "inclinometer" and any(v is not None for v in mount):
            raise ValueError("link, forward_axis and up_axis apply to inclinometers only")
        return self


def _enc(offset: float, latency: float = 0.0058) -> JointEstimateConfig:
    return JointEstimateConfig(sensor="encoder", offset_deg=offset, latency_s=latency, alpha=0.5,
                               beta=0.05)


def _incl(link: str, up: AxisName, position: float, offset: float) -> JointEstimateConfig:
    return JointEstimateConfig(sensor="inclinometer", link=link, forward_axis="+z", up_axis=up,
                               position_m=position, offset_deg=offset, latency_s=0.018, alpha=0.4,
                               beta=0.03)


def _wire(offset: float) -> JointEstimateConfig:
    return JointEstimateConfig(sensor="draw_wire", offset_m=offset, latency_s=0.0066, alpha=0.5,
                               beta=0.05)


def _reference_estimates() -> dict[str, JointEstimateConfig]:
    return {"slew": _enc(0.30), "lift": _incl("lift", "+x", 3.0, 0.85), "tele1": _wire(0.0030),
            "pitch": _incl("tele2", "-y", -1.0, -0.45), "swing": _enc(0.20), "tele2": _wire(0.0020),
            "roll": _enc(-1.20, 0.0058), "tilt": _enc(0.60, 0.0058)}


class FusionConfig(StrictModel):
    """Gyro fusion of the inclinometer joints: a complementary filter with bias estimation per
    joint, crossing over from the gyro to the inclinometer at 1/time_constant_s."""

    enabled: bool = Field(
        False, description="the readings carry a rate gyro per inclinometer (sim.toml [sensors.gyro])")
    time_constant_s: float = Field(
        2.0, ge=0.05, le=30.0,
        description="crossover time constant: slower than it, the inclinometer; faster, the gyro")
    damping_ratio: float = Field(1.0, ge=0.3, le=3.0, description="of the angle-bias loop")
    latency_s: float = Field(
        0.008, ge=0.0, le=0.2,
        description="gyro latency plus its filter's delay: the fused angle's, made up by extrapolation")
    compensate_acceleration: bool = Field(
        False, description="MEMS inclinometers: take the estimated motion's acceleration out of their tilt")
    acceleration_filter_s: float = Field(
        0.018, ge=0.0, le=5.0,
        description="low-pass of that acceleration: the inclinometer's own delay (latency + filter)")


class EstimatorConfig(StrictModel):
    """Sensor readings → joint positions and velocities."""

    newton_iterations: int = Field(
        1, ge=1, le=20,
        description="per tick, from the last estimate, to turn inclinometer tilts into joint angles")
    joints: dict[str, JointEstimateConfig] = Field(default_factory=_reference_estimates)
    fusion: FusionConfig = FusionConfig()


class ValveConfig(StrictModel):
    """What the controller knows of one joint's drive before identifying it (the data sheet)."""

    speed_deg_s: float | None = Field(None, gt=0.0, le=90.0, description="full-command speed")
    speed_m_s: float | None = Field(None, gt=0.0, le=2.0, description="full-command speed")
    deadband: float = Field(0.12, ge=0.0, le=0.5, description="command fraction that moves nothing")
    lag_s: float = Field(
        0.125, gt=0.0, le=1.0,
        description="mean delay from command to motion (valve, spool, actuator, sampling)")

    @model_validator(mode="after")
    def _one_speed(self) -> ValveConfig:
        if (self.speed_deg_s is None) == (self.speed_m_s is None):
            raise ValueError("give exactly one of speed_deg_s (revolute) or speed_m_s (prismatic)")
        return self


def _reference_valves() -> dict[str, ValveConfig]:
    deg = {"slew": 20.0, "lift": 15.0, "pitch": 25.0, "swing": 25.0, "roll": 30.0, "tilt": 30.0}
    m = {"tele1": 0.4, "tele2": 0.5}
    out = {k: ValveConfig(speed_deg_s=v) for k, v in deg.items()}
    out.update({k: ValveConfig(speed_m_s=v) for k, v in m.items()})
    order = ("slew", "lift", "tele1", "pitch", "swing", "tele2", "roll", "tilt")
    return {k: out[k] for k in order}


class FuzzyConfig(StrictModel):
    """The paper's fuzzy self-tuning: e and ė scaled onto the universe [-3, 3] of the seven
    linguistic values NB … PB (triangular membership functions peaking at ``centers``), rule tables
    giving ΔKp, ΔKi, ΔKd in [-1, 1] by singleton inference, applied as K = K0·(1 + range·ΔK)."""

    centers: tuple[float, float, float, float, float, float, float] = (-3.0, -2.0, -1.0, 0.0, 1.0,
                                                                       2.0, 3.0)
    error_full_scale: float = Field(
        0.3, gt=0.0, le=1.0,
        description="e maps to ±3 when the nominal P term alone asks for this fraction of full speed")
    rate_full_scale: float = Field(
        0.1, gt=0.0, le=1.0, description="ė maps to ±3 at this fraction of the joint's full speed")
    kp_range: float = Field(0.5, ge=0.0, lt=1.0, description="Kp spans K0·(1 ± kp_range)")
    ki_range: float = Field(0.5, ge=0.0, lt=1.0)
    kd_range: float = Field(0.5, ge=0.0, lt=1.0)

    @model_validator(mode="after")
    def _centres(self) -> FuzzyConfig:
        c = self.centers
        if not all(a < b for a, b in pairwise(c)) or c[3] != 0.0:
            raise ValueError("centers must increase, with ZO at 0")
        if c[0] != -3.0 or c[-1] != 3.0:
            raise ValueError("centers must span the universe [-3, 3] (NB at -3, PB at 3)")
        return self


class ControllerConfig(StrictModel):
    """The joint controllers. Gains follow the SIMC rule for an integrating plant with delay θ
    (Skogestad 2003): kp = 1/(τc + θ) with τc = tau_c_ratio·θ, integral time ti_ratio·(τc + θ).
    θ is the data-sheet lag ([valves]) for pid and fuzzy, the identified lag for ff-* modes."""

    mode: Mode = "ff-fuzzy"
    joint_modes: dict[str, Mode] = Field(
        default_factory=dict, description="per-joint exceptions to mode, by joint name")
    tau_c_ratio: float = Field(1.0, gt=0.1, le=10.0)
    ti_ratio: float = Field(4.0, gt=0.5, le=50.0)
    kd: float = Field(0.05, ge=0.0, le=1.0, description="derivative gain, seconds of velocity")
    derivative_filter_s: float = Field(0.03, ge=0.0, le=1.0)
    output_limit: float = Field(1.0, gt=0.0, le=1.0, description="largest valve command")
    deadband_ramp: float = Field(
        0.003, gt=0.0, le=0.2,
        description="deadband compensation: command width over which the jump is ramped in")
    preview: bool = Field(
        True, description="feedforward the reference velocity one identified lag ahead")
    notch_joints: list[str] = Field(
        default_factory=lambda: ["lift"],
        description="joints whose sensor sees the bending mode: their feedback is notched at the "
        "identified mode and their gain kept below it")
    notch_width: float = Field(0.5, gt=0.01, le=2.0, description="damping ratio of the notch's poles")
    notch_depth: float = Field(0.05, ge=0.0, le=1.0, description="damping ratio of its zeros")
    mode_gain_ratio: float = Field(
        0.2, gt=0.0, le=1.0, description="kp of a notched joint at most this times the mode's ω")
    fuzzy: FuzzyConfig = FuzzyConfig()


class IdentifyConfig(StrictModel):
    """The per-machine probe (valve commands of known shape, measured motion → deadband, gain per
    direction, lag) and the on-line refinement of the gains while the boom tracks."""

    levels: tuple[float, float] = Field((0.3, 0.5), description="the two probe command levels")
    phase_s: float = Field(1.0, gt=0.2, le=5.0, description="duration of each hold")
    ramp_s: float = Field(0.6, gt=0.1, le=5.0, description="duration of each ramp between levels")
    fit_skip_s: float = Field(0.3, ge=0.0, le=4.0, description="start of each hold left out of the fit")
    settle_s: float = Field(0.5, ge=0.0, le=5.0, description="rest before and after the probe")
    mode_joint: str = Field(
        "lift", description="joint pulsed to ring the boom's bending mode, whose sensor sees it")
    pulse: float = Field(0.5, gt=0.0, le=1.0, description="command of the two opposite pulses")
    pulse_s: float = Field(0.15, gt=0.01, le=2.0, description="duration of each pulse")
    ring_s: float = Field(3.0, gt=0.5, le=20.0, description="rest while the mode rings out")
    fallback_mode_hz: float = Field(
        1.0, gt=0.1, le=20.0,
        description="assumed bending mode if the probe cannot measure one (the low end for booms of this class)")
    margin: float = Field(
        0.15, ge=0.0, le=0.45, description="fraction of each joint's range kept from its limits")
    online: bool = True
    forgetting_s: float = Field(20.0, gt=0.5, le=600.0, description="memory of the on-line estimate")
    min_speed_fraction: float = Field(
        0.05, gt=0.0, le=0.5, description="on-line samples need at least this fraction of full speed")
    gain_bounds: Range = Field((0.5, 2.0), description="on-line gain kept within these factors of the probe's")


class ExecutorConfig(StrictModel):
    """Trajectory execution: pausing and stopping slow the path down, never step the valves."""

    stop_time_s: float = Field(
        1.0, gt=0.05, le=10.0, description="time to slow from full path speed to standstill")
    resume_time_s: float = Field(1.0, gt=0.05, le=10.0, description="time to regain full path speed")
    hold_tolerance: float = Field(
        0.002, gt=0.0, le=0.1, description="rad or m: the end is reached when every joint is this close")


class ExperimentConfig(StrictModel):
    """The paper's tracking experiment (§5) before the planner exists: an arc of points right to left
    across a circular tunnel section, at a stand-off, the nozzle pointing at the surface."""

    points: int = Field(80, ge=2, le=2000)
    radius_m: float = Field(5.5, gt=1.0, le=20.0, description="tunnel section radius")
    centre_height_m: float = Field(2.5, ge=-10.0, le=20.0, description="section centre above the boom base")
    distance_m: float = Field(9.0, gt=0.0, le=50.0, description="section plane ahead of the boom base")
    arc_deg: Range = Field((10.0, 170.0), description="from the right springline (0°) over the crown (90°)")
    standoff_m: float = Field(1.0, gt=0.1, le=5.0)
    speed_m_s: float = Field(0.3, gt=0.0, le=2.0, description="nozzle speed along the path")
    lead_s: float = Field(2.0, ge=0.0, le=30.0, description="time to reach path speed from rest, and to stop")
    ik_mode: Literal["redundant", "fixed"] = "redundant"
    approach_slowdown: float = Field(
        1.5, ge=1.0, le=10.0,
        description="the move to the path's start takes this many times the least time the joint limits allow")
    settle_s: float = Field(1.0, ge=0.0, le=30.0, description="closed-loop hold at the start before tracking")


class ControlConfig(StrictModel):
    """Joint control: estimator, valves, controllers, identification, executor, experiment."""

    rate_hz: float = Field(100.0, ge=10.0, le=1000.0, description="control loop rate")
    estimator: EstimatorConfig = EstimatorConfig()
    valves: dict[str, ValveConfig] = Field(default_factory=_reference_valves)
    controller: ControllerConfig = ControllerConfig()
    identify: IdentifyConfig = IdentifyConfig()
    executor: ExecutorConfig = ExecutorConfig()
    experiment: ExperimentConfig = ExperimentConfig()

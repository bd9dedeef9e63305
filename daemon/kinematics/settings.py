"""Schema of config/machine.toml: the boom as a standard D-H table, joint limits and IK settings.

Units are in the key names: ``*_deg`` degrees, ``*_m`` metres, ``*_s`` seconds. A revolute link is
described in degrees, a prismatic one in metres; using the other unit is an error, not a silent
conversion.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from daemon.schema import StrictModel

LinkType = Literal["revolute", "prismatic", "fixed"]

_REVOLUTE_ONLY = ("offset_deg", "min_deg", "max_deg", "max_speed_deg_s", "max_accel_deg_s2")
_PRISMATIC_ONLY = ("offset_m", "min_m", "max_m", "max_speed_m_s", "max_accel_m_s2")


class LinkConfig(StrictModel):
    """One row of the D-H table, A = Rz(θ)·Tz(d)·Tx(a)·Rx(α).

    revolute: θ = q + offset_deg, d = d_m; prismatic: d = q + offset_m, θ = theta_deg;
    fixed (a virtual joint): θ = theta_deg, d = d_m, no joint variable.
    """

    name: str = Field(min_length=1, description="joint name for real joints, e.g. 'slew'")
    type: LinkType
    theta_deg: float = Field(0.0, ge=-360.0, le=360.0, description="constant θ (prismatic/fixed)")
    d_m: float = Field(0.0, ge=-50.0, le=50.0, description="constant d (revolute/fixed)")
    a_m: float = Field(0.0, ge=-50.0, le=50.0)
    alpha_deg: float = Field(ge=-360.0, le=360.0)
    offset_deg: float = Field(0.0, ge=-360.0, le=360.0, description="revolute: θ = q + offset")
    offset_m: float = Field(0.0, ge=-50.0, le=50.0, description="prismatic: d = q + offset")
    min_deg: float | None = Field(None, ge=-360.0, le=360.0)
    max_deg: float | None = Field(None, ge=-360.0, le=360.0)
    min_m: float | None = Field(None, ge=-50.0, le=50.0)
    max_m: float | None = Field(None, ge=-50.0, le=50.0)
    max_speed_deg_s: float | None = Field(None, gt=0.0, le=360.0)
    max_accel_deg_s2: float | None = Field(None, gt=0.0, le=3600.0)
    max_speed_m_s: float | None = Field(None, gt=0.0, le=10.0)
    max_accel_m_s2: float | None = Field(None, gt=0.0, le=100.0)

    @model_validator(mode="after")
    def _units_match_type(self) -> LinkConfig:
        given = self.model_fields_set
        if self.type == "revolute":
            wrong = [k for k in (*_PRISMATIC_ONLY, "theta_deg") if k in given]
            need: tuple[str, ...] = ("min_deg", "max_deg", "max_speed_deg_s", "max_accel_deg_s2")
        elif self.type == "prismatic":
            wrong = [k for k in (*_REVOLUTE_ONLY, "d_m") if k in given]
            need = ("min_m", "max_m", "max_speed_m_s", "max_accel_m_s2")
        else:
            wrong = [k for k in (*_REVOLUTE_ONLY, *_PRISMATIC_ONLY) if k in given]
            need = ()
        if wrong:
            raise ValueError(
                f"link '{self.name}' is {self.type}: key(s) {', '.join(wrong)} do not apply "
                "(revolute joints use *_deg, prismatic joints *_m, fixed links have no limits)"
            )
        missing = [k for k in need if getattr(self, k) is None]
        if missing:
            raise ValueError(f"{self.type} link '{self.name}' needs {', '.join(missing)}")
        lo, hi = (self.min_deg, self.max_deg) if self.type == "revolute" else (self.min_m, self.max_m)
        if lo is not None and hi is not None and not lo < hi:
            raise ValueError(f"link '{self.name}': lower limit {lo} is not below upper limit {hi}")
        return self


class SelectionConfig(StrictModel):
    """The paper's rules for choosing one IK branch (§1.2)."""

    base_weight: float = Field(
        4.0, ge=1.0, le=100.0,
        description="weight of a change in the first joint relative to the last (prefer moving "
        "joints near the end); weights fall linearly along the chain",
    )
    direction_penalty: float = Field(
        1.0, ge=0.0, le=100.0,
        description="extra cost per unit change of a joint that reverses its previous increment",
    )


class RedundantConfig(StrictModel):
    """Damped least squares over all joints for the 5-D nozzle task, with null-space goals."""

    damping: float = Field(0.02, gt=0.0, le=1.0, description="DLS damping λ far from the target")
    max_iterations: int = Field(200, ge=5, le=5000)
    position_tol_m: float = Field(1e-9, gt=0.0, le=1e-2)
    angle_tol_rad: float = Field(1e-9, gt=0.0, le=1e-2)
    max_step_rad: float = Field(0.2, gt=0.0, le=1.0, description="largest step of a revolute joint per iteration")
    max_step_m: float = Field(0.2, gt=0.0, le=2.0, description="largest step of a prismatic joint per iteration")
    rotation_scale_m: float = Field(1.0, gt=0.0, le=20.0, description="metres per radian of spray-axis error")
    null_gain: float = Field(0.5, ge=0.0, le=5.0)
    null_iterations: int = Field(
        8, ge=0, le=1000, description="iterations that also pursue the null-space goals before the task is polished")
    weight_mid_range: float = Field(0.05, ge=0.0, le=100.0, description="pull towards mid-range")
    swing_mobility: float = Field(
        0.2, gt=0.0, le=1.0,
        description="how freely least-motion steps use real joint 5, relative to the other joints")
    weight_swing_zero: float = Field(1.0, ge=0.0, le=100.0, description="pull of real joint 5 towards 0")
    weight_seed: float = Field(1.0, ge=0.0, le=100.0, description="pull towards the seed (smooth motion)")
    wrist_clearance_deg: float = Field(
        25.0, ge=0.0, le=89.0,
        description="keep the tilt this far from lining the spray axis up with the roll axis (wrist singularity)")
    weight_wrist: float = Field(2.0, ge=0.0, le=100.0)
    weight_clearance: float = Field(5.0, ge=0.0, le=1000.0, description="push of the links away from the rock")
    clearance_iterations: int = Field(
        40, ge=0, le=1000, description="iterations the clearance goal may act while a link is too near the rock")
    limit_margin: float = Field(0.05, ge=0.0, le=0.4, description="fraction of range where the limit push starts")
    weight_limits: float = Field(10.0, ge=0.0, le=1000.0)
    min_condition: float = Field(
        1e-3, ge=0.0, le=1.0, description="below this 5-D conditioning a solution is reported singular")


class IKConfig(StrictModel):
    frozen_joints: list[str] = Field(
        default_factory=lambda: ["swing", "tele2"],
        description="real joints frozen by the paper's fixed-joint method (real joints 5 and 6)",
    )
    frozen_values: list[float] = Field(
        default_factory=lambda: [0.0, 0.0], description="their values, rad for revolute, m for prismatic"
    )
    swing_joint: str = Field("swing", description="joint the redundant solver keeps near zero")
    roll_samples: int = Field(72, ge=4, le=3600, description="rolls tried by the 5-D fixed-joint solver")
    path_coarse_spacing_m: float = Field(
        0.5, gt=0.0, le=10.0,
        description="paths: spacing of the points solved in order before the rest are solved in one batch")
    path_smooth_window: int = Field(
        7, ge=0, le=101, description="paths: points in the smoothing window (< 3: no smoothing)")
    path_smooth_rounds: int = Field(2, ge=1, le=10, description="paths: smoothing rounds")
    path_max_step: float = Field(
        0.05, gt=0.0, le=1.0,
        description="paths: largest step of a joint between neighbouring points, as a fraction of its range")
    selection: SelectionConfig = SelectionConfig()
    redundant: RedundantConfig = RedundantConfig()

    @model_validator(mode="after")
    def _pairs(self) -> IKConfig:
        if len(self.frozen_joints) != len(self.frozen_values):
            raise ValueError("frozen_joints and frozen_values must have the same length")
        if self.path_smooth_window >= 3 and self.path_smooth_window % 2 == 0:
            raise ValueError(f"path_smooth_window must be odd (a window centred on its point), "
                             f"got {self.path_smooth_window}")
        return self


AxisName = Literal["+x", "-x", "+y", "-y", "+z", "-z"]


class MountConfig(StrictModel):
    """Where the LiDAR sits: on a link frame, offset in a 'mount frame' (x forward, y left, z up)
    whose axes are named link-frame axes, so that zero angles mean 'looking along the boom'."""

    link: str = Field("tele2", description="the LiDAR rides on the frame after this link")
    forward_axis: AxisName = Field("+z", description="link-frame axis pointing forward along the boom")
    up_axis: AxisName = Field("-y", description="link-frame axis pointing up (at the boom's zero pose)")
    xyz_m: tuple[float, float, float] = (-1.5, 0.0, 0.35)
    rpy_deg: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="nominal roll, pitch, yaw of the LiDAR in the mount frame (extrinsic x-y-z)"
    )

    @model_validator(mode="after")
    def _perpendicular(self) -> MountConfig:
        if self.forward_axis[1] == self.up_axis[1]:
            raise ValueError("forward_axis and up_axis must be different axes")
        return self


class MachineConfig(StrictModel):
    """The boom: its D-H table in base-to-tip order, virtual joints included."""

    name: str = "reference boom"
    links: list[LinkConfig] = Field(min_length=1, max_length=32)
    ik: IKConfig = IKConfig()
    lidar_mount: MountConfig = MountConfig()

    @model_validator(mode="after")
    def _names(self) -> MachineConfig:
        names = [link.name for link in self.links]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"link names must be unique: {', '.join(dup)}")
        joints = {link.name for link in self.links if link.type != "fixed"}
        for name in [*self.ik.frozen_joints, self.ik.swing_joint]:
            if name not in joints:
                raise ValueError(f"ik refers to '{name}', which is not a real joint of this machine")
        if self.lidar_mount.link not in names:
            raise ValueError(f"lidar_mount.link = '{self.lidar_mount.link}' is not a link of this machine")
        return self

"""Schema of config/spray.toml: the target surface, the paper's slicing planner, the deposition
model, the time parameterisation, the joint trajectory and the thickness measurement.

Rebound defaults sit inside the ACI 506 ranges quoted in the brief (walls 15–30 %, overhead
25–50 %); the flow is a mid-range wet-mix boom output (4–30 m³/h); the footprint (σ ≈ 0.15 m at
1 m) is a jet of about 0.35 m diameter (full width at half maximum) at the surface.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from daemon.schema import StrictModel


class TargetConfig(StrictModel):
    """The surface to spray ("待喷面"): walls and crown between two stations, and the layer."""

    start_ahead_m: float = Field(8.0, ge=-100.0, le=100.0, description="the section starts this "
                                 "far along the axis ahead of the boom base")
    length_m: float = Field(6.0, gt=0.1, le=100.0, description="length of the section")
    min_height_m: float = Field(0.3, ge=0.0, le=10.0, description="lining above this height over "
                                "the floor (the floor and the wall foot are not sprayed)")
    face_clearance_m: float = Field(0.5, ge=0.0, le=20.0, description="where the face is known, "
                                    "the section ends at least this far before it")
    thickness_mm: float = Field(100.0, gt=0.0, le=1000.0, description="layer to build")
    tolerance_mm: float = Field(20.0, gt=0.0, le=500.0, description="± band for '% within "
                                "tolerance' and deficits for re-planning")
    fill_overbreak: bool = Field(False, description="also fill the rock outside the design line "
                                 "(required = layer + overbreak)")


class PathConfig(StrictModel):
    """The paper's planner: cutting planes ⟂ axis, mutually nearest pairs, offset along normals."""

    spacing_m: float | Literal["jet", "uniform"] = Field(
        "uniform", description="distance between cutting planes: 'jet' the jet diameter (the "
        "paper), 'uniform' the jet diameter or less so that the ripple between arcs stays below "
        "deposition.max_ripple_cv, or a number of metres")
    standoff_m: float = Field(1.0, ge=0.3, le=3.0, description="nozzle to surface along the axis")
    edge_margin_m: float = Field(0.05, ge=0.0, le=2.0, description="the arcs cover the section "
                                 "extended by this at both ends, so its edges are not thin")
    arc_min_height_m: float = Field(0.1, ge=0.0, le=10.0, description="arcs end this high above "
                                    "the floor")
    profile_step_m: float = Field(0.05, gt=0.005, le=0.5, description="bins along an arc for its "
                                  "profile (and the fine path before even spacing)")
    point_spacing_m: float = Field(0.1, gt=0.01, le=2.0, description="even spacing of the nozzle "
                                   "points along an arc")
    smoothing_m: float = Field(0.15, ge=0.0, le=5.0, description="Gaussian σ along the arc of "
                               "the profile and the spray axis: the nozzle ignores smaller bumps")
    normal_sigma_m: float | None = Field(None, gt=0.0, le=2.0, description="the surface normal is "
                                         "averaged over a Gaussian of this σ (default: the "
                                         "footprint's σ at the stand-off)")
    range_sigma_m: float = Field(0.03, gt=0.0, le=1.0, description="σ of the local surface "
                                 "estimate that sets the stand-off along the axis")
    range_neighbours: int = Field(24, ge=3, le=256, description="cloud points that take part in "
                                  "the local surface estimate")
    range_min_points: int = Field(4, ge=0, le=256, description="where the cloud is sparse, "
                                  "the local surface estimate's σ grows until this many points "
                                  "lie within it (at most range_neighbours; 0: a fixed σ)")
    range_outlier_m: float = Field(0.045, ge=0.0, le=1.0, description="points farther than "
                                   "this along the axis from the local surface estimate weigh "
                                   "nothing in it (Tukey's biweight: wire mesh, stray returns); "
                                   "about 3× the cloud's range noise; 0: a plain weighted mean")
    bridge_m: float = Field(1.0, ge=0.0, le=10.0, description="for the footprint normals, "
                            "rock unseen over at most this along the axis (a steel arch's strip, "
                            "its shadow) is bridged by a straight line between the rock seen on "
                            "either side; 0: only the seen rock is fitted")
    protrusion_m: float = Field(0.1, gt=0.0, le=2.0, description="a surface this far inside "
                                "the envelope (an arch flange, an object) does not set the "
                                "stand-off: the rock behind it does")
    max_gap_m: float = Field(0.5, gt=0.0, le=10.0, description="an arc is split where the "
                             "surface has no points over more than this")
    first_direction: Literal["right_to_left", "left_to_right"] = Field(
        "right_to_left", description="direction of the first arc (the paper: right to left)")
    serpentine: bool = Field(True, description="alternate directions between arcs; off: every "
                             "arc in the first direction (a return move between arcs)")
    grid_cell_m: float = Field(0.05, gt=0.01, le=0.5, description="cell of the surface grid "
                               "(normals, thickness map)")


class DepositionConfig(StrictModel):
    """Gaussian flux about the spray axis, footprint growing with stand-off, rebound."""

    flow_m3_h: float = Field(20.0, gt=0.0, le=100.0, description="concrete delivered by the pump")
    exit_sigma_m: float = Field(0.03, ge=0.0, le=0.5, description="footprint σ at the nozzle")
    spread_half_angle_deg: float = Field(7.0, gt=0.0, le=45.0, description="σ grows by "
                                         "tan(this) per metre of stand-off")
    rebound_wall: float = Field(0.20, ge=0.0, le=0.9, description="rebound on a vertical wall at "
                                "normal incidence (ACI 506: 15–30 %)")
    rebound_overhead: float = Field(0.35, ge=0.0, le=0.9, description="rebound overhead at normal "
                                    "incidence (ACI 506: 25–50 %)")
    rebound_incidence: float = Field(0.3, ge=0.0, le=2.0, description="extra rebound per unit of "
                                     "(1 − cos incidence)")
    rebound_max: float = Field(0.7, gt=0.0, le=0.95)
    cutoff_sigma: float = Field(3.0, ge=1.5, le=6.0, description="flux beyond this many σ is "
                                "neglected")
    map_cell_m: float = Field(0.1, gt=0.01, le=1.0, description="cell of the predicted thickness "
                              "map (a multiple of path.grid_cell_m)")
    step_m: float = Field(0.05, gt=0.005, le=0.5, description="the timed path is sampled this "
                          "finely for the deposition integral")
    max_ripple_cv: float = Field(0.02, gt=0.0, le=0.5, description="path.spacing 'uniform': "
                                 "largest coefficient of variation from arc spacing")
    max_layer_per_pass_mm: float = Field(50.0, gt=1.0, le=500.0, description="thicker layers "
                                         "per pass slough off overhead")
    compensate_rebound: bool = Field(True, description="nozzle slower where more rebounds "
                                     "(overhead), so the layer is even; off: one constant speed")
    covered_fraction: float = Field(0.5, gt=0.0, le=1.0, description="a cell is covered when "
                                    "its predicted thickness reaches this share of the required")

    @model_validator(mode="after")
    def _rebound(self) -> DepositionConfig:
        if self.rebound_overhead < self.rebound_wall:
            raise ValueError("rebound_overhead must not be below rebound_wall")
        if self.rebound_max < self.rebound_overhead:
            raise ValueError("rebound_max must not be below rebound_overhead")
        return self


class TimingConfig(StrictModel):
    """Constant nozzle speed along the path, slower where a joint would exceed its limits."""

    nozzle_speed_m_s: float = Field(0.3, gt=0.0, le=3.0, description="the fastest spraying "
                                    "speed the planner asks for")
    speed_along: Literal["surface", "nozzle"] = Field(
        "surface", description="surface: the spray spot sweeps the surface at the speed the "
        "layer needs (bumps and the tunnel's curvature make the nozzle path shorter or longer "
        "than the spot's); nozzle: the nozzle itself at that speed (the paper)")
    limit_fraction: float = Field(0.9, gt=0.0, le=1.0, description="share of each joint's speed "
                                  "and acceleration limit the plan may use")
    tangential_share: float = Field(0.5, gt=0.0, lt=1.0, description="share of the acceleration "
                                    "budget for speeding up and slowing down; the rest is for "
                                    "the path's turns")
    reconfigure_slowdown: float = Field(
        3.0, ge=1.0, le=1000.0, description="a stretch the joints make this many times slower "
        "than asked (a wrist flip, a reconfiguration) is moved through with the spray off, so "
        "that the dwell does not leave a lump")


class TrajectoryConfig(StrictModel):
    """Joints for every point, continuous, clear of the rock."""

    ik_mode: Literal["redundant", "fixed"] = Field("redundant", description="redundant: all 8 "
                                                   "joints (5-D); fixed: the paper's method")
    max_joint_step: float = Field(0.1, gt=0.0, le=1.0, description="an arc whose joints step "
                                  "more than this share of a range between neighbouring points "
                                  "is solved again point by point")
    clearance: bool = Field(True, description="check the nozzle and the links against the cloud "
                            "(off: every solved posture counts as reachable)")
    nozzle_clearance_m: float = Field(0.3, ge=0.0, le=3.0, description="nozzle never nearer "
                                      "the cloud than this")
    link_clearance_m: float = Field(0.1, ge=0.0, le=3.0, description="boom links never nearer "
                                    "the rock (or behind it) than this")
    link_sample_m: float = Field(0.25, gt=0.01, le=2.0, description="links are checked at points "
                                 "this far apart between D-H frame origins")
    link_piece_m: float = Field(0.05, gt=0.001, le=2.0, description="where a link passes within "
                                "1.5 link_clearance_m (and half a sample spacing) of the cloud, "
                                "it is also looked at between its samples, at points "
                                "this far apart")
    reaim_max_tilt_deg: float = Field(30.0, ge=0.0, le=60.0, description="a point the boom "
                                      "cannot spray along the normal clear of the cloud is tried "
                                      "with its spray axis tilted up to this far (0: never)")
    reaim_step_deg: float = Field(10.0, gt=0.0, le=60.0, description="tilts tried: this, twice "
                                  "this, … up to reaim_max_tilt_deg")
    reaim_azimuths: int = Field(8, ge=1, le=72, description="sides round the normal each tilt is "
                                "tried towards")
    reaim_max_step: float = Field(0.3, gt=0.0, le=1.0, description="a re-aimed posture steps at "
                                  "most this share of a joint's range from its neighbour's")
    floating_offset_m: float = Field(0.08, ge=0.0, le=1.0, description="a lining return this "
                                     "much nearer the centreline than the median of the rock in "
                                     "its cell floats in the air (a weak return's range noise): "
                                     "not an obstacle (0: every return is one)")
    floating_cell_m: float = Field(0.2, gt=0.01, le=2.0, description="cells along the station "
                                   "and the arc for floating_offset_m")
    floating_min_points: int = Field(5, ge=1, le=1000, description="cells with fewer rock points "
                                     "keep all of them")
    floating_alone_m: float = Field(0.05, gt=0.005, le=1.0, description="… and only a return "
                                    "with no other in its voxel of this size or the 26 round it")
    shadow_m: float = Field(1.5, ge=0.0, le=10.0, description="an obstacle's unseen far side: the "
                            "space this far behind each of its points along each scan's rays is "
                            "kept clear of too (0: only what was seen)")
    shadow_step_m: float = Field(0.1, gt=0.01, le=1.0, description="points of that space this "
                                 "far apart")
    unseen_cell_m: float = Field(0.1, ge=0.0, le=1.0, description="lining no ray reached is rock "
                                 "too: a point in every cell this large of a patch without returns, "
                                 "as near the centreline as the returns round it allow (0: off; "
                                 "else at least 0.02)")
    unseen_gap_m: float = Field(0.2, ge=0.0, le=2.0, description="… a patch with no cell farther "
                                "than this from a return (a gap up to about twice this wide) is "
                                "not filled: a link through it has points behind the returns "
                                "either side")
    jet_clearance_m: float = Field(0.15, gt=0.0, le=1.0, description="a re-aimed point's jet keeps "
                                   "this from the cloud from the nozzle to twice this short of "
                                   "its spot")
    sweep_step_share: float = Field(0.5, gt=0.0, le=1.0, description="a move is looked at at "
                                    "postures so close that no link point moves more than this "
                                    "share of link_clearance_m between two")
    spline_check_travel_m: float = Field(0.2, ge=0.0, le=5.0, description="pieces of the "
                                         "executed spline between two points are looked at where "
                                         "a link point travels farther than this (always at holes)")
    detour_rounds: int = Field(60, ge=0, le=1000, description="rounds of the joint-space search "
                               "for a transit's detour (each grows both trees)")
    detour_batch: int = Field(16, ge=2, le=256, description="steps per tree and round, their legs "
                              "checked in one batch; half aim near the other tree")
    detour_step: float = Field(0.1, gt=0.0, le=1.0, description="longest step of the search, "
                               "joints scaled by their ranges")
    detour_join: float = Field(0.4, gt=0.0, le=2.0, description="a new posture this near the "
                               "other tree (scaled) tries the straight leg to it")
    detour_seed: int = Field(0, ge=0, description="the search's random postures (same plan, same "
                             "detours)")
    detour_drops: int = Field(3, ge=0, le=50, description="without a detour, this many points "
                              "after the transit's start may become holes to find a clear move")

    @model_validator(mode="after")
    def _unseen(self) -> TrajectoryConfig:
        if 0.0 < self.unseen_cell_m < 0.02:
            raise ValueError("unseen_cell_m must be 0 (off) or at least 0.02 m (finer cells would "
                             "cover a tunnel in billions)")
        return self


class MeasureConfig(StrictModel):
    """Thickness from a scan before and a scan after spraying, along the surface normals."""

    neighbours: int = Field(16, ge=3, le=256, description="after-scan points per map cell")
    lateral_m: float = Field(0.05, gt=0.0, le=1.0, description="after-scan points further than "
                             "this from a cell's normal line are ignored")
    max_thickness_m: float = Field(0.6, gt=0.0, le=5.0, description="a larger change is not "
                                   "shotcrete (an object, or missing data)")
    min_deficit_mm: float = Field(20.0, ge=0.0, le=500.0, description="re-planning covers cells "
                                  "thinner than the target by more than this")


class SprayConfig(StrictModel):
    """Spray path planning, deposition and thickness."""

    target: TargetConfig = TargetConfig()
    path: PathConfig = PathConfig()
    deposition: DepositionConfig = DepositionConfig()
    timing: TimingConfig = TimingConfig()
    trajectory: TrajectoryConfig = TrajectoryConfig()
    measure: MeasureConfig = MeasureConfig()

"""Schema of config/perception.toml: the parameters of every perception step, one table per step
in pipeline order, and the design profile (``[design]``, also used by the simulated world)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from daemon.schema import StrictModel


class DesignConfig(StrictModel):
    """The design cross-section (see daemon/perception/design.py for the kinds)."""

    kind: Literal["horseshoe", "circle", "polyline"] = "horseshoe"
    radius_m: float = Field(5.5, gt=0.5, le=20.0, description="crown radius (circle: radius)")
    wall_radius_m: float = Field(8.0, gt=0.5, le=200.0, description="horseshoe side-wall arcs")
    floor_depth_m: float = Field(2.0, ge=0.0, le=20.0, description="floor below the design centre")
    file: str | None = Field(None, description="polyline: 'y z' file, relative to the config dir")
    centre_yz_m: tuple[float, float] | None = Field(
        None, description="polyline: design centre in the file's frame (default: crown circle)")
    crown_sector_deg: float = Field(50.0, ge=10.0, le=90.0,
                                    description="polyline: crown arc used to find the centre")

    @model_validator(mode="after")
    def _consistent(self) -> DesignConfig:
        if self.kind == "horseshoe" and self.wall_radius_m < self.radius_m:
            raise ValueError("horseshoe wall_radius_m must be at least radius_m")
        if self.kind == "polyline" and self.file is None:
            raise ValueError("design kind 'polyline' needs file = '...'")
        if self.kind != "polyline" and self.floor_depth_m >= self.radius_m * 1.5:
            raise ValueError("floor_depth_m must be well inside the section (below 1.5 × radius_m)")
        return self


class FrameConfig(StrictModel):
    """Step 1: into the base frame, then crop by range from the sensor."""

    min_range_m: float = Field(1.0, ge=0.0, le=10.0, description="nearer returns are the boom, "
                               "the window or dust")
    max_range_m: float = Field(40.0, gt=1.0, le=500.0)


class ZeroingConfig(StrictModel):
    """Step 2, paper §2.1: the point on joint 6 that the operator picks in the cloud."""

    reference_point_m: tuple[float, float, float] = Field(
        (1.5, 0.0, -0.35), description="the picked point on joint 6, in the nominal mount frame")


class CalibrationConfig(StrictModel):
    """Step 2, better: mount yaw, pitch and roll from two scans at different boom poses."""

    sample_points: int = Field(20000, ge=500, le=1_000_000)
    voxel_m: float = Field(0.1, gt=0.0, le=1.0)
    max_distance_m: float = Field(0.5, gt=0.0, le=5.0, description="correspondence gate")
    iterations: int = Field(30, ge=1, le=500)
    max_error_deg: float = Field(10.0, gt=0.0, le=45.0, description="larger is not a mount error")


class MergeConfig(StrictModel):
    """Step 3: several scans into one cloud: FK, then ICP refinement against the first scan."""

    icp: bool = True
    voxel_m: float = Field(0.1, gt=0.0, le=1.0)
    max_distance_m: float = Field(0.3, gt=0.0, le=5.0)
    iterations: int = Field(30, ge=1, le=500)


class VoxelConfig(StrictModel):
    """Step 4: voxel downsample (the centroid of each occupied voxel)."""

    size_m: float = Field(0.031, gt=0.0, le=1.0)


class NormalsConfig(StrictModel):
    """Local planes on a coarse grid: their normals drive the axis and the reliability test."""

    voxel_m: float = Field(0.25, gt=0.02, le=2.0)
    min_points: int = Field(5, ge=3, le=1000)
    max_flatness: float = Field(0.15, gt=0.0, le=1.0,
                                description="smallest/middle eigenvalue above this: not a plane")


class AxisConfig(StrictModel):
    """Step 7: axis direction, axis point and (curved tunnels) the centreline."""

    direction_method: Literal["eigen", "cross_product", "cross_naive"] = Field(
        "eigen", description="eigen: smallest eigenvector of Σ w·nnᵀ (robust weights); "
        "cross_product: the paper's averaged cross products of normal pairs with signs aligned "
        "and near-parallel pairs dropped; cross_naive: the paper's method taken literally")
    point_method: Literal["profile_fit", "centroid"] = Field(
        "profile_fit", description="profile_fit: design profile fitted to the section; "
        "centroid: the paper's formula (1)")
    reliable_angle_deg: float = Field(15.0, gt=0.0, le=60.0, description="a normal this close to "
                                      "perpendicular to the axis marks a reliable surface patch")
    iterations: int = Field(4, ge=1, le=50, description="robust re-weighting rounds")
    cross_pairs: int = Field(20000, ge=100, le=10_000_000)
    cross_min_angle_deg: float = Field(30.0, ge=0.0, le=89.0,
                                       description="cross_product: pairs closer than this dropped")
    seed: int = Field(0, ge=0, description="pair sampling of the cross-product methods")
    fit_scale_m: float = Field(0.05, gt=0.0, le=1.0, description="robust scale of profile fits")
    fit_iterations: int = Field(8, ge=1, le=100)
    centreline: bool = Field(True, description="fit a centreline (curved tunnels)")
    centreline_degree: int = Field(2, ge=1, le=5)
    centreline_slice_m: float = Field(1.0, gt=0.1, le=20.0)
    envelope_deg: float = Field(2.0, ge=0.0, le=30.0, description="slice fits use the outermost "
                                "patch per angle bin (the rock, not arches in front; 0: all)")
    min_slice_points: int = Field(15, ge=5, le=100_000, description="coarse patches per slice")


class ArchesConfig(StrictModel):
    """Step 7: steel arches as marks of the design axis in the centreline fit
    (daemon/perception/arches.py)."""

    enabled: bool = Field(True, description="use arches found in the lining as design marks")
    sigma_m: float = Field(0.025, gt=0.0, le=1.0, description="how far an arch's centre may "
                           "lie from the design axis (1σ: arches are set out to the design line)")
    gap_m: float = Field(0.12, gt=0.0, le=2.0, description="arch points lie at least this far "
                         "inside the rock profile")
    voxel_m: float = Field(0.08, gt=0.01, le=1.0, description="fine planes that tell the inner "
                           "flange (facing the axis) from the beam's sides")
    plane_min_points: int = Field(4, ge=3, le=1000, description="points of a fine plane")
    plane_max_flatness: float = Field(0.2, gt=0.0, le=1.0)
    flange_angle_deg: float = Field(30.0, gt=0.0, le=89.0, description="flange planes face the "
                                    "axis within this")
    station_bin_m: float = Field(0.05, gt=0.005, le=1.0)
    width_m: float = Field(0.3, gt=0.01, le=5.0, description="station window of one arch")
    angle_bin_deg: float = Field(5.0, gt=0.1, le=30.0)
    min_coverage: float = Field(0.5, gt=0.0, le=1.0, description="share of the lining's angle "
                                "bins an arch covers")
    fit_scale_m: float = Field(0.03, gt=0.0, le=1.0, description="robust scale of the arch fit")
    fit_iterations: int = Field(6, ge=1, le=100)
    fit_points: int = Field(800, ge=20, le=1_000_000, description="flange points per arch fit "
                            "(evenly thinned)")
    inlier_m: float = Field(0.04, gt=0.0, le=1.0)
    min_inliers: float = Field(0.6, gt=0.0, le=1.0, description="share of the points within "
                               "inlier_m of the fitted profile: a ring, not rock")
    min_points: int = Field(100, ge=10, le=1_000_000)
    label_margin_m: float = Field(0.05, ge=0.0, le=0.5, description="kept points within this of "
                                  "a found arch (its flange's station window, between its flange "
                                  "and the design line) are labelled steel (ScanResult.steel)")


class FloorConfig(StrictModel):
    """Step 6 (first part): the floor plane, found and set aside before clustering."""

    remove_first: bool = True
    band_m: float = Field(0.12, gt=0.0, le=1.0, description="± this about the floor plane")
    normal_angle_deg: float = Field(20.0, gt=0.0, le=60.0, description="floor patches face up")


class ObjectsConfig(StrictModel):
    """Step 6: drop people, vehicles, the duct and dust."""

    method: Literal["components", "largest_cluster"] = Field(
        "components", description="components: connected components on a voxel grid, a component "
        "kept if it is the largest or lies on the tunnel profile; largest_cluster: the paper")
    grid_m: float = Field(0.10, gt=0.01, le=1.0)
    on_profile_fraction: float = Field(0.8, gt=0.0, le=1.0)
    isolated_max_points: int = Field(10, ge=0, le=10_000, description="components this small "
                                     "are dust where the scan samples surfaces densely (0: off)")
    isolated_spacing_fraction: float = Field(0.33, gt=0.0, le=10.0, description="densely: the "
                                             "expected point spacing is below this × grid_m")
    footprint_height_m: float = Field(0.5, ge=0.0, le=5.0, description="floor under objects "
                                      "lower than this is dropped with them (their feet, wheels)")
    support_spacings: float = Field(3.0, ge=0.5, le=20.0, description="a removed return is solid "
                                    "(an obstacle for the boom) where other returns of its scan "
                                    "within this many angular spacings of its ray (needs the "
                                    "sensor position) …")
    support_range_m: float = Field(0.12, gt=0.0, le=2.0, description="… came back within this "
                                   "of its range (a surface; dust lies at random depths) …")
    support_min_returns: int = Field(2, ge=1, le=100, description="… at least this many of them")
    solid_cell_spacings: float = Field(3.0, ge=1.0, le=100.0, description="merged scans: angular "
                                       "cells of the free-space test, in a scan's angular spacings")
    free_space_m: float = Field(0.3, gt=0.0, le=10.0, description="merged scans: a solid-looking "
                                "point is free space where most of another scan's rays in its "
                                "direction returned more than this beyond it")


class DenoiseConfig(StrictModel):
    """Step 5: residual against a per-slice, per-angle robust profile of reliable patches."""

    enabled: bool = True
    station_m: float = Field(1.0, gt=0.05, le=10.0, description="at least the arch spacing, "
                             "so that rock between arches is in every bin")
    angle_deg: float = Field(2.0, gt=0.1, le=30.0)
    inside_m: float = Field(0.6, gt=0.0, le=5.0, description="keeps arches and mesh")
    outside_m: float = Field(0.5, gt=0.0, le=5.0, description="rock behind arches")
    max_overbreak_m: float = Field(1.5, gt=0.0, le=10.0, description="a profile further out "
                                   "than this from the design is not rock")
    max_underbreak_m: float = Field(0.4, gt=0.0, le=10.0, description="a profile further in "
                                    "than this from the design is an object in front of it")
    face_band_m: float = Field(0.5, gt=0.0, le=10.0, description="the face starts this far "
                               "before the last station of the lining")
    thin_front_m: float = Field(0.15, ge=0.0, le=5.0, description="lining this far in front of "
                                "the rock behind it may be a thin object hanging off the rock (a "
                                "cable, a pipe) …")
    thin_cell_m: float = Field(0.25, gt=0.01, le=2.0, description="… (the rock: cells this large "
                               "along the surface …")
    thin_rock_quantile: float = Field(0.75, ge=0.0, le=1.0, description="… this quantile of a "
                                      "cell's offsets from the design line …")
    thin_rock_min_points: int = Field(5, ge=1, le=10_000, description="… in cells of at least "
                                      "this many points, the median of a cell and its "
                                      "neighbours) …")
    thin_width_m: float = Field(0.02, ge=0.0, le=1.0, description="… it is, where its returns in "
                                "front in a cell (two grids half a cell apart) spread less than "
                                "this (1σ) across their middle direction: a line, not a sheet "
                                "(0: off) …")
    thin_min_points: int = Field(6, ge=1, le=10_000, description="… in a group of at least this "
                                 "many such returns (not a sliver of a sheet)")

class SlicesConfig(StrictModel):
    """Step 8: slices along the centreline with their profiles and over/underbreak."""

    spacing_m: float = Field(0.5, gt=0.01, le=50.0)
    thickness_m: float = Field(0.2, gt=0.005, le=50.0)
    angle_step_deg: float = Field(2.0, gt=0.1, le=30.0)
    min_points: int = Field(3, ge=1, le=10_000, description="fewer: the angle is occluded")
    quantile: float = Field(0.5, ge=0.0, le=1.0, description="robust radius per angle")


class PerceptionConfig(StrictModel):
    """Parameters of every perception step."""

    min_points: int = Field(5000, ge=10, le=100_000_000,
                            description="fewer points than this cannot be a tunnel scan")
    design: DesignConfig = DesignConfig()
    frame: FrameConfig = FrameConfig()
    zeroing: ZeroingConfig = ZeroingConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    merge: MergeConfig = MergeConfig()
    voxel: VoxelConfig = VoxelConfig()
    normals: NormalsConfig = NormalsConfig()
    denoise: DenoiseConfig = DenoiseConfig()
    floor: FloorConfig = FloorConfig()
    objects: ObjectsConfig = ObjectsConfig()
    axis: AxisConfig = AxisConfig()
    arches: ArchesConfig = ArchesConfig()
    slices: SlicesConfig = SlicesConfig()

"""Planning benchmark on the generated tunnel of config/sim.toml (seed [world] seed) with its
ground truth: the planner on the true rock and on perception's result from a simulated scan.

Printed, against the issue's targets: the nozzle's stand-off along the spray axis to the true
surface (1.00 ± 0.02 m), the spray axis against the true normal averaged over the footprint
(≤ 2°), reachable planned coverage (≥ 99 %), the predicted layer's mean and CV (≤ 10 %), the
largest joint step, the planning time after perception (≤ 1 s for a 6 m section) step by step.
Baselines in the same run: the paper's fixed-joint IK against the redundant default on the same
path (reachable fraction, largest joint jump); the layer with one constant nozzle speed, with the
nozzle (not the spray spot) at the asked speed and with the paper's jet-diameter spacing, against
the default (deposition only, every point reachable, no joint limits); the section at other
distances from the boom.

Run: .venv/bin/python tests/benchmarks/bench_planning.py [--quick]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import open3d as o3d
from scipy.ndimage import gaussian_filter

from daemon.config import Config, load_config
from daemon.kinematics.chain import Chain
from daemon.kinematics.clearance import LinkSampler
from daemon.kinematics.geometry import angle_between, unit
from daemon.kinematics.solve import IKSolver
from daemon.perception.design import load_design
from daemon.perception.frame import pose_of, transform
from daemon.perception.pipeline import process_scan
from daemon.perception.scans import perceive
from daemon.planning.deposition import footprint_sigma
from daemon.planning.plan import (
    LayerStats,
    Plan,
    lay_layer,
    layer_stats,
    plan_geometry,
    plan_schedule,
    plan_spray,
    warm_planner,
)
from daemon.planning.settings import SprayConfig, TrajectoryConfig
from daemon.planning.sources import TruthFrame, surface_from_scan, surface_from_truth
from daemon.planning.surface import TargetSurface, lining_angle
from daemon.service.jobs import SprayProgram
from drivers.lidar.scan import LABEL
from drivers.sim.lidar import SimLidar, lidar_poses
from drivers.sim.world import Truth, World, generate_world


def spray(cfg: SprayConfig, **sections: dict[str, Any]) -> SprayConfig:
    return cfg.model_copy(update={n: getattr(cfg, n).model_copy(update=v) for n, v in sections.items()})


class Timer:
    def __init__(self) -> None:
        self.t: dict[str, float] = {}
        self.last = time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.t[name] = self.t.get(name, 0.0) + now - self.last
        self.last = now


def timed_plan(surface: TargetSurface, solver: IKSolver, cfg: SprayConfig, seed: np.ndarray | None = None,
               runs: int = 3) -> tuple[Plan, Timer, list[float]]:
    """The same plan made ``runs`` times (the machine is a shared VM whose speed varies by tens
    of per cent from minute to minute): the plan, the stage times of the fastest run, and every
    run's total."""
    plan, best, totals = None, None, []
    for _ in range(runs):
        timer = Timer()
        plan = plan_spray(surface, solver, cfg, seed=seed, on_step=timer)
        totals.append(sum(timer.t.values()))
        if best is None or totals[-1] <= min(totals):
            best = timer
    assert plan is not None and best is not None
    return plan, best, totals


_BEHIND_M = -1.0  # where the true rock handed to the planner starts (m from the boom)
# the second scan's pose: the first's ([sim.lidar] joints) lifted a little, both telescopes run out
_SECOND_SCAN = (0.0, 0.25, 2.8, -0.25, 0.0, 1.8, 0.0, 0.0)


class TrueNormals:
    """The true rock's normals on a 2 cm grid, averaged over a Gaussian footprint of σ."""

    def __init__(self, truth: Truth, s_range: tuple[float, float], sigma: float):
        self.frame = TruthFrame(truth.centreline)
        self.sigma = sigma
        lo, hi = truth.design.floor_angles()
        r_mean = float(np.mean(truth.design.shape_radius(np.linspace(lo, hi + 2 * np.pi, 64))))
        self.h = 0.02
        self.da = self.h / r_mean
        self.s = np.arange(s_range[0], s_range[1], self.h)
        self.a = np.arange(lo - 0.05, hi + 2 * np.pi + 0.05, self.da)
        S, A = np.meshgrid(self.s, self.a, indexing="ij")
        P = self.frame.point(S, A, truth.rock_radius(S, A))
        n = np.cross(np.gradient(P, self.h, axis=0), np.gradient(P, self.da, axis=1))
        n = np.where((np.sum(n * (self.frame.point(S) - P), axis=-1) < 0)[..., None], -n, n)
        n = unit(n)
        cells = sigma / self.h
        self.n = unit(np.stack([gaussian_filter(n[..., k], cells, mode="nearest") for k in range(3)], -1))

    def at(self, points: np.ndarray) -> np.ndarray:
        s, th, _ = self.frame.coords(points)
        i = np.clip(np.rint((s - self.s[0]) / self.h).astype(int), 0, len(self.s) - 1)
        j = np.clip(np.rint((lining_angle(th) - self.a[0]) / self.da).astype(int), 0, len(self.a) - 1)
        return self.n[i, j]


def caster(world: World, labels: tuple[str, ...]) -> o3d.t.geometry.RaycastingScene:
    keep = np.isin(world.labels, [LABEL[k] for k in labels])
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor.from_numpy(np.ascontiguousarray(world.vertices)),
                        o3d.core.Tensor.from_numpy(world.triangles[keep].astype(np.uint32)))
    return scene


def standoff(scene: o3d.t.geometry.RaycastingScene, pos: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    rays = o3d.core.Tensor.from_numpy(np.hstack([pos, dirs]).astype(np.float32))
    return scene.cast_rays(rays)["t_hit"].numpy().astype(float)


def true_clearance(world: World, program: SprayProgram, chain: Chain, traj: TrajectoryConfig,
                   postures: int = 20001) -> tuple[float, int, float, int, str]:
    """The executed pass 1 sampled at ``postures`` times, against the TRUE world (every mesh
    the simulated LiDAR saw or could not see: rock, steel, the duct's far side, the floor, the
    face, people, vehicles): the links' least distance, how many postures have a link within
    the link clearance, the nozzle's least distance, how many within the nozzle clearance, and
    what the nearest link came to."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor.from_numpy(np.ascontiguousarray(world.vertices, dtype=np.float32)),
                        o3d.core.Tensor.from_numpy(world.triangles.astype(np.uint32)))
    run = program.passes[0]
    q = run.spline(np.linspace(0.0, run.duration, postures))
    pts = np.transpose(LinkSampler.along(chain, traj.link_sample_m, tip=True)(q), (1, 0, 2))
    ans = scene.compute_closest_points(o3d.core.Tensor.from_numpy(
        np.ascontiguousarray(pts.reshape(-1, 3), dtype=np.float32)))
    d = np.linalg.norm(ans["points"].numpy() - pts.reshape(-1, 3), axis=1).reshape(len(q), -1)
    label = world.labels[ans["primitive_ids"].numpy()].reshape(len(q), -1)
    links, tip = d[:, :-1], d[:, -1]
    k = np.unravel_index(int(np.argmin(links)), links.shape)
    names = {v: n for n, v in LABEL.items()}
    return (float(links.min()), int(np.sum(links.min(axis=1) < traj.link_clearance_m)), float(tip.min()),
            int(np.sum(tip < traj.nozzle_clearance_m)), names.get(int(label[k]), "?"))


def hidden_by_obstacles(world: World, plan: Plan, traj: TrajectoryConfig, standoff_m: float,
                        tilt_deg: float, tilts: int = 7, azimuths: int = 24) -> np.ndarray:
    """Which cells of the plan's target (its grid, ``plan.mask`` order) no aim within
    ``tilt_deg`` of the normal can spray past the TRUE duct, people and vehicles: along every aim
    (``tilts`` tilts from 0 to the limit at ``azimuths`` azimuths, denser than the planner's
    search) the nozzle at the stand-off is within the nozzle clearance of one, or the straight
    jet from it to the cell crosses one. The jet's own clearance is not asked, so this is at
    most what a plan must leave bare (up to the aims between the samples)."""
    scene = caster(world, ("duct", "person", "vehicle"))
    cells, normals, _ = plan.grid.cells(plan.mask)
    f32 = np.float32
    near = scene.compute_distance(o3d.core.Tensor.from_numpy(cells.astype(f32))).numpy()
    idx = np.flatnonzero(near < standoff_m + traj.nozzle_clearance_m)
    c, n = cells[idx], normals[idx]
    # two directions across each normal (about x where the normal is near vertical, at the crown)
    up = np.where((np.abs(n[:, 2]) > 0.9)[:, None], np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    a = unit(np.cross(n, up))
    b = np.cross(n, a)
    blocked = np.ones(len(idx), dtype=bool)
    for t in np.radians(np.linspace(0.0, tilt_deg, tilts)):
        for ph in 2.0 * np.pi * np.arange(azimuths if t > 0 else 1) / azimuths:
            d = np.cos(t) * n + np.sin(t) * (np.cos(ph) * a + np.sin(ph) * b)
            nozzle = c + standoff_m * d
            jet = standoff(scene, c + 0.01 * d, d) >= standoff_m - 0.01
            room = scene.compute_distance(o3d.core.Tensor.from_numpy(nozzle.astype(f32))).numpy()
            blocked &= ~(jet & (room >= traj.nozzle_clearance_m))
    hidden = np.zeros(len(cells), dtype=bool)
    hidden[idx] = blocked
    return hidden


def in_target(plan: Plan, frame: TruthFrame, floor_depth: float) -> np.ndarray:
    s, th, r = frame.coords(plan.path.surface)
    h = r * np.sin(lining_angle(th)) + floor_depth
    return (s >= plan.region.start) & (s <= plan.region.end) & (h >= plan.region.min_height)


def report_plan(name: str, plan: Plan, world: World, chain: Chain, normals: TrueNormals,
                timer: Timer, lining: bool, tolerance_mm: float, totals: list[float],
                traj: TrajectoryConfig) -> dict[str, float]:
    truth = world.truth
    assert truth is not None
    frame = TruthFrame(truth.centreline)
    tgt = in_target(plan, frame, truth.design.floor_depth) & plan.reachable
    pos, dirs = plan.path.positions, plan.path.directions
    rock = standoff(caster(world, ("surface",)), pos, dirs)
    err = np.abs(rock - 1.0)[tgt] * 1000
    hits = pos + rock[:, None] * dirs
    ang = np.degrees(angle_between(-dirs, normals.at(hits)))[tgt]
    # points re-aimed round an obstacle are tilted from the normal on purpose: their axis is
    # measured against the tilt planned, the others' against the normal
    tilt = (plan.tilt_deg if plan.tilt_deg is not None else np.zeros(len(pos)))[tgt]
    aimed = tilt > 0
    ang_aimed, ang = np.abs(ang[aimed] - tilt[aimed]), ang[~aimed]
    st = plan.stats
    step = plan.joints.max_step / chain.range
    j = int(np.argmax(step))
    geo_t = sum(timer.t.get(k, 0.0) for k in ("grid", "slicing", "path", "schedule", "timing",
                                              "deposition"))
    ik_t = sum(timer.t.get(k, 0.0) for k in ("ik", "clearance", "aim", "branches", "routing"))
    print(f"{name}: section {plan.region.start:.2f}…{plan.region.end:.2f} m, {len(plan.path.arcs)} "
          f"arcs, {len(plan.path)} points per pass, spacing {plan.schedule.spacing:.3f} m, "
          f"{plan.passes} passes")
    print(f"  stand-off to the true rock along the axis   mean {np.mean(rock[tgt]):.4f} m, "
          f"|err| p95 {np.percentile(err, 95):.1f} mm, max {err.max():.1f} mm, "
          f"within ±20 mm {np.mean(err <= 20) * 100:.2f} %   (target 1.00 ± 0.02 m)")
    if lining:
        built = standoff(caster(world, ("surface", "arch", "mesh")), pos, dirs)
        e2 = np.abs(built - 1.0)[tgt] * 1000
        print(f"  stand-off to the lining as built (rock, arches, mesh) within ±20 mm "
              f"{np.mean(e2 <= 20) * 100:.2f} %, p95 {np.percentile(e2, 95):.1f} mm")
    print(f"  spray axis vs true normal (footprint σ {normals.sigma:.3f} m) mean {ang.mean():.2f}°, "
          f"p95 {np.percentile(ang, 95):.2f}°, max {ang.max():.2f}°, within 2° "
          f"{np.mean(ang <= 2.0) * 100:.2f} %   (target 2°; the {len(ang)} points aimed along the normal)")
    if aimed.any():
        levels = ", ".join(f"{t:.0f}° {np.sum(tilt[aimed] == t)}" for t in np.unique(tilt[aimed]))
        print(f"  re-aimed round an obstacle (holes along the normal): {aimed.sum()} target points, "
              f"tilted {levels}; their axis vs the true normal, less the tilt: mean "
              f"{ang_aimed.mean():.2f}°, max {ang_aimed.max():.2f}°")
    print(f"  reachable points {plan.reachable.mean() * 100:.2f} %, covered target area "
          f"{st.covered * 100:.2f} % of {st.area_m2:.1f} m²   (target ≥ 99 %)")
    print(f"  predicted layer mean {st.mean_mm:.1f} mm, CV {st.cv * 100:.2f} % (target ≤ 10 %), "
          f"within ±{tolerance_mm:.0f} mm {st.within_tolerance * 100:.1f} %, {st.m3_per_m:.2f} m³/m")
    # steps the boom makes inside an arc: between consecutive reachable points (the trajectory
    # runs through those) on the same arc, not on a link between arcs; those between neighbouring
    # path points (a reconfiguration along a continuous stretch) apart from those across holes
    # (the way round an obstacle the boom cannot spray past)
    run = np.flatnonzero(plan.reachable)
    q, arc = plan.joints.q[run], plan.path.arc[run]
    rel = np.max(np.abs(np.diff(q, axis=0)) / chain.range, axis=1)
    inside = (arc[1:] == arc[:-1]) & (arc[1:] >= 0) & (rel > traj.max_joint_step)
    adjacent = np.diff(run) == 1
    jumps = np.unique(arc[1:][inside])
    print(f"  arcs with a joint step of more than {traj.max_joint_step * 100:.0f} % of a range inside them "
          f"(a reconfiguration mid-arc): {len(jumps)} of {len(plan.path.arcs)}"
          + (f" (arcs {', '.join(str(int(a)) for a in jumps)})" if len(jumps) else "")
          + f"; such steps {int(inside.sum())}: {int((inside & adjacent).sum())} between neighbouring points, "
          f"{int((inside & ~adjacent).sum())} across holes")
    closest = (f" (closest {min(m.closest_m for m in plan.sweeping):.2f} m)" if plan.sweeping else "")
    detours = [t for t in plan.transits if len(t.q) > 2]
    program = SprayProgram.from_plan(plan, chain)
    print(f"  transits (long moves, a joint over {traj.max_joint_step * 100:.0f} % of its range, between "
          f"consecutive reachable points, and the approach; spray off, straight legs from rest to rest): "
          f"{plan.long_moves}, {len(detours)} of them round an obstacle (via postures "
          f"{sum(len(t.q) - 2 for t in detours)}), {len(plan.sweeping)} still sweeping a link or the "
          f"nozzle within {traj.link_clearance_m:.2f} m of the cloud or behind the rock{closest}; "
          f"{sum(t.duration for t in plan.transits if t.start >= 0) * plan.passes / 60:.1f} min of "
          f"transit; the spray job runs the passes {max(program.slowdown):.2f}× the planned time")
    if lining:
        lmin, lbad, tmin, tbad, what = true_clearance(world, program, chain, traj)
        print(f"  the executed pass 1 against the true world (20001 postures; rock, steel, duct, floor, face, "
              f"people, vehicles, seen or not): links at least {lmin:.3f} m away ({what} nearest), "
              f"{lbad} postures with a link within {traj.link_clearance_m:.2f} m; nozzle at least {tmin:.3f} m, "
              f"{tbad} postures within {traj.nozzle_clearance_m:.2f} m")
    print(f"  largest joint step between neighbours: {chain.names[j]} {step[j] * 100:.1f} % of its "
          f"range; timing: {plan.timing.times[-1] * plan.passes / 60:.1f} min for all passes, "
          f"joint speed {plan.timing.speed_ratio * 100:.0f} % / accel "
          f"{plan.timing.accel_ratio * 100:.0f} % of the limits")
    print(f"  planning time {min(totals):.2f} s, fastest of {len(totals)} runs (all: "
          + ", ".join(f"{t:.2f}" for t in totals) + f" s): geometry, schedule, timing and "
          f"deposition {geo_t:.2f} s, waiting for the obstacles {timer.t.get('obstacles', 0.0):.2f} s, "
          f"IK, clearance, re-aiming, branches and routing {ik_t:.2f} s   (target ≤ 1 s); "
          + ", ".join(f"{k} {v:.2f}" for k, v in timer.t.items()))
    why: dict[str, int] = {}
    for r in plan.reason:
        if r:
            key = r.split(" is ")[0].split(";")[0].split(":")[0] + (
                ": " + r.split(":")[1].split(" is ")[0].strip() if r.startswith("clearance") else "")
            why[key] = why.get(key, 0) + 1
    if why:
        leaning = sum("no aim keeps" in (r or "") for r in plan.reason)
        print("  holes: " + ", ".join(f"{k} {v}" for k, v in sorted(why.items(), key=lambda x: -x[1]))
              + f"; {leaning} of them with no aim within the tilt limit whose nozzle and jet are clear "
              f"(behind or inside an obstacle), {sum(why.values()) - leaning} where aims are clear but no "
              f"posture reaches one")
    return {"reach": float(plan.reachable.mean()), "cv": st.cv, "time": min(totals)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    cfg: Config = load_config()
    chain = Chain.from_config(cfg.machine)
    solver = IKSolver(chain, cfg.machine.ik)
    sc = cfg.spray
    tol = sc.target.tolerance_mm
    wc = cfg.sim.world
    world = generate_world(wc, wc.seed, cfg.directory)
    truth = world.truth
    assert truth is not None
    normals_sigma = float(footprint_sigma(sc.deposition, sc.path.standoff_m))
    start = sc.target.start_ahead_m
    s_lo, s_hi = start - 2.0, min(start + sc.target.length_m + 2.0, wc.face_station_m)
    normals = TrueNormals(truth, (s_lo - 1.0, s_hi + 1.0), normals_sigma)
    print(f"scene: config/sim.toml world seed {wc.seed}: {wc.profile.kind} R {wc.profile.radius_m} m, "
          f"overbreak {wc.rock.overbreak_mean_m}±{wc.rock.overbreak_sigma_m} m, roughness "
          f"{wc.rock.roughness_sigma_m} m, heading {wc.heading_deg}°, grade {wc.grade_percent} %; "
          f"section {sc.target.length_m} m from {start} m ahead of the boom")

    # 1. the true rock, sampled every 3.1 cm (the paper's voxel), from behind the boom: the
    # clearance check must see the crown the links pass under, not only the section
    surf = surface_from_truth(truth, (_BEHIND_M, s_hi), 0.031)
    # the compiled kernels are loaded (or compiled, with an empty cache) on their first use in a
    # process: the daemon does that at start-up, so it is timed apart from planning
    t0 = time.perf_counter()
    warm_planner(solver, sc.deposition)
    print(f"compiled IK, geometry and deposition kernels ready in {time.perf_counter() - t0:.2f} s (first use "
          f"in this process, as the daemon does at start-up; not in the planning times below)")
    plan, timer, totals = timed_plan(surf, solver, sc)
    ref = report_plan("true rock (3.1 cm samples)", plan, world, chain, normals, timer, False, tol, totals,
                      sc.trajectory)

    # 1b. what the duct (and the people, the vehicle) hide from the nozzle: the most any plan can
    # cover here and about the least CV it can reach, whatever the perception
    _, _, area = plan.grid.cells(plan.mask)
    layer = plan.predicted_mm[plan.mask]
    need = plan.required_mm[plan.mask]
    dep = sc.deposition

    def bare(hidden: np.ndarray) -> LayerStats:
        return layer_stats(np.where(hidden, 0.0, layer), need, area, tol, dep.covered_fraction,
                           plan.region.length)

    whole = bare(np.zeros(len(area), dtype=bool))
    limit = sc.trajectory.reaim_max_tilt_deg
    print(f"what the true duct, people and vehicle hide from the nozzle on the true rock's target "
          f"({area.sum():.1f} m²; the true rock's layer over the same cells: covered "
          f"{whole.covered * 100:.2f} %, CV {whole.cv * 100:.2f} %)")
    for tilt in (0.0, limit, 45.0):
        hidden = hidden_by_obstacles(world, plan, sc.trajectory, sc.path.standoff_m, tilt)
        st = bare(hidden)
        print(f"  no aim within {tilt:2.0f}° of the normal clear: {np.sum(area[hidden]) / area.sum() * 100:5.2f} % "
              f"({np.sum(area[hidden]):.2f} m²); that left bare in the true rock's layer: covered "
              f"{st.covered * 100:.2f} %, CV {st.cv * 100:.2f} %"
              + ("   (the configured tilt limit: the most a plan can cover here, about the least CV)"
                 if tilt == limit else ""))

    # 2. IK on the same path: the paper's fixed-joint method against the redundant default
    t0 = time.perf_counter()
    fixed = solver.solve_path(plan.path.positions, plan.path.directions, mode="fixed")
    t_fixed = time.perf_counter() - t0
    red_step = plan.joints.max_step / chain.range
    fix_step = fixed.max_step / chain.range
    jr, jf = int(np.argmax(red_step)), int(np.argmax(fix_step))
    print("IK on the same pass (reachable = solved; the clearance check comes on top)")
    print(f"  redundant (default, all 8 joints): reachable {plan.joints.reachable.mean() * 100:.1f} %, "
          f"largest jump {chain.names[jr]} {red_step[jr] * 100:.1f} % of range, "
          f"{timer.t['ik']:.1f} s ({plan.joints.batched} arcs batched, {plan.joints.sequential} "
          f"by the path solver)")
    print(f"  fixed joints (the paper):          reachable {fixed.reachable.mean() * 100:.1f} %, "
          f"largest jump {chain.names[jf]} {fix_step[jf] * 100:.1f} % of range, {t_fixed:.1f} s")
    print(f"  ratio: largest jump fixed / redundant {fix_step[jf] / max(red_step[jr], 1e-9):.1f}×, "
          f"reachable redundant − fixed {(plan.joints.reachable.mean() - fixed.reachable.mean()) * 100:+.1f} points")

    # 3. the layer: deposition only, every point reachable, no joint limits
    print("predicted layer, deposition only (every point reachable, no joint limits)")
    variants = [("default (rebound-compensated, spot speed, 'uniform' spacing)", sc),
                ("one constant nozzle speed", spray(sc, deposition={"compensate_rebound": False})),
                ("nozzle (not spot) at the asked speed", spray(sc, timing={"speed_along": "nozzle"})),
                ("paper: jet-diameter spacing, constant nozzle speed",
                 spray(sc, path={"spacing_m": "jet"}, deposition={"compensate_rebound": False},
                       timing={"speed_along": "nozzle"}))]
    base_cv = None
    for name, v in variants:
        geo = plan_geometry(surf, v)
        sched = plan_schedule(geo, v, False)
        q = np.zeros((len(geo.path), chain.n))
        _, _, st, _ = lay_layer(geo, sched, q, np.ones(len(geo.path), bool), chain, v)
        base_cv = st.cv if base_cv is None else base_cv
        print(f"  {name:58s} mean {st.mean_mm:6.1f} mm, CV {st.cv * 100:5.2f} % "
              f"({st.cv / base_cv:.2f}× default), within ±{tol:.0f} mm "
              f"{st.within_tolerance * 100:5.1f} %, spacing {sched.spacing:.3f} m, {sched.passes} passes")

    # 4. perception's result from a simulated scan
    lc = cfg.sim.lidar.model_copy(update={"points": 400_000 if args.quick else cfg.sim.lidar.points})
    lidar = SimLidar(world, lc)
    q0 = np.array(lc.joints)
    true_pose, _ = lidar_poses(chain, cfg.machine.lidar_mount, lc, q0)
    scan = lidar.scan(true_pose, seed=7)
    # the mounting error as zeroing/calibration would find it (perception's benchmark measures that)
    T = pose_of(chain, cfg.machine.lidar_mount, q0, lc.mount_error_rpy_deg)
    t0 = time.perf_counter()
    result = process_scan(transform(scan.points, T), cfg.perception,
                          load_design(cfg.perception.design, cfg.directory), T[:3, 3])
    t_perc = time.perf_counter() - t0
    psurf: TargetSurface = surface_from_scan(result)
    print(f"perception: {len(scan)} returns → {len(psurf.points)} lining points in {t_perc:.2f} s "
          f"(LiDAR: {lc.points} rays, range σ {lc.range_sigma_m} m, dust {lc.dust_fraction * 100:.0f} %, "
          f"mounting error {lc.mount_error_rpy_deg}° corrected as calibrated)")
    pplan, timer, totals = timed_plan(psurf, solver, sc, q0)
    got = report_plan("perception's cloud", pplan, world, chain, normals, timer, True, tol, totals,
                      sc.trajectory)
    print(f"  ratio: planning / perception time {got['time'] / t_perc:.2f}×; CV perception / "
          f"truth {got['cv'] / max(ref['cv'], 1e-9):.2f}×")

    # 4b. two scans: the second from the boom run out along the tunnel, which sees the rock that
    # the steel arches hide from the first (merged by FK, then ICP)
    q2 = np.array(_SECOND_SCAN)
    pose2, _ = lidar_poses(chain, cfg.machine.lidar_mount, lc, q2)
    scan2 = lidar.scan(pose2, seed=8)
    t0 = time.perf_counter()
    result2 = perceive([scan.points, scan2.points], cfg.perception,
                       load_design(cfg.perception.design, cfg.directory), chain,
                       cfg.machine.lidar_mount, [q0, q2], lc.mount_error_rpy_deg)
    t_perc2 = time.perf_counter() - t0
    print(f"two scans: the second at joints {list(_SECOND_SCAN)} (sensor at "
          f"{np.round(pose2[:3, 3], 2).tolist()} m), merged and perceived in {t_perc2:.2f} s")
    plan2, timer, totals = timed_plan(surface_from_scan(result2), solver, sc, q0)
    two = report_plan("perception's cloud from two scans", plan2, world, chain, normals, timer, True, tol,
                      totals, sc.trajectory)
    print(f"  ratio: CV two scans / one scan {two['cv'] / max(got['cv'], 1e-9):.2f}×")

    # 5. where the boom stands: the same section length at other distances
    if not args.quick:
        print("the section at other distances from the boom (true rock; reachable and clear)")
        for ahead in (6.0, 9.0):
            v = spray(sc, target={"start_ahead_m": ahead})
            s2 = surface_from_truth(truth, (_BEHIND_M, min(ahead + sc.target.length_m + 2.0,
                                                           wc.face_station_m)), 0.031)
            t0 = time.perf_counter()
            p = plan_spray(s2, solver, v)
            print(f"  {ahead:4.1f} m ahead: section {p.region.start:.2f}…{p.region.end:.2f} m, "
                  f"reachable {p.reachable.mean() * 100:.1f} % (solved "
                  f"{p.joints.reachable.mean() * 100:.1f} %), covered {p.stats.covered * 100:.1f} %, "
                  f"CV {p.stats.cv * 100:.1f} %, {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

"""Joint control benchmark: controller step time, and the paper's tracking experiment on the
simulated boom with the paper's fuzzy PID, plain PID and feedforward + fuzzy PID side by side.

1. Controller step for all 8 joints, per mode, µs per joint; baseline: textbook Mamdani inference
   (min-max, centroid on a 61-point universe) of the same three 7×7 tables, in this process.
2. Tracking (``shotcrete sim track``: 80 points, 0.3 m/s, 1 m stand-off, realistic sensor noise and
   residual calibration bias): the nominal plant, then plants randomised across the ranges of
   config/sim.toml (10 seeds, bending mode on), the same tuning for all. Baseline: the paper's
   fuzzy PID on the same plants and seeds; ratios are ff-fuzzy over fuzzy. Targets (issue 5) and
   the paper's real-machine figures are printed for reference.
3. Sensitivity of ff-fuzzy on the nominal plant, seed 0, one change at a time; among them MEMS
   inclinometers that read specific force (acceleration error) alone, and with the rate gyros of
   config/sim.toml [sensors.gyro] fused by the estimator ([estimator.fusion], acceleration
   compensated).

Run: ``.venv/bin/python tests/benchmarks/bench_control.py [--quick]`` (quick: 3 seeds).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from daemon.config import Config, load_config
from daemon.control.estimator import JointState
from daemon.control.experiment import Plan, arc_path, plan_path, run_track
from daemon.control.feedforward import ValveModel
from daemon.control.fuzzy import DKD, DKI, DKP, FuzzyTuner
from daemon.control.pid import JointController, Reference, joint_modes
from daemon.kinematics.chain import Chain

CONTROLLERS = ("fuzzy", "pid", "ff-fuzzy")
PAPER = "paper, real machine: position 36 / 79 mm, angle 1.45 / 2.6° (mean / max)"
TARGETS = {"nominal": (5.0, 12.0, 0.1, 0.25), "randomised": (8.0, 25.0, 0.15, 0.6)}


def mamdani(E: float, EC: float, universe: np.ndarray, centres: np.ndarray) -> tuple[float, ...]:
    """Textbook Mamdani: min for AND, clipped output sets, max aggregation, centroid."""
    def mu(x: np.ndarray | float) -> np.ndarray:
        x = np.asarray(x, dtype=float)[..., None]
        return np.clip(1.0 - np.abs(x - centres), 0.0, 1.0)

    me, mec = mu(E), mu(EC)
    sets = mu(universe)  # (U, 7)
    out = []
    for table in (DKP, DKI, DKD):
        agg = np.zeros(len(universe))
        for i in range(7):
            for j in range(7):
                w = min(me[i], mec[j])
                if w > 0:
                    agg = np.maximum(agg, np.minimum(w, sets[:, int(table[i, j]) + 3]))
        out.append(float(np.sum(agg * universe) / np.sum(agg)))
    return tuple(out)


def bench_step(chain: Chain, cfg) -> None:
    print("controller step, all 8 joints (measured here, indicative):")
    valve = ValveModel.from_config(chain, cfg.control.valves)
    rng = np.random.default_rng(0)
    q = chain.mid
    n = 4000
    meas = [JointState(q + 0.01 * rng.standard_normal(8), 0.01 * rng.standard_normal(8)) for _ in range(64)]
    ref = Reference(q=q, v=np.full(8, 0.02), v_ahead=np.full(8, 0.02))
    centres = np.arange(-3.0, 4.0)
    universe = np.linspace(-3, 3, 61)
    t0 = time.perf_counter()
    m = 200
    for _ in range(m):
        mamdani(rng.uniform(-3, 3), rng.uniform(-3, 3), universe, centres)
    mamdani_us = (time.perf_counter() - t0) / m * 1e6
    tuner = FuzzyTuner()
    E, EC = rng.uniform(-3, 3, 8), rng.uniform(-3, 3, 8)
    t0 = time.perf_counter()
    for _ in range(n):
        tuner.adjust(E, EC)
    single_us = (time.perf_counter() - t0) / n * 1e6 / 8
    print(f"  fuzzy inference per joint: singleton {single_us:.2f} µs, Mamdani baseline "
          f"{mamdani_us:.0f} µs ({mamdani_us / single_us:.0f}× slower)")
    for mode in ("pid", "fuzzy", "ff-fuzzy"):
        ctl = JointController(chain, cfg.control.controller, joint_modes(chain, cfg.control.controller, mode),
                              valve, 0.01)
        t0 = time.perf_counter()
        for k in range(n):
            ctl.step(meas[k % 64], ref, 0.01)
        per_joint = (time.perf_counter() - t0) / n * 1e6 / 8
        ok = "meets" if per_joint <= 20.0 else "MISSES"
        print(f"  {mode:9s} step: {per_joint:6.2f} µs per joint ({ok} the 20 µs target; "
              f"{mamdani_us / per_joint:.0f}× faster than one Mamdani inference per joint)")


_PLAN: Plan | None = None

# what each change does to ff-fuzzy on the nominal plant (seed 0)
VARIANTS = {
    "ff-pid (no fuzzy tuning)": "ff-pid",
    "no on-line identification": "no-online",
    "bending mode off": "no-bending",
    "bending 1.5 Hz, ζ 0.05": "mode-1.5hz",
    "no residual sensor bias": "no-bias",
    "MEMS inclinometers (acceleration error)": "mems",
    "MEMS inclinometers + gyro fusion": "mems-fusion",
}


def _variant(cfg: Config, name: str) -> Config:
    sim, control = cfg.sim, cfg.control
    bending = sim.plant.bending
    if name == "no-bending":
        bending = bending.model_copy(update={"enabled": False})
    elif name == "mode-1.5hz":
        bending = bending.model_copy(update={"frequency_hz": 1.5, "damping_ratio": 0.05})
    sensors = dict(sim.sensors.joints)
    for joint, sc in sensors.items():
        if name in ("mems", "mems-fusion") and sc.kind == "inclinometer":
            sensors[joint] = sc.model_copy(update={"acceleration_error": True})
        elif name == "no-bias":
            cal = control.estimator.joints[joint]
            key = "offset_m" if sc.kind == "draw_wire" else "offset_deg"
            sensors[joint] = sc.model_copy(update={key: getattr(cal, key)})
    gyro = sim.sensors.gyro
    if name == "mems-fusion":
        gyro = gyro.model_copy(update={"enabled": True})
        estimator = control.estimator.model_copy(update={
            "fusion": control.estimator.fusion.model_copy(update={"enabled": True,
                                                                  "compensate_acceleration": True})})
        control = control.model_copy(update={"estimator": estimator})
    if name == "no-online":
        control = control.model_copy(update={"identify": control.identify.model_copy(update={"online": False})})
    sim = sim.model_copy(update={"plant": sim.plant.model_copy(update={"bending": bending}),
                                 "sensors": sim.sensors.model_copy(update={"joints": sensors,
                                                                           "gyro": gyro})})
    return dataclasses.replace(cfg, sim=sim, control=control)


def _run(args: tuple[str, int, bool, str]) -> tuple[str, int, bool, str, dict, dict, float]:
    global _PLAN
    controller, seed, randomise, variant = args
    cfg = _variant(load_config(), variant)
    chain = Chain.from_config(cfg.machine)
    if _PLAN is None:
        _PLAN = plan_path(cfg, chain, arc_path(cfg.control.experiment))
    r = run_track(cfg, chain, controller, seed, randomise, _PLAN)  # type: ignore[arg-type]
    return controller, seed, randomise, variant, r.summary(), r.plant, r.speed_m_s


def _fmt(s: dict) -> str:
    p, a = s["position_error_mm"], s["angle_error_deg"]
    return f"{p['mean']:6.2f} /{p['max']:6.2f} mm  {a['mean']:.3f} /{a['max']:.3f}°"


def _verdict(stats: tuple[float, float, float, float], target: tuple[float, float, float, float]) -> str:
    names = ("mean", "max", "angle mean", "angle max")
    misses = [f"{n} {v:.3g} > {t:g}" for n, v, t in zip(names, stats, target, strict=True) if v > t]
    return "all targets met" if not misses else "MISSED: " + ", ".join(misses)


def bench_tracking(quick: bool) -> None:
    cfg = load_config()
    seeds = list(range(1, 4 if quick else 11))
    jobs = [(c, 0, False, "") for c in CONTROLLERS] + [(c, s, True, "") for s in seeds for c in CONTROLLERS]
    jobs += [("ff-pid" if v == "ff-pid" else "ff-fuzzy", 0, False, v) for v in VARIANTS.values()]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        results = list(pool.map(_run, jobs))
    wall = time.perf_counter() - t0
    by = {(c, s, r): (summ, plant, speed) for c, s, r, v, summ, plant, speed in results if not v}
    variants = {v: summ for _, _, _, v, summ, _, _ in results if v}
    ex = cfg.control.experiment
    print(f"\ntracking: {ex.points} points, arc {ex.arc_deg[0]:g}–{ex.arc_deg[1]:g}° of a {ex.radius_m} m "
          f"section {ex.distance_m} m ahead, {ex.standoff_m} m stand-off, {by[('fuzzy', 0, False)][2]:.2f} m/s; "
          f"{len(jobs)} runs in {wall:.0f} s")
    nominal = cfg.sim.plant.joints["lift"]
    b = cfg.sim.plant.bending
    print(f"nominal plant (config/sim.toml): delay {nominal.transport_delay_s * 1e3:.0f} ms, spool lag "
          f"{nominal.spool_lag_s * 1e3:.0f} ms, deadband {nominal.deadband:.0%}, actuator lag "
          f"{nominal.actuator_lag_s * 1e3:.0f} ms, friction {nominal.friction:.0%}, bending {b.frequency_hz} Hz "
          f"ζ {b.damping_ratio}; inclinometers 0.01° noise, +0.02° residual bias")
    print(f"  {'plant':14s}" + "".join(f"{c:>34s}" for c in CONTROLLERS))
    line = "".join(f"{_fmt(by[(c, 0, False)][0]):>34s}" for c in CONTROLLERS)
    print(f"  {'nominal':14s}{line}")
    for s in seeds:
        plant = by[("fuzzy", s, True)][1]
        hz = plant["bending_hz"]
        tag = f"seed {s:2d} {hz[0]:.1f}Hz" if hz else f"seed {s}"
        print(f"  {tag:14s}" + "".join(f"{_fmt(by[(c, s, True)][0]):>34s}" for c in CONTROLLERS))
    print(f"  {PAPER}")

    def stats(controller: str, runs: list[tuple[int, bool]]) -> tuple[float, float, float, float]:
        ss = [by[(controller, s, r)][0] for s, r in runs]
        return (float(np.mean([x["position_error_mm"]["mean"] for x in ss])),
                float(np.max([x["position_error_mm"]["max"] for x in ss])),
                float(np.mean([x["angle_error_deg"]["mean"] for x in ss])),
                float(np.max([x["angle_error_deg"]["max"] for x in ss])))

    for label, runs in (("nominal", [(0, False)]), ("randomised", [(s, True) for s in seeds])):
        print(f"\n{label} ({len(runs)} plant{'s' if len(runs) > 1 else ''}): mean of means / max of maxima")
        base = stats("fuzzy", runs)
        for c in CONTROLLERS:
            st = stats(c, runs)
            ratio = st[0] / base[0]
            print(f"  {c:9s} {st[0]:6.2f} / {st[1]:6.2f} mm, {st[2]:.3f} / {st[3]:.3f}°   "
                  f"(position mean {ratio:.2f}× the paper's fuzzy PID)")
        print(f"  ff-fuzzy vs targets ≤ {TARGETS[label][0]:g} / {TARGETS[label][1]:g} mm, "
              f"≤ {TARGETS[label][2]:g} / {TARGETS[label][3]:g}°: {_verdict(stats('ff-fuzzy', runs), TARGETS[label])}")
    print("\nsensitivity, nominal plant, seed 0 (ff-fuzzy unless named):")
    print(f"  {'as configured':42s}{_fmt(by[('ff-fuzzy', 0, False)][0])}")
    for label, v in VARIANTS.items():
        print(f"  {label:42s}{_fmt(variants[v])}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 randomised seeds instead of 10")
    args = parser.parse_args()
    cfg = load_config()
    chain = Chain.from_config(cfg.machine)
    bench_step(chain, cfg)
    bench_tracking(args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Kinematics benchmark: closed-form fixed-joint IK throughput and latency, against a generic
numerical IK (scipy least squares from a mid-range seed) on the same poses, and the 5-D redundant
IK's success rate and time per solve on reachable random targets.

Run: .venv/bin/python tests/benchmarks/bench_kinematics.py [--quick]
Targets (issue 2): closed form ≥ 300,000 poses/s batched (all branches), single pose ≤ 50 µs;
redundant 5-D success ≥ 99 % on reachable targets.

A single pose goes through the numba-compiled kernel (daemon/kinematics/fixed_ik_jit.py); its first
call is timed apart, in a fresh process with an empty numba cache (import + JIT compile) and in
this one (import + load from the cache), and the latencies are of later calls. The in-process
baseline for one pose is the batched numpy path (FixedJointIK._solve) given a batch of one.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.optimize import least_squares

from daemon.config import load_config
from daemon.kinematics.chain import Chain
from daemon.kinematics.fixed_ik import FixedJointIK
from daemon.kinematics.geometry import angle_between, rotation_angle
from daemon.kinematics.solve import IKSolver


def best_of(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


_FIRST_CALL = """
import time
import numpy as np
from daemon.config import load_config
from daemon.kinematics.chain import Chain
from daemon.kinematics.fixed_ik import FixedJointIK
chain = Chain.from_config(load_config().machine)
ik = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0})
T = chain.fk(np.zeros(8))
t0 = time.perf_counter()
ik.solve(T)
print(time.perf_counter() - t0)
"""


def first_call_cold() -> float:
    """Seconds for the first single-pose solve in a fresh process with an empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True, check=True,
                             env={**os.environ, "NUMBA_CACHE_DIR": cache})
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    cfg = load_config()
    chain = Chain.from_config(cfg.machine)
    ik = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0})
    rng = np.random.default_rng(2026)
    n = 20_000 if args.quick else 100_000
    q = rng.uniform(chain.lower, chain.upper, size=(n, 8))
    q[:, 4:6] = 0.0
    T = chain.fk(q)

    print("closed-form fixed-joint IK (swing = tele2 = 0), all 8 branches, batched")
    t_nov = best_of(lambda: ik.solve(T, verify=False), 3)
    t_ver = best_of(lambda: ik.solve(T, verify=True), 3)
    sol = ik.solve(T)
    print(f"  poses                      {n}")
    print(f"  throughput, IK only        {n / t_nov:,.0f} poses/s  ({t_nov / n * 1e6:.2f} µs/pose)")
    print(f"  throughput, IK + FK check  {n / t_ver:,.0f} poses/s  ({t_ver / n * 1e6:.2f} µs/pose)")
    print(f"  branches per pose          {sol.ok.sum(axis=1).min()}..{sol.ok.sum(axis=1).max()}"
          f"; in limits per pose: mean {sol.in_limits.sum(axis=1).mean():.3f}")
    perr = sol.pos_err[sol.ok].max()
    aerr = sol.ang_err[sol.ok].max()
    print(f"  worst FK error             {perr:.1e} m, {aerr:.1e} rad")
    reps = 300 if args.quick else 2000
    t_cold = first_call_cold()
    t0 = time.perf_counter()
    ik.solve(T[0])
    t_warm = time.perf_counter() - t0
    print(f"  first call (JIT compile)   {t_cold:.2f} s in a fresh process with an empty numba cache; "
          f"{t_warm:.2f} s loading numba's cache (numba import included in both)")

    def latency(fn) -> np.ndarray:  # type: ignore[no-untyped-def]
        lat = []
        for i in range(reps):
            Ti = T[i]
            t0 = time.perf_counter()
            fn(Ti)
            lat.append(time.perf_counter() - t0)
        return np.array(lat) * 1e6

    lat_ik = latency(ik.solve_one)
    lat_us = latency(ik.solve)
    lat_np_ik = latency(lambda Ti: ik._solve(Ti[None], verify=False))
    lat_np = latency(lambda Ti: ik._solve(Ti[None], verify=True))
    print(f"  single pose, IK only       median {np.median(lat_ik):.1f} µs, p99 {np.percentile(lat_ik, 99):.1f} µs")
    print(f"  single pose, IK + FK check median {np.median(lat_us):.1f} µs, p99 {np.percentile(lat_us, 99):.1f} µs")
    print(f"  baseline: one pose by the batched numpy path: IK only median {np.median(lat_np_ik):.1f} µs, "
          f"IK + FK check {np.median(lat_np):.1f} µs")
    print(f"  ratio: compiled single pose is {np.median(lat_np_ik) / np.median(lat_ik):.0f}× (IK only), "
          f"{np.median(lat_np) / np.median(lat_us):.0f}× (IK + FK check) faster than the numpy path")
    py = time.perf_counter()
    x = 0.5
    for _ in range(100_000):
        x = x * 0.999 + 0.001
    py = (time.perf_counter() - py) / 100_000
    print(f"  (this machine's Python: {py * 1e9:.0f} ns per float multiply-add in a loop)")

    # baseline: a generic numerical IK on the same poses, the 6 free joints from mid-range
    m = 100 if args.quick else 300
    free = [0, 1, 2, 3, 6, 7]
    mid = chain.mid[free]

    def solve_numeric(Tt: np.ndarray) -> np.ndarray:
        def resid(x: np.ndarray) -> np.ndarray:
            qq = np.zeros(8)
            qq[free] = x
            Tq = chain.fk(qq)
            return np.concatenate([Tq[:3, 3] - Tt[:3, 3], (Tq[:3, :3] - Tt[:3, :3]).ravel()])

        r = least_squares(resid, mid, bounds=(chain.lower[free], chain.upper[free]))
        out = np.zeros(8)
        out[free] = r.x
        return out

    t0 = time.perf_counter()
    qn = np.array([solve_numeric(T[i]) for i in range(m)])
    t_num = (time.perf_counter() - t0) / m
    Tn = chain.fk(qn)
    pe = np.linalg.norm(Tn[:, :3, 3] - T[:m, :3, 3], axis=1)
    ae = rotation_angle(Tn[:, :3, :3], T[:m, :3, :3])
    succ = (pe < 1e-6) & (ae < 1e-6)
    print("baseline: scipy least_squares (trust-region, bounds) from mid-range, same poses")
    print(f"  poses {m}: success {succ.mean() * 100:.1f} %  (error < 1 µm and 1 µrad)")
    print(f"  error median {np.median(pe) * 1000:.3f} mm, max {pe.max() * 1000:.1f} mm, "
          f"angle max {np.degrees(ae.max()):.2f}°")
    print(f"  time {t_num * 1e3:.2f} ms/pose")
    print(f"  ratio: closed form batched is {t_num / (t_ver / n):,.0f}× faster (with FK check), "
          f"single pose {t_num / (np.median(lat_us) * 1e-6):,.0f}× faster")

    # 5-D redundant IK on reachable random targets: all 8 joints random within limits
    solver = IKSolver(chain, cfg.machine.ik)
    k = 100 if args.quick else 500
    q8 = rng.uniform(chain.lower, chain.upper, size=(k, 8))
    T8 = chain.fk(q8)
    ok = 0
    worst_p = worst_a = 0.0
    t0 = time.perf_counter()
    for i in range(k):
        r = solver.solve_axis(T8[i, :3, 3], T8[i, :3, 0], mode="redundant")
        if r.chosen is not None:
            ok += 1
            p, x = chain.nozzle(r.chosen)
            worst_p = max(worst_p, float(np.linalg.norm(p - T8[i, :3, 3])))
            worst_a = max(worst_a, float(angle_between(x, T8[i, :3, 0])))
    t_red = (time.perf_counter() - t0) / k
    okf = sum(solver.solve_axis(T8[i, :3, 3], T8[i, :3, 0], mode="fixed").chosen is not None
              for i in range(k))
    print("5-D redundant IK (all 8 joints), reachable random targets, no seed (cold start)")
    print(f"  targets {k}: success {ok / k * 100:.1f} %   (paper's fixed-joint 5-D: {okf / k * 100:.1f} %)")
    print(f"  worst error {worst_p:.1e} m, {worst_a:.1e} rad; time {t_red * 1e3:.1f} ms/solve")
    seeds = np.clip(q8 + rng.normal(0.0, 0.02, q8.shape), chain.lower, chain.upper)
    t0 = time.perf_counter()
    res = solver.redundant.solve(T8[:, :3, 3], T8[:, :3, 0], seeds)
    t_warm = (time.perf_counter() - t0) / k
    print(f"  warm start (seed within ~0.02 of a solution, batched): success "
          f"{res.converged.mean() * 100:.1f} %, {t_warm * 1e3:.3f} ms/target, "
          f"iterations mean {res.iterations.mean():.1f}")


if __name__ == "__main__":
    main()

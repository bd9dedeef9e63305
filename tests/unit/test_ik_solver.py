"""The IK entry point: 5-D redundant IK, the paper's selection rules, paths and reasons."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.geometry import angle_between
from daemon.kinematics.selection import choose
from daemon.kinematics.settings import SelectionConfig
from daemon.kinematics.solve import IKSolver


@pytest.fixture(scope="module")
def solver(cfg: Config, chain: Chain) -> IKSolver:
    return IKSolver(chain, cfg.machine.ik)


def test_redundant_5d_reaches_random_reachable_targets_within_limits(chain: Chain, solver: IKSolver) -> None:
    rng = np.random.default_rng(21)
    q = rng.uniform(chain.lower, chain.upper, size=(60, 8))
    T = chain.fk(q)
    reached = 0
    for i in range(len(q)):
        r = solver.solve_axis(T[i, :3, 3], T[i, :3, 0], mode="redundant")
        if r.chosen is None:
            continue
        reached += 1
        p, x = chain.nozzle(r.chosen)
        assert np.linalg.norm(p - T[i, :3, 3]) < 1e-8
        assert angle_between(x, T[i, :3, 0]) < 1e-8
        assert chain.within_limits(r.chosen, tol=0.0)
    assert reached >= 59


def test_redundant_batch_keeps_the_swing_near_zero_when_it_can(chain: Chain, solver: IKSolver) -> None:
    rng = np.random.default_rng(22)
    q = rng.uniform(chain.lower, chain.upper, size=(40, 8))
    q[:, 4] = 0.0
    T = chain.fk(q)
    seeds = np.clip(q + rng.normal(0, 0.05, q.shape), chain.lower, chain.upper)
    seeds[:, 4] = 0.3  # start swung; the null-space goal pulls it back while the task holds
    res = solver.redundant.solve(T[:, :3, 3], T[:, :3, 0], seeds)
    assert res.converged.all()
    assert np.median(np.abs(res.q[:, 4])) < 0.3


def test_full_pose_redundant_matches_orientation(chain: Chain, solver: IKSolver) -> None:
    q = np.array([0.3, 0.5, 1.2, -0.4, 0.1, 0.6, 0.4, 0.7])
    T = chain.fk(q)
    r = solver.solve_pose(T, mode="redundant")
    assert r.chosen is not None
    assert np.allclose(chain.fk(r.chosen), T, atol=1e-8)


def test_out_of_reach_target_says_so(solver: IKSolver) -> None:
    r = solver.solve_axis([35.0, 0.0, 3.0], [1.0, 0.0, 0.0], mode="redundant")
    assert r.chosen is None and r.reason is not None and r.reason.startswith("out of reach")
    r = solver.solve_axis([35.0, 0.0, 3.0], [1.0, 0.0, 0.0], mode="fixed")
    assert r.chosen is None and r.reason is not None and r.reason.startswith("out of reach")


def test_fixed_6d_pose_beyond_limits_reports_the_joint(chain: Chain, solver: IKSolver) -> None:
    q = np.array([0.0, 1.6, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # lift 91.7°, above its 75° limit
    r = solver.solve_pose(chain.fk(q), mode="fixed")
    assert r.chosen is None
    assert r.reason is not None and r.reason.startswith("joint limit") and "lift" in r.reason
    assert len(r.solutions) == 8  # the branches exist, they are just outside the limits


def test_fixed_5d_finds_a_roll_that_works(chain: Chain, solver: IKSolver) -> None:
    q = np.array([0.2, 0.6, 1.0, -0.5, 0.0, 0.0, 0.4, 0.8])
    p, x = chain.nozzle(q)
    r = solver.solve_axis(p, x, mode="fixed")
    assert r.chosen is not None
    p2, x2 = chain.nozzle(r.chosen)
    assert np.linalg.norm(p2 - p) < 1e-9 and angle_between(x2, x) < 1e-9
    assert r.chosen[4] == 0.0 and r.chosen[5] == 0.0  # the paper's frozen joints stay frozen


def test_selection_prefers_least_change(chain: Chain) -> None:
    prev = chain.mid.copy()
    near = prev + 0.01 * chain.range
    far = prev + 0.2 * chain.range
    idx, _ = choose(chain, SelectionConfig(), np.array([far, near]), np.array([True, True]), prev)
    assert idx == 1


def test_selection_prefers_moving_joints_near_the_end(chain: Chain) -> None:
    prev = chain.mid.copy()
    move_slew = prev.copy()
    move_slew[0] += 0.05 * chain.range[0]
    move_tilt = prev.copy()
    move_tilt[7] += 0.05 * chain.range[7]
    idx, _ = choose(chain, SelectionConfig(), np.array([move_slew, move_tilt]), np.array([True, True]), prev)
    assert idx == 1


def test_selection_keeps_increment_direction(chain: Chain) -> None:
    prev = chain.mid.copy()
    up = prev.copy()
    up[3] += 0.05 * chain.range[3]
    down = prev.copy()
    down[3] -= 0.05 * chain.range[3]
    prev_delta = np.zeros(8)
    prev_delta[3] = -0.01
    cfg = SelectionConfig(direction_penalty=1.0)
    idx, _ = choose(chain, cfg, np.array([up, down]), np.array([True, True]), prev, prev_delta)
    assert idx == 1


def test_selection_never_picks_an_unusable_candidate(chain: Chain) -> None:
    prev = chain.mid.copy()
    idx, _ = choose(chain, SelectionConfig(), np.array([prev, prev]), np.array([False, False]), prev)
    assert idx is None


def _arch(x: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    a = np.radians(np.linspace(-10, 190, n))
    P = np.stack([np.full_like(a, x), 4.5 * np.cos(a), 2.0 + 4.5 * np.sin(a)], 1)
    D = np.stack([np.zeros_like(a), np.cos(a), np.sin(a)], 1)
    return P, D


def test_redundant_path_over_an_arch_is_continuous(chain: Chain, solver: IKSolver) -> None:
    P, D = _arch(9.0, 120)
    r = solver.solve_path(P, D, mode="redundant")
    assert r.reachable.all()
    p, x = chain.nozzle(r.q)
    assert np.max(np.linalg.norm(p - P, axis=1)) < 1e-7
    assert np.max(angle_between(x, D)) < 1e-7
    assert np.max(r.max_step / chain.range) < 0.06


def test_fixed_path_jumps_where_redundant_does_not(chain: Chain, solver: IKSolver) -> None:
    """Brief §2: the frozen-joint arm needs a large mid-arch jump; all 8 joints avoid it."""
    P, D = _arch(9.0, 120)
    fixed = solver.solve_path(P, D, mode="fixed")
    red = solver.solve_path(P, D, mode="redundant")
    assert np.max(fixed.max_step / chain.range) > 0.3
    assert np.max(red.max_step / chain.range) < 0.06


def test_path_rejects_bad_input(solver: IKSolver) -> None:
    with pytest.raises(ValueError, match="finite"):
        solver.solve_path([[1.0, np.nan, 0.0]], [[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="zero vector"):
        solver.solve_path([[9.0, 0.0, 3.0]], [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        solver.solve_path([[9.0, 0.0]], [[1.0, 0.0]])
    for seed in (np.full(8, np.nan), np.zeros(3)):
        with pytest.raises(ValueError, match="seed must be 8 finite joint values"):
            solver.solve_path([[9.0, 0.0, 3.0]], [[0.0, 0.0, 1.0]], seed=seed)


def test_unreachable_point_in_a_path_is_a_hole_with_a_reason(chain: Chain, solver: IKSolver) -> None:
    P, D = _arch(9.0, 30)
    P[10] = [40.0, 0.0, 3.0]
    r = solver.solve_path(P, D, mode="redundant")
    assert not r.reachable[10] and r.reason[10] is not None and "out of reach" in r.reason[10]
    assert r.reachable[np.arange(30) != 10].all()


def test_smoothing_removes_null_space_zigzag_and_keeps_every_target(cfg: Config, chain: Chain) -> None:
    phi = np.radians(np.linspace(40, 80, 15))
    normal = np.stack([np.zeros_like(phi), -np.cos(phi), np.sin(phi)], axis=1)
    positions = np.array([9.0, 0.0, 2.5]) + 4.5 * normal
    solver = IKSolver(chain, cfg.machine.ik)
    q = solver.solve_path(positions, normal).q
    # zigzag through the null space point by point (the nozzle barely moves)
    J, _, _ = chain.task_jacobian(q)
    null = np.array([np.linalg.svd(Ji)[2][-1] for Ji in J])
    null *= np.sign(null[:, 2:3])
    zig = q + 0.02 * (-1.0) ** np.arange(15)[:, None] * null
    smooth = solver.smooth_path(positions, normal, zig)
    tip, axis = chain.nozzle(smooth)
    assert np.max(np.linalg.norm(tip - positions, axis=1)) < 1e-9
    assert np.max(angle_between(axis, normal)) < 1e-9
    rough = np.abs(np.diff(zig, 2, axis=0)).max()
    assert np.abs(np.diff(smooth, 2, axis=0)).max() < 0.2 * rough


def test_redundant_path_joints_move_smoothly(chain: Chain, solver: IKSolver) -> None:
    """No null-space zigzag: the second difference of every joint along a dense arch stays at
    a few mm or mrad (point-by-point resolution left it at 20-35)."""
    P, D = _arch(9.0, 200)
    r = solver.solve_path(P, D, mode="redundant")
    assert r.reachable.all()
    assert np.max(np.sqrt(np.mean(np.diff(r.q, 2, axis=0) ** 2, axis=0))) < 5e-3

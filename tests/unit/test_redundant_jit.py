"""The compiled 5-D redundant IK kernel against the numpy solver it replaces, the exact bounded
nearest-rock query against a plain KD-tree, and the Savitzky-Golay smoothing against scipy's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_filter
from scipy.spatial import cKDTree

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.clearance import RockCloud
from daemon.kinematics.redundant_ik import RedundantIK
from daemon.kinematics.settings import IKConfig
from daemon.kinematics.solve import IKSolver, savgol_quadratic


@pytest.fixture(scope="module")
def solver(cfg: Config, chain: Chain) -> IKSolver:
    return IKSolver(chain, cfg.machine.ik)


def _targets(chain: Chain, n: int, seed: int, spread: float) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(chain.lower, chain.upper, size=(n, chain.n))
    T = chain.fk(q)
    seeds = chain.clip(q + rng.normal(0.0, spread, q.shape) * chain.range)
    return T[:, :3, 3], T[:, :3, 0], seeds


def _both(ik: RedundantIK, P: np.ndarray, X: np.ndarray, S: np.ndarray):  # type: ignore[no-untyped-def]
    ik.compiled = True
    a = ik.solve(P, X, S)
    ik.compiled = False
    try:
        b = ik.solve(P, X, S)
    finally:
        ik.compiled = True
    return a, b


@pytest.mark.parametrize("which", ["polish", "redundant"])
@pytest.mark.parametrize("spread", [0.02, 0.2])
def test_kernel_matches_the_numpy_solver(solver: IKSolver, chain: Chain, which: str, spread: float) -> None:
    """Least-motion polish and the solver with null-space goals, from near and from far seeds:
    the same targets converge, in the same number of iterations, to the same joints, with the
    same conditioning and reasons."""
    ik = getattr(solver, which)
    P, X, S = _targets(chain, 150, 7, spread)
    a, b = _both(ik, P, X, S)
    np.testing.assert_array_equal(a.converged, b.converged)
    assert a.converged.mean() > 0.5
    np.testing.assert_array_equal(a.iterations, b.iterations)
    ok = a.converged
    np.testing.assert_allclose(a.q[ok], b.q[ok], atol=1e-6)
    np.testing.assert_allclose(a.condition[ok], b.condition[ok], atol=1e-7)
    assert [r is None for r in a.reason] == [r is None for r in b.reason]
    tip, axis = chain.nozzle(a.q[ok])
    assert np.max(np.linalg.norm(tip - P[ok], axis=1)) < 1e-6
    assert np.min(np.sum(axis * X[ok], axis=1)) > np.cos(1e-6)


def test_kernel_reports_an_unreachable_target_like_the_numpy_solver(solver: IKSolver, chain: Chain) -> None:
    """A target beyond the boom's reach does not converge on either path and gets a reason."""
    P = np.array([[40.0, 0.0, 3.0], [5.0, 1.0, 4.0]])
    X = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    S = np.tile(chain.mid, (2, 1))
    a, b = _both(solver.redundant, P, X, S)
    assert not a.converged[0] and not b.converged[0]
    assert a.reason[0] is not None and a.reason[0] == b.reason[0]


def test_kernel_from_seeds_at_the_limits_matches_the_numpy_solver(solver: IKSolver, chain: Chain) -> None:
    """Seeds pressed against the limits (the joints held there drop out of the step): the same
    convergence, iterations and joints as the numpy solver, inside the limits."""
    P, X, _ = _targets(chain, 100, 11, 0.0)
    S = np.where(np.arange(chain.n) % 2 == 0, chain.lower, chain.upper)[None].repeat(100, axis=0)
    a, b = _both(solver.polish, P, X, S)
    np.testing.assert_array_equal(a.converged, b.converged)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    # from that far the least-motion steps take joints in and out of the free set, and round-off
    # decides a few of those turns: the two meet the same targets, most at the same joints, a few
    # a little apart along the null space (two telescopes trading 3 mm)
    close = np.all(np.abs(a.q - b.q) < 1e-6, axis=1)
    assert close[a.converged].mean() > 0.8
    tip, _ = chain.nozzle(a.q[a.converged])
    assert np.max(np.linalg.norm(tip - P[a.converged], axis=1)) < 1e-6
    assert np.all(a.q >= chain.lower) and np.all(a.q <= chain.upper)


def test_bad_shapes_and_non_finite_input_are_refused(solver: IKSolver, chain: Chain) -> None:
    P, X, S = _targets(chain, 3, 2, 0.0)
    with pytest.raises(ValueError, match="must agree"):
        solver.polish.solve(P, X[:1], S)
    with pytest.raises(ValueError, match="must agree"):
        solver.polish.solve(P, X, S[:1])
    P[1, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        solver.polish.solve(P, X, S)


def test_rock_queries_are_those_of_a_plain_bounded_kd_tree() -> None:
    """Points everywhere (on the rock, near it, inside the shell, far outside the grid): distances
    and nearest points equal scipy's bounded query, for the cloud and a thinned subset of it."""
    rng = np.random.default_rng(3)
    a = rng.uniform(0.0, 2.0 * np.pi, 20000)
    s = rng.uniform(0.0, 8.0, 20000)
    shell = np.column_stack([s, 4.0 * np.cos(a), 4.0 * np.sin(a) + 3.0])
    normals = -np.column_stack([np.zeros_like(a), np.cos(a), np.sin(a)])
    rock = RockCloud(shell, normals, 0.05, 0.5)
    queries = np.concatenate([rng.uniform([-3, -7, -4], [11, 7, 10], (5000, 3)),
                              shell[:2000] + rng.normal(0.0, 0.3, (2000, 3)),
                              [[100.0, 0.0, 0.0], [-50.0, 40.0, 3.0]]])
    for cloud in (rock, rock.subset(0.2, 0.8), rock.subset(0.1, 5.0), RockCloud(shell, normals, 0.05, 3.0)):
        d, idx = cloud.nearest(queries)
        ref_d, _ = cKDTree(cloud.points).query(queries, distance_upper_bound=cloud.bound)
        np.testing.assert_array_equal(np.isfinite(d), np.isfinite(ref_d))
        near = np.isfinite(ref_d)
        assert near.sum() > 1000 and (~near).sum() > 50
        np.testing.assert_allclose(d[near], ref_d[near])
        np.testing.assert_allclose(np.linalg.norm(cloud.points[idx[near]] - queries[near], axis=1), ref_d[near])
        np.testing.assert_array_equal(idx[~near], len(cloud.points))
    with pytest.raises(ValueError, match="zero vector"):
        RockCloud(shell, np.zeros_like(shell), 0.05, 0.5)
    with pytest.raises(ValueError, match="finite"):
        RockCloud(np.vstack([shell, [[np.nan, 0, 0]]]), np.vstack([normals, [[1, 0, 0]]]), 0.05, 0.5)


@pytest.mark.parametrize("window", [3, 7, 9, 31])
def test_savgol_quadratic_is_scipys_interp_mode(window: int) -> None:
    x = np.random.default_rng(window).normal(size=(31, 8))
    np.testing.assert_allclose(savgol_quadratic(x, window),
                               savgol_filter(x, window, 2, axis=0, mode="interp"), atol=1e-12)


def test_an_even_smoothing_window_is_refused(cfg: Config) -> None:
    data = cfg.machine.ik.model_dump()
    data["path_smooth_window"] = 8
    with pytest.raises(ValueError, match="must be odd"):
        IKConfig.model_validate(data)


def _crown_case(chain: Chain) -> tuple[np.ndarray, ...]:
    """Targets below a flat crown at 6 m whose solutions put a link through it, and the crown
    as a rock cloud (points 5 cm apart, normals down)."""
    rng = np.random.default_rng(21)
    q = rng.uniform(chain.lower, chain.upper, size=(4000, chain.n))
    tip, axis = chain.nozzle(q)
    frames = chain.frames(q)[:, :, :3, 3]
    through = (tip[:, 2] < 5.0) & (frames[:, :, 2].max(axis=1) > 6.1)
    P, X, S = tip[through][:60], axis[through][:60], q[through][:60]
    g = np.arange(-12.0, 12.0, 0.05)
    xx, yy = np.meshgrid(g, g)
    crown = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, 6.0)])
    return P, X, S, crown, np.tile([0.0, 0.0, -1.0], (len(crown), 1))


def test_kernel_with_the_clearance_goal_matches_the_numpy_solver(solver: IKSolver, chain: Chain,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """With the rock looked up every iteration the compiled clearance goal is the numpy one: the
    same postures converge to the same joints in the same iterations; both lower the links."""
    from daemon.kinematics import redundant_ik
    from daemon.kinematics.clearance import Clearance

    P, X, S, crown, down = _crown_case(chain)
    assert len(P) >= 20
    clear = Clearance(chain, RockCloud(crown, down, 0.05, 0.5), 0.125)
    monkeypatch.setattr(redundant_ik, "_PLANE_MOVE", 0.0)
    ik = solver.redundant
    ik.compiled = True
    a = ik.solve(P, X, S, clearance=clear)
    ik.compiled = False
    try:
        b = ik.solve(P, X, S, clearance=clear)
    finally:
        ik.compiled = True
    np.testing.assert_array_equal(a.converged, b.converged)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    ok = a.converged
    assert ok.mean() > 0.5
    np.testing.assert_allclose(a.q[ok], b.q[ok], atol=1e-6)
    before = clear.gap(S)
    assert np.median(clear.gap(a.q[ok]) - before[ok]) > 0.05


def test_compiled_clearance_goal_with_planes_keeps_the_task_and_clears_the_links(
        solver: IKSolver, chain: Chain) -> None:
    """The shipped setting (the rock looked up every few iterations): targets met, and every
    converged posture clear of the crown by the checked 0.1 m, as with a look-up every iteration
    (every one of the seeds has a link through it)."""
    from daemon.kinematics.clearance import Clearance

    P, X, S, crown, down = _crown_case(chain)
    clear = Clearance(chain, RockCloud(crown, down, 0.05, 0.5), 0.125)
    assert (clear.gap(S) < 0).all()
    res = solver.redundant.solve(P, X, S, clearance=clear)
    ok = res.converged
    assert ok.mean() > 0.5
    tip, _ = chain.nozzle(res.q[ok])
    assert np.max(np.linalg.norm(tip - P[ok], axis=1)) < 1e-6
    assert (clear.gap(res.q[ok]) >= 0.1).all()


def test_warm_loads_the_compiled_kernels_a_plan_uses(cfg: Config, chain: Chain,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """What the daemon calls at start-up: the redundant solver's and the closed form's kernels,
    the run along a path, the clearance goal's iterations, the link samples and the rock screen
    are each called."""
    from daemon.kinematics import clearance_jit, redundant_jit

    called: list[str] = []
    for module, name in ((redundant_jit, "solve_batch"), (redundant_jit, "solve_chain"),
                         (redundant_jit, "iterate"), (redundant_jit, "link_samples"),
                         (clearance_jit, "near_points")):
        kernel = getattr(module, name)

        def spy(*args, _k=kernel, _n=name):  # type: ignore[no-untyped-def]
            called.append(_n)
            return _k(*args)

        monkeypatch.setattr(module, name, spy)
    s = IKSolver(chain, cfg.machine.ik)
    assert s.polish._jit is None and s.fixed._jit is None
    s.warm()
    assert s.polish._jit is not None and s.fixed._jit is not None
    assert set(called) == {"solve_batch", "solve_chain", "iterate", "link_samples", "near_points"}


def test_chained_solve_matches_one_solve_per_target_and_stops_at_the_first_miss(
        solver: IKSolver, chain: Chain) -> None:
    """The kernel's run along a path (each target from the last solution) equals the numpy
    solver called target by target from the last solution, and stops where a target cannot be
    reached. (Whole turns are not exercised: no joint of the reference chain spans more than
    2π, so a turn is never within the limits.)"""
    rng = np.random.default_rng(11)
    q0 = chain.mid + rng.uniform(-0.2, 0.2, chain.n) * chain.range
    path = q0 + np.linspace(0.0, 1.0, 40)[:, None] * rng.uniform(-0.15, 0.15, chain.n) * chain.range
    T = chain.fk(chain.clip(path))
    P, X = T[:, :3, 3].copy(), T[:, :3, 0].copy()
    P[25] = [60.0, 0.0, 0.0]  # far out of reach
    ik = solver.redundant
    qa, ma = ik.solve_chain(P, X, q0)
    ik.compiled = False
    try:
        qb, mb = ik.solve_chain(P, X, q0)
    finally:
        ik.compiled = True
    assert ma == mb == 25
    np.testing.assert_allclose(qa[:25], qb[:25], atol=1e-6)
    tip, axis = chain.nozzle(qa[:25])
    assert np.max(np.linalg.norm(tip - P[:25], axis=1)) < 1e-5
    assert np.min(np.sum(axis * X[:25], axis=1)) > np.cos(1e-4)
    steps = np.max(np.abs(np.diff(np.vstack([q0, qa[:25]]), axis=0)) / chain.range, axis=1)
    assert steps.max() < 0.2  # continuous: no branch jumps from point to point
    with pytest.raises(ValueError, match="finite"):
        ik.solve_chain(P, X, np.full(chain.n, np.nan))


def test_a_large_batch_split_over_threads_gives_the_same_joints(solver: IKSolver, chain: Chain,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """A batch big enough for several threads: every target's result is the one a single call
    gives (each target's iterations do not depend on the others)."""
    import daemon.kinematics.redundant_ik as ri

    P, X, S = _targets(chain, 1600, 5, 0.05)
    monkeypatch.setattr(ri, "_WORKERS", 1)
    one = solver.polish.solve(P, X, S)
    monkeypatch.setattr(ri, "_WORKERS", 3)
    assert len(ri._split(len(P))) == 3
    split = solver.polish.solve(P, X, S)
    np.testing.assert_array_equal(one.q, split.q)
    np.testing.assert_array_equal(one.iterations, split.iterations)
    np.testing.assert_array_equal(one.converged, split.converged)


def test_compiled_link_samples_are_the_frames_points(chain: Chain) -> None:
    """The clearance goal's link samples from the compiled walk of the chain equal those
    interpolated between Chain.frames' origins, for postures anywhere in the limits."""
    from daemon.kinematics.clearance import Clearance

    rng = np.random.default_rng(2)
    rock = rng.normal(size=(300, 3))
    clear = Clearance(chain, RockCloud(rock, rock, 0.05, 0.5), 0.125)
    q = rng.uniform(chain.lower, chain.upper, (40, chain.n))
    np.testing.assert_allclose(clear._samples(q), clear._points(q)[0], atol=1e-12)


def test_clearance_rounds_split_over_threads_give_the_same_joints(solver: IKSolver, chain: Chain,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """The clearance goal's rounds with the targets advanced on several threads: every target's
    joints, iterations and convergence are those of one thread (a target reads only its own
    planes and writes only its own row)."""
    import daemon.kinematics.redundant_ik as ri
    from daemon.kinematics.clearance import Clearance

    P, X, S, crown, down = _crown_case(chain)
    clear = Clearance(chain, RockCloud(crown, down, 0.05, 0.5), 0.125)
    monkeypatch.setattr(ri, "_WORKERS", 1)
    one = solver.redundant.solve(P, X, S, clearance=clear)
    monkeypatch.setattr(ri, "_WORKERS", 3)
    monkeypatch.setattr(ri, "_PARALLEL_CLEAR_TARGETS", 10)
    assert len(ri._split(len(P), ri._PARALLEL_CLEAR_TARGETS)) == 3
    split = solver.redundant.solve(P, X, S, clearance=clear)
    assert one.converged.mean() > 0.5
    np.testing.assert_array_equal(one.q, split.q)
    np.testing.assert_array_equal(one.iterations, split.iterations)
    np.testing.assert_array_equal(one.converged, split.converged)

"""The paper's fixed-joint closed-form IK: every branch, verified, and why there are 8, not 16;
the compiled single-pose path against the batched one; bad poses refused."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from daemon.config import Config
from daemon.kinematics.chain import Chain
from daemon.kinematics.fixed_ik import N_BRANCHES, FixedJointIK, FixedSolutions, PoseError, StructureError
from daemon.kinematics.geometry import matrix_from_axis_roll, rotation_angle, wrap_angle

from .test_chain import random_machine


def random_frozen_q(chain: Chain, rng: np.random.Generator, n: int, frozen: tuple[float, float]) -> np.ndarray:
    q = rng.uniform(chain.lower, chain.upper, size=(n, 8))
    q[:, 4], q[:, 5] = frozen
    return q


def _same(a: np.ndarray, b: np.ndarray, chain: Chain) -> np.ndarray:
    d = a - b
    d = np.where(chain.revolute, wrap_angle(d), d)
    return np.max(np.abs(d), axis=-1)


@pytest.mark.parametrize("frozen", [(0.0, 0.0), (0.3, 1.2), (-1.0, 0.4)])
def test_round_trip_1000_poses_all_branches(chain: Chain, frozen: tuple[float, float]) -> None:
    rng = np.random.default_rng(7)
    q = random_frozen_q(chain, rng, 1000, frozen)
    T = chain.fk(q)
    ik = FixedJointIK(chain, {"swing": frozen[0], "tele2": frozen[1]})
    sol = ik.solve(T)
    if frozen[0] == 0.0:
        # the paper's case: the arm is planar, every pose has all 8 branches
        assert sol.exists.all()
    assert (sol.ok == sol.exists).all(), "every branch that exists must reproduce the pose"
    q_ok = sol.q[sol.ok]
    Tf = chain.fk(q_ok)
    Tt = np.broadcast_to(T[:, None], (1000, N_BRANCHES, 4, 4))[sol.ok]
    assert np.max(np.linalg.norm(Tf[:, :3, 3] - Tt[:, :3, 3], axis=-1)) < 1e-9
    assert np.max(rotation_angle(Tf[:, :3, :3], Tt[:, :3, :3])) < 1e-9
    # the joint vector that made the pose is one of the branches
    d = np.where(sol.ok, _same(sol.q, q[:, None, :], chain), np.inf)
    assert np.max(np.min(d, axis=1)) < 1e-8


def test_round_trip_on_machines_of_other_dimensions(cfg: Config) -> None:
    rng = np.random.default_rng(8)
    for _ in range(4):
        ch = Chain.from_config(random_machine(cfg.machine, rng))
        q = random_frozen_q(ch, rng, 200, (0.2, 0.5))
        ik = FixedJointIK(ch, {"swing": 0.2, "tele2": 0.5})
        sol = ik.solve(ch.fk(q))
        assert (sol.ok == sol.exists).all()
        d = np.where(sol.ok, _same(sol.q, q[:, None, :], ch), np.inf)
        assert np.max(np.min(d, axis=1)) < 1e-7


def test_branches_are_distinct_so_there_are_eight(chain: Chain) -> None:
    rng = np.random.default_rng(9)
    q = random_frozen_q(chain, rng, 200, (0.0, 0.0))
    sol = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0}).solve(chain.fk(q))
    for i in range(200):
        d = _same(sol.q[i][:, None, :], sol.q[i][None, :, :], chain)
        assert np.all(d[~np.eye(N_BRANCHES, dtype=bool)] > 1e-6)


def test_numerical_search_finds_no_ninth_solution(chain: Chain) -> None:
    """Independent of the closed form: many least-squares starts on the full pose find only
    solutions that are among the 8 branches."""
    rng = np.random.default_rng(10)
    q0 = random_frozen_q(chain, rng, 1, (0.0, 0.0))[0]
    T = chain.fk(q0)
    sol = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0}).solve(T)
    free = [0, 1, 2, 3, 6, 7]

    def resid(x: np.ndarray) -> np.ndarray:
        q = np.zeros(8)
        q[free] = x
        Tq = chain.fk(q)
        return np.concatenate([Tq[:3, 3] - T[:3, 3], (Tq[:3, :3] - T[:3, :3]).ravel()])

    found = 0
    for _ in range(120):
        x0 = rng.uniform(-np.pi, np.pi, 6)
        x0[2] = rng.uniform(-25, 12)
        r = least_squares(resid, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
        if np.linalg.norm(r.fun) > 1e-9:
            continue
        q = np.zeros(8)
        q[free] = r.x
        assert np.min(_same(sol.q[0], q[None], chain)) < 1e-6, "a solution outside the 8 branches"
        found += 1
    assert found > 30


def test_wrist_flip_changes_the_tip_by_two_d11_so_it_is_not_a_solution(cfg: Config, chain: Chain) -> None:
    """The paper's 16 = 8 branches × the wrist flip (θ10 + π, −θ11); the flip keeps the spray
    axis but moves the tip by 2·d11 (0.30 m here), so only with d11 = 0 would it count."""
    rng = np.random.default_rng(11)
    q = random_frozen_q(chain, rng, 20, (0.0, 0.0))
    flip = q.copy()
    flip[:, 6] += np.pi
    flip[:, 7] = -flip[:, 7]  # with tilt's 90° offset: θ11' → π − θ11'
    p, x = chain.nozzle(q)
    pf, xf = chain.nozzle(flip)
    assert np.allclose(x, xf, atol=1e-12)
    assert np.allclose(np.linalg.norm(p - pf, axis=1), 2 * 0.15, atol=1e-12)
    links = [lk.model_copy(update={"d_m": 0.0}) if lk.name == "tilt" else lk for lk in cfg.machine.links]
    ch0 = Chain.from_config(cfg.machine.model_copy(update={"links": links}))
    p0, _ = ch0.nozzle(q)
    pf0, _ = ch0.nozzle(flip)
    assert np.allclose(p0, pf0, atol=1e-12)


def test_usually_exactly_one_branch_is_inside_the_limits(chain: Chain) -> None:
    rng = np.random.default_rng(12)
    q = random_frozen_q(chain, rng, 1000, (0.0, 0.0))
    sol = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0}).solve(chain.fk(q))
    counts = sol.in_limits.sum(axis=1)
    assert counts.min() >= 1
    assert np.mean(counts == 1) > 0.9


def test_unreachable_pose_has_no_branches(chain: Chain) -> None:
    T = np.eye(4)
    T[:3, 3] = (40.0, 0.0, 2.0)
    sol = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0}).solve(T)
    assert not sol.in_limits.any()


def test_wrong_structure_is_refused(cfg: Config) -> None:
    links = list(cfg.machine.links)
    links[1] = links[1].model_copy(update={"alpha_deg": 0.0})
    with pytest.raises(StructureError):
        FixedJointIK(Chain.from_config(cfg.machine.model_copy(update={"links": links})),
                     {"swing": 0.0, "tele2": 0.0})


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-0.95, 0.95), min_size=8, max_size=8),
       st.floats(-0.5, 0.5), st.floats(0.0, 2.0))
def test_property_round_trip_any_frozen_values(chain: Chain, frac: list[float], swing: float, tele2: float) -> None:
    q = chain.mid + 0.5 * np.array(frac) * chain.range
    q[4], q[5] = swing, tele2
    sol = FixedJointIK(chain, {"swing": swing, "tele2": tele2}).solve(chain.fk(q))
    assume(not sol.degenerate[0])  # singular poses have no finite branch set (tested below)
    assert (sol.ok == sol.exists).all()
    # 1e-6: where the pose is insensitive to a joint (found: lift at 0.875 of its half-range,
    # conditioning 0.04), a branch that meets the pose to 4e-15 differs from q by 1e-7 in tele1
    assert np.min(np.where(sol.ok[0], _same(sol.q[0], q[None], chain), np.inf)) < 1e-6


@pytest.mark.parametrize("frozen", [(0.0, 0.0), (0.4, 1.5)])
def test_single_pose_path_gives_the_same_branches_as_the_batch(chain: Chain, frozen: tuple[float, float]) -> None:
    rng = np.random.default_rng(13)
    q = random_frozen_q(chain, rng, 300, frozen)
    T = chain.fk(q)
    ik = FixedJointIK(chain, {"swing": frozen[0], "tele2": frozen[1]})
    batch = ik.solve(T)
    for i in range(len(q)):
        one, exists, _ = ik.solve_one(T[i])
        assert (exists == batch.exists[i]).all()
        assert np.nanmax(_same(one[exists], batch.q[i][exists], chain)) < 1e-9


def test_singular_pose_is_flagged_and_reported(chain: Chain, cfg: Config) -> None:
    """Roll 90° and tilt 0 put the tilt axis normal to the boom plane: lift + pitch can take any
    value, the closed form has no finite set of branches, and says so instead of guessing."""
    from daemon.kinematics.solve import IKSolver

    q = np.array([0.0, 0.48, 1.5, 0.0, 0.0, 0.0, np.pi / 2, 0.0])
    T = chain.fk(q)
    sol = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0}).solve(T)
    assert sol.degenerate[0] and not sol.ok.any()
    r = IKSolver(chain, cfg.machine.ik).solve_pose(T, mode="fixed")
    assert r.chosen is None and r.reason is not None and r.reason.startswith("singular")


def mixed_poses(chain: Chain, ik: FixedJointIK, rng: np.random.Generator, frozen: tuple[float, float],
                n: int) -> np.ndarray:
    """n poses, a fifth each: reachable (FK of random joints); arbitrary (random position in a
    60 m box and random orientation: mostly unreachable, some with only some branches); wrist on
    the slew axis (degenerate); roll 90° with tilt 0 (with the swing frozen at 0 the tilt axis is
    normal to the boom plane, degenerate); and reachable poses whose rotation part is perturbed by
    1e-9..1e-4 (not a rotation, so FK misses them by about that much: ok either way)."""
    k = n // 5
    reach = chain.fk(random_frozen_q(chain, rng, k, frozen))
    d = rng.normal(size=(k, 3))
    arbitrary = matrix_from_axis_roll(rng.uniform(-30, 30, (k, 3)), d / np.linalg.norm(d, axis=1, keepdims=True),
                                      rng.uniform(-np.pi, np.pi, k))
    on_axis = chain.fk(random_frozen_q(chain, rng, k, frozen))
    z10 = on_axis[:, :3, :3] @ ik.z10_in_11
    wrist = np.zeros((k, 3))
    wrist[:, 2] = rng.uniform(-5, 10, k)
    on_axis[:, :3, 3] = wrist + ik.a11 * on_axis[:, :3, 0] + ik.d11 * z10
    q = random_frozen_q(chain, rng, k, frozen)
    q[:, ik.idx["roll"]], q[:, ik.idx["tilt"]] = np.pi / 2 - ik.off10, -ik.off11
    perturbed = chain.fk(random_frozen_q(chain, rng, n - 4 * k, frozen))
    scale = 10.0 ** rng.uniform(-9, -4, (n - 4 * k, 1, 1))
    perturbed[:, :3, :3] += scale * rng.normal(size=(n - 4 * k, 3, 3))
    return np.concatenate([reach, arbitrary, on_axis, chain.fk(q), perturbed])


def assert_single_matches_batch(ik: FixedJointIK, one: FixedSolutions, batch: FixedSolutions, i: int) -> None:
    """The single-pose result for pose i agrees with row i of the batched one: the same
    degenerate flag; if not degenerate, the same branches (NaN rows where none), exists, ok and
    in_limits masks and FK errors (inf where no branch). A degenerate slew or ψ root gives no
    branches in the single-pose path, while the batch keeps what its formulas give there (FK then
    rejects or accepts them), so for degenerate poses the single path's branches are a subset.
    q agrees to 1e-6, not 1e-9: near a double root of step 2 (roll 90°, tilt 0 with the swing
    frozen off 0 puts the acos argument at ±1) a 1-ulp difference between numpy's and the C
    library's functions moves the roots by ~√ε ≈ 1e-8; both still reproduce the pose."""
    chain = ik.chain
    assert one.degenerate.shape == (1,) and one.degenerate[0] == batch.degenerate[i]
    ex = one.exists[0]
    assert np.isnan(one.q[0][~ex]).all()
    assert not one.ok[0][~ex].any() and np.isinf(one.pos_err[0][~ex]).all() and np.isinf(one.ang_err[0][~ex]).all()
    if ex.any():
        assert batch.exists[i][ex].all()
        assert np.max(_same(one.q[0][ex], batch.q[i][ex], chain)) < 1e-6
        assert np.allclose(one.pos_err[0][ex], batch.pos_err[i][ex], rtol=1e-6, atol=1e-12)
        assert np.allclose(one.ang_err[0][ex], batch.ang_err[i][ex], rtol=1e-6, atol=1e-12)
        assert (one.ok[0][ex] == batch.ok[i][ex]).all()
        assert (one.in_limits[0][ex] == batch.in_limits[i][ex]).all()
    if not one.degenerate[0]:
        for field in ("exists", "ok", "in_limits"):
            assert (getattr(one, field)[0] == getattr(batch, field)[i]).all(), field


@pytest.mark.parametrize("frozen", [(0.0, 0.0), (0.4, 1.5), (-1.0, 0.4)])
def test_compiled_single_pose_matches_the_batch_on_1200_mixed_poses(chain: Chain, frozen: tuple[float, float]) -> None:
    rng = np.random.default_rng(14)
    ik = FixedJointIK(chain, {"swing": frozen[0], "tele2": frozen[1]})
    T = mixed_poses(chain, ik, rng, frozen, 1200)
    for verify in (True, False):
        batch = ik.solve(T, verify=verify)
        for i in range(len(T)):
            assert_single_matches_batch(ik, ik.solve(T[i], verify=verify), batch, i)
    # the mix has every case: all branches, some, none; degenerate and not; branches FK rejects
    batch = ik.solve(T)
    counts = batch.exists.sum(axis=1)
    assert (counts == 8).any() and (counts == 0).any() and batch.degenerate.sum() >= 240
    assert (batch.exists & ~batch.ok).sum() > 100 and (batch.ok & ~batch.in_limits).any()
    if frozen[0] != 0.0:
        assert ((counts > 0) & (counts < 8)).any()
    one, exists, degenerate = ik.solve_one(T[0])
    assert one.shape == (N_BRANCHES, chain.n) and exists.shape == (N_BRANCHES,) and isinstance(degenerate, bool)


def test_compiled_single_pose_matches_the_batch_on_other_machines(cfg: Config) -> None:
    """The compiled FK check walks the link table itself: other dimensions must agree too."""
    rng = np.random.default_rng(15)
    for _ in range(3):
        ch = Chain.from_config(random_machine(cfg.machine, rng))
        ik = FixedJointIK(ch, {"swing": 0.2, "tele2": 0.5})
        T = mixed_poses(ch, ik, rng, (0.2, 0.5), 200)
        batch = ik.solve(T)
        assert batch.ok.any()
        for i in range(len(T)):
            assert_single_matches_batch(ik, ik.solve(T[i]), batch, i)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=8, max_size=8), st.floats(-0.5, 0.5), st.floats(0.0, 2.0),
       st.floats(-40.0, 40.0), st.booleans())
def test_property_compiled_single_pose_matches_the_batch(chain: Chain, frac: list[float], swing: float,
                                                        tele2: float, shift: float, verify: bool) -> None:
    """Any posture with any frozen values, moved sideways by ``shift`` (often out of reach)."""
    q = chain.mid + 0.5 * np.array(frac) * chain.range
    q[4], q[5] = swing, tele2
    T = chain.fk(q)
    T[1, 3] += shift
    ik = FixedJointIK(chain, {"swing": swing, "tele2": tele2})
    numpy_batch = ik._solve(np.stack([T, T]), verify)  # the vectorised path (large batches)
    assert_single_matches_batch(ik, ik.solve(T, verify=verify), numpy_batch, 0)
    # a few poses (up to COMPILED_MAX) go through the compiled kernel too: row by row the same
    few = ik.solve(np.stack([T, T]), verify=verify)
    for i in range(2):
        row = FixedSolutions(*(getattr(few, f)[i:i + 1] for f in FixedSolutions.__dataclass_fields__))
        assert_single_matches_batch(ik, row, numpy_batch, i)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_pose_is_refused_clearly(chain: Chain, bad: float) -> None:
    ik = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0})
    T = chain.fk(np.zeros((3, 8)))
    T[1, 0, 3] = bad
    with pytest.raises(PoseError, match="non-finite"):
        ik.solve_one(T[1])
    with pytest.raises(PoseError, match="non-finite"):
        ik.solve(T[1])
    with pytest.raises(PoseError, match="first is pose 1"):
        ik.solve(T)


@pytest.mark.parametrize("shape", [(3, 4), (4, 3), (16,), (2, 3, 3)])
def test_pose_of_wrong_shape_is_refused_clearly(chain: Chain, shape: tuple[int, ...]) -> None:
    ik = FixedJointIK(chain, {"swing": 0.0, "tele2": 0.0})
    with pytest.raises(PoseError, match="got shape"):
        ik.solve(np.zeros(shape))
    if len(shape) == 2:
        with pytest.raises(PoseError, match="got shape"):
            ik.solve_one(np.zeros(shape))


def test_importing_and_batch_solving_do_not_load_numba() -> None:
    """numba costs ~0.5 s to import: only the first solve of a single pose or a few poses (up to
    COMPILED_MAX) may load it, so start-up (the CLI) and large-batch users do not pay for it."""
    code = ("import sys, numpy as np\n"
            "from daemon.config import load_config\n"
            "from daemon.kinematics.chain import Chain\n"
            "from daemon.kinematics.fixed_ik import FixedJointIK\n"
            "ch = Chain.from_config(load_config().machine)\n"
            "ik = FixedJointIK(ch, {'swing': 0.0, 'tele2': 0.0})\n"
            "ik.solve(ch.fk(np.zeros((100, 8))))\n"
            "assert 'numba' not in sys.modules, 'numba imported before a small solve'\n"
            "ik.solve(ch.fk(np.zeros(8)))\n"
            "assert 'numba' in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr

"""The IK solver's memo of closed-form seeds: it changes no answer and stays bounded."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.kinematics import solve
from daemon.kinematics.chain import Chain
from daemon.kinematics.solve import IKSolver


def _arch_with_a_hole() -> tuple[np.ndarray, np.ndarray]:
    """An arch of targets with one the boom cannot reach although it is within its reach sphere
    (the telescopes would have to be shorter than they go): the path solver tries it from fresh
    seeds, in the coarse pass and again in the repair, which is what the memo is for."""
    a = np.radians(np.linspace(-10, 190, 40))
    P = np.stack([np.full_like(a, 9.0), 4.5 * np.cos(a), 2.0 + 4.5 * np.sin(a)], 1)
    D = np.stack([np.zeros_like(a), np.cos(a), np.sin(a)], 1)
    P[12], D[12] = [5.0, 0.0, 2.65], [0.0, 0.0, 1.0]
    return P, D


def test_a_path_solved_with_the_memo_warm_is_the_path_solved_afresh(cfg: Config, chain: Chain) -> None:
    """The same joints and reasons from a fresh solver and from one that has seen the targets
    (the memo holds seeds that depend on the target alone)."""
    P, D = _arch_with_a_hole()
    warm = IKSolver(chain, cfg.machine.ik)
    first = warm.solve_path(P, D)
    again = warm.solve_path(P, D)
    fresh = IKSolver(chain, cfg.machine.ik).solve_path(P, D)
    assert not first.reachable[12] and first.reason[12] is not None and "joint limit" in first.reason[12]
    assert first.reachable[np.arange(40) != 12].all()
    for r in (again, fresh):
        np.testing.assert_array_equal(r.q, first.q)
        assert r.reason == first.reason
    lone = warm.solve_axis(P[12], D[12])
    assert lone.chosen is None and lone.reason == IKSolver(chain, cfg.machine.ik).solve_axis(P[12], D[12]).reason


def test_the_memo_keeps_only_the_last_targets(cfg: Config, chain: Chain, monkeypatch: pytest.MonkeyPatch) -> None:
    """A long run of lone targets does not grow the memo past its size; the latest stay."""
    monkeypatch.setattr(solve, "_SEED_MEMO", 3)
    s = IKSolver(chain, cfg.machine.ik)
    targets = [np.array([9.0, 0.5 * k, 5.0]) for k in range(6)]
    for p in targets:
        assert s.solve_axis(p, [0.0, 0.0, 1.0]).chosen is not None
    assert len(s._branches) == 3
    last = np.atleast_2d(targets[-1]).tobytes() + np.atleast_2d([0.0, 0.0, 1.0]).tobytes()
    assert last in s._branches

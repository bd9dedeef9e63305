"""daemon/kinematics/geometry.py least_per_group: the smallest value's index in each group."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st


@given(st.lists(st.tuples(st.integers(0, 6), st.integers(-5, 5)), min_size=1, max_size=60))
def test_each_group_present_gets_the_first_index_of_its_smallest_value(rows: list[tuple[int, int]]) -> None:
    from daemon.kinematics.geometry import least_per_group

    g = np.array([r[0] for r in rows])
    v = np.array([r[1] for r in rows], dtype=float)
    got = least_per_group(g, v)
    groups = np.unique(g)
    assert len(got) == len(groups)
    for k, i in zip(groups, got, strict=True):
        members = np.flatnonzero(g == k)
        assert i == members[np.argmin(v[members])]

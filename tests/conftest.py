"""Shared fixtures: the repository's config and the reference boom built from it; the hypothesis
profile "ci" (HYPOTHESIS_PROFILE=ci, set by .ci/run) runs the same examples on every run, so that a
CI result can be reproduced."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

from daemon.config import REPO_CONFIG, Config, load_config
from daemon.kinematics.chain import Chain

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(scope="session")
def cfg() -> Config:
    return load_config(REPO_CONFIG)


@pytest.fixture(scope="session")
def chain(cfg: Config) -> Chain:
    return Chain.from_config(cfg.machine)

"""Shared fixtures: the registered ids and a headless matplotlib."""

from __future__ import annotations

import matplotlib
import pytest

matplotlib.use("Agg")

import carfollow  # noqa: E402  (registers the ids)

#: Every registered id that works without arguments (Trajectory-v0 needs a file: see
#: test_trajectories.py).
ENV_IDS = [i for i in carfollow.ENV_IDS if i != "carfollow/Trajectory-v0"]


@pytest.fixture(params=ENV_IDS)
def env_id(request: pytest.FixtureRequest) -> str:
    return str(request.param)

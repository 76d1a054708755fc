"""Shared fixtures: the registered ids and a headless matplotlib."""

from __future__ import annotations

import matplotlib
import pytest

matplotlib.use("Agg")

import carfollow  # noqa: E402  (registers the ids)

ENV_IDS = list(carfollow.ENV_IDS)


@pytest.fixture(params=ENV_IDS)
def env_id(request: pytest.FixtureRequest) -> str:
    return str(request.param)

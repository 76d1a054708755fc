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


#: The longest tests (each a part of the docs' commands, tens of minutes): started first, one per
#: worker (pyproject's --no-loadscope-reorder keeps this order), so that no worker starts one late
#: while the others run out of work.
LONGEST = "test_every_documented_command_runs_as_documented"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: getattr(item, "originalname", None) != LONGEST)

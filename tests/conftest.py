"""Shared fixtures: the registered ids, a headless matplotlib, and one torch thread per worker."""

from __future__ import annotations

import os

import matplotlib
import pytest

matplotlib.use("Agg")

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One worker per core (pyproject's addopts): torch's default of a thread per core in each
    # worker, and in the commands a worker runs, puts two threads on every core, and small
    # networks' kernels then wait on each other's threads. Set before anything imports torch.
    os.environ.setdefault("OMP_NUM_THREADS", "1")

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

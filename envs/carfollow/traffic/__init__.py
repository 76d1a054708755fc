"""Traffic as a leader source: SUMO's and highway-env's car-following and lane-change models on a
straight multi-lane highway, recorded as trajectory sets (leader-follower pairs, the simulator's
own follower kept as the recorded driver). ``data/`` holds the sets ``carfollow/Traffic-v0``
replays, with the commands and seeds that made them (``data/PROVENANCE.md``).

    carfollow traffic --source sumo|highway-env --out FILE [--seed N] [--duration S]

SUMO comes with the ``sumo`` extra (``pip install "carfollow[sumo]"``), highway-env with the
``bench`` extra; each is imported only when its generator runs.
"""

from __future__ import annotations

__all__ = ["SOURCES"]

#: Generator name -> module.
SOURCES = {"sumo": "carfollow.traffic.sumo", "highway-env": "carfollow.traffic.highway_env"}

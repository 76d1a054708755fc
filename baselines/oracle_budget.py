"""How the oracle's score grows with its budget: the privileged sampling planner
(``carfollow.OraclePolicy``) with several budgets on the suite's held-out episodes, against the
reference it plans residuals on.

    python baselines/oracle_budget.py --episodes 5 --conditions nominal actuator_lag

One row per budget (samples, iterations, horizon x hold, tail), one column per condition: the
mean score over the episodes (percent of the best possible return), and the control steps
rolled out per control step of the env and the wall time of the whole row. The first row is the
reference alone (the planner's zero sequence), the second the default budget. Writes the table
to stdout and, with ``--out``, as markdown.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from carfollow import OraclePolicy
from carfollow.benchmark import conditions_named, episodes
from carfollow.conditions import ALL_CONDITIONS
from carfollow.env import merge_sections
from carfollow.evaluation import rollouts
from carfollow.metrics import score
from carfollow.policies import ORACLE_ENV_KWARGS

#: The budgets compared, over the defaults (``{}`` is the default budget).
BUDGETS: list[dict[str, Any]] = [
    {"samples": 4, "iterations": 1},
    {},
    {"samples": 32},
    {"samples": 16, "iterations": 4},
    {"horizon": 20, "hold": 5},
    {"tail": 0},
    {"tail": 600},
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=5, help="held-out Random-v0 episodes (and both maneuvers)")
    ap.add_argument("--conditions", nargs="+", default=["nominal"], metavar="NAME", help="conditions (default nominal)")
    ap.add_argument("--out", type=Path, help="also write the table as markdown here")
    args = ap.parse_args()
    names = conditions_named(args.conditions)
    scenarios, seeds, base = episodes(args.episodes)
    defaults = OraclePolicy(_probe(), None).params
    header = ["budget", "rolled out / step", *names, "seconds"]
    rows = [header, ["---"] + ["---:"] * (len(header) - 1)]
    for budget in [None, *BUDGETS]:
        t0 = time.perf_counter()
        cells = []
        for c in names:
            world = merge_sections(base, dict(ALL_CONDITIONS[c].sections))
            if budget is None:
                # The reference alone (the planner's zero sequence drives as it does).
                metrics = rollouts("smc", scenarios, seeds, world)
            else:
                make = lambda env, b=budget: OraclePolicy(env, b)  # noqa: E731
                metrics = rollouts("oracle", scenarios, seeds, merge_sections(world, ORACLE_ENV_KWARGS), policy=make)
            cells.append(f"{np.mean([score(m) for m in metrics]):.1f}")
        rows.append([_label(budget), f"{_rolled_out({**defaults, **(budget or {})}) if budget is not None else 0:.0f}",
                     *cells, f"{time.perf_counter() - t0:.0f}"])  # fmt: skip
        print(" | ".join(rows[-1]), flush=True)
    table = "\n".join("| " + " | ".join(r) + " |" for r in rows)
    print(f"\ndefault budget: {defaults}\n\n{table}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(table + "\n")


def _label(budget: dict[str, Any] | None) -> str:
    if budget is None:
        return "reference (smc)"
    return ", ".join(f"{k}={v}" for k, v in budget.items()) or "default"


def _rolled_out(p: dict[str, Any]) -> float:
    """Control steps rolled out per control step of the env, at most."""
    return float(p["samples"] * (p["horizon"] * p["hold"] + p["tail"]) * p["iterations"] / p["hold"])


def _probe() -> Any:
    from carfollow import CarFollowVectorEnv

    return CarFollowVectorEnv(1, **ORACLE_ENV_KWARGS)


if __name__ == "__main__":
    main()

"""Chooses each training run's policy for the comparison with the reference, on validation
conditions and episodes that the benchmark never plays.

    python baselines/select_checkpoint.py runs/residual_dr/seed* [--last 4] [--episodes 16]
        [--conditions NAME ...] [--ray ADDRESS]
    python baselines/select_checkpoint.py runs/residual_dr/seed* --across OUT [--episodes 48]
        [--protocols [NAME ...]]

A run of ``baselines/train.py`` ends with its final model; with ``--checkpoint-every`` it also
keeps checkpoints (``checkpoints/rl_model_N_steps.zip``). The candidates are the final model and
the ``--last`` latest checkpoints. Each plays the validation conditions
(``carfollow.conditions.VALIDATION``: the nominal world and one-factor departures like the suite's,
at other magnitudes) on ``--episodes`` Random-v0 episodes from
``carfollow.evaluation.VALIDATION_SEED0`` (the benchmark's are from 10000, the training's periodic
evaluation's from 20000), and so does the reference (``smc``). The chosen candidate is the one
with, in this order: the fewest failed episodes beyond the reference's (summed over the
conditions where it fails more), the largest worst margin of its mean score over the
reference's (the minimum over the conditions), the most training.

Writes ``RUN/selected/model.zip`` and its ``model.json`` (the run's, with the candidate's
timesteps and the selection's table), a policy spec like any other
(``carfollow benchmark --policies 'selected=runs/residual_dr/seed*/selected/model.zip'``); a
sidecar beside each candidate checkpoint, so that it loads as one too; and the table of every
candidate, printed.

``--across OUT`` chooses one policy of a kind's runs instead (the one to ship, or to report as the
kind's pick without looking at the benchmark): the candidates are the runs' ``selected/model.zip``
(choose each run's first), they play the validation conditions on ``--episodes`` episodes (more
than the runs' choice played, so that the pick does not ride on the episodes that chose each
run's candidate: the first of them are the same), and the same order of keys chooses. Writes
``OUT/model.zip`` and its ``model.json`` (the chosen run's, with the table of the runs).

``--protocols`` (either mode) also plays the field's test protocols, Euro NCAP's car-to-car rear
tests and the ACC cut-in and cut-out (all of them, or the protocols named), at the parameters
between the report's (``carfollow.protocol.VALIDATION_PROTOCOLS``: CCRs at 12.5 to 77.5 km/h, the
cut-out to a stopped car at 35 to 115 km/h, ...; ``carfollow protocol`` plays the others), and
the reference does too: each test in which a candidate's car touches the one it follows and the
reference's does not counts as one more failed episode beyond the reference's. The table counts
each one's tests touched, and the record lists them.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from carfollow import cluster, protocol
from carfollow.conditions import VALIDATION
from carfollow.errors import ConfigError
from carfollow.evaluation import VALIDATION_SEED0
from carfollow.metrics import summarize
from carfollow.protocol import VALIDATION_PROTOCOLS, describe

#: Which of a candidate's numbers the choice reads, per condition.
Summary = Mapping[str, Mapping[str, Any]]

_STEPS = re.compile(r"_(\d+)_steps\.zip$")


def run_meta(run: Path) -> dict[str, Any]:
    """The run's ``model.json``."""
    path = run / "model.json"
    if not path.exists():
        raise ConfigError(f"{run} holds no model.json: not a run of baselines/train.py")
    meta: dict[str, Any] = json.loads(path.read_text())
    return meta


def candidates(run: Path, meta: Mapping[str, Any], last: int) -> list[tuple[int, Path]]:
    """``(timesteps, path)`` of the run's final model and its ``last`` latest checkpoints,
    oldest first. Each checkpoint gets a sidecar (the run's ``meta`` with its own timesteps), so
    that it loads as a policy spec in the env it was trained for."""
    found = sorted(
        (int(m.group(1)), p) for p in (run / "checkpoints").glob("*.zip") if (m := _STEPS.search(p.name)) is not None
    )
    chosen = found[-last:] if last > 0 else []
    for steps, path in chosen:
        sidecar = {**meta, "timesteps": steps, "checkpoint": f"the run's checkpoint at {steps} steps"}
        path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2, default=str))
    return [*chosen, (int(meta["timesteps"]), run / "model.zip")]


def failed(summary: Mapping[str, Any]) -> int:
    """Failed episodes: collisions and every other termination."""
    return int(summary["collisions"]) + int(summary["failures"])


def key(
    candidate: Summary, reference: Summary, touched: Sequence[str] = (), reference_touched: Sequence[str] = ()
) -> tuple[int, float]:
    """What the choice minimizes: failed episodes beyond the reference's, summed over the
    conditions, with the protocol tests ``touched`` that the reference did not touch, then minus
    the worst margin of mean score over the reference's."""
    excess = sum(max(0, failed(candidate[c]) - failed(reference[c])) for c in reference)
    excess += len(set(touched) - set(reference_touched))
    margin = min(candidate[c]["score"] - reference[c]["score"] for c in reference)
    return excess, -margin


def choose(
    summaries: Sequence[Summary],
    reference: Summary,
    touched: Sequence[Sequence[str]] | None = None,
    reference_touched: Sequence[str] = (),
) -> int:
    """The index of the chosen candidate (they are ordered by training, the last the most
    trained, which wins ties); ``touched``: each candidate's protocol tests touched, if played."""
    hits = touched if touched is not None else [()] * len(summaries)
    return min(range(len(summaries)), key=lambda i: (*key(summaries[i], reference, hits[i], reference_touched), -i))


def play(specs: Sequence[str], conditions: Sequence[str], episodes: int, address: str | None) -> list[dict[str, Any]]:
    """Each spec's summary per condition on the validation episodes."""
    seeds = [VALIDATION_SEED0 + i for i in range(episodes)]
    jobs = [(s, ["random"] * episodes, seeds, dict(VALIDATION[c].sections)) for s in specs for c in conditions]
    played = iter(cluster.play(jobs, address))
    return [{c: summarize(next(played)) for c in conditions} for _ in specs]


def touches(specs: Sequence[str], protocols: Sequence[str]) -> list[list[str]]:
    """Each spec's validation protocol tests (``VALIDATION_PROTOCOLS``) in which its car touched
    the one it follows (``"ccrs: speed 72.5"``)."""
    data = protocol.run(
        {str(i): [s] for i, s in enumerate(specs)},
        protocols,
        seeds=(VALIDATION_SEED0,),
        progress=False,
        validation=True,
    )
    return [
        [
            f"{p}: {describe(test)}"
            for p in protocols
            for test, hit in zip(data["protocols"][p]["tests"], protocol.touched(data, p, str(i)), strict=True)
            if hit
        ]
        for i in range(len(specs))
    ]


def table(
    labels: Sequence[str],
    summaries: Sequence[Summary],
    reference: Summary,
    chosen: int,
    touched: Sequence[Sequence[str]] | None = None,
    reference_touched: Sequence[str] = (),
) -> str:
    conditions = list(reference)
    column = touched is not None
    head = "| candidate | " + " | ".join(conditions) + (" | protocol tests touched" if column else "")
    lines = [head + " | excess failures | worst margin |", "|---|" + "---:|" * (len(conditions) + 2 + column)]

    def cells(s: Summary, hit: Sequence[str]) -> list[str]:
        return [f"{s[c]['score']:.1f} ({failed(s[c])})" for c in conditions] + ([str(len(hit))] if column else [])

    lines.append("| smc (reference) | " + " | ".join(cells(reference, reference_touched)) + " | | |")
    hits = touched if touched is not None else [()] * len(summaries)
    for i, (label, s) in enumerate(zip(labels, summaries, strict=True)):
        excess, margin = key(s, reference, hits[i], reference_touched)
        name = f"**{label}** (chosen)" if i == chosen else label
        lines.append(f"| {name} | " + " | ".join(cells(s, hits[i])) + f" | {excess} | {-margin:+.1f} |")
    return "\n".join(lines)


class Reference:
    """The reference (``smc``) on the validation: its summary per condition and, where protocols
    are played, its tests touched."""

    def __init__(self, conditions: Sequence[str], episodes: int, protocols: Sequence[str] | None, address: str | None):
        (self.summary,) = play(["smc"], conditions, episodes, address)
        self.protocols = protocols
        self.touched = touches(["smc"], protocols)[0] if protocols is not None else []


def decide(
    title: str, labels: Sequence[str], specs: Sequence[str], ref: Reference, entries: str, episodes: int,
    conditions: Sequence[str], address: str | None,
) -> tuple[int, dict[str, Any]]:  # fmt: skip
    """Plays the candidates ``specs`` (and the protocols the reference played), prints their table
    under ``title`` and returns the chosen one's index and the choice's record (the candidates'
    summaries under ``entries``)."""
    summaries = play(specs, conditions, episodes, address)
    touched = touches(specs, ref.protocols) if ref.protocols is not None else None
    chosen = choose(summaries, ref.summary, touched, ref.touched)
    md = table(labels, summaries, ref.summary, chosen, touched, ref.touched)
    print(f"## {title}\n\nscore (failed episodes of {episodes}) per validation condition:\n\n{md}\n")
    record: dict[str, Any] = {
        "episodes": [VALIDATION_SEED0, VALIDATION_SEED0 + episodes - 1],
        "conditions": list(conditions),
        entries: {label: dict(s) for label, s in zip(labels, summaries, strict=True)},
        "reference": dict(ref.summary),
        "chosen": labels[chosen],
        "table": md,
    }
    if touched is not None:
        record["protocols"] = {
            "played": list(ref.protocols or ()),
            "touched": dict(zip(labels, touched, strict=True)),
            "reference": ref.touched,
        }
    return chosen, record


def select(runs: Sequence[Path], last: int, episodes: int, conditions: Sequence[str], address: str | None,
           protocols: Sequence[str] | None = None) -> None:  # fmt: skip
    reference = Reference(conditions, episodes, protocols, address)
    for run in runs:
        meta = run_meta(run)
        cands = candidates(run, meta, last)
        labels = [f"{steps:,} steps" + (" (final)" if p.name == "model.zip" else "") for steps, p in cands]
        specs = [str(p) for _, p in cands]
        chosen, record = decide(str(run), labels, specs, reference, "candidates", episodes, conditions, address)
        steps, path = cands[chosen]
        out = run / "selected"
        out.mkdir(exist_ok=True)
        shutil.copyfile(path, out / "model.zip")
        meta |= {
            "timesteps": steps,
            "checkpoint": f"chosen on the validation conditions ({path.relative_to(run)})",
            "selection": record,
        }
        (out / "model.json").write_text(json.dumps(meta, indent=2, default=str))


def select_across(
    runs: Sequence[Path], out: Path, episodes: int, conditions: Sequence[str], address: str | None,
    protocols: Sequence[str] | None = None,
) -> None:  # fmt: skip
    picks = [run / "selected" / "model.zip" for run in runs]
    if missing := [str(run) for run, path in zip(runs, picks, strict=True) if not path.exists()]:
        raise ConfigError(f"{', '.join(missing)} holds no selected/model.zip: choose each run's candidate first")
    reference = Reference(conditions, episodes, protocols, address)
    labels = [str(run) for run in runs]
    title = f"one of {len(runs)} runs"
    chosen, record = decide(title, labels, [str(p) for p in picks], reference, "runs", episodes, conditions, address)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(picks[chosen], out / "model.zip")
    meta = run_meta(runs[chosen] / "selected") | {"across": record}
    (out / "model.json").write_text(json.dumps(meta, indent=2, default=str))


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="run directories of baselines/train.py")
    p.add_argument("--last", type=int, default=4, help="latest checkpoints to compare with the final model (default 4)")
    p.add_argument("--episodes", type=int, default=16, help="validation episodes per condition (default 16)")
    p.add_argument("--conditions", nargs="+", choices=list(VALIDATION), default=list(VALIDATION),
                   metavar="NAME", help=f"a subset of the validation conditions: {', '.join(VALIDATION)}")  # fmt: skip
    p.add_argument("--across", type=Path, metavar="OUT",
                   help="choose one of the runs' selected models instead, and write it to OUT")  # fmt: skip
    p.add_argument("--protocols", nargs="*", choices=list(VALIDATION_PROTOCOLS), metavar="NAME",
                   help="also play the test protocols between the report's, a touch where the reference does not "
                   f"counting as a failure (all of them, or: {', '.join(VALIDATION_PROTOCOLS)})")  # fmt: skip
    p.add_argument("--ray", metavar="ADDRESS", help="play as Ray tasks on a cluster (local, auto, ray://HOST:PORT)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes = {args.episodes}; allowed: an integer >= 1")
    if args.last < 0:
        p.error(f"--last = {args.last}; allowed: an integer >= 0")
    protocols = list(VALIDATION_PROTOCOLS) if args.protocols == [] else args.protocols
    try:
        if args.across is not None:
            select_across(args.runs, args.across, args.episodes, args.conditions, args.ray, protocols)
        else:
            select(args.runs, args.last, args.episodes, args.conditions, args.ray, protocols)
    except ConfigError as e:
        p.error(str(e))


if __name__ == "__main__":
    main()

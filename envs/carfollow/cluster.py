"""Episodes played as Ray tasks, on this machine or a cluster (the ``ray`` extra): what
``baselines/evaluate.py --ray`` and ``carfollow benchmark --ray`` run on.

A job is one call of :func:`carfollow.evaluation.rollouts` (a policy, its episodes and their
configuration). Each job is one task that plays its episodes in one native vector env, as the
local run does, so the numbers are exactly the local ones: nothing about an episode depends on
where it ran (its seed fixes it) or on how the envs were batched (each env of the batch is the
single env), and the policy's batch of observations is the local one too. Jobs run in parallel,
one CPU each. A saved model travels with its job (its files through Ray's object store), so
the workers need the package installed, not the driver's file system.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from carfollow.evaluation import rollouts
from carfollow.policies import SAFETY_SUFFIX, behind_filter, is_model, load_model, resolve

__all__ = ["Job", "connect", "play"]

#: ``(spec, scenarios, seeds, sections)``: the arguments of ``rollouts`` for one job.
Job = tuple[str, Sequence[str], Sequence[int], Mapping[str, Any]]


def connect(address: str) -> None:
    """Joins the Ray cluster at ``address`` (``auto``, ``ray://HOST:PORT``; ``local`` starts an
    instance on this machine), unless this process has a Ray session already."""
    import ray

    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False if address == "local" else None, log_to_driver=False)


def _model(spec: str) -> str:
    """The saved model a spec plays (``pretrained:NAME`` resolved, ``+safety`` taken off)."""
    return resolve(spec).removesuffix(SAFETY_SUFFIX)


def _files(spec: str) -> dict[str, bytes]:
    """A saved model's files (the model, a directory's tree, the ``model.json`` sidecar), by
    their paths relative to the model's parent directory."""
    path = Path(_model(spec).rstrip("/"))
    paths = [path, *sorted(path.rglob("*"))] if path.is_dir() else [path]
    sidecar = path.with_suffix(".json")
    if sidecar.exists():
        paths.append(sidecar)
    return {str(p.relative_to(path.parent)): p.read_bytes() for p in paths if p.is_file()}


def _play(spec: str, files: dict[str, bytes] | None, *args: Any) -> list[dict[str, Any]]:
    """One job in a worker: the model written out from ``files`` first."""
    if not files:
        return rollouts(spec, *args)
    with tempfile.TemporaryDirectory() as tmp:
        for rel, data in files.items():
            (Path(tmp) / rel).parent.mkdir(parents=True, exist_ok=True)
            (Path(tmp) / rel).write_bytes(data)
        suffix = SAFETY_SUFFIX if spec.endswith(SAFETY_SUFFIX) else ""
        return rollouts(str(Path(tmp) / Path(_model(spec).rstrip("/")).name) + suffix, *args)


def play(
    jobs: Sequence[Job], address: str | None = None, done: Callable[[int], None] | None = None
) -> list[list[dict[str, Any]]]:
    """Each job's episode metrics, in the order of ``jobs``: here, one job after another
    (``address`` None; a saved model loaded once), or as Ray tasks on the cluster at
    ``address``. ``done(i)`` is called as job ``i`` finishes."""
    if address is None:
        models: dict[str, Any] = {}
        out = []
        for i, (spec, scenarios, seeds, sections) in enumerate(jobs):
            policy = None
            if is_model(spec):
                key = _model(spec)
                if key not in models:
                    models[key] = load_model(key)
                model = models[key]
                # Behind the filter, which reads the vector env it acts on.
                policy = (lambda env, m=model: behind_filter(m, env)) if spec.endswith(SAFETY_SUFFIX) else model
            out.append(rollouts(spec, scenarios, seeds, sections, policy=policy))
            if done:
                done(i)
        return out

    import ray

    connect(address)
    task = ray.remote(num_cpus=1)(_play)
    files = {spec: ray.put(_files(spec)) for spec, *_ in jobs if is_model(spec)}
    refs = [task.remote(spec, files.get(spec), *args) for spec, *args in jobs]
    index = {ref: i for i, ref in enumerate(refs)}
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        if done:
            done(index[ready[0]])
    return list(ray.get(refs))

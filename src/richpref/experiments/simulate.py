"""Running a preset end to end: artifact, tasks, execution, stored results."""

from __future__ import annotations

import dataclasses
import platform
from pathlib import Path

import numpy as np
import pandas as pd

from richpref import __version__
from richpref.domains.domain import Domain
from richpref.driving import artifact
from richpref.driving.pool import DomainConfig
from richpref.experiments.executors import Progress, RunSummary, run_tasks
from richpref.experiments.presets import domain_config, get_preset
from richpref.experiments.runner import check_truths, domain_hash, load_artifact, make_tasks
from richpref.experiments.storage import ResultStore


def load_domain(
    scale: str,
    artifacts: str | Path,
    progress=None,
    config: DomainConfig | None = None,
    reading: str = "ours",
) -> tuple[Domain, Path]:
    """Loads (building if needed) the driving artifact of a scale and reading, or of ``config``."""
    config = config or domain_config(scale, reading)
    domain, directory, _ = artifact.load_or_build(config, artifacts, progress)
    return domain, directory


def simulate(
    preset: str,
    scale: str,
    out: str | Path,
    *,
    artifacts: str | Path | None = None,
    domain: DomainConfig | None = None,
    artifact_path: str | Path | None = None,
    executor: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    runs_per_task: int = 100,
    progress: Progress | None = None,
    domain_progress=None,
    sizes_override: dict | None = None,
) -> tuple[pd.DataFrame, RunSummary]:
    """Runs (or resumes) one preset at one scale and returns its tidy results.

    Args:
        preset: a name from :data:`~richpref.experiments.presets.PRESETS`.
        scale: ``"quick"`` or ``"paper"``.
        out: the output directory (results, manifest).
        artifacts: where driving artifacts live (default ``OUT/artifacts``).
        domain: a driving domain config instead of the scale's default (for every preset,
            those of the authors' reading included).
        artifact_path: a built artifact to run on instead (any domain: a driving artifact,
            or one of :mod:`richpref.domains`, e.g. a Gymnasium environment's), as it is.
        executor: ``"inline"``, ``"process"`` or ``"dask"`` (see
            :func:`~richpref.experiments.executors.run_tasks`).
        workers: processes or local Dask workers (default: all cores).
        scheduler: a Dask scheduler address, for an existing cluster.
        runs_per_task: runs batched into one learner.
        progress: task progress callback.
        domain_progress: artifact build progress callback.
        sizes_override: fields of the scale's :class:`~richpref.experiments.arms.Scale` to
            replace (``num_truths``, ``seeds_per_truth``, ``num_queries``): a smaller run on
            a small domain. The tasks then differ from the scale's own (their keys hold the
            sizes), so they are stored beside them, never mixed up.

    Returns:
        The preset's results (one row per run and query count) and what was executed.
    """
    spec = get_preset(preset)
    sizes = spec.scale(scale)
    if sizes_override:
        try:
            sizes = dataclasses.replace(sizes, **sizes_override)
        except (TypeError, ValueError) as error:
            raise ValueError(f"the scale's sizes: {error}") from None
    out = Path(out)
    if artifact_path is not None:
        if sizes.domains > 1:
            raise ValueError(
                f"preset {preset!r} at scale {scale!r} runs on {sizes.domains} domain draws, "
                "and a built artifact is one domain: run it without --domain DIR (or with a "
                "JSON DomainConfig, whose seed the draws start from)."
            )
        directories = [Path(artifact_path)]
        domains = [load_artifact(directories[0])]
    else:
        config = domain or domain_config(scale, spec.reading)
        # before any build: a domain with too few truths would be refused after it
        check_truths(spec, sizes, config.num_truths, "the domain's config")
        domains, directories = [], []
        for draw in range(sizes.domains):  # draw 0 is the scale's own domain
            drawn = dataclasses.replace(config, seed=config.seed + draw)
            built, directory = load_domain(
                scale, artifacts or out / "artifacts", domain_progress, drawn
            )
            domains.append(built)
            directories.append(directory)
    draws = [None] if sizes.domains == 1 else list(range(sizes.domains))
    tasks = [
        task
        for built, directory, draw in zip(domains, directories, draws, strict=True)
        for task in make_tasks(
            spec, sizes, built, directory, runs_per_task=runs_per_task, draw=draw
        )
    ]
    directory, domain = directories[0], domains[0]
    store = ResultStore(out)
    store.write_manifest(
        {
            f"preset:{preset}": {
                "scale": scale,
                "description": spec.description,
                "reading": spec.reading,
                "arms": [arm.describe() for arm in spec.arms],
                "num_truths": sizes.num_truths,
                "seeds_per_truth": sizes.seeds_per_truth,
                "num_queries": sizes.num_queries,
                "tasks": sorted(task.key for task in tasks),
                "artifact": str(directory),
                "domain_hash": domain_hash(domain),
                "domain_kind": domain.kind,
                "domain_name": domain.source.name,
                **(
                    {
                        "domains": sizes.domains,
                        "artifacts": [str(d) for d in directories],
                        "domain_hashes": [domain_hash(d) for d in domains],
                    }
                    if sizes.domains > 1
                    else {}
                ),
            },
            "versions": {
                "richpref": __version__,
                "numpy": np.__version__,
                "python": platform.python_version(),
            },
        }
    )
    summary = run_tasks(
        tasks, store, executor=executor, workers=workers, scheduler=scheduler, progress=progress
    )
    keys = {task.key for task in tasks}
    results = store.read(preset)
    return results[results["task"].isin(keys)].reset_index(drop=True), summary

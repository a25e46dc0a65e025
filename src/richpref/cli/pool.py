"""``richpref pool``: build and inspect a domain's query pool artifact."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer
from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from richpref import __version__
from richpref.cli._common import _check_out, _fail, app, console
from richpref.cli._common import progress as make_progress
from richpref.cli._interrupt import stoppable

pool_app = typer.Typer(help="Build and inspect the driving domain's query pool artifact.")
app.add_typer(pool_app, name="pool")


def _load_config(path: Path | None, option: str = "--config"):
    from richpref.driving.artifact import ArtifactError, read_config
    from richpref.driving.pool import DomainConfig

    if path is None:
        return DomainConfig()
    try:
        return read_config(path)
    except ArtifactError as error:
        _fail(f"{option} {error}")


def _gymnasium_build(domain: str, features: str | None, horizon: int | None, config, out):
    """The source, config and artifact directory of ``pool build --domain gymnasium:ID``."""
    import json

    from richpref.domains.artifact import DomainArtifactError, artifact_dir, config_from_dict
    from richpref.domains.build import FeatureDomainConfig
    from richpref.domains.gymnasium_source import GymnasiumSource, load_feature_set

    env_id = domain.removeprefix("gymnasium:")
    if not env_id:
        raise typer.BadParameter("name the environment: gymnasium:ENV_ID.", param_hint="--domain")
    if features is None:
        raise typer.BadParameter(
            "a Gymnasium domain needs its features: --features module:attribute (a FeatureSet; "
            "e.g. richpref.domains.classic_control:PENDULUM).",
            param_hint="--features",
        )
    if horizon is None:
        raise typer.BadParameter("a Gymnasium domain needs --horizon N.", param_hint="--horizon")
    try:
        feature_set = load_feature_set(features)
        source = GymnasiumSource(env_id, feature_set, horizon=horizon)
        built = FeatureDomainConfig()
        if config is not None:
            built = config_from_dict(json.loads(config.read_text()))
    except ImportError as error:
        _fail(error)
    except OSError as error:
        _fail(f"--config: cannot read {config}: {error.strerror or error}")
    except (ValueError, DomainArtifactError) as error:
        _fail(error)
    return source, built, artifact_dir(source, built, out)


def _factory_build(domain: str, config, out):
    """The source, config and artifact directory of ``pool build --domain module:factory``.

    The factory is imported (the current directory first on the path, as ``python -m`` does)
    and called with no arguments; a source without ``describe()`` is described as made by
    it, so the artifact can make it again.
    """
    import importlib
    import json

    from richpref.domains.artifact import DomainArtifactError, artifact_dir, config_from_dict
    from richpref.domains.build import FeatureDomainConfig
    from richpref.domains.protocol import check_source

    module_name, _, attribute = domain.partition(":")
    if not module_name or not attribute:
        raise typer.BadParameter(
            "choose driving, gymnasium:ENV_ID, or your own source as module:factory (e.g. "
            "my_domains:PointMass).",
            param_hint="--domain",
        )
    try:
        factory = getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as error:
        _fail(
            f"--domain {domain}: cannot import it ({error}); run from its folder or add it "
            "to PYTHONPATH."
        )
    try:
        source = check_source(factory())
    except (TypeError, ValueError) as error:
        _fail(f"--domain {domain}: {error}")
    if not callable(getattr(source, "describe", None)):
        source.describe = lambda: {"factory": domain, "kwargs": {}}
    try:
        built = FeatureDomainConfig()
        if config is not None:
            built = config_from_dict(json.loads(config.read_text()))
        return source, built, artifact_dir(source, built, out)
    except OSError as error:
        _fail(f"--config: cannot read {config}: {error.strerror or error}")
    except (ValueError, DomainArtifactError) as error:
        _fail(error)


def _build_progress():
    return make_progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
    )


def _reporter(progress):
    tasks: dict[str, int] = {}

    def report(stage: str, done: int, total: int) -> None:
        if stage not in tasks:
            tasks[stage] = progress.add_task(stage, total=total)
        progress.update(tasks[stage], completed=done, total=total)

    return report


@pool_app.command("build")
def pool_build(
    config: Path | None = typer.Option(
        None,
        "--config",
        help="JSON file of the domain's config fields (DomainConfig for driving, "
        "FeatureDomainConfig for a Gymnasium domain); defaults for the rest.",
    ),
    out: Path = typer.Option(Path("artifacts"), "--out", help="Directory of artifacts."),
    domain: str = typer.Option(
        "driving",
        "--domain",
        help="driving, gymnasium:ENV_ID (e.g. gymnasium:Pendulum-v1), or your own source as "
        "module:factory (called with no arguments; the module imported from the current "
        "directory or PYTHONPATH).",
    ),
    features: str | None = typer.Option(
        None,
        "--features",
        help="A Gymnasium domain's FeatureSet as module:attribute, e.g. "
        "richpref.domains.classic_control:PENDULUM.",
    ),
    horizon: int | None = typer.Option(
        None, "--horizon", min=1, help="A Gymnasium domain's actions per trajectory."
    ),
) -> None:
    """Builds (or finds) a domain's artifact: pool, hypotheses, truths, scales, regret tables."""
    if domain != "driving":
        from richpref.domains.artifact import load_or_build as build_any

        _check_out(out, folder=True)
        if domain.startswith("gymnasium:"):
            source, built, target = _gymnasium_build(domain, features, horizon, config, out)
        else:
            if features is not None or horizon is not None:
                raise typer.BadParameter(
                    "--features and --horizon are for Gymnasium domains.", param_hint="--features"
                )
            source, built, target = _factory_build(domain, config, out)
        if target.exists():
            console.print(f"up to date: {target}")
            return
        with stoppable(), _build_progress() as progress:
            start = time.perf_counter()
            _, directory, _ = build_any(source, built, out, _reporter(progress))
        console.print(f"built {directory} in {time.perf_counter() - start:.1f} s")
        _print_info(directory)
        return
    if features is not None or horizon is not None:
        raise typer.BadParameter(
            "--features and --horizon are for Gymnasium domains.", param_hint="--features"
        )
    from richpref.driving.artifact import artifact_dir, load_or_build

    domain_config = _load_config(config)
    _check_out(out, folder=True)
    target = artifact_dir(domain_config, out)
    if target.exists():
        console.print(f"up to date: {target}")
        return
    with stoppable(), _build_progress() as bars:
        tasks: dict[str, int] = {}

        def report(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bars.add_task(stage, total=total)
            bars.update(tasks[stage], completed=done, total=total)

        start = time.perf_counter()
        _, directory, _ = load_or_build(domain_config, out, report)
    console.print(f"built {directory} in {time.perf_counter() - start:.1f} s")
    _print_info(directory)


@pool_app.command("info")
def pool_info(
    path: Path = typer.Argument(..., help="An artifact directory (see `richpref pool build`)."),
) -> None:
    """Summarises an artifact: sizes, seed, feature scales and the versions it was built with."""
    _print_info(path)


def _installed_versions() -> dict[str, str]:
    import platform

    import jax

    return {
        "richpref": __version__,
        "numpy": np.__version__,
        "jax": jax.__version__,
        "python": platform.python_version(),
    }


def _print_info(path: Path) -> None:
    """``pool info``: an artifact's sizes, scales and the versions it was built with."""
    from rich.markup import escape

    from richpref.domains.artifact import ArtifactError, load, read_manifest

    try:
        domain = load(path)
        manifest = read_manifest(path)
    except (ArtifactError, ImportError) as error:
        _fail(error)
    table = Table(title=f"{escape(domain.source.name)} artifact {path}")
    table.add_column("what")
    table.add_column("value", justify="right")
    rows = {
        "queries": domain.delta_phi.shape[0],
        "training situations": domain.train_situations.size,
        "plausible rewards": domain.plausible.shape[0],
        "hypotheses": domain.hypotheses.shape[0],
        "ground truths": domain.truths.size,
        "test situations": domain.test_situations.size,
        "horizon": domain.source.horizon,
        "median scaled |delta|": f"{np.median(domain.delta_norm):.3f}",
        "median |delta_phi|": f"{np.median(np.linalg.norm(domain.delta_phi, axis=1)):.3f}",
        "seed": domain.config.seed,
    }
    for name, value in rows.items():
        table.add_row(name, str(value))
    for name, scale in zip(domain.feature_names, domain.scale, strict=True):
        text = domain.source.feature_descriptions[name]
        table.add_row(escape(f"scale of {name} ({text})"), f"{scale:.4g}")
    installed = _installed_versions()
    for name, version in sorted(manifest.get("versions", {}).items()):
        now = installed.get(name)
        note = f" (installed: {now})" if now is not None and now != version else ""
        table.add_row(escape(f"built with {name}"), escape(f"{version}{note}"))
    console.print(table)

"""The ``richpref`` command: thin wrappers over the library."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from richpref import __version__

app = typer.Typer(
    help="Learn what a person wants a robot to do from rich queries (HRI 2018).",
    no_args_is_help=True,
    add_completion=False,
)
console = Console()

MEASURE_TITLES = {
    "p_truth": "P(θ_GT)",
    "close_mass": "mass θ·θ_GT>0.9",
    "map_alignment": "θ_GT·θ̂",
    "regret": "regret",
}


def _fail(error: object) -> None:
    """Prints an error on one unwrapped line and exits with status 1."""
    from rich.markup import escape

    console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True, highlight=False)
    raise typer.Exit(code=1)


def _version(value: bool) -> None:
    if value:
        console.print(f"richpref {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Learn what a person wants a robot to do from rich queries (HRI 2018)."""


@app.command()
def demo(
    queries: int = typer.Option(20, min=1, max=500, help="Answers per run."),
    runs: int = typer.Option(20, min=1, max=10_000, help="Runs per condition."),
    seed: int = typer.Option(0, help="Seed of the toy domain and the simulated users."),
    every: int = typer.Option(5, min=1, help="Print the measures every this many queries."),
    domain: Path | None = typer.Option(
        None,
        "--domain",
        help="A built artifact of any domain to teach instead of the toy domain (see "
        "`richpref pool build --domain`).",
    ),
) -> None:
    """Oracle and noisy simulated users teach a domain (a random toy one by default)."""
    from richpref.experiments.demo import MEASURES, demo_conditions, run_demo

    built = None
    if domain is not None:
        from richpref.experiments.runner import load_artifact

        try:
            built = load_artifact(domain)
        except (ValueError, ImportError) as error:
            _fail(f"--domain {domain}: {error}")
        if queries > built.delta_phi.shape[0]:
            raise typer.BadParameter(
                f"the pool has {built.delta_phi.shape[0]} queries.", param_hint="--queries"
            )
    conditions = demo_conditions()
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} conditions"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as progress:
        task = progress.add_task("demo", total=len(conditions))
        results = run_demo(
            num_queries=queries,
            num_runs=runs,
            seed=seed,
            domain=built,
            on_condition=lambda c: progress.update(task, advance=1, description=c.name),
        )
    steps = sorted({*range(0, queries + 1, every), queries})
    where = "toy domain" if built is None else str(domain)
    for name, history in results.items():
        table = Table(title=f"{name} — mean over {runs} runs ({where}, seed {seed})")
        table.add_column("queries", justify="right")
        for measure in MEASURES:
            table.add_column(MEASURE_TITLES[measure], justify="right")
        for step in steps:
            table.add_row(str(step), *(f"{history[m][step].mean():.3f}" for m in MEASURES))
        console.print(table)


from richpref.study.commands import study_app  # noqa: E402  (light: imports lazily)

app.add_typer(study_app, name="study")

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


def _check_out(path: Path, option: str = "--out", *, folder: bool = False) -> None:
    """Fails on one line when ``path`` (a file, or a folder to make) cannot be written."""
    from richpref.paths import OutputPathError, check_file_folder, check_output_folder

    try:
        (check_output_folder if folder else check_file_folder)(path)
    except OutputPathError as error:
        _fail(f"{option}: {error}")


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


def _build_progress():
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=console,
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
        "driving", "--domain", help="driving, or gymnasium:ENV_ID (e.g. gymnasium:Pendulum-v1)."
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
    if domain.startswith("gymnasium:"):
        from richpref.domains.artifact import load_or_build as build_any

        _check_out(out, folder=True)
        source, built, target = _gymnasium_build(domain, features, horizon, config, out)
        if target.exists():
            console.print(f"up to date: {target}")
            return
        with _build_progress() as progress:
            start = time.perf_counter()
            _, directory, _ = build_any(source, built, out, _reporter(progress))
        console.print(f"built {directory} in {time.perf_counter() - start:.1f} s")
        _print_info(directory)
        return
    if domain != "driving":
        raise typer.BadParameter("choose driving or gymnasium:ENV_ID.", param_hint="--domain")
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
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=console,
    ) as progress:
        tasks: dict[str, int] = {}

        def report(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = progress.add_task(stage, total=total)
            progress.update(tasks[stage], completed=done, total=total)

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


@app.command()
def render(
    artifact: Path = typer.Argument(..., help="An artifact directory (see `richpref pool build`)."),
    query: int = typer.Option(0, "--query", min=0, help="Index of the query to draw."),
    synthesised: Path | None = typer.Option(
        None,
        "--synthesised",
        help="A query JSON written by `richpref synthesize`, to draw instead of --query.",
    ),
    out: Path = typer.Option(Path("query.png"), "--out", help="Output .png or .gif."),
) -> None:
    """Draws a query (road, other car, trajectories A and B) as a PNG or an animated GIF."""
    from richpref.driving.artifact import ArtifactError, load
    from richpref.driving.render import render_gif, render_png

    if out.suffix.lower() not in (".png", ".gif"):
        raise typer.BadParameter("the output must end in .png or .gif.", param_hint="--out")
    _check_out(out)
    from richpref.domains.artifact import artifact_kind

    try:
        kind = artifact_kind(artifact)
    except ArtifactError as error:
        _fail(error)
    if kind != "driving":
        _render_domain_query(artifact, query, synthesised, out)
        return
    try:
        domain = load(artifact)
    except ArtifactError as error:
        _fail(error)
    if synthesised is not None:
        drawn = _load_synthesised(synthesised, domain)
    elif query >= domain.delta_phi.shape[0]:
        raise typer.BadParameter(
            f"the pool has {domain.delta_phi.shape[0]} queries (0 to "
            f"{domain.delta_phi.shape[0] - 1}).",
            param_hint="--query",
        )
    else:
        drawn = query
    try:
        (render_gif if out.suffix.lower() == ".gif" else render_png)(domain, drawn, out)
    except OSError as error:
        _fail(f"cannot write {out}: {error.strerror or error}")
    console.print(f"wrote {out}")


def _render_domain_query(artifact: Path, query: int, synthesised: Path | None, out: Path):
    """``render`` for an artifact of :mod:`richpref.domains`: the environment's own frames."""
    from richpref.domains import render as domain_render
    from richpref.domains.artifact import ArtifactError, load

    if synthesised is not None:
        raise typer.BadParameter(
            "synthesised queries are of the driving domain only.", param_hint="--synthesised"
        )
    try:
        domain = load(artifact)
    except (ArtifactError, ImportError) as error:
        _fail(error)
    if query >= domain.delta_phi.shape[0]:
        raise typer.BadParameter(
            f"the pool has {domain.delta_phi.shape[0]} queries (0 to "
            f"{domain.delta_phi.shape[0] - 1}).",
            param_hint="--query",
        )
    draw = domain_render.render_gif if out.suffix.lower() == ".gif" else domain_render.render_png
    try:
        draw(domain, query, out)
    except OSError as error:
        _fail(f"cannot write {out}: {error.strerror or error}")
    except ValueError as error:
        _fail(error)
    console.print(f"wrote {out}")


def _load_synthesised(path: Path, domain):
    """The synthesised query at ``path``, checked against ``domain``, or a one-line error."""
    from richpref.driving.synthesis import SynthesizedQuery

    try:
        query = SynthesizedQuery.load(path)
    except OSError as error:
        _fail(f"--synthesised: cannot read {path}: {error.strerror or error}")
    except (ValueError, TypeError, KeyError) as error:
        _fail(f"--synthesised {path}: {error}")
    world = domain.config.world
    problems = []
    num_envs = domain.train_situations.size
    if not 0 <= query.env < num_envs:
        problems.append(f"env {query.env} is not one of the {num_envs} environments")
    if query.controls.shape[1] != world.horizon:
        problems.append(f"its horizon is {query.controls.shape[1]}, the world's {world.horizon}")
    if query.start.shape != (4,):
        problems.append(f"start has shape {query.start.shape}, not (4,)")
    if query.delta_phi.shape != domain.delta_phi.shape[1:]:
        problems.append(
            f"delta_phi has {query.delta_phi.size} features, the artifact "
            f"{domain.delta_phi.shape[1]}"
        )
    if problems:
        _fail(f"--synthesised {path} does not fit the artifact: {'; '.join(problems)}.")
    return query


def _read_answers(path: Path, domain, model):
    """``(queries, choices, features)`` int arrays of the answers at ``path``, or an error."""
    import json

    from richpref.learning.observation import NO_FEATURE

    try:
        data = json.loads(path.read_text())
    except OSError as error:
        _fail(f"--answers: cannot read {path}: {error.strerror or error}")
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        _fail(f"--answers {path} is not JSON: {error}.")
    shape = 'a list like [{"query": 12, "choice": 0, "feature": 3}, ...]'
    if not isinstance(data, list):
        _fail(f"--answers {path} must hold {shape}.")
    num_queries, num_features = domain.delta_phi.shape
    rows = []
    for k, answer in enumerate(data):
        where = f"--answers {path}: answer {k}"
        if not isinstance(answer, dict):
            _fail(f"{where} is not an object like {{'query': 12, 'choice': 0}}.")
        missing = [key for key in ("query", "choice") if key not in answer]
        if missing:
            _fail(f"{where} needs the key(s) {', '.join(missing)}.")
        unknown = sorted(set(answer) - {"query", "choice", "feature"})
        if unknown:
            _fail(f"{where} has unknown key(s) {', '.join(map(str, unknown))}.")
        query, choice = answer["query"], answer["choice"]
        feature = answer.get("feature")
        if isinstance(query, bool) or not isinstance(query, int):
            _fail(f"{where}: query must be a pool index, got {json.dumps(query)}.")
        if not 0 <= query < num_queries:
            _fail(f"{where}: query {query} is not in the pool (0 to {num_queries - 1}).")
        if isinstance(choice, bool) or choice not in (0, 1):
            _fail(f"{where}: choice must be 0 (A) or 1 (B), got {json.dumps(choice)}.")
        if feature is not None:
            if isinstance(feature, bool) or not isinstance(feature, int):
                _fail(f"{where}: feature must be an index or null, got {json.dumps(feature)}.")
            if not 0 <= feature < num_features:
                _fail(f"{where}: feature {feature} is not in 0 to {num_features - 1}.")
            if not model.is_rich:
                _fail(f"{where}: comparison queries have no feature answer; omit it.")
        rows.append((query, choice, NO_FEATURE if feature is None else feature))
    return tuple(np.array([row[i] for row in rows], dtype=np.int64) for i in range(3))


def _synthesis_objectives(model) -> tuple[str, ...]:
    """The registry's objectives a query can be synthesised for under ``model``.

    Those with scores to ascend that can use the model (eq. 10's need an epsilon, which this
    command's model has not).
    """
    from richpref.learning import ACQUISITIONS

    usable = []
    for name, cls in ACQUISITIONS.items():
        try:
            cls().check(model)
        except ValueError:
            continue
        if cls.uses_scores:
            usable.append(name)
    return tuple(usable)


@app.command()
def synthesize(
    artifact: Path = typer.Argument(..., help="An artifact directory (see `richpref pool build`)."),
    query_type: str = typer.Option("rich", "--query-type", help="rich or comparison."),
    acquisition: str = typer.Option(
        "information_gain",
        "--acquisition",
        help="information_gain, volume_removal or disagreement.",
    ),
    beta_c: float | None = typer.Option(
        None,
        "--beta-c",
        help="Comparison rationality (default 5.65 rich, 1.6 comparison: the pilot's).",
    ),
    beta_f: float | None = typer.Option(
        None, "--beta-f", help="Feature rationality of rich queries (default 2.5)."
    ),
    answers: Path | None = typer.Option(
        None,
        "--answers",
        help='JSON list of earlier answers to pool queries: [{"query": 12, "choice": 0, '
        '"feature": 3}, ...] (feature optional); they form the belief and are not re-asked.',
    ),
    steps: int = typer.Option(60, "--steps", min=0, help="Adam iterations per restart."),
    restarts: int = typer.Option(
        8, "--restarts", min=1, help="Restarts, half from the best pool queries, half random."
    ),
    optimize_start: bool = typer.Option(
        False, "--optimize-start", help="Also optimise the user car's start state."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the random restarts."),
    out: Path = typer.Option(Path("query.json"), "--out", help="Output query JSON."),
) -> None:
    """Synthesises the next query through the simulator, beyond the pool; writes it as JSON."""
    from rich.markup import escape

    from richpref import paper
    from richpref.driving.artifact import ArtifactError, load
    from richpref.driving.synthesis import QuerySynthesizer, SynthesisConfig
    from richpref.learning import belief as belief_lib
    from richpref.learning.observation import ObservationModel

    _check_choice(query_type, ("rich", "comparison"), "--query-type")

    if beta_c is None:
        rich = query_type == "rich"
        beta_c = paper.PILOT_BETA_C_RICH if rich else paper.PILOT_BETA_C_COMPARISON
    if beta_f is None:
        beta_f = paper.NOISY_BETA_F
    _check_out(out)
    try:
        model = ObservationModel(query_type, beta_c=beta_c, beta_f=beta_f)
    except ValueError as error:
        _fail(error)
    _check_choice(acquisition, _synthesis_objectives(model), "--acquisition")
    try:
        domain = load(artifact)
    except ArtifactError as error:
        _fail(error)
    num_h, num_queries = domain.hypotheses.shape[0], domain.delta_phi.shape[0]
    asked = np.zeros(num_queries, dtype=bool)
    probs = np.full(num_h, 1.0 / num_h)
    if answers is not None:
        queries, choices, features = _read_answers(answers, domain, model)
        if queries.size:
            try:
                log_belief = belief_lib.replay(
                    model, domain.hypotheses, domain.delta_phi, queries, choices, features
                )
            except ValueError as error:
                _fail(f"--answers {answers}: {error}")
            probs = np.exp(log_belief)
            asked[queries] = True
    half = max(1, restarts // 2)
    config = SynthesisConfig(
        steps=steps, pool_starts=half, random_starts=half, optimize_start=optimize_start
    )
    try:
        synthesizer = QuerySynthesizer(domain, model, acquisition, config=config)
        found = synthesizer.synthesize(probs, asked, rng=seed)
    except (ValueError, RuntimeError) as error:
        _fail(error)
    try:
        found.save(out)
    except OSError as error:
        _fail(f"cannot write {out}: {error.strerror or error}")
    table = Table(title=escape(f"{query_type} query, {acquisition} (beta_c {beta_c:g})"))
    table.add_column("what")
    table.add_column("value", justify="right")
    rows = {
        "objective": f"{found.objective:.4g}",
        "best pool query": str(found.pool_query),
        "its objective": f"{found.pool_objective:.4g}",
        "synthesised": "yes" if found.synthesised else "no (the pool query)",
        "|delta| norm": f"{found.delta_norm:.3g}",
        "seconds": f"{found.seconds:.1f}",
    }
    for name, value in rows.items():
        table.add_row(escape(name), value)
    console.print(table)
    console.print(f"wrote {out}")


def _progress_columns():
    from rich.progress import MofNCompleteColumn, TimeRemainingColumn

    return (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )


def _domain_option(path: Path | None, option: str = "--domain"):
    """``--domain``: ``(a DomainConfig or None, an artifact directory or None)``.

    A directory is a built artifact of any domain (driving, or a Gymnasium environment's);
    a file is a JSON DomainConfig of the driving domain.
    """
    if path is None:
        return None, None
    if path.is_dir():
        from richpref.experiments.runner import load_artifact

        try:
            load_artifact(path)
        except (ValueError, ImportError) as error:
            _fail(f"{option} {path}: {error}")
        return None, path
    return _load_config(path, option), None


def _simulate_one(
    preset: str,
    scale: str,
    out: Path,
    executor: str,
    workers,
    scheduler,
    runs_per_task,
    domain,
    artifacts=None,
    artifact_path=None,
):
    from richpref.experiments.simulate import simulate

    with Progress(*_progress_columns(), console=console) as progress:
        domain_tasks: dict[str, int] = {}

        def domain_report(stage: str, done: int, total: int) -> None:
            if stage not in domain_tasks:
                domain_tasks[stage] = progress.add_task(f"artifact: {stage}", total=total, rate="")
            progress.update(domain_tasks[stage], completed=done, total=total)

        task = progress.add_task(f"{preset} ({scale})", total=None, rate="")

        def report(done: int, total: int, rate: float) -> None:
            progress.update(task, completed=done, total=total, rate=f"{rate:.1f} runs/s")

        try:
            results, summary = simulate(
                preset,
                scale,
                out,
                executor=executor,
                workers=workers,
                scheduler=scheduler,
                runs_per_task=runs_per_task,
                domain=domain,
                artifacts=artifacts,
                artifact_path=artifact_path,
                progress=report,
                domain_progress=domain_report,
            )
        except (ValueError, RuntimeError) as error:
            progress.stop()
            _fail(error)
    console.print(
        f"{preset}: {summary.computed} tasks computed, {summary.skipped} already done, "
        f"{summary.seconds:.1f} s; {len(results)} rows under {out}"
    )
    return results


def _check_choice(value: str, choices, name: str) -> str:
    if value not in choices:
        raise typer.BadParameter(f"choose one of {', '.join(choices)}.", param_hint=name)
    return value


@app.command()
def simulate(
    preset: str = typer.Argument(
        ...,
        help="oracle, noisy, noisy_fig4, noisy_fig4_caption, beta_sweep, skip, beta_online, "
        "off_grid, synthesis_oracle, synthesis_noisy, or the authors' reading: authors_oracle, "
        "authors_noisy, authors_beta_sweep, authors_skip.",
    ),
    scale: str = typer.Option("quick", "--scale", help="quick or paper."),
    executor: str = typer.Option("process", "--executor", help="inline, process or dask."),
    workers: int | None = typer.Option(None, "--workers", min=1, help="Default: all cores."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Dask scheduler address, e.g. tcp://HOST:8786 (implies dask)."
    ),
    out: Path = typer.Option(Path("runs"), "--out", help="Output directory."),
    runs_per_task: int = typer.Option(100, "--runs-per-task", min=1),
    domain: Path | None = typer.Option(
        None,
        "--domain",
        help="A JSON DomainConfig to use instead of the scale's driving domain, or a built "
        "artifact directory of any domain (see `richpref pool build --domain`).",
    ),
    artifacts: Path | None = typer.Option(
        None, "--artifacts", help="Where driving artifacts live (default OUT/artifacts)."
    ),
) -> None:
    """Runs (or resumes) one preset's simulations; results go to OUT/results."""
    from richpref.experiments.executors import EXECUTORS
    from richpref.experiments.presets import PRESETS, SCALES

    _check_choice(preset, sorted(PRESETS), "PRESET")
    _check_choice(scale, SCALES, "--scale")
    executor = "dask" if scheduler else _check_choice(executor, EXECUTORS, "--executor")
    config, artifact_path = _domain_option(domain)
    _check_out(out, folder=True)
    _simulate_one(
        preset,
        scale,
        out,
        executor,
        workers,
        scheduler,
        runs_per_task,
        config,
        artifacts,
        artifact_path,
    )


@app.command()
def analyze(
    out: Path = typer.Argument(Path("runs"), help="A directory written by `richpref simulate`."),
) -> None:
    """Statistics, figures, claims and report.md from stored results."""
    from richpref.experiments.report import analyze as run_analysis

    try:
        analysis = run_analysis(out)
    except ValueError as error:
        _fail(error)
    console.print(
        f"wrote {analysis.report}, {analysis.stats_csv}, {analysis.claims_csv} and "
        f"{len(analysis.figures)} figures"
    )
    import pandas as pd

    claims = pd.read_csv(analysis.claims_csv)
    table = Table(title="claims of the paper")
    table.add_column("claim")
    table.add_column("reproduces")
    for row in claims.itertuples():
        table.add_row(row.claim, row.reproduces)
    console.print(table)


@app.command()
def reproduce(
    scale: str = typer.Option("quick", "--scale", help="quick (minutes) or paper."),
    executor: str = typer.Option("process", "--executor", help="inline, process or dask."),
    workers: int | None = typer.Option(None, "--workers", min=1),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address."),
    out: Path = typer.Option(Path("runs"), "--out", help="Output directory."),
    domain: Path | None = typer.Option(
        None,
        "--domain",
        help="A JSON DomainConfig to use instead of the scale's driving domain, or a built "
        "artifact directory of any domain (presets that need the driving simulator are then "
        "skipped unless it is a driving artifact).",
    ),
    artifacts: Path | None = typer.Option(
        None, "--artifacts", help="Where driving artifacts live (default OUT/artifacts)."
    ),
) -> None:
    """Builds or loads the artifact, runs every preset, then writes stats, figures and report."""
    from richpref.experiments.executors import EXECUTORS
    from richpref.experiments.presets import PRESETS, SCALES

    _check_choice(scale, SCALES, "--scale")
    executor = "dask" if scheduler else _check_choice(executor, EXECUTORS, "--executor")
    start = time.perf_counter()
    config, artifact_path = _domain_option(domain)
    _check_out(out, folder=True)
    from richpref.domains.artifact import artifact_kind

    other_domain = artifact_path is not None and artifact_kind(artifact_path) != "driving"

    def runs(preset) -> bool:
        simulator = any(arm.synthesis is not None for arm in preset.arms)
        return scale in preset.reproduce and not (other_domain and simulator)

    for name, preset in PRESETS.items():
        if runs(preset):
            _simulate_one(
                name,
                scale,
                out,
                executor,
                workers,
                scheduler,
                100,
                config,
                artifacts,
                artifact_path,
            )
    later = [name for name, preset in PRESETS.items() if scale not in preset.reproduce]
    if later:
        console.print(
            f"not run at scale {scale} (run each with `richpref simulate NAME --scale {scale}`): "
            + ", ".join(later)
        )
    driving = [n for n, p in PRESETS.items() if not runs(p) and n not in later]
    if driving:
        console.print(
            f"not run on {artifact_path} (they need the driving simulator): " + ", ".join(driving)
        )
    analyze(out)
    console.print(f"reproduce ({scale}) finished in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":  # pragma: no cover
    app()

"""``richpref render`` and ``richpref synthesize``: draw a query, synthesise one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from richpref.cli._common import _check_choice, _check_out, _fail, app, console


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

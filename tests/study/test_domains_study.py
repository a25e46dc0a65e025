"""The study on any domain: a Pendulum-v1 artifact's rendered frames instead of drives."""

import base64
import io
import json

import numpy as np
import pandas as pd
import pytest
from fastapi.testclient import TestClient
from PIL import Image
from tests.conftest import one_line_error
from tests.study.conftest import PENDULUM_STUDY
from typer.testing import CliRunner

from richpref.cli import app
from richpref.study._domains import (
    MAX_WIDTH,
    downscaled,
    feature_label,
    png_data_url,
    with_trail,
)
from richpref.study.config import VALIDATION_ITEMS, StudyConfig
from richpref.study.db import open_database
from richpref.study.models import Setting
from richpref.study.security import CONTENT_SECURITY_POLICY
from richpref.study.service import StudyMismatchError, export_tables
from richpref.study.simulate import participant_for, run_participant
from richpref.study.web import create_app

runner = CliRunner()
PREFIX = "data:image/png;base64,"


def _image(url: str) -> Image.Image:
    assert url.startswith(PREFIX)
    image = Image.open(io.BytesIO(base64.b64decode(url[len(PREFIX) :], validate=True)))
    assert image.format == "PNG"
    return image


def _check_frames(payload: dict, steps: int) -> None:
    assert set(payload["frames"]) == {"left", "right"}
    for side in ("left", "right"):
        sprite = payload["frames"][side]
        assert sprite["url"].startswith("/media/frames/") and sprite["url"].endswith(".png")
        assert sprite["count"] == steps + 1
        assert 0 < sprite["width"] <= MAX_WIDTH and sprite["columns"] ** 2 >= sprite["count"]
    for key in ("left", "right", "other", "kind"):
        assert key not in payload  # no driving state arrays


def _tiles(png: bytes, layout: dict) -> np.ndarray:
    """A sprite's frames, ``(N, h, w, 3)``, cut out by its layout."""
    sheet = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    w, h, c = layout["width"], layout["height"], layout["columns"]
    return np.stack(
        [
            sheet[(k // c) * h : (k // c + 1) * h, (k % c) * w : (k % c + 1) * w]
            for k in range(layout["count"])
        ]
    )


def test_sprites_are_cacheable_pngs_of_the_frames_with_their_trail(
    make_pendulum_study, make_study, pendulum_artifact
):
    """Each side's frames come from one immutable URL; the state itself is small."""
    domain = pendulum_artifact[0]
    study = make_pendulum_study()
    with TestClient(create_app(study), base_url="http://127.0.0.1") as client:
        token = client.post("/api/participants", json={"consent": True}).json()["token"]
        state = client.get("/api/state", headers={"X-Participant-Token": token})
        assert len(state.content) < 5000  # it was 281-403 kB of data URLs
        query = state.json()["query"]
        row = study.tables()["training"].iloc[0]
        env, (a, b) = int(domain.query_env[row.query_index]), domain.query_pair[row.query_index]
        left = int(a) if row.a_on_left else int(b)
        sprite = query["frames"]["left"]
        assert sprite["url"] == study.content.sprite_url("train", env, left)
        response = client.get(sprite["url"])
        assert response.status_code == 200 and response.headers["content-type"] == "image/png"
        assert response.headers["cache-control"] == "public, max-age=31536000, immutable"
        situation = int(domain.train_situations[env])
        frames = domain.source.frames(situation, domain.train_actions[env, left])
        expected = with_trail(np.stack([downscaled(f) for f in frames]))
        assert np.array_equal(_tiles(response.content, sprite), expected)
        assert client.get(sprite["url"]).content == response.content  # the same bytes again
        key = study.content.sprite_key
        for url in (
            f"/media/frames/{'0' * 16}-1/train/{env}/{left}.png",  # another domain
            f"/media/frames/{key}/train/{domain.train_actions.shape[0]}/0.png",
            f"/media/frames/{key}/test/0/{domain.test_actions.shape[0]}.png",
        ):
            assert client.get(url).status_code == 404, url
        assert client.get(f"/media/frames/{key}/elsewhere/0/0.png").status_code == 422
    with TestClient(create_app(make_study()), base_url="http://127.0.0.1") as client:
        assert client.get(f"/media/frames/{key}/train/0/0.png").status_code == 404  # driving


def test_a_trail_shows_the_whole_motion_in_every_still():
    """A dark square crossing a white frame: every still shows where it has been and will be."""
    frames = np.full((9, 20, 60, 3), 255, np.uint8)
    for t in range(9):
        frames[t, 5:15, 5 * t + 5 : 5 * t + 15] = 0
    trailed = with_trail(frames)
    assert np.array_equal(
        trailed[:, 5:15][frames[:, 5:15] == 0], frames[:, 5:15][frames[:, 5:15] == 0]
    )
    first, last = trailed[0], trailed[-1]
    assert (first[5:15, 50:55] < 240).all() and (first[5:15, 50:55] > 100).all()  # the end, faint
    assert (last[5:15, 5:10] < 240).all()  # the start, faint, in the last still
    assert (first[:5] == 255).all() and (first[15:] == 255).all()  # nothing else drawn
    assert last[10, 7, 0] > first[10, 52, 0]  # later positions are stronger


def test_a_participant_goes_through_the_pendulum_study(make_pendulum_study, pendulum_artifact):
    domain = pendulum_artifact[0]
    study = make_pendulum_study()
    assert len(study.queries) == domain.delta_phi.shape[0] // 2  # the default: half of them
    token, _ = study.create_participant()
    state = study.state(token)
    steps = domain.source.horizon
    seen = 0
    while state["phase"] == "training":
        query = state["query"]
        _check_frames(query, steps)
        assert len(query["delta_phi"]) == len(domain.feature_names)
        feature = "spin" if state["block"] == "rich" else None
        state = study.answer_query(token, state["block"], state["position"], "left", feature)
        seen += 1
    assert seen == 2 * PENDULUM_STUDY.queries_per_block
    n = len(VALIDATION_ITEMS)
    while state["phase"] == "validation":
        item = state["item"]
        _check_frames(item, steps)
        assert len(item["left_features"]) == len(domain.feature_names)
        state = study.answer_validation(token, state["position"], "right", [4] * n, [5] * n)
    assert state["phase"] == "post"
    state = study.answer_post(token, [4] * len(state["items"]), "fine")
    assert state["phase"] == "done"
    tables = study.tables()
    assert len(tables["training"]) == 6 and len(tables["validation"]) == 2
    rich = tables["training"][tables["training"]["block"] == "rich"]
    assert set(rich["feature"]) == {"spin"}


def test_a_rich_answer_must_name_a_feature_of_the_domain(make_pendulum_study):
    from richpref.study.service import InvalidAnswerError

    study = make_pendulum_study()
    token, _ = study.create_participant()
    state = study.state(token)
    if state["block"] != "rich":  # answer the comparison block first
        for _ in range(PENDULUM_STUDY.queries_per_block):
            state = study.answer_query(token, "comparison", state["position"], "left")
    with pytest.raises(InvalidAnswerError, match="upright"):
        study.answer_query(token, "rich", state["position"], "left", "speed")  # a driving one


def test_simulated_participants_answer_from_the_payloads(make_pendulum_study, pendulum_artifact):
    study = make_pendulum_study()
    for number in range(2):
        run_participant(study, participant_for(pendulum_artifact[0], number))
    people = export_tables(study.sessions)["participants"]
    assert len(people) == 2 and people["completed_at"].notna().all()


def test_meta_lists_the_domains_features_and_no_road(make_pendulum_study, pendulum_artifact):
    source = pendulum_artifact[0].source
    meta = make_pendulum_study().meta()
    assert "world" not in meta
    assert [f["name"] for f in meta["features"]] == list(source.feature_names)
    for feature in meta["features"]:
        assert feature["text"] == source.feature_descriptions[feature["name"]]
        assert feature["label"] == feature_label(feature["name"])
    assert meta["features"][0]["label"] == "Upright"
    assert feature_label("upright_time") == "Upright time"


def test_frames_are_downscaled_png_data_urls():
    frame = np.zeros((500, 600, 3), np.uint8)
    frame[:, :300] = 255
    image = _image(png_data_url(frame))
    assert image.size == (MAX_WIDTH, 200)
    assert _image(png_data_url(frame[:100, :120])).size == (120, 100)  # small ones as they are


def _pool_distances(domain) -> np.ndarray:
    """Each pool query's distance, from its own two rollouts (independent of the study)."""
    queries = range(domain.delta_phi.shape[0])
    return np.array([domain.source.distance(*domain.query_trajectories(q)) for q in queries])


def test_min_distance_filters_the_queries(make_pendulum_study, pendulum_artifact, tmp_path):
    domain = pendulum_artifact[0]
    distances = _pool_distances(domain)
    threshold = float(np.quantile(distances, 0.75))
    config = StudyConfig(queries_per_block=1, validation_items=2, min_distance=threshold)
    study = make_pendulum_study(config, db=tmp_path / "quartile.db")
    assert study.queries.tolist() == np.flatnonzero(distances >= threshold).tolist()
    everything = StudyConfig(queries_per_block=1, validation_items=2, min_distance=0.0)
    study = make_pendulum_study(everything, db=tmp_path / "all.db")
    assert study.queries.tolist() == list(range(distances.size))
    too_far = StudyConfig(queries_per_block=1, validation_items=2, min_distance=1e6)
    with pytest.raises(ValueError, match="lower --min-distance"):
        make_pendulum_study(too_far, db=tmp_path / "far.db")


def test_a_domains_default_threshold_is_its_pools_median_distance(
    make_pendulum_study, pendulum_artifact
):
    domain = pendulum_artifact[0]
    distances = _pool_distances(domain)
    study = make_pendulum_study()
    assert StudyConfig().min_distance is None
    assert study.content.min_distance == pytest.approx(np.median(distances))
    shown = distances >= np.median(distances)
    assert study.queries.tolist() == np.flatnonzero(shown).tolist()
    assert 0.5 <= shown.mean() < 0.6  # the more different half (ties at the median kept)


def test_the_default_threshold_shows_pairs_whose_frames_differ_more(
    make_pendulum_study, pendulum_artifact
):
    """From the rendered frames, not the page: the shown pairs look more different.

    The share of pixels that differ between the two frames at one time (its largest over the
    drive), on 24 pool queries spread over the pool: the shown ones' median is at least 1.5
    times the others' (measured 2.3 times on the whole tiny pool, and 0.93 correlation with
    the domain's distance).
    """
    domain = pendulum_artifact[0]
    study = make_pendulum_study()
    shown = np.isin(np.arange(domain.delta_phi.shape[0]), study.queries)
    sample = np.concatenate([np.flatnonzero(shown)[::3][:12], np.flatnonzero(~shown)[::3][:12]])

    def pixel_share(query: int) -> float:
        situation = int(domain.train_situations[domain.query_env[query]])
        a, b = (
            np.asarray(domain.source.frames(situation, x), np.int16)
            for x in domain.query_actions(query)
        )
        return float((np.abs(a - b).max(axis=-1) > 16).mean(axis=(1, 2)).max())

    shares = np.array([pixel_share(int(q)) for q in sample])
    assert np.median(shares[:12]) >= 1.5 * np.median(shares[12:])


def test_min_distance_is_stored_only_when_set():
    assert "min_distance" not in StudyConfig().to_json()
    config = StudyConfig(min_distance=0.5)
    assert json.loads(config.to_json())["min_distance"] == 0.5
    assert StudyConfig.from_json(config.to_json()) == config
    with pytest.raises(ValueError, match="min_distance"):
        StudyConfig(min_distance=-1.0)


def test_a_database_refuses_another_domain(make_pendulum_study, make_study, tmp_path):
    db = tmp_path / "one.db"
    study = make_pendulum_study(db=db)
    with study.sessions() as session:
        assert session.get(Setting, "domain").value.startswith("feature-domain:")
        assert session.get(Setting, "domain_config") is None
    make_pendulum_study(db=db)  # the same domain again is fine
    with pytest.raises(StudyMismatchError, match="another domain"):
        make_study(PENDULUM_STUDY, db=db)
    other = tmp_path / "driving.db"
    make_study(PENDULUM_STUDY, db=other)
    with pytest.raises(StudyMismatchError, match="another domain"):
        make_pendulum_study(db=other)


def test_synthesis_and_min_distance_are_refused_where_they_do_not_apply(
    make_pendulum_study, make_study
):
    from richpref.driving.synthesis import SynthesisConfig

    with pytest.raises(ValueError, match="driving domain only"):
        make_pendulum_study(
            StudyConfig(queries_per_block=3, validation_items=2, synthesis=SynthesisConfig())
        )
    with pytest.raises(ValueError, match="min_separation"):
        make_study(StudyConfig(queries_per_block=3, validation_items=3, min_distance=0.1))


def test_the_csp_allows_data_images_only_as_images():
    directives = dict(
        d.strip().split(" ", 1) for d in CONTENT_SECURITY_POLICY.split(";") if d.strip()
    )
    assert directives["img-src"] == "'self' data:"
    for name, value in directives.items():
        if name != "img-src":
            assert "data:" not in value and "*" not in value, name


def test_the_web_app_serves_the_pendulum_study(make_pendulum_study):
    study = make_pendulum_study()
    with TestClient(create_app(study), base_url="http://127.0.0.1") as client:
        meta = client.get("/api/meta").json()
        assert "world" not in meta and meta["features"][0]["name"] == "upright"
        response = client.get("/")
        assert "img-src 'self' data:" in response.headers["content-security-policy"]


def _serve(db, directory, *extra):
    return runner.invoke(
        app,
        [
            "study",
            "serve",
            "--db",
            str(db),
            "--domain",
            str(directory),
            "--queries-per-block",
            "3",
            "--validation-items",
            "2",
            "--no-serve",
            *extra,
        ],
    )


def test_serve_a_domain_artifact_without_serving(pendulum_artifact, tmp_path):
    directory = pendulum_artifact[1]
    db = tmp_path / "cli.db"
    result = _serve(db, directory, "--simulate", "1")
    assert result.exit_code == 0, result.output
    assert "the pool's median, the default" in result.output
    assert "admin password" in result.output
    engine, sessions = open_database(str(db))
    assert len(export_tables(sessions)["participants"]) == 1
    engine.dispose()
    result = _serve(db, directory, "--seed", "3")
    assert result.exit_code == 1 and "another study config" in result.output


def test_serve_refuses_synthesis_on_a_domain_artifact(pendulum_artifact, tmp_path):
    result = _serve(tmp_path / "s.db", pendulum_artifact[1], "--synthesise")
    one_line_error(result, "--synthesise", "driving domain only")
    one_line_error(_serve(tmp_path / "t.db", tmp_path), "--domain", "not a richpref artifact")


def test_a_worker_process_serves_the_domain_artifact(pendulum_artifact, tmp_path, monkeypatch):
    from richpref.study.commands import SERVER_ENV, worker_app

    settings = {
        "db": str(tmp_path / "workers.db"),
        "artifacts": str(tmp_path),
        "domain_config": None,
        "feature_domain": str(pendulum_artifact[1]),
        "study_config": PENDULUM_STUDY.to_json(),
        "completion": {"code": None, "url": None},
        "allowed_hosts": ["127.0.0.1"],
        "cached_learners": 4,
    }
    monkeypatch.setenv(SERVER_ENV, json.dumps(settings))
    with TestClient(worker_app(), base_url="http://127.0.0.1") as client:
        meta = client.get("/api/meta").json()
    assert [f["name"] for f in meta["features"]][:2] == ["upright", "spin"]


def test_analyze_runs_on_a_pendulum_study(pendulum_artifact, tmp_path):
    """``study analyze`` on any domain: the database names its domain, which loads again."""
    db = tmp_path / "analyze.db"
    assert _serve(db, pendulum_artifact[1], "--simulate", "3").exit_code == 0
    out = tmp_path / "analysis"
    result = runner.invoke(
        app,
        [
            "study",
            "analyze",
            "--db",
            str(db),
            "--out",
            str(out),
            "--artifacts",
            str(pendulum_artifact[1].parent),
            "--include-simulated",
        ],
    )
    assert result.exit_code == 0, result.output
    assert not (pendulum_artifact[1].parent / "gymnasium-other").exists()
    betas = pd.read_csv(out / "betas.csv")
    assert len(betas) == 3 and (betas["comparison_answers"] == 3).all()
    assert np.isfinite(betas[["beta_c_comparison", "beta_c_rich", "beta_f"]]).all(axis=None)
    tables = export_tables(open_database(str(db))[1])
    names = {"upright", "spin", "effort", "jerk", "lean", "unknown"}
    assert set(tables["training"]["feature"].dropna()) <= names
    result = runner.invoke(app, ["study", "export", "--db", str(db), "--out", str(tmp_path / "x")])
    assert result.exit_code == 0, result.output


@pytest.mark.slow
def test_the_study_example_runs_a_study_end_to_end(monkeypatch, capsys):
    """examples/study.py, the study tutorial's script, at its tiny size."""
    import pathlib
    import runpy
    import sys

    examples = pathlib.Path(__file__).resolve().parents[2] / "examples"
    monkeypatch.setattr(sys, "argv", ["study.py", "--tiny"])
    monkeypatch.syspath_prepend(str(examples))
    runpy.run_path(str(examples / "study.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "4 participants finished" in out
    assert "{'participants': 4, 'training': 24, 'validation': 8, 'post': 4, 'protocols': 1}" in out
    assert "## Validation ratings (Table 1)" in out and "## β by maximum likelihood" in out

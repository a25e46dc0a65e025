"""The one Domain and its one artifact format: every builder's domain, old artifacts, seeds."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
from tests.fixtures.artifacts.legacy import DRIVING, GENERIC, HERE, PENDULUM_HORIZON

from richpref.domains import Domain, SeedStreams
from richpref.domains import artifact as artifacts
from richpref.domains.build import GENERIC_STREAMS, build_feature_domain
from richpref.domains.classic_control import PENDULUM
from richpref.domains.gymnasium_source import GymnasiumSource
from richpref.domains.seeds import name_key
from richpref.driving import artifact as driving_artifact
from richpref.driving.extension import DrivingExtension, driving_parts
from richpref.driving.pool import DRIVING_STREAMS, build_domain

COMMON = [f.name for f in dataclasses.fields(Domain) if f.name not in ("config", "source")]


def _equal(x, y, name: str) -> None:
    """Integer and boolean arrays bit for bit; floating ones to float32 rounding's reach.

    A build's floating-point arrays come from JAX's compiled optimiser, whose float32 results
    differ in the last bits between CPUs (the fixtures were written on an Intel Xeon; an AMD
    EPYC gives controls up to 3e-5 apart); everything discrete must still be equal.
    """
    x, y = np.asarray(x), np.asarray(y)
    if np.issubdtype(x.dtype, np.floating) or np.issubdtype(y.dtype, np.floating):
        np.testing.assert_allclose(x, y, rtol=1e-3, atol=1e-4, err_msg=name)
    else:
        np.testing.assert_array_equal(x, y, err_msg=name)


def _same(a: Domain, b: Domain) -> None:
    """Every field of two domains is equal (:func:`_equal`)."""
    assert a.config == b.config and a.kind == b.kind and a.feature_names == b.feature_names
    for name in COMMON:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            _equal(x, y, name)
        elif name == "extension" and x is not None:
            for key, value in x.arrays().items():
                _equal(value, y.arrays()[key], key)
        else:
            assert x == y, name


@pytest.fixture(scope="module")
def driving_today():
    return build_domain(DRIVING)


@pytest.fixture(scope="module")
def generic_today():
    source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=PENDULUM_HORIZON)
    return build_feature_domain(source, GENERIC)


def test_both_builders_return_the_one_domain(driving_today, generic_today):
    for domain, kind in ((driving_today, "driving"), (generic_today, "generic")):
        assert type(domain) is Domain and domain.kind == kind
    assert isinstance(driving_today.extension, DrivingExtension)
    assert driving_parts(driving_today) is driving_today.extension
    with pytest.raises(TypeError, match="driving domain"):
        driving_parts(generic_today)


def test_the_driving_source_rolls_out_both_splits_by_situation(driving_today):
    """The driving source's situations are the training environments, then the test ones."""
    d = driving_today
    parts = driving_parts(d)
    np.testing.assert_array_equal(d.train_situations, np.arange(len(parts.train)))
    np.testing.assert_array_equal(d.test_situations, len(parts.train) + np.arange(len(parts.test)))
    for s, situation in enumerate(d.test_situations):
        trajectory = d.source.rollout(int(situation), d.test_actions[0, s])
        np.testing.assert_array_equal(trajectory.observations[0, :4], parts.test.starts[s])
        phi = d.source.features(trajectory) / d.scale / d.norm
        np.testing.assert_allclose(phi, d.test_features[0, s], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", ["driving-v2", "feature-domain-v1"])
def test_an_artifact_of_the_earlier_formats_loads_as_today_builds_it(
    name, driving_today, generic_today, tmp_path
):
    """The artifacts richpref wrote before the one format load, equal to a build of today."""
    today = driving_today if name.startswith("driving") else generic_today
    loaded = artifacts.load(HERE / name)
    _same(loaded, today)
    assert artifacts.domain_key(loaded) == artifacts.domain_key(today)
    # saved again, it is this format's, and loads to the same domain
    again = artifacts.save(loaded, tmp_path / name)
    assert json.loads((again / artifacts.MANIFEST).read_text())["format"] == artifacts.FORMAT
    reloaded = artifacts.load(again)
    _same(reloaded, today)
    for name in COMMON:  # and saving it again in this format loses nothing, bit for bit
        x, y = getattr(loaded, name), getattr(reloaded, name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=name)


def test_the_hash_and_directory_of_a_driving_config_did_not_change():
    """A new layout renames no artifact: the hash covers the build's version, not the file's."""
    manifest = json.loads((HERE / "driving-v2" / artifacts.MANIFEST).read_text())
    assert driving_artifact.config_hash(DRIVING) == manifest["config_hash"]
    generic = json.loads((HERE / "feature-domain-v1" / artifacts.MANIFEST).read_text())
    assert artifacts.domain_hash(generic["source"], GENERIC) == generic["hash"]


def test_an_unknown_format_is_refused_on_one_line_that_says_how_to_rebuild(tmp_path):
    copy = shutil.copytree(HERE / "driving-v2", tmp_path / "copy")
    manifest = json.loads((copy / artifacts.MANIFEST).read_text())
    manifest["format"] = 1
    (copy / artifacts.MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(artifacts.ArtifactError) as error:
        artifacts.load(copy)
    message = str(error.value)
    assert "\n" not in message and "format 1" in message and "to rebuild" in message


def test_the_driving_loader_refuses_another_kind(tmp_path):
    with pytest.raises(artifacts.ArtifactError, match="not the driving domain"):
        driving_artifact.load(HERE / "feature-domain-v1")


def test_seeds_by_name_keep_the_positional_ones_and_never_shift():
    for positional in (DRIVING_STREAMS, GENERIC_STREAMS):
        streams = SeedStreams(7, positional=positional)
        words = np.random.SeedSequence(7).generate_state(len(positional))
        assert [streams[name] for name in positional] == [int(w) for w in words]
        # a new purpose is derived by its name: adding it (or another) shifts nothing
        more = SeedStreams(7, positional=positional)
        assert more["a new purpose"] == streams["a new purpose"]
        assert [more[name] for name in positional] == [int(w) for w in words]
    new = SeedStreams(7)
    expected = np.random.SeedSequence(7, spawn_key=(name_key("x"),)).generate_state(1)[0]
    assert new["x"] == int(expected) and new["x"] != new["y"]
    assert SeedStreams(8)["x"] != new["x"]
    with pytest.raises(ValueError, match="distinct"):
        SeedStreams(0, positional=("a", "a"))


def test_the_random_policys_features_are_in_the_regret_tables_units(generic_today):
    """Mean Phi / scale / norm of seeded uniform random sequences, situation by situation."""
    from richpref.domains.build import random_test_features

    domain = generic_today
    got = random_test_features(domain, 3, seed=4)
    rng = np.random.default_rng(4)
    low, high = domain.source.action_low, domain.source.action_high
    expected = []
    for situation in domain.test_situations:
        rows = [
            domain.source.features(
                domain.source.rollout(
                    int(situation), rng.uniform(low, high, (domain.source.horizon, low.size))
                )
            )
            for _ in range(3)
        ]
        expected.append(np.mean(rows, axis=0) / domain.scale / domain.norm)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert got.shape == domain.test_features.shape[1:]

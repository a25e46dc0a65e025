import dataclasses
import json

import numpy as np
import pytest

from richpref.driving import artifact
from richpref.driving.pool import DomainConfig

from .conftest import SMALL


@pytest.fixture(scope="module")
def saved(tmp_path_factory, domain):
    root = tmp_path_factory.mktemp("artifacts")
    directory = artifact.save(domain, root / "a")
    return domain, directory


@pytest.fixture(scope="module")
def domain(small_domain):
    return small_domain


def test_round_trip(saved):
    domain, directory = saved
    loaded = artifact.load(directory)
    assert loaded.config == domain.config
    for field in ("delta_phi", "hypotheses", "test_features", "query_pair", "scale"):
        np.testing.assert_array_equal(getattr(loaded, field), getattr(domain, field))
    np.testing.assert_array_equal(loaded.train.other_states, domain.train.other_states)
    assert list(loaded.test.kinds) == list(domain.test.kinds)
    assert loaded.norm == domain.norm
    manifest = artifact.read_manifest(directory)
    assert manifest["summary"]["num_queries"] == domain.delta_phi.shape[0]
    assert manifest["versions"]["numpy"] == np.__version__


def test_corruption_is_detected(saved, tmp_path):
    _, directory = saved
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / artifact.MANIFEST).write_text((directory / artifact.MANIFEST).read_text())
    data = bytearray((directory / artifact.ARRAYS).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (broken / artifact.ARRAYS).write_bytes(bytes(data))
    with pytest.raises(artifact.ArtifactError, match="SHA-256"):
        artifact.load(broken)
    (broken / artifact.MANIFEST).write_text("{not json")
    with pytest.raises(artifact.ArtifactError, match="corrupt"):
        artifact.load(broken)
    with pytest.raises(artifact.ArtifactError, match="not a richpref artifact"):
        artifact.load(tmp_path / "missing")


def test_other_format_is_refused(saved, tmp_path):
    _, directory = saved
    other = tmp_path / "other"
    other.mkdir()
    manifest = json.loads((directory / artifact.MANIFEST).read_text())
    manifest["format"] = 999
    (other / artifact.MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(artifact.ArtifactError, match="format"):
        artifact.load(other)


def test_config_hash_changes_with_config_and_round_trips():
    base = artifact.config_hash(SMALL)
    assert artifact.config_hash(dataclasses.replace(SMALL, seed=1)) != base
    assert artifact.config_hash(artifact.config_from_dict(artifact.config_to_dict(SMALL))) == base
    with pytest.raises(artifact.ArtifactError, match="invalid"):
        artifact.config_from_dict({"bogus": 1})


def test_load_or_build_reuses_and_rebuilds(tmp_path, domain, monkeypatch):
    import richpref.driving.artifact as module

    calls = []

    def fake_build(config, progress=None):
        calls.append(config)
        return dataclasses.replace(domain, config=config)

    monkeypatch.setattr(module, "build_domain", fake_build)
    first, path, built = artifact.load_or_build(SMALL, tmp_path)
    assert built and len(calls) == 1
    again, path2, built2 = artifact.load_or_build(SMALL, tmp_path)
    assert not built2 and path2 == path and len(calls) == 1
    np.testing.assert_array_equal(again.delta_phi, first.delta_phi)
    changed = dataclasses.replace(SMALL, seed=SMALL.seed + 1)
    _, path3, built3 = artifact.load_or_build(changed, tmp_path)
    assert built3 and path3 != path and len(calls) == 2
    assert isinstance(DomainConfig(), DomainConfig)

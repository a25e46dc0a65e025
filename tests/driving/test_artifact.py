import dataclasses
import json
from typing import Literal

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
    np.testing.assert_array_equal(
        loaded.extension.train.other_states, domain.extension.train.other_states
    )
    assert list(loaded.extension.test.kinds) == list(domain.extension.test.kinds)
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


def _edited_copy(directory, tmp_path, name, edit):
    """A copy of the artifact whose manifest ``edit`` changed (arrays untouched)."""
    target = tmp_path / name
    target.mkdir()
    (target / artifact.ARRAYS).write_bytes((directory / artifact.ARRAYS).read_bytes())
    manifest = json.loads((directory / artifact.MANIFEST).read_text())
    edit(manifest)
    (target / artifact.MANIFEST).write_text(json.dumps(manifest))
    return target


def test_an_edited_manifest_is_refused_like_edited_arrays(saved, tmp_path):
    _, directory = saved

    def set_seed(manifest):
        manifest["config"]["seed"] = 7

    def set_hash(manifest):
        manifest["hash"] = "0" * 64

    def set_size_and_hash(manifest):  # a consistent edit: only the arrays can tell
        manifest["config"]["num_hypotheses"] += 1
        config = artifact.config_from_dict(manifest["config"])
        manifest["hash"] = artifact.config_hash(config)

    def set_type(manifest):
        manifest["config"]["world"]["horizon"] = "5"

    def set_value(manifest):
        manifest["config"]["num_train_envs"] = 0

    def drop_hash(manifest):
        del manifest["arrays_sha256"]

    cases = {
        set_seed: "does not match its recorded config hash",
        set_hash: "does not match its recorded config hash",
        set_size_and_hash: "does not fit the arrays",
        set_type: "world.horizon must be an integer",
        set_value: "num_train_envs must be a positive integer",
        drop_hash: "lacks arrays_sha256",
    }
    for edit, message in cases.items():
        edited = _edited_copy(directory, tmp_path, edit.__name__, edit)
        with pytest.raises(artifact.ArtifactError, match=message) as error:
            artifact.load(edited)
        assert "\n" not in str(error.value) and "rebuild" in str(error.value)


def test_an_artifact_directory_must_hold_its_own_config(saved, tmp_path):
    domain, directory = saved
    changed = dataclasses.replace(domain.config, seed=domain.config.seed + 1)

    def set_seed(manifest):  # consistent edit of config, hash and seed ...
        manifest["config"] = artifact.config_to_dict(changed)
        manifest["hash"] = artifact.config_hash(changed)
        manifest["seed"] = changed.seed

    # ... in the directory keyed by the original config's hash: refused by its name
    keyed = artifact.artifact_dir(domain.config, tmp_path).name
    edited = _edited_copy(directory, tmp_path, keyed, set_seed)
    with pytest.raises(artifact.ArtifactError, match="directory's name"):
        artifact.load(edited)

    def set_recorded_seed(manifest):
        manifest["seed"] = 99

    edited = _edited_copy(directory, tmp_path, "recorded-seed", set_recorded_seed)
    with pytest.raises(artifact.ArtifactError, match="recorded seed 99"):
        artifact.load(edited)
    loaded = artifact.load(_edited_copy(directory, tmp_path, "unchanged", lambda m: None))
    assert loaded.config == domain.config


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"seed": "x"}, r'seed must be an integer, got "x" \(a string\)'),
        ({"num_train_envs": True}, r"num_train_envs must be an integer, got true \(a boolean\)"),
        ({"num_hypotheses": 20.0}, "num_hypotheses must be an integer, got 20.0"),
        ({"min_delta_norm": "0.1"}, "min_delta_norm must be a number"),
        ({"hypotheses": 1}, "hypotheses must be"),
        ({"world": {"dt": None}}, "world.dt must be a number, got null"),
        ({"world": {"horizon": 5.0}}, "world.horizon must be an integer"),
        ({"world": {"fences": [0.3]}}, r"world.fences must be a list of 2 numbers, got \[0.3\]"),
        ({"world": {"fences": [0.3, "a"]}}, r"world.fences\[1\] must be a number"),
        ({"world": {"lane_centers": 0.1}}, "world.lane_centers must be a list of numbers"),
        ({"world": []}, "world must be a JSON object"),
        ({"optimizer": {"iterations": False}}, "optimizer.iterations must be an integer"),
        ({"optimizer": {"steps": 3}}, "unknown field optimizer.steps; the fields of optimizer"),
        ({"bogus": 1}, "unknown field bogus; the fields are num_train_envs, .*optimizer"),
    ],
)
def test_config_fields_are_checked_by_type(data, message):
    with pytest.raises(artifact.ArtifactError, match=message) as error:
        artifact.config_from_dict(data)
    assert "\n" not in str(error.value)


def test_config_types_that_are_accepted():
    config = artifact.config_from_dict(
        {
            "min_delta_norm": 1,  # an int for a float: kept as it is (the hash stays the same)
            "world": {"fences": [-1, 1], "lane_centers": [-0.1, 0.1], "start_speed": (0, 1.5)},
            "optimizer": {"iterations": 3},
        }
    )
    assert config.min_delta_norm == 1 and isinstance(config.min_delta_norm, int)
    assert config.world.fences == (-1, 1) and config.world.lane_centers == (-0.1, 0.1)
    assert config.world.start_speed == (0, 1.5) and config.optimizer.iterations == 3
    assert artifact.config_hash(artifact.config_from_dict({"min_delta_norm": 1})) == (
        artifact.config_hash(DomainConfig(min_delta_norm=1))
    )


@dataclasses.dataclass(frozen=True)
class _Typed:
    mode: Literal["unit", "clip"] = "unit"
    pair: tuple[int, float] = (1, 2.0)
    limit: float | None = None


def test_literal_tuple_and_optional_fields():
    # DomainConfig's string choices may become Literal types: the checker knows them.
    check = artifact._dataclass_from_dict
    assert check(_Typed, {"mode": "clip", "pair": [3, 4], "limit": None}, "") == _Typed(
        "clip", (3, 4), None
    )
    assert check(_Typed, {"limit": 2}, "").limit == 2
    with pytest.raises(artifact.ArtifactError, match='mode must be one of "unit", "clip"'):
        check(_Typed, {"mode": "max"}, "")
    with pytest.raises(artifact.ArtifactError, match="mode must be one of"):
        check(_Typed, {"mode": 1}, "")
    with pytest.raises(artifact.ArtifactError, match=r"pair\[0\] must be an integer"):
        check(_Typed, {"pair": [1.5, 2]}, "")
    with pytest.raises(artifact.ArtifactError, match="limit must be a number or null"):
        check(_Typed, {"limit": "no"}, "")


def test_read_config_names_the_file_and_the_field(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"world": {"dt": "fast"}}))
    with pytest.raises(artifact.ArtifactError, match=r"c\.json: .*world\.dt must be a number"):
        artifact.read_config(path)

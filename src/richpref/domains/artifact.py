"""Saving and loading a built :class:`~richpref.domains.FeatureDomain` as a versioned artifact.

The driving artifact's format (:mod:`richpref.driving.artifact`) for any domain: a directory
``<kind>-<hash>`` holding ``arrays.npz`` (every array of the domain) and ``manifest.json``
(the format version, the source's description, the build config, the hash of both, the
SHA-256 of ``arrays.npz`` and library versions). A source is rebuilt from its description, so
it must have one: :class:`~richpref.domains.GymnasiumSource` describes itself by its
environment id, horizon and feature set's ``module:attribute``. :func:`load_or_build` keys the
directory by the hash: an unchanged source and config are loaded, a changed one is built.
Writes go to a temporary directory renamed into place: an interrupted build leaves nothing.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import json
import os
import platform
from pathlib import Path

import numpy as np

from richpref import __version__
from richpref.domains.build import (
    CEMConfig,
    FeatureDomain,
    FeatureDomainConfig,
    Progress,
    build_feature_domain,
)
from richpref.domains.gymnasium_source import GymnasiumSource, load_feature_set
from richpref.errors import DomainArtifactError
from richpref.paths import atomic_directory

FORMAT_VERSION = 1
"""Bump when the arrays or the code that builds them change (part of every hash)."""
KIND = "feature-domain"
MANIFEST = "manifest.json"
ARRAYS = "arrays.npz"
ARRAY_NAMES = (
    "scale",
    "hypotheses",
    "truths",
    "plausible",
    "train_situations",
    "test_situations",
    "train_actions",
    "train_features",
    "query_env",
    "query_pair",
    "delta_phi",
    "delta_norm",
    "test_features",
    "test_actions",
)


# DomainArtifactError: defined in richpref.errors (the one error root), re-exported here.


def _code_hash(function) -> str | None:
    """16 hex digits of the SHA-256 of ``function``'s source text (None when it has none)."""
    try:
        text = inspect.getsource(function)
    except (OSError, TypeError):
        return None
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def describe_source(source) -> dict:
    """The JSON description a source is rebuilt from (part of the artifact's hash).

    A :class:`~richpref.domains.GymnasiumSource` is described by its environment id, horizon,
    ``make`` arguments, its feature set's ``module:attribute`` and a hash of the feature
    function's code (so an edited feature function builds a new artifact). Any other source
    describes itself: ``describe()`` returns ``{"factory": "module:callable", "kwargs":
    {...}}``, the callable that makes it again from those JSON arguments.

    Raises:
        DomainArtifactError: for a source without a description (a feature set without a
            ``spec``, a source without ``describe()`` or whose description has no factory).
    """
    if isinstance(source, GymnasiumSource):
        if source.feature_set.spec is None:
            raise DomainArtifactError(
                "the feature set has no spec: give FeatureSet(spec='module:attribute') (or "
                "load it with load_feature_set) so the artifact can rebuild it."
            )
        return {
            "kind": "gymnasium",
            "env_id": source.env_id,
            "features": source.feature_set.spec,
            "features_code": _code_hash(source.feature_set.function),
            "horizon": source.horizon,
            "make_kwargs": source.make_kwargs,
        }
    describe = getattr(source, "describe", None)
    described = describe() if callable(describe) else None
    if not isinstance(described, dict) or not isinstance(described.get("factory"), str):
        raise DomainArtifactError(
            f"a {type(source).__name__} cannot be saved: give it describe() returning "
            '{"factory": "module:callable", "kwargs": {...}} (what makes it again), or use a '
            "GymnasiumSource."
        )
    return {
        "kind": "factory",
        "factory": described["factory"],
        "kwargs": dict(described.get("kwargs") or {}),
        "code": _code_hash(type(source)),
    }


def source_from_description(description: dict):
    """The source :func:`describe_source` described.

    Raises:
        DomainArtifactError: for an unknown kind, or a source or feature set that cannot be
            made again.
    """
    kind = description.get("kind") if isinstance(description, dict) else None
    try:
        if kind == "gymnasium":
            return GymnasiumSource(
                description["env_id"],
                load_feature_set(description["features"]),
                horizon=int(description["horizon"]),
                make_kwargs=description.get("make_kwargs") or {},
            )
        if kind == "factory":
            module_name, _, attribute = description["factory"].partition(":")
            factory = getattr(importlib.import_module(module_name), attribute)
            return factory(**description["kwargs"])
    except (KeyError, ValueError, ImportError, AttributeError, TypeError) as error:
        raise DomainArtifactError(f"cannot rebuild the domain's source: {error}") from None
    raise DomainArtifactError(f"unknown domain source {description!r}.")


def config_to_dict(config: FeatureDomainConfig) -> dict:
    """The config as plain JSON data."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def config_from_dict(data: dict) -> FeatureDomainConfig:
    """Inverse of :func:`config_to_dict`; missing fields keep their defaults.

    Raises:
        DomainArtifactError: naming an unknown field or an invalid value.
    """
    if not isinstance(data, dict):
        raise DomainArtifactError(f"a domain config must be a JSON object, got {data!r}.")
    fields = {f.name for f in dataclasses.fields(FeatureDomainConfig)}
    unknown = sorted(set(data) - fields)
    if unknown:
        raise DomainArtifactError(
            f"unknown domain config field(s) {', '.join(unknown)}; "
            f"known: {', '.join(sorted(fields))}."
        )
    values = dict(data)
    try:
        if "cem" in values:
            cem = values["cem"]
            if not isinstance(cem, dict):
                raise DomainArtifactError("cem must be a JSON object of CEMConfig fields.")
            values["cem"] = CEMConfig(**cem)
        return FeatureDomainConfig(**values)
    except TypeError as error:
        raise DomainArtifactError(f"invalid domain config: {error}") from None
    except ValueError as error:
        raise DomainArtifactError(f"invalid domain config: {error}") from None


def domain_hash(description: dict, config: FeatureDomainConfig) -> str:
    """16 hex digits of the SHA-256 of the source, the config and the format version."""
    text = json.dumps(
        {"source": description, "config": config_to_dict(config), "format": FORMAT_VERSION},
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def artifact_dir(source, config: FeatureDomainConfig, root: str | os.PathLike) -> Path:
    """Where :func:`load_or_build` keeps the artifact of ``source`` and ``config``."""
    description = describe_source(source)
    return Path(root) / f"{description['kind']}-{domain_hash(description, config)}"


def _file_hash(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _versions() -> dict[str, str]:
    versions = {"richpref": __version__, "numpy": np.__version__}
    versions["python"] = platform.python_version()
    try:
        import gymnasium

        versions["gymnasium"] = gymnasium.__version__
    except ImportError:  # pragma: no cover - the source needs it
        pass
    return versions


def save(domain: FeatureDomain, directory: str | os.PathLike) -> Path:
    """Writes ``domain`` to ``directory`` (atomically: a temporary directory renamed).

    Raises:
        DomainArtifactError: when the source cannot be described.
        FileExistsError: when ``directory`` exists already.
    """
    directory = Path(directory)
    description = describe_source(domain.source)
    with atomic_directory(directory) as temporary:
        arrays = temporary / ARRAYS
        np.savez_compressed(arrays, **{name: getattr(domain, name) for name in ARRAY_NAMES})
        manifest = {
            "format_version": FORMAT_VERSION,
            "kind": KIND,
            "source": description,
            "config": config_to_dict(domain.config),
            "hash": domain_hash(description, domain.config),
            "arrays_sha256": _file_hash(arrays),
            "feature_names": list(domain.feature_names),
            "versions": _versions(),
        }
        (temporary / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return directory


def read_manifest(directory: str | os.PathLike) -> dict:
    """The manifest of a domain artifact.

    Raises:
        DomainArtifactError: when there is none, or it is not a domain artifact's.
    """
    path = Path(directory) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DomainArtifactError(
            f"{directory} is not an artifact: it has no {MANIFEST}."
        ) from None
    except (OSError, json.JSONDecodeError) as error:
        raise DomainArtifactError(f"cannot read {path}: {error}") from None
    if not isinstance(manifest, dict) or manifest.get("kind") != KIND:
        raise DomainArtifactError(f"{directory} is not a {KIND} artifact.")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise DomainArtifactError(
            f"{directory} has format version {manifest.get('format_version')}; this richpref "
            f"reads {FORMAT_VERSION}: rebuild it (richpref pool build)."
        )
    return manifest


def is_domain_artifact(directory: str | os.PathLike) -> bool:
    """Whether ``directory`` holds a domain artifact (not a driving one)."""
    try:
        read_manifest(directory)
    except DomainArtifactError:
        return False
    return True


def load(directory: str | os.PathLike, *, verify: bool = True) -> FeatureDomain:
    """Reads a domain artifact, checking its arrays' SHA-256 unless ``verify`` is False.

    Raises:
        DomainArtifactError: for a missing, corrupt or mismatched artifact.
    """
    directory = Path(directory)
    manifest = read_manifest(directory)
    arrays = directory / ARRAYS
    if not arrays.exists():
        raise DomainArtifactError(f"{directory} has no {ARRAYS}.")
    if verify and _file_hash(arrays) != manifest.get("arrays_sha256"):
        raise DomainArtifactError(f"{arrays} does not match its manifest's SHA-256: rebuild it.")
    config = config_from_dict(manifest["config"])
    source = source_from_description(manifest["source"])
    if domain_hash(describe_source(source), config) != manifest.get("hash"):
        raise DomainArtifactError(
            f"{directory} was built from another version of its source or features (their "
            "code changed since): rebuild it (richpref pool build)."
        )
    if list(source.feature_names) != manifest.get("feature_names"):
        raise DomainArtifactError(
            f"{directory} was built with features {manifest.get('feature_names')}; "
            f"{manifest['source']['features']} now has {list(source.feature_names)}."
        )
    with np.load(arrays) as data:
        missing = [name for name in ARRAY_NAMES if name not in data]
        if missing:
            raise DomainArtifactError(f"{arrays} lacks {', '.join(missing)}.")
        values = {name: data[name] for name in ARRAY_NAMES}
    return FeatureDomain(config=config, source=source, **values)


def load_or_build(
    source, config: FeatureDomainConfig, root: str | os.PathLike, progress: Progress | None = None
) -> tuple[FeatureDomain, Path, bool]:
    """Loads the artifact of ``source`` and ``config`` under ``root``, building it if missing.

    Returns:
        ``(domain, directory, built)``.
    """
    directory = artifact_dir(source, config, root)
    if directory.exists():
        return load(directory), directory, False
    domain = build_feature_domain(source, config, progress)
    return domain, save(domain, directory), True

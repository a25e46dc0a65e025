"""Saving and loading any built :class:`~richpref.domains.Domain`: the one artifact format.

An artifact is a directory holding ``arrays.npz`` (every array of the domain, its
extension's under ``ext.``) and ``manifest.json``: the format version, the domain's
**recipe** (what builds it and rebuilds it from its arrays: :class:`Recipe`), the build
config, the source's description where the recipe needs one, the hash that keys it, the seed,
the SHA-256 of ``arrays.npz``, the feature names, library versions and the sizes. One
:func:`save`, one :func:`load` and one :func:`read_manifest` serve every domain:

* the **generic recipe** (:data:`GENERIC`, any
  :class:`~richpref.domains.protocol.TrajectorySource` built by
  :func:`~richpref.domains.build.build_feature_domain`): the source is rebuilt from its
  description, so it must have one (:func:`describe_source`); the directory is
  ``<gymnasium|factory>-<hash>``;
* the **driving recipe** (``richpref.driving.artifact.RECIPE``): the config is the
  :class:`~richpref.driving.pool.DomainConfig`, the directory ``driving-<hash>``.

A recipe's hash covers its own build version (bumped when the arrays or the code that builds
them change), not this file format's, so a new layout never renames an artifact.
:func:`build_or_load` keys the directory by the hash: an unchanged config is loaded, a changed
one is built. Writes go to a temporary directory that is renamed into place, so an
interrupted build leaves nothing half-written.

Earlier formats still load: the driving artifacts of format 2 (``"kind": "richpref.driving"``)
and the domain artifacts of format version 1 (``"kind": "feature-domain"``), as they were
written before the two were one (``tests/fixtures/artifacts`` keeps one of each). Anything else
is refused with one line that says how to rebuild.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import json
import os
import platform
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from richpref import __version__
from richpref.domains.build import (
    CEMConfig,
    FeatureDomainConfig,
    Progress,
    build_feature_domain,
)
from richpref.domains.domain import Domain
from richpref.domains.gymnasium_source import GymnasiumSource, load_feature_set
from richpref.errors import ArtifactError, DomainArtifactError
from richpref.paths import atomic_directory

FORMAT = 3
"""The file layout's version (the manifest's ``format``)."""
KIND = "richpref.domain"
GENERIC_VERSION = 1
"""The generic build's version (in its hash; it was the generic artifact's format version)."""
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
"""The arrays every domain stores (besides ``norm``, ``difference_scale`` and ``ext.*``)."""
_HASHED_NAME = re.compile(r"([a-z]+)-[0-9a-f]{16}")

# ArtifactError and DomainArtifactError: defined in richpref.errors (the one error root).


class Recipe(Protocol):
    """What builds one kind of domain, keys its artifact and makes it again from its arrays.

    Attributes:
        spec: ``"module:attribute"`` where the recipe lives (stored in the manifest, so that
            :func:`load` finds it).
        version: the build's version, part of every hash: bump it when the arrays or the
            code that builds them change.
    """

    spec: str
    version: int

    def config_to_dict(self, config: Any) -> dict:
        """The build config as plain JSON data."""

    def config_from_dict(self, data: dict) -> Any:
        """Inverse of :meth:`config_to_dict`, every field checked (raises ArtifactError)."""

    def describe(self, domain_or_source: Any) -> dict | None:
        """The source's JSON description (None where the config alone rebuilds it)."""

    def hash(self, config: Any, description: dict | None) -> str:
        """The hex digest that keys the artifact (its first 16 digits name the directory)."""

    def prefix(self, description: dict | None) -> str:
        """The directory name's prefix, e.g. ``"driving"``."""

    def build(self, config: Any, source: Any, progress: Progress | None) -> Domain:
        """Builds the domain."""

    def assemble(self, config: Any, description: dict | None, arrays: dict) -> Domain:
        """The domain of stored arrays (raises ArtifactError when they do not fit)."""

    def libraries(self, description: dict | None) -> tuple[str, ...]:
        """The libraries the build depends on, whose versions the manifest records."""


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
        {"source": description, "config": config_to_dict(config), "format": GENERIC_VERSION},
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class GenericRecipe:
    """The recipe of :func:`~richpref.domains.build.build_feature_domain` (module docstring)."""

    spec = "richpref.domains.artifact:GENERIC"
    version = GENERIC_VERSION

    def config_to_dict(self, config: FeatureDomainConfig) -> dict:
        """:meth:`Recipe.config_to_dict`."""
        return config_to_dict(config)

    def config_from_dict(self, data: dict) -> FeatureDomainConfig:
        """:meth:`Recipe.config_from_dict`."""
        return config_from_dict(data)

    def describe(self, domain_or_source) -> dict:
        """:meth:`Recipe.describe`."""
        return describe_source(getattr(domain_or_source, "source", domain_or_source))

    def hash(self, config: FeatureDomainConfig, description: dict | None) -> str:
        """:meth:`Recipe.hash`."""
        return domain_hash(description, config)

    def prefix(self, description: dict | None) -> str:
        """:meth:`Recipe.prefix`."""
        return description["kind"]

    def build(self, config: FeatureDomainConfig, source, progress: Progress | None) -> Domain:
        """:meth:`Recipe.build`."""
        return build_feature_domain(source, config, progress)

    def assemble(self, config: FeatureDomainConfig, description: dict | None, arrays: dict):
        """:meth:`Recipe.assemble`."""
        source = source_from_description(description)
        missing = [name for name in ARRAY_NAMES if name not in arrays]
        if missing:
            raise DomainArtifactError(f"the arrays lack {', '.join(missing)}.")
        return Domain(config=config, source=source, **{n: arrays[n] for n in ARRAY_NAMES})

    def libraries(self, description: dict | None) -> tuple[str, ...]:
        """:meth:`Recipe.libraries`: Gymnasium for a Gymnasium source."""
        return ("gymnasium",) if (description or {}).get("kind") == "gymnasium" else ()


GENERIC = GenericRecipe()
"""The generic domain's recipe."""


def recipe_of(domain: Domain) -> Recipe:
    """The recipe that built ``domain`` (its extension's, or :data:`GENERIC`)."""
    spec = getattr(domain.extension, "recipe", None)
    return GENERIC if spec is None else _recipe(spec)


def _recipe(spec: str) -> Recipe:
    """The recipe at ``"module:attribute"``.

    Raises:
        ArtifactError: when there is none there.
    """
    module_name, _, attribute = spec.partition(":")
    try:
        recipe = getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError, ValueError) as error:
        raise ArtifactError(f"the artifact's recipe {spec!r} cannot be loaded: {error}") from None
    return recipe


def domain_key(domain: Domain) -> str:
    """The hash that keys ``domain``'s artifact (part of every experiment task's key)."""
    recipe = recipe_of(domain)
    return recipe.hash(domain.config, recipe.describe(domain))


def artifact_dir(source, config: FeatureDomainConfig, root: str | os.PathLike) -> Path:
    """Where :func:`load_or_build` keeps the artifact of ``source`` and ``config``."""
    return recipe_dir(GENERIC, config, source, root)


def recipe_dir(recipe: Recipe, config, source, root: str | os.PathLike) -> Path:
    """Where :func:`build_or_load` keeps the artifact of ``recipe``, ``config``, ``source``."""
    description = recipe.describe(source)
    return Path(root) / f"{recipe.prefix(description)}-{recipe.hash(config, description)[:16]}"


def _file_hash(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _versions(libraries: tuple[str, ...]) -> dict[str, str]:
    versions = {
        "richpref": __version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    for name in libraries:
        versions[name] = str(getattr(importlib.import_module(name), "__version__", "unknown"))
    return versions


def artifact_kind(directory: str | os.PathLike) -> str:
    """The kind of domain an artifact holds (``"driving"``, ``"generic"``).

    Raises:
        ArtifactError: when ``directory`` holds no artifact this richpref reads.
    """
    return str(read_manifest(directory)["domain_kind"])


def _arrays(domain: Domain) -> dict[str, np.ndarray]:
    out = {name: getattr(domain, name) for name in ARRAY_NAMES}
    out["norm"] = np.array(domain.norm)
    if domain.difference_scale is not None:
        out["difference_scale"] = domain.difference_scale
    if domain.extension is not None:
        out |= {f"ext.{k}": v for k, v in domain.extension.arrays().items()}
    return out


def save(domain: Domain, directory: str | os.PathLike) -> Path:
    """Writes ``domain`` to ``directory`` atomically (a temporary directory renamed).

    Raises:
        ArtifactError: when the domain's source cannot be described.
        FileExistsError: when ``directory`` exists already.
    """
    directory = Path(directory)
    recipe = recipe_of(domain)
    description = recipe.describe(domain)
    with atomic_directory(directory) as temporary:
        arrays = temporary / ARRAYS
        np.savez(arrays, **_arrays(domain))
        manifest = {
            "format": FORMAT,
            "kind": KIND,
            "recipe": recipe.spec,
            "domain_kind": domain.kind,
            "source": description,
            "config": recipe.config_to_dict(domain.config),
            "hash": recipe.hash(domain.config, description),
            "seed": domain.config.seed,
            "arrays_sha256": _file_hash(arrays),
            "feature_names": list(domain.feature_names),
            "versions": _versions(recipe.libraries(description)),
            "summary": domain.summary(),
        }
        (temporary / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return directory


def read_manifest(directory: str | os.PathLike) -> dict:
    """The manifest of an artifact, in this format's shape (an earlier format's translated).

    Raises:
        ArtifactError: when there is none, it is corrupt, or of a format this richpref does
            not read.
    """
    path = Path(directory) / MANIFEST
    rebuild = f"delete {directory} to rebuild it"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise ArtifactError(f"{path} not found: {directory} is not a richpref artifact.") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ArtifactError(f"{path} is corrupt ({error}); {rebuild}.") from None
    if not isinstance(manifest, dict):
        raise ArtifactError(f"{path} is corrupt (not a JSON object); {rebuild}.")
    kind = manifest.get("kind")
    if kind == KIND and manifest.get("format") == FORMAT:
        return manifest
    legacy = _LEGACY.get((kind, manifest.get("format", manifest.get("format_version"))))
    if legacy is not None:
        return legacy(manifest)
    found = manifest.get("format", manifest.get("format_version"))
    raise ArtifactError(
        f"{directory} holds format {found!r} of {kind!r}; this richpref reads format {FORMAT} "
        f"of {KIND!r} (and the earlier driving and domain formats): {rebuild}."
    )


def _legacy_driving(manifest: dict) -> dict:
    """A format-2 driving manifest in this format's shape."""
    return manifest | {
        "recipe": "richpref.driving.artifact:RECIPE",
        "domain_kind": "driving",
        "source": None,
        "hash": manifest.get("config_hash"),
        "renamed": {"train_controls": "train_actions", "test_controls": "test_actions"},
        "prefixed": ("train.", "test."),
    }


def _legacy_generic(manifest: dict) -> dict:
    """A format-version-1 domain manifest in this format's shape."""
    return manifest | {"recipe": GENERIC.spec, "domain_kind": "generic"}


_LEGACY: dict[tuple[object, object], Callable[[dict], dict]] = {
    ("richpref.driving", 2): _legacy_driving,
    ("feature-domain", 1): _legacy_generic,
}


def is_artifact(directory: str | os.PathLike) -> bool:
    """Whether ``directory`` holds an artifact this richpref reads."""
    try:
        read_manifest(directory)
    except ArtifactError:
        return False
    return True


def load(directory: str | os.PathLike, *, verify: bool = True) -> Domain:
    """Loads an artifact of any domain (written by :func:`save`, or an earlier format).

    The manifest's config is checked like a config file, then against the hash the manifest
    records (which also covers the source's code), against the directory's name where it is
    one of :func:`recipe_dir`'s (``<prefix>-<hash>``), against the recorded seed, and by the
    recipe against the arrays' shapes: an edited config is refused like edited arrays.

    Args:
        directory: the artifact directory.
        verify: check the arrays' SHA-256 against the manifest.

    Raises:
        ArtifactError: for a missing, corrupt or inconsistent artifact, saying how to rebuild.
    """
    directory = Path(directory)
    manifest = read_manifest(directory)
    rebuild = f"delete {directory} to rebuild it"
    edited = f"(corrupt or edited); {rebuild}"
    missing = [key for key in ("config", "hash", "arrays_sha256") if key not in manifest]
    if missing:
        raise ArtifactError(f"{directory / MANIFEST} lacks {', '.join(missing)}; {rebuild}.")
    arrays_path = directory / ARRAYS
    if not arrays_path.exists():
        raise ArtifactError(f"{arrays_path} is missing; {rebuild}.")
    if verify and _file_hash(arrays_path) != manifest["arrays_sha256"]:
        raise ArtifactError(
            f"{arrays_path} does not match its manifest's SHA-256 (corrupt or edited); {rebuild}."
        )
    recipe = _recipe(manifest["recipe"])
    try:
        config = recipe.config_from_dict(manifest["config"])
    except ArtifactError as error:
        raise ArtifactError(f"{directory / MANIFEST}: {error} {edited}.") from None
    description = manifest.get("source")
    digest = recipe.hash(config, description)
    if digest != manifest["hash"]:
        raise ArtifactError(
            f"{directory / MANIFEST}: the config does not match its recorded hash {edited}."
        )
    name = _HASHED_NAME.fullmatch(directory.resolve().name)
    if name and name.group(1) == recipe.prefix(description) and name.group(0)[-16:] != digest[:16]:
        raise ArtifactError(
            f"{directory / MANIFEST}: the config's hash {digest[:16]} is not the one in the "
            f"directory's name {edited}."
        )
    if manifest.get("seed", config.seed) != config.seed:
        raise ArtifactError(
            f"{directory / MANIFEST}: the recorded seed {manifest['seed']!r} is not the config's "
            f"{config.seed} {edited}."
        )
    try:
        with np.load(arrays_path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError) as error:
        raise ArtifactError(f"{arrays_path} cannot be read ({error}); {rebuild}.") from None
    for old, new in manifest.get("renamed", {}).items():
        if old in arrays:
            arrays[new] = arrays.pop(old)
    for prefix in manifest.get("prefixed", ()):
        arrays |= {f"ext.{k}": arrays.pop(k) for k in list(arrays) if k.startswith(prefix)}
    try:
        domain = recipe.assemble(config, description, arrays)
    except (TypeError, KeyError) as error:
        raise ArtifactError(
            f"{arrays_path} has unexpected contents ({error}); {rebuild}."
        ) from None
    except ArtifactError as error:
        raise ArtifactError(f"{directory}: {error} {edited}.") from None
    if description is not None and recipe.hash(config, recipe.describe(domain)) != digest:
        raise ArtifactError(
            f"{directory} was built from another version of its source or features (their "
            f"code changed since): {rebuild}."
        )
    names = manifest.get("feature_names")
    if names is not None and list(domain.feature_names) != names:
        raise ArtifactError(
            f"{directory} was built with features {names}; its source now has "
            f"{list(domain.feature_names)}: {rebuild}."
        )
    return domain


def build_or_load(
    recipe: Recipe,
    config,
    source,
    root: str | os.PathLike,
    progress: Progress | None = None,
) -> tuple[Domain, Path, bool]:
    """The artifact of ``recipe``, ``config`` and ``source`` under ``root``, built if missing.

    A built domain is saved there; a directory another process completed first is loaded.

    Returns:
        ``(domain, directory, built)``; ``built`` says whether it was built now.
    """
    directory = recipe_dir(recipe, config, source, root)
    if directory.exists():
        return load(directory), directory, False
    domain = recipe.build(config, source, progress)
    try:
        save(domain, directory)
    except FileExistsError:  # built concurrently by another process: use theirs
        return load(directory), directory, False
    return domain, directory, True


def load_or_build(
    source, config: FeatureDomainConfig, root: str | os.PathLike, progress: Progress | None = None
) -> tuple[Domain, Path, bool]:
    """:func:`build_or_load` for a generic domain: the artifact of ``source`` and ``config``.

    Returns:
        ``(domain, directory, built)``.
    """
    return build_or_load(GENERIC, config, source, root, progress)

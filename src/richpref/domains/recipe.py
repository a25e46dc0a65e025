"""Recipes: what builds each kind of domain, keys its artifact and makes it again.

The one artifact format (:mod:`richpref.domains.artifact`) asks a domain's :class:`Recipe`
for everything that differs between kinds of domain: the build config's JSON form, the
source's description, the hash that keys the artifact, the build, and the domain of stored
arrays. :data:`GENERIC` is the recipe of :func:`~richpref.domains.build.build_feature_domain`
for any :class:`~richpref.domains.protocol.TrajectorySource` that can describe itself (a
:class:`~richpref.domains.GymnasiumSource`, or a source with ``describe()``); the driving
domain's is ``richpref.driving.artifact.RECIPE``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import json
from typing import Any, Protocol

from richpref.domains.build import (
    CEMConfig,
    FeatureDomainConfig,
    Progress,
    build_feature_domain,
)
from richpref.domains.domain import Domain
from richpref.domains.gymnasium_source import GymnasiumSource, load_feature_set
from richpref.errors import DomainArtifactError, SourceImportError

GENERIC_VERSION = 1
"""The generic build's version (in its hash; it was the generic artifact's format version)."""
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
            try:
                module = importlib.import_module(module_name)
            except ImportError as error:
                raise SourceImportError(
                    f"cannot import its source's module {module_name!r} ({error}): run from "
                    "the folder that holds it, or add that folder to PYTHONPATH."
                ) from None
            factory = getattr(module, attribute)
            source = factory(**description["kwargs"])
            if not callable(getattr(source, "describe", None)):  # made by name: say so
                made = {"factory": description["factory"], "kwargs": description["kwargs"]}
                source.describe = lambda: made
            return source
    except SourceImportError:
        raise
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

    spec = "richpref.domains.recipe:GENERIC"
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

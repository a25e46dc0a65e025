"""The driving domain's recipe for the one artifact format, and its config files.

The format, :func:`save` and :func:`load` are :mod:`richpref.domains.artifact`'s, for every
domain; this module is the driving domain's extension point there (:data:`RECIPE`): its
config, checked field by field by type (:func:`config_from_dict`, :func:`read_config`), the
config's hash that keys its artifact (``driving-<hash>``; :func:`load_or_build` loads an
unchanged config's artifact instead of rebuilding it), and the check of stored arrays against
the config's sizes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import types
import typing
from pathlib import Path

from richpref.domains import artifact as artifacts
from richpref.domains.artifact import ARRAYS, MANIFEST, read_manifest  # re-exported
from richpref.domains.domain import Domain
from richpref.driving.extension import DrivingExtension, assemble, driving_parts
from richpref.driving.pool import DomainConfig, Progress, build_domain
from richpref.errors import ArtifactError

BUILD_VERSION = 2
"""Bump when the arrays or the code that builds them change (part of every config hash; it
was the driving artifact's format version, and keeps its value so no artifact is renamed)."""


# ArtifactError: defined in richpref.errors (the one error root), re-exported here.


def config_to_dict(config: DomainConfig) -> dict:
    """The config as plain JSON-able data (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def config_from_dict(data: dict) -> DomainConfig:
    """Inverse of :func:`config_to_dict`, checking every field's type and value.

    Each value must have its field's type (``typing.get_type_hints`` of the dataclass): an
    ``int`` field refuses booleans and floats, a ``float`` field accepts integers (kept as
    they are, so the config's hash does not change), a ``tuple`` field takes a list of
    numbers of the right length, a ``Literal`` field one of its values; ``world`` and
    ``optimizer`` are checked the same way. Missing fields keep their defaults.

    Raises:
        ArtifactError: when a field is unknown, has the wrong type or an invalid value, naming
            the field (``world.dt``) and what it expects.
    """
    try:
        return _dataclass_from_dict(DomainConfig, data, "")
    except ArtifactError:
        raise
    except (TypeError, ValueError) as error:  # values the dataclasses themselves reject
        raise ArtifactError(f"invalid driving config: {error}") from None


def _dataclass_from_dict(cls: type, data: object, where: str):
    """An instance of the dataclass ``cls`` from JSON data, every field type-checked."""
    if not isinstance(data, dict):
        name = where.rstrip(".") or "the config"
        raise ArtifactError(
            f"invalid driving config: {name} must be a JSON object, got {_shown(data)}."
        )
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = [key for key in data if key not in names]
    if unknown:
        fields = ", ".join(f"{where}{key}" for key in unknown)
        plural = "s" if len(unknown) > 1 else ""
        of = f" of {where.rstrip('.')}" if where else ""
        raise ArtifactError(
            f"invalid driving config: unknown field{plural} {fields}; the fields{of} are "
            f"{', '.join(names)}."
        )
    values = {key: _checked(value, hints[key], f"{where}{key}") for key, value in data.items()}
    return cls(**values)


def _shown(value: object) -> str:
    """A value and its JSON type for an error message, e.g. ``"x" (a string)``."""
    kind = {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "an object",
        type(None): "null",
    }.get(type(value), type(value).__name__)
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    if len(text) > 40:
        text = f"{text[:40]}..."
    return f"{text} ({kind})"


def _expected(hint: object) -> str:
    """What a field of type ``hint`` takes, in words."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return "one of " + ", ".join(json.dumps(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_expected(args[0]).removeprefix('a ').removeprefix('an ')}s"
        element = _expected(args[0]).removeprefix("a ").removeprefix("an ")
        return f"a list of {len(args)} {element}s"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_expected(a) for a in args)
    if dataclasses.is_dataclass(hint):
        return "a JSON object"
    words = {
        bool: "true or false",
        int: "an integer",
        float: "a number",
        str: "a string",
        type(None): "null",
    }
    return words.get(hint, getattr(hint, "__name__", str(hint)))


def _checked(value: object, hint: object, name: str) -> object:
    """``value`` if it has the type ``hint`` (lists become tuples, objects dataclasses).

    Raises:
        ArtifactError: naming the field ``name`` and the expected type.
    """
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return _dataclass_from_dict(hint, value, f"{name}.")
    if origin in (typing.Union, types.UnionType):
        for arm in args:
            try:
                return _checked(value, arm, name)
            except ArtifactError:
                continue
    elif origin is typing.Literal:
        if any(type(value) is type(a) and value == a for a in args):
            return value
    elif origin is tuple:
        fixed = not (len(args) == 2 and args[1] is Ellipsis)
        if isinstance(value, list | tuple) and (not fixed or len(value) == len(args)):
            arms = args if fixed else [args[0]] * len(value)
            pairs = enumerate(zip(value, arms, strict=True))
            return tuple(_checked(v, a, f"{name}[{i}]") for i, (v, a) in pairs)
    elif hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return value
    elif hint is str:
        if isinstance(value, str):
            return value
    elif isinstance(hint, type):
        if isinstance(value, hint):
            return value
    else:  # a type this checker does not know: leave it to the dataclass
        return value
    raise ArtifactError(
        f"invalid driving config: {name} must be {_expected(hint)}, got {_shown(value)}."
    )


def read_config(path: str | os.PathLike) -> DomainConfig:
    """A :class:`DomainConfig` from a JSON file of its fields (missing fields keep defaults).

    Raises:
        ArtifactError: when the file is missing, not JSON, not an object or not a config.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ArtifactError(f"{path} does not exist.") from None
    except json.JSONDecodeError as error:
        raise ArtifactError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(data, dict):
        raise ArtifactError(f"{path} must hold a JSON object.")
    try:
        return config_from_dict(data)
    except ArtifactError as error:
        raise ArtifactError(f"{path}: {error}") from None


def config_hash(config: DomainConfig) -> str:
    """SHA-256 of the canonical JSON of the config and the format version."""
    payload = json.dumps(
        {"format": BUILD_VERSION, "config": config_to_dict(config)}, sort_keys=True
    ).encode()
    return hashlib.sha256(payload).hexdigest()


class DrivingRecipe:
    """The driving domain's recipe for the one artifact format (:mod:`richpref.domains.artifact`).

    Its config is the :class:`~richpref.driving.pool.DomainConfig` (checked field by field,
    :func:`config_from_dict`); its hash is :func:`config_hash`; it needs no source
    description (the config rebuilds the simulator); its arrays are the domain's and the
    environments' (:class:`~richpref.driving.extension.DrivingExtension`), checked against the
    config's sizes.
    """

    spec = "richpref.driving.artifact:RECIPE"
    version = BUILD_VERSION

    def config_to_dict(self, config: DomainConfig) -> dict:
        """:meth:`~richpref.domains.artifact.Recipe.config_to_dict`."""
        return config_to_dict(config)

    def config_from_dict(self, data: dict) -> DomainConfig:
        """:meth:`~richpref.domains.artifact.Recipe.config_from_dict`."""
        return config_from_dict(data)

    def describe(self, domain_or_source: object) -> None:
        """None: the config alone rebuilds the driving simulator."""
        return None

    def hash(self, config: DomainConfig, description: dict | None) -> str:
        """:func:`config_hash`."""
        return config_hash(config)

    def prefix(self, description: dict | None) -> str:
        """``"driving"``."""
        return "driving"

    def build(self, config: DomainConfig, source: object, progress: Progress | None) -> Domain:
        """:func:`~richpref.driving.pool.build_domain`."""
        return build_domain(config, progress)

    def assemble(self, config: DomainConfig, description: dict | None, arrays: dict) -> Domain:
        """The domain of stored arrays, checked against the config's sizes."""
        extension = DrivingExtension.from_arrays(
            {k.removeprefix("ext."): v for k, v in arrays.items() if k.startswith("ext.")}
        )
        common = {k: v for k, v in arrays.items() if not k.startswith("ext.")}
        for name in ("train_situations", "test_situations", "difference_scale"):
            common.pop(name, None)  # derived from the config and the environments
        norm = float(common.pop("norm"))
        scale = common.pop("scale")
        domain = assemble(config, extension, scale=scale, norm=norm, **common)
        mismatch = _shape_mismatch(domain)
        if mismatch:
            raise ArtifactError(f"the config does not fit the arrays ({mismatch})")
        return domain

    def libraries(self, description: dict | None) -> tuple[str, ...]:
        """JAX, which the simulator and the optimiser run on."""
        return ("jax",)


__all__ = [
    "ARRAYS",
    "BUILD_VERSION",
    "MANIFEST",
    "RECIPE",
    "ArtifactError",
    "DrivingRecipe",
    "artifact_dir",
    "config_from_dict",
    "config_hash",
    "config_to_dict",
    "load",
    "load_or_build",
    "read_config",
    "read_manifest",
    "save",
]

RECIPE = DrivingRecipe()
"""The driving domain's recipe."""


def _shape_mismatch(domain: Domain) -> str | None:
    """Which array does not have the size the config gives it, if any."""
    config, parts = domain.config, driving_parts(domain)
    expected = {
        "hypotheses": (domain.hypotheses.shape[0], config.num_hypotheses),
        "truths": (domain.truths.size, config.num_truths),
        "plausible": (domain.plausible.shape[0], config.num_plausible),
        "training environments": (len(parts.train), config.num_train_envs),
        "test situations": (len(parts.test), config.num_test_envs * config.test_starts_per_env),
        "horizon": (domain.train_actions.shape[2], config.world.horizon),
    }
    for what, (found, wanted) in expected.items():
        if found != wanted:
            return f"{found} {what}, the config says {wanted}"
    return None


def save(domain: Domain, directory: str | os.PathLike) -> Path:
    """Writes a driving domain to ``directory`` (:func:`richpref.domains.artifact.save`)."""
    return artifacts.save(domain, directory)


def load(directory: str | os.PathLike, *, verify: bool = True) -> Domain:
    """Loads a driving artifact (:func:`richpref.domains.artifact.load`).

    Raises:
        ArtifactError: for a missing, corrupt or inconsistent artifact, or one of another
            kind of domain.
    """
    domain = artifacts.load(directory, verify=verify)
    if domain.kind != "driving":
        raise ArtifactError(
            f"{directory} holds a {domain.kind!r} domain ({domain.source.name}), not the "
            "driving domain."
        )
    return domain


def artifact_dir(config: DomainConfig, root: str | os.PathLike) -> Path:
    """Where :func:`load_or_build` keeps the artifact of ``config`` under ``root``."""
    return artifacts.recipe_dir(RECIPE, config, None, root)


def load_or_build(
    config: DomainConfig | None = None,
    root: str | os.PathLike = "artifacts",
    progress: Progress | None = None,
) -> tuple[Domain, Path, bool]:
    """Loads the artifact of ``config`` from ``root``, building and saving it if absent.

    Returns:
        ``(domain, directory, built)``; ``built`` says whether it was built now.
    """
    return artifacts.build_or_load(RECIPE, config or DomainConfig(), None, root, progress)

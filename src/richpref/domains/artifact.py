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

import hashlib
import importlib
import json
import os
import platform
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from richpref import __version__
from richpref.domains.build import FeatureDomainConfig, Progress
from richpref.domains.domain import Domain
from richpref.domains.recipe import (  # re-exported: the format's names
    ARRAY_NAMES,
    GENERIC,
    GENERIC_VERSION,
    GenericRecipe,
    Recipe,
    config_from_dict,
    config_to_dict,
    describe_source,
    domain_hash,
    source_from_description,
)
from richpref.errors import ArtifactError, DomainArtifactError, SourceImportError
from richpref.paths import atomic_directory

FORMAT = 3
"""The file layout's version (the manifest's ``format``)."""
KIND = "richpref.domain"
MANIFEST = "manifest.json"
ARRAYS = "arrays.npz"
_HASHED_NAME = re.compile(r"([a-z]+)-[0-9a-f]{16}")

# ArtifactError and DomainArtifactError: defined in richpref.errors (the one error root).
__all__ = [
    "ARRAYS",
    "ARRAY_NAMES",
    "FORMAT",
    "GENERIC",
    "GENERIC_VERSION",
    "KIND",
    "MANIFEST",
    "ArtifactError",
    "DomainArtifactError",
    "GenericRecipe",
    "Recipe",
    "artifact_dir",
    "artifact_kind",
    "build_or_load",
    "config_from_dict",
    "config_to_dict",
    "describe_source",
    "domain_hash",
    "domain_key",
    "is_artifact",
    "load",
    "load_or_build",
    "read_manifest",
    "recipe_dir",
    "recipe_of",
    "save",
    "source_from_description",
]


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
            f"{directory / MANIFEST}: the config does not match its recorded config hash {edited}."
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
    except SourceImportError as error:
        raise ArtifactError(f"{directory}: {error}") from None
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

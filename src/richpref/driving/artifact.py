"""Saving and loading a built driving domain as one versioned artifact.

An artifact is a directory holding ``arrays.npz`` (every array of the
:class:`~richpref.driving.pool.DrivingDomain`) and ``manifest.json`` (the format version, the
full config, the seed, library versions, the config's hash and the SHA-256 of ``arrays.npz``).
:func:`load_or_build` keys the directory by the config hash, so a changed config builds a new
artifact and an unchanged one is loaded instead of rebuilt. Writes go to a temporary
directory that is renamed into place, so an interrupted build leaves nothing half-written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import shutil
import tempfile
from pathlib import Path

import numpy as np

from richpref import __version__
from richpref.driving.pool import (
    DomainConfig,
    DrivingDomain,
    OptimizerConfig,
    Progress,
    build_domain,
)
from richpref.driving.scenarios import Environments
from richpref.driving.world import World

FORMAT_VERSION = 2
"""Bump when the arrays or the code that builds them change (part of every config hash)."""
MANIFEST = "manifest.json"
ARRAYS = "arrays.npz"


class ArtifactError(ValueError):
    """A missing, corrupt or mismatched artifact."""


def config_to_dict(config: DomainConfig) -> dict:
    """The config as plain JSON-able data (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def config_from_dict(data: dict) -> DomainConfig:
    """Inverse of :func:`config_to_dict`, with a clear error for unknown or missing keys.

    Raises:
        ArtifactError: when a key is unknown or a value is invalid.
    """
    data = dict(data)
    try:
        world = data.pop("world", {})
        optimizer = data.pop("optimizer", {})
        world = World(**{k: tuple(v) if isinstance(v, list) else v for k, v in world.items()})
        return DomainConfig(**data, world=world, optimizer=OptimizerConfig(**optimizer))
    except (TypeError, AttributeError) as error:
        raise ArtifactError(f"invalid driving config: {error}") from None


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
    except ValueError as error:  # invalid values rejected by DomainConfig itself
        raise ArtifactError(str(error)) from None


def config_hash(config: DomainConfig) -> str:
    """SHA-256 of the canonical JSON of the config and the format version."""
    payload = json.dumps(
        {"format": FORMAT_VERSION, "config": config_to_dict(config)}, sort_keys=True
    ).encode()
    return hashlib.sha256(payload).hexdigest()


def _file_hash(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _arrays(domain: DrivingDomain) -> dict[str, np.ndarray]:
    out = {}
    for field in dataclasses.fields(domain):
        value = getattr(domain, field.name)
        if isinstance(value, Environments):
            for sub in dataclasses.fields(value):
                out[f"{field.name}.{sub.name}"] = getattr(value, sub.name)
        elif isinstance(value, np.ndarray):
            out[field.name] = value
    out["norm"] = np.array(domain.norm)
    return out


def save(domain: DrivingDomain, directory: str | os.PathLike) -> Path:
    """Writes ``domain`` to ``directory`` atomically (which must not exist yet).

    Returns:
        The directory.
    """
    directory = Path(directory)
    if directory.exists():
        raise FileExistsError(f"{directory} exists; remove it or choose another directory.")
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
    try:
        np.savez(tmp / ARRAYS, **_arrays(domain))
        import jax

        manifest = {
            "format": FORMAT_VERSION,
            "kind": "richpref.driving",
            "config": config_to_dict(domain.config),
            "config_hash": config_hash(domain.config),
            "seed": domain.config.seed,
            "arrays_sha256": _file_hash(tmp / ARRAYS),
            "versions": {
                "richpref": __version__,
                "numpy": np.__version__,
                "jax": jax.__version__,
                "python": platform.python_version(),
            },
            "summary": {
                "num_queries": int(domain.delta_phi.shape[0]),
                "num_hypotheses": int(domain.hypotheses.shape[0]),
                "num_test_situations": int(domain.test_features.shape[1]),
                "num_plausible": int(domain.plausible.shape[0]),
            },
        }
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True))
        tmp.rename(directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def read_manifest(directory: str | os.PathLike) -> dict:
    """The manifest of an artifact.

    Raises:
        ArtifactError: if it is missing, unreadable or of another format.
    """
    path = Path(directory) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise ArtifactError(f"{path} not found: {directory} is not a richpref artifact.") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ArtifactError(
            f"{path} is corrupt ({error}); delete the directory to rebuild."
        ) from None
    if manifest.get("kind") != "richpref.driving" or manifest.get("format") != FORMAT_VERSION:
        raise ArtifactError(
            f"{directory} holds format {manifest.get('format')!r} of {manifest.get('kind')!r}; "
            f"this richpref reads format {FORMAT_VERSION} of 'richpref.driving'. Rebuild it."
        )
    return manifest


def load(directory: str | os.PathLike, *, verify: bool = True) -> DrivingDomain:
    """Loads an artifact written by :func:`save`.

    Args:
        directory: the artifact directory.
        verify: check the arrays' SHA-256 against the manifest.

    Raises:
        ArtifactError: if the artifact is missing, corrupt or inconsistent.
    """
    directory = Path(directory)
    manifest = read_manifest(directory)
    arrays_path = directory / ARRAYS
    if not arrays_path.exists():
        raise ArtifactError(f"{arrays_path} is missing; delete {directory} to rebuild.")
    if verify and _file_hash(arrays_path) != manifest["arrays_sha256"]:
        raise ArtifactError(
            f"{arrays_path} does not match its manifest's SHA-256 (corrupt or edited); "
            f"delete {directory} to rebuild."
        )
    config = config_from_dict(manifest["config"])
    if config_hash(config) != manifest["config_hash"]:
        raise ArtifactError(f"{directory}: the manifest's config does not match its hash.")
    try:
        with np.load(arrays_path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError) as error:
        raise ArtifactError(
            f"{arrays_path} cannot be read ({error}); delete it to rebuild."
        ) from None
    envs = {}
    for name in ("train", "test"):
        fields = [f.name for f in dataclasses.fields(Environments)]
        envs[name] = Environments(**{f: arrays.pop(f"{name}.{f}") for f in fields})
    norm = float(arrays.pop("norm"))
    try:
        return DrivingDomain(config=config, norm=norm, **envs, **arrays)
    except TypeError as error:
        raise ArtifactError(f"{arrays_path} has unexpected contents: {error}") from None


def artifact_dir(config: DomainConfig, root: str | os.PathLike) -> Path:
    """Where :func:`load_or_build` keeps the artifact of ``config`` under ``root``."""
    return Path(root) / f"driving-{config_hash(config)[:16]}"


def load_or_build(
    config: DomainConfig | None = None,
    root: str | os.PathLike = "artifacts",
    progress: Progress | None = None,
) -> tuple[DrivingDomain, Path, bool]:
    """Loads the artifact of ``config`` from ``root``, building and saving it if absent.

    Returns:
        ``(domain, directory, built)``; ``built`` says whether it was built now.
    """
    config = config or DomainConfig()
    directory = artifact_dir(config, root)
    if directory.exists():
        return load(directory), directory, False
    domain = build_domain(config, progress)
    try:
        save(domain, directory)
    except FileExistsError:  # built concurrently by another process: use theirs
        return load(directory), directory, False
    return domain, directory, True

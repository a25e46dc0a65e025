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
import re
import types
import typing
from pathlib import Path

import numpy as np

from richpref import __version__
from richpref.driving.pool import (
    DomainConfig,
    DrivingDomain,
    Progress,
    build_domain,
)
from richpref.driving.scenarios import Environments
from richpref.errors import ArtifactError
from richpref.paths import atomic_directory

FORMAT_VERSION = 2
"""Bump when the arrays or the code that builds them change (part of every config hash)."""
MANIFEST = "manifest.json"
ARRAYS = "arrays.npz"
_HASHED_NAME = re.compile(r"driving-[0-9a-f]{16}")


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
    with atomic_directory(directory) as tmp:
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

    The manifest's config is checked like a config file, then against the config hash the
    manifest records, against the directory's name where it is one of :func:`artifact_dir`'s
    (``driving-<hash>``), against the recorded seed, and against the arrays' shapes: an edited
    config is refused like edited arrays.

    Raises:
        ArtifactError: if the artifact is missing, corrupt or inconsistent.
    """
    directory = Path(directory)
    manifest = read_manifest(directory)
    rebuild = f"delete {directory} to rebuild"
    missing = [key for key in ("config", "config_hash", "arrays_sha256") if key not in manifest]
    if missing:
        raise ArtifactError(f"{directory / MANIFEST} lacks {', '.join(missing)}; {rebuild}.")
    arrays_path = directory / ARRAYS
    if not arrays_path.exists():
        raise ArtifactError(f"{arrays_path} is missing; {rebuild}.")
    if verify and _file_hash(arrays_path) != manifest["arrays_sha256"]:
        raise ArtifactError(
            f"{arrays_path} does not match its manifest's SHA-256 (corrupt or edited); {rebuild}."
        )
    edited = f"(corrupt or edited); {rebuild}"
    try:
        config = config_from_dict(manifest["config"])
    except ArtifactError as error:
        raise ArtifactError(f"{directory / MANIFEST}: {error} {edited}.") from None
    digest = config_hash(config)
    if digest != manifest["config_hash"]:
        raise ArtifactError(
            f"{directory / MANIFEST}: the config does not match its recorded config hash {edited}."
        )
    name = directory.resolve().name
    if _HASHED_NAME.fullmatch(name) and name != artifact_dir(config, "").name:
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
        raise ArtifactError(
            f"{arrays_path} cannot be read ({error}); delete it to rebuild."
        ) from None
    envs = {}
    for name in ("train", "test"):
        fields = [f.name for f in dataclasses.fields(Environments)]
        envs[name] = Environments(**{f: arrays.pop(f"{name}.{f}") for f in fields})
    norm = float(arrays.pop("norm"))
    try:
        domain = DrivingDomain(config=config, norm=norm, **envs, **arrays)
    except TypeError as error:
        raise ArtifactError(f"{arrays_path} has unexpected contents: {error}") from None
    mismatch = _shape_mismatch(domain)
    if mismatch:
        raise ArtifactError(
            f"{directory / MANIFEST}: the config does not fit the arrays ({mismatch}) {edited}."
        )
    return domain


def _shape_mismatch(domain: DrivingDomain) -> str | None:
    """Which array does not have the size the config gives it, if any."""
    config = domain.config
    expected = {
        "hypotheses": (domain.hypotheses.shape[0], config.num_hypotheses),
        "truths": (domain.truths.size, config.num_truths),
        "plausible": (domain.plausible.shape[0], config.num_plausible),
        "training environments": (len(domain.train), config.num_train_envs),
        "test situations": (len(domain.test), config.num_test_envs * config.test_starts_per_env),
        "horizon": (domain.train_controls.shape[2], config.world.horizon),
    }
    for what, (found, wanted) in expected.items():
        if found != wanted:
            return f"{found} {what}, the config says {wanted}"
    return None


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

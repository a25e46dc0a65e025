"""JAX's persistent compilation cache, shared by every process richpref starts.

Compiling the trajectory optimiser, the synthesis ascent and the streamed scorers costs from
seconds to minutes in each new process. JAX can keep what it compiled on disk and load it in
the next process with the same program, JAX version and machine: ``reproduce``'s worker
processes, a restarted study server, the next run, the next test. :func:`enable` turns this
on, once per process, when a layer that compiles is imported (:mod:`richpref.driving`):

* the directory is ``$RICHPREF_JAX_CACHE``, else ``$XDG_CACHE_HOME/richpref/jax``, else
  ``~/.cache/richpref/jax``;
* ``RICHPREF_JAX_CACHE=off`` (or ``0``, or empty) leaves JAX's settings as they are, and so
  does a cache directory set already (``JAX_COMPILATION_CACHE_DIR`` or
  ``jax.config.update("jax_compilation_cache_dir", ...)``): the user's choice wins;
* every compiled kernel is kept (no minimum compile time or size), since richpref compiles
  many small kernels whose times add up. The directory only grows; delete it to reclaim the
  space (a tiny driving domain's build leaves about 2 MB, the paper's scale more).

A cached kernel is keyed by the program, its compile options, the JAX version and the
backend, so a stale entry is never used; an unreadable one is recompiled.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "RICHPREF_JAX_CACHE"
OFF = ("", "0", "off", "false", "no")

_enabled: Path | None = None


def cache_dir(environ: dict[str, str] | None = None) -> Path | None:
    """Where the cache goes (module docstring), or None when ``RICHPREF_JAX_CACHE`` is off."""
    environ = os.environ if environ is None else environ
    if ENV in environ:
        value = environ[ENV].strip()
        return None if value.lower() in OFF else Path(value).expanduser()
    base = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "richpref" / "jax"


def enable() -> Path | None:
    """Points JAX's persistent compilation cache at :func:`cache_dir`, once per process.

    Returns:
        The directory in use (richpref's or one the user set before), or None when off.
    """
    global _enabled
    if _enabled is not None:
        return _enabled
    import jax

    chosen = jax.config.jax_compilation_cache_dir
    if chosen:  # the user's own choice
        _enabled = Path(chosen)
        return _enabled
    directory = cache_dir()
    if directory is None:
        return None
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home, say: compile as before
        return None
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    _enabled = directory
    return directory

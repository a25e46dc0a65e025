"""JAX's persistent compilation cache: where it goes, how to turn it off, and that it hits."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from richpref import compilation

PROBE = """
import jax, jax.monitoring
events = []
jax.monitoring.register_event_listener(lambda name, **kwargs: events.append(name))
import richpref.driving
import jax.numpy as jnp
jax.jit(lambda x: jnp.sin(x) * 2 + x ** 3)(jnp.ones(7)).block_until_ready()
hits = events.count("/jax/compilation_cache/cache_hits")
misses = events.count("/jax/compilation_cache/cache_misses")
print(jax.config.jax_compilation_cache_dir or "", hits, misses)
"""


def _probe(environ: dict) -> tuple[str, int, int]:
    env = {k: v for k, v in os.environ.items() if k != compilation.ENV} | environ
    done = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    words = done.stdout.split()
    directory = words[0] if len(words) == 3 else ""
    return directory, int(words[-2]), int(words[-1])


def test_the_cache_directory_follows_the_environment(tmp_path):
    assert compilation.cache_dir({compilation.ENV: str(tmp_path)}) == tmp_path
    for off in ("off", "0", "", "OFF"):
        assert compilation.cache_dir({compilation.ENV: off}) is None
    assert compilation.cache_dir({"XDG_CACHE_HOME": "/x"}) == Path("/x/richpref/jax")
    assert compilation.cache_dir({}) == Path.home() / ".cache" / "richpref" / "jax"


def test_a_second_process_loads_what_the_first_compiled(tmp_path):
    cache = tmp_path / "jax"
    directory, hits, misses = _probe({compilation.ENV: str(cache)})
    assert directory == str(cache) and misses > 0 and hits == 0
    assert any(cache.iterdir())
    directory, hits, misses = _probe({compilation.ENV: str(cache)})
    assert hits > 0 and misses == 0


def test_off_and_a_users_own_directory_are_left_alone(tmp_path):
    directory, hits, misses = _probe({compilation.ENV: "off"})
    assert directory == "" and hits == misses == 0
    own = tmp_path / "mine"
    directory, _, _ = _probe({"JAX_COMPILATION_CACHE_DIR": str(own)})
    assert directory == str(own)

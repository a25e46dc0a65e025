"""What each layer of richpref needs beyond the core, and the one line it says when it is missing.

``pip install richpref`` installs the core alone: :mod:`richpref.learning` (observation
models, the exact belief, selection, the measures, beta), :mod:`richpref.toy`, and
:mod:`richpref.domains`' protocol, builder and artifacts, on NumPy and SciPy. Every other
layer is behind an extra, which pulls what it imports:

* ``driving`` (:mod:`richpref.driving`): JAX, optax, Matplotlib, Pillow;
* ``experiments`` (:mod:`richpref.experiments` and the ``richpref`` command): ``driving``,
  pandas, pyarrow, Dask, statsmodels, Typer, Rich;
* ``study`` (:mod:`richpref.study`): ``experiments``, FastAPI, Uvicorn, SQLAlchemy, Alembic;
* ``gymnasium`` (:class:`~richpref.domains.GymnasiumSource`): Gymnasium's classic control,
  Pillow; ``mujoco``: Gymnasium with MuJoCo;
* ``postgres``: psycopg2, for a study database on PostgreSQL;
* ``all``: every one of them.

A layer checks its extra when it is imported (:func:`require`): without it, the import fails
with one :class:`~richpref.errors.MissingExtraError` line naming the extra to install. The
table is :data:`EXTRAS`; ``pyproject.toml`` lists the same packages (a test compares them).
"""

from __future__ import annotations

import importlib.util

from richpref.errors import MissingExtraError

EXTRAS: dict[str, tuple[tuple[str, str], ...]] = {
    "driving": (
        ("jax", "jax"),
        ("optax", "optax"),
        ("matplotlib", "matplotlib"),
        ("PIL", "pillow"),
    ),
    "experiments": (
        ("pandas", "pandas"),
        ("pyarrow", "pyarrow"),
        ("dask", "dask"),
        ("distributed", "distributed"),
        ("statsmodels", "statsmodels"),
        ("typer", "typer"),
        ("rich", "rich"),
    ),
    "study": (
        ("fastapi", "fastapi"),
        ("uvicorn", "uvicorn"),
        ("sqlalchemy", "sqlalchemy"),
        ("alembic", "alembic"),
        ("multipart", "python-multipart"),
    ),
    "gymnasium": (("gymnasium", "gymnasium"), ("PIL", "pillow")),
    "mujoco": (("gymnasium", "gymnasium"), ("mujoco", "mujoco")),
    "postgres": (("psycopg2", "psycopg2-binary"),),
}
"""Each extra's own packages, as ``(module, distribution)`` pairs."""

INCLUDES: dict[str, tuple[str, ...]] = {"experiments": ("driving",), "study": ("experiments",)}
"""The extras an extra pulls in as well (``study`` runs the experiments' analysis code)."""


def packages(extra: str) -> tuple[tuple[str, str], ...]:
    """Every ``(module, distribution)`` pair ``extra`` installs, its includes' first.

    Raises:
        KeyError: for an extra that is not one of :data:`EXTRAS`.
    """
    pairs: list[tuple[str, str]] = []
    for included in INCLUDES.get(extra, ()):
        pairs += packages(included)
    pairs += EXTRAS[extra]
    return tuple(dict.fromkeys(pairs))


def missing(extra: str) -> list[str]:
    """The distributions of ``extra`` whose modules cannot be imported here."""
    return [dist for module, dist in packages(extra) if importlib.util.find_spec(module) is None]


def require(extra: str, what: str) -> None:
    """Raises :class:`~richpref.errors.MissingExtraError` unless ``extra`` is installed.

    Args:
        extra: the extra, a key of :data:`EXTRAS`.
        what: what needs it, for the message (``"richpref.driving"``).

    Raises:
        MissingExtraError: one line: what is missing and the ``pip install`` that adds it.
    """
    absent = missing(extra)
    if absent:
        raise MissingExtraError(
            f"{what} needs {', '.join(absent)}, which the core install leaves out: "
            f"pip install 'richpref[{extra}]' (or pip install -e '.[{extra}]' in a checkout)."
        )

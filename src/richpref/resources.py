"""What the machine has to spare: the memory budget of the selection tables.

The learning core does no I/O and imports no ``os``; it asks this bottom layer how many bytes
a cached moment table may take (:func:`default_memory_budget`). The budget follows the memory
actually free when the table is built (:data:`MEMORY_FRACTION` of it), so a 24 GiB machine
caches a 5 GiB table that a fixed 4 GiB budget would have recomputed at every step; the
environment variable :data:`BUDGET_VARIABLE` overrides it (``RICHPREF_MEMORY_BUDGET=8GiB``,
``=512MiB``, ``=0`` to never cache), and so does an explicit ``memory_budget=`` argument.
"""

from __future__ import annotations

import os
import re

BUDGET_VARIABLE = "RICHPREF_MEMORY_BUDGET"
"""Environment variable that sets the memory budget, in bytes or with a unit (``8GiB``)."""
MEMORY_FRACTION = 0.5
"""Share of the free physical memory a cached table may take when no budget is given."""
FALLBACK_BUDGET = 4 * 2**30
"""The budget where the free memory cannot be read (not a POSIX system): 4 GiB."""
_UNITS = {"": 1, "b": 1, "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}
_UNITS |= {"kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12, "k": 2**10, "m": 2**20}
_UNITS |= {"g": 2**30, "t": 2**40}


def parse_bytes(text: str) -> int:
    """Bytes from ``"123"``, ``"1.5GiB"``, ``"512 MiB"``, ``"8G"`` or ``"2GB"`` (case ignored).

    Raises:
        ValueError: naming the accepted forms.
    """
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([a-zA-Z]*)\s*", str(text))
    unit = match.group(2).lower() if match else None
    if match is None or unit not in _UNITS:
        raise ValueError(
            f"not a memory size: {text!r}; give bytes or a number with a unit, "
            "e.g. 8GiB, 512MiB, 2GB, 0."
        )
    return int(float(match.group(1)) * _UNITS[unit])


def available_memory() -> int | None:
    """Free physical memory in bytes now, or ``None`` where the system does not say."""
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def default_memory_budget() -> int:
    """The bytes a cached selection table may take: the override, else half the free memory.

    Raises:
        ValueError: if :data:`BUDGET_VARIABLE` is set to something that is not a size.
    """
    override = os.environ.get(BUDGET_VARIABLE)
    if override not in (None, ""):
        try:
            return parse_bytes(override)
        except ValueError as error:
            raise ValueError(f"{BUDGET_VARIABLE}: {error}") from None
    free = available_memory()
    return FALLBACK_BUDGET if free is None else int(MEMORY_FRACTION * free)

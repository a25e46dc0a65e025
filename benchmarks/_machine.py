"""The machine a benchmark ran on: CPU model, cores, BLAS (every script prints it first)."""

from __future__ import annotations

import os
import platform


def machine() -> dict:
    """CPU model, core count and BLAS of this process (what every figure depends on)."""
    import numpy as np

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            names = [line.split(":", 1)[1].strip() for line in cpuinfo if "model name" in line]
        model = names[0] if names else model
    except OSError:
        pass
    blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "blas": f"{blas['name']} {blas['version']}",
        "blas_kernel": _openblas_core() or "unknown",
    }


def _openblas_core() -> str | None:
    """The kernel OpenBLAS chose at run time for this CPU (e.g. ``Haswell``, ``Zen``)."""
    import ctypes
    import glob

    import numpy as np

    libs = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "*openblas*.so")
    for path in glob.glob(libs):
        library = ctypes.CDLL(path)
        for symbol in ("scipy_openblas_get_corename64_", "openblas_get_corename64_"):
            function = getattr(library, symbol, None)
            if function is not None:
                function.restype = ctypes.c_char_p
                return function().decode()
    return None

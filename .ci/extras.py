"""CI: each extra, installed alone on top of what came before, does its layer's job.

Run by ``.ci/run`` with a fresh venv's Python after each ``pip install '.[EXTRA]'``, given
the extras installed so far: every layer they cover must work (a small real use of it), and
every layer they do not must refuse on one line naming its extra, as a user without it sees.
Exits non-zero, saying which, when one does not.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import textwrap

WORKS = {
    "driving": """
        import numpy as np
        from richpref.driving.features import trajectory_features
        from richpref.driving.world import World
        world = World()
        start = np.array([0.0, 0.0, np.pi / 2, 1.0])
        others = np.tile([0.13, 0.3, np.pi / 2, 1.0], (world.horizon, 1))
        phi = np.asarray(trajectory_features(start, np.zeros((world.horizon, 2)), others, world))
        assert phi.shape == (7,) and np.isfinite(phi).all()
    """,
    "experiments": """
        import subprocess, sys
        done = subprocess.run([sys.executable, "-m", "richpref.cli", "demo", "--queries", "3",
            "--runs", "2"], capture_output=True, text=True)
        assert done.returncode == 0, done.stdout + done.stderr
        assert "rich" in done.stdout, done.stdout
    """,
    "study": """
        import pathlib, tempfile
        from richpref.study.db import open_database
        with tempfile.TemporaryDirectory() as folder:
            engine, sessions = open_database(str(pathlib.Path(folder) / "study.db"))
            engine.dispose()
    """,
    "gymnasium": """
        import numpy as np
        from richpref.domains import GymnasiumSource
        from richpref.domains.classic_control import PENDULUM
        source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=4)
        phi = source.features(source.rollout(0, np.zeros((4, 1))))
        assert phi.shape == (5,) and np.isfinite(phi).all()
    """,
    "mujoco": """
        import numpy as np
        from richpref.domains import GymnasiumSource
        from richpref.domains.mujoco import REACHER
        source = GymnasiumSource("Reacher-v5", REACHER, horizon=3)
        phi = source.features(source.rollout(0, np.zeros((3, 2))))
        assert np.isfinite(phi).all()
    """,
    "postgres": """
        import psycopg2
        from richpref.study.db import database_url
        assert database_url("postgresql+psycopg2://u:p@127.0.0.1/db").startswith("postgresql")
    """,
}
"""A small real use of each layer."""

REFUSES = {
    "driving": "import richpref.driving",
    "experiments": "import richpref.experiments",
    "study": "import richpref.study",
    "gymnasium": """
        from richpref.domains import GymnasiumSource
        from richpref.domains.classic_control import PENDULUM
        GymnasiumSource("Pendulum-v1", PENDULUM, horizon=4)
    """,
    "mujoco": """
        from richpref.domains import GymnasiumSource
        from richpref.domains.mujoco import REACHER
        GymnasiumSource("Reacher-v5", REACHER, horizon=3)
    """,
    "postgres": """
        from richpref.study.db import open_database
        open_database("postgresql+psycopg2://u:p@127.0.0.1/db")
    """,
}
"""What a user without the extra tries first."""

INCLUDES = {
    "experiments": {"driving"},
    "study": {"experiments", "driving"},
    "mujoco": {"gymnasium"},
}
"""The extras an extra pulls in (pyproject.toml)."""


def run(code: str) -> subprocess.CompletedProcess:
    """``code`` in a new interpreter of this venv, from an empty folder (not the checkout)."""
    with tempfile.TemporaryDirectory() as folder:
        return subprocess.run(
            [sys.executable, "-c", textwrap.dedent(code)],
            capture_output=True,
            text=True,
            cwd=folder,
            timeout=600,
        )


def main(installed: list[str]) -> int:
    """Checks every layer against the extras ``installed``; returns the number that failed."""
    have = set(installed).union(*(INCLUDES.get(extra, set()) for extra in installed))
    failed = 0
    for layer in WORKS:
        if layer in have:
            done = run(WORKS[layer])
            ok = done.returncode == 0
            what = "works"
        elif layer == "postgres" and "study" not in have:
            continue  # its refusal is the study database's, which needs the study extra
        else:
            done = run(REFUSES[layer])
            last = (done.stderr.strip().splitlines() or [""])[-1]
            # a MuJoCo task without Gymnasium first needs the adapter's own extra
            named = "gymnasium" if layer == "mujoco" and "gymnasium" not in have else layer
            ok = done.returncode != 0 and f"richpref[{named}]" in last
            ok = ok and ("MissingExtraError" in last or "DatabaseError" in last)
            what = "refuses on one line naming its extra"
        print(f"with [{','.join(installed) or 'core'}]: {layer} {what}: {'ok' if ok else 'NO'}")
        if not ok:
            print(done.stdout + done.stderr, file=sys.stderr)
            failed += 1
    return failed


if __name__ == "__main__":
    sys.exit(1 if main(sys.argv[1:]) else 0)

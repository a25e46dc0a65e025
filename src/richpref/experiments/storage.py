"""Results that lose nothing: one Parquet shard per task, written atomically, plus a manifest.

Layout under the output directory::

    results/<preset>/<task key>.parquet   one task's tidy rows
    beliefs/<preset>/<task key>.parquet   final beliefs of its seed-0 runs
    manifest.json                         what was asked for: presets, scale, domain, versions

A shard is written to a temporary file and renamed into place, so it is either complete or
absent. A shard that cannot be read back, or holds the wrong number of rows, counts as missing
and is redone: rerunning an interrupted sweep computes only what is missing and ends with the
same table as an uninterrupted one.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq

from richpref.experiments.runner import Task, TaskResult

RESULTS = "results"
BELIEFS = "beliefs"
MANIFEST = "manifest.json"


class ResultStore:
    """Reads and writes task shards under ``root``."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    def path(self, task: Task, kind: str = RESULTS) -> Path:
        """Where ``task``'s shard of ``kind`` (results or beliefs) lives."""
        return self.root / kind / task.preset / f"{task.key}.parquet"

    @staticmethod
    def expected_rows(task: Task) -> int:
        """Rows a complete shard of ``task`` holds."""
        return len(task.truths) * (task.num_queries + 1)

    def is_done(self, task: Task) -> bool:
        """Whether a complete, readable shard exists (a broken one is removed)."""
        path = self.path(task)
        if not path.exists() or not self.path(task, BELIEFS).exists():
            return False
        try:
            rows = pq.read_metadata(path).num_rows
        except Exception:  # any unreadable file is redone
            rows = -1
        if rows != self.expected_rows(task):
            path.unlink(missing_ok=True)
            return False
        return True

    def write(self, task: Task, result: TaskResult) -> Path:
        """Writes ``task``'s results atomically (beliefs first, so results imply beliefs).

        Raises:
            ValueError: if the results do not hold the task's rows.
        """
        if len(result.measures) != self.expected_rows(task):
            raise ValueError(
                f"task {task.key} should have {self.expected_rows(task)} rows, "
                f"got {len(result.measures)}."
            )
        for kind, table in ((BELIEFS, result.beliefs), (RESULTS, result.measures)):
            path = self.path(task, kind)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".tmp-{os.getpid()}")
            table.to_parquet(tmp, index=False)
            os.replace(tmp, path)
        return self.path(task)

    def read(self, preset: str | None = None, kind: str = RESULTS) -> pd.DataFrame:
        """Every complete shard of ``kind`` (of one preset, or all), concatenated and sorted."""
        pattern = f"{preset}/*.parquet" if preset else "*/*.parquet"
        files = sorted((self.root / kind).glob(pattern))
        if not files:
            return pd.DataFrame()
        table = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
        order = (
            ["preset", "arm", "truth", "seed", "step"]
            if kind == RESULTS
            else ["preset", "arm", "truth", "hypothesis"]
        )
        return table.sort_values(order, ignore_index=True)

    def write_manifest(self, manifest: dict) -> None:
        """Merges ``manifest`` into ``manifest.json`` (written atomically)."""
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / MANIFEST
        current = self.read_manifest()
        current.update(manifest)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(_plain(current), indent=2, sort_keys=True, default=str))
        os.replace(tmp, path)

    def read_manifest(self) -> dict:
        """The manifest, or an empty dict."""
        path = self.root / MANIFEST
        if not path.exists():
            return {}
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{path} is corrupt ({error}); delete it and rerun.") from None


def _plain(value):
    """JSON-safe copy: NaN becomes null and infinities the strings "inf" / "-inf"."""
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value

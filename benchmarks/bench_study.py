"""Benchmark: the study server at paper scale (2000 hypotheses, the default pool).

Starts the real app under uvicorn on loopback with a fresh SQLite database, then
1. one participant alone: the latency of each training answer (the answer is committed, the
   block's answers are replayed into a learner, the next query is selected and stored);
2. ``--participants`` simulated participants at once (default 20), each taking the whole study
   over HTTP: request latency (median, 95th percentile, max) and wall time.
Start-up (artifact load, selection tables, rollouts) is timed separately. The study asks only
the pool queries that pass the perceptibility criterion (``richpref.driving.perceptibility``);
their number is reported.

Usage: ``python benchmarks/bench_study.py [--artifacts DIR] [--participants 20]
[--objective volume_removal|information_gain] [--min-separation D]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import uvicorn

from richpref.experiments.simulate import load_domain
from richpref.study.config import StudyConfig
from richpref.study.db import open_database
from richpref.study.service import Study
from richpref.study.simulate import participant_for
from richpref.study.web import create_app


class TimedClient(httpx.Client):
    """An httpx client that records the latency of every request."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.latencies: list[tuple[str, float]] = []

    def request(self, method, url, **kwargs):
        """Sends the request and records its latency."""
        start = time.perf_counter()
        response = super().request(method, url, **kwargs)
        self.latencies.append((str(url), time.perf_counter() - start))
        return response


def take_study(url: str, domain, number: int) -> list[tuple[str, float]]:
    participant = participant_for(domain, number)
    with TimedClient(base_url=url, timeout=120) as client:
        token = client.post("/api/participants", json={"consent": True}).json()["token"]
        headers = {"X-Participant-Token": token}
        state = client.get("/api/state", headers=headers).json()
        while (request := participant.respond(state)) is not None:
            path, body = request
            response = client.post(path, json=body, headers=headers)
            response.raise_for_status()
            state = response.json()
        return client.latencies


def summary(latencies: list[float]) -> dict:
    ms = np.asarray(latencies) * 1000
    return {
        "requests": len(ms),
        "median_ms": round(float(np.median(ms)), 1),
        "p95_ms": round(float(np.percentile(ms, 95)), 1),
        "max_ms": round(float(ms.max()), 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", type=Path, default=Path("artifacts"))
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--port", type=int, default=8765)
    parser.add_argument("--objective", default="volume_removal")
    parser.add_argument(
        "--min-separation", type=float, default=None, help="default: the study's (one car length)"
    )
    args = parser.parse_args()
    start = time.perf_counter()
    domain, _ = load_domain("paper", args.artifacts)
    loaded = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        engine, sessions = open_database(f"{tmp}/bench.db")
        config = StudyConfig(acquisition=args.objective)
        if args.min_separation is not None:
            config = dataclasses.replace(config, min_separation=args.min_separation)
        study = Study(domain, sessions, config)
        study.scorers["rich"].scores(
            np.full((1, len(domain.hypotheses)), 1 / len(domain.hypotheses))
        )
        study.scorers["comparison"].scores(
            np.full((1, len(domain.hypotheses)), 1 / len(domain.hypotheses))
        )
        ready = time.perf_counter()
        server = uvicorn.Server(
            uvicorn.Config(create_app(study), host="127.0.0.1", port=args.port, log_level="error")
        )
        thread = threading.Thread(target=server.run, daemon=True)
        thread.start()
        while not server.started:
            time.sleep(0.05)
        url = f"http://127.0.0.1:{args.port}"

        alone = take_study(url, domain, 0)
        answers = [t for u, t in alone if u.endswith("/api/answer")]
        wall = time.perf_counter()
        with ThreadPoolExecutor(args.participants) as pool:
            results = list(
                pool.map(lambda k: take_study(url, domain, k + 1), range(args.participants))
            )
        wall = time.perf_counter() - wall
        together = [t for latencies in results for _, t in latencies]
        together_answers = [
            t for latencies in results for u, t in latencies if u.endswith("/api/answer")
        ]
        server.should_exit = True
        thread.join(30)
        engine.dispose()
    report = {
        "hypotheses": int(domain.hypotheses.shape[0]),
        "pool_queries": int(domain.delta_phi.shape[0]),
        "study_queries": len(study.queries),
        "objective": args.objective,
        "min_separation": study.config.min_separation,
        "startup_s": {"artifact_load": round(loaded - start, 2), "study": round(ready - loaded, 2)},
        "one_participant_training_answers": summary(answers),
        f"{args.participants}_participants_all_requests": summary(together),
        f"{args.participants}_participants_training_answers": summary(together_answers),
        f"{args.participants}_participants_wall_s": round(wall, 1),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

"""Benchmark: the study server at paper scale (2000 hypotheses, the default pool).

Starts the real app under uvicorn on loopback with a fresh SQLite database, then
1. one participant alone: the latency of each training answer (the answer is committed, the
   block's learner observes it, the next query is selected and stored);
2. ``--participants`` simulated participants at once (default 20), each taking the whole study
   over HTTP: request latency (median, 95th percentile, max) and wall time;
3. in-process (no HTTP), ``--service-participants`` participants (default 10): the latency of
   a block's first answer and of its answer 19 (the last that asks a next query of the same
   block), with the study's learner cache and without it (``cached_learners=0``: every
   request replays the block's earlier answers, as the service did before issue 12); the
   ratio of the two should be about 1 with the cache.
Start-up (artifact load, selection tables, rollouts) is timed separately. The study asks only
the pool queries that pass the perceptibility criterion (``richpref.driving.perceptibility``);
their number is reported.

Usage: ``python benchmarks/bench_study.py [--artifacts DIR] [--participants 20]
[--objective volume_removal|information_gain] [--min-separation D]
[--service-participants 10] [--service-only]``.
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
from richpref.study.answers import BLOCKS
from richpref.study.config import StudyConfig
from richpref.study.db import open_database
from richpref.study.service import DEFAULT_CACHED_LEARNERS, Study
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


def answer_latencies(study: Study, participant) -> dict[tuple[str, int], float]:
    """One simulated participant's training answers, in-process: ``(block, position) -> s``."""
    token, _ = study.create_participant(simulated=True)
    state, latencies = study.state(token), {}
    while state["phase"] == "training":
        _, body = participant.respond(state)
        block, position = body["block"], body["position"]
        start = time.perf_counter()
        state = study.answer_query(token, block, position, body["choice"], body.get("feature"))
        latencies[block, position] = time.perf_counter() - start
    return latencies


def service_latencies(domain, config: StudyConfig, participants: int) -> dict:
    """Answer latency against the number of earlier answers, with and without the cache.

    Two studies on fresh SQLite files, one keeping learners (the default) and one replaying
    every block's answers on each request; participants alternate between them.

    Returns:
        Per mode and block, the median over participants of the latency (ms) of answer 1
        and of answer ``n - 1`` (the last that asks a query of the same block; answer ``n``
        starts the next block or the validation), their ratio, and the slope of a line
        through the medians of answers 1 to ``n - 1`` (ms per earlier answer).
    """
    modes = {"replay (cached_learners=0)": 0, "cached (default)": DEFAULT_CACHED_LEARNERS}
    found: dict[str, list[dict]] = {mode: [] for mode in modes}
    with tempfile.TemporaryDirectory() as tmp:
        engines, studies = [], {}
        for k, (mode, size) in enumerate(modes.items()):
            engine, sessions = open_database(f"{tmp}/service-{k}.db")
            engines.append(engine)
            studies[mode] = Study(domain, sessions, config, cached_learners=size)
        for number in range(participants):
            for mode, study in studies.items():
                found[mode].append(answer_latencies(study, participant_for(domain, number)))
        for engine in engines:
            engine.dispose()
    return {
        mode: {block: _by_position(runs, block, config.queries_per_block) for block in BLOCKS}
        for mode, runs in found.items()
    }


def _by_position(runs: list[dict], block: str, per_block: int) -> dict:
    """Answer 1 against answer ``per_block - 1`` of ``block``: medians over ``runs`` (ms)."""
    last = per_block - 2
    ms = [1000 * float(np.median([run[block, k] for run in runs])) for k in range(last + 1)]
    return {
        "answer_1_ms": round(ms[0], 2),
        f"answer_{last + 1}_ms": round(ms[last], 2),
        f"ratio_{last + 1}_to_1": round(ms[last] / ms[0], 3),
        "ms_per_earlier_answer": round(float(np.polyfit(range(last + 1), ms, 1)[0]), 3),
    }


def http_latencies(study: Study, domain, port: int, participants: int) -> dict:
    """The real app under uvicorn: one participant alone, then ``participants`` at once."""
    server = uvicorn.Server(
        uvicorn.Config(create_app(study), host="127.0.0.1", port=port, log_level="error")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    url = f"http://127.0.0.1:{port}"
    alone = take_study(url, domain, 0)
    answers = [t for u, t in alone if u.endswith("/api/answer")]
    wall = time.perf_counter()
    with ThreadPoolExecutor(participants) as pool:
        results = list(pool.map(lambda k: take_study(url, domain, k + 1), range(participants)))
    wall = time.perf_counter() - wall
    together = [t for latencies in results for _, t in latencies]
    together_answers = [
        t for latencies in results for u, t in latencies if u.endswith("/api/answer")
    ]
    server.should_exit = True
    thread.join(30)
    return {
        "one_participant_training_answers": summary(answers),
        f"{participants}_participants_all_requests": summary(together),
        f"{participants}_participants_training_answers": summary(together_answers),
        f"{participants}_participants_wall_s": round(wall, 1),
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
    parser.add_argument("--service-participants", type=int, default=10)
    parser.add_argument("--service-only", action="store_true", help="skip the HTTP cases")
    args = parser.parse_args()
    start = time.perf_counter()
    domain, _ = load_domain("paper", args.artifacts)
    loaded = time.perf_counter()
    config = StudyConfig(acquisition=args.objective)
    if args.min_separation is not None:
        config = dataclasses.replace(config, min_separation=args.min_separation)
    with tempfile.TemporaryDirectory() as tmp:
        engine, sessions = open_database(f"{tmp}/bench.db")
        study = Study(domain, sessions, config)
        uniform = np.full((1, len(domain.hypotheses)), 1 / len(domain.hypotheses))
        for block in BLOCKS:
            study.learners.scorers[block].scores(uniform)
        ready = time.perf_counter()
        http = (
            {} if args.service_only else http_latencies(study, domain, args.port, args.participants)
        )
        engine.dispose()
    report = {
        "hypotheses": int(domain.hypotheses.shape[0]),
        "pool_queries": int(domain.delta_phi.shape[0]),
        "study_queries": len(study.queries),
        "objective": args.objective,
        "min_separation": study.config.min_separation,
        "startup_s": {"artifact_load": round(loaded - start, 2), "study": round(ready - loaded, 2)},
        **http,
        "in_process_answer_latency": service_latencies(domain, config, args.service_participants),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

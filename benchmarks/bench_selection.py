"""Benchmark: query selection at the paper's size (issue 2's performance targets).

Problem: 2000 hypotheses (and 20000), 6840 queries, 7 features, rich queries with finite beta
(beta_c = 5.65, beta_f = 2.5), expected volume removal.

Each case runs in its own subprocess so that its thread count and peak memory are its own:

* ``single``: one run, one BLAS thread; median time of ``Learner.select()`` at the prior and
  after 10 answers; plus the straightforward per-query Python loop (the authors' structure: a
  loop over queries, choices and features, vectorised over hypotheses) on a sample of queries,
  its scores compared with the fast ones, and the ratio.
  Beside it, in the same process, the bare float32 matrix-vector product over the table
  (``sgemv``), the bound a step cannot beat.
* ``batch``: 100 runs advanced together (select + answer + observe), all cores; beside it the
  bare ``(Q K, H) @ (H, 100)`` float32 product (the GEMM bound) of the same shapes.
* ``stream``: 8000 hypotheses x 4775 queries; one selection step with the table cached and
  one with the budget forced just below the table's size, so that the moments are streamed
  through the compiled kernel (and once through the NumPy kernel), all cores; for volume
  removal, then for information gain.
* ``half``: is a half-precision table safe? The paper-size table's moments rounded to float16
  and bfloat16 (and float32, for reference): the largest score error against float64 and how
  often the best query changes, over the beliefs of 10 runs x 20 steps (noisy users); and the
  time of one product from each (NumPy and JAX have no fast half-precision product here).
* ``large``: 20000 hypotheses x 4775 queries with the default settings (the budget follows
  the free memory): table build and selection steps; then one streamed step
  (``memory_budget=0``).

* ``stream_scaling``: the streamed step's cost per (hypothesis, query) pair at 2000, 8000 and
  20,000 hypotheses x 4775 queries, with the cached step beside it at each size.

Usage: ``python benchmarks/bench_selection.py [--repeats 7] [--case NAME ...]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

from _machine import machine


def _problem(num_hypotheses: int, num_queries: int = 6840, num_features: int = 7, seed: int = 0):
    import numpy as np

    rng = np.random.default_rng(seed)
    hypotheses = rng.normal(size=(num_hypotheses, num_features))
    hypotheses /= np.linalg.norm(hypotheses, axis=1, keepdims=True)
    delta_phi = rng.normal(size=(num_queries, num_features)) * rng.uniform(0.1, 1, (num_queries, 1))
    delta_phi /= np.linalg.norm(delta_phi, axis=1).max()
    return hypotheses, delta_phi


def _model():
    from richpref.learning import ObservationModel

    return ObservationModel("rich", beta_c=5.65, beta_f=2.5)


def _median_time(fn, repeats: int) -> float:
    import numpy as np

    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def _loop_volume_removal(hypotheses, delta_phi, model, probs):
    """The authors' structure: loop over queries, choices and features; vectorised over theta."""
    import numpy as np

    scores = np.empty(delta_phi.shape[0])
    for q in range(delta_phi.shape[0]):
        utility = hypotheses @ delta_phi[q]
        magnitude = np.abs(hypotheses * delta_phi[q])
        denominator = np.exp(model.beta_f * magnitude).sum(axis=1)
        total = 0.0
        for sign in (1.0, -1.0):
            p_choice = 1.0 / (1.0 + np.exp(-sign * model.beta_c * utility))
            for f in range(delta_phi.shape[1]):
                p_feature = np.exp(model.beta_f * magnitude[:, f]) / denominator
                p_bar = float(np.dot(probs, p_choice * p_feature))
                total += p_bar * (1.0 - p_bar)
        scores[q] = total
    return scores


def case_single(repeats: int) -> dict:
    import numpy as np

    from richpref.experiments.users import make_users
    from richpref.learning import Learner, PoolScorer

    hypotheses, delta_phi = _problem(2000)
    model = _model()
    start = time.perf_counter()
    scorer = PoolScorer(hypotheses, delta_phi, model, "volume_removal")
    build = time.perf_counter() - start
    learner = Learner(None, None, model, scorer=scorer)
    prior_step = _median_time(learner.select, repeats)
    users = make_users(model, hypotheses[[7]], seed=1)
    for _ in range(10):
        query = learner.select()
        choice, feature = users[0].answer(delta_phi[query])
        learner.observe(choice, feature)
    later_step = _median_time(learner.select, repeats)
    observe = _median_time(lambda: learner.observe(0, 3, query_index=5), repeats)
    weights = learner.probabilities.astype(np.float32)
    sgemv = _median_time(lambda: scorer._table @ weights, repeats)

    probs = learner.probabilities
    sample = np.arange(0, delta_phi.shape[0], delta_phi.shape[0] // 300)
    start = time.perf_counter()
    reference = _loop_volume_removal(hypotheses, delta_phi[sample], model, probs)
    loop_time = (time.perf_counter() - start) * delta_phi.shape[0] / sample.size
    fast = scorer.scores(probs[None])[0][sample]
    fast64 = PoolScorer(
        hypotheses, delta_phi[sample], model, "volume_removal", dtype=np.float64
    ).scores(probs[None])[0]
    return {
        "table_build_s": build,
        "table_gib": scorer.table_bytes / 2**30,
        "select_prior_ms": prior_step * 1e3,
        "select_after_10_ms": later_step * 1e3,
        "sgemv_ms": sgemv * 1e3,
        "select_over_sgemv": later_step / sgemv,
        "near_tie_window": scorer.near_tie,
        "observe_ms": observe * 1e3,
        "loop_select_s_extrapolated": loop_time,
        "loop_queries_timed": int(sample.size),
        "speedup_vs_loop": loop_time / later_step,
        "max_abs_diff_float32_vs_loop": float(np.max(np.abs(fast - reference))),
        "max_abs_diff_float64_vs_loop": float(np.max(np.abs(fast64 - reference))),
        "max_score": float(reference.max()),
    }


def case_batch(repeats: int, num_runs: int = 100) -> dict:
    import numpy as np

    from richpref.experiments.users import make_users
    from richpref.learning import Learner, PoolScorer

    hypotheses, delta_phi = _problem(2000)
    model = _model()
    scorer = PoolScorer(hypotheses, delta_phi, model, "volume_removal")
    learner = Learner(None, None, model, scorer=scorer, num_runs=num_runs)
    truths = np.arange(num_runs) % 20
    users = make_users(model, hypotheses[truths], seed=2)
    times = []
    from richpref.experiments.users import answer_batch

    for _ in range(max(repeats, 5)):
        start = time.perf_counter()
        queries = learner.select()
        choices, features = answer_batch(users, delta_phi[queries])
        learner.observe(choices, features)
        times.append(time.perf_counter() - start)
    step = float(np.median(times))
    select = _median_time(learner.select, repeats)
    weights = learner.probabilities.astype(np.float32)
    gemm = _median_time(lambda: scorer._table @ weights.T, repeats)
    return {
        "num_runs": num_runs,
        "step_s": step,
        "per_run_ms": step / num_runs * 1e3,
        "select_s": select,
        "select_only_ms_per_run": select / num_runs * 1e3,
        "gemm_s": gemm,
        "select_over_gemm": select / gemm,
        "step_over_gemm": step / gemm,
    }


def case_stream(repeats: int, num_hypotheses: int = 8000, num_queries: int = 4775) -> dict:
    from richpref.learning import Learner, PoolScorer

    hypotheses, delta_phi = _problem(num_hypotheses, num_queries)
    model = _model()
    out = {}
    for acquisition, prefix in (("volume_removal", ""), ("information_gain", "information_gain_")):
        start = time.perf_counter()
        cached = PoolScorer(hypotheses, delta_phi, model, acquisition, memory_budget=2**40)
        build = time.perf_counter() - start
        below = cached.table_bytes - 1
        out[prefix + "table_gib"] = cached.table_bytes / 2**30
        out[prefix + "table_build_s"] = build
        cached_step = _median_time(
            Learner(None, None, model, acquisition, scorer=cached).select, repeats
        )
        del cached
        kernels = ("jax", "numpy") if not prefix else ("jax",)
        scorers = {
            kernel: PoolScorer(
                hypotheses, delta_phi, model, acquisition, memory_budget=below, kernel=kernel
            )
            for kernel in kernels
        }
        jax_learner = Learner(None, None, model, acquisition, scorer=scorers["jax"])
        jax_learner.select()  # compiles the kernel
        jax_step = _median_time(jax_learner.select, repeats)
        out.update(
            {
                prefix + "cached_select_s": cached_step,
                prefix + "streamed_select_s": jax_step,
                prefix + "streamed_over_cached": jax_step / cached_step,
                prefix + "stream_kernel": scorers["jax"].stream_kernel,
                prefix + "streamed_near_tie_window": scorers["jax"].near_tie,
            }
        )
        if "numpy" in scorers:
            numpy_learner = Learner(None, None, model, acquisition, scorer=scorers["numpy"])
            numpy_step = _median_time(numpy_learner.select, 1)
            # both re-score their near-ties exactly, so they must choose the same query
            same = jax_learner.select() == numpy_learner.select()
            out.update(
                {
                    prefix + "numpy_streamed_select_s": numpy_step,
                    prefix + "numpy_over_cached": numpy_step / cached_step,
                    prefix + "numpy_stream_kernel": scorers["numpy"].stream_kernel,
                    prefix + "same_query_selected": bool(same),
                }
            )
        del scorers, jax_learner
    return out


def case_stream_scaling(repeats: int, num_queries: int = 4775) -> dict:
    """The streamed step's cost per (hypothesis, query) pair, and the cached step, by size.

    2000, 8000 and 20,000 hypotheses (issue 26: flat in N, at most 3x cached).
    """
    from richpref.learning import Learner, PoolScorer

    model = _model()
    out = {}
    for num_hypotheses in (2000, 8000, 20000):
        hypotheses, delta_phi = _problem(num_hypotheses, num_queries)
        for acquisition in ("volume_removal", "information_gain"):
            key = f"{acquisition}/{num_hypotheses}"
            cached = PoolScorer(hypotheses, delta_phi, model, acquisition, memory_budget=2**40)
            cached_step = _median_time(
                Learner(None, None, model, acquisition, scorer=cached).select, repeats
            )
            below = cached.table_bytes - 1
            del cached
            streamed = PoolScorer(hypotheses, delta_phi, model, acquisition, memory_budget=below)
            learner = Learner(None, None, model, acquisition, scorer=streamed)
            learner.select()  # compiles
            step = _median_time(learner.select, repeats)
            out[key] = {
                "cached_select_s": cached_step,
                "streamed_select_s": step,
                "streamed_over_cached": step / cached_step,
                "streamed_ns_per_pair": 1e9 * step / (num_hypotheses * num_queries),
                "stream_kernel": streamed.stream_kernel,
            }
            print(key, json.dumps(out[key]), file=sys.stderr, flush=True)
            del streamed, learner
    return out


def case_large(repeats: int, num_queries: int = 4775) -> dict:
    from richpref.learning import Learner, PoolScorer

    hypotheses, delta_phi = _problem(20000, num_queries)
    model = _model()
    start = time.perf_counter()
    scorer = PoolScorer(hypotheses, delta_phi, model, "volume_removal")
    build = time.perf_counter() - start
    out = {
        "memory_budget_gib": scorer.memory_budget / 2**30,
        "table_gib": scorer.table_bytes / 2**30,
        "cached": scorer.cached,
        "table_build_s": build,
        "select_s": _median_time(Learner(None, None, model, scorer=scorer).select, repeats),
    }
    del scorer
    streamed = Learner(hypotheses, delta_phi, model, memory_budget=0)
    start = time.perf_counter()
    streamed.select()
    out["streamed_first_select_s"] = time.perf_counter() - start  # with the kernel's compilation
    out["streamed_select_s"] = _median_time(streamed.select, 1)
    return out


def case_half(repeats: int, num_runs: int = 10, steps: int = 20) -> dict:
    import jax.numpy as jnp
    import ml_dtypes
    import numpy as np

    from richpref.experiments.users import answer_batch, make_users
    from richpref.learning import Learner, PoolScorer

    hypotheses, delta_phi = _problem(2000)
    model = _model()
    exact = PoolScorer(hypotheses, delta_phi, model, "volume_removal", dtype=np.float64)
    learner = Learner(None, None, model, scorer=exact, num_runs=num_runs)
    users = make_users(model, hypotheses[np.arange(num_runs) * 97], seed=3)
    beliefs = []
    for _ in range(steps):
        beliefs.append(learner.probabilities.copy())
        queries = learner.select()
        learner.observe(*answer_batch(users, delta_phi[queries]))
    beliefs = np.concatenate(beliefs)  # (steps * runs, H)
    table = exact._table  # (Q K, H) float64
    k = exact.num_moments

    def scores(t: np.ndarray) -> np.ndarray:
        expected = (t.astype(np.float64) @ beliefs.T).T.reshape(len(beliefs), -1, k)
        return exact.acquisition.score(model, expected)

    reference = scores(table)
    best = reference.argmax(axis=1)
    out = {"beliefs": len(beliefs)}
    for name, dtype in (
        ("float32", np.float32),
        ("float16", np.float16),
        ("bfloat16", ml_dtypes.bfloat16),
    ):
        rounded = table.astype(dtype)
        got = scores(rounded)
        error = np.abs(got - reference).max(axis=1)
        gap = np.sort(reference, axis=1)[:, -2:]
        out[name] = {
            "max_abs_score_error": float(error.max()),
            "best_query_changed_fraction": float(np.mean(got.argmax(axis=1) != best)),
            "queries_within_4x_error_of_best_median": float(
                np.median(
                    np.sum(reference >= reference.max(1, keepdims=True) - 4 * error[:, None], 1)
                )
            ),
            "top_two_gap_median": float(np.median(gap[:, 1] - gap[:, 0])),
        }
    weights = beliefs[0].astype(np.float32)
    t32 = table.astype(np.float32)
    out["sgemv_float32_s"] = _median_time(lambda: t32 @ weights, repeats)
    t16 = jnp.asarray(table.astype(np.float16))
    w16 = jnp.asarray(weights)
    product = jax_product(jnp)
    product(t16, w16).block_until_ready()
    out["jax_float16_product_s"] = _median_time(
        lambda: product(t16, w16).block_until_ready(), repeats
    )
    return out


def jax_product(jnp):
    """A float16 table times float32 weights, accumulated in float32, compiled."""
    import jax

    return jax.jit(lambda t, w: jnp.dot(t, w.astype(t.dtype), preferred_element_type=jnp.float32))


CASES = {
    "single": (case_single, "1"),
    "batch": (case_batch, None),
    "stream": (case_stream, None),
    "half": (case_half, None),
    "large": (case_large, None),
    "stream_scaling": (case_stream_scaling, None),
}


def _run_case(name: str, repeats: int) -> dict:
    fn, threads = CASES[name]
    if threads is not None:
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[var] = threads
    result = fn(repeats)
    import resource

    result["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    result["blas_threads"] = threads or "all"
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--case", choices=sorted(CASES), action="append")
    parser.add_argument("--inner", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.inner:
        print(json.dumps(_run_case(args.inner, args.repeats)))
        return
    report = {"date": time.strftime("%Y-%m-%d"), **machine(), "python": platform.python_version()}
    print(json.dumps(report), flush=True)
    for name in args.case or list(CASES):
        out = subprocess.run(
            [sys.executable, __file__, "--inner", name, "--repeats", str(args.repeats)],
            check=True,
            capture_output=True,
            text=True,
        )
        report[name] = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{name}: {json.dumps(report[name], indent=2)}", flush=True)
    print(json.dumps(report))


if __name__ == "__main__":
    main()

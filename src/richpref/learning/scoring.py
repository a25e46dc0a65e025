"""Scoring a whole query pool for a batch of beliefs, fast.

The moments ``M`` an :class:`~richpref.learning.acquisition.Acquisition` needs depend only on
the pool and the observation model, never on the belief, so :class:`PoolScorer` computes them
once, keeps them as one ``(num_queries * num_moments, num_hypotheses)`` matrix when it fits the
memory budget, and scores ``num_runs`` beliefs with a single matrix product of it with the
``(num_hypotheses, num_runs)`` beliefs. The budget follows the memory the machine has free
(:func:`richpref.resources.default_memory_budget`, overridable). When the table does not fit,
the moments are streamed: recomputed in query chunks at every call, so memory stays bounded,
by :mod:`richpref.learning.fused` (the same equations laid out feature by feature, compiled
with ``jax.jit`` in float32) where it covers the problem, else by the acquisition's own moments
traced by JAX, or in float64 NumPy where JAX is absent or float32 is not exact enough.
Hypotheses whose probability is at most ``prune_tol`` times the run's largest, in every run,
are left out of the product (with the default ``prune_tol = 0`` only exact zeros are, which
changes nothing; with ``prune_tol = 1e-12`` the scores change by at most ~1e-12 per hypothesis
left out).

One piece above 500 lines: the cached table, the streamed kernels and the exact float64
re-scoring of near-ties are forms of one computation that must pick the same query, and the
choice between them (memory, kernel, pruning) is made in one class.
"""

from __future__ import annotations

import functools
import importlib.util
import math
from typing import Literal

import numpy as np

from richpref.learning import fused
from richpref.learning._validation import check_delta_phi, check_hypotheses
from richpref.learning.acquisition import Acquisition, get_acquisition
from richpref.learning.observation import ObservationModel
from richpref.resources import default_memory_budget

Kernel = Literal["auto", "jax", "numpy"]
CHUNK_BYTES = 64 * 2**20
"""Target size of one float64 chunk of moments computed on the fly by NumPy."""
STREAM_QUERIES = 64
"""Queries per iteration of the compiled streaming kernel (its intermediates stay in cache)."""
STREAM_GROUP = 64
"""Iterations per call of the compiled kernel; each call's expectations are then finished."""
EXACT_ROWS_BYTES = 256 * 2**20
"""The most memory the float64 copies of candidates' table rows take at once (re-scoring)."""
FUSED_ARRAY_BYTES = 4 * 2**20
"""Target size of one ``(queries, hypotheses)`` float64 array of the NumPy fused kernel."""
_HYPOTHESIS_BUCKET = 256
NEAR_TIE = 1e-6
"""The smallest near-tie window (relative to ``max(1, |best score|)``): scores this close to a
run's best are re-scored exactly before choosing (see :attr:`PoolScorer.near_tie`)."""
TIE_MARGIN = 4.0
""":attr:`PoolScorer.near_tie` is this many times the largest rounding error measured."""
_CALIBRATION_QUERIES = 64
_GATHER_FRACTION = 1 / 3
NEGLIGIBLE_WEIGHT = 1e-18
""":meth:`PoolScorer.exact_scores` leaves out hypotheses whose probability is at most this
times the largest: together they move a score by at most ~1e-18 x num_hypotheses of the
largest weight's share, far inside the 1e-12 within which the learner treats exact scores as
tied. With sharp but finite betas (100) the belief collapses without exact zeros, and every
query then ties near zero: re-scoring them over all hypotheses cost ~0.3 s per step."""


class PoolScorer:
    """Scores every query of a pool under one acquisition and observation model.

    Args:
        hypotheses: unit-norm weights, shape ``(num_hypotheses, num_features)``.
        delta_phi: the pool's feature differences, shape ``(num_queries, num_features)``.
        model: the learner's observation model.
        acquisition: an :class:`Acquisition` or its name.
        dtype: precision of the cached table and of the matrix product (float32 is about twice
            as fast and agrees with float64 to ~1e-6 relative; see ``BENCHMARKS.md``).
        memory_budget: the largest table to cache, in bytes; above it, moments are streamed
            (recomputed in chunks at every call). ``None``: half the memory free now, or the
            environment's ``RICHPREF_MEMORY_BUDGET`` (:mod:`richpref.resources`).
        prune_tol: hypotheses with probability ``<= prune_tol * max_theta b_r(theta)`` in every
            run ``r`` are skipped; must be in [0, 1).
        kernel: how uncached moments are computed: ``"jax"`` (the kernel compiled by
            ``jax.jit``, in float32), ``"numpy"`` (float64 NumPy chunks, several times slower),
            or ``"auto"``: JAX where it is installed and the model has finite betas and no
            ``epsilon`` (eq. 8's skip indicator thresholds probabilities, and float32 rounding
            would flip it for the (theta, q) pairs at its edge) and the acquisition is not the
            authors' code's (also a threshold); NumPy otherwise.
    """

    def __init__(
        self,
        hypotheses: np.ndarray,
        delta_phi: np.ndarray,
        model: ObservationModel,
        acquisition: str | Acquisition = "volume_removal",
        *,
        dtype: type[np.floating] | np.dtype = np.float32,
        memory_budget: int | None = None,
        prune_tol: float = 0.0,
        kernel: Kernel = "auto",
    ) -> None:
        self.hypotheses = check_hypotheses(hypotheses)
        self.delta_phi = check_delta_phi(delta_phi, self.hypotheses.shape[1])
        self.model = model
        self.acquisition = get_acquisition(acquisition)
        self.acquisition.check(model)
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype must be float32 or float64, got {self.dtype}.")
        if not 0.0 <= prune_tol < 1.0:
            raise ValueError(f"prune_tol must be in [0, 1), got {prune_tol}.")
        self.prune_tol = float(prune_tol)
        if kernel not in ("auto", "jax", "numpy"):
            raise ValueError(f"kernel must be 'auto', 'jax' or 'numpy', got {kernel!r}.")
        self.kernel = _resolve_kernel(kernel, self.acquisition, model)
        # The fused kernel (richpref.learning.fused) where it covers the objective, the model
        # and the logits' range: compiled in float32, and in float64 for NumPy and re-scoring.
        self._fused = {
            dtype: fused.supports(self.acquisition, model, self.hypotheses, self.delta_phi, dtype)
            for dtype in (np.float32, np.float64)
        }
        self.num_moments = self.acquisition.num_moments(model, self.num_features)
        self.table_bytes = self.num_hypotheses * self.num_queries * self.num_moments
        self.table_bytes *= self.dtype.itemsize
        if memory_budget is None:
            memory_budget = default_memory_budget()
        elif int(memory_budget) != memory_budget or memory_budget < 0:
            raise ValueError(f"memory_budget must be a number of bytes >= 0, got {memory_budget}.")
        self.memory_budget = int(memory_budget)
        self._table: np.ndarray | None = None
        if self.table_bytes <= self.memory_budget:
            self._table = self._build_table()
        self.near_tie = self._calibrate_near_tie()

    @property
    def num_hypotheses(self) -> int:
        """Size of the hypothesis set."""
        return self.hypotheses.shape[0]

    @property
    def num_queries(self) -> int:
        """Size of the pool."""
        return self.delta_phi.shape[0]

    @property
    def num_features(self) -> int:
        """Number of features."""
        return self.hypotheses.shape[1]

    @property
    def cached(self) -> bool:
        """Whether the moment table is held in memory."""
        return self._table is not None

    @property
    def stream_kernel(self) -> str | None:
        """How uncached moments are computed at every call; ``None`` when the table is cached.

        ``"fused"``: :mod:`~richpref.learning.fused` compiled (float32); ``"traced"``:
        :meth:`Acquisition.moments` compiled (float32); ``"fused-numpy"``: the fused kernel in
        float64 NumPy; ``"numpy"``: :meth:`Acquisition.moments` in float64 NumPy. Exact
        re-scoring (:meth:`exact_scores`) uses the fused kernel in float64 wherever it covers
        the problem.
        """
        if self.cached or self.num_moments == 0:
            return None
        if self.kernel == "jax":
            return "fused" if self._fused[np.float32] else "traced"
        return "fused-numpy" if self._fused[np.float64] else "numpy"

    def _calibrate_near_tie(self) -> float:
        """The near-tie window of :attr:`near_tie`, from the rounding error measured here.

        Scores of up to 64 evenly spaced queries under the uniform belief (where the error is
        largest: every hypothesis adds rounding) are compared with :meth:`exact_scores`; the
        window is :data:`TIE_MARGIN` times the largest difference relative to ``max(1,
        |best|)``, and never below :data:`NEAR_TIE`. Two candidates' errors add, so a margin
        of 4 leaves twice the worst case seen. Compiled float32 moments round ~3x more than a
        float32 table of float64 moments, information gain's differences of entropies more
        than volume removal.
        """
        if not self.acquisition.uses_scores:
            return NEAR_TIE
        step = max(1, self.num_queries // _CALIBRATION_QUERIES)
        sample = np.arange(0, self.num_queries, step)[:_CALIBRATION_QUERIES]
        uniform = np.full(self.num_hypotheses, 1.0 / self.num_hypotheses)
        exact = self.exact_scores(uniform, sample)
        fast = self._apply(uniform[None], lambda m: self.acquisition.score(self.model, m), sample)
        error = np.max(np.abs(fast[0] - exact)) / max(1.0, float(np.max(np.abs(exact))))
        return float(max(NEAR_TIE, TIE_MARGIN * error))

    def _query_chunks(self, num_rows: int) -> list[slice]:
        per_query = max(1, num_rows * self.num_moments * 8 * 4)  # float64 and temporaries
        size = max(1, min(self.num_queries, CHUNK_BYTES // per_query))
        return [slice(s, min(s + size, self.num_queries)) for s in range(0, self.num_queries, size)]

    def _moments(self, rows: np.ndarray | slice, queries: slice) -> np.ndarray:
        moments = self.acquisition.moments(
            self.model, self.hypotheses[rows], self.delta_phi[queries]
        )
        return moments.reshape(moments.shape[0], -1).astype(self.dtype, copy=False)

    def _build_table(self) -> np.ndarray:
        k = self.num_moments
        # Stored transposed, (num_queries * num_moments, num_hypotheses): a query's moments are
        # contiguous rows, so exact re-scoring of a few candidates reads little memory.
        table = np.empty((self.num_queries * k, self.num_hypotheses), dtype=self.dtype)
        for chunk in self._query_chunks(self.num_hypotheses):
            table[chunk.start * k : chunk.stop * k] = self._moments(slice(None), chunk).T
        return table

    def exact_scores(self, belief_probs: np.ndarray, queries: np.ndarray) -> np.ndarray:
        """Scores of some queries for one belief, accumulated in float64 in a fixed order.

        Unlike :meth:`scores`, whose float32 matrix product rounds differently for different
        batch sizes, the result depends only on the belief and the query: identical queries
        get identical scores. It uses the cached table when there is one (float32 moments,
        float64 sums), else recomputes the moments in float64 (by :mod:`~richpref.learning.
        fused` where it covers the problem). :class:`~richpref.learning.Learner` uses it
        (through :meth:`exact_pair_scores`) to break near-ties reproducibly.

        Args:
            belief_probs: shape ``(num_hypotheses,)``.
            queries: indices into the pool, shape ``(k,)``.

        Returns:
            Shape ``(k,)``.
        """
        expected = self.exact_expected_moments(belief_probs, queries)
        return self.acquisition.score(self.model, expected)

    def exact_pair_scores(
        self, belief_probs: np.ndarray, runs: np.ndarray, queries: np.ndarray
    ) -> np.ndarray:
        """:meth:`exact_scores` of (run, query) pairs of a batch: each the same as alone.

        Args:
            belief_probs: the batch's beliefs, shape ``(num_runs, num_hypotheses)``.
            runs: the run of each pair, shape ``(P,)``.
            queries: the query of each pair, shape ``(P,)``.

        Returns:
            Shape ``(P,)``: pair ``p`` scores ``queries[p]`` under ``belief_probs[runs[p]]``.
        """
        expected = self.exact_pair_moments(belief_probs, runs, queries)
        return self.acquisition.score(self.model, expected)

    def exact_pair_moments(
        self, belief_probs: np.ndarray, runs: np.ndarray, queries: np.ndarray
    ) -> np.ndarray:
        """The expectations behind :meth:`exact_pair_scores`: ``(P, num_moments)``, float64.

        Pair ``p`` gets exactly :meth:`exact_expected_moments` of ``belief_probs[runs[p]]``
        and ``queries[p]``. With a cached table and beliefs spread over most hypotheses, the
        table rows of the pairs' queries are converted to float64 once for the batch
        (NumPy's conversion costs several times the float64 sums that follow) and the pairs
        are summed query by query (a query's rows stay in cache while its runs are summed),
        each pair by the same fixed-shape, 64-byte-aligned float64 product as alone.
        """
        runs = np.asarray(runs, dtype=np.int64)
        queries = np.asarray(queries, dtype=np.int64)
        out = np.empty((runs.size, self.num_moments))
        dense = np.zeros(runs.size, dtype=bool)
        if self._table is not None and self.num_moments > 0:
            spread = self._spread_runs(belief_probs)
            dense = spread[runs]
        for run in np.unique(runs[~dense]):
            mine = np.flatnonzero((runs == run) & ~dense)
            out[mine] = self.exact_expected_moments(belief_probs[run], queries[mine])
        if dense.any():
            pairs = np.flatnonzero(dense)
            out[pairs] = self._dense_pair_moments(belief_probs, runs[pairs], queries[pairs])
        return out

    def _live(self, belief_probs: np.ndarray) -> np.ndarray:
        """Hypotheses whose weight counts (exact zeros and negligible ones do not)."""
        return np.flatnonzero(belief_probs > NEGLIGIBLE_WEIGHT * belief_probs.max())

    def _spread_runs(self, belief_probs: np.ndarray) -> np.ndarray:
        """Which runs' beliefs are read through whole table rows (vs gathered hypotheses)."""
        peak = belief_probs.max(axis=1, keepdims=True)
        live = (belief_probs > NEGLIGIBLE_WEIGHT * peak).sum(axis=1)
        return (live > _GATHER_FRACTION * self.num_hypotheses) & (peak[:, 0] > 0)

    def _dense_weights(self, belief_probs: np.ndarray) -> np.ndarray:
        """``belief_probs`` with the negligible weights set to zero, float64, ``(H,)``."""
        weights = _aligned_zeros(1, self.num_hypotheses)[0, : self.num_hypotheses]
        live = self._live(belief_probs)
        weights[live] = belief_probs[live]
        return weights

    def _dense_pair_moments(self, belief_probs, runs, queries) -> np.ndarray:
        """Exact moments of pairs whose beliefs are spread, from float64 copies of the rows.

        Each pair is one float64 ``(K, H) @ (H,)`` product. Every query's block and every
        weight vector starts on a 64-byte boundary, so each product has the same shape and
        alignment whichever queries and runs share the batch: BLAS then takes the same path
        and rounds the same way.
        """
        k, h = self.num_moments, self.num_hypotheses
        union, position = np.unique(queries, return_inverse=True)
        weights = {run: self._dense_weights(belief_probs[run]) for run in np.unique(runs)}
        out = np.empty((runs.size, k))
        order = np.lexsort((runs, position))  # query by query: its block stays in cache
        # the float64 copies are made a slice of the union at a time, within EXACT_ROWS_BYTES
        per_slice = max(1, EXACT_ROWS_BYTES // (8 * k * h))
        for first in range(0, union.size, per_slice):
            held = union[first : first + per_slice]
            columns = (held[:, None] * k + np.arange(k)).ravel()
            rows = _aligned_zeros(held.size, k * h)
            rows[:, : k * h] = self._table[columns].reshape(held.size, k * h)
            blocks = [rows[i, : k * h].reshape(k, h) for i in range(held.size)]
            mine = order[(position[order] >= first) & (position[order] < first + held.size)]
            for p in mine:
                out[p] = blocks[position[p] - first] @ weights[runs[p]]
        return out

    def exact_expected_moments(self, belief_probs: np.ndarray, queries: np.ndarray) -> np.ndarray:
        """The expectations behind :meth:`exact_scores`: ``(k, num_moments)``, float64.

        ``belief_probs`` (shape ``(num_hypotheses,)``) need not sum to one: a mixture of
        scorers (:class:`~richpref.learning.online_beta.OnlineBetaLearner`) adds the
        expectations of its components' unnormalised slices.
        """
        k = self.num_moments
        queries = np.asarray(queries, dtype=np.int64)
        if not np.any(belief_probs > 0):
            return np.zeros((queries.size, k))
        if self._table is not None and self._spread_runs(belief_probs[None])[0]:
            # Most hypotheses count: each query's K rows, converted to float64, are summed
            # against the belief (the others weight zero) by one fixed-shape product, so a
            # query's value does not depend on the other queries or runs.
            return self._dense_pair_moments(belief_probs[None], np.zeros_like(queries), queries)
        # Exact zeros contribute exactly nothing; negligible weights nothing measurable.
        live = self._live(belief_probs)
        weights = belief_probs[live]
        if self._table is not None:
            # With oracle models most of the belief is exactly zero, and near-ties can span
            # the whole pool once the belief has collapsed: gather only the hypotheses still
            # believed possible.
            columns = (queries[:, None] * k + np.arange(k)).ravel()
            block = self._table[np.ix_(columns, live)]
            expected = np.einsum("ch,h->c", block, weights, dtype=np.float64)
            return expected.reshape(queries.size, k)
        if self._fused[np.float64]:
            return self._fused_numpy(live, weights[None], queries)[0]
        out = []
        for start in range(0, queries.size, 128):
            chunk = queries[start : start + 128]
            moments = self.acquisition.moments(
                self.model, self.hypotheses[live], self.delta_phi[chunk]
            )
            out.append(np.einsum("h,hqk->qk", weights, moments))
        return np.concatenate(out) if out else np.empty((0, k))

    def _fused_numpy(self, rows: np.ndarray, weights: np.ndarray, queries) -> np.ndarray:
        """Expectations by the fused kernel in float64 NumPy, in query chunks.

        Args:
            rows: the hypotheses that count, shape ``(A,)``.
            weights: their beliefs, shape ``(num_runs, A)``, float64.
            queries: indices into the pool, shape ``(k,)``, or a slice of it.

        Returns:
            Shape ``(num_runs, k, num_moments)``. For one run each sum runs over the
            hypotheses in a fixed order, so a query's value does not depend on the other
            queries asked for (the exact re-scoring relies on it).
        """
        hypotheses_t = np.ascontiguousarray(self.hypotheses[rows].T)
        delta_phi = self.delta_phi[queries]
        size = max(1, FUSED_ARRAY_BYTES // (8 * max(1, rows.size)))
        out = [
            fused.expected_moments(
                self.acquisition, self.model, hypotheses_t, delta_phi[s : s + size], weights
            )
            for s in range(0, delta_phi.shape[0], size)
        ]
        if not out:
            return np.empty((weights.shape[0], 0, self.num_moments))
        return np.concatenate(out, axis=1)

    def expected_moments(self, belief_probs: np.ndarray) -> np.ndarray:
        """Belief expectations of the moments, ``sum_theta b_r(theta) M[theta, q, k]``.

        Args:
            belief_probs: shape ``(num_runs, num_hypotheses)``.

        Returns:
            Shape ``(num_runs, num_queries, num_moments)``, float64.
        """
        return self._apply(belief_probs, lambda expected: expected)

    def scores(self, belief_probs: np.ndarray) -> np.ndarray:
        """The acquisition's score of every query for every belief.

        Args:
            belief_probs: shape ``(num_runs, num_hypotheses)``, rows summing to one.

        Returns:
            Shape ``(num_runs, num_queries)``, float64; higher is better.
        """
        return self._apply(belief_probs, lambda m: self.acquisition.score(self.model, m))

    def _apply(self, belief_probs: np.ndarray, finish, sample: np.ndarray | None = None):
        """``finish`` of the belief expectations of every query's moments (or ``sample``'s)."""
        belief_probs = np.asarray(belief_probs, dtype=np.float64)
        if belief_probs.ndim != 2 or belief_probs.shape[1] != self.num_hypotheses:
            raise ValueError(
                f"belief_probs must have shape (num_runs, {self.num_hypotheses}), "
                f"got {belief_probs.shape}."
            )
        num_runs, k = belief_probs.shape[0], self.num_moments
        relative = belief_probs / belief_probs.max(axis=1, keepdims=True)
        active = np.flatnonzero(relative.max(axis=0) > self.prune_tol)
        weights = belief_probs[:, active].astype(self.dtype)
        if sample is not None:
            return self._apply_sample(active, weights, finish, sample)
        if self._table is not None and active.size > _GATHER_FRACTION * self.num_hypotheses:
            if active.size < self.num_hypotheses:
                weights = np.zeros((num_runs, self.num_hypotheses), dtype=self.dtype)
                weights[:, active] = belief_probs[:, active]
            expected = (self._table @ weights.T).T.reshape(num_runs, self.num_queries, k)
            return np.asarray(finish(expected), dtype=np.float64)
        if self._table is None and self.kernel == "jax" and k > 0:
            return self._stream(active, weights, finish, self.delta_phi)
        if self._table is None and self._fused[np.float64] and k > 0:
            probs = weights.astype(np.float64)
            out = [
                np.asarray(finish(self._fused_numpy(active, probs, chunk)), dtype=np.float64)
                for chunk in self._query_chunks(active.size)
            ]
            return np.concatenate(out, axis=1)
        out = []
        for chunk in self._query_chunks(active.size):
            if self._table is not None:
                block = self._table[chunk.start * k : chunk.stop * k][:, active].T
            else:
                block = self._moments(active, chunk)
            expected = (weights @ block).reshape(num_runs, -1, k)
            out.append(np.asarray(finish(expected), dtype=np.float64))
        return np.concatenate(out, axis=1)

    def _apply_sample(self, active, weights, finish, sample: np.ndarray) -> np.ndarray:
        """:meth:`_apply` for the queries ``sample`` only, by the same kind of product."""
        k = self.num_moments
        if self._table is None and self.kernel == "jax" and k > 0:
            return self._stream(active, weights, finish, self.delta_phi[sample])
        if self._table is not None:
            columns = (sample[:, None] * k + np.arange(k)).ravel()
            block = self._table[columns][:, active].T
        elif self._fused[np.float64] and k > 0:
            expected = self._fused_numpy(active, weights.astype(np.float64), sample)
            return np.asarray(finish(expected), np.float64)
        else:
            block = self._moments(active, sample)
        return np.asarray(finish((weights @ block).reshape(weights.shape[0], -1, k)), np.float64)

    def _stream(self, active: np.ndarray, weights: np.ndarray, finish, delta_phi) -> np.ndarray:
        """The moments' expectations streamed through a compiled kernel, group by group.

        The fused kernel (:mod:`~richpref.learning.fused`) where it covers the problem, else
        :meth:`Acquisition.moments` traced. The active hypotheses are padded to a multiple of
        256 (weight zero) and the queries to a multiple of :data:`STREAM_QUERIES` (zero
        differences, dropped), so that the kernel is compiled for few shapes; each call
        computes :data:`STREAM_GROUP` chunks of queries in one compiled loop.

        Args:
            active: indices of the hypotheses that count, shape ``(A,)``.
            weights: their beliefs, shape ``(num_runs, A)``.
            finish: applied to each group's ``(num_runs, queries, K)`` expectations.
            delta_phi: the queries to score, shape ``(num_queries, num_features)``.

        Returns:
            Shape ``(num_runs, num_queries)`` (or ``finish``'s shape), float64.
        """
        import jax.numpy as jnp

        size = -(-active.size // _HYPOTHESIS_BUCKET) * _HYPOTHESIS_BUCKET
        hypotheses = np.zeros((size, self.num_features), np.float32)
        hypotheses[: active.size] = self.hypotheses[active]
        hypotheses[active.size :] = self.hypotheses[active[0]]
        padded = np.zeros((weights.shape[0], size), np.float32)
        padded[:, : active.size] = weights
        step, num_queries = STREAM_QUERIES, delta_phi.shape[0]
        chunks = -(-num_queries // step)
        padded_delta = np.zeros((chunks * step, self.num_features), np.float32)
        padded_delta[:num_queries] = delta_phi
        padded_delta = padded_delta.reshape(chunks, step, self.num_features)
        if self._fused[np.float32]:
            kernel = _compiled_fused(self.acquisition, self.model)
            hypotheses = jnp.asarray(hypotheses.T.copy())
        else:
            kernel = _compiled_reference(self.acquisition, self.model)
            hypotheses = jnp.asarray(hypotheses)
        padded = jnp.asarray(padded)
        out = []
        # Every group is dispatched before the first is read: JAX runs them asynchronously,
        # so the next group computes while this one is finished.
        pending = [
            kernel(hypotheses, jnp.asarray(padded_delta[group : group + STREAM_GROUP]), padded)
            for group in range(0, chunks, STREAM_GROUP)
        ]
        for expected in pending:
            out.append(np.asarray(finish(np.asarray(expected)), dtype=np.float64))
        return np.concatenate(out, axis=1)[:, :num_queries]


def _aligned_zeros(num_rows: int, row_size: int) -> np.ndarray:
    """Float64 zeros ``(num_rows, >= row_size)`` whose every row starts on a 64-byte boundary."""
    stride = -(-row_size // 8) * 8
    flat = np.zeros(num_rows * stride + 8)
    offset = (-flat.ctypes.data % 64) // 8
    return flat[offset : offset + num_rows * stride].reshape(num_rows, stride)


def _resolve_kernel(kernel: Kernel, acquisition: Acquisition, model: ObservationModel) -> str:
    """``"jax"`` or ``"numpy"``; ``"auto"`` is JAX where it is installed and exact enough."""
    if kernel == "jax" and importlib.util.find_spec("jax") is None:
        raise ImportError("kernel='jax' needs JAX: pip install jax (or use kernel='numpy').")
    if kernel != "auto":
        return kernel
    thresholds = model.epsilon is not None or acquisition.name == "authors_code_skip_volume_removal"
    oracle = math.isinf(model.beta_c) or (model.is_rich and math.isinf(model.beta_f))
    if thresholds or oracle or importlib.util.find_spec("jax") is None:
        return "numpy"
    return "jax"


def _compiled_loop(chunk_moments):
    """``jax.jit`` of ``chunk_moments`` mapped over chunks of queries: one call, one loop.

    ``chunk_moments(hypotheses, delta_phi (c, d), weights (R, H))`` gives ``(R, c, K)``; the
    compiled function maps ``(n, c, d)`` chunks to ``(R, n c, K)`` with ``jax.lax.map``, so
    that each chunk's temporaries stay in cache and Python dispatches once per group.
    """
    import jax
    import jax.numpy as jnp

    def run(hypotheses, chunks, weights):
        out = jax.lax.map(lambda delta: chunk_moments(hypotheses, delta, weights), chunks)
        out = jnp.moveaxis(out, 1, 0)  # (R, n, c, K)
        return out.reshape(out.shape[0], -1, out.shape[-1])

    return jax.jit(run)


@functools.cache
def _compiled_fused(acquisition: Acquisition, model: ObservationModel):
    """:func:`richpref.learning.fused.expected_moments` compiled (float32).

    Maps hypotheses transposed ``(d, H)``, chunks of differences ``(n, c, d)`` and weights
    ``(R, H)`` to the expectations ``(R, n c, K)``.
    """
    import jax.numpy as jnp

    def chunk(hypotheses_t, delta_phi, weights):
        return fused.expected_moments(acquisition, model, hypotheses_t, delta_phi, weights, jnp)

    return _compiled_loop(chunk)


@functools.cache
def _compiled_reference(acquisition: Acquisition, model: ObservationModel):
    """The acquisition's own moments, weighted by beliefs, compiled (float32).

    Maps hypotheses ``(H, d)``, chunks of differences ``(n, c, d)`` and weights ``(R, H)`` to
    the expectations ``(R, n c, K)``; the moments are :meth:`Acquisition.moments` itself,
    traced with ``xp=jax.numpy``: one kernel, not a copy. For what :mod:`~richpref.learning.
    fused` does not cover.
    """
    import jax.numpy as jnp

    def chunk(hypotheses, delta_phi, weights):
        moments = acquisition.moments(model, hypotheses, delta_phi, xp=jnp)
        return jnp.einsum("rh,hqk->rqk", weights, moments)

    return _compiled_loop(chunk)

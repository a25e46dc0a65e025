"""Scoring a whole query pool for a batch of beliefs, fast.

The moments ``M`` an :class:`~richpref.learning.acquisition.Acquisition` needs depend only on
the pool and the observation model, never on the belief, so :class:`PoolScorer` computes them
once, keeps them as one ``(num_queries * num_moments, num_hypotheses)`` matrix when it fits the
memory budget, and scores ``num_runs`` beliefs with a single matrix product of it with the
``(num_hypotheses, num_runs)`` beliefs. The budget follows the memory the machine has free
(:func:`richpref.resources.default_memory_budget`, overridable). When the table does not fit,
the moments are streamed: recomputed in query chunks at every call, by the same kernel
compiled with ``jax.jit`` (float32, fused) where that is exact enough, so memory stays bounded.
Hypotheses whose probability is at most ``prune_tol`` times the run's largest, in every run,
are left out of the product (with the default ``prune_tol = 0`` only exact zeros are, which
changes nothing; with ``prune_tol = 1e-12`` the scores change by at most ~1e-12 per hypothesis
left out).
"""

from __future__ import annotations

import functools
import importlib.util
import math
from typing import Literal

import numpy as np

from richpref.learning._validation import check_delta_phi, check_hypotheses
from richpref.learning.acquisition import Acquisition, get_acquisition
from richpref.learning.observation import ObservationModel
from richpref.resources import default_memory_budget

Kernel = Literal["auto", "jax", "numpy"]
CHUNK_BYTES = 64 * 2**20
"""Target size of one float64 chunk of moments computed on the fly by NumPy."""
STREAM_QUERIES = 16
"""Queries per call of the compiled streaming kernel (its intermediates stay in cache)."""
STREAM_GROUP = 64
"""Compiled chunks dispatched together before their scores are finished."""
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
        float64 sums), else recomputes the moments in float64. :class:`~richpref.learning.
        Learner` uses it to break near-ties reproducibly.

        Args:
            belief_probs: shape ``(num_hypotheses,)``.
            queries: indices into the pool, shape ``(k,)``.

        Returns:
            Shape ``(k,)``.
        """
        expected = self.exact_expected_moments(belief_probs, queries)
        return self.acquisition.score(self.model, expected)

    def exact_expected_moments(self, belief_probs: np.ndarray, queries: np.ndarray) -> np.ndarray:
        """The expectations behind :meth:`exact_scores`: ``(k, num_moments)``, float64.

        ``belief_probs`` (shape ``(num_hypotheses,)``) need not sum to one: a mixture of
        scorers (:class:`~richpref.learning.online_beta.OnlineBetaLearner`) adds the
        expectations of its components' unnormalised slices.
        """
        k = self.num_moments
        if not np.any(belief_probs > 0):
            return np.zeros((queries.size, k))
        # Exact zeros contribute exactly nothing; negligible weights nothing measurable.
        rows = np.flatnonzero(belief_probs > NEGLIGIBLE_WEIGHT * belief_probs.max())
        weights = belief_probs[rows]
        if self._table is not None:
            columns = (queries[:, None] * k + np.arange(k)).ravel()
            if rows.size > _GATHER_FRACTION * self.num_hypotheses:
                # Most hypotheses count: copy the candidates' contiguous rows whole (a fast
                # copy; a 2-D gather costs 3x more) and give the others weight zero.
                block = self._table[columns]
                weights = np.zeros(self.num_hypotheses)
                weights[rows] = belief_probs[rows]
            else:
                # With oracle models most of the belief is exactly zero, and near-ties can
                # span the whole pool once the belief has collapsed: gather only the
                # hypotheses still believed possible.
                block = self._table[np.ix_(columns, rows)]
            # float32 moments, float64 products and sums, in einsum's fixed order.
            expected = np.einsum("ch,h->c", block, weights, dtype=np.float64)
            return expected.reshape(queries.size, k)
        out = []
        for start in range(0, queries.size, 128):
            chunk = queries[start : start + 128]
            moments = self.acquisition.moments(
                self.model, self.hypotheses[rows], self.delta_phi[chunk]
            )
            out.append(np.einsum("h,hqk->qk", weights, moments))
        return np.concatenate(out) if out else np.empty((0, k))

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
        else:
            block = self._moments(active, sample)
        return np.asarray(finish((weights @ block).reshape(weights.shape[0], -1, k)), np.float64)

    def _stream(self, active: np.ndarray, weights: np.ndarray, finish, delta_phi) -> np.ndarray:
        """The moments' expectations streamed through the compiled kernel, chunk by chunk.

        The active hypotheses are padded to a multiple of 256 (weight zero) and the pool to a
        multiple of :data:`STREAM_QUERIES` (zero differences, dropped), so that the kernel is
        compiled for few shapes.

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
        queries = -(-num_queries // step) * step
        padded_delta = np.zeros((queries, self.num_features), np.float32)
        padded_delta[:num_queries] = delta_phi
        kernel = _compiled_chunk(self.acquisition, self.model)
        hypotheses, padded, delta_phi = map(jnp.asarray, (hypotheses, padded, padded_delta))
        out = []
        for group in range(0, queries, step * STREAM_GROUP):
            stop = min(group + step * STREAM_GROUP, queries)
            parts = [
                kernel(hypotheses, delta_phi[s : s + step], padded)
                for s in range(group, stop, step)
            ]
            expected = np.concatenate([np.asarray(part) for part in parts], axis=1)
            out.append(np.asarray(finish(expected), dtype=np.float64))
        return np.concatenate(out, axis=1)[:, :num_queries]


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


@functools.cache
def _compiled_chunk(acquisition: Acquisition, model: ObservationModel):
    """The acquisition's moments for a chunk of queries, weighted by beliefs, under ``jax.jit``.

    The function maps hypotheses ``(H, d)``, differences ``(Q_chunk, d)`` and weights ``(R,
    H)`` (float32) to the expectations ``(R, Q_chunk, K)``; the moments are
    :meth:`Acquisition.moments` itself, traced with ``xp=jax.numpy``: one kernel, not a copy.
    """
    import jax
    import jax.numpy as jnp

    def chunk(hypotheses, delta_phi, weights):
        moments = acquisition.moments(model, hypotheses, delta_phi, xp=jnp)
        return jnp.einsum("rh,hqk->rqk", weights, moments)

    return jax.jit(chunk)

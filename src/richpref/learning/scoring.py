"""Scoring a whole query pool for a batch of beliefs, fast.

The moments ``M`` an :class:`~richpref.learning.acquisition.Acquisition` needs depend only on
the pool and the observation model, never on the belief, so :class:`PoolScorer` computes them
once, keeps them as one ``(num_queries * num_moments, num_hypotheses)`` matrix when it fits the
memory budget, and scores ``num_runs`` beliefs with a single matrix product of it with the
``(num_hypotheses, num_runs)`` beliefs. When the table
does not fit it is recomputed in query chunks at every call instead, so memory stays bounded.
Hypotheses whose probability is at most ``prune_tol`` times the run's largest, in every run,
are left out of the product (with the default ``prune_tol = 0`` only exact zeros are, which
changes nothing; with ``prune_tol = 1e-12`` the scores change by at most ~1e-12 per hypothesis
left out).
"""

from __future__ import annotations

import numpy as np

from richpref.learning._validation import check_delta_phi, check_hypotheses
from richpref.learning.acquisition import Acquisition, get_acquisition
from richpref.learning.observation import ObservationModel

DEFAULT_MEMORY_BUDGET = 4 * 2**30
"""Largest cached moment table, in bytes (4 GiB)."""
CHUNK_BYTES = 64 * 2**20
"""Target size of one float64 chunk of moments computed on the fly."""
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
        memory_budget: the largest table to cache, in bytes; above it, moments are recomputed
            in chunks at every call.
        prune_tol: hypotheses with probability ``<= prune_tol * max_theta b_r(theta)`` in every
            run ``r`` are skipped; must be in [0, 1).
    """

    def __init__(
        self,
        hypotheses: np.ndarray,
        delta_phi: np.ndarray,
        model: ObservationModel,
        acquisition: str | Acquisition = "volume_removal",
        *,
        dtype: type[np.floating] | np.dtype = np.float32,
        memory_budget: int = DEFAULT_MEMORY_BUDGET,
        prune_tol: float = 0.0,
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
        self.num_moments = self.acquisition.num_moments(model, self.num_features)
        self.table_bytes = self.num_hypotheses * self.num_queries * self.num_moments
        self.table_bytes *= self.dtype.itemsize
        self._table: np.ndarray | None = None
        if self.table_bytes <= memory_budget:
            self._table = self._build_table()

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
        # Exact zeros contribute exactly nothing; negligible weights nothing measurable.
        rows = np.flatnonzero(belief_probs > NEGLIGIBLE_WEIGHT * belief_probs.max())
        weights = belief_probs[rows]
        k = self.num_moments
        if self._table is not None:
            columns = (queries[:, None] * k + np.arange(k)).ravel()
            # Gather only the candidates' rows at the hypotheses still believed possible: with
            # oracle models most of the belief is exactly zero, and near-ties can span the
            # whole pool once the belief has collapsed.
            block = self._table[np.ix_(columns, rows)].astype(np.float64)
            expected = np.einsum("ch,h->c", block, weights).reshape(queries.size, k)
            return self.acquisition.score(self.model, expected)
        out = []
        for start in range(0, queries.size, 128):
            chunk = queries[start : start + 128]
            moments = self.acquisition.moments(
                self.model, self.hypotheses[rows], self.delta_phi[chunk]
            )
            out.append(self.acquisition.score(self.model, np.einsum("h,hqk->qk", weights, moments)))
        return np.concatenate(out) if out else np.empty(0)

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

    def _apply(self, belief_probs: np.ndarray, finish) -> np.ndarray:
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
        if self._table is not None and active.size > _GATHER_FRACTION * self.num_hypotheses:
            if active.size < self.num_hypotheses:
                weights = np.zeros((num_runs, self.num_hypotheses), dtype=self.dtype)
                weights[:, active] = belief_probs[:, active]
            expected = (self._table @ weights.T).T.reshape(num_runs, self.num_queries, k)
            return np.asarray(finish(expected), dtype=np.float64)
        out = []
        for chunk in self._query_chunks(active.size):
            if self._table is not None:
                block = self._table[chunk.start * k : chunk.stop * k][:, active].T
            else:
                block = self._moments(active, chunk)
            expected = (weights @ block).reshape(num_runs, -1, k)
            out.append(np.asarray(finish(expected), dtype=np.float64))
        return np.concatenate(out, axis=1)

"""The active learner over a particle belief (:mod:`richpref.learning.particles`).

:class:`ParticleLearner` selects by scoring the pool with the belief's distinct particles and
their weights, and observes answers by the particle filter's update (reweighting, then
resampling and Metropolis-Hastings rejuvenation when the weights degenerate), with
:class:`~richpref.learning.Learner`'s unbatched API.
"""

from __future__ import annotations

import numpy as np

from richpref.learning._validation import (
    as_float_array,
    check_delta_phi,
    check_indices,
)
from richpref.learning.acquisition import Acquisition, get_acquisition
from richpref.learning.learner import Observation, best_queries
from richpref.learning.metrics import CLOSE_THRESHOLD
from richpref.learning.observation import (
    ObservationModel,
    check_answers,
)
from richpref.learning.particles import (
    DEFAULT_NUM_PARTICLES,
    ParticleBelief,
    ParticleConfig,
    from_particles,
    init,
    measures,
    update,
)
from richpref.learning.scoring import Kernel, PoolScorer


class ParticleLearner:
    """An active learner whose belief is a :class:`ParticleBelief` (one run).

    Args:
        delta_phi: the pool's feature differences, shape ``(num_queries, num_features)``.
        model: the learner's model of the user (beta_m, epsilon_m).
        acquisition: any key of :data:`~richpref.learning.acquisition.ACQUISITIONS`, or an
            :class:`~richpref.learning.acquisition.Acquisition`.
        num_particles: ``N``; :data:`DEFAULT_NUM_PARTICLES` unless ``particles`` is given.
        particles: initial particles, unit rows of shape ``(num_particles, num_features)``,
            taken as draws from the uniform prior; drawn from the seed by default.
        seed: an int or ``SeedSequence``; it spawns independent streams for the initial
            particles, the filter (resampling, MH) and random selection.
        config: the filter's settings.
        kernel: the scorer's (:class:`~richpref.learning.PoolScorer`); ``"jax"`` streams
            oracle models through the compiled kernel too (``"auto"`` keeps them on NumPy's,
            exact but ~5x slower; near-ties are re-scored in float64 either way).

    Selection scores the pool with the current distinct particles and their weights
    (:meth:`~richpref.learning.PoolScorer.scores`, without a cached table as the particles
    move) and picks the highest-scoring unasked query. As in
    :class:`~richpref.learning.Learner`, the candidates within the scorer's
    :attr:`~richpref.learning.PoolScorer.near_tie` of the maximum are re-scored in float64
    (:meth:`~richpref.learning.PoolScorer.exact_scores`, whatever precision the pool scorer
    streams in) and the lowest index among exact ties wins. ``"random"`` draws uniformly among
    the unasked queries with the learner's own stream. A query is never re-asked.

    Example:
        >>> import numpy as np
        >>> from richpref.learning import ObservationModel, ParticleLearner
        >>> pool = np.random.default_rng(1).normal(size=(20, 3))
        >>> learner = ParticleLearner(pool, ObservationModel("rich"), num_particles=300)
        >>> query = learner.select()
        >>> learner.observe(choice=0, feature=2)
        >>> learner.num_observed, learner.hypotheses.shape
        (1, (300, 3))
    """

    def __init__(
        self,
        delta_phi: np.ndarray,
        model: ObservationModel,
        acquisition: str | Acquisition = "volume_removal",
        *,
        num_particles: int | None = None,
        particles: np.ndarray | None = None,
        seed: int | np.random.SeedSequence | None = 0,
        config: ParticleConfig | None = None,
        kernel: Kernel = "auto",
    ) -> None:
        if not isinstance(model, ObservationModel):
            raise TypeError(f"model must be an ObservationModel, got {type(model).__name__}.")
        if config is not None and not isinstance(config, ParticleConfig):
            raise TypeError(f"config must be a ParticleConfig, got {type(config).__name__}.")
        self.model = model
        self.kernel = kernel
        self.config = config or ParticleConfig()
        self.acquisition: Acquisition = get_acquisition(acquisition)
        self.acquisition.check(model)
        delta_phi = as_float_array("delta_phi", delta_phi, 2)
        if delta_phi.shape[1] < 1:
            raise ValueError(f"delta_phi must have at least one feature, got {delta_phi.shape}.")
        self.delta_phi = check_delta_phi(delta_phi, delta_phi.shape[1])
        if not isinstance(seed, np.random.SeedSequence):
            seed = np.random.SeedSequence(seed)
        init_seed, filter_seed, select_seed = seed.spawn(3)
        self._filter_rng = np.random.default_rng(filter_seed)
        self._select_rng = np.random.default_rng(select_seed)
        num_features = self.delta_phi.shape[1]
        if particles is not None:
            self.belief = from_particles(particles, self.config)
            if self.belief.num_features != num_features:
                raise ValueError(
                    f"particles have {self.belief.num_features} features, the pool "
                    f"{num_features}; both must describe the same features."
                )
            if num_particles is not None and num_particles != self.belief.num_particles:
                raise ValueError(
                    f"num_particles={num_particles} but {self.belief.num_particles} particles "
                    "were given; pass one or the other."
                )
        else:
            num = DEFAULT_NUM_PARTICLES if num_particles is None else num_particles
            self.belief = init(
                num, num_features, rng=np.random.default_rng(init_seed), config=self.config
            )
        self.asked = np.zeros(self.delta_phi.shape[0], dtype=bool)
        self.history: list[Observation] = []
        self._pending: int | None = None

    @property
    def num_observed(self) -> int:
        """Number of answers observed so far."""
        return len(self.history)

    @property
    def num_particles(self) -> int:
        """Number of particles ``N``."""
        return self.belief.num_particles

    @property
    def hypotheses(self) -> np.ndarray:
        """The current particles, shape ``(num_particles, num_features)``."""
        return self.belief.particles

    @property
    def probabilities(self) -> np.ndarray:
        """The particles' weights, shape ``(num_particles,)``, summing to one."""
        return self.belief.weights

    @property
    def weights(self) -> np.ndarray:
        """The particles' weights (same as :attr:`probabilities`), shape ``(num_particles,)``."""
        return self.belief.weights

    @property
    def mean(self) -> np.ndarray:
        """The weighted posterior mean, shape ``(num_features,)`` (not unit norm)."""
        return self.belief.mean

    @property
    def map_estimate(self) -> np.ndarray:
        """The particle of highest posterior density, shape ``(num_features,)``."""
        return self.belief.map_estimate

    @property
    def posterior_density(self) -> np.ndarray:
        """See :attr:`ParticleBelief.posterior_density`; ``belief_probs`` for ``map_alignment``."""
        return self.belief.posterior_density

    def measures(self, truth: np.ndarray, threshold: float = CLOSE_THRESHOLD) -> dict[str, float]:
        """The belief measures against ``truth`` ``(num_features,)``; see :func:`measures`."""
        return measures(self.belief, truth, threshold)

    def scores(self) -> np.ndarray:
        """The acquisition's score of every query under the current particles and weights.

        Returns:
            Shape ``(num_queries,)``, float64; already asked queries score ``-inf``.

        Raises:
            ValueError: for an acquisition without scores (``"random"``).
        """
        if not self.acquisition.uses_scores:
            raise ValueError(f"{self.acquisition.name} selection has no scores.")
        return self._masked_scores(*self._scorer())

    def _scorer(self) -> tuple[PoolScorer, np.ndarray]:
        """A scorer over the distinct particles of positive weight, and their weights."""
        particles, weights = _support(self.belief)
        scorer = PoolScorer(
            particles,
            self.delta_phi,
            self.model,
            self.acquisition,
            memory_budget=0,
            kernel=self.kernel,
        )
        return scorer, weights

    def _masked_scores(self, scorer: PoolScorer, weights: np.ndarray) -> np.ndarray:
        return np.where(self.asked, -np.inf, scorer.scores(weights[None])[0])

    def _best_query(self) -> int:
        """The best unasked query; near-ties re-scored in float64, lowest index among ties."""
        scorer, weights = self._scorer()
        scores = self._masked_scores(scorer, weights)
        exact = lambda _, queries: scorer.exact_scores(weights, queries)  # noqa: E731
        return int(best_queries(scores[None], scorer.near_tie, exact)[0])

    def select(self) -> int:
        """Chooses the next query; it is the one :meth:`observe` expects next.

        Returns:
            A query index.

        Raises:
            RuntimeError: when every query of the pool has been asked.
        """
        if self.asked.all():
            raise RuntimeError("the query pool is exhausted: every query has been asked.")
        if self.acquisition.uses_scores:
            query = self._best_query()
        else:
            query = int(self._select_rng.choice(np.flatnonzero(~self.asked)))
        self._pending = query
        return query

    def observe(self, choice, feature=None, query_index=None) -> None:
        """Updates the particles with an answer (:func:`update`: eq. 2, resampling, MH).

        Args:
            choice: ``CHOICE_A`` (0) or ``CHOICE_B`` (1).
            feature: the most responsible feature's index, or ``None`` / ``NO_FEATURE`` (-1)
                for none ("I don't know", or a comparison-only query).
            query_index: the pool index of the query answered; by default the one
                :meth:`select` just chose.

        Raises:
            TypeError: for an answer that is not a number.
            ValueError: for an answer out of range or of the wrong shape, a feature answer to
                a comparison-only model, or no query to answer.
            ImpossibleObservationError: if every particle gives the answer zero likelihood
                (possible only with beta = inf); the learner is left unchanged.
        """
        if query_index is None:
            if self._pending is None:
                raise ValueError("no query is pending: call select() first or pass query_index=.")
            query = self._pending
        else:
            num_queries = self.delta_phi.shape[0]
            query = int(
                check_indices("query_index", np.reshape(query_index, -1), num_queries, (1,))[0]
            )
        if feature is not None:
            feature = np.reshape(np.asarray(feature, dtype=object), -1)
        choices, features = check_answers(
            self.model, np.reshape(choice, -1), feature, self.belief.num_features, (1,)
        )
        self.belief = update(
            self.model,
            self.belief,
            self.delta_phi[query],
            int(choices[0]),
            int(features[0]),
            rng=self._filter_rng,
            config=self.config,
        )
        self.asked[query] = True
        self.history.append(Observation(np.array([query]), choices, features))
        self._pending = None


def _support(belief: ParticleBelief) -> tuple[np.ndarray, np.ndarray]:
    """The distinct particles of positive weight and their summed weights, ``(M, d)``, ``(M,)``.

    Resampling copies particles and MH rejections keep copies, so there are often fewer
    distinct ones than particles; scoring them once is exact and cheaper.
    """
    weights = belief.weights
    positive = weights > 0
    unique, inverse = np.unique(belief.particles[positive], axis=0, return_inverse=True)
    return unique, np.bincount(inverse.reshape(-1), weights=weights[positive])

r"""The user's rationality learned online: a joint belief over beta and theta (issue 12).

A :class:`~richpref.learning.Learner` models the user with betas fixed in advance from a pilot;
a participant noisier or more careful than the pilot leaves that model wrong for the whole
study. Here the belief is over pairs ``(beta_b, theta)``: a :class:`BetaGrid` of ``B`` models
(the pilot's with both betas scaled, by default) times the hypotheses. Bayes' rule (eq. 2)
applies to the pair,

.. math::

    b'(\beta_b, \theta) \propto b(\beta_b, \theta)\, P_{\beta_b}(a \mid \theta, q),

and selection marginalises beta: every acquisition is a score of belief expectations of
moments (:mod:`~richpref.learning.acquisition`), and under the joint belief those are
``sum_b sum_theta b(beta_b, theta) M_b[theta, q, k]``: the sum over the grid of each model's
:class:`~richpref.learning.scoring.PoolScorer` expectation under its unnormalised slice. The
measures use the theta marginal (:attr:`OnlineBetaLearner.probabilities`). With a grid of one
model the learner is exactly a :class:`~richpref.learning.Learner`.

Example:
    >>> import numpy as np
    >>> from richpref.learning import ObservationModel
    >>> from richpref.learning.online_beta import BetaGrid, OnlineBetaLearner
    >>> rng = np.random.default_rng(0)
    >>> hypotheses = rng.normal(size=(50, 3))
    >>> hypotheses /= np.linalg.norm(hypotheses, axis=1, keepdims=True)
    >>> grid = BetaGrid.around(ObservationModel("rich", beta_c=2.0, beta_f=2.0))
    >>> learner = OnlineBetaLearner(hypotheses, rng.normal(size=(40, 3)), grid)
    >>> query = learner.select()
    >>> learner.observe(choice=0, feature=1)
    >>> learner.beta_probabilities.shape
    (5,)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from richpref.learning import belief as belief_lib
from richpref.learning._validation import check_delta_phi, check_hypotheses
from richpref.learning.acquisition import Acquisition, get_acquisition
from richpref.learning.learner import (
    BatchedRuns,
    Observation,
    best_queries,
    checked_answers,
    run_seeds,
)
from richpref.learning.observation import (
    ObservationModel,
    observation_log_likelihood,
)
from richpref.learning.scoring import Kernel, PoolScorer

DEFAULT_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)
"""The default grid: the pilot's betas times a quarter to four."""
DEFAULT_SPREAD = math.log(2.0)
"""Standard deviation of the default log-normal prior over the factor (one doubling)."""


@dataclass(frozen=True)
class BetaGrid:
    """A discrete prior over the user's rationality: models that differ only in their betas.

    Attributes:
        models: ``B`` observation models of the same query kind, feature score and epsilon.
        prior: their prior probabilities, ``B`` positive numbers (normalised here).
        factors: for grids made by :meth:`around`, each model's multiple of the pilot's betas
            (else empty).

    Raises:
        ValueError: for an empty grid, models that differ in more than their betas, or a
            prior of the wrong length or with a non-positive entry.
    """

    models: tuple[ObservationModel, ...]
    prior: tuple[float, ...]
    factors: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        models = tuple(self.models)
        if not models or not all(isinstance(m, ObservationModel) for m in models):
            raise ValueError("a BetaGrid needs at least one ObservationModel.")
        first = models[0]
        for model in models[1:]:
            same = dataclasses.replace(model, beta_c=first.beta_c, beta_f=first.beta_f)
            if same != first:
                raise ValueError(
                    f"the grid's models may differ only in their betas: {model} vs {first}."
                )
        prior = np.asarray(self.prior, dtype=np.float64)
        if prior.shape != (len(models),) or not np.all(np.isfinite(prior)) or np.any(prior <= 0):
            raise ValueError(
                f"prior must hold {len(models)} positive probabilities, got {self.prior}."
            )
        object.__setattr__(self, "models", models)
        object.__setattr__(self, "prior", tuple((prior / prior.sum()).tolist()))
        object.__setattr__(self, "factors", tuple(float(f) for f in self.factors))

    @classmethod
    def around(
        cls,
        pilot: ObservationModel,
        factors: Sequence[float] = DEFAULT_FACTORS,
        spread: float = DEFAULT_SPREAD,
    ) -> BetaGrid:
        """The pilot's model with both betas times each factor, prior log-normal around 1.

        The prior of factor ``f`` is proportional to ``exp(-(log f)^2 / (2 spread^2))``: the
        pilot's betas are the most probable, a doubling or halving ``exp(-1/2)`` as probable
        with the default spread.

        Raises:
            ValueError: for a factor that is not positive and finite, a non-positive spread,
                or a pilot with an infinite beta (an oracle has no noise to learn).
        """
        factors = tuple(float(f) for f in factors)
        if not factors or not all(math.isfinite(f) and f > 0 for f in factors):
            raise ValueError(f"factors must be positive and finite, got {factors}.")
        if not spread > 0:
            raise ValueError(f"spread must be positive, got {spread}.")
        if math.isinf(pilot.beta_c) or (pilot.is_rich and math.isinf(pilot.beta_f)):
            raise ValueError("the pilot model has an infinite beta: there is no noise to learn.")
        models = tuple(
            dataclasses.replace(pilot, beta_c=pilot.beta_c * f, beta_f=pilot.beta_f * f)
            for f in factors
        )
        prior = tuple(math.exp(-(math.log(f) ** 2) / (2 * spread**2)) for f in factors)
        return cls(models, prior, factors)

    @property
    def size(self) -> int:
        """Number ``B`` of models."""
        return len(self.models)

    @property
    def betas(self) -> np.ndarray:
        """Each model's ``(beta_c, beta_f)``, shape ``(B, 2)``."""
        return np.array([(m.beta_c, m.beta_f) for m in self.models])


class OnlineBetaLearner(BatchedRuns):
    """An active learner over a joint belief on (beta, theta): a Learner that learns beta too.

    Args:
        hypotheses: unit-norm weights, shape ``(num_hypotheses, num_features)``.
        delta_phi: the pool's feature differences, shape ``(num_queries, num_features)``.
        grid: the models the user may follow and their prior (:meth:`BetaGrid.around`).
        acquisition: any key of :data:`~richpref.learning.acquisition.ACQUISITIONS` or an
            :class:`~richpref.learning.acquisition.Acquisition`.
        num_runs: ``None`` for one run, or the size of a batch of independent runs.
        prior: prior over the hypotheses, ``(num_hypotheses,)`` or ``(num_runs,
            num_hypotheses)``; uniform by default. The joint prior is its product with the
            grid's.
        seed: as :class:`~richpref.learning.Learner`'s (random selection's streams).
        scorers: one :class:`PoolScorer` per model of the grid, to share their tables.
        dtype, memory_budget, prune_tol, kernel: for the scorers it builds (see
            :class:`PoolScorer`).

    Selection and its tie-break follow :class:`~richpref.learning.Learner`: the best unasked
    query by the marginal score, candidates within the scorers' widest
    :attr:`~PoolScorer.near_tie` re-scored from float64 sums, the lowest index among exact
    ties.
    """

    def __init__(
        self,
        hypotheses: np.ndarray,
        delta_phi: np.ndarray,
        grid: BetaGrid,
        acquisition: str | Acquisition = "volume_removal",
        *,
        num_runs: int | None = None,
        prior: np.ndarray | None = None,
        seed: int | np.random.SeedSequence | Sequence | None = 0,
        scorers: Sequence[PoolScorer] | None = None,
        dtype: type[np.floating] = np.float32,
        memory_budget: int | None = None,
        prune_tol: float = 0.0,
        kernel: Kernel = "auto",
    ) -> None:
        if not isinstance(grid, BetaGrid):
            raise TypeError(f"grid must be a BetaGrid, got {type(grid).__name__}.")
        if num_runs is not None and (int(num_runs) != num_runs or num_runs < 1):
            raise ValueError(f"num_runs must be a positive integer or None, got {num_runs!r}.")
        self.grid = grid
        self.hypotheses = check_hypotheses(hypotheses)
        self.delta_phi = check_delta_phi(delta_phi, self.hypotheses.shape[1])
        self.acquisition = get_acquisition(acquisition)
        if scorers is None:
            scorers = [
                PoolScorer(
                    self.hypotheses,
                    self.delta_phi,
                    model,
                    self.acquisition,
                    dtype=dtype,
                    memory_budget=memory_budget,
                    prune_tol=prune_tol,
                    kernel=kernel,
                )
                for model in grid.models
            ]
        self.scorers = tuple(self._checked(scorers))
        self._batched = num_runs is not None
        runs = 1 if num_runs is None else int(num_runs)
        self._rngs = [np.random.default_rng(s) for s in run_seeds(seed, runs)]
        theta = belief_lib.initial(self.hypotheses.shape[0], runs, prior)
        log_beta = np.log(np.asarray(grid.prior))
        self.log_belief = log_beta[None, :, None] + theta[:, None, :]
        """The joint log belief, shape ``(num_runs, B, num_hypotheses)``."""
        self.asked = np.zeros((runs, self.delta_phi.shape[0]), dtype=bool)
        self.history: list[Observation] = []
        self._pending: np.ndarray | None = None

    def _checked(self, scorers: Sequence[PoolScorer]) -> list[PoolScorer]:
        scorers = list(scorers)
        if len(scorers) != self.grid.size:
            raise ValueError(f"give one scorer per model of the grid ({self.grid.size}).")
        for scorer, model in zip(scorers, self.grid.models, strict=True):
            if scorer.model != model or scorer.acquisition.name != self.acquisition.name:
                raise ValueError(
                    f"a scorer is for {scorer.model} / {scorer.acquisition.name!r}, "
                    f"the grid's model is {model} / {self.acquisition.name!r}."
                )
            if not (
                np.array_equal(scorer.hypotheses, self.hypotheses)
                and np.array_equal(scorer.delta_phi, self.delta_phi)
            ):
                raise ValueError("every scorer must have the learner's hypotheses and pool.")
        return scorers

    # ------------------------------------------------------------------ the belief
    @property
    def joint_probabilities(self) -> np.ndarray:
        """``b(beta_b, theta)``, shape ``(B, num_hypotheses)`` or ``(num_runs, B, H)``."""
        return self._out(np.exp(self.log_belief))

    @property
    def probabilities(self) -> np.ndarray:
        """The theta marginal, shape ``(num_hypotheses,)`` or ``(num_runs, num_hypotheses)``."""
        return self._out(np.exp(self.log_belief).sum(axis=1))

    @property
    def beta_probabilities(self) -> np.ndarray:
        """The beta marginal over the grid, shape ``(B,)`` or ``(num_runs, B)``."""
        return self._out(np.exp(self.log_belief).sum(axis=2))

    @property
    def expected_betas(self) -> np.ndarray:
        """Posterior means of ``(beta_c, beta_f)``, shape ``(2,)`` or ``(num_runs, 2)``."""
        return self.beta_probabilities @ self.grid.betas

    # ------------------------------------------------------------------ selection
    def _expected(self, probs: np.ndarray) -> np.ndarray:
        """Marginal expectations of the moments, ``(num_runs, num_queries, K)``."""
        return sum(s.expected_moments(probs[:, b]) for b, s in enumerate(self.scorers))

    def _score(self, expected: np.ndarray) -> np.ndarray:
        return self.acquisition.score(self.grid.models[0], expected)

    def scores(self) -> np.ndarray:
        """The marginal score of every query; asked ones ``-inf``. ``(Q,)`` or ``(R, Q)``."""
        if not self.acquisition.uses_scores:
            raise ValueError(f"{self.acquisition.name} selection has no scores.")
        return self._out(self._masked_scores())

    def _masked_scores(self) -> np.ndarray:
        scores = self._score(self._expected(np.exp(self.log_belief)))
        return np.where(self.asked, -np.inf, scores)

    def _best_queries(self, scores: np.ndarray) -> np.ndarray:
        probs = np.exp(self.log_belief)

        def exact(runs: np.ndarray, queries: np.ndarray) -> np.ndarray:
            expected = sum(
                s.exact_pair_moments(probs[:, b], runs, queries) for b, s in enumerate(self.scorers)
            )
            return self._score(expected)

        return best_queries(scores, max(s.near_tie for s in self.scorers), exact)

    # ------------------------------------------------------------------ updates
    def observe(self, choice, feature=None, query_index=None) -> None:
        """Updates the joint belief with answers: eq. 2 under each model of the grid.

        Args and errors as :meth:`Learner.observe`; an impossible answer leaves the belief
        unchanged.
        """
        runs = self.num_runs
        queries, choices, features = checked_answers(
            self.grid.models[0],
            self.delta_phi.shape,
            self._pending,
            choice,
            feature,
            query_index,
            runs,
        )
        asked = self.delta_phi[queries]
        log_likelihood = np.stack(
            [
                observation_log_likelihood(model, self.hypotheses, asked, choices, features)
                for model in self.grid.models
            ],
            axis=1,
        )  # (R, B, H)
        joint = belief_lib.update(
            self.log_belief.reshape(runs, -1), log_likelihood.reshape(runs, -1)
        )
        self.log_belief = joint.reshape(self.log_belief.shape)
        self.asked[np.arange(runs), queries] = True
        self.history.append(Observation(queries.copy(), choices, features))
        self._pending = None

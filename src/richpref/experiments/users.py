"""Simulated users: answer queries from a ground truth theta with their own noise.

A simulated user has its own observation model (the paper's beta_s, epsilon_s), separate from
the learner's model of it (beta_m, epsilon_m), and its own random stream.

A user's ``skip_rule`` says when it says "I don't know". ``"eq8"`` (the default) is the paper's
eq. 8 on the user's own softmax. ``"authors-code"`` reproduces the authors' simulated user
(``cirlf_eps.py:150-151``, see :func:`authors_code_skips`): it skips only when every ``t_i =
exp(beta_f a_i) / sum_j beta_f exp(a_j)``, with ``a_i = |theta_i delta_phi_i|``, lies in
``(1/d - epsilon, 1/d + epsilon]``, ``beta_f`` being outside the exp in the denominator only
(their bug). With ``|theta| = 1``, ``|delta_phi| <= 1``, ``beta_f = 2.5``, ``epsilon = 0.06``
and ``d = 7`` features, as in their runs, such a user never skips: it would need every ``a_i >
0.149``, so ``sum_i a_i > 1.04``, but ``sum_i a_i <= |theta| |delta_phi| <= 1``
(``docs/authors-code.md``, section 4).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from richpref.learning import NO_FEATURE, ObservationModel, sample_answer

SkipRule = Literal["eq8", "authors-code"]
SKIP_RULES: tuple[str, ...] = get_args(SkipRule)


def _check_skip_rule(skip_rule: str, model: ObservationModel) -> None:
    """Raises ``ValueError`` for an unknown ``skip_rule`` or one ``model`` cannot follow."""
    if skip_rule not in SKIP_RULES:
        known = ", ".join(repr(rule) for rule in SKIP_RULES)
        raise ValueError(f"skip_rule must be one of {known}, got {skip_rule!r}.")
    if skip_rule == "authors-code" and (not model.is_rich or model.epsilon is None):
        raise ValueError(
            "skip_rule='authors-code' needs a rich model with epsilon set "
            "(ObservationModel(query='rich', epsilon=...)); "
            f"got query={model.query!r}, epsilon={model.epsilon!r}."
        )


def authors_code_skips(
    model: ObservationModel, theta: np.ndarray, delta_phi: np.ndarray
) -> np.ndarray:
    """The authors' simulated user's "I don't know" test (``cirlf_eps.py:150-151``).

    With ``a_i = |theta_i delta_phi_i|``, ``beta = model.beta_f`` and ``d`` features,

        ``t_i = exp(beta a_i) / sum_j beta exp(a_j)``

    (``beta`` outside the exp in the denominator only, as their code has it), and the user
    skips iff every ``t_i`` lies in ``(1/d - epsilon, 1/d + epsilon]`` with ``epsilon =
    model.epsilon``. The score is always the magnitude ``|theta_i delta_phi_i|``, as in their
    code, whatever ``model.feature_score``. For ``beta_f = 0`` or ``inf`` the ``t_i`` are
    infinite or NaN and the user never skips. This is not eq. 8 (see
    :func:`richpref.learning.answer_table`'s ``skip``), and with unit ``theta``, ``|delta_phi|
    <= 1``, ``beta_f = 2.5``, ``epsilon = 0.06`` and ``d = 7`` it is never true.

    Args:
        model: the user's model: rich, with ``epsilon`` set.
        theta: the user's weights, shape ``(..., num_features)``.
        delta_phi: the queries' differences, shape ``(..., num_features)``, broadcastable
            against ``theta``.

    Returns:
        Boolean array of the broadcast leading shape ``(...)``; ``True`` where the user skips.

    Raises:
        ValueError: for a comparison model or one without ``epsilon``.
    """
    _check_skip_rule("authors-code", model)
    a = np.abs(np.asarray(theta, dtype=np.float64) * np.asarray(delta_phi, dtype=np.float64))
    beta = model.beta_f
    centre = 1.0 / a.shape[-1]
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        t = np.exp(beta * a) / np.sum(beta * np.exp(a), axis=-1, keepdims=True)
        inside = (t > centre - model.epsilon) & (t <= centre + model.epsilon)
    return np.all(inside, axis=-1)


@dataclass
class SimulatedUser:
    """A user with weights ``theta`` answering by ``model``.

    Attributes:
        model: the user's own noise (``math.inf`` betas for an oracle).
        theta: the ground truth, shape ``(num_features,)``.
        rng: this user's random stream.
        skip_rule: when the user says "I don't know": ``"eq8"`` (the default) follows
            ``model`` (eq. 8 when it has an ``epsilon``); ``"authors-code"`` answers by
            ``model`` without its ``epsilon`` and then drops the feature where
            :func:`authors_code_skips` says so (needs a rich model with ``epsilon``).

    Raises:
        ValueError: for an unknown ``skip_rule``, or ``"authors-code"`` with a comparison
            model or one without ``epsilon``.
    """

    model: ObservationModel
    theta: np.ndarray
    rng: np.random.Generator
    skip_rule: SkipRule = "eq8"

    def __post_init__(self) -> None:
        _check_skip_rule(self.skip_rule, self.model)

    def answer(self, delta_phi: np.ndarray) -> tuple[int, int]:
        """Answers a query given its difference ``delta_phi`` ``(num_features,)``.

        Returns:
            ``(choice, feature)``, the feature :data:`~richpref.learning.NO_FEATURE` when the
            user says "I don't know" (or the model asks no feature).
        """
        if self.skip_rule == "eq8":
            return sample_answer(self.model, self.theta, delta_phi, self.rng)
        model = dataclasses.replace(self.model, epsilon=None)
        choice, feature = sample_answer(model, self.theta, delta_phi, self.rng)
        if authors_code_skips(self.model, self.theta, delta_phi):
            feature = NO_FEATURE
        return choice, feature


def make_users(
    model: ObservationModel,
    thetas: np.ndarray,
    seed: int | np.random.SeedSequence,
    *,
    skip_rule: SkipRule = "eq8",
) -> list[SimulatedUser]:
    """One user per row of ``thetas`` ``(num_runs, num_features)``, with independent streams.

    ``skip_rule`` is every user's :attr:`SimulatedUser.skip_rule`.

    Raises:
        ValueError: for a ``skip_rule`` the users cannot follow (see :class:`SimulatedUser`).
    """
    _check_skip_rule(skip_rule, model)
    if not isinstance(seed, np.random.SeedSequence):
        seed = np.random.SeedSequence(seed)
    streams = seed.spawn(len(thetas))
    return [
        SimulatedUser(model, np.asarray(theta), np.random.default_rng(stream), skip_rule)
        for theta, stream in zip(thetas, streams, strict=True)
    ]


def answer_batch(
    users: Sequence[SimulatedUser], delta_phi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each user answers its own query.

    Args:
        users: ``num_runs`` users.
        delta_phi: their queries' differences, shape ``(num_runs, num_features)``.

    Returns:
        ``(choices, features)``, each of shape ``(num_runs,)``.
    """
    answers = [user.answer(row) for user, row in zip(users, delta_phi, strict=True)]
    return np.array([a[0] for a in answers]), np.array([a[1] for a in answers])

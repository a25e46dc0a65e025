"""Simulated participants: the experiments' simulated users, taking the study as a person would.

A :class:`SimulatedParticipant` sees only what the browser sees (the state the server sends)
and answers from its own ground truth theta: training queries with the experiments'
:class:`~richpref.experiments.users.SimulatedUser` (the pilot's noise by default, skipping
feature answers it is unsure of), validation choices with its comparison noise. Its Likert
ratings are a stand-in: each trajectory is rated by how much better it is for the participant
than the other one, plus noise; the post-study ratings are drawn uniformly from 4-7. They make
demos and tests possible; they are not a model of people's ratings.

The same participant can be driven in-process (:func:`run_participant`, for ``--simulate N``)
or over HTTP (:func:`http_participant`), so tests exercise the real server.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from richpref.domains.domain import Domain
from richpref.experiments.users import SimulatedUser
from richpref.learning import CHOICE_A, NO_FEATURE, ObservationModel, sample_answer
from richpref.study.answers import Phase
from richpref.study.blocks import BLOCK_KINDS, COMPARISON, Block, block_kind
from richpref.study.config import VALIDATION_ITEMS

if TYPE_CHECKING:
    from richpref.study.service import Study

PILOT_USERS: dict[Block, ObservationModel] = {name: kind.user for name, kind in BLOCK_KINDS.items()}
"""How simulated participants answer in each block (its kind's ``user``): the paper's pilot
estimates, with the skip threshold of its skip experiment (eq. 8) in the rich block."""


@dataclass
class SimulatedParticipant:
    """A simulated participant with weights ``theta``.

    Attributes:
        theta: the ground truth, shape ``(num_features,)``.
        rng: this participant's random stream (answers and ratings).
        users: the simulated user of each block; a block left out answers as its kind's
            ``user`` (:data:`PILOT_USERS` for the paper's).
        feature_names: the feature names, in the domain's order.
    """

    theta: np.ndarray
    rng: np.random.Generator
    feature_names: tuple[str, ...]
    users: dict[Block, ObservationModel] | None = None

    def _user(self, block: Block) -> SimulatedUser:
        model = (self.users or {}).get(block) or block_kind(block).user
        return SimulatedUser(model, self.theta, self.rng)

    def respond(self, state: dict) -> tuple[str, dict] | None:
        """The request answering ``state``: ``(path, body)``, or ``None`` when done."""
        phase = state["phase"]
        if phase == "training":
            query = state["query"]
            choice, feature = self._user(state["block"]).answer(np.asarray(query["delta_phi"]))
            body = {
                "block": state["block"],
                "position": state["position"],
                "choice": "left" if choice == CHOICE_A else "right",
            }
            if "feature" in state["kind"]["fields"]:
                body["feature"] = (
                    "unknown" if feature == NO_FEATURE else self.feature_names[feature]
                )
            return "/api/answer", body
        if phase == "validation":
            item = state["item"]
            left = float(self.theta @ np.asarray(item["left_features"]))
            right = float(self.theta @ np.asarray(item["right_features"]))
            model = COMPARISON.user  # a validation choice is a comparison
            choice, _ = sample_answer(
                model,
                self.theta,
                np.subtract(item["left_features"], item["right_features"]),
                self.rng,
            )
            return "/api/validation", {
                "position": state["position"],
                "choice": "left" if choice == CHOICE_A else "right",
                "ratings": {
                    "left": self._ratings(left - right),
                    "right": self._ratings(right - left),
                },
            }
        if phase == "post":
            ratings = self.rng.integers(4, 8, size=len(state["items"])).tolist()
            return "/api/post", {"ratings": ratings, "comment": "(simulated participant)"}
        return None

    def _ratings(self, advantage: float) -> list[int]:
        """Table 1 ratings of a trajectory ``advantage`` better (in reward) than the other."""
        centre = 4.0 + 3.0 * math.tanh(2.0 * advantage)
        noisy = centre + self.rng.normal(0.0, 0.7, size=len(VALIDATION_ITEMS))
        return np.clip(np.rint(noisy), 1, 7).astype(int).tolist()


def participant_for(domain: Domain, number: int, seed: int = 0) -> SimulatedParticipant:
    """Simulated participant ``number``: a ground truth of ``domain`` and its own stream.

    Ground truths cycle through the domain's ``truths``; each stream comes from
    ``(seed, number)``.
    """
    truth = domain.hypotheses[domain.truths[number % len(domain.truths)]]
    rng = np.random.default_rng(np.random.SeedSequence([seed, number]))
    return SimulatedParticipant(np.asarray(truth), rng, tuple(domain.feature_names))


def run_participant(
    study: Study,
    participant: SimulatedParticipant,
    *,
    simulated: bool = True,
    until: Phase | None = None,
) -> str:
    """Takes the whole study in-process (the same service calls the HTTP API makes).

    Args:
        study: the :class:`~richpref.study.service.Study`.
        participant: who answers.
        simulated: flag the participant as simulated in the database (tests pass False to
            stand in for a real person).
        until: stop on reaching this phase (e.g. ``"post"``) instead of finishing.

    Returns:
        The participant's code.
    """
    token, code = study.create_participant(simulated=simulated)
    calls: dict[str, Callable] = {
        "/api/answer": lambda b: study.answer_query(
            token, b["block"], b["position"], b["choice"], b.get("feature")
        ),
        "/api/validation": lambda b: study.answer_validation(
            token, b["position"], b["choice"], b["ratings"]["left"], b["ratings"]["right"]
        ),
        "/api/post": lambda b: study.answer_post(token, b["ratings"], b["comment"]),
    }
    state = study.state(token)
    while state["phase"] != until and (request := participant.respond(state)) is not None:
        path, body = request
        state = calls[path](body)
    return code


def http_participant(client, participant: SimulatedParticipant, status: str | None = None) -> str:
    """Takes the whole study through HTTP with ``client`` (an ``httpx.Client``-like object).

    ``status`` registers them as ``pilot`` or ``test`` (what the page's ``?status=`` sends).

    Returns:
        The participant's token.

    Raises:
        RuntimeError: on any response that is not a success.
    """

    def check(response):
        if response.status_code >= 400:
            raise RuntimeError(f"{response.request.url}: {response.status_code} {response.text}")
        return response.json()

    consent = {"consent": True} | ({"status": status} if status is not None else {})
    token = check(client.post("/api/participants", json=consent))["token"]
    headers = {"X-Participant-Token": token}
    state = check(client.get("/api/state", headers=headers))
    while (request := participant.respond(state)) is not None:
        path, body = request
        state = check(client.post(path, json=body, headers=headers))
    return token

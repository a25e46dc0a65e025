"""The study's logic, independent of HTTP: :class:`Study` and the names it is made of.

A :class:`Study` ties a driving domain to a database: it chooses what participants are shown
(the perceptible pool queries, each block's learner, the validation situations, the drives
to draw) and serves the participant state machine, the admin's credentials and the
researcher's exports. On any other built domain (a :class:`~richpref.domains.FeatureDomain`)
it shows the pool queries far enough apart, as the domain's own rendered frames
(:mod:`~richpref.study._domains`); all else is the same. Each concern has its own private
module, re-exported here:

* :mod:`~richpref.study._domains`: what a study on a domain other than driving shows (its
  rendered frames, the queries far enough apart, its features' labels);
* :mod:`~richpref.study._participants`: the participant state machine (registration and
  resume, the current state, answers, validation items);
* :mod:`~richpref.study._credentials`: token and password hashing, the admin password, the
  secrets shared by server processes;
* :mod:`~richpref.study._exports`: the answers as tidy tables, the participants' overview,
  deletion;
* :mod:`~richpref.study._learners`: the participants' learners kept between requests, a
  bounded cache the database can always rebuild;
* :mod:`~richpref.study._errors`: the requests the study refuses (the web app maps them to
  HTTP statuses);
* :mod:`~richpref.study.answers`: blocks, phases, sides and a training answer, as plain
  values.

Choosing the next query brings the participant's learner of the block up to date with the
block's stored answers (the cached learner observes only the answers since the last request;
on a miss, a fresh :class:`~richpref.learning.Learner` replays them all) and runs one
selection step on the pool scorer the study shares across participants (the expensive
moment table is built once at start-up). Either way the belief is the one a replay of the
stored answers gives, bit for bit.

A study with ``StudyConfig.synthesis`` asks synthesised queries instead
(:mod:`~richpref.study._synthesis`): each block's
:class:`~richpref.driving.synthesis.QuerySynthesizer` (compiled at start-up) ascends from the
block's belief after the stored answers, its random restarts seeded by the study's seed, the
participant's number, the block and the position alone, so any server process synthesises the
same query from the same database. A synthesised query is stored whole with the row that
shows it (:class:`~richpref.study.models.TrainingQuery`); its answer updates the belief with
its own ``delta_phi``.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from richpref.domains.build import FeatureDomain
from richpref.driving import artifact
from richpref.driving.perceptibility import DomainPaths, perceptible_queries, visibility
from richpref.driving.pool import DomainConfig, DrivingDomain
from richpref.driving.synthesis import QuerySynthesizer, SynthesizedQuery
from richpref.driving.world import CAR_LENGTH, CAR_WIDTH, FEATURE_NAMES
from richpref.learning import NO_FEATURE, Learner, OnlineBetaLearner, PoolScorer
from richpref.study._credentials import (
    check_admin_password,
    has_admin_password,
    hash_password,
    hash_token,
    make_admin_password,
    set_admin_password,
    shared_secret,
    verify_password,
)
from richpref.study._domains import (
    CACHED_TRAJECTORIES,
    MAX_WIDTH,
    FrameContent,
    feature_label,
    png_data_url,
)
from richpref.study._errors import (
    InvalidAnswerError,
    StudyError,
    StudyMismatchError,
    UnknownParticipantError,
    WrongItemError,
)
from richpref.study._exports import METHODS, delete_participant, export_tables, participants_table
from richpref.study._learners import DEFAULT_CACHED_LEARNERS, CacheCounts, LearnerCache, Step
from richpref.study._participants import (
    EXTERNAL_ID,
    Participants,
    Registration,
    StudyContent,
    check_external_id,
)
from richpref.study._synthesis import (
    SYNTHESIS_STREAM,
    SynthesisBelief,
    stored_delta_phi,
    synthesis_seed,
    synthesised_text,
)
from richpref.study.answers import BLOCKS, SIDES, UNKNOWN, Answer, Block, Phase, Side
from richpref.study.config import (
    FEATURE_LABELS,
    LIKERT_POINTS,
    POST_ITEMS,
    VALIDATION_ITEMS,
    Completion,
    StudyConfig,
)
from richpref.study.models import Setting, TrainingQuery, ValidationItem

__all__ = [
    "BLOCKS",
    "CACHED_TRAJECTORIES",
    "DEFAULT_CACHED_LEARNERS",
    "EXTERNAL_ID",
    "MAX_WIDTH",
    "METHODS",
    "SIDES",
    "SYNTHESIS_STREAM",
    "UNKNOWN",
    "Answer",
    "Block",
    "CacheCounts",
    "FrameContent",
    "InvalidAnswerError",
    "LearnerCache",
    "Participants",
    "Phase",
    "Registration",
    "Side",
    "Step",
    "Study",
    "StudyContent",
    "StudyError",
    "StudyMismatchError",
    "SynthesisBelief",
    "UnknownParticipantError",
    "WrongItemError",
    "check_admin_password",
    "check_external_id",
    "delete_participant",
    "export_tables",
    "feature_label",
    "has_admin_password",
    "hash_password",
    "hash_token",
    "make_admin_password",
    "participants_table",
    "png_data_url",
    "set_admin_password",
    "shared_secret",
    "stored_delta_phi",
    "stored_domain_config",
    "synthesis_seed",
    "synthesised_text",
    "verify_password",
]


class Study:
    """The study: a driving domain, a config, shared pool scorers and a database.

    The participant API (:meth:`register`, :meth:`state`, the ``answer_*`` methods) is the
    :class:`Participants` state machine's; the study is the :class:`StudyContent` it asks
    what to show (:meth:`next_query`, :meth:`map_hypothesis`, :meth:`validation_situations`,
    :meth:`query_payload`, :meth:`validation_payload`).

    Args:
        domain: the built driving domain (its pool, hypotheses and test situations).
        sessions: a session factory on a migrated database (:func:`~richpref.study.db.
            open_database`).
        config: the study's settings; stored in the database on first use, and checked
            against it afterwards.
        completion: how finished participants are sent back to a recruitment platform.
        progress: called with the name of each start-up stage before it runs.
        cached_learners: how many (participant, block) learners to keep between requests
            (:class:`LearnerCache`); 0 replays every block's answers on each request.

    Raises:
        StudyMismatchError: when the database holds another study.
        ValueError: when the config does not fit the domain.
    """

    def __init__(
        self,
        domain: DrivingDomain | FeatureDomain,
        sessions: sessionmaker[Session],
        config: StudyConfig | None = None,
        *,
        completion: Completion | None = None,
        progress: Callable[[str], None] | None = None,
        cached_learners: int = DEFAULT_CACHED_LEARNERS,
    ) -> None:
        self.domain = domain
        self.config = config or StudyConfig()
        self.completion = completion or Completion()
        self.sessions = sessions
        """The study database's session factory (the researcher's functions take it)."""
        report = progress or (lambda stage: None)
        if self.config.validation_items > domain.test_features.shape[1]:
            raise ValueError(
                f"validation_items={self.config.validation_items} exceeds the domain's "
                f"{domain.test_features.shape[1]} test situations."
            )
        self.frames: FrameContent | None = None
        """For a domain other than driving (a :class:`~richpref.domains.FeatureDomain`): what
        the study shows of it, its rendered frames (:mod:`~richpref.study._domains`)."""
        if isinstance(domain, FeatureDomain):
            if self.config.synthesis is not None:
                raise ValueError(
                    "query synthesis runs on the driving domain only: serve this domain with "
                    "pool queries."
                )
            report("checking that the domain renders its trajectories")
            self.frames = FrameContent(domain, self.config.min_distance)
            self.feature_names = tuple(domain.feature_names)
            self.paths = None
            report("choosing the queries whose trajectories are far enough apart")
            self.queries = self.frames.queries()
            if self.config.queries_per_block > len(self.queries):
                raise ValueError(
                    f"queries_per_block={self.config.queries_per_block} exceeds the "
                    f"{len(self.queries)} queries of the pool ({domain.delta_phi.shape[0]}) "
                    f"whose trajectories are at least min_distance={self.config.min_distance} "
                    "apart; ask fewer queries, lower --min-distance, or build a larger domain."
                )
            settings = self.frames.settings()
        else:
            if self.config.min_distance:
                raise ValueError(
                    "min_distance applies to rendered domains; the driving study's criterion "
                    "is min_separation and min_travel."
                )
            self.feature_names = FEATURE_NAMES
            report("rolling out every drive of the domain")
            self.paths = DomainPaths.of(domain)
            report("choosing the queries people can tell apart")
            self.queries = perceptible_queries(domain, self.config.criterion(), self.paths)
            if self.config.queries_per_block > len(self.queries):
                raise ValueError(
                    f"queries_per_block={self.config.queries_per_block} exceeds the "
                    f"{len(self.queries)} queries of the pool ({domain.delta_phi.shape[0]}) whose "
                    f"drives pass the perceptibility criterion (min_separation="
                    f"{self.config.min_separation}, min_travel={self.config.min_travel}); ask "
                    "fewer queries, lower the criterion, or build a larger domain."
                )
            settings = _driving_settings(domain.config)
        # self.queries: the pool queries the study shows, ``(Q,)``: the perceptible ones
        # (:mod:`~richpref.driving.perceptibility`), or those far enough apart.
        self._position = {int(q): k for k, q in enumerate(self.queries)}
        _check_settings(sessions, self.config, settings)
        self.scorers: dict[Block, PoolScorer] = {}
        for block in BLOCKS:
            report(f"building the selection tables of the {block} block")
            self.scorers[block] = PoolScorer(
                domain.hypotheses,
                domain.delta_phi[self.queries],
                self.config.model(block),
                self.config.acquisition,
            )
        self.grid_scorers: dict[Block, list[PoolScorer]] = {}
        """Per block with online beta (``config.beta_factors``): one scorer per model of the
        grid, the block model's own among them."""
        for block in BLOCKS:
            grid = self.config.beta_grid(block)
            if grid is not None:
                report(f"building the selection tables of the {block} block's beta grid")
                own = self.scorers[block]
                self.grid_scorers[block] = [
                    own
                    if model == own.model
                    else PoolScorer(own.hypotheses, own.delta_phi, model, self.config.acquisition)
                    for model in grid.models
                ]
        self.synthesizers: dict[Block, QuerySynthesizer] = {}
        """Per block of a study with ``config.synthesis``: the synthesis of its queries."""
        if self.config.synthesis is not None:
            for block in BLOCKS:
                report(f"compiling query synthesis for the {block} block")
                self.synthesizers[block] = QuerySynthesizer(
                    domain,
                    self.config.model(block),
                    self.config.acquisition,
                    config=self.config.synthesis,
                    scorer=self.scorers[block],
                    criterion=self.config.criterion(),
                    pool=self.queries,
                )
                self._warm_up(self.synthesizers[block])
        self._drives = functools.lru_cache(maxsize=1024)(self._roll_out)
        self.learner_cache = LearnerCache(self._new_learner, cached_learners)
        """The learners kept between requests (not part of the study's state: see
        :mod:`~richpref.study._learners`)."""
        self._participants = Participants(sessions, self.config, self.completion, self)

    # ------------------------------------------------------------------- participants
    def create_participant(self, *, simulated: bool = False) -> tuple[str, str]:
        """Registers a new participant (after consent): ``(token, code)``; see :meth:`register`."""
        registration = self.register(simulated=simulated)
        return registration.token, registration.code

    def register(
        self,
        *,
        simulated: bool = False,
        external_id: str | None = None,
        external_study: str | None = None,
        external_session: str | None = None,
    ) -> Registration:
        """Registers a participant, shows them their first query (:meth:`Participants.register`)."""
        return self._participants.register(
            simulated=simulated,
            external_id=external_id,
            external_study=external_study,
            external_session=external_session,
        )

    def resume(self, external_id: str) -> Registration:
        """A new token for a platform's participant (:meth:`Participants.resume`)."""
        return self._participants.resume(external_id)

    def state(self, token: str) -> dict:
        """What the participant sees now (:meth:`Participants.state`)."""
        return self._participants.state(token)

    def answer_query(
        self, token: str, block: Block, position: int, choice: Side, feature: str | None = None
    ) -> dict:
        """Stores a training answer, chooses the next query (:meth:`Participants.answer_query`)."""
        return self._participants.answer_query(token, block, position, choice, feature)

    def answer_validation(
        self,
        token: str,
        position: int,
        choice: Side,
        left_ratings: Sequence[int],
        right_ratings: Sequence[int],
    ) -> dict:
        """Stores a validation answer (:meth:`Participants.answer_validation`)."""
        return self._participants.answer_validation(
            token, position, choice, left_ratings, right_ratings
        )

    def answer_post(self, token: str, ratings: Sequence[int], comment: str = "") -> dict:
        """Stores the post-study questionnaire (:meth:`Participants.answer_post`)."""
        return self._participants.answer_post(token, ratings, comment)

    # ---------------------------------------------------------------------- learners
    def learner(
        self, block: Block, answers: Sequence
    ) -> Learner | OnlineBetaLearner | SynthesisBelief:
        """A new learner of ``block`` that has observed ``answers`` (in order): a replay.

        The learner's pool is the study's query set (:attr:`queries`): its query ``k`` is
        pool query ``queries[k]``. A study with synthesis has a
        :class:`~richpref.study._synthesis.SynthesisBelief` (it selects nothing itself).

        Args:
            block: ``"comparison"`` or ``"rich"``.
            answers: objects with ``query_index`` (a pool index), ``choice`` (0 = A),
                ``feature`` (an index, or ``None`` / -1 for none) and optionally
                ``synthesised`` (a synthesised query's stored JSON, or None), such as
                :class:`~richpref.study.answers.Answer` or
                :class:`~richpref.study.models.TrainingQuery` rows.
        """
        return self.learner_cache.replay(block, self.steps(answers))

    def steps(self, answers: Sequence) -> tuple[Step, ...]:
        """``answers`` (as :meth:`learner` takes them) as the learner observes them.

        A pool query is its position in :attr:`queries`; a synthesised one its stored
        ``delta_phi``, a tuple of floats.
        """
        return tuple(
            (
                self._query_step(row),
                row.choice,
                None if row.feature in (None, NO_FEATURE) else row.feature,
            )
            for row in answers
        )

    def _query_step(self, row) -> int | tuple[float, ...]:
        text = getattr(row, "synthesised", None)
        if text is not None:
            return stored_delta_phi(text)
        return self._position[int(row.query_index)]

    def _new_learner(self, block: Block) -> Learner | OnlineBetaLearner | SynthesisBelief:
        """A learner of ``block`` on the study's query set that has observed nothing."""
        if block in self.synthesizers:
            return SynthesisBelief(
                self.domain.hypotheses,
                self.domain.delta_phi[self.queries],
                self.config.model(block),
            )
        if block in self.grid_scorers:
            own = self.scorers[block]
            return OnlineBetaLearner(
                own.hypotheses,
                own.delta_phi,
                self.config.beta_grid(block),
                self.config.acquisition,
                scorers=self.grid_scorers[block],
            )
        return Learner(
            None,
            None,
            self.config.model(block),
            self.config.acquisition,
            scorer=self.scorers[block],
        )

    def next_query(
        self, block: Block, answers: Sequence, participant: int | None = None
    ) -> int | SynthesizedQuery:
        """The query ``block``'s learner asks after ``answers``: its pool index, or the query.

        With ``config.synthesis`` the query is synthesised from the block's belief after
        ``answers`` (:meth:`synthesise`) and is returned as a
        :class:`~richpref.driving.synthesis.SynthesizedQuery` when it beats the pool; a pool
        query that wins is returned as its index.

        Args:
            block: ``"comparison"`` or ``"rich"``.
            answers: every answer of the block so far, in order (as :meth:`learner` takes
                them).
            participant: whose answers they are; their learner is then kept between calls
                (:attr:`learner_cache`). The result is the same either way. A study with
                synthesis needs it (its number seeds the random restarts).

        Raises:
            ValueError: for a study with synthesis and no ``participant``.
        """
        if block in self.synthesizers:
            query = self.synthesise(block, answers, participant)
            return query if query.synthesised else int(query.pool_query)
        # A random selection draws from the learner's stream, which a replay starts afresh.
        keep = self.scorers[block].acquisition.uses_scores
        steps = self.steps(answers)
        with self.learner_cache.learner(participant, block, steps, keep=keep) as learner:
            return int(self.queries[learner.select()])

    def synthesise(
        self, block: Block, answers: Sequence, participant: int | None
    ) -> SynthesizedQuery:
        """The synthesis of ``block``'s next query after ``answers`` (a study with synthesis).

        The belief is eq. 2 over the domain's hypotheses with each answered query's own
        ``delta_phi``; the pool queries asked are not offered again (a synthesised query
        masks none). The random restarts' seed is
        :func:`~richpref.study._synthesis.synthesis_seed` of the study's seed,
        ``participant``, ``block`` and the position. A synthesised query whose drives, as the
        browser draws them, fail the study's perceptibility criterion is replaced by the
        synthesis's pool query.

        Args:
            block: ``"comparison"`` or ``"rich"``.
            answers: every answer of the block so far, in order (as :meth:`learner` takes
                them).
            participant: whose answers they are (their number).

        Returns:
            The query; ``synthesised`` is False when it is the pool query ``pool_query``.

        Raises:
            ValueError: for a study without synthesis, or no ``participant``.
        """
        if block not in self.synthesizers:
            raise ValueError("this study asks pool queries (its config has no synthesis).")
        if participant is None:
            raise ValueError(
                "a synthesised query needs the participant's number: it seeds the random "
                "restarts, so that every server synthesises the same query."
            )
        steps = self.steps(answers)
        with self.learner_cache.learner(participant, block, steps) as learner:
            probs, asked = learner.probabilities, learner.asked.copy()
        seed = synthesis_seed(self.config.seed, participant, block, len(steps))
        query = self.synthesizers[block].synthesize(probs, asked, np.random.default_rng(seed))
        if query.synthesised and not self._perceptible(query):
            # Not seen in practice (the synthesis checks the same drives): show the pool's.
            domain, best = self.domain, query.pool_query
            env, pair = int(domain.query_env[best]), domain.query_pair[best]
            return SynthesizedQuery(
                delta_phi=domain.delta_phi[best].copy(),
                controls=domain.train_controls[env, pair].copy(),
                start=domain.train.starts[env].copy(),
                env=env,
                objective=query.pool_objective,
                pool_query=best,
                pool_objective=query.pool_objective,
                synthesised=False,
                delta_norm=float(domain.delta_norm[best]),
                seconds=query.seconds,
            )
        return query

    def _perceptible(self, query: SynthesizedQuery) -> bool:
        """Whether ``query``'s two drives, as :meth:`query_payload` draws them, pass."""
        a, b = self._drives(synthesised_text(query))
        return bool(self.config.criterion().passes(visibility(a[None], b[None]))[0])

    def _roll_out(self, text: str) -> np.ndarray:
        """The drives A and B of a stored synthesised query, ``(2, T + 1, 4)`` (read-only)."""
        states = SynthesizedQuery.from_json(json.loads(text)).states(self.domain.config.world)
        states.setflags(write=False)
        return states

    def _warm_up(self, synthesizer: QuerySynthesizer) -> None:
        """Compiles ``synthesizer`` for every belief size it meets, and the drives' rollout."""
        synthesizer.warm_up()
        uniform = np.full(self.domain.hypotheses.shape[0], 1.0 / self.domain.hypotheses.shape[0])
        synthesizer.synthesize(uniform, None, np.random.default_rng(0)).states(
            self.domain.config.world
        )

    def map_hypothesis(
        self, block: Block, answers: Sequence, participant: int | None = None
    ) -> int:
        """The most probable hypothesis of ``block``'s learner after ``answers``.

        Args:
            block: ``"comparison"`` or ``"rich"``.
            answers: every answer of the block, in order (as :meth:`learner` takes them).
            participant: whose answers they are (see :meth:`next_query`).
        """
        with self.learner_cache.learner(participant, block, self.steps(answers)) as learner:
            return int(np.argmax(learner.probabilities))

    def validation_situations(self, rng: np.random.Generator) -> list[int]:
        """The test situations in the order the validation phase shows them.

        One situation per test environment (a random start of it, the environments in a
        random order) before any environment repeats; on a domain other than driving, the
        test situations in a random order.
        """
        if self.frames is not None:
            return self.frames.validation_situations(rng)
        spe = self.domain.config.test_starts_per_env
        num_envs = self.domain.test_features.shape[1] // spe
        starts = rng.permuted(np.tile(np.arange(spe), (num_envs, 1)), axis=1)
        return [
            int(env * spe + starts[env, round_])
            for round_ in range(spe)
            for env in rng.permutation(num_envs)
        ]

    # --------------------------------------------------------------- what is shown
    def query_payload(self, row: TrainingQuery) -> dict:
        """A training query's drives as the browser draws them, left and right.

        A synthesised query's drives are its controls rolled out from its start state, beside
        the other car of its training environment. On a domain other than driving, the two
        trajectories' rendered frames (``frames``: ``left`` and ``right`` PNG data URLs).
        """
        if self.frames is not None:
            return self.frames.query_payload(int(row.query_index), bool(row.a_on_left))
        domain = self.domain
        sign = 1.0 if row.a_on_left else -1.0
        if getattr(row, "synthesised", None) is not None:
            env = SynthesizedQuery.from_json(json.loads(row.synthesised)).env
            drive_a, drive_b = self._drives(row.synthesised)
            delta_phi = np.asarray(stored_delta_phi(row.synthesised))
        else:
            env, (a, b) = domain.query_env[row.query_index], domain.query_pair[row.query_index]
            drive_a, drive_b = self.paths.train[env, a], self.paths.train[env, b]
            delta_phi = domain.delta_phi[row.query_index]
        left, right = (drive_a, drive_b) if row.a_on_left else (drive_b, drive_a)
        return {
            "kind": str(domain.train.kinds[env]),
            "left": _states(left),
            "right": _states(right),
            "other": _states(self.paths.train_other[env]),
            # The learner's view of the query, left minus right (for simulated participants).
            "delta_phi": np.round(sign * delta_phi, 9).tolist(),
        }

    def validation_payload(self, item: ValidationItem) -> dict:
        """A validation item's two drives (each block's MAP reward's optimum) for the browser."""
        s = item.situation
        hyps = {"rich": item.rich_hypothesis, "comparison": item.comparison_hypothesis}
        left, right = ("rich", "comparison") if item.rich_on_left else ("comparison", "rich")
        if self.frames is not None:
            return self.frames.validation_payload(s, hyps[left], hyps[right])
        return {
            "kind": str(self.domain.test.kinds[s]),
            "left": _states(self.paths.test[hyps[left], s]),
            "right": _states(self.paths.test[hyps[right], s]),
            "other": _states(self.paths.test_other[s]),
            # Each trajectory's features (the units of the learner), for simulated participants.
            "left_features": np.round(self.domain.test_features[hyps[left], s], 9).tolist(),
            "right_features": np.round(self.domain.test_features[hyps[right], s], 9).tolist(),
        }

    def meta(self) -> dict:
        """What the front end needs once: the features in plain words, items, the road.

        A domain other than driving has no road (``world``): the browser shows its frames.
        """
        common = {
            "validation_items": list(VALIDATION_ITEMS),
            "post_items": list(POST_ITEMS),
            "likert_points": LIKERT_POINTS,
            "queries_per_block": self.config.queries_per_block,
            "validation_total": self.config.validation_items,
        }
        if self.frames is not None:
            return {"features": self.frames.features(), **common}
        world = self.domain.config.world
        return {
            "features": [
                {"name": name, "label": FEATURE_LABELS[name][0], "text": FEATURE_LABELS[name][1]}
                for name in FEATURE_NAMES
            ],
            **common,
            "world": {
                "lane_centers": list(world.lane_centers),
                "lane_width": world.lane_width,
                "fences": list(world.fences),
                "road_half_width": world.road_half_width,
                "dt": world.dt,
                "car_length": CAR_LENGTH,
                "car_width": CAR_WIDTH,
            },
        }

    # ----------------------------------------------------------------- credentials
    def shared_secret(self, name: str) -> bytes:
        """A random secret all server processes share (:func:`shared_secret`)."""
        return shared_secret(self.sessions, name)

    def set_admin_password(self, password: str) -> None:
        """Stores the hash of the admin password (replacing any earlier one)."""
        set_admin_password(self.sessions, password)

    def make_admin_password(self) -> str | None:
        """Generates and stores an admin password unless one is set; returns it, or None.

        Safe when several server processes start together: only one of them stores one.
        """
        return make_admin_password(self.sessions)

    def has_admin_password(self) -> bool:
        """Whether an admin password has been set."""
        return has_admin_password(self.sessions)

    def check_admin_password(self, password: str) -> bool:
        """Whether ``password`` is the admin password."""
        return check_admin_password(self.sessions, password)

    # ------------------------------------------------------------------ researcher side
    def participants(self) -> pd.DataFrame:
        """One row per participant: code, order, progress and timestamps."""
        return participants_table(self.sessions)

    def delete_participant(self, code: str) -> None:
        """Deletes a participant and every answer of theirs."""
        delete_participant(self.sessions, code)

    def tables(self) -> dict[str, pd.DataFrame]:
        """Every answer as tidy tables (:func:`export_tables`)."""
        return export_tables(self.sessions)


def _states(array: np.ndarray) -> list[list[float]]:
    """A drive's states for JSON: float64, rounded to 6 decimals."""
    return np.round(np.asarray(array, dtype=np.float64), 6).tolist()


def _driving_settings(domain_config: DomainConfig) -> dict[str, str]:
    """The settings a study database records for a driving domain."""
    return {
        "domain": artifact.config_hash(domain_config),
        "domain_config": json.dumps(artifact.config_to_dict(domain_config)),
    }


def _check_settings(
    sessions: sessionmaker[Session], config: StudyConfig, domain_settings: dict[str, str]
) -> None:
    """Stores the study's config and domain on first use; refuses another study's database."""
    wanted = {"study_config": config.to_json(), **domain_settings}
    try:
        _claim_settings(sessions, wanted)
    except IntegrityError:  # another server process stored them at the same moment
        _claim_settings(sessions, wanted)


def _claim_settings(sessions: sessionmaker[Session], wanted: dict[str, str]) -> None:
    """Stores ``wanted`` settings that are missing; refuses when a stored one differs."""
    with sessions.begin() as session:
        for key, value in wanted.items():
            stored = session.get(Setting, key)
            if stored is None:
                session.add(Setting(key=key, value=value))
                session.flush()
            elif stored.value != value:
                raise StudyMismatchError(
                    f"this database holds a study with another {key.replace('_', ' ')} "
                    f"({stored.value[:300]}); start it with the same settings, or use "
                    "another database (--db) for a new study."
                )


def stored_domain_config(sessions: sessionmaker[Session]) -> DomainConfig:
    """The :class:`~richpref.driving.pool.DomainConfig` a study database was created with.

    Raises:
        StudyMismatchError: when the database holds no study yet.
    """
    with sessions() as session:
        stored = session.get(Setting, "domain_config")
        other = session.get(Setting, "domain_source")
    if stored is None and other is not None:
        raise StudyMismatchError(
            "this database holds a study on a domain other than driving; its analysis needs "
            "the driving domain (export its answers with `richpref study export`)."
        )
    if stored is None:
        raise StudyMismatchError("this database holds no study yet: serve it once first.")
    return artifact.config_from_dict(json.loads(stored.value))

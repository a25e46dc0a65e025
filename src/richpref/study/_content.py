"""The study's content seam: what a study shows of its domain, chosen by the domain's kind.

A :class:`DomainContent` answers everything the study needs from a domain: the pool queries
it may show, the settings a database records for the domain, the features' labels, the
validation situations' order, the payloads the browser shows, and what ``meta()`` adds.
:func:`content_of` picks the domain kind's content (:data:`CONTENTS`: the driving canvas's
:class:`~richpref.study._driving.DrivingContent`), else the frames every rendered domain has
(:class:`~richpref.study._domains.FrameContent`). :func:`stored_domain` is the inverse of
``settings()``: the domain a study database was created with, loaded (or built) again, so
that ``study analyze`` works on every domain.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from typing import Protocol

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from richpref.domains import artifact as artifacts
from richpref.domains.domain import Domain
from richpref.driving import artifact as driving_artifact
from richpref.errors import StudyMismatchError
from richpref.study._domains import FrameContent
from richpref.study._driving import DrivingContent
from richpref.study.answers import Apartness
from richpref.study.config import StudyConfig
from richpref.study.models import Setting


class DomainContent(Protocol):
    """What a study shows of its domain (module docstring).

    Attributes:
        feature_names: the features a rich answer may name, in the learner's order.
    """

    feature_names: tuple[str, ...]

    def queries(self) -> np.ndarray:
        """The pool queries the study may show, ``(Q,)`` indices into ``delta_phi``."""

    def too_few(self, count: int) -> str:
        """Why ``queries_per_block`` exceeds the ``count`` queries it may show."""

    def settings(self) -> dict[str, str]:
        """The settings a study database records for the domain (a restart must match)."""

    def features(self) -> list[dict]:
        """The features as ``meta()`` lists them: ``name``, ``label``, ``text``."""

    def meta(self) -> dict:
        """What ``meta()`` adds for this domain (the road's geometry, or nothing)."""

    def validation_situations(self, rng: np.random.Generator) -> list[int]:
        """The test situations in the order the validation phase shows them."""

    def query_payload(self, row) -> dict:
        """A shown training query (``query_index``, ``a_on_left``, ...) for the browser."""

    def validation_payload(self, situation: int, left: int, right: int) -> dict:
        """Hypotheses ``left``'s and ``right``'s optima in test situation ``situation``."""

    def sprite(self, key: str, split: str, where: int, which: int) -> bytes | None:
        """A trajectory's frames as one PNG for the browser's cache, or ``None`` (no such)."""

    def apartness(self, row) -> Apartness:
        """How different a training query's trajectories look (as ``query_payload`` draws)."""

    def situation_apartness(self, situation: int, first: int, second: int) -> Apartness:
        """How different two hypotheses' optima look in a test situation."""


CONTENTS: dict[str, Callable[..., DomainContent]] = {"driving": DrivingContent}
"""Each domain kind's own content (its extension point); others get :class:`FrameContent`."""


def content_of(
    domain: Domain, config: StudyConfig, report: Callable[[str], None] = lambda stage: None
) -> DomainContent:
    """The content of a study on ``domain`` with ``config`` (module docstring).

    Raises:
        ValueError: when the config does not fit the domain (synthesis or ``min_distance``
            where they do not apply, a domain that renders nothing).
    """
    return CONTENTS.get(domain.kind, FrameContent)(domain, config, report)


def stored_domain(
    sessions: sessionmaker[Session],
    root: str | os.PathLike = "artifacts",
    progress: Callable[[str, int, int], None] | None = None,
) -> Domain:
    """The domain a study database was created with, loaded from ``root`` (built if absent).

    A driving study records its config (``domain_config``); any other its source's
    description, build config and feature names (``domain_source``).

    Raises:
        StudyMismatchError: when the database holds no study yet.
        ArtifactError: when the domain cannot be rebuilt.
    """
    with sessions() as session:
        driving = session.get(Setting, "domain_config")
        other = session.get(Setting, "domain_source")
        driving, other = (None if s is None else json.loads(s.value) for s in (driving, other))
    if driving is not None:
        recipe, config, source = driving_artifact.RECIPE, driving, None
    elif other is not None:
        recipe, config = artifacts.GENERIC, other["config"]
        source = artifacts.source_from_description(other["source"])
    else:
        raise StudyMismatchError("this database holds no study yet: serve it once first.")
    config = recipe.config_from_dict(config)
    domain, _, _ = artifacts.build_or_load(recipe, config, source, root, progress)
    return domain

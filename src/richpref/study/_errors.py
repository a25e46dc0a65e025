"""The requests the study refuses, as domain errors (the web app maps them to HTTP statuses).

The classes live in :mod:`richpref.errors`, under the one root :class:`~richpref.errors.
RichprefError`; they are importable from here too.
"""

from __future__ import annotations

from richpref.errors import (  # noqa: F401 (re-exported)
    InvalidAnswerError,
    StudyError,
    StudyMismatchError,
    UnknownParticipantError,
    WrongItemError,
)

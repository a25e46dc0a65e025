"""The requests the study refuses, as domain errors (the web app maps them to HTTP statuses)."""

from __future__ import annotations


class StudyError(Exception):
    """A request the study refuses."""


class UnknownParticipantError(StudyError):
    """No participant has this token (or the participant was deleted)."""


class WrongItemError(StudyError):
    """An answer to an item that is not the participant's current one, or a changed answer."""


class InvalidAnswerError(StudyError):
    """An answer outside the allowed values."""


class StudyMismatchError(ValueError):
    """The database belongs to a study with another config or another driving domain."""

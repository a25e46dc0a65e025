"""Every error richpref raises on purpose, under one root: :class:`RichprefError`.

One module holds them all, as BoTorch's ``exceptions`` does, so that a caller can catch
everything richpref refuses with ``except RichprefError`` and nothing else. Each error keeps
the builtin base it had before this module existed (``ValueError`` for bad input,
``RuntimeError`` for failed work), so code that catches those still catches it. The modules
that raise them re-export them under their old names (``richpref.learning.belief.
ImpossibleObservationError`` is this module's class).

::

    RichprefError
    ├── MissingExtraError (ImportError)         a layer imported without its extra
    ├── OutputPathError (ValueError)            an output path that cannot be written
    ├── ArtifactError (ValueError)              a missing, corrupt or mismatched artifact
    │   └── DomainArtifactError                 ... of a domain of ``richpref.domains``
    │       └── SourceImportError               ... whose source module is not on the path
    ├── ImpossibleObservationError (ValueError) an answer no hypothesis can give
    ├── TaskFailedError (RuntimeError)          some simulation tasks failed
    ├── DatabaseError (ValueError)              a study database that cannot be used
    ├── StudyMismatchError (ValueError)         a database of another study
    ├── ProtocolError (ValueError)              a study protocol file that cannot be used
    └── StudyError                              a request the study refuses
        ├── UnknownParticipantError
        ├── WrongItemError
        └── InvalidAnswerError
"""

from __future__ import annotations


class RichprefError(Exception):
    """The root of every error richpref raises on purpose."""


class MissingExtraError(RichprefError, ImportError):
    """A layer imported without the extra that installs what it needs (:mod:`richpref.extras`)."""


class OutputPathError(RichprefError, ValueError):
    """An output path that cannot be written."""


class ArtifactError(RichprefError, ValueError):
    """A missing, corrupt or mismatched artifact."""


class DomainArtifactError(ArtifactError):
    """A missing, corrupt or mismatched domain artifact, or a source that cannot be saved."""


class SourceImportError(DomainArtifactError):
    """An artifact's source module is not importable here: a path to set, not a corruption.

    Run from the module's folder, or add that folder to ``PYTHONPATH``.
    """


class ImpossibleObservationError(RichprefError, ValueError):
    """Raised when an answer has zero likelihood under every hypothesis still in the belief."""


class TaskFailedError(RichprefError, RuntimeError):
    """Some tasks failed; every other task's results were stored."""


class DatabaseError(RichprefError, ValueError):
    """A database URL that cannot be used, or a database this version cannot serve."""


class StudyMismatchError(RichprefError, ValueError):
    """The database belongs to a study with another config or another driving domain."""


class ProtocolError(RichprefError, ValueError):
    """A study protocol file that cannot be used, and why (one line naming the field)."""


class StudyError(RichprefError):
    """A request the study refuses (the web app maps each kind to an HTTP status)."""


class UnknownParticipantError(StudyError):
    """No participant has this token (or the participant was deleted)."""


class WrongItemError(StudyError):
    """An answer to an item that is not the participant's current one, or a changed answer."""


class InvalidAnswerError(StudyError):
    """An answer outside the allowed values."""

"""One error root: every public error class richpref defines is a RichprefError, in one module."""

import importlib
import inspect
import pkgutil

import pytest

import richpref
from richpref import errors


def _modules():
    for info in pkgutil.walk_packages(richpref.__path__, "richpref."):
        if ".migrations" in info.name:  # alembic's env.py runs a migration when imported
            continue
        yield importlib.import_module(info.name)


def test_every_error_richpref_defines_is_under_the_root_and_in_errors():
    seen = set()
    for module in _modules():
        for _, value in inspect.getmembers(module, inspect.isclass):
            # private ones (a leading underscore) are control flow that never leaves its module
            public = not value.__name__.startswith("_")
            if issubclass(value, BaseException) and value.__module__.startswith("richpref"):
                if not public:
                    continue
                seen.add(value)
                assert issubclass(value, errors.RichprefError), value
                assert value.__module__ == "richpref.errors", value
    assert len(seen) == 15  # the root and the fourteen errors beneath it


@pytest.mark.parametrize(
    ("old_home", "name", "builtin"),
    [
        ("richpref.paths", "OutputPathError", ValueError),
        ("richpref.driving.artifact", "ArtifactError", ValueError),
        ("richpref.domains.artifact", "DomainArtifactError", ValueError),
        ("richpref.experiments.executors", "TaskFailedError", RuntimeError),
        ("richpref.learning.belief", "ImpossibleObservationError", ValueError),
        ("richpref.study.db", "DatabaseError", ValueError),
        ("richpref.study._errors", "StudyMismatchError", ValueError),
        ("richpref.study._errors", "InvalidAnswerError", errors.StudyError),
        ("richpref.errors", "MissingExtraError", ImportError),
    ],
)
def test_old_names_are_the_same_classes_with_their_old_bases(old_home, name, builtin):
    cls = getattr(importlib.import_module(old_home), name)
    assert cls is getattr(errors, name)
    assert issubclass(cls, builtin) and issubclass(cls, errors.RichprefError)


def test_a_raised_error_is_caught_by_the_root():
    """The core raises under the root: one ``except RichprefError`` catches it."""
    import numpy as np

    from richpref.learning import belief

    with pytest.raises(errors.RichprefError) as caught:
        belief.normalize(np.full((2, 3), -np.inf))
    assert isinstance(caught.value, ValueError)

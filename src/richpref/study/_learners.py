"""The participants' learners between requests: a bounded cache that the database can rebuild.

Choosing a participant's next query needs the belief their block's answers lead to. Replaying
every earlier answer on each request makes an answer cost more the later it comes; instead a
:class:`LearnerCache` keeps the learner of each recent (participant, block) after the answers
it has observed, and a request applies only the answers that came since.

The database stays the only record of the answers; a request passes all of the block's
answers it read from there. A cached learner is used only when the answers it has observed
are exactly the first of those, and then observes the rest: the answer being committed, or
several when another server process recorded answers this one has not seen. Otherwise it is
replaced by a replay of the answers: a first request, an evicted entry, a restart, an answer
the cache saw that was not committed after all (the stored one differs). A learner served
from the cache is therefore always what a fresh replay of the same answers gives, bit for bit:
the same observations in the same order. Keys only say where to look: an entry is checked by
its answers, so one left by a deleted participant, say, can never mislead another.

Requests never share a learner: a request takes its entry out of the cache, uses it and puts
it back; a concurrent request for the same key finds none and builds its own.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace

from richpref.learning import Learner
from richpref.study.answers import Block

DEFAULT_CACHED_LEARNERS = 1000
"""How many learners a study keeps by default: both blocks of 500 participants at once (about
30 kB each at paper size, 2000 hypotheses and ~3200 queries: ~30 MB per server process)."""

Step = tuple[int | tuple[float, ...], int, int | None]
"""One answer as a learner observes it: the query (its index in the learner's pool, or a
synthesised query's ``delta_phi`` as a tuple of floats), the choice (0 = A) and the feature's
index (None for none). Plain values, compared with ``==``: a step says all its learner
uses."""


@dataclass(frozen=True)
class CacheCounts:
    """What a :class:`LearnerCache` has done since it was made.

    Attributes:
        reused: requests served by a cached learner (catching up on the answers since).
        rebuilt: requests whose learner was replayed from the first answer.
        observed: answers observed by learners, replays included.
    """

    reused: int = 0
    rebuilt: int = 0
    observed: int = 0


@dataclass
class _Entry:
    """A learner and the answers it has observed, in order."""

    steps: tuple[Step, ...]
    learner: Learner


class LearnerCache:
    """The learners of recent keys (participant, block), least recently used evicted first.

    Args:
        new_learner: returns a learner of a block that has observed nothing.
        size: how many learners to keep; 0 keeps none (every request replays).

    Raises:
        ValueError: for a negative size.
    """

    def __init__(
        self, new_learner: Callable[[Block], Learner], size: int = DEFAULT_CACHED_LEARNERS
    ) -> None:
        if not isinstance(size, int) or isinstance(size, bool) or size < 0:
            raise ValueError(f"size must be a non-negative integer, got {size!r}.")
        self.size = size
        self._new_learner = new_learner
        self._entries: OrderedDict[tuple, _Entry] = OrderedDict()
        self._lock = threading.Lock()
        self._counts = CacheCounts()

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    @property
    def counts(self) -> CacheCounts:
        """What the cache has done so far (:class:`CacheCounts`)."""
        with self._lock:
            return self._counts

    def replay(self, block: Block, steps: Sequence[Step]) -> Learner:
        """A new learner of ``block`` that has observed ``steps``, in order."""
        learner = self._new_learner(block)
        _observe(learner, steps)
        return learner

    @contextmanager
    def learner(
        self, key: Hashable | None, block: Block, steps: Sequence[Step], *, keep: bool = True
    ) -> Iterator[Learner]:
        """The learner of ``block`` after ``steps``, for the duration of a ``with`` block.

        Args:
            key: whose answers ``steps`` are (a participant's id); None uses a fresh replay
                and keeps nothing.
            block: the learner's block.
            steps: every answer of the block so far, in order, as stored.
            keep: whether the learner may be put back afterwards; False when the ``with``
                block changes it in a way a replay would not (a random selection draws from
                its stream).

        Yields:
            A learner no other request uses; it is put back (when ``keep``) only when the
            ``with`` block ends without an exception.
        """
        steps = tuple(steps)
        if key is None or self.size == 0:
            self._count(rebuilt=1, observed=len(steps))
            yield self.replay(block, steps)
            return
        entry = self._up_to_date(self._take((key, block)), block, steps)
        yield entry.learner
        if keep:
            self._put((key, block), entry)

    def _up_to_date(self, entry: _Entry | None, block: Block, steps: tuple[Step, ...]) -> _Entry:
        """``entry`` caught up on ``steps``, or a replay of them when it is not a prefix."""
        done = 0 if entry is None else len(entry.steps)
        if entry is None or entry.steps != steps[:done]:
            self._count(rebuilt=1, observed=len(steps))
            return _Entry(steps, self.replay(block, steps))
        _observe(entry.learner, steps[done:])
        entry.steps = steps
        self._count(reused=1, observed=len(steps) - done)
        return entry

    def _take(self, key: tuple) -> _Entry | None:
        with self._lock:
            return self._entries.pop(key, None)

    def _put(self, key: tuple, entry: _Entry) -> None:
        with self._lock:
            self._entries[key] = entry  # a concurrent request's entry is as good: replace it
            self._entries.move_to_end(key)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)

    def _count(self, **more: int) -> None:
        with self._lock:
            counts = self._counts
            self._counts = replace(counts, **{k: getattr(counts, k) + n for k, n in more.items()})


def _observe(learner: Learner, steps: Sequence[Step]) -> None:
    for query, choice, feature in steps:
        learner.observe(choice, feature, query_index=query)

"""A study's protocol as a file: what participants read, how they withdraw, what they agreed to.

An ethics board approves a protocol, not a program. Its texts are a TOML file (the
template, with the schema in its comments: :func:`template_text`, or ``richpref study
protocol --template``): who runs the study and how to reach them, the purpose, the
procedure, the duration, risks, benefits, compensation, what is recorded and for how long,
the right to withdraw and what withdrawing does, the consent statement, the debrief, and the
post-study questionnaire's items (by default the paper's Table 2 and Fig. 6(c) items).
:func:`load_protocol` reads and checks one, each mistake on one line that names the field;
``richpref study serve --protocol FILE`` serves it, stores it under its hash, and records with
each participant the version and hash they agreed to. Without ``--protocol`` the server
serves :data:`DEMONSTRATION` (the template itself), and says on the consent page and in its
log that it names no investigator.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from richpref.errors import ProtocolError
from richpref.study.config import FREE_TEXT, MAX_POST_ITEMS, POST_ITEMS

TEMPLATE = Path(__file__).parent / "protocol_template.toml"
"""The template: every field, with what it is for."""

ON_WITHDRAWAL = ("delete", "flag")
"""What withdrawing does to a participant's answers: removes them, or keeps them flagged."""

CONSENT_FIELDS = (
    "purpose",
    "procedure",
    "duration",
    "risks",
    "benefits",
    "compensation",
    "data",
    "retention",
    "withdrawal",
    "statement",
)
"""The consent section's texts, in the order the consent page shows them."""

_EMAIL = re.compile(r"^[^@\s]+@[^@\s]+\.[^@\s]+$")


@dataclass(frozen=True)
class Investigator:
    """Someone who runs the study."""

    name: str
    role: str
    affiliation: str
    email: str


@dataclass(frozen=True)
class Protocol:
    """A study's protocol (the fields of :data:`TEMPLATE`).

    Attributes:
        version: the protocol's version; an amendment is a new one.
        title: the study's title, shown at the top of every page.
        investigators: who runs it.
        contact_email: whom participants write to.
        ethics_board: the committee that approved it, with the approval number.
        consent: the consent page's texts by field (:data:`CONSENT_FIELDS`).
        on_withdrawal: ``delete`` or ``flag`` (:data:`ON_WITHDRAWAL`).
        debrief: the last page's text.
        demonstration: the built-in demonstration protocol, which names no investigator.
        questionnaire: the post-study items, each rated 1-7 (strongly disagree to strongly
            agree); a file without ``[questionnaire]`` asks the paper's Table 2
            (:data:`~richpref.study.config.POST_ITEMS`).
    """

    version: str
    title: str
    investigators: tuple[Investigator, ...]
    contact_email: str
    ethics_board: str
    consent: dict[str, str]
    on_withdrawal: Literal["delete", "flag"]
    debrief: str
    demonstration: bool = False
    questionnaire: tuple[str, ...] = POST_ITEMS

    def to_dict(self) -> dict:
        """Plain JSON data (what ``/api/meta`` serves and the database stores).

        A protocol asking Table 2's items leaves ``questionnaire`` out, as protocols did
        before it was a field: their stored text and hash stay the same.
        """
        data = dataclasses.asdict(self)
        data["investigators"] = [dataclasses.asdict(i) for i in self.investigators]
        data["questionnaire"] = list(self.questionnaire)
        if self.questionnaire == POST_ITEMS:
            del data["questionnaire"]
        return data

    def to_json(self) -> str:
        """Canonical JSON: sorted keys, so equal protocols have equal text and hash."""
        return json.dumps(self.to_dict(), sort_keys=True, ensure_ascii=False)

    def digest(self) -> str:
        """The SHA-256 of :meth:`to_json`, in hex: what a participant's consent points to."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    @classmethod
    def from_json(cls, text: str) -> Protocol:
        """Inverse of :meth:`to_json`.

        Raises:
            ProtocolError: when ``text`` is not a stored protocol.
        """
        try:
            data = json.loads(text)
            data["investigators"] = tuple(Investigator(**i) for i in data["investigators"])
            data["questionnaire"] = tuple(data.get("questionnaire", POST_ITEMS))
            return cls(**data)
        except (json.JSONDecodeError, KeyError, TypeError) as error:
            raise ProtocolError(f"not a stored protocol: {error}") from None


def served_questionnaires(protocol_texts: Iterable[str]) -> list[tuple[str, ...]]:
    """Table 2's items, then the questionnaire of each stored protocol (its JSON text).

    Table 2's stand for participants from before protocols were stored.
    """
    return [POST_ITEMS, *(Protocol.from_json(text).questionnaire for text in protocol_texts)]


def item_statements(questionnaires: Iterable[Sequence[str]]) -> list[list[str]]:
    """Each item number's distinct statements over ``questionnaires``, first seen first.

    Returns:
        One list per item number up to the longest questionnaire's.
    """
    questionnaires = list(questionnaires)
    longest = max((len(items) for items in questionnaires), default=0)
    return [
        list(dict.fromkeys(items[k] for items in questionnaires if len(items) > k))
        for k in range(longest)
    ]


def template_text() -> str:
    """The template file's text (``richpref study protocol --template``)."""
    return TEMPLATE.read_text(encoding="utf-8")


def load_protocol(path: str | Path) -> Protocol:
    """Reads and checks a protocol file.

    Raises:
        ProtocolError: for a file that is missing or not TOML, an unknown or missing field, a
            field of the wrong type, an empty text, an address that is not an email, or an
            ``on_withdrawal`` other than ``delete`` or ``flag``; the message names the field.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ProtocolError(f"cannot read the protocol {path}: {error.strerror}.") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise ProtocolError(f"{path} is not TOML: {error}.") from None
    try:
        return protocol_from_dict(data)
    except ProtocolError as error:
        raise ProtocolError(f"{path}: {error}") from None


def protocol_from_dict(data: dict) -> Protocol:
    """A :class:`Protocol` from the TOML file's data, every field checked.

    Raises:
        ProtocolError: as :func:`load_protocol` (without the file's name).
    """
    _keys(
        data,
        "the protocol",
        {"version", "title", "investigators", "contact", "consent", "withdrawal", "debrief"},
        {"demonstration", "questionnaire"},
    )
    investigators = data["investigators"]
    if not isinstance(investigators, list) or not investigators:
        raise ProtocolError(
            "investigators must list at least one [[investigators]] table (name, role, "
            "affiliation, email)."
        )
    people = []
    for k, person in enumerate(investigators, start=1):
        where = f"investigators #{k}"
        if not isinstance(person, dict):
            raise ProtocolError(f"{where} must be a table (name, role, affiliation, email).")
        _keys(person, where, {"name", "role", "affiliation", "email"})
        people.append(Investigator(**{key: _text(person, key, where) for key in person}))
        _email(people[-1].email, f"{where}.email")
    contact = _table(data, "contact")
    _keys(contact, "[contact]", {"email", "ethics_board"})
    consent = _table(data, "consent")
    _keys(consent, "[consent]", set(CONSENT_FIELDS))
    withdrawal = _table(data, "withdrawal")
    _keys(withdrawal, "[withdrawal]", {"on_withdrawal"})
    if withdrawal["on_withdrawal"] not in ON_WITHDRAWAL:
        raise ProtocolError(
            f'[withdrawal].on_withdrawal must be "delete" or "flag", got '
            f"{withdrawal['on_withdrawal']!r}."
        )
    debrief = _table(data, "debrief")
    _keys(debrief, "[debrief]", {"text"})
    demonstration = data.get("demonstration", False)
    if not isinstance(demonstration, bool):
        raise ProtocolError(f"demonstration must be true or false, got {demonstration!r}.")
    questionnaire = POST_ITEMS
    if "questionnaire" in data:
        questionnaire = _questionnaire(_table(data, "questionnaire"))
    protocol = Protocol(
        version=_text(data, "version", "the protocol"),
        title=_text(data, "title", "the protocol"),
        investigators=tuple(people),
        contact_email=_text(contact, "email", "[contact]"),
        ethics_board=_text(contact, "ethics_board", "[contact]"),
        consent={key: _text(consent, key, "[consent]") for key in CONSENT_FIELDS},
        on_withdrawal=withdrawal["on_withdrawal"],
        debrief=_text(debrief, "text", "[debrief]"),
        demonstration=demonstration,
        questionnaire=questionnaire,
    )
    _email(protocol.contact_email, "[contact].email")
    return protocol


def _questionnaire(table: dict) -> tuple[str, ...]:
    """The ``[questionnaire]`` table's items, checked."""
    _keys(table, "[questionnaire]", {"items"})
    items = table["items"]
    if not isinstance(items, list) or not 1 <= len(items) <= MAX_POST_ITEMS:
        raise ProtocolError(
            f"[questionnaire].items must list 1 to {MAX_POST_ITEMS} statements, got {items!r}."
        )
    texts = []
    for k, item in enumerate(items, start=1):
        if not isinstance(item, str) or not item.strip():
            raise ProtocolError(
                f"[questionnaire].items #{k} must be a non-empty text, got {item!r}."
            )
        if not re.fullmatch(FREE_TEXT, item):
            raise ProtocolError(f"[questionnaire].items #{k} holds a control character.")
        texts.append(" ".join(item.split()))
    if len(set(texts)) < len(texts):
        raise ProtocolError("[questionnaire].items must not repeat a statement.")
    return tuple(texts)


def _keys(data: dict, where: str, required: set[str], optional: set[str] = frozenset()) -> None:
    unknown = sorted(set(data) - required - optional)
    if unknown:
        raise ProtocolError(
            f"{where} has unknown fields {unknown}; it takes {sorted(required | optional)} "
            "(see `richpref study protocol --template`)."
        )
    missing = sorted(required - set(data))
    if missing:
        raise ProtocolError(f"{where} lacks {missing} (see `richpref study protocol --template`).")


def _table(data: dict, key: str) -> dict:
    if not isinstance(data[key], dict):
        raise ProtocolError(f"{key} must be a [{key}] table.")
    return data[key]


def _text(data: dict, key: str, where: str) -> str:
    value = data[key]
    if not isinstance(value, str) or not value.strip():
        raise ProtocolError(f"{where}.{key} must be a non-empty text, got {value!r}.")
    return value.strip()


def _email(value: str, where: str) -> None:
    if not _EMAIL.fullmatch(value):
        raise ProtocolError(f"{where} must be an email address, got {value!r}.")


DEMONSTRATION = protocol_from_dict(tomllib.loads(template_text()))
"""The template as a protocol: what ``study serve`` shows without ``--protocol``."""

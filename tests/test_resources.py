"""The memory budget: parsing sizes, the environment's override, half the free memory."""

import pytest

from richpref import resources


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0", 0),
        ("123", 123),
        ("1.5GiB", 3 * 2**29),
        ("512 MiB", 512 * 2**20),
        ("8G", 8 * 2**30),
        ("2GB", 2 * 10**9),
        ("4kib", 4096),
    ],
)
def test_parse_bytes(text, expected):
    assert resources.parse_bytes(text) == expected


@pytest.mark.parametrize("text", ["", "lots", "-1GiB", "1 parsec", "GiB"])
def test_parse_bytes_rejects_what_is_not_a_size(text):
    with pytest.raises(ValueError, match=r"not a memory size.*8GiB"):
        resources.parse_bytes(text)


def test_default_budget_is_half_the_free_memory(monkeypatch):
    monkeypatch.delenv(resources.BUDGET_VARIABLE, raising=False)
    monkeypatch.setattr(resources, "available_memory", lambda: 10 * 2**30)
    assert resources.default_memory_budget() == 5 * 2**30
    monkeypatch.setattr(resources, "available_memory", lambda: None)
    assert resources.default_memory_budget() == resources.FALLBACK_BUDGET
    monkeypatch.setenv(resources.BUDGET_VARIABLE, "3GiB")
    assert resources.default_memory_budget() == 3 * 2**30


def test_available_memory_reads_the_machine():
    free = resources.available_memory()
    assert free is None or free > 0

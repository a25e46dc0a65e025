"""The package metadata a researcher relies on: license, citation, extras, typing, changelog."""

import pathlib
import re
import tomllib

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[<>=!~;\[ ]", r, maxsplit=1)[0].lower() for r in requirements}


def test_the_license_is_mit_in_spdx_form_and_shipped():
    assert PROJECT["license"] == "MIT"
    assert PROJECT["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "Copyright (c) 2026 the richpref developers" in text
    requires = PYPROJECT["build-system"]["requires"]
    versions = [re.fullmatch(r"setuptools>=(\d+)", r) for r in requires]
    assert any(v and int(v[1]) >= 77 for v in versions)  # the first with SPDX license support
    # PEP 639: a license expression excludes license classifiers (setuptools refuses both).
    assert not [c for c in PROJECT["classifiers"] if c.startswith("License ::")]


def test_extras_postgres_is_its_own_and_dev_has_everything_the_tests_use():
    extras = PROJECT["optional-dependencies"]
    assert _names(extras["postgres"]) == {"psycopg2-binary"}
    dev = _names(extras["dev"])
    assert "psycopg2-binary" in dev or "richpref" in dev
    # starlette's TestClient imports httpx2 (with httpx alone it warns, and warnings fail tests).
    assert {"httpx", "httpx2", "schemathesis", "playwright"} <= dev


def test_classifiers_and_urls():
    classifiers = set(PROJECT["classifiers"])
    assert {
        "Intended Audience :: Science/Research",
        "Operating System :: OS Independent",
        "Typing :: Typed",
        "Programming Language :: Python :: 3.11",
    } <= classifiers
    minimum = PROJECT["requires-python"].removeprefix(">=")
    assert f"Programming Language :: Python :: {minimum}" in classifiers
    urls = PROJECT["urls"]
    assert {"Homepage", "Repository", "Issues"} <= set(urls)
    assert all(u.startswith("https://github.com/richpref/richpref") for u in urls.values())


def test_the_package_is_typed():
    assert (ROOT / "src" / "richpref" / "py.typed").exists()
    assert "py.typed" in PYPROJECT["tool"]["setuptools"]["package-data"]["richpref"]


def test_the_citation_names_the_software_and_the_paper():
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert citation["cff-version"] == "1.2.0" and citation["type"] == "software"
    assert citation["version"] == PROJECT["version"] and citation["license"] == "MIT"
    (paper,) = citation["references"]
    assert paper["doi"] == "10.1145/3171221.3171284" and paper["year"] == 2018
    assert [a["family-names"] for a in paper["authors"]] == ["Basu", "Singhal", "Dragan"]
    assert "Learning from Richer Human Guidance" in paper["title"]


def test_the_changelog_has_this_version_and_unreleased_work():
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in changelog
    assert f"## [{PROJECT['version']}] - " in changelog
    unreleased = changelog.split("## [Unreleased]")[1].split(f"## [{PROJECT['version']}]")[0]
    for item in ("perceptibility", "completion", "--workers", "hardening", "postgres"):
        assert item in unreleased

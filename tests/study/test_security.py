"""The study server's protections: one test per attack of the outside review, and a fuzz.

Every refused request is checked twice: its status, and that the database did not change.
"""

import io
import os
import re
import shutil
from collections import Counter
from pathlib import Path

import anyio
import httpx
import pandas as pd
import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from tests.study.conftest import SMALL_STUDY
from typer.testing import CliRunner

from richpref.cli import app as cli
from richpref.study.db import open_database
from richpref.study.security import (
    MAX_BODY,
    MAX_NESTING,
    CsrfGuard,
    LoginThrottle,
    SecurityMiddleware,
    json_depth,
    neutralise_formulas,
    normalise_hosts,
    same_origin,
    split_host,
)
from richpref.study.service import Study, export_tables, set_admin_password
from richpref.study.simulate import http_participant, participant_for
from richpref.study.web import create_app

BASE = "http://127.0.0.1"
SAME_ORIGIN = {"Origin": BASE}
PASSWORD = "s3cret"
AUTH = ("admin", PASSWORD)
FORMULA = '=HYPERLINK("https://evil.example/?"&A1,"click")'


@pytest.fixture
def study(make_study):
    made = make_study()
    made.set_admin_password(PASSWORD)
    return made


@pytest.fixture
def client(study):
    with TestClient(create_app(study), base_url=BASE) as test_client:
        yield test_client


def snapshot(study) -> dict[str, str]:
    """Every table of the database, as CSV text (so that NaN/NaT compare equal)."""
    return {name: t.to_csv(index=False) for name, t in export_tables(study.sessions).items()}


def register(client) -> dict:
    response = client.post("/api/participants", json={"consent": True})
    assert response.status_code == 201
    return {"X-Participant-Token": response.json()["token"]}


def csrf_token(client) -> str:
    page = client.get("/admin", auth=AUTH)
    assert page.status_code == 200
    return re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)


class Commenting:
    """A simulated participant who leaves ``comment`` in the post-study questionnaire."""

    def __init__(self, inner, comment: str):
        self.inner, self.comment = inner, comment

    def respond(self, state):
        request = self.inner.respond(state)
        if request is not None and request[0] == "/api/post":
            return request[0], request[1] | {"comment": self.comment}
        return request


# ------------------------------------------------------------------- 1. CSRF on admin routes
@pytest.mark.parametrize(
    ("headers", "with_token"),
    [
        ({"Origin": "https://evil.example"}, True),  # the review's attack (saved credentials)
        ({"Origin": "https://evil.example"}, False),
        ({"Origin": "http://127.0.0.1:9999"}, True),  # another origin on this machine
        ({"Origin": "null", "Referer": "https://evil.example/page"}, True),
        ({"Origin": "null"}, True),
        ({"Referer": "https://evil.example/"}, True),
        ({}, True),  # neither Origin nor Referer
        (SAME_ORIGIN, False),  # same origin but no token
    ],
)
def test_cross_site_admin_deletes_are_refused(client, study, headers, with_token):
    register(client)
    code = study.participants()["participant"].iloc[0]
    data = {"confirm": code} | ({"csrf_token": csrf_token(client)} if with_token else {})
    before = snapshot(study)
    response = client.post(
        f"/admin/participants/{code}/delete",
        data=data,
        headers=headers,
        auth=AUTH,
        follow_redirects=False,
    )
    assert response.status_code == 403 and response.json()["detail"]
    assert snapshot(study) == before


def test_forged_foreign_and_expired_csrf_tokens_are_refused(client, study):
    register(client)
    code = study.participants()["participant"].iloc[0]
    now = [1_000_000.0]
    stale = CsrfGuard(b"k", clock=lambda: now[0])
    issued = stale.token()
    now[0] += 13 * 3600
    assert not stale.valid(issued) and stale.valid(stale.token())
    good = csrf_token(client)
    issued_at, _, mac = good.partition(".")
    before = snapshot(study)
    for token in (
        "",
        "123.abc",
        CsrfGuard().token(),  # another server's secret
        f"{int(issued_at) + 1}.{mac}",  # the MAC of another time
        good + "0",
        "x" * 99,
    ):
        response = client.post(
            f"/admin/participants/{code}/delete",
            data={"confirm": code, "csrf_token": token},
            headers=SAME_ORIGIN,
            auth=AUTH,
        )
        assert response.status_code == 403, token
    assert snapshot(study) == before


@pytest.mark.parametrize(
    "headers",
    [SAME_ORIGIN, {"Origin": "null", "Referer": f"{BASE}/admin"}, {"Referer": f"{BASE}/admin"}],
)
def test_a_same_origin_delete_with_the_token_still_works(client, study, headers):
    register(client)
    keep = register(client)
    code = study.participants()["participant"].iloc[0]
    response = client.post(
        f"/admin/participants/{code}/delete",
        data={"confirm": code, "csrf_token": csrf_token(client)},
        headers=headers,
        auth=AUTH,
        follow_redirects=False,
    )
    assert response.status_code == 303 and response.headers["location"] == "/admin"
    assert code not in study.participants()["participant"].tolist()
    assert client.get("/api/state", headers=keep).status_code == 200


def test_same_origin_compares_host_and_port():
    assert same_origin({"origin": "http://127.0.0.1:8000", "host": "127.0.0.1:8000"})
    assert same_origin({"origin": "http://localhost", "host": "localhost:80"})
    assert same_origin({"origin": "https://study.example.org", "host": "study.example.org"})
    assert same_origin({"origin": "http://[::1]:8000", "host": "[::1]:8000"})
    assert same_origin({"origin": "null", "referer": "http://h:1/admin?x", "host": "h:1"})
    assert not same_origin({"origin": "http://127.0.0.1:8001", "host": "127.0.0.1:8000"})
    assert not same_origin({"origin": "http://evil.example", "referer": "http://h/", "host": "h"})
    assert not same_origin({"origin": "file://", "host": "h"})
    assert not same_origin({"origin": "http://h:99999", "host": "h"})
    assert not same_origin({"host": "h"})


# ------------------------------------------------------------- 2. a working delete confirmation
def test_the_admin_page_confirms_deletes_without_inline_script(client, study):
    register(client)
    code = study.participants()["participant"].iloc[0]
    page = client.get("/admin", auth=AUTH).text
    assert '<script src="/static/admin.js"' in page
    assert not re.search(r"<script(?![^>]*\bsrc=)", page)  # no inline script
    assert not re.search(r"\son[a-z]+\s*=", page) and "style=" not in page
    # The code is typed by the admin, not pre-filled (the old hidden input shadowed confirm()).
    assert '<input type="text" name="confirm" required' in page
    assert f'value="{code}"' not in page
    script = client.get("/static/admin.js")
    assert script.status_code == 200 and "javascript" in script.headers["content-type"]
    assert "window.confirm(" in script.text and "preventDefault" in script.text
    before = snapshot(study)
    wrong = client.post(
        f"/admin/participants/{code}/delete",
        data={"confirm": code.lower(), "csrf_token": csrf_token(client)},
        headers=SAME_ORIGIN,
        auth=AUTH,
    )
    assert wrong.status_code == 422 and "code" in wrong.json()["detail"]
    assert snapshot(study) == before


CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


@pytest.mark.slow
def test_an_admin_deletes_in_chromium_after_confirming(server):
    """The real browser, under the real CSP: the dialog shows; cancel keeps, OK deletes."""
    if not Path(CHROMIUM).exists():
        if os.environ.get("RICHPREF_REQUIRE_BROWSER"):
            pytest.fail("Debian's chromium is not installed")
        pytest.skip("Debian's chromium is not installed: apt-get install chromium")
    from playwright.sync_api import expect, sync_playwright

    for _ in range(2):
        assert httpx.post(f"{server.url}/api/participants", json={"consent": True}).is_success
    engine, sessions = open_database(str(server.db))
    password = "browser-s3cret"
    set_admin_password(sessions, password)  # the server reads it from the database
    try:
        codes = export_tables(sessions)["participants"]["participant"].tolist()
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"], headless=True
            )
            context = browser.new_context(
                http_credentials={"username": "admin", "password": password}
            )
            page = context.new_page()
            errors = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            dialogs = []
            page.goto(f"{server.url}/admin")
            expect(page.locator("h1")).to_contain_text("2 real, 0 pilot, 0 test; 0 simulated")
            form = page.locator(f'form[data-code="{codes[0]}"]')
            form.locator("input[name=confirm]").fill(codes[0])

            def dismiss(dialog):
                dialogs.append(dialog.message)
                dialog.dismiss()

            page.once("dialog", dismiss)
            form.locator("button").click()
            page.wait_for_timeout(300)
            assert dialogs and codes[0] in dialogs[0]
            assert export_tables(sessions)["participants"]["participant"].tolist() == codes

            def accept(dialog):
                dialogs.append(dialog.message)
                dialog.accept()

            page.once("dialog", accept)
            with page.expect_navigation():
                form.locator("button").click()
            expect(page.locator("h1")).to_contain_text("1 real, 0 pilot, 0 test; 0 simulated")
            assert len(dialogs) == 2
            assert export_tables(sessions)["participants"]["participant"].tolist() == codes[1:]
            assert not [e for e in errors if "Content Security Policy" in e], errors
            browser.close()
    finally:
        engine.dispose()


# ------------------------------------------------------------------ 3. out-of-range numbers
BIG_POSITIONS = ["9223372036854775808", "1000001", "-9223372036854775809", "NaN", "Infinity"]


@pytest.mark.parametrize("position", [*BIG_POSITIONS, "-Infinity", "1e400", "0.5", '"0"', "true"])
def test_out_of_range_positions_are_422_not_500(client, study, position):
    headers = register(client) | {"Content-Type": "application/json"}
    state = client.get("/api/state", headers=headers).json()
    before = snapshot(study)
    bodies = {
        "/api/answer": f'{{"block": "comparison", "position": {position}, "choice": "left"}}',
        "/api/validation": f'{{"position": {position}, "choice": "left", '
        '"ratings": {"left": [4, 4, 4, 4], "right": [4, 4, 4, 4]}}',
    }
    for path, body in bodies.items():
        response = client.post(path, content=body.encode(), headers=headers)
        assert response.status_code == 422, (path, response.text)
        assert all("input" not in issue for issue in response.json()["detail"])
    assert client.get("/api/state", headers=headers).json() == state
    assert snapshot(study) == before


@pytest.mark.parametrize("rating", ["NaN", "Infinity", "9223372036854775808", "4.5", '"4"'])
def test_non_finite_and_huge_ratings_are_422(client, study, rating):
    headers = register(client) | {"Content-Type": "application/json"}
    before = snapshot(study)
    ratings = f'{{"left": [4, 4, 4, {rating}], "right": [4, 4, 4, 4]}}'
    body = f'{{"position": 0, "choice": "left", "ratings": {ratings}}}'
    assert client.post("/api/validation", content=body.encode(), headers=headers).status_code == 422
    post = f'{{"ratings": [4, 4, 4, 4, {rating}], "comment": "x"}}'
    assert client.post("/api/post", content=post.encode(), headers=headers).status_code == 422
    assert snapshot(study) == before


def test_whole_numbers_written_with_a_fraction_are_the_integers_the_schema_admits(client, study):
    """JSON Schema's ``integer`` admits ``1.0``; so does the server, as the integer 1."""
    schema = client.get("/openapi.json").json()["components"]["schemas"]
    assert schema["ComparisonAnswer"]["properties"]["position"]["type"] == "integer"
    headers = register(client) | {"Content-Type": "application/json"}
    body = b'{"block": "comparison", "position": 0.0, "choice": "left"}'
    assert client.post("/api/answer", content=body, headers=headers).status_code == 200
    training = export_tables(study.sessions)["training"]
    answered = training[training["answered_at"].notna()]
    assert answered["position"].tolist() == [0]
    post = b'{"ratings": [4.0, 4, 4, 4, 7.0, 4, 4, 4], "comment": ""}'  # eight items
    assert client.post("/api/post", content=post, headers=headers).status_code == 409  # not yet


def test_each_blocks_answer_schema_admits_exactly_what_the_study_accepts(client, study):
    """A rich answer needs a feature the domain has (or "unknown"); a comparison takes none."""
    spec = client.get("/openapi.json").json()
    body = spec["paths"]["/api/answer"]["post"]["requestBody"]["content"]["application/json"]
    assert body["schema"]["discriminator"]["propertyName"] == "block"
    schemas = spec["components"]["schemas"]
    rich = schemas["RichAnswer"]
    assert "feature" in rich["required"]
    assert rich["properties"]["feature"]["enum"] == [*study.feature_names, "unknown"]
    assert "feature" not in schemas["ComparisonAnswer"].get("required", [])
    headers = register(client)
    before = snapshot(study)
    refused = [
        {"block": "rich", "position": 0, "choice": "left", "feature": None},
        {"block": "rich", "position": 0, "choice": "left"},
        {"block": "rich", "position": 0, "choice": "left", "feature": "colour"},
        {"block": "comparison", "position": 0, "choice": "left", "feature": "speed"},
        {"block": "no_such_block", "position": 0, "choice": "left"},
    ]
    for answer in refused:
        response = client.post("/api/answer", json=answer, headers=headers)
        assert response.status_code == 422, (answer, response.text)
        assert response.json()["detail"][0]["loc"][0] == "body"  # the schema's, not the study's
    assert snapshot(study) == before
    answer = {"block": "comparison", "position": 0, "choice": "left", "feature": None}
    assert client.post("/api/answer", json=answer, headers=headers).status_code == 200


def test_the_largest_allowed_position_is_a_409_not_a_500(client, study):
    headers = register(client)
    before = snapshot(study)
    body = {"block": "comparison", "position": 10**6, "choice": "left"}
    assert client.post("/api/answer", json=body, headers=headers).status_code == 409
    assert snapshot(study) == before


@pytest.mark.parametrize("depth", [33, 5000])
def test_json_nested_too_deep_is_a_422_naming_the_limit(client, study, depth):
    """Deep nesting is valid JSON: it gets the 422 the schema lists, not a parser's 400."""
    headers = register(client) | {"Content-Type": "application/json"}
    before = snapshot(study)
    body = '{"block": "comparison", "position": 0, "choice": ' + "[" * (depth - 1)
    body += "]" * (depth - 1) + "}"
    response = client.post("/api/answer", content=body.encode(), headers=headers)
    assert response.status_code == 422
    assert f"deeper than {MAX_NESTING} levels" in response.json()["detail"]
    assert snapshot(study) == before


def test_json_at_the_nesting_limit_reaches_the_app(client):
    headers = register(client) | {"Content-Type": "application/json"}
    inner = "[" * (MAX_NESTING - 1) + "]" * (MAX_NESTING - 1)
    body = '{"block": "comparison", "position": 0, "choice": ' + inner + "}"
    response = client.post("/api/answer", content=body.encode(), headers=headers)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "comparison", "choice"]


def test_json_depth_counts_brackets_outside_strings():
    assert json_depth(b"4") == 0
    assert json_depth(b'{"a": [1, {"b": "[[[{"}], "c": {}}') == 3
    assert json_depth(rb'["\\", ["\"]]"]]') == 2
    assert json_depth(b"[" * 40 + b"]" * 40) == 40


# ------------------------------------------------------------------------ 4. body size limit
def test_a_50_mb_body_is_refused_with_413_before_it_is_read(client, study):
    headers = register(client) | {"Content-Type": "application/json"}
    before = snapshot(study)
    huge = b'{"block": "comparison", "position": 0, "choice": "' + b"x" * (50 << 20) + b'"}'
    response = client.post("/api/answer", content=huge, headers=headers)
    assert response.status_code == 413
    assert len(response.content) < 200 and "too large" in response.json()["detail"]
    assert snapshot(study) == before


def test_a_chunked_body_over_the_limit_is_refused_with_413(client, study):
    headers = register(client) | {"Content-Type": "application/json"}
    before = snapshot(study)

    def chunks():
        yield b'{"block": "comparison", "position": 0, "choice": "'
        for _ in range(20):
            yield b"x" * 8192
        yield b'"}'

    response = client.post("/api/answer", content=chunks(), headers=headers)
    assert "content-length" not in response.request.headers
    assert response.status_code == 413 and "too large" in response.json()["detail"]
    assert snapshot(study) == before


def test_the_middleware_stops_a_streamed_body_without_calling_the_app():
    called = []

    async def app(scope, receive, send):  # pragma: no cover - must not run
        called.append(scope)

    middleware = SecurityMiddleware(app, allowed_hosts=["h"], max_body=100)
    incoming = [{"type": "http.request", "body": b"x" * 40, "more_body": True}] * 5
    sent = []

    async def receive():
        return incoming.pop(0)

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "path": "/api/post", "headers": [(b"host", b"h")]}
    anyio.run(middleware, scope, receive, send)
    assert not called and sent[0]["status"] == 413
    assert len(incoming) == 2  # it stopped reading at the first chunk over the limit


def test_validation_errors_do_not_echo_huge_inputs(client, study):
    headers = register(client)
    before = snapshot(study)
    big = "x" * (MAX_BODY - 1000)
    for body in (
        {"block": "comparison", "position": 0, "choice": big},
        {"block": "comparison", "position": 0, "choice": "left", big: 1},
        {"ratings": [big[:10_000]] * 5},
    ):
        response = client.post("/api/answer", json=body, headers=headers)
        assert response.status_code == 422
        assert len(response.content) < 3000
        assert "x" * 300 not in response.text
        for issue in response.json()["detail"]:
            assert set(issue) == {"loc", "msg", "type"}
    json_headers = headers | {"Content-Type": "application/json"}
    broken = b'{"position": "' + b"x" * 50_000  # not JSON: 422 json_invalid
    broken = client.post("/api/answer", content=broken, headers=json_headers)
    assert broken.status_code == 422 and len(broken.content) < 1000
    for unparsable in (b'{"position": ' + b"1" * 50_000 + b"}", b"[" * 50_000):
        # Too many digits for Python's int, too deep for its parser: a 422 saying so.
        response = client.post("/api/answer", content=unparsable, headers=json_headers)
        assert response.status_code == 422 and len(response.content) < 1000
        assert isinstance(response.json()["detail"], str)
    assert snapshot(study) == before


# ------------------------------------------------------------------- 5. admin login throttle
def test_sixty_wrong_admin_passwords_are_throttled_without_scrypt(client, study, monkeypatch):
    now = [0.0]
    client.app.state.login_throttle = LoginThrottle(clock=lambda: now[0])
    checks = []
    check = study.check_admin_password
    monkeypatch.setattr(study, "check_admin_password", lambda pw: checks.append(pw) or check(pw))
    register(client)
    before = snapshot(study)
    statuses = [client.get("/admin", auth=("admin", f"guess{k}")).status_code for k in range(60)]
    assert statuses == [401] * 5 + [429] * 55  # locked out after 5 failures
    assert len(checks) == 5  # no scrypt while locked out
    locked = client.get("/admin", auth=AUTH)  # even the right password waits
    assert locked.status_code == 429 and int(locked.headers["retry-after"]) >= 1
    assert locked.json()["detail"] and len(checks) == 5
    code = study.participants()["participant"].iloc[0]
    delete = client.post(f"/admin/participants/{code}/delete", data={"confirm": code}, auth=AUTH)
    assert delete.status_code == 429
    assert snapshot(study) == before
    now[0] += int(locked.headers["retry-after"])
    assert client.get("/admin", auth=AUTH).status_code == 200  # after the lockout: resets
    assert client.get("/admin", auth=("admin", "wrong")).status_code == 401


def test_the_back_off_grows_and_a_quiet_window_forgets():
    now = [0.0]
    throttle = LoginThrottle(clock=lambda: now[0], lockout=2, max_lockout=30, window=100)
    assert [throttle.failure("a") for _ in range(4)] == [0.0] * 4
    waits = []
    for _ in range(6):
        waits.append(throttle.failure("a"))
        now[0] += waits[-1]
    assert waits == [2, 4, 8, 16, 30, 30]
    assert throttle.retry_after("b") == 0  # per client address
    now[0] += 101
    assert throttle.failure("a") == 0  # forgotten after a quiet window
    throttle.success("a")
    assert throttle.retry_after("a") == 0
    small = LoginThrottle(max_clients=3)
    for k in range(10):
        small.failure(str(k))
    assert len(small._failures) == 3


# ------------------------------------------------------------------------ 6. security headers
@pytest.mark.parametrize(
    ("method", "path", "no_store"),
    [
        ("GET", "/", True),
        ("GET", "/static/app.js", False),
        ("GET", "/static/admin.js", False),
        ("GET", "/api/meta", True),
        ("GET", "/api/state", True),
        ("GET", "/admin", True),
        ("GET", "/admin/export/post.csv", True),
        ("GET", "/nowhere", False),
        ("POST", "/api/answer", True),
    ],
)
def test_every_response_has_the_security_headers(client, study, method, path, no_store):
    headers = register(client)
    response = client.request(method, path, headers=headers, auth=AUTH)
    csp = response.headers["content-security-policy"]
    for directive in (
        "default-src 'self'",
        "img-src 'self' data:",
        "frame-ancestors 'none'",
        "form-action 'self'",
        "base-uri 'none'",
    ):
        assert directive in csp
    assert "unsafe-inline" not in csp and "unsafe-eval" not in csp
    assert response.headers["x-frame-options"] == "DENY"
    assert response.headers["x-content-type-options"] == "nosniff"
    assert response.headers["referrer-policy"] == "same-origin"
    assert (response.headers.get("cache-control") == "no-store") == no_store


def test_the_participant_page_needs_no_inline_script_or_style(client):
    page = client.get("/").text
    assert not re.search(r"<script(?![^>]*\bsrc=)", page)
    assert not re.search(r"\son[a-z]+\s*=", page) and "style=" not in page
    assert '<script src="/static/app.js">' in page and 'href="/favicon.ico"' in page
    script = client.get("/static/app.js").text
    assert "eval(" not in script and "new Function" not in script
    assert "style=" not in script and not re.search(r"\son[a-z]+=", script)


def test_refusals_from_the_middleware_carry_the_headers_too(client):
    for response in (
        client.get("/api/meta", headers={"Host": "evil.example"}),
        client.post("/api/participants", content=b"x" * (MAX_BODY + 1)),
    ):
        assert response.status_code in (400, 413)
        assert response.headers["x-frame-options"] == "DENY"
        assert "frame-ancestors 'none'" in response.headers["content-security-policy"]


# --------------------------------------------------------------------------- 7. Host allowlist
@pytest.mark.parametrize(
    "host",
    ["evil.example", "evil.example:8000", "127.0.0.2", "localhost.evil.example", "", "[::2]"],
)
def test_unknown_hosts_are_refused_and_change_nothing(client, study, host):
    register(client)
    before = snapshot(study)
    for method, path in (("POST", "/api/participants"), ("GET", "/admin"), ("GET", "/")):
        response = client.request(
            method, path, json={"consent": True}, headers={"Host": host}, auth=AUTH
        )
        assert response.status_code == 400, (host, path)
        assert response.json() == {"detail": "this server does not serve that Host."}
    assert snapshot(study) == before


@pytest.mark.parametrize(
    "host", ["127.0.0.1", "127.0.0.1:8000", "localhost:1", "LOCALHOST", "[::1]:8000", "[::1]"]
)
def test_the_loopback_names_are_served_on_any_port(client, host):
    assert client.get("/api/meta", headers={"Host": host}).status_code == 200


def test_allowed_hosts_replace_the_default(study):
    app = create_app(study, allowed_hosts=["study.example.org", "::1"])
    with TestClient(app, base_url="http://study.example.org:8443") as client:
        assert client.get("/api/meta").status_code == 200
        assert client.get("/api/meta", headers={"Host": "[::1]:80"}).status_code == 200
        assert client.get("/api/meta", headers={"Host": "localhost"}).status_code == 400
    assert normalise_hosts(["[::1]", "::1", "Example.org:80"]) == {"::1", "example.org"}
    assert split_host("a:b") is None and split_host("h:0") is None and split_host("[::1") is None
    with pytest.raises(ValueError, match="not a host"):
        normalise_hosts(["http://x/"])


# -------------------------------------------------------------------- 8. CSV formula injection
def test_neutralise_formulas_prefixes_formula_cells_only():
    frame = pd.DataFrame(
        {
            "text": ["=1+1", "+A1", "-2", "@SUM(A1)", "\tx", "\rx", "ok", None, "", "a=b"],
            "number": [-1, 2, -3, 4, 5, 6, 7, 8, 9, 10],
            "when": pd.to_datetime(["2024-01-01"] * 10),
        }
    ).astype({"text": "object"})
    out = neutralise_formulas(frame)
    assert out["text"].tolist()[:7] == ["'=1+1", "'+A1", "'-2", "'@SUM(A1)", "'\tx", "'\rx", "ok"]
    assert pd.isna(out["text"].iloc[7]) and out["text"].tolist()[8:] == ["", "a=b"]
    pd.testing.assert_frame_equal(out[["number", "when"]], frame[["number", "when"]])
    assert frame["text"].iloc[0] == "=1+1"  # the input is left alone
    strings = neutralise_formulas(pd.DataFrame({"s": pd.array(["=x", pd.NA], dtype="string")}))
    assert strings["s"].iloc[0] == "'=x" and strings["s"].isna().iloc[1]


def test_exports_defuse_formulas_in_csv_and_keep_parquet_exact(client, study, tmp_path):
    http_participant(client, Commenting(participant_for(study.domain, 0), FORMULA))
    before = snapshot(study)
    csv = client.get("/admin/export/post.csv", auth=AUTH)
    assert csv.status_code == 200
    assert pd.read_csv(io.StringIO(csv.text))["comment"].tolist() == ["'" + FORMULA]
    parquet = client.get("/admin/export/post.parquet", auth=AUTH)
    assert pd.read_parquet(io.BytesIO(parquet.content))["comment"].tolist() == [FORMULA]
    assert snapshot(study) == before


def test_the_cli_export_defuses_formulas_in_csv(make_study, study_domain, tmp_path):
    db = tmp_path / "cli-export.db"
    study = make_study(db=db)
    with TestClient(create_app(study), base_url=BASE) as client:
        http_participant(client, Commenting(participant_for(study_domain, 0), FORMULA))
    runner = CliRunner()
    for fmt in ("csv", "parquet"):
        out = tmp_path / fmt
        result = runner.invoke(
            cli, ["study", "export", "--db", str(db), "--out", str(out), "--format", fmt]
        )
        assert result.exit_code == 0, result.output
    assert pd.read_csv(tmp_path / "csv" / "post.csv")["comment"].tolist() == ["'" + FORMULA]
    assert pd.read_parquet(tmp_path / "parquet" / "post.parquet")["comment"].tolist() == [FORMULA]


# ------------------------------------------------------------------------ 10. the admin page
def test_the_admin_page_shows_comments_dashes_and_simulated_participants(
    client, study, monkeypatch
):
    http_participant(client, Commenting(participant_for(study.domain, 0), "<script>x</script>"))
    register(client)  # unfinished: no completion time
    from richpref.study.simulate import run_participant

    run_participant(study, participant_for(study.domain, 1))
    before = snapshot(study)
    page = client.get("/admin", auth=AUTH).text
    assert "(3: 2 real, 0 pilot, 0 test; 1 simulated)" in page
    assert "&lt;script&gt;x&lt;/script&gt;" in page and "<script>x" not in page
    assert "(simulated participant)" in page and page.count('class="badge">simulated<') == 1
    assert not re.search(r">(NaT|None|nan|NaN)<", page)
    assert "<td>\N{EN DASH}</td>" in page
    people = study.participants()
    people["external_id"] = ["<b>P1</b>", None, "PROLIFIC-2"][: len(people)]
    monkeypatch.setattr(study, "participants", lambda: people)
    page = client.get("/admin", auth=AUTH).text
    assert "<th>external id</th>" in page and "&lt;b&gt;P1&lt;/b&gt;" in page
    assert "PROLIFIC-2" in page
    monkeypatch.setattr(study, "participants", lambda: people.drop(columns="external_id"))
    assert "external id" not in client.get("/admin", auth=AUTH).text
    assert snapshot(study) == before


# -------------------------------------------------------------- 9. the schema and the fuzz
def test_the_schema_declares_the_error_bodies(client):
    paths = client.get("/openapi.json").json()["paths"]
    expected = {
        ("/api/participants", "post"): {"400", "413", "422"},
        ("/api/state", "get"): {"400", "404", "422"},
        ("/api/answer", "post"): {"400", "404", "409", "413", "422"},
        ("/api/validation", "post"): {"400", "404", "409", "413", "422"},
        ("/api/post", "post"): {"400", "404", "409", "413", "422"},
        ("/admin", "get"): {"400", "401", "429", "503"},
        ("/admin/participants/{code}/delete", "post"): {"401", "403", "404", "422", "429"},
    }
    for (path, method), codes in expected.items():
        responses = paths[path][method]["responses"]
        assert codes <= set(responses), (path, set(responses))
        for code in codes:
            schema = responses[code]["content"]["application/json"]["schema"]
            assert schema["$ref"].endswith(
                "/ValidationErrorBody" if code == "422" else "/ErrorBody"
            )


@pytest.fixture(params=["sqlite", "postgresql"])
def fuzz_app(request, study_domain, tmp_path):
    """The app on a fresh database of each kind (PostgreSQL refuses what SQLite stores)."""
    postgres = request.getfixturevalue("postgres_url") if request.param == "postgresql" else None
    engine, sessions = open_database(postgres or str(tmp_path / "fuzz.db"))
    study = Study(study_domain, sessions, SMALL_STUDY)
    study.set_admin_password(PASSWORD)
    # schemathesis's in-process client sends `Host: testserver`.
    yield create_app(study, allowed_hosts=["testserver"]), study
    engine.dispose()


FUZZ_EXAMPLES = 30
"""Examples per operation and generation mode (positive: valid requests, negative: not)."""


@pytest.mark.slow
def test_the_api_conforms_to_its_schema_under_fuzzing(fuzz_app):
    """Schemathesis, in-process, on every operation: no 5xx, nothing outside the schema.

    (Hypothesis drives each operation here rather than ``schema.parametrize``, whose lazy
    fixture loader does not run on this pytest.)
    """
    from schemathesis.checks import not_a_server_error
    from schemathesis.specs.openapi.checks import (
        content_type_conformance,
        negative_data_rejection,
        response_headers_conformance,
        response_schema_conformance,
        status_code_conformance,
    )

    app, study = fuzz_app
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    checks = [
        not_a_server_error,
        status_code_conformance,
        content_type_conformance,
        response_headers_conformance,
        response_schema_conformance,
        negative_data_rejection,
    ]
    statuses = Counter()
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 9
    for operation in operations:
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):

            @settings(
                max_examples=FUZZ_EXAMPLES,
                deadline=None,
                suppress_health_check=list(HealthCheck),
                derandomize=True,
                database=None,
            )
            @given(case=operation.as_strategy(mode))
            def run(case):
                response = case.call_and_validate(checks=checks)
                statuses[response.status_code] += 1

            try:
                run()
            except Unsatisfiable:
                assert mode is GenerationMode.NEGATIVE  # nothing to get wrong (GET /api/meta)
    assert statuses[200] and statuses[422] and not any(code >= 500 for code in statuses)
    tables = export_tables(study.sessions)
    for column in ("position", "query_index"):  # no NaN or huge number reached the database
        assert tables["training"][column].between(0, 10**6).all()

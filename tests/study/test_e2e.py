"""End to end in a real headless Chromium (Debian's package), driven by Playwright.

One study server and one browser serve the whole module (each test has its own browser
context, so its own local storage, and its own participants); database checks select the
test's participants by their codes.
"""

import json
import math
import os
import shutil
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import expect, sync_playwright
from sqlalchemy import select
from tests.study.conftest import SMALL_STUDY, Server

from richpref.study.config import StudyConfig
from richpref.study.db import open_database
from richpref.study.models import Setting, TrainingQuery
from richpref.study.service import Study, export_tables
from richpref.study.simulate import http_participant, participant_for

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TOKEN = "richpref-study-token"
CODE = "E2E-CODE"  # the server's completion code (its completion URL is /returned)
SHOTS = os.environ.get("RICHPREF_SCREENSHOTS")  # a folder: the tests save screenshots there
BLUE_PIXELS = """(id) => {
  const c = document.getElementById(id);
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i] < 60 && d[i + 1] > 100 && d[i + 2] > 160) n++;
  return n;
}"""
# The participant's car (#1f77b4) in each canvas: its pixel count and centroid, in CSS pixels.
CARS = """() => {
  const out = {};
  for (const side of ['left', 'right']) {
    const c = document.getElementById('canvas-' + side);
    const k = c.width / c.clientWidth;
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0, sx = 0, sy = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (d[i] < 60 && d[i + 1] > 100 && d[i + 2] > 160) {
        n++; sx += (i / 4) % c.width; sy += Math.floor(i / 4 / c.width);
      }
    }
    out[side] = { n: n / (k * k), x: (sx / n + 0.5) / k, y: (sy / n + 0.5) / k };
  }
  return out;
}"""
# Whether the trail's colour (#aec7e8) is drawn within `r` CSS pixels of each point.
TRAIL_AT = """([id, points, r]) => {
  const c = document.getElementById(id);
  const k = c.width / c.clientWidth;
  const ctx = c.getContext('2d');
  return points.map(([x, y]) => {
    const x0 = Math.max(0, Math.round((x - r) * k)), y0 = Math.max(0, Math.round((y - r) * k));
    const w = Math.round(2 * r * k), h = Math.round(2 * r * k);
    const d = ctx.getImageData(x0, y0, w, h).data;
    for (let i = 0; i < d.length; i += 4) {
      if (Math.abs(d[i] - 174) < 25 && Math.abs(d[i + 1] - 199) < 25 && d[i + 2] > 210) return true;
    }
    return false;
  });
}"""
SET_TIME = """(t) => {
  const slider = document.getElementById('time');
  slider.value = String(t);
  slider.dispatchEvent(new Event('input', { bubbles: true }));
}"""
# Clicks the answers of the item shown (the page's own change events fire).
ANSWER = """([side, feature]) => {
  const click = (selector) => document.querySelector(selector).click();
  const shown = (id) => !document.getElementById(id).hidden;
  if (shown('post')) {
    const items = document.querySelectorAll('#post-items tbody tr').length;
    for (let q = 0; q < items; q++) click(`input[name=post-${q}][value="4"]`);
    return 'post';
  }
  click(`input[name=choice][value=${side}]`);
  if (shown('feature-set')) click(`input[name=feature][value=${feature}]`);
  if (shown('ratings')) {
    for (const p of ['left', 'right']) {
      for (let q = 0; q < 4; q++) click(`input[name=${p}-${q}][value="4"]`);
    }
  }
  return 'query';
}"""
# Every shown element of the page that sticks out of [0, width].
OUTSIDE = """(width) => [...document.querySelectorAll('body *')]
  .map((el) => [el, el.getBoundingClientRect()])
  .filter(([el, r]) => r.width > 0 && (r.left < -0.5 || r.right > width + 0.5))
  .map(([el, r]) => `${el.tagName}#${el.id}.${el.className}: ${r.left}..${r.right}`)"""
STATE = """async () => {
  const token = localStorage.getItem('richpref-study-token');
  const response = await fetch('/api/state', { headers: { 'X-Participant-Token': token } });
  return response.json();
}"""


@pytest.fixture(scope="module")
def server(study_artifacts, tmp_path_factory):
    """One running study server for the module, on a fresh SQLite database."""
    _, root, config_file = study_artifacts
    running = Server(tmp_path_factory.mktemp("e2e") / "study.db", root, config_file)
    running.extra = ("--completion-code", CODE, "--completion-url", f"{running.url}/returned")
    yield running.start()
    running.stop()


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        message = "Debian's chromium is not installed: apt-get install chromium (.ci/run does)"
        if os.environ.get("RICHPREF_REQUIRE_BROWSER"):
            pytest.fail(message)
        pytest.skip(message)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield browser
        browser.close()


@pytest.fixture
def context(browser):
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    yield context
    context.close()


@pytest.fixture
def page(context):
    return context.new_page()


def tables_of(server, *codes) -> dict:
    """The exported tables, restricted to the participants ``codes``."""
    engine, sessions = open_database(str(server.db))
    tables = export_tables(sessions)
    engine.dispose()
    return {
        name: t[t["participant"].isin(codes)]
        for name, t in tables.items()
        if "participant" in t  # not the study-wide protocols table
    }


def state_of(page) -> dict:
    return page.evaluate(STATE)


def consent(page, url) -> None:
    page.goto(url)
    expect(page.locator("#consent")).to_be_visible()
    page.check("#consent-box")
    page.click("#start")
    expect(page.locator("#query")).to_be_visible()


def answer_item(page, side="left", feature="unknown") -> None:
    """Answers whatever item the page shows (4 on every scale) and waits for the next one."""
    if page.evaluate(ANSWER, [side, feature]) == "post":
        page.click("#submit-post")
        expect(page.locator("#done")).to_be_visible()
        return
    before = page.locator("#query-title").inner_text()
    page.click("#submit-query")
    page.wait_for_function(
        "(before) => document.getElementById('query').hidden"
        " || document.getElementById('query-title').textContent !== before",
        arg=before,
    )


def complete_study(page) -> None:
    while not page.locator("#done").is_visible():
        answer_item(page)


def test_a_participant_completes_a_short_study_in_chromium(server, page):
    problems = []  # script errors and console errors (a Content-Security-Policy violation)
    page.on("pageerror", lambda error: problems.append(str(error)))
    page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
    page.goto(server.url)
    assert "script-src 'self'" in page.request.get(server.url).headers["content-security-policy"]
    expect(page.locator("#consent")).to_be_visible()
    expect(page.locator("#feature-list")).to_contain_text("Right lane")
    expect(page.locator("#intro-driving")).to_be_visible()
    expect(page.locator("#intro-domain")).to_be_hidden()
    expect(page.locator("#privacy-online")).to_be_hidden()
    expect(page.locator("#start")).to_be_disabled()
    page.check("#consent-box")
    page.click("#start")

    clicks = []
    title = page.locator("#query-title")
    for k in range(2 * SMALL_STUDY.queries_per_block):
        expect(page.locator("#query")).to_be_visible()
        expect(title).to_contain_text(f"question {k % SMALL_STUDY.queries_per_block + 1} of")
        if k == 1:  # reload in the middle: the same question comes back
            before = title.inner_text()
            page.reload()
            expect(title).to_have_text(before)
        # The drive is drawn: the participant's (blue) car is on both canvases.
        page.wait_for_timeout(300)
        assert page.evaluate(BLUE_PIXELS, "canvas-left") > 50
        assert page.evaluate(BLUE_PIXELS, "canvas-right") > 50
        if k == 0 and os.environ.get("RICHPREF_SCREENSHOT"):
            page.wait_for_timeout(2500)
        side = "left" if k % 2 == 0 else "right"
        page.check(f"input[name=choice][value={side}]")
        rich = page.locator("#feature-set").is_visible()
        feature = None
        if rich:
            expect(page.locator("#submit-query")).to_be_disabled()  # the feature is required
            feature = "unknown" if k % 3 == 0 else "cars"
            page.check(f"input[name=feature][value={feature}]")
            if k == 0 and os.environ.get("RICHPREF_SCREENSHOT"):
                page.screenshot(path=os.environ["RICHPREF_SCREENSHOT"], full_page=True)
        clicks.append((side, feature))
        before = title.inner_text()
        page.click("#submit-query")
        if k < 2 * SMALL_STUDY.queries_per_block - 1:
            expect(title).not_to_have_text(before)

    for k in range(SMALL_STUDY.validation_items):
        expect(title).to_contain_text(f"situation {k + 1} of {SMALL_STUDY.validation_items}")
        page.check("input[name=choice][value=left]")
        for q in range(4):
            page.check(f"input[name=left-{q}][value='{q + 4}']")
            expect(page.locator("#submit-query")).to_be_disabled()
        for q in range(4):
            page.check(f"input[name=right-{q}][value='2']")
        page.click("#submit-query")

    expect(page.locator("#post")).to_be_visible()
    items = len(state_of(page)["items"])  # the protocol's: Table 2's and Fig. 6(c)'s
    assert items == 8 and page.locator("#post-items tbody tr").count() == items
    for q in range(items):
        expect(page.locator("#submit-post")).to_be_disabled()
        page.check(f"input[name=post-{q}][value='{q % 5 + 3}']")
    page.fill("#comment", "Clear enough.")
    page.click("#submit-post")
    expect(page.locator("#done")).to_be_visible()
    page.reload()
    expect(page.locator("#done")).to_be_visible()
    expect(page.locator("#experimenter")).to_be_visible()  # a lab participant: no platform

    tables = tables_of(server, state_of(page)["code"])
    assert len(tables["participants"]) == 1
    assert tables["participants"]["completed_at"].notna().all()
    training = tables["training"].sort_values("shown_at")
    assert training["side"].tolist() == [side for side, _ in clicks]
    assert [None if f != f else f for f in training["feature"]] == [f for _, f in clicks]
    validation = tables["validation"]
    assert len(validation) == SMALL_STUDY.validation_items
    for row in validation.itertuples():
        left = row.left_block
        right = "comparison" if left == "rich" else "rich"
        assert row.chosen == left
        assert [getattr(row, f"{left}_q{q}") for q in range(1, 5)] == [4, 5, 6, 7]
        assert [getattr(row, f"{right}_q{q}") for q in range(1, 5)] == [2, 2, 2, 2]
    post = tables["post"].iloc[0]
    assert [post[f"q{q}"] for q in range(1, 9)] == [3, 4, 5, 6, 7, 3, 4, 5]
    assert post["comment"] == "Clear enough."
    assert problems == []


def test_an_unknown_stored_token_starts_afresh(server, page):
    page.goto(server.url)
    page.evaluate(f"localStorage.setItem('{TOKEN}', 'stale')")
    page.reload()
    expect(page.locator("#consent")).to_be_visible()
    assert page.evaluate(f"localStorage.getItem('{TOKEN}')") is None


def measure_query(page, scene: dict, *, trail: bool = True) -> dict:
    """The drawn cars at every time step: separation and travel in canvas pixels.

    ``trail``: also check the trail's dots (not for a drive that may travel less than a car
    length, whose last car covers them).
    """
    steps = len(scene["left"]) - 1
    view = page.evaluate("window.richprefView()")
    cars = []
    for t in range(steps + 1):
        page.evaluate(SET_TIME, t)
        cars.append(page.evaluate(CARS))
    for side in ("left", "right"):  # every drawn car is inside its canvas
        for t, c in enumerate(cars):
            assert c[side]["n"] > 100, (side, t, c)
            assert 0 < c[side]["x"] < view["width"] and 0 < c[side]["y"] < view["height"]
    drawn = [math.dist(*[(c[side]["x"], c[side]["y"]) for side in ("left", "right")]) for c in cars]
    pairs = zip(scene["left"], scene["right"], strict=True)
    world = [math.dist(a[:2], b[:2]) * view["scale"] for a, b in pairs]
    # The pixels agree with the served drives in the shared view (the windscreen moves the
    # centroid of the blue pixels a little towards the back of the car).
    for d, w in zip(drawn, world, strict=True):
        assert abs(d - w) < 3 + 0.05 * w, (drawn, world)

    def travel(side):
        return math.dist(*[(cars[t][side]["x"], cars[t][side]["y"]) for t in (0, steps)])

    def to_px(state):
        x = view["width"] / 2 + (state[0] - view["cx"]) * view["scale"]
        return [x, view["height"] / 2 - (state[1] - view["cy"]) * view["scale"]]

    # The trail: a dot of the trail's colour at each step (the car itself covers the last).
    for side in ("left", "right") if trail else ():
        found = page.evaluate(TRAIL_AT, [f"canvas-{side}", [to_px(s) for s in scene[side]], 4])
        assert sum(found[:-1]) >= steps - 1, (side, found)
    return {
        "separation_px": max(drawn),
        "car_px": 0.09 * view["scale"],
        "travel_px": (travel("left"), travel("right")),
        "scale": view["scale"],
    }


def test_the_two_drives_are_apart_in_the_canvas(server, page):
    consent(page, server.url)
    seen = []
    for k in range(2 * SMALL_STUDY.queries_per_block):
        state = state_of(page)
        assert state["phase"] == "training"
        m = measure_query(page, state["query"])
        seen.append(m)
        if SHOTS and k == 0:
            page.screenshot(path=f"{SHOTS}/desktop-query.png")
        answer_item(page)
    print("drawn queries:", json.dumps(seen))
    for m in seen:  # the server shows only pairs whose cars get a car length apart
        assert m["separation_px"] >= 0.9 * m["car_px"], seen
    # The view frames the cars' motion: a car length is bigger than in a fixed road view.
    assert min(m["car_px"] for m in seen) > 30


def test_on_a_phone_everything_fits_and_each_item_opens_at_its_top(server, browser):
    context = browser.new_context(
        viewport={"width": 390, "height": 844}, device_scale_factor=3, is_mobile=True
    )
    page = context.new_page()
    try:
        page.goto(server.url)
        expect(page.locator("#consent")).to_be_visible()
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        assert page.evaluate(OUTSIDE, 390) == []
        if SHOTS:
            page.screenshot(path=f"{SHOTS}/phone-consent.png", full_page=True)
        page.check("#consent-box")
        page.click("#start")
        expect(page.locator("#query")).to_be_visible()
        shot = 0
        while not page.locator("#done").is_visible():
            assert page.evaluate("window.scrollY") == 0  # each item opens at its top
            assert page.evaluate("document.documentElement.scrollWidth") <= 390
            if page.locator("#query").is_visible():
                page.wait_for_timeout(100)
                for side in ("left", "right"):
                    canvas = page.locator(f"#canvas-{side}")
                    box = canvas.bounding_box()
                    assert box["x"] >= 0 and box["x"] + box["width"] <= 390, box
                    assert box["width"] > 150 and box["y"] + box["height"] <= 844, box
                    size = canvas.evaluate("c => [c.width, c.height, c.clientWidth]")
                    assert size[0] == round(size[2] * 3), size  # a crisp backing store
                    assert page.evaluate(BLUE_PIXELS, f"canvas-{side}") > 50
            assert page.evaluate(OUTSIDE, 390) == []
            if SHOTS and (shot < 1 or (page.locator("#ratings").is_visible() and shot < 2)):
                page.screenshot(path=f"{SHOTS}/phone-{shot}.png", full_page=True)
                shot += 1
            answer_item(page)
        assert page.evaluate("window.scrollY") == 0
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
    finally:
        context.close()


def test_a_stale_tab_is_told_and_shown_the_current_question(server, context):
    first = context.new_page()
    consent(first, server.url)
    second = context.new_page()  # the same browser: the same stored token
    second.goto(server.url)
    title = "Block 1 of 2"
    expect(second.locator("#query-title")).to_contain_text("question 1 of")
    answer_item(first, side="left")
    expect(first.locator("#query-title")).to_contain_text("question 2 of")
    # The stale tab answers question 1 differently: the server refuses (409) ...
    second.check("input[name=choice][value=right]")
    if second.locator("#feature-set").is_visible():
        second.check("input[name=feature][value=unknown]")
    second.click("#submit-query")
    # ... and the tab says so and shows the current question.
    notice = second.locator("#notice")
    expect(notice).to_contain_text("already answered in another tab or window")
    expect(second.locator("#query-title")).to_contain_text("question 2 of")
    expect(second.locator("#query-title")).to_contain_text(title)
    assert second.evaluate("window.scrollY") == 0
    if SHOTS:
        second.screenshot(path=f"{SHOTS}/desktop-stale-tab.png")
    # The same answer from both tabs is stored once; the slower tab just moves on.
    answer_item(second, side="right")
    answer_item(first, side="right")
    expect(first.locator("#query-title")).to_contain_text("question 3 of")
    expect(first.locator("#notice")).to_be_hidden()

    tables = tables_of(server, state_of(first)["code"])
    training = tables["training"].sort_values("position")
    assert training["position"].tolist() == [0, 1, 2]
    assert training["side"].tolist()[:2] == ["left", "right"]
    assert training["answered_at"].notna().tolist() == [True, True, False]


def test_next_participant_and_the_kiosk_address_start_afresh(server, page):
    consent(page, server.url)
    complete_study(page)
    first = state_of(page)["code"]
    expect(page.locator("#close-note")).to_be_visible()
    expect(page.locator("#return")).to_be_hidden()
    if SHOTS:
        page.screenshot(path=f"{SHOTS}/desktop-done-lab.png")
    page.click("#next-participant")
    expect(page.locator("#consent")).to_be_visible()
    expect(page.locator("#start")).to_be_disabled()
    assert page.evaluate(f"localStorage.getItem('{TOKEN}')") is None
    page.check("#consent-box")
    page.click("#start")
    expect(page.locator("#query-title")).to_contain_text("question 1 of")
    second = state_of(page)["code"]
    assert second != first
    answer_item(page)

    page.goto(f"{server.url}/?new=1")
    expect(page.locator("#consent")).to_be_visible()
    assert page.url == f"{server.url}/"
    assert page.evaluate(f"localStorage.getItem('{TOKEN}')") is None
    page.goto(f"{server.url}/?new")
    expect(page.locator("#consent")).to_be_visible()
    assert page.url == f"{server.url}/"

    tables = tables_of(server, first, second)
    assert set(tables["participants"]["participant"]) == {first, second}
    done = tables["participants"].set_index("participant")["completed_at"].notna()
    assert done.to_dict() == {first: True, second: False}
    assert tables["training"].groupby("participant")["answered_at"].count().to_dict() == {
        first: 2 * SMALL_STUDY.queries_per_block,
        second: 1,
    }


def test_failed_requests_are_retried_and_errors_show_beside_the_button(server, page):
    consent(page, server.url)
    calls = []

    def flaky(route):
        calls.append(route.request.post_data)
        if len(calls) == 1:
            route.abort("connectionreset")
        elif len(calls) == 2:
            route.fulfill(status=503, body="busy")
        else:
            route.continue_()

    page.route("**/api/answer", flaky)
    page.check("input[name=choice][value=left]")
    if page.locator("#feature-set").is_visible():
        page.check("input[name=feature][value=unknown]")
    page.click("#submit-query")
    error = page.locator("#query-error")
    expect(error).to_have_text("Your answer was not saved — retrying…")
    if SHOTS:
        page.screenshot(path=f"{SHOTS}/desktop-retrying.png")
    expect(page.locator("#submit-query")).to_be_disabled()
    expect(page.locator("#query-title")).to_contain_text("question 2 of", timeout=10_000)
    expect(error).to_be_hidden()
    assert len(calls) == 3 and len(set(calls)) == 1
    page.unroute("**/api/answer")

    # A refused answer: the server's message beside the button, which works again.
    def refuse(route):
        route.fulfill(status=422, json={"detail": "choice must be 'left' or 'right'"})

    page.route("**/api/answer", refuse)
    page.check("input[name=choice][value=right]")
    if page.locator("#feature-set").is_visible():
        page.check("input[name=feature][value=unknown]")
    page.click("#submit-query")
    expect(error).to_contain_text("Your answer was not saved: choice must be 'left' or 'right'")
    expect(page.locator("#submit-query")).to_be_enabled()
    assert error.bounding_box()["y"] - page.locator("#submit-query").bounding_box()["y"] < 80
    expect(page.locator("#error")).to_be_hidden()
    page.unroute("**/api/answer")
    page.click("#submit-query")
    expect(page.locator("#query-title")).to_contain_text("question 3 of")

    tables = tables_of(server, state_of(page)["code"])
    assert tables["training"]["answered_at"].notna().sum() == 2


def test_the_done_page_shows_the_completion_code_and_returns_to_the_platform(server, page):
    """The front end's side of the completion contract (the server's state is mocked)."""
    back = f"{server.url}/returned?cc=C0DE42"
    done = {"code": "x", "blocks": ["rich", "comparison"], "phase": "done", "online": True}
    done["completion"] = {"code": "C0DE42", "url": back}
    page.route("**/api/state", lambda route: route.fulfill(json=done))
    page.route("**/returned*", lambda route: route.fulfill(body="back on the platform"))
    page.clock.install()
    page.goto(server.url)
    page.evaluate(f"localStorage.setItem('{TOKEN}', 'mocked')")
    page.reload()
    expect(page.locator("#done")).to_be_visible()
    expect(page.locator("#completion-code")).to_have_text("C0DE42")
    expect(page.locator("#return-link")).to_have_attribute("href", back)
    expect(page.locator("#experimenter")).to_be_hidden()  # online: no "Next participant"
    expect(page.locator("#redirect-note")).to_contain_text("taken back automatically")
    assert page.url == f"{server.url}/"
    page.clock.run_for(5_000)
    page.wait_for_url(back)
    # A lab participant of the same study keeps the page (and the experimenter's button).
    done["online"] = False
    page.goto(server.url)
    expect(page.locator("#completion-code")).to_have_text("C0DE42")
    expect(page.locator("#experimenter")).to_be_visible()
    page.clock.run_for(10_000)
    expect(page.locator("#return")).to_be_hidden()
    assert page.url == f"{server.url}/"


def test_an_online_participant_is_resumed_by_the_platforms_id(server, browser):
    query = "PROLIFIC_PID=e2e-pid_1.a&STUDY_ID=study-1&SESSION_ID=session-1"
    first = browser.new_context(viewport={"width": 1280, "height": 800})
    other = browser.new_context(viewport={"width": 1280, "height": 800})
    try:
        page = first.new_page()
        page.goto(f"{server.url}/?{query}")
        expect(page.locator("#privacy-online")).to_be_visible()
        expect(page.locator("#privacy-lab")).to_be_hidden()
        consent(page, f"{server.url}/?{query}")
        state = state_of(page)
        assert state["online"] is True
        answer_item(page)
        # A reload without the address's ids still knows them (session storage) ...
        page.evaluate(f"localStorage.removeItem('{TOKEN}')")
        page.goto(server.url)
        expect(page.locator("#query-title")).to_contain_text("question 2 of")
        # ... and another browser with the same platform id continues, without consent.
        elsewhere = other.new_page()
        elsewhere.route("**/returned", lambda route: route.fulfill(body="back on the platform"))
        elsewhere.clock.install()  # the redirect's few seconds pass at once
        elsewhere.goto(f"{server.url}/?{query}")
        expect(elsewhere.locator("#query-title")).to_contain_text("question 2 of")
        assert state_of(elsewhere)["code"] == state["code"]
        complete_study(elsewhere)
        expect(elsewhere.locator("#experimenter")).to_be_hidden()
        assert state_of(elsewhere)["completion"] == {"code": CODE, "url": f"{server.url}/returned"}
        expect(elsewhere.locator("#completion-code")).to_have_text(CODE)
        if SHOTS:
            elsewhere.screenshot(path=f"{SHOTS}/desktop-done-online.png")
        elsewhere.clock.run_for(5_000)
        elsewhere.wait_for_url(f"{server.url}/returned")
        people = tables_of(server, state["code"])["participants"]
        assert len(people) == 1
        ids = people.iloc[0][["external_id", "external_study", "external_session"]].tolist()
        assert ids == ["e2e-pid_1.a", "study-1", "session-1"]
    finally:
        first.close()
        other.close()


@pytest.fixture(scope="module")
def synthesis_server(study_artifacts, tmp_path_factory):
    """A study server that asks synthesised queries (a few gradient steps: compiles faster)."""
    _, root, config_file = study_artifacts
    extra = ("--synthesise", "--synthesis-steps", "5")
    db = tmp_path_factory.mktemp("e2e-synthesis") / "study.db"
    running = Server(db, root, config_file, *extra).start(timeout=240)
    yield running
    running.stop()


def test_synthesised_drives_are_drawn_apart_in_the_canvas(synthesis_server, page):
    consent(page, synthesis_server.url)
    seen = []
    for _ in range(2 * SMALL_STUDY.queries_per_block):
        state = state_of(page)
        assert state["phase"] == "training"
        # A synthesised drive may brake to a standstill (the study's min_travel is 0).
        seen.append(measure_query(page, state["query"], trail=False))
        answer_item(page)
    for m in seen:  # synthesised or not, the cars get a car length apart
        assert m["separation_px"] >= 0.9 * m["car_px"], seen
    code = state_of(page)["code"]
    training = tables_of(synthesis_server, code)["training"]
    assert training["synthesised"].notna().any()


def test_another_process_synthesises_the_queries_the_server_stored(
    synthesis_server, study_artifacts
):
    """This process recomputes every query the server process stored, exactly (~10 s: it
    compiles the server's synthesis)."""
    with httpx.Client(base_url=synthesis_server.url, timeout=60) as client:
        http_participant(client, participant_for(study_artifacts[0], 1))
    engine, sessions = open_database(str(synthesis_server.db))
    with sessions() as session:
        config = StudyConfig.from_json(session.get(Setting, "study_config").value)
        rows = session.scalars(
            select(TrainingQuery).order_by(TrainingQuery.participant_id, TrainingQuery.position)
        ).all()
    assert config.synthesis is not None and any(r.synthesised for r in rows)
    study = Study(study_artifacts[0], sessions, config, cached_learners=0)
    for participant, block in {(r.participant_id, r.block) for r in rows}:
        shown = [r for r in rows if (r.participant_id, r.block) == (participant, block)]
        for k, row in enumerate(shown):
            query = study.learners.next_query(block, shown[:k], row.participant_id)
            if row.synthesised is None:
                assert query == row.query_index
            else:
                stored = json.loads(row.synthesised)
                assert query.to_json() | {"seconds": 0} == stored | {"seconds": 0}
    engine.dispose()


@pytest.fixture(scope="module")
def pendulum_server(pendulum_artifact, tmp_path_factory):
    """A study server on the Pendulum-v1 domain artifact (the browser shows its frames)."""
    directory = pendulum_artifact[1]
    folder = tmp_path_factory.mktemp("e2e-pendulum")
    running = Server(folder / "study.db", folder, directory, "--validation-items", "2")
    yield running.start()
    running.stop()


# Each side's frames canvas: shown, the road's canvas hidden, the frame drawn, and how many
# of its pixels are not white (the pendulum, its trail, the torque arrow).
FRAMES = """() => ['left', 'right'].map((side) => {
  const frames = document.getElementById('frames-' + side);
  const road = document.getElementById('canvas-' + side);
  const d = frames.getContext('2d').getImageData(0, 0, frames.width, frames.height).data;
  let ink = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i] < 200 || d[i + 1] < 200) ink++;
  return { shown: !frames.hidden && frames.getBoundingClientRect().width > 0,
           road: road.getBoundingClientRect().width, ink,
           frame: frames.dataset.frame === '' ? -1 : Number(frames.dataset.frame),
           label: frames.getAttribute('aria-label') || '' };
})"""


def test_a_participant_answers_a_pendulum_query_shown_as_animated_frames(pendulum_server, page):
    problems = []  # script errors and console errors (a Content-Security-Policy violation)
    page.on("pageerror", lambda error: problems.append(str(error)))
    page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
    page.goto(pendulum_server.url)
    expect(page.locator("#feature-list")).to_contain_text("Upright")
    expect(page.locator("#feature-list")).to_contain_text("keeping the pendulum pointing up")
    expect(page.locator("h1")).to_have_text("Teaching a computer what you want")
    expect(page.locator("#intro-domain")).to_be_visible()
    expect(page.locator("#intro-driving")).to_be_hidden()
    sprites = []  # the frames' image requests: one per trajectory, then the browser's cache
    page.on("request", lambda r: sprites.append(r.url) if "/media/frames/" in r.url else None)
    page.check("#consent-box")
    page.click("#start")
    expect(page.locator("#query")).to_be_visible()
    first = page.evaluate(FRAMES)
    seen = {side["frame"] for side in first}
    for _ in range(12):  # the animation moves on (10 frames a second)
        page.wait_for_timeout(150)
        seen |= {side["frame"] for side in page.evaluate(FRAMES)}
    shown = page.evaluate(FRAMES)
    for side in shown:
        assert side["shown"] and side["road"] == 0 and side["frame"] >= 0
        assert side["ink"] > 100  # the pendulum and its trail are drawn
        assert side["label"].endswith("one.") and "trajectory" in side["label"]
    assert len(seen - {-1}) > 3
    state = state_of(page)
    assert len(sprites) == 2 and {s.split("/media")[1] for s in sprites} == {
        state["query"]["frames"][side]["url"].split("/media")[1] for side in ("left", "right")
    }
    assert len(json.dumps(state["query"])) < 2000  # no frames in the state
    expect(page.locator("#choice-set legend")).to_have_text("Which trajectory do you prefer?")
    state = state_of(page)
    feature = "spin" if state["block"] == "rich" else None
    page.check("input[name=choice][value=left]")
    if feature:
        page.check(f"input[name=feature][value={feature}]")
    before = page.locator("#query-title").inner_text()
    page.click("#submit-query")
    expect(page.locator("#query-title")).not_to_have_text(before)
    assert state_of(page)["position"] == 1
    assert problems == []


def test_the_consent_page_is_the_protocol_and_withdrawing_works_from_any_page(server, page):
    """The protocol's texts on the consent page (the demonstration one, flagged as such), and
    a participant who withdraws midway: confirmed, then their answers are gone."""
    page.goto(server.url)
    expect(page.locator("#consent")).to_be_visible()
    expect(page.locator("#demonstration")).to_be_visible()
    expect(page.locator("#protocol-terms")).to_contain_text("Your right to withdraw")
    expect(page.locator("#protocol-terms")).to_contain_text("About 25 minutes.")
    expect(page.locator("#investigators")).to_contain_text("Principal investigator")
    expect(page.locator("#contact-email")).to_have_attribute(
        "href", "mailto:investigator@example.org"
    )
    expect(page.locator("#consent-statement")).to_contain_text("I am 18 or older")
    expect(page.locator("#withdraw")).to_be_hidden()  # nothing to withdraw before consent
    page.check("#consent-box")
    page.click("#start")
    expect(page.locator("#query")).to_be_visible()
    code = state_of(page)["code"]
    answer_item(page)
    expect(page.locator("#withdraw")).to_be_visible()
    page.click("#withdraw")
    expect(page.locator("#confirm-withdraw")).to_be_visible()
    expect(page.locator("#withdraw-effect")).to_contain_text("will be deleted")
    page.click("#withdraw-no")  # going back shows the same question again
    expect(page.locator("#query")).to_be_visible()
    assert tables_of(server, code)["training"]["answered_at"].notna().sum() == 1
    page.click("#withdraw")
    page.click("#withdraw-yes")
    expect(page.locator("#withdrawn")).to_be_visible()
    expect(page.locator("#withdrawn-note")).to_contain_text("deleted")
    expect(page.locator("#withdraw")).to_be_hidden()
    assert all(len(t) == 0 for t in tables_of(server, code).values())
    page.reload()  # the browser forgot the participant: a new person would consent afresh
    expect(page.locator("#consent")).to_be_visible()

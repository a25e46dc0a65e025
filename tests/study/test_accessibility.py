"""Accessibility of the participant's pages, in a real headless Chromium (Debian's package).

* axe-core (the copy that the PyPI package axe-playwright-python bundles) finds no serious or
  critical violation on any page a participant sees, at desktop width and at 390 px;
* the whole study can be done with the keyboard alone, with a visible focus everywhere;
* under ``prefers-reduced-motion: reduce`` a drive does not play by itself (it does otherwise);
* each drawing has a name that says in words what it shows, derived from the drives;
* on a phone, each answer of a 1-7 table has its own number beside it.

One study server and one browser serve the whole module (test_e2e's fixtures); each test
has its own browser context and its own participants.
"""

import itertools
import math
import re

import httpx
import pytest
from axe_playwright_python.base import AXE_SCRIPT
from playwright.sync_api import expect
from tests.study import test_e2e
from tests.study.conftest import SMALL_STUDY
from tests.study.test_e2e import BLUE_PIXELS, answer_item, consent, state_of, tables_of

pytestmark = pytest.mark.slow
server = test_e2e.server  # the module's one study server and one browser (test_e2e's fixtures)
browser = test_e2e.browser
DESKTOP = {"viewport": {"width": 1280, "height": 800}}
PHONE = {"viewport": {"width": 390, "height": 844}, "device_scale_factor": 3, "is_mobile": True}
# Every rule of axe's WCAG 2.0-2.2 A and AA, best-practice, AAA and experimental tags (the
# AAA contrast of 7:1 and the experimental td-has-header included).
AXE_OPTIONS = {
    "runOnly": {
        "type": "tag",
        "values": [
            "wcag2a",
            "wcag2aa",
            "wcag21a",
            "wcag21aa",
            "wcag22aa",
            "wcag2aaa",
            "best-practice",
            "experimental",
        ],
    },
    "resultTypes": ["violations"],
}
# axe is injected by page.evaluate of its source: the page's Content-Security-Policy
# (script-src 'self') blocks an inline <script> such as page.add_script_tag(content=...),
# but not Playwright's evaluation, so no bypass_csp is needed and the policy stays in force.
AXE_RUN = """async (options) => {
  const results = await axe.run(document, options);
  return {
    violations: results.violations.map((v) => ({
      id: v.id, impact: v.impact, targets: v.nodes.map((n) => n.target.join(' ')),
    })),
    passes: results.passes.map((v) => v.id),
  };
}"""
# The element that has the focus: what it is, whether it matches `selector`, and its outline.
FOCUS = """(selector) => {
  const el = document.activeElement;
  const style = getComputedStyle(el);
  const box = el.getBoundingClientRect();
  return {
    matches: el.matches(selector),
    what: `${el.tagName.toLowerCase()}#${el.id}[${el.name || ''}=${el.value || ''}]`,
    outline: [style.outlineStyle, parseFloat(style.outlineWidth)],
    shown: box.width > 0 && box.height > 0 && box.bottom > 0 && box.top < innerHeight,
  };
}"""
# Each radio of the 1-7 tables shown, and the shown one-digit text nearest to it (an element
# of at least 4 x 4 px: not a visually hidden one), with their distance in CSS pixels.
NUMBERS = """() => {
  const visible = (el) => {
    const r = el.getBoundingClientRect();
    return r.width >= 4 && r.height >= 4 && el.checkVisibility({ visibilityProperty: true });
  };
  const centre = (el) => {
    const r = el.getBoundingClientRect();
    return [r.left + r.width / 2, r.top + r.height / 2];
  };
  const numbers = [...document.querySelectorAll('.likert *')].filter(
    (el) => el.children.length === 0 && /^\\d$/.test(el.textContent.trim()) && visible(el));
  const radios = [...document.querySelectorAll('.likert input[type=radio]')].filter(visible);
  return radios.map((radio) => {
    const [x, y] = centre(radio);
    const [near, distance] = numbers
      .map((el) => [el, Math.hypot(centre(el)[0] - x, centre(el)[1] - y)])
      .reduce((a, b) => (b[1] < a[1] ? b : a), [null, Infinity]);
    return { radio: `${radio.name}=${radio.value}`, value: radio.value,
             number: near && near.textContent.trim(), distance, dx: near && centre(near)[0] - x };
  });
}"""
# Answers every statement of the post questionnaire shown: 4.
ANSWER_POST = """() => {
  const fours = document.querySelectorAll('#post-items input[type=radio][value="4"]');
  for (const radio of fours) radio.click();
}"""
MOTION = """() => ({
  t: Number(document.getElementById('time').value),
  max: Number(document.getElementById('time').max),
  button: document.getElementById('play').textContent,
  reduced: matchMedia('(prefers-reduced-motion: reduce)').matches,
})"""


def audit(page, *checked: str) -> list[str]:
    """axe's serious and critical violations on the page shown (``rule (impact): targets``).

    ``checked``: rules that must have found something to check, and passed, besides the
    contrast (which every page has): axe did look at what the page shows.
    """
    if not page.evaluate("typeof window.axe !== 'undefined'"):
        page.evaluate(AXE_SCRIPT)
    results = page.evaluate(AXE_RUN, AXE_OPTIONS)
    missing = {"color-contrast", "color-contrast-enhanced", *checked} - set(results["passes"])
    assert not missing, results
    return [
        f"{v['id']} ({v['impact']}): {', '.join(v['targets'])}"
        for v in results["violations"]
        if v["impact"] in ("serious", "critical")
    ]


def new_page(browser, options):
    """A page in a new browser context with ``options``; errors of its scripts are collected
    in ``page.problems`` (a Content-Security-Policy violation is a console error)."""
    context = browser.new_context(**options)
    page = context.new_page()
    page.problems = []
    page.on("pageerror", lambda error: page.problems.append(str(error)))
    page.on("console", lambda m: page.problems.append(m.text) if m.type == "error" else None)
    return page


def answer_until(page, section: str) -> None:
    """Answers items (clicking) until the element ``section`` is shown."""
    for _ in range(4 * SMALL_STUDY.queries_per_block + SMALL_STUDY.validation_items + 2):
        if page.locator(section).is_visible():
            return
        answer_item(page)
    raise AssertionError(f"{section} was never shown")


def walk(browser, url: str, options: dict) -> dict:
    """A participant, clicking, through every page; on each, axe's serious and critical
    violations and (on the pages with 1-7 tables) where each answer's number is."""
    page = new_page(browser, options)
    seen = {}
    try:
        page.goto(url)
        expect(page.locator("#consent")).to_be_visible()
        seen["consent"] = {"axe": audit(page, "label", "link-name")}
        page.check("#consent-box")
        page.click("#start")
        expect(page.locator("#query")).to_be_visible()
        answer_until(page, "#feature-set")  # a query of the block that asks the feature
        # the drawings (images: role-img-alt) and the radios (label) were checked
        seen["training query with the feature question"] = {
            "axe": audit(page, "role-img-alt", "label")
        }
        page.click("#withdraw")
        expect(page.locator("#confirm-withdraw")).to_be_visible()
        seen["withdraw confirmation"] = {"axe": audit(page)}
        page.click("#withdraw-no")
        answer_until(page, "#ratings")
        seen["validation item with ratings"] = {
            "axe": audit(page, "role-img-alt", "label", "td-has-header"),
            "numbers": page.evaluate(NUMBERS),
            "statements": 2 * len(httpx.get(f"{url}/api/meta").json()["validation_items"]),
        }
        answer_until(page, "#post")
        seen["post questionnaire"] = {
            "axe": audit(page, "label", "td-has-header", "label-title-only"),
            "numbers": page.evaluate(NUMBERS),
            "statements": len(state_of(page)["items"]),
        }
        page.evaluate(ANSWER_POST)
        page.click("#submit-post")
        expect(page.locator("#done")).to_be_visible()
        seen["done"] = {"axe": audit(page)}
        seen["problems"] = page.problems
    finally:
        page.context.close()
    return seen


@pytest.fixture(scope="module")
def desktop(server, browser):
    return walk(browser, server.url, DESKTOP)


@pytest.fixture(scope="module")
def phone(server, browser):
    return walk(browser, server.url, PHONE)


PAGES = [
    "consent",
    "training query with the feature question",
    "withdraw confirmation",
    "validation item with ratings",
    "post questionnaire",
    "done",
]


@pytest.mark.parametrize("width", ["desktop", "phone"])
def test_axe_finds_no_serious_or_critical_violation_on_any_page(width, request):
    seen = request.getfixturevalue(width)
    assert [name for name in seen if name != "problems"] == PAGES
    assert {name: seen[name]["axe"] for name in PAGES if seen[name]["axe"]} == {}
    assert seen["problems"] == []  # axe ran under the page's Content-Security-Policy


def test_on_a_phone_each_answer_of_a_1_to_7_table_has_its_number_beside_it(phone, desktop):
    for name in ("validation item with ratings", "post questionnaire"):
        radios = phone[name]["numbers"]
        # the validation's two tables of statements, or the post questionnaire's: 7 answers each
        assert len(radios) == 7 * phone[name]["statements"] > 0, radios
        far = [r for r in radios if r["number"] != r["value"] or r["distance"] > 30]
        assert far == [], far
    # On a wide screen the numbers are the columns' headers: each straight above its answers.
    radios = desktop["post questionnaire"]["numbers"]
    assert len(radios) == 7 * desktop["post questionnaire"]["statements"]
    assert [r for r in radios if r["number"] != r["value"] or abs(r["dx"]) > 1] == []


# ---------------------------------------------------------------- the keyboard alone
class Keyboard:
    """A participant who uses only the keyboard; every element that Tab focuses is kept."""

    def __init__(self, page):
        self.page = page
        self.focused = []

    def press(self, key: str, times: int = 1) -> None:
        for _ in range(times):
            self.page.keyboard.press(key)

    def tab_to(self, selector: str, *, back: bool = False, limit: int = 40) -> None:
        """Presses Tab (or Shift+Tab) until an element matching ``selector`` has the focus."""
        passed = []
        for _ in range(limit):
            self.page.keyboard.press("Shift+Tab" if back else "Tab")
            focus = self.page.evaluate(FOCUS, selector)
            self.focused.append(focus)
            passed.append(focus["what"])
            if focus["matches"]:
                return
        raise AssertionError(f"Tab never reached {selector}; it went through {passed}")

    def checked(self, name: str) -> str | None:
        return self.page.evaluate(
            "(name) => document.querySelector(`input[name='${name}']:checked`)?.value ?? null", name
        )

    def pick(self, name: str, k: int) -> str:
        """Tabs into the radio group ``name`` and picks its ``k``-th option (Space, arrows)."""
        self.tab_to(f"input[name='{name}']")
        self.press("Space")
        self.press("ArrowRight", k)
        return self.checked(name)

    def submit(self, button: str) -> None:
        """Tabs to ``button`` and presses Enter; waits for the next item."""
        before = self.page.locator("#query-title").inner_text()
        self.tab_to(button)
        self.press("Enter")
        self.page.wait_for_function(
            "(before) => document.getElementById('query').hidden"
            " || document.getElementById('query-title').textContent !== before",
            arg=before,
        )


def consent_by_keyboard(page, keys, url: str) -> None:
    """Opens the study and consents with Tab, Space and Enter, up to the first query."""
    page.goto(url)
    expect(page.locator("#consent")).to_be_visible()
    keys.tab_to("#consent-box")
    keys.press("Space")
    expect(page.locator("#start")).to_be_enabled()
    keys.tab_to("#start")
    keys.press("Enter")
    expect(page.locator("#query")).to_be_visible()


def test_a_participant_does_the_whole_study_with_the_keyboard_alone(server, browser):
    page = new_page(browser, DESKTOP)
    keys = Keyboard(page)
    try:
        consent_by_keyboard(page, keys, server.url)
        code = state_of(page)["code"]
        rated = len(httpx.get(f"{server.url}/api/meta").json()["validation_items"])

        # The withdraw button (in the header, before the question) and back.
        keys.tab_to("#withdraw", back=True)
        keys.press("Enter")
        expect(page.locator("#confirm-withdraw")).to_be_visible()
        keys.tab_to("#withdraw-no")
        keys.press("Enter")
        expect(page.locator("#query")).to_be_visible()
        # The animation's controls: Enter pauses, Space plays again, arrows move the slider.
        keys.tab_to("#play")
        keys.press("Enter")
        expect(page.locator("#play")).to_have_text("Play")
        keys.press("Space")
        expect(page.locator("#play")).to_have_text("Pause")
        keys.press("Space")  # paused again, so that only the keys move the slider
        expect(page.locator("#play")).to_have_text("Play")
        keys.tab_to("#time")
        keys.press("Home")
        keys.press("ArrowRight", 4)
        assert page.evaluate(MOTION)["t"] == pytest.approx(0.2)
        label = page.locator("#time-label").inner_text()  # the slider says the time, in words
        spoken = page.get_attribute("#time", "aria-valuetext")
        assert spoken.startswith(f"{label} of ") and spoken.endswith(" s"), spoken
        expect(page.locator("#play")).to_have_text("Play")  # scrubbing stops the animation

        answers = []
        for k in range(2 * SMALL_STUDY.queries_per_block):
            side = keys.pick("choice", k % 2)
            feature = None
            if page.locator("#feature-set").is_visible():
                feature = keys.pick("feature", k)
            answers.append((side, feature))
            keys.submit("#submit-query")
        assert [side for side, _ in answers] == ["left", "right"] * SMALL_STUDY.queries_per_block
        assert any(feature for _, feature in answers) and len({f for _, f in answers}) > 2

        for k in range(SMALL_STUDY.validation_items):
            expect(page.locator("#ratings")).to_be_visible()
            assert keys.pick("choice", 1) == "right"
            for q in range(rated):  # one Tab stop a statement, in order
                assert keys.pick(f"left-{q}", q % 4 + 3) == str(q % 4 + 4)
            for q in range(rated):
                assert keys.pick(f"right-{q}", k) == str(k + 1)
            keys.submit("#submit-query")

        expect(page.locator("#post")).to_be_visible()
        statements = len(state_of(page)["items"])
        for q in range(statements):
            assert keys.pick(f"post-{q}", 6 - q % 7) == str(7 - q % 7)
        keys.tab_to("#comment")
        page.keyboard.type("Done by keyboard.")
        keys.tab_to("#submit-post")
        keys.press("Enter")
        expect(page.locator("#done")).to_be_visible()
        keys.tab_to("#next-participant")  # the experimenter's button, for the next person
        keys.press("Enter")
        expect(page.locator("#consent")).to_be_visible()
        assert page.problems == []
    finally:
        page.context.close()

    # Every element Tab reached was shown, and had a visible focus: a solid outline >= 2 px.
    assert [f for f in keys.focused if not f["shown"]] == []
    unmarked = [f for f in keys.focused if f["outline"][0] == "none" or f["outline"][1] < 2]
    assert unmarked == []  # (the body too: no Tab went past the page's last control)
    assert len(keys.focused) > 50  # at least a Tab for each answer and button
    tables = tables_of(server, code)
    assert tables["participants"]["completed_at"].notna().all()
    training = tables["training"].sort_values("shown_at")
    assert training["side"].tolist() == [side for side, _ in answers]
    assert [None if f != f else f for f in training["feature"]] == [f for _, f in answers]
    validation = tables["validation"].sort_values("position")
    assert len(validation) == SMALL_STUDY.validation_items
    for row in validation.itertuples():
        right = row.right_block
        assert row.chosen == right
        left = [getattr(row, f"{row.left_block}_q{q + 1}") for q in range(rated)]
        assert left == [q % 4 + 4 for q in range(rated)]
        assert [getattr(row, f"{right}_q{q + 1}") for q in range(rated)] == [
            row.position + 1
        ] * rated
    post = tables["post"].iloc[0]
    assert [post[f"q{q + 1}"] for q in range(statements)] == [7 - q % 7 for q in range(statements)]
    assert post["comment"] == "Done by keyboard."


def test_a_participant_withdraws_with_the_keyboard_and_the_withdrawn_page_passes_axe(
    server, browser
):
    page = new_page(browser, DESKTOP)
    keys = Keyboard(page)
    try:
        consent_by_keyboard(page, keys, server.url)
        code = state_of(page)["code"]
        keys.tab_to("#withdraw", back=True)
        keys.press("Enter")
        expect(page.locator("#confirm-withdraw")).to_be_visible()
        keys.tab_to("#withdraw-yes")
        keys.press("Enter")
        expect(page.locator("#withdrawn")).to_be_visible()
        assert audit(page) == []
        assert page.problems == []
    finally:
        page.context.close()
    unmarked = [f for f in keys.focused if f["outline"][0] == "none" or f["outline"][1] < 2]
    assert unmarked == []
    assert all(len(t) == 0 for t in tables_of(server, code).values())


# ---------------------------------------------------------------- motion
@pytest.mark.parametrize("reduced", [False, True], ids=["default", "reduced-motion"])
def test_a_drive_plays_by_itself_unless_reduced_motion_is_asked_for(server, browser, reduced):
    options = DESKTOP | ({"reduced_motion": "reduce"} if reduced else {})
    page = new_page(browser, options)
    try:
        consent(page, server.url)
        for _ in range(2):  # the first item, and the next one
            page.wait_for_timeout(300)
            first = page.evaluate(MOTION)
            page.wait_for_timeout(500)
            later = page.evaluate(MOTION)
            assert first["reduced"] is reduced and first["max"] >= 3
            if reduced:  # still, at its end: the whole drive and its trail are drawn
                assert first["t"] == later["t"] == later["max"], (first, later)
                assert later["button"] == "Play"
            else:
                assert 0 < first["t"] < later["t"] < later["max"], (first, later)
                assert later["button"] == "Pause"
            for side in ("left", "right"):
                assert page.evaluate(BLUE_PIXELS, f"canvas-{side}") > 50
            answer_item(page)
        if reduced:  # Play starts it
            page.click("#play")
            page.wait_for_timeout(500)
            playing = page.evaluate(MOTION)
            assert 0 < playing["t"] < playing["max"] and playing["button"] == "Pause", playing
        assert page.problems == []
    finally:
        page.context.close()


# ---------------------------------------------------------------- text alternatives
NUMBER = r"(\d+\.\d)"


def test_each_drawing_is_an_image_named_by_what_it_shows(server, browser):
    world = httpx.get(f"{server.url}/api/meta").json()["world"]
    page = new_page(browser, DESKTOP)
    try:
        consent(page, server.url)
        labels = []
        for _ in range(2 * SMALL_STUDY.queries_per_block + 1):  # the training, a validation item
            scene = (state := state_of(page)).get("query") or state["item"]
            for side, other in (("left", "right"), ("right", "left")):
                name = re.compile(rf"^{side.title()} drive, ")
                expect(page.get_by_role("img", name=name)).to_be_visible()  # Chromium's name
                label = page.locator(f"#canvas-{side}").get_attribute("aria-label")
                labels.append(label)
                path, there = scene[side], scene[other][-1]
                seconds = world["dt"] * (len(path) - 1)
                assert label.startswith(f"{side.title()} drive, {seconds:.1f} s: your blue car")
                assert " The grey car ends " in label
                travel = sum(math.dist(a[:2], b[:2]) for a, b in itertools.pairwise(path))
                said = float(re.search(rf"travels {NUMBER} car lengths", label)[1])
                assert said == pytest.approx(travel / world["car_length"], abs=0.051), label
                # Where it ends against the other drive: ahead or behind, by how much.
                along = (path[-1][1] - there[1]) / world["car_length"]
                where = re.search(rf"; it ends {NUMBER} car lengths (ahead of|behind)", label)
                if abs(along) >= 0.06:
                    assert where, label
                    assert float(where[1]) == pytest.approx(abs(along), abs=0.051), label
                    assert where[2] == ("ahead of" if along > 0 else "behind"), label
                assert label.endswith(f" in the {other} drive.", 0, label.index(" The grey"))
            answer_item(page)
        assert all(len(label) < 300 for label in labels), labels  # short: two sentences
        # Each says what is particular to its drive (the pair's two drives differ).
        assert all(a != b for a, b in zip(labels[::2], labels[1::2], strict=True))
        assert page.problems == []
    finally:
        page.context.close()

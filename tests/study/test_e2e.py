"""End to end in a real headless Chromium (Debian's package), driven by Playwright."""

import os
import shutil
from pathlib import Path

import pytest
from playwright.sync_api import expect, sync_playwright
from tests.study.conftest import SMALL_STUDY

from richpref.study.db import open_database
from richpref.study.service import export_tables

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
BLUE_PIXELS = """(id) => {
  const c = document.getElementById(id);
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i] < 60 && d[i + 1] > 100 && d[i + 2] > 160) n++;
  return n;
}"""


@pytest.fixture
def page(server):
    if not Path(CHROMIUM).exists():
        message = "Debian's chromium is not installed: apt-get install chromium (.ci/run does)"
        if os.environ.get("RICHPREF_REQUIRE_BROWSER"):
            pytest.fail(message)
        pytest.skip(message)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        page = browser.new_page(viewport={"width": 1100, "height": 1300})
        yield page
        browser.close()


def test_a_participant_completes_a_short_study_in_chromium(server, page):
    page.goto(server.url)
    expect(page.locator("#consent")).to_be_visible()
    expect(page.locator("#feature-list")).to_contain_text("Right lane")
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
    for q in range(5):
        page.check(f"input[name=post-{q}][value='{q + 3}']")
    page.fill("#comment", "Clear enough.")
    page.click("#submit-post")
    expect(page.locator("#done")).to_be_visible()
    page.reload()
    expect(page.locator("#done")).to_be_visible()

    engine, sessions = open_database(str(server.db))
    tables = export_tables(sessions)
    engine.dispose()
    assert len(tables["participants"]) == 1
    assert tables["participants"]["completed_at"].notna().all()
    training = tables["training"].sort_values("shown_at")
    assert training["side"].tolist() == [side for side, _ in clicks]
    assert [None if f != f else f for f in training["feature"]] == [f for _, f in clicks]
    validation = tables["validation"]
    assert len(validation) == SMALL_STUDY.validation_items
    for row in validation.itertuples():
        left = "rich" if row.rich_on_left else "comparison"
        right = "comparison" if left == "rich" else "rich"
        assert row.chosen == left
        assert [getattr(row, f"{left}_q{q}") for q in range(1, 5)] == [4, 5, 6, 7]
        assert [getattr(row, f"{right}_q{q}") for q in range(1, 5)] == [2, 2, 2, 2]
    post = tables["post"].iloc[0]
    assert [post[f"q{q}"] for q in range(1, 6)] == [3, 4, 5, 6, 7]
    assert post["comment"] == "Clear enough."


def test_an_unknown_stored_token_starts_afresh(server, page):
    page.goto(server.url)
    page.evaluate("localStorage.setItem('richpref-study-token', 'stale')")
    page.reload()
    expect(page.locator("#consent")).to_be_visible()
    assert page.evaluate("localStorage.getItem('richpref-study-token')") is None

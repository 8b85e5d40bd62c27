"""The HTML report as a reader sees it: rendered by headless Chromium (Debian's ``chromium``).

Checks at 1400 and 800 CSS pixels wide: no console error, every image decoded, no horizontal
overflow of the page; a full-page screenshot of each is saved in the test's temp dir.
Without Chromium the tests skip, unless TRUCKRIDE_REQUIRE_BROWSER=1 (as ``.ci/run`` sets), where
they fail: CI must not skip them.
"""
import os
import shutil
from pathlib import Path

import pytest

from browser import Chromium, find_chromium
from test_report import IMG, make_results
from truckride.report import write_report

ROOT = Path(__file__).resolve().parents[1]
WIDTHS = (1400, 800)
CHROMIUM = find_chromium()

if CHROMIUM is None:
    if os.environ.get("TRUCKRIDE_REQUIRE_BROWSER") == "1":
        raise RuntimeError("TRUCKRIDE_REQUIRE_BROWSER=1 but no Chromium at /usr/bin/chromium "
                           "(apt-get install -y chromium)")
    pytest.skip("Chromium is not installed (apt-get install -y chromium; .ci/run installs it)",
                allow_module_level=True)

#: What the page reports about itself: images not decoded, page and widest element widths.
PAGE_STATE = """(() => {
  const de = document.documentElement;
  const wide = Array.from(document.body.querySelectorAll('*'))
    .filter(e => e.getBoundingClientRect().right > de.clientWidth + 0.5 && e.closest('div.table, pre') === null)
    .map(e => e.tagName.toLowerCase() + (e.className ? '.' + e.className : ''));
  return {images: document.images.length,
          broken: Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.alt),
          scrollWidth: de.scrollWidth, clientWidth: de.clientWidth, wide: wide.slice(0, 5)};
})()"""


@pytest.fixture(scope="module")
def browser():
    with Chromium(CHROMIUM) as b:
        yield b


def _check(browser, html: Path, shots: Path) -> list[dict]:
    states = []
    for width in WIDTHS:
        browser.errors.clear()
        browser.load(html, width)
        state = browser.evaluate(PAGE_STATE)
        shot = browser.screenshot(shots / f"{html.parent.name}_{width}px.png")
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
        assert browser.errors == [], (width, browser.errors)
        assert state["images"] == html.read_text().count(IMG) and state["broken"] == [], (width, state)
        assert state["scrollWidth"] <= state["clientWidth"], (width, state)
        assert state["wide"] == [], (width, state)
        states.append(state)
    return states


def test_synthetic_report_renders_cleanly(browser, tmp_path):
    (tmp_path / "synthetic").mkdir()
    d = make_results(tmp_path / "synthetic")
    html, _ = write_report(d)
    states = _check(browser, html, tmp_path)
    assert states[0]["images"] >= 6


@pytest.mark.parametrize("name", ["default_study"])
def test_committed_study_report_renders_cleanly(browser, tmp_path, name):
    # The committed results, reported by the current code (write_report reads only files).
    src = ROOT / "results" / name
    if not (src / "study.json").is_file():
        pytest.skip(f"results/{name} is not committed")
    d = tmp_path / name
    shutil.copytree(src, d, ignore=shutil.ignore_patterns("chunks", "report.*", "figures"))
    html, _ = write_report(d)
    states = _check(browser, html, tmp_path)
    assert states[0]["images"] >= 6


def test_checks_catch_a_broken_page(browser, tmp_path):
    # The same checks fail on a page with a missing image, a too-wide block and a script error.
    page = tmp_path / "broken" / "report.html"
    page.parent.mkdir()
    page.write_text("<!DOCTYPE html><html><body><img src='data:image/png;base64,AAAA' alt='x'>"
                    "<div style='width:1000px'>wide</div><script>console.error('boom')</script></body></html>")
    browser.errors.clear()
    browser.load(page, 800)
    state = browser.evaluate(PAGE_STATE)
    assert state["broken"] == ["x"]
    assert state["scrollWidth"] > state["clientWidth"] and state["wide"]
    assert any("boom" in e for e in browser.errors)

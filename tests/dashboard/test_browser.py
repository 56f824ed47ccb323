"""The report and the dashboard in a real browser: Debian's chromium driven by Playwright.

Every wait is for a state of the page (an element, a text, a figure drawn), with the shared
backstop of tests/waiting.py instead of Playwright's 30 s: a loaded machine makes them slower,
never failed.

Screenshots are written to ``$EVOPLAT_SCREENSHOTS`` when it is set (to look at them), else to
the test's temporary folder.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from chromium import WAIT_MS, launched_chromium
from conftest import write_job
from served import JOB, serve, stop
from waiting import BACKSTOP, log_tail

pytestmark = pytest.mark.slow


# Every plotly figure on the page, with how many traces and points it drew (_fullData: the
# traces as plotly.js decoded them; numpy arrays arrive base64-encoded in `data`).
FIGURES_HAVE_DATA = """() => {
  const plots = [...document.querySelectorAll('.js-plotly-plot')];
  return plots.map(p => ({
    id: p.id,
    traces: p._fullData.length,
    points: p._fullData.reduce((n, t) => n + ((t.z || t.x || []).length || 0), 0),
  }));
}"""


def shots(tmp_path: Path) -> Path:
    folder = Path(os.environ.get("EVOPLAT_SCREENSHOTS") or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with launched_chromium() as launched:
        yield launched


def watched(browser: Any) -> tuple[Any, list[str]]:
    """A new page, waiting up to the backstop for what it is asked to wait for, and the list its
    console errors and uncaught exceptions go to."""
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.set_default_timeout(WAIT_MS)
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    return page, errors


def test_the_report_renders_with_data_in_every_figure(
    browser: Any, tmp_path: Path, evoplat_bin: str, sqlite_url: str
) -> None:
    job = write_job(tmp_path, JOB)
    run = [evoplat_bin, "run", str(job), "--inline", "-q", "--db", sqlite_url]
    assert subprocess.run(run, capture_output=True, timeout=BACKSTOP).returncode == 0
    out = tmp_path / "report.html"
    made = subprocess.run(
        [evoplat_bin, "report", "dash", "--out", str(out), "--db", sqlite_url],
        capture_output=True,
        text=True,
        timeout=BACKSTOP,
    )
    assert made.returncode == 0, made.stderr
    page, errors = watched(browser)
    page.goto(out.as_uri())
    expected = out.read_text().count('data-figure="')
    # Ready when plotly has set up every figure (it marks a figure js-plotly-plot after reading
    # its traces into _fullData); what they hold is checked after, so a figure drawn empty
    # fails at once.
    page.wait_for_function(f"document.querySelectorAll('.js-plotly-plot').length === {expected}")
    figures = page.evaluate(FIGURES_HAVE_DATA)
    assert len(figures) == expected >= 8
    empty = [f["id"] for f in figures if f["traces"] == 0 or f["points"] == 0]
    assert not empty, empty
    page.screenshot(path=str(shots(tmp_path) / "report.png"), full_page=True)
    assert errors == []


def test_the_dashboard_is_live(
    browser: Any, tmp_path: Path, evoplat_bin: str, sqlite_url: str
) -> None:
    """Lists the experiment, opens a run that has no generation yet, shows generations as a
    driver writes them, and moves the generation slider."""
    job = write_job(tmp_path, JOB.replace("generations = 6", "generations = 40"))
    submitted = subprocess.run(
        [evoplat_bin, "submit", str(job), "--db", sqlite_url],
        capture_output=True,
        timeout=BACKSTOP,
    )
    assert submitted.returncode == 0
    served = serve(evoplat_bin, "--db", sqlite_url)
    worker = None
    try:
        page, errors = watched(browser)
        page.goto(served.base + "/")
        page.wait_for_selector("tr[data-experiment='dash'] a")
        assert "0 / 164 generations" in page.inner_text("#experiments")
        page.screenshot(path=str(shots(tmp_path) / "dashboard-list-before.png"))
        page.click("tr[data-experiment='dash'] a")
        page.wait_for_selector("#runs a")
        page.click("#runs tr:nth-child(2) a")
        # The click starts a navigation: until the run page is there, the experiment page
        # (which has no #facts) may be the one asked; a predicate that threw would end the wait.
        page.wait_for_function("document.getElementById('facts')?.textContent.includes('queued')")
        assert page.input_value("#slider") == "0"
        # Now a driver writes: the open page follows without a reload. The driver is waited
        # for first, so that one that fails fails the test at once.
        log = tmp_path / "work.log"
        with log.open("w") as stderr:
            worker = subprocess.Popen(
                [evoplat_bin, "work", "--inline", "-q", "--db", sqlite_url],
                stdout=subprocess.DEVNULL,
                stderr=stderr,
            )
        assert worker.wait(timeout=BACKSTOP) == 0, log_tail(log)
        page.wait_for_function("Number(document.getElementById('slider').max) >= 40")
        page.wait_for_function("document.getElementById('shown').textContent === '40'")
        page.screenshot(path=str(shots(tmp_path) / "dashboard-run.png"), full_page=True)
        page.eval_on_selector(
            "#slider", "el => { el.value = 7; el.dispatchEvent(new Event('input')); }"
        )
        page.wait_for_function("document.getElementById('shown').textContent === '7'")
        members = page.evaluate("document.getElementById('members')._fullData.map(t => t.x.length)")
        assert sum(members) == 10  # the population of generation 7
        assert page.inner_text("#ancestry").count("\n") >= 1
        page.goto(served.base + "/")
        page.wait_for_function(
            "document.getElementById('experiments')?.innerText.includes('164 / 164')"
        )
        page.screenshot(path=str(shots(tmp_path) / "dashboard-list-after.png"))
        assert errors == []
    finally:
        if worker is not None and worker.poll() is None:
            worker.kill()
        stop(served)

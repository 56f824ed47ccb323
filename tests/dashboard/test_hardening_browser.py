"""The dashboard's pages of runs in a real browser (Debian's chromium driven by Playwright):
the experiment page of a big experiment shows one page of runs and of the report's views, and
its link leads to the next page. Every wait is for a state of the page."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from chromium import WAIT_MS, launched_chromium
from conftest import write_job
from console_script import cli
from sample_jobs import arrowbot_job
from served import serve, stop

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with launched_chromium() as launched:
        yield launched


def test_a_big_experiment_is_shown_a_page_of_runs_at_a_time(
    browser: Any, tmp_path: Path, evoplat_bin: str, sqlite_url: str
) -> None:
    """600 queued runs: page 1 lists runs 1 to 500 and its views say so; "next page" shows
    runs 501 to 600, table and views alike, without an error in the console."""
    job = arrowbot_job("pages", seed=3, replicates=600, generations=4, population=6)
    done = cli("submit", str(write_job(tmp_path, job)), "--db", sqlite_url)
    assert done.code == 0, done
    served = serve(evoplat_bin, "--db", sqlite_url)
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.set_default_timeout(WAIT_MS)
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(served.base + "/experiments/1")
        page.wait_for_selector("#report #experiment")  # (the views come after the table)
        assert page.eval_on_selector_all("#runs a", "links => links.length") == 500
        assert page.inner_text("#runs tr:nth-child(2) a") == "1"
        assert "runs 1 to 500 only (page 1 of 2" in page.inner_text("#page-note")
        page.click("a[rel=next]")
        page.wait_for_url("**/experiments/1?page=2")
        page.wait_for_selector("#report #experiment")
        assert page.eval_on_selector_all("#runs a", "links => links.length") == 100
        assert page.inner_text("#runs tr:nth-child(2) a") == "501"
        assert "runs 501 to 600 only (page 2 of 2" in page.inner_text("#page-note")
        assert "100 queued" in page.inner_text("#experiment")
        assert errors == []
    finally:
        stop(served)

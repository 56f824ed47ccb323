"""Text from a run database never becomes markup or script in the report, the dashboard or a
replay page: keys, values and names written into a real database (as anyone who shares a
Postgres role could) arrive as text, in the HTML, in plotly's ids and in what plotly renders
(titles, axis titles, legend names, hover labels, category ticks: plotly renders ``<b>`` and
``<a href>`` there)."""

from __future__ import annotations

import json
import re
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from chromium import WAIT_MS, launched_chromium
from conftest import write_job
from console_script import cli
from sample_jobs import P_MORPHOLOGY, arrowbot_job, assembly_job
from served import serve, stop

PARAM_KEY = 'zz"></div><img src=x onerror="window.pwned=1">'
"""A key of the runs' params (``[experiment]`` table), swept: its values differ by run."""
SUMMARY_KEY = 'yy"><img src=x onerror="window.pwned=2">'
"""A key of every generation's summary: a number, so the report draws it over time."""
VALUES = ("<b>one</b>", '<a href="https://evil.example/">two</a>')
"""The swept values of PARAM_KEY (condition labels, legend names, sweep-panel ticks)."""
NAME = '<b>x</b><a href="https://evil.example/">y</a>'
"""The experiment's name."""
OPERATOR = '<b>op</b><a href="https://evil.example/">z</a>'
"""Every genome's mutation operator (the replay page's title names it)."""

JOB = arrowbot_job("hostile", seed=3, replicates=2, generations=4, population=6, sweep=P_MORPHOLOGY)

ASSEMBLY_JOB = assembly_job("hostile-assembly", generations=1)


def _poison(path: Path, *, summary: bool = True) -> None:
    """Write the hostile names, keys and values into the database at ``path``."""
    with sqlite3.connect(path) as db:
        db.execute("UPDATE experiments SET name = ?", (NAME,))
        db.execute("UPDATE genomes SET operator = ?", (OPERATOR,))
        for run_id, params in db.execute("SELECT id, params FROM runs").fetchall():
            p = json.loads(params)
            p["experiment"][PARAM_KEY] = VALUES[run_id % 2]
            db.execute("UPDATE runs SET params = ? WHERE id = ?", (json.dumps(p), run_id))
        if summary:
            rows = db.execute("SELECT run_id, generation, summary FROM generations").fetchall()
            for run_id, generation, text in rows:
                s = json.loads(text) | {SUMMARY_KEY: float(generation)}
                db.execute(
                    "UPDATE generations SET summary = ? WHERE run_id = ? AND generation = ?",
                    (json.dumps(s), run_id, generation),
                )


@pytest.fixture(scope="module")
def hostile_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An Arrowbot sweep's database (4 runs) with the hostile names, keys and values."""
    folder = tmp_path_factory.mktemp("hostile")
    path = folder / "runs.db"
    code, out, err = cli(
        "run", str(write_job(folder, JOB)), "--inline", "-q", "--db", f"sqlite:///{path}"
    )
    assert code == 0, out + err
    _poison(path)
    return path


@pytest.fixture(scope="module")
def report_page(hostile_db: Path) -> Path:
    out = hostile_db.parent / "report.html"
    code, stdout, stderr = cli("report", "1", "--out", str(out), "--db", f"sqlite:///{hostile_db}")
    assert code == 0, stdout + stderr
    return out


def figures(page: str) -> list[tuple[str, list[dict[str, Any]], dict[str, Any]]]:
    """Each plotly figure of ``page`` as plotly.js receives it: id, traces, layout."""
    decoder = json.JSONDecoder()
    out = []
    for found in re.finditer(r'Plotly\.newPlot\(\s*"([^"]*)",\s*', page):
        traces, end = decoder.raw_decode(page, found.end())
        comma = re.compile(r"\s*,\s*").match(page, end)
        assert comma is not None
        layout, _ = decoder.raw_decode(page, comma.end())
        out.append((found.group(1), traces, layout))
    return out


def _title(value: Any) -> str:
    if isinstance(value, dict):
        return str(value.get("text", ""))
    return "" if value is None else str(value)


def rendered_texts(traces: list[dict[str, Any]], layout: dict[str, Any]) -> list[str]:
    """What plotly renders as its HTML subset: titles, axis and legend titles, trace names,
    category values, hover texts."""
    texts = [_title(layout.get("title"))]
    texts += [_title(v.get("title")) for k, v in layout.items() if k.startswith(("xaxis", "yaxis"))]
    texts.append(_title(layout.get("legend", {}).get("title")))
    for trace in traces:
        texts.append(str(trace.get("name", "")))
        for axis in ("x", "y", "text"):
            values = trace.get(axis)
            if isinstance(values, list):
                texts += [v for v in values if isinstance(v, str)]
    return texts


def assert_inert(page: str) -> None:
    """No hostile text in ``page`` as markup, and every figure id plain."""
    lowered = page.lower()
    assert "<img" not in lowered and "</div><img" not in lowered
    assert "<b>x</b>" not in page and "<b>one</b>" not in page and "<b>op</b>" not in page
    assert 'href="https://evil.example/' not in page


def test_the_report_shows_hostile_keys_and_names_as_text(report_page: Path) -> None:
    page = report_page.read_text(encoding="utf-8")
    assert_inert(page)
    drawn = figures(page)
    ids = [figure_id for figure_id, _, _ in drawn]
    assert len(drawn) >= 8 and len(set(ids)) == len(ids)
    assert all(re.fullmatch(r"figure-[A-Za-z0-9_-]+", i) for i in ids), ids
    # The hostile keys and values were drawn (a figure over time of SUMMARY_KEY, a sweep panel
    # of PARAM_KEY, legends naming both values), each escaped for plotly's HTML subset.
    texts = [t for _, traces, layout in drawn for t in rendered_texts(traces, layout)]
    assert not [t for t in texts if "<" in t or ">" in t]
    assert any('yy"&gt;&lt;img src=x' in t for t in texts), texts
    assert any("&lt;b&gt;one&lt;/b&gt;" in t for t in texts)
    assert any('&lt;a href="https://evil.example/"&gt;two' in t for t in texts)
    # The page names them, escaped, where it shows them as HTML (tables, headings).
    assert "&lt;b&gt;x&lt;/b&gt;" in page and "&lt;b&gt;one&lt;/b&gt;" in page


def test_a_replay_page_shows_hostile_names_as_text(tmp_path: Path) -> None:
    """The replay's 3-D figure is titled with the experiment's name and the genome's operator:
    plotly gets them escaped."""
    path = tmp_path / "runs.db"
    url = f"sqlite:///{path}"
    job = write_job(tmp_path, ASSEMBLY_JOB)
    code, _, err = cli("run", str(job), "--db", url, "--inline", "-q", "--set", "family.steps=20")
    assert code == 0, err
    _poison(path, summary=False)
    out = tmp_path / "replay.html"
    code, stdout, stderr = cli("replay", "0", "--run", "1", "--out", str(out), "--db", url)
    assert code == 0, stdout + stderr
    page = out.read_text(encoding="utf-8")
    assert_inert(page)
    drawn = figures(page)
    assert drawn
    titles = [_title(layout.get("title")) for _, _, layout in drawn]
    assert any("&lt;b&gt;x&lt;/b&gt;" in t and "&lt;b&gt;op&lt;/b&gt;" in t for t in titles)
    texts = [t for _, traces, layout in drawn for t in rendered_texts(traces, layout)]
    assert not [t for t in texts if "<" in t or ">" in t]


# -- in a real browser (Debian's chromium, as tests/dashboard/test_browser.py) -----------------

NOTHING_RAN = """() => ({
  pwned: window.pwned === undefined ? null : window.pwned,
  images: document.querySelectorAll('img').length,
  links: [...document.querySelectorAll('a')]
    .map(a => a.getAttribute('href') || a.getAttribute('xlink:href') || '')
    .filter(h => h.includes('evil.example')),
})"""

LEGENDS = "() => [...document.querySelectorAll('.legendtext')].map(e => e.textContent)"


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with launched_chromium() as launched:
        yield launched


def _new_page(browser: Any) -> Any:
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.set_default_timeout(WAIT_MS)
    return page


def _check_drawn(page: Any, within: str) -> None:
    """Wait until every figure in ``within`` is drawn, then: nothing ran, and the legends show
    the hostile values as typed."""
    page.wait_for_function(
        f"document.querySelectorAll('{within} .js-plotly-plot').length === "
        f"document.querySelectorAll('{within} [data-figure]').length"
    )
    assert page.evaluate(NOTHING_RAN) == {"pwned": None, "images": 0, "links": []}
    legends = page.evaluate(LEGENDS)
    assert any(VALUES[0] in t for t in legends) and any(VALUES[1] in t for t in legends), legends


@pytest.mark.slow
def test_in_a_browser_the_report_runs_no_script_from_the_database(
    browser: Any, report_page: Path
) -> None:
    page = _new_page(browser)
    page.goto(report_page.as_uri())
    # Straight after loading: the page as parsed holds no element made from the database.
    assert page.evaluate(NOTHING_RAN)["images"] == 0
    _check_drawn(page, "body")
    page.close()


@pytest.mark.slow
def test_in_a_browser_the_dashboard_runs_no_script_from_the_database(
    browser: Any, hostile_db: Path, evoplat_bin: str
) -> None:
    """The experiment page inserts the report's sections with innerHTML and runs their
    scripts: the hostile keys must arrive there as text too."""
    served = serve(evoplat_bin, "--db", f"sqlite:///{hostile_db}")
    try:
        page = _new_page(browser)
        page.goto(served.base + "/experiments/1")
        page.wait_for_selector("#report [data-figure]", state="attached")
        assert page.evaluate(NOTHING_RAN)["images"] == 0
        _check_drawn(page, "#report")
        assert page.inner_text("#title") == NAME
        page.close()
    finally:
        stop(served)

"""``evoplat report``: the real command on a real database (SQLite and Postgres), its numbers
checked against the recorded rows, and its one-line errors."""

from __future__ import annotations

import re
import statistics
from pathlib import Path

import pytest

import evoplat.analysis as ea

from conftest import write_job
from console_script import cli
from dbdump import query
from sample_jobs import P_MORPHOLOGY, arrowbot_job

JOB = arrowbot_job(
    "two-keys",
    seed=11,
    replicates=3,
    generations=8,
    population=10,
    sweep=P_MORPHOLOGY | {"algorithm.p_cc": [0.5, 1.0]},
)


@pytest.fixture
def database(db_url: str, tmp_path: Path) -> str:
    job = write_job(tmp_path, JOB)
    code, out, err = cli("run", str(job), "--inline", "-q", "--db", db_url)
    assert code == 0, out + err
    return db_url


def report(database: str, out: Path, *args: str) -> tuple[int, str]:
    code, stdout, stderr = cli("report", "two-keys", "--out", str(out), "--db", database, *args)
    return code, stdout + stderr


def test_report_is_one_offline_page_with_every_section(database: str, tmp_path: Path) -> None:
    out = tmp_path / "report.html"
    code, text = report(database, out)
    assert code == 0, text
    assert re.match(
        r"wrote .*report\.html \(\d+\.\d MB\): experiment two-keys, 12 runs in 4 "
        r"conditions",
        text,
    )
    page = out.read_text(encoding="utf-8")
    assert page.count("plotly.js v") == 1  # the library once, not once per figure
    assert "<script src=" not in page  # nothing fetched: works offline
    for anchor in (
        "experiment",
        "conditions",
        "curves",
        "sweeps",
        "comparisons",
        "fronts",
        "family",
        "best",
        "failures",
    ):
        assert f'<section id="{anchor}">' in page
    figures = re.findall(r'data-figure="([^"]+)"', page)
    assert {
        "curve-best_error",
        "curve-best_connections",
        "fronts",
        "curve-front_size",
        "curve-mu_l1",
        "density-mu",
    } <= set(figures)
    assert {"sweep-family.p_morphology-best_error", "sweep-algorithm.p_cc-best_error"} <= set(
        figures
    )
    # Four grid points, none pooled: each is a row of the summary and a legend entry.
    for p_mm in ("0.0", "0.2"):
        for p_cc in ("0.5", "1.0"):
            assert f"family.p_morphology = {p_mm}, algorithm.p_cc = {p_cc}" in page
    assert "evoplat replay" not in page  # Arrowbot has no replay page


def test_report_numbers_are_the_recorded_ones(database: str, tmp_path: Path) -> None:
    """The summary's mean final best error of one grid point, computed here from the rows."""
    data = ea.read_report(database, "two-keys")
    rows = query(
        database,
        "SELECT r.id, r.params, g.summary FROM runs r JOIN generations g ON g.run_id = r.id "
        "AND g.generation = r.generation",
    )
    import json

    finals: dict[tuple[float, float], list[float]] = {}
    for _, params, summary in rows:
        p = json.loads(params)
        key = (p["family"]["p_morphology"], p["algorithm"]["p_cc"])
        finals.setdefault(key, []).append(json.loads(summary)["best_error"])
    summary = ea.grid_summary(data.generations, data.runs, metrics=["best_error"], by=data.by)
    by_group = summary.set_index("group")
    for (p_mm, p_cc), values in finals.items():
        row = by_group.loc[f"family.p_morphology = {p_mm}, algorithm.p_cc = {p_cc}"]
        assert row["best_error mean"] == pytest.approx(statistics.fmean(values))
        assert row["best_error median"] == pytest.approx(statistics.median(values))
        assert row.finished == row.runs == 3
    assert data.genomes == query(database, "SELECT count(*) FROM genomes")[0][0]
    # The best genome of each condition is the recorded best of its best run, with its
    # ancestry back to an initial genome.
    for best in data.best:
        assert best.ancestry[0].operator.startswith("init")
        assert best.ancestry[-1].genome_id == best.genome_id
        error = best.metrics["error"]
        assert error == pytest.approx(min(finals[_key(best.group)]))


def _key(group: str) -> tuple[float, float]:
    values = re.findall(r"= ([0-9.]+)", group)
    return float(values[0]), float(values[1])


def test_every_reads_fewer_generations_in_sql(database: str) -> None:
    full = ea.read_report(database, "two-keys", every=1)
    sampled = ea.read_report(database, "two-keys", every=3)
    assert sorted(set(sampled.generations.generation)) == [0, 3, 6, 8]  # and each run's last
    assert len(full.generations) == 12 * 9


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--at", "x,3"], "--at 'x,3': expected generations separated by commas"),
        (["--by", "family.nope"], "unknown parameter 'family.nope' to group by"),
        (["--every", "0"], "--every"),
    ],
)
def test_bad_options_are_one_line(
    database: str, tmp_path: Path, args: list[str], message: str
) -> None:
    code, text = report(database, tmp_path / "r.html", *args)
    assert code == 2, text
    assert message in text
    assert "Traceback" not in text
    assert not (tmp_path / "r.html").exists()


def test_missing_experiment_and_folder(database: str, tmp_path: Path) -> None:
    code, out, err = cli("report", "nope", "--db", database, "--out", str(tmp_path / "r.html"))
    assert code != 0 and "nope" in out + err and "Traceback" not in out + err
    code, text = report(database, tmp_path / "missing" / "r.html")
    assert code == 2 and "does not exist" in text


def test_a_report_before_any_generation(sqlite_url: str, tmp_path: Path) -> None:
    job = write_job(tmp_path, JOB)
    assert cli("submit", str(job), "--db", sqlite_url).code == 0
    code, text = report(sqlite_url, tmp_path / "r.html")
    assert code == 0, text
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert "No generation recorded yet" in page and "12 queued" in page

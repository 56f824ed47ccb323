"""``evoplat replay``: a recorded assembly genome simulated again, as one offline HTML page."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path
from typing import Any

import pytest

from evoplat.analysis import genomes_frame, lineages_frame
from evoplat.families import load_family
from evoplat.store import open_store

from conftest import write_job
from console_script import assert_one_error_line, cli
from sample_jobs import assembly_job

ASSEMBLY_JOB = assembly_job("tiny-assembly", generations=2)

SCAFFOLDING_JOB = """
[experiment]
name = "tiny-scaffolding"
seed = 5
generations = 3

[family]
name = "assembly"

[algorithm]
name = "scaffolding-lineages"
population = 4
new_lineage_every = 1
turning = "smooth"
"""

METRICS = tuple(m.name for m in load_family("assembly").metrics)
EQUAL = "The replay reproduces the recorded metrics exactly."

ARROWBOT_JOB = """
[experiment]
name = "tiny-arrowbot"
seed = 5
generations = 1

[family]
name = "arrowbot"
segments = 3

[algorithm]
name = "stochastic-pareto"
population = 4
"""


def _recorded(folder: Path, job_text: str) -> str:
    """A database in ``folder`` holding ``job_text`` run inline with 20-step simulations."""
    db = str(folder / "runs.db")
    job = write_job(folder, job_text)
    code, _, err = cli(
        "run", str(job), "--db", db, "--inline", "--quiet", "--set", "family.steps=20"
    )
    assert code == 0, err
    return db


@pytest.fixture(scope="module")
def assembly_db(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A database with one tiny assembly run (20 steps, population 4, generations 0..2)."""
    return _recorded(tmp_path_factory.mktemp("replay"), ASSEMBLY_JOB)


@pytest.fixture(scope="module")
def scaffolding_db(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A database with one tiny scaffolding-lineages run (a new lineage every generation)."""
    return _recorded(tmp_path_factory.mktemp("replay-lineages"), SCAFFOLDING_JOB)


def _metric_rows(text: str) -> dict[str, tuple[str, str, str]]:
    """The recorded-vs-replayed table: metric -> (recorded, replayed, equal)."""
    pattern = r"<tr><td>([^<]*)</td><td>([^<]*)</td><td>([^<]*)</td><td[^>]*>([^<]*)</td></tr>"
    return {m: (old, new, same) for m, old, new, same in re.findall(pattern, text)}


def _check_the_record(text: str, db: str, experiment: str, genome_id: int) -> None:
    """The page shows the genome's recorded metrics, each equal to its replayed value, and
    its controller's JSON form."""
    genomes = genomes_frame(db, experiment)
    row: dict[str, Any] = genomes[genomes["genome_id"] == genome_id].iloc[0].to_dict()
    rows = _metric_rows(text)
    assert list(rows) == list(METRICS)
    for name, (old, new, same) in rows.items():
        assert old == new == repr(float(row[name])) and same == "equal", name
    assert EQUAL in text and "does not reproduce" not in text
    genome = str(row["genome"])
    assert html.escape(genome) in text  # the one-line JSON form, as evoplat evaluate reads it
    assert json.loads(genome)["controller"]["tau"]


def test_replay_writes_one_self_contained_page(assembly_db: str, tmp_path: Path) -> None:
    page = tmp_path / "replay.html"
    code, out, err = cli("replay", "3", "--out", str(page), "--db", assembly_db)
    assert code == 0, err
    assert str(page) in out and "run 1, genome 3" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replay.html"]  # no temporary left
    text = page.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    # plotly.js is embedded: the page opens offline and loads nothing.
    assert re.search(r"plotly\.js v\d", text)
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.IGNORECASE)
    assert "Plotly.addFrames" in text
    # 20 steps drawn every 5th: states 0, 5, 10, 15, 20, each a frame and a slider step.
    for state in (0, 5, 10, 15, 20):
        assert f'"name":"{state}"' in text
    assert '"name":"25"' not in text
    for trace in ("part 1", "part 2", "robots", "tether on", "tether off", "weld", "E_p"):
        assert trace in text
    for light in ("red lights (colour 0)", "green lights (colour 1)", "blue lights (colour 2)"):
        assert light in text
    assert "tiny-assembly: run 1, genome 3" in text
    # The recorded metrics beside the replayed ones, all equal; the controller; no lineages.
    _check_the_record(text, assembly_db, "tiny-assembly", 3)
    assert "This run's algorithm keeps no lineages" in text
    assert "alpha_0" not in text
    # Every fitness component is drawn over time (none is left to the final-values table).
    assert "Not drawn over time" not in text
    # Replaying again replaces the page.
    code, _, err = cli("replay", "3", "--run", "1", "--out", str(page), "--db", assembly_db)
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replay.html"]


def test_replay_shows_the_lineage_coefficients(scaffolding_db: str, tmp_path: Path) -> None:
    lineages = lineages_frame(scaffolding_db, "tiny-scaffolding")
    genomes = genomes_frame(scaffolding_db, "tiny-scaffolding", decode=False)
    assert len(lineages) > 1  # a new lineage every generation
    # The newest genome of the newest lineage that has genomes.
    genome = genomes[genomes["lineage_id"] == genomes["lineage_id"].max()].iloc[-1]
    lineage = lineages[lineages["lineage_id"] == genome["lineage_id"]].iloc[0]
    page = tmp_path / "lineage.html"
    genome_id = int(genome["genome_id"])
    code, _, err = cli("replay", str(genome_id), "--out", str(page), "--db", scaffolding_db)
    assert code == 0, err
    text = page.read_text(encoding="utf-8")
    _check_the_record(text, scaffolding_db, "tiny-scaffolding", genome_id)
    assert f"lineage {int(lineage['lineage_id'])} (born in generation" in text
    alpha = re.findall(r"<tr><td>(alpha_\d)</td><td>(\w+)</td><td>([^<]*)</td></tr>", text)
    weighs = ("f_l", "f_x", "f_a", "f_f", "f_c")
    assert alpha == [
        (f"alpha_{i}", name, repr(float(lineage[f"coefficient_{i}"])))
        for i, name in enumerate(weighs)
    ]
    assert "keeps no lineages" not in text


def test_replay_without_out_writes_beside(
    assembly_db: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, err = cli("replay", "0", "--db", assembly_db)
    assert code == 0, err
    assert (tmp_path / "replay-run1-genome0.html").is_file()


def test_bad_input_is_one_line_and_writes_nothing(assembly_db: str, tmp_path: Path) -> None:
    page = tmp_path / "x.html"
    args = ("--out", str(page), "--db", assembly_db)
    assert_one_error_line(cli("replay", "999", *args), None, "run 1 has no genome 999")
    assert_one_error_line(cli("replay", "0", "--run", "7", *args), None, "no run 7")
    assert_one_error_line(
        cli("replay", "three", *args), None, "GENOME_ID", "expected a whole number"
    )
    missing = tmp_path / "nowhere" / "x.html"
    assert_one_error_line(
        cli("replay", "0", "--out", str(missing), "--db", assembly_db), None, "does not exist"
    )
    assert_one_error_line(
        cli("replay", "0", "--out", str(tmp_path), "--db", assembly_db), None, "directory"
    )
    assert_one_error_line(
        cli("replay", "0", "--out", str(page), "--db", str(tmp_path / "none.db")),
        None,
        "no database",
    )
    assert list(tmp_path.iterdir()) == []


def test_other_families_and_several_runs(tmp_path: Path) -> None:
    db = str(tmp_path / "two.db")
    jobs = ((ARROWBOT_JOB, "a.toml", ()), (ASSEMBLY_JOB, "b.toml", ("--set", "family.steps=20")))
    for body, name, extra in jobs:
        job = write_job(tmp_path, body, name)
        code, _, err = cli("run", str(job), "--db", db, "--inline", "--quiet", *extra)
        assert code == 0, err
    page = tmp_path / "out" / "x.html"
    page.parent.mkdir()
    assert_one_error_line(
        cli("replay", "0", "--out", str(page), "--db", db), None, "--run RUN_ID", "2 runs"
    )
    assert_one_error_line(
        cli("replay", "0", "--run", "1", "--out", str(page), "--db", db),
        None,
        "family arrowbot has no replay",
    )
    assert list(page.parent.iterdir()) == []
    code, _, err = cli("replay", "0", "--run", "2", "--out", str(page), "--db", db)
    assert code == 0, err
    assert page.is_file()


def test_replay_is_listed_and_has_help() -> None:
    code, out, _ = cli("--help")
    assert code == 0 and "replay" in out
    code, out, _ = cli("replay", "--help")
    assert code == 0 and "--out" in out and "--run" in out and "offline" in out
    assert "--best" in out and "--experiment" in out


ELSEWHERE = "elsewhere:1:1.00:a"  # a driver on another host: the run it holds stays running


@pytest.fixture(scope="module")
def several_db(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, int]:
    """Three assembly experiments: ``tiny-assembly`` (runs 1 and 2, finished), ``waiting``
    (runs 3 to 5: run 3 held by a driver elsewhere before its generation 0, the others
    finished) and ``queued`` (run 6, queued); and the id of the held run."""
    folder = tmp_path_factory.mktemp("replay-best")
    db = str(folder / "runs.db")
    job = str(write_job(folder, ASSEMBLY_JOB))
    steps = ("--set", "family.steps=20")
    code, _, err = cli(
        "run", job, "--db", db, "--inline", "-q", *steps, "--set", "experiment.replicates=2"
    )
    assert code == 0, err
    for name, replicates in (("waiting", 3), ("queued", 1)):
        code, _, err = cli(
            "submit", job, "--db", db, "--name", name, *steps,
            "--set", f"experiment.replicates={replicates}",
        )  # fmt: skip
        assert code == 0, err
    store = open_store(db)
    try:
        waiting = store.experiment("waiting")
        (held,) = store.claim_runs(ELSEWHERE, limit=1, lease_seconds=3600, experiment_id=waiting.id)
    finally:
        store.close()
    code, _, err = cli("work", "--db", db, "--inline", "-q", "--experiment", "waiting")
    assert code == 0, err
    return db, held.id


def _best_genome(db: str, run_id: int) -> int:
    """The id of the best genome ``evoplat show`` names for a run."""
    code, out, err = cli("show", str(run_id), "--db", db, "--json")
    assert code == 0, err
    return int(json.loads(out)["best_genome"]["genome_id"])


def test_best_replays_the_genome_show_names_best(assembly_db: str, tmp_path: Path) -> None:
    best = _best_genome(assembly_db, 1)
    page = tmp_path / "best.html"
    code, out, err = cli("replay", "--best", "--out", str(page), "--db", assembly_db)
    assert code == 0, err
    assert f"run 1, genome {best} (the best f_p of experiment tiny-assembly, generation 2)" in out
    _check_the_record(page.read_text(encoding="utf-8"), assembly_db, "tiny-assembly", best)
    page.unlink()
    code, out, err = cli("replay", "--best", "--run", "1", "--out", str(page), "--db", assembly_db)
    assert code == 0, err
    assert f"run 1, genome {best} (the best f_p of run 1, generation 2)" in out
    assert page.is_file()


def test_best_of_an_experiment_is_the_genome_of_its_best_run(
    several_db: tuple[str, int], tmp_path: Path
) -> None:
    db, held = several_db
    code, out, err = cli("status", "--db", db, "--json", "--experiment", "waiting")
    assert code == 0, err
    runs = json.loads(out)
    assert [r["run_id"] for r in runs if r["generation"] is None] == [held]
    # f_p is maximised; on a tie the smaller run id wins; a run without a generation has none.
    recorded = [r for r in runs if r["generation"] is not None]
    best_run = max(recorded, key=lambda r: (r["best_f_p"], -r["run_id"]))["run_id"]
    best = _best_genome(db, best_run)
    page = tmp_path / "best.html"
    code, out, err = cli(
        "replay", "--best", "--experiment", "waiting", "--out", str(page), "--db", db
    )
    assert code == 0, err
    assert f"run {best_run}, genome {best} (the best f_p of experiment waiting" in out
    _check_the_record(page.read_text(encoding="utf-8"), db, "waiting", best)


def test_best_bad_input_is_one_line_and_writes_nothing(
    several_db: tuple[str, int], tmp_path: Path
) -> None:
    db, held = several_db
    args = ("--out", str(tmp_path / "x.html"), "--db", db)
    assert_one_error_line(
        cli("replay", "--best", *args), None, "holds 3 experiments", "--experiment"
    )
    assert_one_error_line(
        cli("replay", "--best", "--experiment", "queued", *args),
        None,
        "no run of experiment queued has recorded a generation yet",
    )
    assert_one_error_line(
        cli("replay", "--best", "--run", str(held), *args),
        None,
        f"run {held} has recorded no generation yet",
    )
    assert_one_error_line(cli("replay", "0", "--best", "--run", "1", *args), None, "not both")
    assert_one_error_line(cli("replay", "--run", "1", *args), None, "GENOME_ID", "--best")
    assert_one_error_line(
        cli("replay", "--best", "--run", "1", "--experiment", "waiting", *args),
        None,
        "run 1 is a run of experiment tiny-assembly, not of waiting",
    )
    assert_one_error_line(
        cli("replay", "--best", "--experiment", "nope", *args), None, "no experiment"
    )
    assert_one_error_line(
        cli("replay", "0", "--experiment", "waiting", *args),
        None,
        "experiment waiting holds 3 runs",
        "--run RUN_ID",
    )
    assert list(tmp_path.iterdir()) == []

"""`evoplat reproduce` against logs written by the original evolution servers themselves.

These are the ground truth for ``rng = "evs-legacy"`` (../shared/original-runs/README.md): the
2018 Arrowbot server with its C++ evaluator, and the 2015 GRN server with numpy 1.16. Every
logged generation is compared: the best individual's printed score, id and genome, and for the
Arrowbot run every Pareto front, member by member in order.
"""

from __future__ import annotations

import json
import shutil
import tarfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from evoplat.cli import app
from evoplat.reproduce import read_best_log, read_front_logs, read_ini

from conftest import SHARED

runner = CliRunner()

RUNS = SHARED / "original-runs"
ARROWBOT = RUNS / "arrowbot" / "N3_seed13575928_pmm0.0_random_pcc1"
ARROWBOT_LOG = ARROWBOT / "bestIndividual13575928.log"
GRN = RUNS / "grn" / "np116_A_clune_random_s3030_pop"
GRN_LOG = GRN / "bestIndividual3030.log"


@pytest.fixture(scope="module", autouse=True)
def _original_runs_are_there() -> None:
    if not ARROWBOT_LOG.is_file() or not GRN_LOG.is_file():
        pytest.fail(
            f"the original runs are not at {RUNS}: these tests need the project's shared folder "
            "beside the checkout (or EVOPLAT_SHARED pointing to it)"
        )


def reproduce(*args: str | Path) -> tuple[int, str]:
    result = runner.invoke(app, ["reproduce", *map(str, args)])
    return result.exit_code, result.stdout + result.stderr


def truncated(folder: Path, generations: int) -> Path:
    """A copy of the Arrowbot run's folder with its first ``generations`` + 1 generations:
    the best-individual log cut there, and the front logs unpacked beside it."""
    lines = ARROWBOT_LOG.read_text().splitlines(keepends=True)
    kept = [line for line in lines if line.startswith("#") or int(line.split()[0]) <= generations]
    log = folder / ARROWBOT_LOG.name
    log.write_text("".join(kept))
    shutil.copy(ARROWBOT / "evs.ini", folder / "evs.ini")
    with tarfile.open(ARROWBOT / "paretoFronts.tgz") as archive:
        for g in range(generations + 1):
            name = f"paretoFront_gen{g}.log"
            handle = archive.extractfile(name)
            assert handle is not None
            (folder / name).write_bytes(handle.read())
    return log


@pytest.mark.slow
def test_the_2018_arrowbot_run_is_reproduced_with_every_front(tmp_path: Path) -> None:
    code, text = reproduce(
        ARROWBOT_LOG,
        ARROWBOT / "evs.ini",
        "--fronts",
        ARROWBOT / "paretoFronts.tgz",
        "--db",
        tmp_path / "r.db",
        "--json",
    )
    assert code == 0, text
    report = json.loads(text)
    assert report["match"] is True and report["first_difference"] is None
    assert (report["generations_compared"], report["fronts_compared"]) == (601, 601)


@pytest.mark.slow
def test_the_2015_grn_run_is_reproduced(tmp_path: Path) -> None:
    code, text = reproduce(GRN_LOG, GRN / "config.ini", "--db", tmp_path / "r.db", "--quiet")
    assert code == 0, text
    assert "reproduced: all 301 logged generations match" in text, text


def test_the_fronts_archive_beside_the_log_is_found_and_read_in_place(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    log = truncated(folder, 12)
    for front in folder.glob("paretoFront_gen*.log"):
        front.unlink()
    # The archive of all 601 fronts, beside a log cut at generation 12: only the generations the
    # replay makes are compared, and nothing is unpacked.
    shutil.copy(ARROWBOT / "paretoFronts.tgz", folder / "paretoFronts.tgz")
    code, text = reproduce(log, folder / "evs.ini", "--db", tmp_path / "r.db", "--json")
    report = json.loads(text)
    assert code == 1 and report["first_difference"]["generation"] == 13, text
    assert report["first_difference"]["replay"] == [], "generation 13 was not replayed"
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [log.name, "evs.ini", "paretoFronts.tgz"]
    )


def test_the_first_ten_generations_match(tmp_path: Path) -> None:
    """The generations where the replay used to go wrong (the insert's draws in the wrong
    order from generation 1, the sign of a zero score from generation 4)."""
    log = truncated(tmp_path, 10)
    code, text = reproduce(log, tmp_path / "evs.ini", "--db", tmp_path / "r.db", "--quiet")
    assert code == 0, text
    assert "all 11 logged generations match" in text and "and 11 logged Pareto fronts" in text


def test_a_changed_id_in_the_log_is_the_first_difference(tmp_path: Path) -> None:
    log = truncated(tmp_path, 10)
    lines = log.read_text().splitlines()
    index = next(i for i, line in enumerate(lines) if line.startswith("7 "))
    parts = lines[index].split()
    parts[2] = str(int(parts[2]) + 1)
    lines[index] = " ".join(parts)
    log.write_text("\n".join(lines) + "\n")
    code, text = reproduce(log, tmp_path / "evs.ini", "--db", tmp_path / "r.db", "--json")
    assert code == 1
    difference = json.loads(text)["first_difference"]
    assert (difference["generation"], difference["what"]) == (7, "best individual")


def test_a_front_in_another_order_is_the_first_difference(tmp_path: Path) -> None:
    log = truncated(tmp_path, 10)
    generation, front = next(
        (g, path)
        for g in range(11)
        if len((path := tmp_path / f"paretoFront_gen{g}.log").read_text().splitlines()) > 4
    )
    lines = front.read_text().splitlines()
    lines[3], lines[-1] = lines[-1], lines[3]  # the same members in another order
    front.write_text("\n".join(lines) + "\n")
    code, text = reproduce(log, tmp_path / "evs.ini", "--db", tmp_path / "r.db", "--json")
    assert code == 1
    difference = json.loads(text)["first_difference"]
    assert (difference["generation"], difference["what"], difference["member"]) == (
        generation,
        "Pareto front",
        1,
    )


def test_the_score_of_zero_prints_without_a_sign(tmp_path: Path) -> None:
    """A genome with E_k = 1 for every target: the original's evaluation is ((0 + v_0) + v_1
    + ...) / N = +0.0 and it prints 0.00000000000 (not -0.00000000000)."""
    fronts = read_front_logs(ARROWBOT / "paretoFronts.tgz")
    zero = next(m for g in sorted(fronts) for m in fronts[g] if float(m.score) == 0.0)
    assert zero.score == "0.00000000000"
    genome = {"morphology": list(zero.values[:3]), "controller": list(zero.values[3:])}
    result = runner.invoke(
        app, ["evaluate", "arrowbot", "--set", "segments=3"], input=json.dumps(genome)
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    error = json.loads(result.stdout.splitlines()[0])["error"]
    assert error == 0.0 and str(error) == "-0.0"  # error = -evaluation, as the original's


def test_a_different_connection_cost_probability_is_caught(tmp_path: Path) -> None:
    """The GRN run's first 20 generations replay; with P_CC = 0.3 instead of 0.25 they do not."""
    log = tmp_path / GRN_LOG.name
    lines = GRN_LOG.read_text().splitlines(keepends=True)
    log.write_text(
        "".join(line for line in lines if line.startswith("#") or int(line.split()[0]) <= 20)
    )
    config = (GRN / "config.ini").read_text()
    assert "secondObjectiveProbability = 0.25" in config
    (tmp_path / "config.ini").write_text(config)
    code, text = reproduce(log, tmp_path / "config.ini", "--db", tmp_path / "a.db", "--quiet")
    assert code == 0 and "all 21 logged generations match" in text, text
    (tmp_path / "config.ini").write_text(
        config.replace("secondObjectiveProbability = 0.25", "secondObjectiveProbability = 0.3")
    )
    code, text = reproduce(log, tmp_path / "config.ini", "--db", tmp_path / "b.db", "--quiet")
    assert code == 1 and "differs (best individual)" in text, text


def test_the_shipped_files_are_read_as_the_original_wrote_them() -> None:
    log = read_best_log(ARROWBOT_LOG)
    assert log.seed == 13575928 and len(log.lines) == 601
    assert log.individual_params["compositeClass0"] == "integerVectorSymmetricRangeMutations"
    assert read_ini(ARROWBOT / "evs.ini")["evolParams"]["populationSize"] == "50"
    fronts = read_front_logs(ARROWBOT / "paretoFronts.tgz")
    assert sorted(fronts) == list(range(601))
    # The server's own count of each front, from its paretoSize log.
    sizes = dict(
        map(int, line.split())
        for line in (ARROWBOT / "paretoSize13575928.log").read_text().splitlines()
        if not line.startswith("#")
    )
    assert {g: len(members) for g, members in fronts.items()} == sizes

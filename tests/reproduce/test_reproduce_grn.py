"""`evoplat reproduce` of 2015 GRN server runs the original log in ../shared does not cover,
against logs of a stand-in of the server (tests/evs2015_emulator.py, which says what it is and
is not good for): P&CC and P&TSM, random and sparse, several sizes, logged populations. The
original log itself is replayed in test_original_runs.py."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from evoplat.cli import app
from evoplat.reproduce import read_population_logs

from evs2015_emulator import emulate

runner = CliRunner()

CASES = [
    {"seed": 12345, "algorithm": "pcc", "sparse": True},
    {"seed": 1, "algorithm": "pcc", "sparse": False},
    {"seed": 2, "algorithm": "ptsm", "sparse": True},
    {"seed": 3, "algorithm": "pcc", "sparse": True, "n": 10, "population": 30},
    {"seed": 4, "algorithm": "pcc", "sparse": True, "ratio": 2.0, "p": 0.6},
    {"seed": 6, "algorithm": "ptsm", "sparse": False, "n": 4},
]


def _reproduce(folder: Path, log: Path, ini: Path, *extra: str) -> tuple[int, str]:
    result = runner.invoke(
        app, ["reproduce", str(log), str(ini), "--db", str(folder / "r.db"), *extra]
    )
    return result.exit_code, result.stdout + result.stderr


@pytest.mark.parametrize(
    "case", CASES, ids=lambda c: "-".join(f"{k}{v}" for k, v in c.items() if k != "seed")
)
def test_replays_the_2015_server_generation_for_generation(tmp_path: Path, case: dict) -> None:
    log, ini = emulate(tmp_path, generations=30, **case)
    code, text = _reproduce(tmp_path, log, ini, "--quiet")
    assert code == 0, text
    assert "all 31 logged generations match" in text and "6 logged populations" in text
    code, text = _reproduce(tmp_path, log, ini, "--json")
    assert code == 0, text
    report = json.loads(text)
    assert (report["match"], report["first_difference"]) == (True, None)
    assert (report["generations_compared"], report["populations_compared"]) == (31, 6)


def test_2015_scores_rounded_to_12_digits_replay_with_score_format_12g(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=5, generations=30, sparse=False, score_12g=True)
    code, text = _reproduce(tmp_path, log, ini, "--quiet", "--set", "family.score_format=12g")
    assert code == 0, text
    assert "all 31 logged generations match" in text and "6 logged populations" in text


def logged_best(log: Path, generation: int) -> dict[str, Any]:
    """The best individual of ``generation`` as the log has it, in ``--json``'s terms."""
    for line in log.read_text().splitlines():
        fields = line.split()
        if fields and fields[0] == str(generation):
            return {
                "generation": generation,
                "score": fields[1],
                "local_id": int(fields[2]),
                "values": [int(v) for v in fields[3:]],
            }
    raise AssertionError(f"{log} has no generation {generation}")


def tamper(log: Path, generation: int, field: int, value: str) -> None:
    """Replace one field (1: score, 2: id, 3...: the genome) of ``generation``'s line."""
    lines = log.read_text().splitlines()
    (k,) = [k for k, line in enumerate(lines) if line.split()[:1] == [str(generation)]]
    fields = lines[k].split()
    assert fields[field] != value
    fields[field] = value
    lines[k] = " ".join(fields)
    log.write_text("\n".join(lines) + "\n")


def first_difference(text: str) -> dict[str, Any]:
    """The ``--json`` report of a replay that did not match."""
    report = json.loads(text)
    assert report["match"] is False and report["generations_compared"] == 31, report
    return dict(report["first_difference"])


@pytest.mark.parametrize(
    ("field", "value"), [(1, "0.5"), (2, "99999"), (3, "7")], ids=["score", "id", "genome"]
)
def test_a_tampered_log_line_is_the_first_difference(
    tmp_path: Path, field: int, value: str
) -> None:
    log, ini = emulate(tmp_path, seed=1, generations=30, sparse=False)
    true_line = logged_best(log, 16)
    tamper(log, 16, field, value)
    code, text = _reproduce(tmp_path, log, ini, "--json")
    assert code == 1, text
    difference = first_difference(text)
    assert (difference["generation"], difference["what"]) == (16, "best individual")
    assert difference["original"] == [logged_best(log, 16)]
    assert difference["replay"] == [true_line]
    assert difference["member"] is None and difference["members"] is None


def test_a_tampered_log_is_reported_in_one_line(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=1, generations=30, sparse=False)
    best = logged_best(log, 16)
    tamper(log, 16, 1, "0.5")
    code, text = _reproduce(tmp_path, log, ini)
    assert code == 1, text
    genome = " ".join(map(str, best["values"]))
    assert (
        f"generation 16 differs (best individual): the original has score 0.5 id "
        f"{best['local_id']} genome {genome} - evoplat has score {best['score']} id "
        f"{best['local_id']} genome {genome}"
    ) in text.splitlines()
    assert "logged generations match" not in text


def test_a_run_with_other_settings_than_its_ini_says_is_a_difference(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=1, generations=30, sparse=False)
    before = ini.read_text()
    ini.write_text(
        before.replace("secondObjectiveProbability = 0.25", "secondObjectiveProbability = 0.5")
    )
    assert ini.read_text() != before
    code, text = _reproduce(tmp_path, log, ini, "--json")
    assert code == 1, text
    difference = first_difference(text)
    # The first (random) population does not depend on the setting; selection does.
    assert difference["generation"] >= 1 and difference["what"] == "best individual"
    assert difference["original"] == [logged_best(log, difference["generation"])]
    assert difference["replay"] != difference["original"]


def test_a_log_replayed_with_another_seed_differs_from_the_first_generation(
    tmp_path: Path,
) -> None:
    log, ini = emulate(tmp_path, seed=1, generations=30, sparse=False)
    # The seed is read from the log's name (bestIndividual<seed>.log).
    other = log.rename(log.with_name("bestIndividual2.log"))
    code, text = _reproduce(tmp_path, other, ini, "--json")
    assert code == 1, text
    difference = first_difference(text)
    assert (difference["generation"], difference["what"]) == (0, "best individual")
    assert difference["original"] == [logged_best(other, 0)]
    assert difference["replay"] != difference["original"]


def test_a_population_in_another_order_is_a_difference(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=8, generations=20)
    populations = read_population_logs(tmp_path)
    assert sorted(populations) == [5, 10, 15, 20]
    path = tmp_path / "population_gen10.log"
    lines = path.read_text().splitlines()
    # Two members with different ids swapped: the same population, another order.
    i = next(k for k in range(2, len(lines)) if lines[k].split()[1] != lines[1].split()[1])
    lines[1], lines[i] = lines[i], lines[1]
    path.write_text("\n".join(lines) + "\n")
    code, text = _reproduce(tmp_path, log, ini, "--json")
    assert code == 1
    difference = json.loads(text)["first_difference"]
    assert (difference["generation"], difference["what"]) == (10, "population")
    # Only the first member that differs is reported: the first line swapped.
    assert difference["member"] == 1 and difference["members"] == [20, 20]
    assert len(difference["original"]) == len(difference["replay"]) == 1


def test_the_replay_job_is_a_legacy_grn_job(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=11, generations=3, n=5, algorithm="ptsm")
    code, text = _reproduce(tmp_path, log, ini, "--json")
    assert code == 0, text
    result = runner.invoke(app, ["show", "1", "--db", str(tmp_path / "r.db"), "--json"])
    assert result.exit_code == 0, result.stdout + result.stderr
    assert '"grn"' in result.stdout and '"age-pareto"' in result.stdout
    assert '"evs-legacy"' in result.stdout


def test_a_length_that_is_not_a_square_is_one_line(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=5, generations=2)
    ini.write_text(ini.read_text().replace("length = 36", "length = 35"))
    code, text = _reproduce(tmp_path, log, ini)
    assert code == 2 and "length = 35: expected N^2 weights" in text


def test_a_second_replay_with_other_settings_needs_another_name(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=13, generations=5)
    assert _reproduce(tmp_path, log, ini, "--quiet")[0] == 0
    code, text = _reproduce(tmp_path, log, ini, "--quiet", "--set", "family.score_format=12g")
    assert code == 2 and "--name" in text
    code, text = _reproduce(
        tmp_path, log, ini, "--quiet", "--set", "family.score_format=12g", "--name", "twelve"
    )
    assert code == 0 and 'experiment "twelve"' in text, text

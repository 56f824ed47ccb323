"""`evoplat reproduce` of 2015 GRN server runs the original log in ../shared does not cover,
against logs of a stand-in of the server (tests/evs2015_emulator.py, which says what it is and
is not good for): P&CC and P&TSM, random and sparse, several sizes, logged populations. The
original log itself is replayed in test_original_runs.py."""

from __future__ import annotations

import json
from pathlib import Path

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


def test_2015_scores_rounded_to_12_digits_replay_with_score_format_12g(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=5, generations=30, sparse=False, score_12g=True)
    code, text = _reproduce(tmp_path, log, ini, "--quiet", "--set", "family.score_format=12g")
    assert code == 0, text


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

"""`evoplat reproduce` of configurations the original logs in ../shared do not cover, against
logs of a stand-in of the original server (tests/evs_emulator.py, which says what it is and is
not good for); bad input; the replay job in jobs/. The original logs themselves are replayed in
test_original_runs.py."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from evoplat.cli import app
from evoplat.jobs import expand, load_job

from conftest import ROOT, SHARED
from evs_emulator import emulate

runner = CliRunner()
ARROWBOT = SHARED / "original-runs" / "arrowbot" / "N3_seed13575928_pmm0.0_random_pcc1"
ARROWBOT_LOG = ARROWBOT / "bestIndividual13575928.log"

# What the shipped original run (N = 3, P_mm = 0, P_CC = 1, dense, move) does not exercise:
# morphology moves and jumps (P_mm > 0), stochastic fronts (P_CC < 1), sparse starts, N = 2.
CASES = [
    {"seed": 46900213, "p_cc": 1.0, "move": True, "sparse": False},
    {"seed": 13575928, "p_cc": 0.5, "move": True, "sparse": True},
    {"seed": 7, "p_cc": 0.0, "move": False, "sparse": False, "p_mm": 0.5},
    {"seed": 2**32 - 5, "p_cc": 0.25, "move": False, "sparse": True, "n": 2},
]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"seed{c['seed']}-pcc{c['p_cc']}")
def test_replays_the_original_generation_for_generation(tmp_path: Path, case: dict) -> None:
    log, ini = emulate(tmp_path, generations=80, **case)
    result = runner.invoke(
        app, ["reproduce", str(log), str(ini), "--db", str(tmp_path / "r.db"), "--quiet"]
    )
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "reproduced: all 81 logged generations match" in result.stdout
    assert "and 17 logged Pareto fronts" in result.stdout


def test_unsupported_configurations_are_one_line(tmp_path: Path) -> None:
    ini = tmp_path / "evs.ini"
    ini.write_text(
        (ARROWBOT / "evs.ini")
        .read_text()
        .replace("cluneSimplifiedMorphologyControlIndividuals", "afpo")
    )
    result = runner.invoke(
        app, ["reproduce", str(ARROWBOT_LOG), str(ini), "--db", str(tmp_path / "x")]
    )
    assert result.exit_code == 2 and "evoplat replays the Arrowbot server" in result.stderr
    bad = tmp_path / "bad.log"
    bad.write_text("0 -1.0 3 1 2 x\n")
    result = runner.invoke(app, ["reproduce", str(bad), str(ini), "--db", str(tmp_path / "x")])
    assert result.exit_code == 2 and "line 1" in result.stderr


@pytest.mark.parametrize("what", ["empty folder", "not an archive", "missing"])
def test_fronts_that_cannot_be_read_are_one_line(tmp_path: Path, what: str) -> None:
    fronts = tmp_path / "fronts"
    if what == "empty folder":
        fronts.mkdir()
        expected = "no paretoFront_gen<G>.log files in it"
    elif what == "not an archive":
        fronts.write_text("0.1 3 1 2 3\n")
        expected = "not a folder or a readable tar archive"
    else:
        expected = "no such file or folder"
    result = runner.invoke(
        app,
        [
            "reproduce",
            str(ARROWBOT_LOG),
            str(ARROWBOT / "evs.ini"),
            "--fronts",
            str(fronts),
            "--db",
            str(tmp_path / "x.db"),
        ],
    )
    assert result.exit_code == 2, result.stdout + result.stderr
    assert expected in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.db").exists(), "nothing is run before the input is checked"


def test_the_fig_3_5_grid_point_0_job_is_a_legacy_replay() -> None:
    spec = load_job(ROOT / "jobs" / "fig3_5_point0_legacy.toml")
    (run,) = expand(spec)
    assert run.seed == 46900213 and run.params["experiment"]["rng"] == "evs-legacy"
    fam = run.params["family"]
    assert (
        fam["segments"],
        fam["p_morphology"],
        fam["morphology_mutation"],
        fam["initial_controllers"],
    ) == (3, 0.2, "move", "dense")
    assert run.params["algorithm"]["p_cc"] == 1.0 and run.params["algorithm"]["population"] == 50
    assert run.params["experiment"]["generations"] == 600


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("lengthClass0 = 3", "lengthClass0 = three", "lengthClass0 = three: expected an integer"),
        ("populationSize = 50", "populationSize = 20.5", "populationSize = 20.5: expected an"),
        ("genStopAfter = 600", "genStopAfter = inf", "genStopAfter = inf: expected an integer"),
        (
            "probabilityOfMutatingClass0 = 0.0",
            "probabilityOfMutatingClass0 = abc",
            "probabilityOfMutatingClass0 = abc: expected a finite number",
        ),
        (
            "secondObjectiveProbability = 1.0",
            "secondObjectiveProbability = nan",
            "secondObjectiveProbability = nan: expected a finite number",
        ),
    ],
)
def test_a_bad_value_in_the_configuration_is_one_line_naming_it(
    tmp_path: Path, old: str, new: str, expected: str
) -> None:
    text = (ARROWBOT / "evs.ini").read_text()
    assert old in text
    ini = tmp_path / "evs.ini"
    ini.write_text(text.replace(old, new))
    result = runner.invoke(
        app, ["reproduce", str(ARROWBOT_LOG), str(ini), "--db", str(tmp_path / "x.db")]
    )
    assert result.exit_code == 2, result.stdout + result.stderr
    assert expected in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.db").exists()


def test_a_bad_header_seed_and_a_folder_for_a_file_are_one_line(tmp_path: Path) -> None:
    log = tmp_path / "bestIndividual.log"
    log.write_text(ARROWBOT_LOG.read_text().replace("'randomSeed': 13575928", "'randomSeed': abc"))
    cases = [
        ([str(log), str(ARROWBOT / "evs.ini")], "header randomSeed = abc: expected an integer"),
        ([str(ARROWBOT_LOG), str(tmp_path)], "cannot read"),
    ]
    for args, expected in cases:
        result = runner.invoke(app, ["reproduce", *args, "--db", str(tmp_path / "x.db")])
        assert result.exit_code == 2, result.stdout + result.stderr
        assert expected in result.stderr and len(result.stderr.strip().splitlines()) == 1

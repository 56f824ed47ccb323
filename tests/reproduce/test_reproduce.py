"""`evoplat reproduce` against logs of an independently written stand-in of the original
server (tests/evs_emulator.py), and the replay job in jobs/."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from evoplat.cli import app
from evoplat.jobs import expand, load_job
from evoplat.reproduce import read_best_log, read_ini

from conftest import ROOT
from evs_emulator import emulate

runner = CliRunner()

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


def test_reports_the_first_generation_that_differs(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=99, generations=40, p_cc=0.5)
    lines = log.read_text().splitlines()
    index = next(i for i, line in enumerate(lines) if line.startswith("23 "))
    parts = lines[index].split()
    parts[2] = str(int(parts[2]) + 1)
    lines[index] = " ".join(parts)
    log.write_text("\n".join(lines) + "\n")
    result = runner.invoke(
        app, ["reproduce", str(log), str(ini), "--db", str(tmp_path / "r.db"), "--json"]
    )
    assert result.exit_code == 1
    report = json.loads(result.stdout)
    assert report["match"] is False and report["first_difference"]["generation"] == 23


def test_reports_a_front_that_differs(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=12, generations=30, p_cc=1.0, front_period=1)
    generation, front = next(
        (g, f)
        for g in range(31)
        if len((f := tmp_path / f"paretoFront_gen{g}.log").read_text().splitlines()) > 2
    )
    lines = front.read_text().splitlines()
    lines[1], lines[-1] = lines[-1], lines[1]  # the same members in another order
    front.write_text("\n".join(lines) + "\n")
    result = runner.invoke(
        app, ["reproduce", str(log), str(ini), "--db", str(tmp_path / "r.db"), "--json"]
    )
    assert result.exit_code == 1
    report = json.loads(result.stdout)
    assert report["first_difference"] == {
        **report["first_difference"],
        "generation": generation,
        "what": "Pareto front",
    }


def test_unsupported_configurations_are_one_line(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=5, generations=3)
    ini.write_text(ini.read_text().replace("cluneSimplifiedMorphologyControlIndividuals", "afpo"))
    result = runner.invoke(app, ["reproduce", str(log), str(ini), "--db", str(tmp_path / "x")])
    assert result.exit_code == 2 and "evoplat replays the Arrowbot server" in result.stderr
    bad = tmp_path / "bad.log"
    bad.write_text("0 -1.0 3 1 2 x\n")
    result = runner.invoke(app, ["reproduce", str(bad), str(ini), "--db", str(tmp_path / "x")])
    assert result.exit_code == 2 and "line 1" in result.stderr


def test_files_are_read_as_the_original_wrote_them(tmp_path: Path) -> None:
    log, ini = emulate(tmp_path, seed=46900213, generations=2)
    parsed = read_best_log(log)
    assert parsed.seed == 46900213 and len(parsed.lines) == 3
    assert parsed.individual_params["compositeClass0"] == "integerVectorSymmetricRangeMutations"
    assert read_ini(ini)["evolParams"]["logBestIndividual"] == "yes"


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

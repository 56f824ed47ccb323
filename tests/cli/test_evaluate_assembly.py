"""``evoplat evaluate assembly``: controllers as JSON lines in, fitness components out."""

from __future__ import annotations

import json
from pathlib import Path

from conftest import write_job
from console_script import cli

EMPTY = {
    "tau": [1.0] * 12,
    "alpha": [1.0] * 12,
    "initial": [-1.0] * 12,
    "sensor_hidden": [],
    "hidden_hidden": [],
    "hidden_motor": [],
}
METRICS = [
    "f_p",
    "f_p_ungated",
    "f_l",
    "f_x",
    "f_a",
    "f_f",
    "f_c",
    "v_max",
    "ep_final",
    "ep_min",
    "connections",
]


def test_evaluate_assembly_reads_json_lines() -> None:
    wired = dict(EMPTY, hidden_motor=[[6, 4, 1.0], [6, 5, 1.0]])
    lines = [
        {"controller": EMPTY},
        EMPTY,  # the bare controller object
        {"coefficients": [1, 2, 0.5, 1, 1], "controller": wired},  # the spec's form
    ]
    code, out, err = cli(
        "evaluate",
        "assembly",
        "--set",
        "steps=20",
        input="\n".join(json.dumps(g) for g in lines) + "\n\n",
    )
    assert code == 0, err
    first, second, third = (json.loads(line) for line in out.strip().splitlines())
    assert list(first) == METRICS
    assert first == second
    # Nothing moves the parts in 1 s: E_p stays at E_p(0) = 375, so F_P = 0.
    assert first["ep_final"] == first["ep_min"] == 375.0 and first["f_p"] == 0.0
    assert first["connections"] == 0.0 and third["connections"] == 2.0
    assert first["f_a"] == 0.0 and first["v_max"] == 0.0 and first["f_c"] == 1.0


def test_evaluate_assembly_bad_input_is_one_line() -> None:
    code, _, err = cli("evaluate", "assembly", input=json.dumps({"controller": {}}) + "\n")
    assert (
        code == 2
        and err.startswith("error: stdin line 1: assembly genome")
        and err.count("\n") == 1
    )
    bad_tau = dict(EMPTY, tau=[0.0] * 12)
    code, _, err = cli("evaluate", "assembly", input=json.dumps(bad_tau) + "\n")
    assert code == 2 and "stdin line 1" in err and "tau" in err
    code, _, err = cli("evaluate", "assembly", "--set", "steps=0", input="")
    assert code == 2 and "steps" in err
    code, _, err = cli("evaluate", "assembly", "--set", "adhesion_test=glue", input="")
    assert code == 2 and "adhesion_test" in err


def test_a_recorded_genome_evaluates_to_its_recorded_metrics(tmp_path: Path) -> None:
    job = write_job(
        tmp_path,
        """
        [experiment]
        name = "tiny"
        seed = 11
        generations = 1

        [family]
        name = "assembly"
        steps = 20

        [algorithm]
        name = "stochastic-pareto"
        population = 4
        objectives = ["f_p", "connections"]
        """,
    )
    db = str(tmp_path / "runs.db")
    code, _, err = cli("run", str(job), "--db", db, "--inline", "--quiet")
    assert code == 0, err
    code, out, err = cli("show", "1", "--db", db, "--json")
    assert code == 0, err
    best = json.loads(out)["best_genome"]
    code, out, err = cli(
        "evaluate", "assembly", "--set", "steps=20", input=json.dumps(best["genome"]) + "\n"
    )
    assert code == 0, err
    assert json.loads(out) == best["metrics"]

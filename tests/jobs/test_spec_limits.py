"""Upper bounds (docs/job-files.md#limits): a job above a limit is refused with one line naming
the key - written in the file or given with ``--set`` - before anything is expanded, and every
job in jobs/ is well within them."""

from __future__ import annotations

from pathlib import Path

import pytest

from evoplat.algorithms import MAX_POPULATION
from evoplat.errors import JobFileError
from evoplat.jobs import (
    MAX_GENERATIONS,
    MAX_GRID_POINTS,
    MAX_REPLICATES,
    MAX_RUNS,
    expand,
    load_job,
    parse_job,
)
from evoplat_workers import arrowbot, assembly, grn

from conftest import ROOT

ARROWBOT = """
[experiment]
name = "limits"
replicates = 1
generations = 2

[family]
name = "arrowbot"

[algorithm]
name = "stochastic-pareto"
population = 6
"""

GRN = ARROWBOT.replace('"arrowbot"', '"grn"')
ASSEMBLY = ARROWBOT.replace('"arrowbot"', '"assembly"').replace(
    '"stochastic-pareto"', '"scaffolding-lineages"'
)
AGE = ARROWBOT.replace('"stochastic-pareto"', '"age-pareto"')


SWEEPABLE = [
    "family.p_morphology",
    "family.p_modify",
    "family.p_insert",
    "family.p_delete",
    "family.insert_delete_ratio",
    "family.time_span",
    "family.dt",
    "algorithm.p_cc",
]


def _sweep(axes: int, values: int) -> str:
    """``axes`` sweep keys of ``values`` distinct values each."""
    row = ", ".join(str(i / values) for i in range(values))
    return "\n[sweep]\n" + "".join(f'"{k}" = [{row}]\n' for k in SWEEPABLE[:axes])


def test_a_sweep_above_the_grid_point_limit_is_refused_without_expanding_it() -> None:
    # 8 axes of 100 values: 10^16 grid points, which could never be made one by one - the
    # refusal comes from the product of the lengths.
    with pytest.raises(JobFileError) as info:
        parse_job(ARROWBOT + _sweep(8, 100), "big.toml")
    message = str(info.value)
    assert message.startswith("big.toml: sweep: 10000000000000000 grid points"), message
    assert f"more than the limit of {MAX_GRID_POINTS}" in message
    assert "\n" not in message


def test_the_issue_sweep_of_five_axes_of_forty_values_is_refused() -> None:
    with pytest.raises(JobFileError, match=r"sweep: 102400000 grid points \(40 x 40 x 40 x 40"):
        parse_job(ARROWBOT + _sweep(5, 40), "big.toml")


# (id, job, key (in the file, or with --set), a value above the limit, the value at the limit)
CASES: list[tuple[str, str, str, str, str]] = [
    ("replicates", ARROWBOT, "experiment.replicates", f"{MAX_REPLICATES + 1}", f"{MAX_REPLICATES}"),
    (
        "generations",
        ARROWBOT,
        "experiment.generations",
        f"{MAX_GENERATIONS + 1}",
        f"{MAX_GENERATIONS}",
    ),
    (
        "generations as a sweep value",
        ARROWBOT,
        "sweep.experiment.generations",
        f"[2, {MAX_GENERATIONS + 1}]",
        f"[2, {MAX_GENERATIONS}]",
    ),
    ("population", ARROWBOT, "algorithm.population", "1000000000000", f"{MAX_POPULATION}"),
    ("age-pareto population", AGE, "algorithm.population", "10001", f"{MAX_POPULATION}"),
    (
        "scaffolding-lineages population",
        ASSEMBLY,
        "algorithm.population",
        f"{MAX_POPULATION + 1}",
        f"{MAX_POPULATION}",
    ),
    (
        "population as a sweep value",
        ARROWBOT,
        "sweep.algorithm.population",
        f"[6, {MAX_POPULATION + 1}]",
        f"[6, {MAX_POPULATION}]",
    ),
    (
        "arrowbot N",
        ARROWBOT,
        "family.segments",
        f"{arrowbot.MAX_SEGMENTS + 1}",
        f"{arrowbot.MAX_SEGMENTS}",
    ),
    # dt = 0.1: time_span / dt RK4 steps
    ("arrowbot RK4 steps", ARROWBOT, "family.time_span", "1e300", f"{arrowbot.MAX_STEPS / 10}"),
    ("grn N", GRN, "family.size", f"{grn.MAX_GENES + 1}", f"{grn.MAX_GENES}"),
    ("grn steps", GRN, "family.steps", f"{grn.MAX_STEPS + 1}", f"{grn.MAX_STEPS}"),
    (
        "assembly steps",
        ASSEMBLY,
        "family.steps",
        f"{assembly.MAX_STEPS + 1}",
        f"{assembly.MAX_STEPS}",
    ),
    (
        "assembly substeps",
        ASSEMBLY,
        "family.substeps",
        f"{assembly.MAX_SUBSTEPS + 1}",
        f"{assembly.MAX_SUBSTEPS}",
    ),
]


def _written(job: str, key: str, value: str) -> str:
    """``job`` with ``key = value`` written into its table."""
    table, _, rest = key.partition(".")
    if table == "sweep":
        return job + f'\n[sweep]\n"{rest}" = {value}\n'
    header = f"[{table}]\n"
    lines = [line for line in job.splitlines() if not line.startswith(f"{rest} =")]
    return ("\n".join(lines) + "\n").replace(header, f"{header}{rest} = {value}\n", 1)


@pytest.mark.parametrize("how", ["file", "--set"])
@pytest.mark.parametrize("job, key, above, at", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_limit_is_refused_in_one_line_naming_the_key(
    how: str, job: str, key: str, above: str, at: str
) -> None:
    def parse(value: str) -> None:
        if how == "file":
            parse_job(_written(job, key, value), "job.toml")
        else:
            parse_job(job, "job.toml", [f"{key}={value}"])

    with pytest.raises(JobFileError) as info:
        parse(above)
    message = str(info.value)
    assert message.startswith(f"job.toml: {key}: "), message
    assert "\n" not in message
    parse(at)  # the limit itself is allowed


def test_the_run_limit_counts_grid_points_times_replicates() -> None:
    eleven = ", ".join(str(i / 10) for i in range(11))
    job = ARROWBOT + f'\n[sweep]\n"family.p_morphology" = [{eleven}]\n'
    with pytest.raises(JobFileError) as info:
        parse_job(job, "job.toml", [f"experiment.replicates={MAX_REPLICATES}"])
    message = str(info.value)
    assert message.startswith("job.toml: experiment.replicates: 11 grid points x 100000 runs")
    assert f"= {11 * MAX_REPLICATES} runs, more than the limit of {MAX_RUNS}" in message
    parse_job(job, "job.toml", [f"experiment.replicates={MAX_RUNS // 11}"])


def test_explicit_seeds_count_as_replicates() -> None:
    seeds = "[" + ", ".join(str(i) for i in range(MAX_REPLICATES + 1)) + "]"
    with pytest.raises(JobFileError, match=r"^job\.toml: experiment\.seeds: 100001 seeds, more"):
        parse_job(ARROWBOT, "job.toml", [f"experiment.seeds={seeds}"])
    many = "[" + ", ".join(str(i) for i in range(MAX_RUNS // 20 + 1)) + "]"
    sweep = ", ".join(str(i / 20) for i in range(21))
    with pytest.raises(JobFileError, match=r"^job\.toml: experiment\.seeds: 21 grid points x"):
        parse_job(
            ARROWBOT + f'\n[sweep]\n"family.p_morphology" = [{sweep}]\n',
            "job.toml",
            [f"experiment.seeds={many}"],
        )


@pytest.mark.parametrize("path", sorted((ROOT / "jobs").glob("*.toml")), ids=lambda p: Path(p).name)
def test_every_job_in_jobs_is_well_within_the_limits(path: Path) -> None:
    spec = load_job(path)
    runs = expand(spec)
    points = len({run.point_index for run in runs})
    assert points * 10 <= MAX_GRID_POINTS
    assert len(runs) * 10 <= MAX_RUNS
    assert spec.experiment["generations"] * 10 <= MAX_GENERATIONS
    assert spec.algorithm.get("population", 100) * 10 <= MAX_POPULATION

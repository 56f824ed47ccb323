"""Job files the tests share (the CLI and store tests write them to a temporary folder)."""

from __future__ import annotations

from typing import Any

P_MORPHOLOGY = {"family.p_morphology": [0.0, 0.2]}
"""The sweep of most Arrowbot jobs here: two points, without and with morphology mutations."""


def arrowbot_job(
    name: str,
    *,
    seed: int,
    replicates: int,
    generations: int,
    population: int,
    sweep: dict[str, list[float]] | None = None,
    task_seconds: float | None = None,
    unit: str | None = None,
) -> str:
    """A job file for Arrowbot (3 segments) under stochastic-pareto: the ``[sweep]`` table
    when ``sweep`` is given, and ``[execution]`` ``task_seconds`` and ``unit`` when given."""
    family = 'name = "arrowbot"\nsegments = 3'
    return _job(name, seed, replicates, generations, family, population, sweep, task_seconds, unit)


STEPS = {"family.step": [0.1, 0.2]}
"""The sweep of the synthetic jobs here: two points."""


def synthetic_job(
    name: str,
    *,
    seed: int,
    replicates: int,
    generations: int,
    cost: float,
    population: int = 10,
    task_seconds: float | None = None,
) -> str:
    """A job file for the synthetic family under stochastic-pareto, the two points of
    :data:`STEPS`: each genome's evaluation sleeps ``cost`` seconds, so a run takes the same
    time however busy the machine is, for the tests that must stop, kill or read something
    while it still runs."""
    family = f'name = "synthetic"\ncost = {cost}'
    return _job(name, seed, replicates, generations, family, population, STEPS, task_seconds)


def _job(
    name: str,
    seed: int,
    replicates: int,
    generations: int,
    family: str,
    population: int,
    sweep: dict[str, list[float]] | None,
    task_seconds: float | None,
    unit: str | None = None,
) -> str:
    text = f"""
[experiment]
name = "{name}"
seed = {seed}
replicates = {replicates}
generations = {generations}

[family]
{family}

[algorithm]
name = "stochastic-pareto"
population = {population}
"""
    if sweep:
        text += "\n[sweep]\n" + "".join(f'"{key}" = {values}\n' for key, values in sweep.items())
    execution = []
    if unit is not None:
        execution.append(f'unit = "{unit}"')
    if task_seconds is not None:
        execution.append(f"task_seconds = {task_seconds}")
    if execution:
        text += "\n[execution]\n" + "".join(f"{line}\n" for line in execution)
    return text


def tiny_job(
    name: str = "tiny", population: int = 6, replicates: int = 2, generations: int = 2
) -> str:
    """A valid Arrowbot job that runs in about a second (by default 2 replicates x 2
    generations)."""
    return arrowbot_job(
        name, seed=3, replicates=replicates, generations=generations, population=population
    )


TINY_JOB = tiny_job()


def assembly_job(name: str, generations: int, population: int = 4) -> str:
    """A tiny assembly job (age-pareto, seed 5), for the tests that replay its genomes."""
    return f"""
[experiment]
name = "{name}"
seed = 5
generations = {generations}

[family]
name = "assembly"

[algorithm]
name = "age-pareto"
population = {population}
"""


def long_job(
    name: str,
    seed: int,
    generations: int,
    replicates: int = 2,
    *,
    sweep: bool = True,
    task_seconds: float | None = None,
    unit: str | None = None,
) -> str:
    """An Arrowbot job that keeps its drivers busy for a long time (population 30, hundreds of
    generations), for the tests that kill, stop, cut or skew something while it runs: by
    default the two points of :data:`P_MORPHOLOGY`, ``replicates`` runs each."""
    return arrowbot_job(
        name,
        seed=seed,
        replicates=replicates,
        generations=generations,
        population=30,
        sweep=P_MORPHOLOGY if sweep else None,
        task_seconds=task_seconds,
        unit=unit,
    )


def run_params(name: str = "e") -> dict[str, Any]:
    """One run's parameters in an Arrowbot experiment named ``name``, as the store keeps them,
    for the store tests that make experiments without a job file."""
    return {
        "experiment": {"name": name, "generations": 3, "rng": "default"},
        "family": {"name": "arrowbot", "segments": 2},
        "algorithm": {"name": "stochastic-pareto", "population": 3},
    }

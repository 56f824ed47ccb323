"""Job files the tests share (the CLI and store tests write them to a temporary folder)."""

from __future__ import annotations


def tiny_job(name: str = "tiny", population: int = 6) -> str:
    """A valid Arrowbot job that runs in about a second: 2 replicates x 2 generations."""
    return f"""
[experiment]
name = "{name}"
seed = 3
replicates = 2
generations = 2

[family]
name = "arrowbot"
segments = 3

[algorithm]
name = "stochastic-pareto"
population = {population}
"""


TINY_JOB = tiny_job()

"""The cost probe: a sample of ever larger batches, made only as far as needed, within about
PROBE_SECONDS, and abandoned at once when the submitter's stop flag is set; the inline executor
never runs, and never finishes, a ticket whose stop flag is set."""

from __future__ import annotations

from pathlib import Path

import pytest

from evoplat.execution import InlineExecutor, Probe, Ticket, probe_cost
from evoplat.execution._work import Stopped
from evoplat.families import load_family

from stubs import EVALUATING


def batches(mark: Path) -> list[int]:
    return [int(line) for line in mark.read_text().splitlines()] if mark.exists() else []


def test_a_cheap_population_is_measured_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mark = tmp_path / "evaluating"
    monkeypatch.setenv(EVALUATING, str(mark))
    params = load_family("slow").resolve({"fail_on": -(10**6)})
    assert probe_cost("slow", params, 50) >= 0.0
    assert batches(mark) == [2, 1, 2, 4, 8, 16, 32, 50]  # warm-up, then up to the population


def test_a_costly_population_is_measured_on_a_sample_and_scaled(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mark = tmp_path / "evaluating"
    monkeypatch.setenv(EVALUATING, str(mark))
    params = load_family("slow").resolve({"fail_on": -(10**6), "seconds_per_genome": 0.01})
    seconds = probe_cost("slow", params, 10**6)
    sizes = batches(mark)
    assert max(sizes) < 1000  # a sample, not a generation of a million genomes
    assert seconds >= 0.01 * 10**6  # the sample's time scaled to the whole population


def test_a_probe_whose_stop_flag_is_set_is_abandoned(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mark = tmp_path / "evaluating"
    monkeypatch.setenv(EVALUATING, str(mark))
    params = load_family("slow").resolve({"fail_on": -(10**6), "seconds_per_genome": 0.001})
    with pytest.raises(Stopped):
        probe_cost("slow", params, 10**4, stop=lambda: len(batches(mark)) >= 3)
    assert len(batches(mark)) == 3

    executor = InlineExecutor()
    flag = {"stop": False}
    ticket = Ticket(
        Probe("slow", params, 10**4), stop=lambda: flag["stop"] or len(batches(mark)) >= 5
    )
    executor.submit(ticket)
    assert executor.wait([ticket], timeout=0) == []  # abandoned half-way: never done
    executor.cancel([ticket])
    flag["stop"] = True
    later = Ticket(Probe("slow", params, 10), stop=lambda: flag["stop"])
    executor.submit(later)
    assert executor.wait([later], timeout=0) == []  # never started
    assert len(batches(mark)) == 5

"""The per-process evaluation memo: same results, fewer simulations."""

from __future__ import annotations

from pathlib import Path

from evoplat.driver import Driver, submit
from evoplat.execution import InlineExecutor
from evoplat.execution._cache import EvaluationCache
from evoplat.execution._guard import GenomeFailure
from evoplat.jobs import load_job
from evoplat.store import open_store

from dbdump import assert_same_results


def test_misses_are_evaluated_once_each_and_hits_are_reused() -> None:
    cache = EvaluationCache(max_entries=100)
    calls: list[list[str]] = []

    def run(genomes: list[str]) -> tuple[list[dict[str, float]], list[GenomeFailure]]:
        calls.append(list(genomes))
        return [{"x": float(len(g))} for g in genomes], []

    data = [b"a", b"bb", b"a", b"ccc"]
    first, failures = cache.evaluate("k", data, ["a", "bb", "a", "ccc"], run)
    assert [m["x"] for m in first] == [1, 2, 1, 3] and failures == []
    assert calls == [["a", "bb", "ccc"]] and cache.misses == 3 and cache.hits == 1
    second, _ = cache.evaluate("k", [b"bb", b"dddd"], ["bb", "dddd"], run)
    assert [m["x"] for m in second] == [2, 4] and calls[-1] == ["dddd"]
    other_key, _ = cache.evaluate("other", [b"bb"], ["bb"], run)
    assert other_key[0]["x"] == 2 and calls[-1] == ["bb"]


def test_a_genome_with_a_failed_attempt_is_not_remembered() -> None:
    cache = EvaluationCache(max_entries=100)

    def run(genomes: list[str]) -> tuple[list[dict[str, float]], list[GenomeFailure]]:
        failed = [GenomeFailure(i, 1, "w", "E") for i, g in enumerate(genomes) if g == "bad"]
        return [{"x": 1.0} for _ in genomes], failed

    # Positions of failures are those of the whole batch (the first copy of a genome).
    _, failures = cache.evaluate("k", [b"ok", b"bad", b"bad"], ["ok", "bad", "bad"], run)
    assert [f.position for f in failures] == [1]
    assert ("k", b"ok") in cache._entries and ("k", b"bad") not in cache._entries


def test_it_stays_bounded() -> None:
    cache = EvaluationCache(max_entries=10)
    for i in range(50):
        cache.evaluate("k", [str(i).encode()], [i], lambda gs: ([{"x": 1.0} for _ in gs], []))
    assert len(cache._entries) <= 10


def test_runs_with_and_without_the_memo_record_the_same(tmp_path: Path, small_job: Path) -> None:
    urls = []
    for cache in ("true", "false"):
        url = f"sqlite:///{tmp_path / f'{cache}.db'}"
        store = open_store(url)
        exp, _ = submit(store, load_job(small_job, [f"execution.cache={cache}"]))
        summary = Driver(store, InlineExecutor()).work(experiment_id=exp.id)
        store.close()
        if cache == "true":
            assert summary.cache_hits > 0
        else:
            assert summary.cache_hits == 0 and summary.evaluations == summary.genomes
        urls.append(url)
    assert_same_results(*urls)

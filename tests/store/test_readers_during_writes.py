"""Guarantee 6, readers during writes: ``evoplat status``, ``evoplat export`` and the analysis
API work on a database that a real ``evoplat run`` is writing to (SQLite and Postgres), without
errors and without ever showing half of a generation.

While one driver process (``evoplat run --inline``) writes an experiment of 22 runs (more than
the export's chunk of 20 runs), four readers read it over and over:

* ``evoplat status --json`` (a subprocess);
* ``evoplat export``, as Parquet and as CSV in turn (a subprocess), read back with pandas;
* the analysis functions in this process, all of them on one pinned snapshot of an open store,
  so that what they return can be checked against each other;
* the analysis functions as a user calls them, with the database URL: every call is its own
  snapshot, so each frame is checked on its own and against the calls made before it.

The writer's family is ``synthetic``: its evaluations sleep, so it keeps writing a generation
every few tenths of a second however busy the machine is, and it has far more generations than
it gets through. Once every reader has made its reads, and the database has moved on from what
each of them last saw (so every one of those reads was made mid-write), the writer is stopped
with SIGTERM (as a user stops a driver; its runs become ``interrupted``), and every reader reads
once more. Every read must succeed and be whole: for every generation row seen, the population
and front members and the best genome exist among the genomes read with it; no genome is seen
whose generation is not; generations are numbered 0, 1, ... without gaps and the run's
``generation`` is the last of them; sizes match the member lists; nothing a read saw is
missing in a later read of the same reader; and after the writer has stopped all readers see
the same thing.

``test_readers_of_a_partly_worked_experiment`` makes exactly the state that a reader meets in
a sweep bigger than the driver's share: some chunks of 20 runs with generations, some without.
"""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner

import evoplat.analysis as ea
from evoplat.cli import app
from evoplat.driver import Driver, Owner, submit
from evoplat.errors import EvoplatError
from evoplat.execution import InlineExecutor
from evoplat.jobs import load_job
from evoplat.store import SqlStore, StoreReader, open_store, resolve_url

from conftest import write_job
from sample_jobs import P_MORPHOLOGY, arrowbot_job, synthetic_job
from waiting import wait_until

pytestmark = pytest.mark.slow

EXPERIMENT = "readers"
RUNS = 2 * 11  # more than the export's 20 runs per chunk
GENERATIONS = 100_000
"""More than the writer gets through (about one generation a second per run: a day): it is
stopped when the readers are done."""

JOB = arrowbot_job(
    EXPERIMENT, seed=11, replicates=11, generations=GENERATIONS, population=10, sweep=P_MORPHOLOGY
)

# 40 ms a run's generation, slept: the same pace on a busy machine; segments of a few
# generations: many writes while the readers read.
WRITER_JOB = synthetic_job(
    EXPERIMENT, seed=11, replicates=11, generations=GENERATIONS, cost=0.004, task_seconds=0.2
)

MIN_READS = 3  # each reader reads the database mid-write at least this often
STATUS_ORDER = {"queued": 0, "running": 1, "interrupted": 2, "finished": 3}
TABLES = ("runs", "generations", "genomes", "population", "fronts", "lineages")

Progress = dict[int, tuple[int, ...]]
"""Per run: (last generation seen or -1, status rank[, genomes seen])."""


# -- what a read saw, and the checks -------------------------------------------------------------


@dataclass
class Seen:
    """One read of the experiment: the export's tables as frames (``lineages`` is empty for
    this experiment's algorithm)."""

    runs: pd.DataFrame
    generations: pd.DataFrame
    genomes: pd.DataFrame
    population: pd.DataFrame
    fronts: pd.DataFrame
    lineages: pd.DataFrame | None = None
    generations_per_run: int = GENERATIONS
    one_snapshot: bool = True  # False: each frame read on its own (checked as it is read)

    def progress(self) -> Progress:
        genomes = self.genomes.groupby("run_id").size()
        return {
            int(r.run_id): (
                -1 if pd.isna(r.generation) else int(r.generation),
                STATUS_ORDER[r.status],
                int(genomes.get(r.run_id, 0)),
            )
            for r in self.runs.itertuples()
        }


def _pairs(frame: pd.DataFrame, column: str) -> set[tuple[int, int]]:
    return {(int(a), int(b)) for a, b in zip(frame["run_id"], frame[column], strict=True)}


def check_whole(seen: Seen, what: str) -> None:
    """Everything in ``seen`` (one snapshot) fits together: no half-written generation."""
    runs, gens, genomes = seen.runs, seen.generations, seen.genomes
    pop, fronts = seen.population, seen.fronts
    assert sorted(runs["run_id"]) == list(range(1, RUNS + 1)), what
    assert set(runs["status"]) <= set(STATUS_ORDER), (what, set(runs["status"]))

    # Generations: 0, 1, ..., runs.generation for every run; none for a run not started.
    last = {}
    for r in runs.itertuples():
        numbers = sorted(int(g) for g in gens.loc[gens["run_id"] == r.run_id, "generation"])
        assert numbers == list(range(len(numbers))), (what, r.run_id, "gap", numbers[:5])
        recorded = None if pd.isna(r.generation) else int(r.generation)
        assert recorded == (len(numbers) - 1 if numbers else None), (what, r.run_id, recorded)
        if r.status == "finished":
            assert recorded == seen.generations_per_run, (what, r.run_id)
        last[int(r.run_id)] = -1 if recorded is None else recorded
    assert (gens.loc[gens["generation"] == 0, "children"] == 0).all(), what

    # Genomes: each once, born in a generation that is seen, its parent seen too.
    genome_ids = _pairs(genomes, "genome_id")
    assert len(genome_ids) == len(genomes), (what, "duplicate genomes")
    born_late = genomes[genomes["birth_generation"] > genomes["run_id"].map(last)]
    assert born_late.empty, (what, "genomes of a generation not seen", born_late.head(3))
    parents = genomes[genomes["parent_id"].notna()].astype({"parent_id": "int64"})
    missing_parents = _pairs(parents, "parent_id") - genome_ids
    assert not missing_parents, (what, "parents not seen", sorted(missing_parents)[:5])

    # Population and front: one complete list per generation seen, sized as the generation
    # row says, every member (and the best genome) among the genomes seen.
    sizes = gens.set_index(["run_id", "generation"])
    for name, members, size_column in (
        ("population", pop, "population_size"),
        ("fronts", fronts, "front_size"),
    ):
        counts = members.groupby(["run_id", "generation"]).size()
        wanted = {key: int(n) for key, n in sizes[size_column].items() if n > 0}
        assert counts.to_dict() == wanted, (what, name, "member counts are not the sizes")
        positions = members.groupby(["run_id", "generation"])["position"]
        assert (positions.min() == 0).all(), (what, name)
        assert (positions.max() + 1 == counts).all(), (what, name)
        assert (positions.nunique() == counts).all(), (what, name)
        not_seen = _pairs(members, "genome_id") - genome_ids
        assert not not_seen, (what, name, "members not among the genomes", sorted(not_seen)[:5])
    assert _pairs(gens, "best_genome_id") <= genome_ids, (what, "best genome not seen")
    assert int(pop["in_front"].astype(bool).sum()) == len(fronts), (what, "in_front")
    placed = fronts.merge(
        pop,
        left_on=["run_id", "generation", "population_position"],
        right_on=["run_id", "generation", "position"],
        suffixes=("", "_pop"),
    )
    assert len(placed) == len(fronts), (what, "front member not in the population")
    assert (placed["genome_id"] == placed["genome_id_pop"]).all(), what
    assert placed["in_front"].astype(bool).all(), what


def check_status(rows: list[dict[str, Any]], what: str, generations: int = GENERATIONS) -> Progress:
    """``evoplat status --json`` of the experiment: every run, and a summary for every run
    with a recorded generation (it comes from that generation's row, which must exist)."""
    assert sorted(r["run_id"] for r in rows) == list(range(1, RUNS + 1)), what
    progress = {}
    for r in rows:
        assert r["status"] in STATUS_ORDER, (what, r)
        assert r["error"] is None, (what, r)
        if r["generation"] is None:
            assert r["best_error"] is None, (what, r)
        else:
            assert isinstance(r["best_error"], float), (what, "no summary", r)
        if r["status"] == "finished":
            assert r["generation"] == generations, (what, r)
        generation = -1 if r["generation"] is None else r["generation"]
        progress[r["run_id"]] = (generation, STATUS_ORDER[r["status"]])
    return progress


def check_forward(before: Progress | None, now: Progress, what: str) -> None:
    """Nothing one read saw is gone in a later one: per run, generations, status, genomes."""
    if before is None:
        return
    for run_id, counts in now.items():
        old = before[run_id]
        assert all(n >= o for n, o in zip(counts, old, strict=True)), (what, run_id, old, counts)


# -- the readers ---------------------------------------------------------------------------------


@dataclass
class Reader:
    name: str
    read: Callable[[], Seen | list[dict[str, Any]]]
    reads: int  # how many reads to make while the writer writes
    seen: list[Progress] = field(default_factory=list)
    seconds: float = 0.0

    def once(self) -> None:
        """One read, checked: whole, and nothing of the previous read gone."""
        what = f"{self.name}, read {len(self.seen) + 1}"
        start = time.perf_counter()
        result = self.read()
        self.seconds += time.perf_counter() - start
        if isinstance(result, Seen):
            if result.one_snapshot:
                check_whole(result, what)
            progress = result.progress()
        else:
            progress = check_status(result, what)
        check_forward(self.seen[-1] if self.seen else None, progress, what)
        self.seen.append(progress)

    def mid_write(self, final: Progress) -> int:
        """How many reads saw the database before it reached its final state."""
        return sum(1 for p in self.seen if _generations(p) != _generations(final))


def _generations(progress: Progress) -> dict[int, int]:
    return {run_id: p[0] for run_id, p in progress.items()}


Cli = Callable[..., str]
"""Runs ``evoplat ARGS...``, asserts it exited with 0, returns its standard output."""


def cli_process(evoplat_bin: str) -> Cli:
    """The real command, in a process of its own."""

    def run(*args: str) -> str:
        proc = subprocess.run(
            [evoplat_bin, *args], capture_output=True, text=True, timeout=180, check=False
        )
        assert proc.returncode == 0, f"evoplat {args[0]} exited {proc.returncode}: {proc.stderr}"
        return proc.stdout

    return run


def cli_in_process(*args: str) -> str:
    """The same command in this process (for the tests that need no concurrent reader)."""
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == 0, f"evoplat {args[0]} exited {result.exit_code}: {result.output}"
    return result.stdout


def status_reader(cli: Cli, url: str) -> Callable[[], list[dict[str, Any]]]:
    def read() -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = json.loads(
            cli("status", "--json", "--db", url, "--experiment", EXPERIMENT)
        )
        return rows

    return read


def export_reader(cli: Cli, url: str, out_dir: Path) -> Callable[[], Seen]:
    """``evoplat export``, as Parquet and as CSV in turn."""
    formats = iter(("parquet", "csv") * 10_000)

    def read() -> Seen:
        fmt = next(formats)
        return export(cli, url, out_dir / fmt, fmt)

    return read


def export(cli: Cli, url: str, out_dir: Path, fmt: str, **extra: Any) -> Seen:
    """``evoplat export`` into ``out_dir`` (replacing what an earlier export left), read back."""
    stdout = cli("export", EXPERIMENT, "--out", str(out_dir), "--db", url, "--format", fmt)
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(f"{t}.{fmt}" for t in TABLES)
    load = pd.read_parquet if fmt == "parquet" else pd.read_csv
    frames = {t: load(out_dir / f"{t}.{fmt}") for t in TABLES}
    for table, frame in frames.items():
        assert f"  {table}.{fmt}: {len(frame)} rows" in stdout, (fmt, table, stdout)
    return Seen(**frames, **extra)


class PinnedStore(SqlStore):
    """A store whose :meth:`snapshot` hands every caller the same open snapshot while
    :meth:`pinned` is active: the analysis functions called with it all read one state."""

    _reader: StoreReader | None = None

    @contextmanager
    def pinned(self) -> Iterator[None]:
        with SqlStore.snapshot(self) as reader:
            self._reader = reader
            try:
                yield
            finally:
                self._reader = None

    def snapshot(self) -> AbstractContextManager[StoreReader]:  # type: ignore[override]
        if self._reader is not None:
            return nullcontext(self._reader)
        return SqlStore.snapshot(self)


def analysis_pinned_reader(store: PinnedStore, **extra: Any) -> Callable[[], Seen]:
    """Every frame function on one snapshot (genomes decoded and not, in turn)."""
    decode = iter((True, False) * 10_000)

    def read() -> Seen:
        with store.pinned():
            result = Seen(
                runs=ea.runs_frame(store, EXPERIMENT),
                generations=ea.generations_frame(store, EXPERIMENT),
                genomes=ea.genomes_frame(store, EXPERIMENT, decode=next(decode)),
                population=ea.population_frame(store, EXPERIMENT),
                fronts=ea.fronts_frame(store, EXPERIMENT),
                **extra,
            )
            failures = ea.failures_frame(store, EXPERIMENT)
        assert failures.empty
        return result

    return read


def analysis_url_reader(url: str, **extra: Any) -> Callable[[], Seen]:
    """Each function as a user calls it: its own store, its own snapshot. Each frame is whole
    on its own, and, called in this order, every call sees at least what the earlier ones saw.
    """

    def read() -> Seen:
        what = "analysis by URL"
        early_genomes = ea.genomes_frame(url, EXPERIMENT, decode=False)
        early_runs = ea.runs_frame(url, EXPERIMENT)
        gens = ea.generations_frame(url, EXPERIMENT)
        pop = ea.population_frame(url, EXPERIMENT)
        fronts = ea.fronts_frame(url, EXPERIMENT)
        runs = ea.runs_frame(url, EXPERIMENT)
        genomes = ea.genomes_frame(url, EXPERIMENT)

        for frame in (gens, pop, fronts):
            for run_id, numbers in frame.groupby("run_id")["generation"]:
                seen = sorted(set(numbers))
                assert seen == list(range(len(seen))), (what, run_id, "gap")
        for frame in (early_genomes, genomes):
            parents = frame[frame["parent_id"].notna()].astype({"parent_id": "int64"})
            assert _pairs(parents, "parent_id") <= _pairs(frame, "genome_id"), what
        assert fronts["population_position"].notna().all(), what

        def at_most(low: pd.Series, high: pd.Series) -> bool:
            return bool((low <= high.reindex(low.index)).all())

        def last(frame: pd.DataFrame, column: str) -> pd.Series:
            return frame.groupby("run_id")[column].max()

        early_generation = early_runs.set_index("run_id")["generation"].dropna()
        assert at_most(last(early_genomes, "birth_generation"), last(gens, "generation")), what
        assert at_most(early_generation, last(gens, "generation")), what
        assert _pairs(gens, "generation") <= _pairs(pop, "generation"), what
        assert _pairs(pop, "generation") <= _pairs(fronts, "generation"), what
        assert at_most(last(fronts, "generation"), runs.set_index("run_id")["generation"]), what
        for members in (pop, fronts):
            assert _pairs(members, "genome_id") <= _pairs(genomes, "genome_id"), what
        assert _pairs(gens, "best_genome_id") <= _pairs(genomes, "genome_id"), what

        # The line of descent of run 1's best genome in its last generation seen.
        run1 = gens[gens["run_id"] == 1]
        if not run1.empty:
            best = int(run1.iloc[-1]["best_genome_id"])
            chain = ea.ancestry_frame(url, 1, best)
            assert int(chain.iloc[0]["genome_id"]) == best, what
            assert list(chain["parent_id"].iloc[:-1].astype(int)) == list(
                chain["genome_id"].iloc[1:]
            ), what
            assert pd.isna(chain.iloc[-1]["parent_id"]), what
            assert chain["birth_generation"].is_monotonic_decreasing, what
        return Seen(
            runs=runs,
            generations=gens,
            genomes=genomes,
            population=pop,
            fronts=fronts,
            one_snapshot=False,
            **extra,
        )

    return read


# -- the tests -----------------------------------------------------------------------------------


def experiment_exists(url: str) -> bool:
    """Whether ``evoplat run`` has created the experiment (before that, reads rightly fail: no
    database, no schema, no experiment)."""
    try:
        store = open_store(url, initialize=False)
    except EvoplatError:
        return False
    try:
        store.experiment(EXPERIMENT)
        return True
    except EvoplatError:
        return False
    finally:
        store.close()


def recorded_generations(url: str) -> dict[int, int]:
    """Per run, its last recorded generation (-1 for none), as a reader's progress has it."""
    store = open_store(url, initialize=False)
    try:
        return {r.id: -1 if r.generation is None else r.generation for r in store.runs()}
    finally:
        store.close()


def read_until(reader: Reader, stop: threading.Event, errors: list[str]) -> None:
    try:
        while len(reader.seen) < reader.reads and not stop.is_set() and not errors:
            reader.once()
    except BaseException as exc:  # reported by the test
        errors.append(f"{reader.name}: {type(exc).__name__}: {exc}")


def test_status_export_and_analysis_while_a_run_writes(
    db_url: str, evoplat_bin: str, tmp_path: Path
) -> None:
    log_path = tmp_path / "run.log"
    job = write_job(tmp_path, WRITER_JOB)
    store = PinnedStore(resolve_url(db_url))
    cli = cli_process(evoplat_bin)
    readers = [
        Reader("evoplat status --json", status_reader(cli, db_url), reads=MIN_READS),
        Reader("evoplat export", export_reader(cli, db_url, tmp_path / "out"), reads=MIN_READS),
        Reader("analysis on one pinned snapshot", analysis_pinned_reader(store), reads=MIN_READS),
        Reader("analysis by URL", analysis_url_reader(db_url), reads=MIN_READS),
    ]
    errors: list[str] = []
    stop = threading.Event()
    threads = [threading.Thread(target=read_until, args=(r, stop, errors)) for r in readers]
    with log_path.open("wb") as log:
        writer = subprocess.Popen(
            [evoplat_bin, "run", str(job), "--db", db_url, "--inline", "--quiet"],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    try:
        wait_until(
            lambda: experiment_exists(db_url),
            "evoplat run to create the experiment",
            processes=[writer],
            log=log_path,
        )
        started = time.monotonic()
        for t in threads:
            t.start()
        wait_until(
            lambda: errors or not any(t.is_alive() for t in threads),
            "every reader's reads while the run writes",
            processes=[writer],
            log=log_path,
        )
        stop.set()  # after an error: the readers finish the read they are in
        for t in threads:
            t.join(timeout=300)
        writing_seconds = time.monotonic() - started
        if not errors:
            # Every read so far saw less than the database will hold when the writer stops.
            wait_until(
                lambda: all(
                    recorded_generations(db_url) != _generations(r.seen[-1]) for r in readers
                ),
                "a generation written after every reader's last read",
                processes=[writer],
                log=log_path,
            )
        writer.send_signal(signal.SIGTERM)  # it stops cleanly: its runs become interrupted
        writer.wait(timeout=120)
        # Once more, on the database at rest: every reader must see the same.
        if not errors:
            for r in readers:
                r.reads = len(r.seen) + 1
            stop.clear()
            threads = [threading.Thread(target=read_until, args=(r, stop, errors)) for r in readers]
            for t in threads:
                t.start()
            for t in threads:
                t.join(timeout=300)
    finally:
        stop.set()
        if writer.poll() is None:
            writer.kill()
        writer.wait()
        store.close()
    assert not errors, "\n".join(errors)
    output = log_path.read_text(errors="replace")
    assert writer.returncode == 143, output  # stopped by SIGTERM, as asked
    final = readers[0].seen[-1]
    assert all(status >= STATUS_ORDER["interrupted"] for _, status in final.values()), final
    for r in readers:
        assert _generations(r.seen[-1]) == _generations(final), (r.name, "differs at rest")
    counts = ", ".join(
        f"{r.name} {r.mid_write(final)} of {len(r.seen)} ({r.seconds / len(r.seen):.1f} s each)"
        for r in readers
    )
    recorded = sum(g + 1 for g in _generations(final).values())
    print(f"\n{writing_seconds:.1f} s, {recorded} generations; mid-write reads: {counts}")
    for r in readers:  # every read but the one at rest was made mid-write, and enough of them
        assert r.mid_write(final) == len(r.seen) - 1 >= MIN_READS, counts


@pytest.mark.parametrize("worked", ["first-20", "last-2"])
def test_readers_of_a_partly_worked_experiment(db_url: str, tmp_path: Path, worked: str) -> None:
    """What readers meet during a sweep bigger than the driver's share, made exactly: the
    runs of one of the export's chunks (20 runs) have recorded generations, those of the other
    have none yet ("first-20": runs 1-20 finished, 21-22 queued; "last-2": runs 1-20 held by a
    live driver that has recorded nothing yet, 21-22 finished)."""
    generations = 3
    spec = load_job(write_job(tmp_path, JOB), [f"experiment.generations={generations}"])
    store = open_store(db_url)
    try:
        experiment, _ = submit(store, spec)
        driver = Driver(store, InlineExecutor())
        if worked == "first-20":
            summary = driver.work(experiment_id=experiment.id, max_runs=20)
            assert sorted(summary.finished) == list(range(1, 21))
        else:
            holder = str(Owner.this_process())
            held = store.claim_runs(holder, limit=20, lease_seconds=600)
            assert [r.id for r in held] == list(range(1, 21))
            summary = driver.work(experiment_id=experiment.id)
            assert sorted(summary.finished) == [21, 22]
    finally:
        store.close()

    rows = status_reader(cli_in_process, db_url)()
    progress = check_status(rows, "status", generations=generations)
    started = {run_id for run_id, (g, _) in progress.items() if g >= 0}
    assert started == (set(range(1, 21)) if worked == "first-20" else {21, 22})
    reads: dict[str, Callable[[], Seen]] = {
        f"export --format {fmt}": lambda fmt=fmt: export(
            cli_in_process, db_url, tmp_path / fmt, fmt, generations_per_run=generations
        )
        for fmt in ("parquet", "csv")
    }
    pinned = PinnedStore(resolve_url(db_url))
    try:
        reads["analysis on one pinned snapshot"] = analysis_pinned_reader(
            pinned, generations_per_run=generations
        )
        reads["analysis by URL"] = analysis_url_reader(db_url, generations_per_run=generations)
        for what, read in reads.items():
            seen = read()
            if seen.one_snapshot:
                check_whole(seen, what)
            assert set(seen.generations["run_id"]) == started, what
            assert set(seen.genomes["run_id"]) == started, what
            assert {"best_error", "mu_l1"} <= set(seen.generations.columns), what
            assert {"error", "connections", "genome"} <= set(seen.genomes.columns), what
            assert _generations(seen.progress()) == {k: v[0] for k, v in progress.items()}
    finally:
        pinned.close()

"""The driver's progress tells the truth: whole lines when stderr is not a terminal, runs
counted as finished only when they are, the best value per grid point, and a time left that
follows what each kind of run costs."""

from __future__ import annotations

import heapq
import io
import os
import re
import signal
import subprocess
from collections import deque
from pathlib import Path

import pytest
from rich.console import Console

from evoplat.cli._progress import DriverProgress
from evoplat.jobs import expand, parse_job
from evoplat.records import GenerationRecord, RunRecord

from conftest import write_job
from dbdump import recorded
from sample_jobs import long_job, tiny_job
from waiting import wait_until


def job(points: list[int] | None = None, replicates: int = 2, generations: int = 19) -> str:
    sweep = f'[sweep]\n"family.segments" = {points}\n' if points else ""
    return tiny_job("exp", replicates=replicates, generations=generations) + "\n" + sweep


def runs_of(text: str) -> list[RunRecord]:
    """The runs a job file makes, as the store would hand them to a driver (ids from 1)."""
    return [
        RunRecord(
            id=i,
            experiment_id=1,
            experiment="exp",
            point_index=new.point_index,
            replicate=new.replicate,
            seed=new.seed,
            params=new.params,
            point=new.point,
            status="running",
            generation=None,
            generations=new.generations,
            lease_owner="me",
            lease_expires_at=None,
            heartbeat_at=None,
            started_at=None,
            finished_at=None,
            error=None,
        )
        for i, new in enumerate(expand(parse_job(text)), start=1)
    ]


def generation(run_id: int, index: int, best: float = 0.0) -> GenerationRecord:
    return GenerationRecord(run_id, index, (), (), (), 0, {"best_error": best}, {})


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def plain(clock: Clock, interval: float = 10.0) -> tuple[DriverProgress, io.StringIO]:
    """A progress display writing plain lines (not a terminal) to a string."""
    text = io.StringIO()
    console = Console(file=text, force_terminal=False, width=80)
    progress = DriverProgress(console=console, clock=clock, interval=interval, ticking=False)
    return progress, text


# -- plain lines ------------------------------------------------------------------------------


def test_off_a_terminal_whole_lines_come_every_interval_and_once_at_the_end() -> None:
    clock = Clock()
    progress, text = plain(clock, interval=4.0)
    runs = runs_of(job([3, 5], generations=9))  # 4 runs of 10 generations, 1 s each
    with progress:
        progress.claimed(runs)
        for t in range(1, 11):
            clock.now = float(t)
            for run in runs:
                progress.recorded(generation(run.id, t - 1, -t - run.id), run.generations)
                if t == 10:
                    progress.finished(run.id, "finished")
        clock.now = 12.0
    assert text.getvalue().splitlines() == [
        "exp: 0/4 runs finished, 13/40 generations (32%), elapsed 0:00:04, about 0:00:06 left, "
        "best error: segments=3 -5, segments=5 -7",
        "exp: 0/4 runs finished, 29/40 generations (72%), elapsed 0:00:08, about 0:00:02 left, "
        "best error: segments=3 -9, segments=5 -11",
        "exp: 4/4 runs finished, 40/40 generations (100%), elapsed 0:00:12, "
        "best error: segments=3 -12, segments=5 -14",
    ]
    # Whole lines: rich would wrap them at the console's 80 columns.
    assert all(len(line) > 80 for line in text.getvalue().splitlines())


def test_lines_keep_coming_while_no_generation_is_recorded() -> None:
    clock = Clock()
    text = io.StringIO()
    console = Console(file=text, force_terminal=False)
    progress = DriverProgress(console=console, clock=clock, interval=1.0)
    (run,) = runs_of(job(replicates=1))
    with progress:
        progress.claimed([run])
        clock.now = 2.0
        wait_until(text.getvalue, "a progress line")
        assert text.getvalue().startswith("exp: 0/1 runs finished, 0/20 generations (0%)")


def test_a_job_without_a_sweep_says_best_error_plainly() -> None:
    clock = Clock()
    progress, text = plain(clock)
    (run,) = runs_of(job(replicates=1, generations=1))
    with progress:
        progress.claimed([run])
        clock.now = 1.0
        progress.recorded(generation(run.id, 0, -1.25), 1)
    assert text.getvalue().splitlines() == [
        "exp: 0/1 runs finished, 1/2 generations (50%), elapsed 0:00:01, about 0:00:01 left, "
        "best error -1.25"
    ]


def test_a_bad_interval_in_the_environment_is_warned_about_and_ignored(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    text = io.StringIO()
    monkeypatch.setenv("EVOPLAT_PROGRESS_SECONDS", "soon")
    DriverProgress(console=Console(file=text, force_terminal=False), ticking=False)
    assert text.getvalue() == (
        "warning: EVOPLAT_PROGRESS_SECONDS must be a positive number of seconds, not 'soon'; "
        "writing progress every 10 s\n"
    )


# -- runs finished ----------------------------------------------------------------------------


def test_after_a_stop_interrupted_runs_are_not_counted_as_finished() -> None:
    clock = Clock()
    progress, text = plain(clock)
    runs = runs_of(job([3, 5], replicates=3))
    with progress:
        progress.claimed(runs)
        clock.now = 1.0
        for run in runs:
            progress.recorded(generation(run.id, 0), run.generations)
        progress.finished(runs[0].id, "finished")
        progress.finished(runs[1].id, "failed")
        progress.finished(runs[2].id, "lost")
        assert progress.line("exp").startswith(
            "exp: 1/6 runs finished, 1 failed, 1 given up, 6/120 generations (5%)"
        )
        for run in runs[3:]:  # the driver's stop gives back what it holds
            progress.finished(run.id, "interrupted")
    (line,) = text.getvalue().splitlines()
    assert line == (
        "exp: 1/6 runs finished, 1 failed, 3 interrupted, 1 given up, 6/120 generations (5%), "
        "elapsed 0:00:01, best error: segments=3 0, segments=5 0"
    )


def test_a_run_taken_on_again_is_counted_once() -> None:
    clock = Clock()
    progress, _ = plain(clock)
    runs = runs_of(job(replicates=2))
    progress.claimed(runs)
    progress.recorded(generation(1, 0), 19)
    progress.finished(1, "lost")
    again = RunRecord(**{**runs[0].__dict__, "generation": 0})
    progress.claimed([again])
    assert progress.line("exp").startswith("exp: 0/2 runs finished, 1/40 generations (2%)")


# -- best per grid point ----------------------------------------------------------------------


def test_the_best_is_shown_per_grid_point_not_over_all_of_them() -> None:
    clock = Clock()
    progress, _ = plain(clock)
    runs = runs_of(job([3, 5]))  # runs 1, 2 at segments=3; runs 3, 4 at segments=5
    progress.claimed(runs)
    for run_id, best in [(1, -1.0), (2, -8.9), (3, -7.1), (4, -2.0), (1, -3.0), (3, -5.0)]:
        progress.recorded(generation(run_id, 0, best), 19)
    assert progress.line("exp").endswith("best error: segments=3 -8.9, segments=5 -7.1")


def test_a_resumed_run_starts_from_its_recorded_best() -> None:
    clock = Clock()
    progress, _ = plain(clock)
    (run,) = runs_of(job(replicates=1))
    resumed = RunRecord(**{**run.__dict__, "generation": 4, "summary": {"best_error": -4.5}})
    progress.claimed([resumed])
    clock.now = 1.0
    progress.recorded(generation(run.id, 5, -2.0), 19)
    assert progress.line("exp") == (
        "exp: 0/1 runs finished, 6/20 generations (30%), elapsed 0:00:01, about 0:00:14 left, "
        "best error -4.5"
    )


def test_many_grid_points_show_the_best_and_the_worst_of_their_bests() -> None:
    clock = Clock()
    progress, _ = plain(clock)
    runs = runs_of(job([2, 3, 4, 5, 6, 7], replicates=1))
    progress.claimed(runs)
    for run, best in zip(runs[:5], [-4.0, -9.0, -6.0, -5.0, -7.0], strict=True):
        progress.recorded(generation(run.id, 0, best), 19)
    assert progress.line("exp").endswith(
        "best error per grid point (5 of 6 grid points): -9 at segments=3 (best) "
        "to -4 at segments=2 (worst)"
    )


# -- time left --------------------------------------------------------------------------------


def simulate(costs: list[float], generations: int, workers: int) -> list[tuple[float, int, int]]:
    """When each generation of each run is recorded, on ``workers`` that take the runs' next
    generations first come, first served (run ``i`` costs ``costs[i]`` seconds a
    generation): ``(time, run index, generation)`` in order."""
    queue = deque(range(len(costs)))
    busy: list[tuple[float, int, int]] = []
    done = [0] * len(costs)
    events = []
    order = 0

    def start(now: float) -> None:
        nonlocal order
        while queue and len(busy) < workers:
            run = queue.popleft()
            heapq.heappush(busy, (now + costs[run], order, run))
            order += 1

    start(0.0)
    while busy:
        now, _, run = heapq.heappop(busy)
        events.append((now, run, done[run]))
        done[run] += 1
        if done[run] < generations:
            queue.append(run)
        start(now)
    return events


def left_while_working(workers: int, at: list[float]) -> list[tuple[float, float]]:
    """Two grid points, two runs each, 20 generations a run; the runs at the second point
    cost twice as much a generation (2 s instead of 1 s). The estimated and the true time
    left at each time in ``at``."""
    runs = runs_of(job([3, 5], replicates=2, generations=19))
    costs = [1.0 if r.point_index == 0 else 2.0 for r in runs]
    events = simulate(costs, 20, workers)
    end = events[-1][0]
    clock = Clock()
    progress, _ = plain(clock, interval=1e9)
    progress.claimed(runs)
    pending = deque(at)
    answers = []
    for now, index, gen in events:
        while pending and pending[0] < now:
            clock.now = pending.popleft()
            estimate = progress.left("exp")
            assert estimate is not None
            answers.append((estimate, end - clock.now))
        clock.now = now
        run = runs[index]
        progress.recorded(generation(run.id, gen), run.generations)
        if gen == run.generations:
            progress.finished(run.id, "finished")
    return answers


def test_time_left_when_each_run_has_a_worker_of_its_own() -> None:
    # By hand: at 10 s the slow runs have made 5 of their 20 generations; 15 more at 2 s each
    # are 30 s (the fast runs, done at 20 s, do not matter).
    [(estimate, truth)] = left_while_working(workers=4, at=[10.0])
    assert truth == 30.0
    assert estimate == pytest.approx(truth, rel=0.2)
    for estimate, truth in left_while_working(workers=4, at=[4.5, 9.5, 15.5, 21.0, 29.5, 35.5]):
        assert estimate == pytest.approx(truth, rel=0.2)


def test_time_left_when_runs_wait_for_workers() -> None:
    # By hand: on two workers one generation of each of the four runs takes (1+1+2+2)/2 = 3 s,
    # so the 20 generations take 60 s and at 30 s there are 30 s left.
    [(estimate, truth)] = left_while_working(workers=2, at=[30.0])
    assert truth == 30.0
    assert estimate == pytest.approx(truth, rel=0.2)
    for estimate, truth in left_while_working(workers=2, at=[6.5, 15.5, 24.5, 40.5, 50.5]):
        assert estimate == pytest.approx(truth, rel=0.2)


def test_time_left_counts_down_between_batches_of_a_segment() -> None:
    # Two runs each on a worker of its own, 5 generations per task: the fast run's batches
    # arrive every 5 s, the slow run's every 10 s; 20 generations each.
    clock = Clock()
    progress, _ = plain(clock, interval=1e9)
    runs = runs_of(job([3, 5], replicates=1, generations=19))
    progress.claimed(runs)
    for batch in range(1, 5):
        for run, seconds in zip(runs, (5.0, 10.0), strict=True):
            if batch * seconds > 25.0:
                continue
            clock.now = batch * seconds
            for gen in range((batch - 1) * 5, batch * 5):
                progress.recorded(generation(run.id, gen), run.generations)
    # At 20 s + 3 s the slow run has made 10 of 20 generations at 2 s each, its next batch
    # for 3 s already: 17 s are left.
    clock.now = 23.0
    assert progress.left("exp") == pytest.approx(17.0, rel=0.2)


def test_a_grid_point_not_timed_yet_costs_the_mean_of_the_timed_ones() -> None:
    clock = Clock()
    progress, _ = plain(clock, interval=1e9)
    runs = runs_of(job([3, 5, 7], replicates=1, generations=9))
    progress.claimed(runs)
    for t in range(1, 3):
        clock.now = float(t)
        progress.recorded(generation(1, t - 1), 9)  # 1 s a generation
        if t == 2:
            progress.recorded(generation(2, 0), 9)  # 2 s a generation
    clock.now = 4.0
    progress.recorded(generation(2, 1), 9)
    # The third point gets (1 + 2) / 2 = 1.5 s a generation, 15 s for its 10 generations;
    # it has not started, so the two runs progressing now take its work with theirs: 8 x 1 s
    # less the 2 s since the first one's last generation, and 8 x 2 s.
    assert progress.left("exp") == pytest.approx((6 + 16 + 15) / 2)


def test_nothing_timed_yet_is_said() -> None:
    clock = Clock()
    progress, _ = plain(clock)
    progress.claimed(runs_of(job([3, 5])))
    assert progress.left("exp") is None
    assert "time left unknown" in progress.line("exp")


# -- the real command -------------------------------------------------------------------------

LINE = re.compile(
    r"^tiny: (\d+)/2 runs finished(?:, (\d+) interrupted)?, ([\d,]+)/([\d,]+) generations "
    r"\((\d+)%\), elapsed \d+:\d\d:\d\d(?:, about \d+:\d\d:\d\d left|, time left unknown)?"
    r"(?:, best error -?[\d.e+-]+)?$"
)


def progress_lines(stderr: str) -> list[re.Match[str]]:
    matches = []
    for line in stderr.splitlines():
        if line.startswith("tiny: "):
            match = LINE.match(line)
            assert match, f"not a whole progress line: {line!r}\n{stderr}"
            matches.append(match)
    return matches


def test_the_real_command_writes_whole_lines_to_a_log_file(
    tmp_path: Path, evoplat_bin: str
) -> None:
    path = write_job(tmp_path, tiny_job())
    log = tmp_path / "stderr.log"
    with log.open("w") as stderr:
        proc = subprocess.run(
            [evoplat_bin, "run", str(path), "--inline", "--db", str(tmp_path / "p.db")],
            cwd=tmp_path,
            env={**os.environ, "EVOPLAT_PROGRESS_SECONDS": "0.05"},
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
            timeout=300,
        )
    text = log.read_text()
    assert proc.returncode == 0, text
    lines = progress_lines(text)
    assert lines, text
    last = lines[-1]
    assert last.group(1, 3, 4, 5) == ("2", "6", "6", "100"), text
    assert "left" not in last.group(0)
    assert last.group(0).endswith(tuple("0123456789")), text  # with its best error
    assert "━" not in text  # no bar


LONG = long_job("tiny", 8, 5000, sweep=False, task_seconds=0.2)


@pytest.mark.slow
def test_after_ctrl_c_the_last_line_counts_no_interrupted_run_as_finished(
    tmp_path: Path, evoplat_bin: str
) -> None:
    path = write_job(tmp_path, LONG)
    db = tmp_path / "stop.db"
    log = tmp_path / "stderr.log"
    with log.open("w") as stderr:
        proc = subprocess.Popen(
            [evoplat_bin, "run", str(path), "--inline", "--db", str(db)],
            cwd=tmp_path,
            env={**os.environ, "EVOPLAT_PROGRESS_SECONDS": "0.2"},
            stdout=subprocess.DEVNULL,
            stderr=stderr,
        )
        try:
            wait_until(
                lambda: recorded(db) >= 50, "50 generations recorded", processes=[proc], log=log
            )
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
    text = log.read_text()
    assert code == 130, text
    last = progress_lines(text)[-1]
    assert last.group(1, 2) == ("0", "2"), text
    assert "left" not in last.group(0)


def test_on_a_terminal_bars_show_the_same_counts_and_time_left() -> None:
    clock = Clock()
    text = io.StringIO()
    console = Console(file=text, force_terminal=True, width=200, color_system=None)
    progress = DriverProgress(console=console, clock=clock, interval=1.0, ticking=False)
    runs = runs_of(job(replicates=2, generations=9))
    with progress:
        progress.claimed(runs)
        for t in (1, 2):
            clock.now = float(t)
            for run in runs:
                progress.recorded(generation(run.id, t - 1, -float(t)), run.generations)
        progress.finished(runs[0].id, "interrupted")
    frame = text.getvalue().split("\r")[-1]
    assert "exp: 0/2 runs finished, 1 interrupted, best error -2" in frame
    assert "4/20" in frame and "generations" in frame
    assert "0:00:02 about 0:00:08 left" in frame  # elapsed; the held run: 8 more at 1 s
    assert "generations (" not in text.getvalue()  # no plain lines

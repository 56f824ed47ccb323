"""The driver's progress on stderr: one bar per experiment on a terminal, plain lines elsewhere.

On a terminal each experiment gets a rich bar in generations recorded. Anywhere else (``nohup``,
CI, a log file) a bar cannot be redrawn and rich would print one cut-down line at the end, so
one whole line per experiment is written every :data:`DEFAULT_SECONDS` (or
``$EVOPLAT_PROGRESS_SECONDS``) and once more at the end::

    quickstart: 3/12 runs finished, 1,234/4,812 generations (25%), elapsed 0:01:02,
    about 0:03:10 left, best error: segments=3 -8.9, segments=5 -7.1

(one line, never wrapped or cut). Both say the same: runs finished of the runs this driver took
on (interrupted, failed and given-up runs are counted apart, never as finished), generations
recorded of the generations those runs make, the best value of the primary objective per grid
point (never one minimum over points with different parameters), and the time left as
:meth:`DriverProgress.left` estimates it.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)
from rich.text import Text

from evoplat._names import visible
from evoplat.cli._common import err, progress_seconds

if TYPE_CHECKING:
    from evoplat.records import GenerationRecord, RunRecord

DEFAULT_SECONDS = 10.0
"""Seconds between progress lines when stderr is not a terminal."""

_TICK_SECONDS = 0.5
"""How often the display is brought up to date without waiting for a generation."""

_MAX_POINTS_LISTED = 4
"""Up to this many grid points the best value of each is shown; beyond, the best and worst."""

_PACE_SECONDS = 60.0
"""A run's pace is measured over (at least) its last minute, so that it follows a cost that
changes as genomes grow or memos fill."""

_MARK_SECONDS = 5.0
"""Batch ends kept for measuring a run's pace are at least this far apart (few to keep)."""

_HELD = "held"
_SHOWN_AS = {"lost": "given up"}
"""How a status passed to :meth:`DriverProgress.finished` is shown (default: as it is)."""


@dataclass
class _Run:
    """What the display knows of one held (or once held) run."""

    point: int
    """The run's grid point: its kind, since the runs of one point cost the same."""
    total: int
    """Generations it records in all (generation 0 included)."""
    done: int
    """Generations recorded so far (before this driver took it too)."""
    claimed: float
    """When this driver took it (the clock's time)."""
    last: float
    """When its last generation was recorded here (``claimed`` before the first)."""
    measured: int = 0
    """Generations recorded here since ``claimed``."""
    status: str = _HELD
    marks: list[tuple[float, int]] = field(default_factory=list)
    """Ends of batches of its generations (time, ``measured`` then), a few seconds apart,
    the first one at the end of its first batch: its pace is measured from the oldest,
    which leaves out the start-up (the planner's probe, the first task's wait for a
    worker) and, in a long job, all but about the last :data:`_PACE_SECONDS`."""

    def batch(self, now: float) -> None:
        """A new batch of its generations begins (the last one is complete)."""
        if self.measured and (not self.marks or self.last - self.marks[-1][0] >= _MARK_SECONDS):
            self.marks.append((self.last, self.measured))
        while len(self.marks) > 1 and self.marks[1][0] <= now - _PACE_SECONDS:
            del self.marks[0]

    def timing(self) -> tuple[float, int]:
        """Seconds and generations its pace is measured over."""
        if not self.marks:
            return self.last - self.claimed, self.measured
        at, count = self.marks[0]
        if self.measured > count:
            return self.last - at, self.measured - count
        return at - self.claimed, count


@dataclass
class _Experiment:
    name: str
    metric: str
    goal: str
    started: float
    runs: dict[int, _Run] = field(default_factory=dict)
    labels: dict[int, str] = field(default_factory=dict)
    """Grid point index -> its values as text (``segments=3``; empty without a sweep)."""
    best: dict[int, float] = field(default_factory=dict)
    """Grid point index -> the best primary objective value recorded."""
    retired: dict[int, list[float]] = field(default_factory=dict)
    """Grid point -> [seconds, generations] measured on runs taken again since (kept)."""
    pace: float = 0.0
    """The last non-zero number of runs progressing at once (see :meth:`DriverProgress.left`)."""
    task: TaskID | None = None
    shown_held: bool = False
    """Whether the last plain line was written while it had held runs."""


class _LeftColumn(ProgressColumn):
    """The time left, as :meth:`DriverProgress.left` estimates it (rich's own extrapolates
    the first seconds' speed)."""

    def render(self, task: Task) -> Text:
        return Text(str(task.fields.get("left", "")), style="progress.remaining")


class DriverProgress:
    """Implements :class:`evoplat.driver.Progress` on stderr.

    Args:
        enabled: ``False`` shows nothing (``--quiet``).
        console: where to write (default: the CLI's stderr console). Bars are drawn only if it
            is a terminal; otherwise plain lines are written.
        clock: seconds from an arbitrary start (tests pass a fake one).
        interval: seconds between plain lines (default: ``$EVOPLAT_PROGRESS_SECONDS``, else
            :data:`DEFAULT_SECONDS`).
        ticking: bring the display up to date every half second from a thread of its own, so
            that lines keep coming while a slow generation is evaluated. Without it (tests)
            the display changes only when the driver reports something.

    A ``$EVOPLAT_PROGRESS_SECONDS`` that is not a positive number is warned about and ignored
    (the job is queued by the time progress is shown).
    """

    def __init__(
        self,
        *,
        enabled: bool = True,
        console: Console | None = None,
        clock: Callable[[], float] = time.monotonic,
        interval: float | None = None,
        ticking: bool = True,
    ):
        self._enabled = enabled
        self._console = console or err
        self._clock = clock
        if interval is None:
            interval = (
                progress_seconds(DEFAULT_SECONDS, self._console) if enabled else DEFAULT_SECONDS
            )
        self._interval = interval
        self._ticking = ticking
        self._terminal = self._console.is_terminal
        self._lock = threading.RLock()
        self._experiments: dict[str, _Experiment] = {}
        self._of_run: dict[int, _Experiment] = {}
        self._last_run: int | None = None
        self._last_lines = clock()
        self._bars: Progress | None = None
        if enabled and self._terminal:
            self._bars = Progress(
                # A name or a grid point's value may hold [...]: text, never markup (rich
                # would stop the driver on "[/]" and draw "[link=...]" as a link).
                TextColumn("{task.description}", markup=False),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("generations"),
                TimeElapsedColumn(),
                _LeftColumn(),
                console=self._console,
                get_time=clock,
            )
        self._quit = threading.Event()
        self._ticker: threading.Thread | None = None

    def __enter__(self) -> DriverProgress:
        if not self._enabled:
            return self
        self._last_lines = self._clock()
        if self._bars is not None:
            self._bars.start()
        if self._ticking:
            self._quit.clear()
            self._ticker = threading.Thread(target=self._tick, name="progress", daemon=True)
            self._ticker.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._enabled:
            return
        self._quit.set()
        if self._ticker is not None:
            self._ticker.join(timeout=5)
            self._ticker = None
        with self._lock:
            if self._bars is not None:
                self._update_bars()
                self._bars.stop()
            else:
                self._write_lines(final=True)

    # -- the Progress protocol ---------------------------------------------------------------

    def claimed(self, runs: Sequence[RunRecord]) -> None:
        """Runs this driver took on (again, for a run it had given up)."""
        if not self._enabled:
            return
        now = self._clock()
        with self._lock:
            for run in runs:
                exp = self._experiments.get(run.experiment)
                if exp is None:
                    metric, goal = _objective(run)
                    exp = _Experiment(run.experiment, metric, goal, now)
                    self._experiments[run.experiment] = exp
                    if self._bars is not None:
                        exp.task = self._bars.add_task(visible(run.experiment), total=0, left="")
                old = exp.runs.get(run.id)
                if old is not None and old.measured:
                    kept = exp.retired.setdefault(old.point, [0.0, 0])
                    seconds, count = old.timing()
                    kept[0] += seconds
                    kept[1] += count
                done = 0 if run.generation is None else run.generation + 1
                exp.runs[run.id] = _Run(run.point_index, run.generations + 1, done, now, now)
                exp.labels.setdefault(run.point_index, _point_text(run.point))
                if run.summary:
                    self._better(exp, run.point_index, run.summary.get(f"best_{exp.metric}"))
                self._of_run[run.id] = exp
            self._last_run = None
            self._show(now, changed=True)

    def planned(self, description: str) -> None:
        """How the work of some runs is distributed (one line)."""
        if self._enabled:
            self._console.print(description, markup=False, highlight=False, soft_wrap=True)

    def recorded(self, record: GenerationRecord, generations: int) -> None:
        """A generation of a held run was written."""
        if not self._enabled:
            return
        now = self._clock()
        with self._lock:
            exp = self._of_run.get(record.run_id)
            if exp is None:
                return
            run = exp.runs[record.run_id]
            if self._last_run != record.run_id:
                # Something else was reported since its last generation, so its last batch
                # (a segment task's generations arrive together) is complete.
                run.batch(now)
            self._last_run = record.run_id
            run.done = max(run.done, record.generation + 1)
            run.measured += 1
            run.last = now
            self._better(exp, run.point, record.summary.get(f"best_{exp.metric}"))
            self._show(now)

    def finished(self, run_id: int, status: str) -> None:
        """A held run is no longer held: ``finished``, ``failed``, ``interrupted`` (given back
        by a stop) or ``lost`` (its lease went to another driver). Only ``finished`` counts
        as finished."""
        if not self._enabled:
            return
        now = self._clock()
        with self._lock:
            exp = self._of_run.get(run_id)
            if exp is None:
                return
            exp.runs[run_id].status = status
            self._last_run = None
            self._show(now, changed=True)

    # -- what is shown -----------------------------------------------------------------------

    def left(self, experiment: str) -> float | None:
        """Seconds until the held runs of ``experiment`` are finished, or ``None`` while no
        generation has been timed (``0.0`` when none is held).

        The cost of a run's generation is measured per *kind* of run, its grid point (the runs
        of one point share every parameter but the seed, so they cost the same): ``c_k`` is
        the time between the consecutive generations of its held runs, averaged over the
        generations they recorded in about the last :data:`_PACE_SECONDS` (over all its runs
        this driver worked if none is held). A segment task's generations arrive together, so
        a run's pace is measured from the end of a batch (the time per generation is then the
        time between batches over their size, not the milliseconds between the writes of one
        batch), and from its claim until its first batch is followed by another (which counts
        the start-up too, and errs late). Points not timed yet get the mean of the timed
        points' costs.

        That time between generations is the wall-clock pace a run has had, with whatever
        share of the workers it got. Two bounds follow from it, and the estimate is the larger:

        * no run finishes sooner than its remaining generations at its point's pace,
          ``r_i * c_k``, less the time its next generation has been under way already. This
          bound is the answer when runs do not wait for one another (each segment task on a
          worker of its own), and it is why a point twice as slow as another is not averaged
          away;
        * the remaining work, ``W = sum r_i * c_k`` over the held runs, is done at the rate
          the runs have actually been progressing together: the parallelism achieved is
          ``P = sum c_k / L_i`` over the runs recorded so far, where ``L_i`` is run ``i``'s own
          time per generation (a run keeping its point's pace counts one, a run lagging
          behind it less, a held run still waiting for a worker nothing). ``W / P`` is the
          answer when held runs wait for workers: their generations are in ``W`` but they
          add nothing to ``P``.

        Extrapolating from the measured pace does not foresee that runs sharing the workers
        speed up as others finish, so the estimate tends to err late then; it errs early only
        if generations get dearer faster than the last minute's pace shows.
        """
        with self._lock:
            exp = self._experiments.get(experiment)
            if exp is None:
                return None
            return self._left(exp, self._clock())

    def _left(self, exp: _Experiment, now: float) -> float | None:
        held = [r for r in exp.runs.values() if r.status == _HELD]
        if not held:
            return 0.0
        costs = _costs(exp)
        if not costs:
            return None
        mean = sum(costs.values()) / len(costs)
        work = longest = pace = 0.0
        for run in held:
            cost = costs.get(run.point, mean)
            left = (run.total - run.done) * cost
            seconds, count = run.timing()
            if count and seconds > 0:
                left = max(0.0, left - (now - run.last))
                pace += cost * count / seconds
            work += left
            longest = max(longest, left)
        if pace > 0:
            exp.pace = pace
        return max(longest, work / (exp.pace or 1.0))

    def _better(self, exp: _Experiment, point: int, value: float | None) -> None:
        if value is None or not math.isfinite(value):
            return
        best = exp.best.get(point)
        if best is None or (value < best if exp.goal == "min" else value > best):
            exp.best[point] = value

    def _show(self, now: float, *, changed: bool = False) -> None:
        """Bring the display up to date if it is due (plain lines) or ``changed`` (bars)."""
        if self._bars is not None:
            if changed or not self._ticking:
                self._update_bars()
        elif now - self._last_lines >= self._interval:
            self._write_lines(final=False)

    def _tick(self) -> None:
        while not self._quit.wait(min(_TICK_SECONDS, self._interval)):
            with self._lock:
                if self._bars is not None:
                    self._update_bars()
                else:
                    self._show(self._clock())

    def _update_bars(self) -> None:
        assert self._bars is not None
        now = self._clock()
        for exp in self._experiments.values():
            if exp.task is None:
                continue
            total, done = _generations(exp)
            self._bars.update(
                exp.task,
                total=total,
                completed=done,
                description=_join(exp.name, [_runs_text(exp), _best_text(exp)]),
                left=_left_text(exp, self._left(exp, now)),
            )

    def _write_lines(self, *, final: bool) -> None:
        now = self._clock()
        self._last_lines = now
        for exp in self._experiments.values():
            held = any(r.status == _HELD for r in exp.runs.values())
            if final or held or exp.shown_held:
                self._console.print(
                    self.line(exp.name, now), markup=False, highlight=False, soft_wrap=True
                )
            exp.shown_held = held

    def line(self, experiment: str, now: float | None = None) -> str:
        """The plain progress line of ``experiment`` (what is written when stderr is not a
        terminal)."""
        with self._lock:
            exp = self._experiments[experiment]
            now = self._clock() if now is None else now
            total, done = _generations(exp)
            percent = math.floor(100 * done / total) if total else 100
            return _join(
                exp.name,
                [
                    _runs_text(exp),
                    f"{done:,}/{total:,} generations ({percent}%)",
                    f"elapsed {_clock_text(now - exp.started)}",
                    _left_text(exp, self._left(exp, now)),
                    _best_text(exp),
                ],
            )


def _costs(exp: _Experiment) -> dict[int, float]:
    """Grid point -> measured seconds per generation of a run (timed points only): over its
    held runs, or where none is timed, over every run of the point this driver worked."""
    held: dict[int, list[float]] = {}
    every: dict[int, list[float]] = {p: list(v) for p, v in exp.retired.items()}
    for run in exp.runs.values():
        seconds, count = run.timing()
        if not count:
            continue
        for spent in (held, every) if run.status == _HELD else (every,):
            kept = spent.setdefault(run.point, [0.0, 0])
            kept[0] += seconds
            kept[1] += count
    costs = {p: s / n for p, (s, n) in every.items() if n and s > 0}
    costs.update({p: s / n for p, (s, n) in held.items() if n and s > 0})
    return costs


def _generations(exp: _Experiment) -> tuple[int, int]:
    total = sum(r.total for r in exp.runs.values())
    return total, sum(min(r.done, r.total) for r in exp.runs.values())


def _runs_text(exp: _Experiment) -> str:
    counts: dict[str, int] = {}
    for run in exp.runs.values():
        counts[run.status] = counts.get(run.status, 0) + 1
    parts = [f"{counts.pop('finished', 0)}/{len(exp.runs)} runs finished"]
    counts.pop(_HELD, None)
    parts += [f"{n} {_SHOWN_AS.get(s, s)}" for s, n in sorted(counts.items())]
    return ", ".join(parts)


def _best_text(exp: _Experiment) -> str:
    """``best error -8.9`` (one point), ``best error: N=3 -8.9, N=5 -7.1`` (a few), or the best
    and the worst of many points' bests."""
    if not exp.best:
        return ""
    metric = exp.metric
    if len(exp.labels) == 1:
        return f"best {metric} {_number(next(iter(exp.best.values())))}"
    multi = any("," in label for label in exp.labels.values())
    sep = "; " if multi else ", "
    ranked = sorted(exp.best, key=lambda p: exp.best[p], reverse=exp.goal == "max")
    if len(exp.labels) <= _MAX_POINTS_LISTED:
        shown = sep.join(f"{exp.labels[p]} {_number(exp.best[p])}" for p in sorted(exp.best))
        return f"best {metric}: {shown}"
    top, bottom = ranked[0], ranked[-1]
    count = f"{len(exp.labels)} grid points"
    if len(exp.best) < len(exp.labels):
        count = f"{len(exp.best)} of {count}"
    return (
        f"best {metric} per grid point ({count}): {_number(exp.best[top])} at "
        f"{exp.labels[top]} (best) to {_number(exp.best[bottom])} at {exp.labels[bottom]} (worst)"
    )


def _left_text(exp: _Experiment, seconds: float | None) -> str:
    if not any(r.status == _HELD for r in exp.runs.values()):
        return ""
    if seconds is None:
        return "time left unknown"
    return f"about {_clock_text(seconds)} left"


def _clock_text(seconds: float) -> str:
    whole = max(0, round(seconds))
    return f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}"


def _number(value: float) -> str:
    return f"{value:.4g}"


def _join(name: str, parts: list[str]) -> str:
    return visible(f"{name}: " + ", ".join(p for p in parts if p))


def _point_text(point: dict[str, Any]) -> str:
    return ",".join(f"{k.split('.')[-1]}={v}" for k, v in point.items())


def _objective(run: RunRecord) -> tuple[str, str]:
    from evoplat.jobs import ResolvedRun

    resolved = ResolvedRun.of(run)
    return resolved.primary, resolved.goal

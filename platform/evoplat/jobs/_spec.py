"""Job files: TOML in, a validated :class:`JobSpec` out.

A job file has the tables ``[experiment]``, ``[family]``, ``[algorithm]`` and optionally
``[sweep]`` and ``[execution]``; see docs/job-files.md. Every error names the file, the dotted
key and what was expected, and is raised before anything is written anywhere.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evoplat._names import name_problem
from evoplat._suggest import unknown_name
from evoplat.algorithms import RNG_MODES, Algorithm, load_algorithm
from evoplat.errors import JobFileError, NotFoundError, ParamError
from evoplat.families import Family, ParamSpec, load_family, resolve_params
from evoplat.jobs._nesting import TOO_DEEP, too_deep
from evoplat.jobs._overrides import apply_overrides

TABLES = ("experiment", "family", "algorithm", "sweep", "execution")

# Limits (docs/job-files.md#limits): far above the dissertation's largest jobs (42 grid points,
# 100 replicates, 6000 generations), low enough that a slip (a sweep of 10^8 points, 10^12
# generations) is refused at once instead of filling memory or the database.
MAX_GRID_POINTS = 100_000
"""Grid points of a sweep: the product of its value lists' lengths."""
MAX_RUNS = 1_000_000
"""Runs of one experiment: grid points x replicates (or x explicit seeds)."""
MAX_REPLICATES = 100_000
"""Runs per grid point (``replicates``, or the length of ``seeds``)."""
MAX_GENERATIONS = 10_000_000
"""Generations per run (``generations``, also as a sweep value)."""

EXPERIMENT_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("name", "str", None, "the experiment's name (unique in a database)"),
    ParamSpec("description", "str", "", "free text"),
    ParamSpec(
        "seed",
        "int",
        0,
        "run seeds are derived from it, the grid point and the replicate",
        minimum=0,
        maximum=2**63 - 1,
    ),
    ParamSpec("replicates", "int", 1, "runs per grid point", minimum=1, maximum=MAX_REPLICATES),
    ParamSpec(
        "generations",
        "int",
        None,
        "generations per run after the initial population",
        minimum=0,
        maximum=MAX_GENERATIONS,
    ),
    ParamSpec("rng", "str", "default", "random stream: default or evs-legacy", choices=RNG_MODES),
    ParamSpec(
        "seeds",
        "int_list",
        None,
        "explicit run seeds, one run per seed per grid point (instead of replicates)",
        minimum=0,
        maximum=2**63 - 1,
        nullable=True,
    ),
)

EXECUTION_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "unit",
        "str",
        "auto",
        "what a Ray task does: auto (chosen from measured evaluation cost), generation "
        "(evaluate part of one generation), segment (run several generations of several runs)",
        choices=("auto", "generation", "segment"),
    ),
    ParamSpec(
        "task_seconds",
        "float",
        1.0,
        "target duration of one Ray task",
        minimum=0.001,
        maximum=3600.0,
    ),
    ParamSpec(
        "max_attempts",
        "int",
        3,
        "tries per evaluation task before the run fails",
        minimum=1,
        maximum=100,
    ),
    ParamSpec(
        "cache",
        "bool",
        True,
        "remember evaluations per worker process: a genome seen before is not simulated again",
    ),
)


def _execution_default(name: str) -> Any:
    return next(p.default for p in EXECUTION_PARAMS if p.name == name)


@dataclass(frozen=True)
class ExecutionSettings:
    """An experiment's ``[execution]`` table, typed; the defaults are
    :data:`EXECUTION_PARAMS`'s (documented in the job file reference)."""

    unit: str = _execution_default("unit")
    task_seconds: float = _execution_default("task_seconds")
    max_attempts: int = _execution_default("max_attempts")
    cache: bool = _execution_default("cache")

    @classmethod
    def of(cls, *tables: Mapping[str, Any] | None) -> ExecutionSettings:
        """The settings of ``tables`` (validated ``[execution]`` values), later ones winning."""
        merged: dict[str, Any] = {}
        for table in tables:
            merged.update(table or {})
        return cls(
            unit=str(merged.get("unit", cls.unit)),
            task_seconds=float(merged.get("task_seconds", cls.task_seconds)),
            max_attempts=int(merged.get("max_attempts", cls.max_attempts)),
            cache=bool(merged.get("cache", cls.cache)),
        )


@dataclass(frozen=True)
class JobSpec:
    """A validated job.

    Attributes:
        source: where it came from (a path, for messages).
        experiment: the resolved ``[experiment]`` table.
        family: the ``[family]`` table as written (``name`` plus overrides), not yet resolved.
        algorithm: the ``[algorithm]`` table as written.
        sweep: dotted key -> list of values, in file order.
        execution: the resolved ``[execution]`` table.
        document: the whole job after overrides (stored with the experiment).
    """

    source: str
    experiment: dict[str, Any]
    family: dict[str, Any]
    algorithm: dict[str, Any]
    sweep: dict[str, list[Any]]
    execution: dict[str, Any]
    document: dict[str, Any]

    @property
    def name(self) -> str:
        return str(self.experiment["name"])

    def renamed(self, name: str) -> JobSpec:
        """The same job under another experiment name."""
        _check_name(self.source, name)
        doc = copy.deepcopy(self.document)
        doc["experiment"]["name"] = name
        exp = dict(self.experiment, name=name)
        return JobSpec(
            self.source, exp, self.family, self.algorithm, self.sweep, self.execution, doc
        )


def load_job(path: str | Path, overrides: Sequence[str] = ()) -> JobSpec:
    """Read and validate a job file with ``--set key=value`` overrides.

    Raises:
        JobFileError: naming the file, the key and what was expected.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise JobFileError(source, "no such file") from None
    except IsADirectoryError:
        raise JobFileError(source, "is a directory, not a job file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise JobFileError(source, f"cannot read: {exc}") from None
    return parse_job(text, source, overrides)


def parse_job(text: str, source: str = "<job>", overrides: Sequence[str] = ()) -> JobSpec:
    """Validate a job given as TOML text (see :func:`load_job`)."""
    if text.startswith("\ufeff"):
        raise JobFileError(
            source,
            "starts with a byte-order mark (BOM), which TOML does not allow: save it as UTF-8 "
            "without a BOM",
        )
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise JobFileError(source, f"not valid TOML: {exc}") from None
    except ValueError:  # an integer of more digits than Python converts (4300)
        raise JobFileError(source, "a number with too many digits") from None
    except RecursionError:  # tomllib recurses once per level of arrays and inline tables
        raise JobFileError(source, TOO_DEEP) from None
    _check_nesting(document, source)  # before the overrides copy it (recursively)
    document = apply_overrides(document, overrides, source)
    return validate_document(document, source)


def validate_document(document: Mapping[str, Any], source: str) -> JobSpec:
    """Validate a parsed job document."""
    _check_nesting(document, source)
    for key, value in document.items():
        if key not in TABLES:
            raise JobFileError(source, unknown_name(key, TABLES, "table"), key=key)
        if not isinstance(value, dict):
            raise JobFileError(source, f"must be a table ([{key}])", key=key)
    for key in ("experiment", "family", "algorithm"):
        if key not in document:
            raise JobFileError(source, f"missing table [{key}]", key=key)

    experiment = _resolve_table(EXPERIMENT_PARAMS, document["experiment"], source, "experiment")
    for key in ("name", "generations"):
        if experiment[key] is None:
            raise JobFileError(source, "required", key=f"experiment.{key}")
    _check_name(source, experiment["name"])
    if experiment["seeds"] is not None:
        if not experiment["seeds"]:
            raise JobFileError(source, "must list at least one seed", key="experiment.seeds")
        if len(experiment["seeds"]) > MAX_REPLICATES:
            raise JobFileError(
                source,
                f"{len(experiment['seeds'])} seeds, more than the limit of {MAX_REPLICATES} "
                "runs per grid point (docs/job-files.md#limits)",
                key="experiment.seeds",
            )
        # Explicit seeds decide the number of runs per grid point; replicates is ignored.
        experiment["replicates"] = len(experiment["seeds"])
    if experiment["rng"] == "evs-legacy" and any(s >= 2**32 for s in experiment["seeds"] or ()):
        raise JobFileError(
            source, "evs-legacy seeds must be below 2**32 (MT19937)", key="experiment.seeds"
        )

    family_table = dict(document["family"])
    family = _family(family_table, source)
    algorithm_table = dict(document["algorithm"])
    algorithm = _algorithm(algorithm_table, source)
    if experiment["rng"] == "evs-legacy":
        if not family.legacy_rng:
            raise JobFileError(
                source,
                f'family "{family.name}" cannot replay the original server (rng = "evs-legacy")',
                key="experiment.rng",
            )
        if not algorithm.legacy_rng:
            raise JobFileError(
                source,
                f'algorithm "{algorithm.name}" cannot replay the original server '
                '(rng = "evs-legacy")',
                key="experiment.rng",
            )
    execution = _resolve_table(EXECUTION_PARAMS, document.get("execution", {}), source, "execution")

    sweep = _sweep(document.get("sweep", {}), source)
    _check_size(sweep, experiment, source)
    spec = JobSpec(
        source=source,
        experiment=experiment,
        family=family_table,
        algorithm=algorithm_table,
        sweep=sweep,
        execution=execution,
        document=copy.deepcopy(dict(document)),
    )
    # Resolve every grid point now, so that a bad combination fails before anything is created.
    from evoplat.jobs._expand import grid_points, resolve_point

    for point in grid_points(spec):
        resolve_point(spec, point, family, algorithm)
    return spec


def _check_size(sweep: Mapping[str, list[Any]], experiment: Mapping[str, Any], source: str) -> None:
    """Refuse a job above the grid-point and run limits, counted from the sweep's lengths
    before anything is expanded (a sweep of 10^8 points is refused without making them)."""
    points = math.prod(len(values) for values in sweep.values())
    if points > MAX_GRID_POINTS:
        sizes = " x ".join(str(len(values)) for values in sweep.values())
        raise JobFileError(
            source,
            f"{points} grid points ({sizes} values), more than the limit of {MAX_GRID_POINTS}: "
            "sweep fewer values or split the job (docs/job-files.md#limits)",
            key="sweep",
        )
    runs = points * experiment["replicates"]
    if runs > MAX_RUNS:
        key = "experiment.seeds" if experiment["seeds"] is not None else "experiment.replicates"
        raise JobFileError(
            source,
            f"{points} grid points x {experiment['replicates']} runs each = {runs} runs, more "
            f"than the limit of {MAX_RUNS} per experiment (docs/job-files.md#limits)",
            key=key,
        )


def _check_nesting(document: Mapping[str, Any], source: str) -> None:
    """Refuse a document nested too deeply, naming the top-level key that holds the depth."""
    for key, value in document.items():
        if too_deep(value):
            raise JobFileError(source, TOO_DEEP, key=key)


def _check_name(source: str, name: str) -> None:
    """The rules of every experiment name (:func:`evoplat._names.name_problem`), for a job
    file's name and ``--name``."""
    problem = name_problem(name)
    if problem is not None:
        raise JobFileError(source, problem, key="experiment.name")


def _resolve_table(
    specs: Sequence[ParamSpec], table: Mapping[str, Any], source: str, prefix: str
) -> dict[str, Any]:
    try:
        return resolve_params(specs, table)
    except ParamError as exc:
        raise JobFileError(source, exc.detail, key=f"{prefix}.{exc.key}") from None


def _family(table: Mapping[str, Any], source: str) -> Family[Any]:
    name = table.get("name")
    if not isinstance(name, str) or not name:
        raise JobFileError(source, 'required: the family\'s name (e.g. "arrowbot")', "family.name")
    try:
        return load_family(name)
    except NotFoundError as exc:
        raise JobFileError(source, str(exc), key="family.name") from None


def _algorithm(table: Mapping[str, Any], source: str) -> type[Algorithm]:
    name = table.get("name")
    if not isinstance(name, str) or not name:
        raise JobFileError(
            source, 'required: the algorithm\'s name (e.g. "stochastic-pareto")', "algorithm.name"
        )
    try:
        return load_algorithm(name)
    except NotFoundError as exc:
        raise JobFileError(source, str(exc), key="algorithm.name") from None


def _sweep(table: Mapping[str, Any], source: str) -> dict[str, list[Any]]:
    sweep: dict[str, list[Any]] = {}
    for key, values in _flatten_sweep(table):
        where = f"sweep.{key}"
        problem = _sweep_key_problem(key)
        if problem is not None:
            raise JobFileError(source, problem, key=where)
        if key.endswith(".name"):
            raise JobFileError(
                source,
                "cannot sweep a name; write one job file per family or algorithm",
                key=where,
            )
        if not isinstance(values, list):
            raise JobFileError(source, "expected a list of values", key=where)
        if not values:
            raise JobFileError(source, "empty sweep: give at least one value", key=where)
        seen: dict[str, Any] = {}
        for value in values:
            value_key = _sweep_value_key(value)
            if value_key in seen:
                first = seen[value_key]
                both = repr(first) if repr(first) == repr(value) else f"{first!r} and {value!r}"
                raise JobFileError(
                    source,
                    f"{both}: the same value twice (each value is a grid point of its own; "
                    "for more runs of one, raise experiment.replicates)",
                    key=where,
                )
            seen[value_key] = value
        sweep[key] = values
    return sweep


def _sweep_key_problem(key: str) -> str | None:
    """Why ``key`` (dotted, after ``sweep.``) cannot be swept, or ``None``: a sweep key names
    one parameter, ``family.NAME`` or ``algorithm.NAME``, or ``experiment.generations``; a
    longer key goes through a parameter's value as if it were a table."""
    table, _, rest = key.partition(".")
    name = rest.partition(".")[0]
    if key == "experiment.generations" or (
        table in ("family", "algorithm") and name and name == rest
    ):
        return None
    if key.startswith("experiment.generations."):
        through = "experiment.generations"
    elif table in ("family", "algorithm") and name:
        through = f"{table}.{name}"
    else:
        return (
            "cannot sweep this key (sweep family.* and algorithm.* parameters, or "
            "experiment.generations)"
        )
    return (
        f"cannot sweep this key: {through} is a parameter, not a table "
        f'(sweep it whole: "{through}" = [...])'
    )


def _sweep_value_key(value: Any) -> str:
    """Equal sweep values have equal keys: 1 and 1.0 are one value, true and 1 are not."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return json.dumps(float(value))
    return json.dumps(value, sort_keys=True, default=str)


def _flatten_sweep(table: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """Sweep keys may be written quoted (``"family.x" = [...]``) or as nested tables."""
    items: list[tuple[str, Any]] = []
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            items.extend(_flatten_sweep(value, dotted + "."))
        else:
            items.append((dotted, value))
    return items

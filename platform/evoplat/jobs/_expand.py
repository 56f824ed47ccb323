"""Sweep expansion: grid points x replicates -> runs with resolved parameters and seeds.

Grid points are the cartesian product of the sweep's value lists, the first key varying
slowest. A run seed is derived from the experiment seed, the grid point's values and the
replicate index (``derive_seed``), so adding a value to a sweep leaves the other points' seeds
unchanged; ``[experiment] seeds`` gives them explicitly instead.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from typing import Any

from evoplat.algorithms import Algorithm, load_algorithm
from evoplat.errors import JobFileError, ParamError
from evoplat.families import Family, load_family
from evoplat.jobs._spec import MAX_GENERATIONS, JobSpec
from evoplat.records import NewRun

_SEED_BITS = {"default": 63, "evs-legacy": 32}


def grid_points(spec: JobSpec) -> list[dict[str, Any]]:
    """Every combination of sweep values, as ``{dotted key: value}``."""
    keys = list(spec.sweep)
    return [
        dict(zip(keys, combo, strict=True)) for combo in itertools.product(*spec.sweep.values())
    ]


def resolve_point(
    spec: JobSpec,
    point: dict[str, Any],
    family: Family[Any] | None = None,
    algorithm: type[Algorithm] | None = None,
) -> dict[str, Any]:
    """The full, resolved parameters of the runs at one grid point.

    Returns ``{"experiment": {...}, "family": {"name": ..., ...}, "algorithm": {...}}``.
    """
    family = family or load_family(spec.family["name"])
    algorithm = algorithm or load_algorithm(spec.algorithm["name"])
    fam_raw = {k: v for k, v in spec.family.items() if k != "name"}
    alg_raw = {k: v for k, v in spec.algorithm.items() if k != "name"}
    generations = spec.experiment["generations"]
    for key, value in point.items():
        table, _, rest = key.partition(".")
        if table == "family":
            fam_raw[rest] = value
        elif table == "algorithm":
            alg_raw[rest] = value
        else:
            generations = value
    where = _where(spec, point)
    try:
        fam = family.resolve(fam_raw)
    except ParamError as exc:
        key = f"family.{exc.key}"
        raise JobFileError(
            spec.source, exc.detail + where.get(key, ""), key=_key(key, point)
        ) from None
    try:
        alg = algorithm.resolve(alg_raw, family)
    except ParamError as exc:
        key = f"algorithm.{exc.key}"
        raise JobFileError(
            spec.source, exc.detail + where.get(key, ""), key=_key(key, point)
        ) from None
    if "experiment.generations" in point and (
        isinstance(generations, bool)
        or not isinstance(generations, int)
        or not 0 <= generations <= MAX_GENERATIONS
    ):
        raise JobFileError(
            spec.source,
            f"expected an integer >= 0 and <= {MAX_GENERATIONS}, got {generations!r}",
            key="sweep.experiment.generations",
        )
    return {
        "experiment": {
            "name": spec.name,
            "generations": generations,
            "rng": spec.experiment["rng"],
        },
        "family": {"name": spec.family["name"], **fam},
        "algorithm": {"name": spec.algorithm["name"], **alg},
    }


def _key(key: str, point: dict[str, Any]) -> str:
    return f"sweep.{key}" if key in point else key


def _where(spec: JobSpec, point: dict[str, Any]) -> dict[str, str]:
    return {k: f" (sweep value {v!r})" for k, v in point.items()}


def derive_seed(experiment_seed: int, point: dict[str, Any], replicate: int, rng: str) -> int:
    """A run seed from the experiment seed, the grid point's values and the replicate index."""
    canonical = json.dumps([experiment_seed, sorted(point.items()), replicate], sort_keys=True)
    digest = hashlib.sha256(("evoplat-run-seed:" + canonical).encode()).digest()
    return int.from_bytes(digest[:8], "big") >> (64 - _SEED_BITS[rng])


def _resolved(params: dict[str, Any], dotted: str, given: Any) -> Any:
    """The resolved value of sweep key ``dotted`` (``given`` where a family's or algorithm's
    resolution leaves the key out)."""
    table, _, key = dotted.partition(".")
    return params.get(table, {}).get(key, given)


def expand(spec: JobSpec) -> list[NewRun]:
    """Every run of the experiment: grid points x replicates (or x explicit seeds)."""
    runs: list[NewRun] = []
    family = load_family(spec.family["name"])
    algorithm = load_algorithm(spec.algorithm["name"])
    seeds = spec.experiment["seeds"]
    for index, point in enumerate(grid_points(spec)):
        params = resolve_point(spec, point, family, algorithm)
        # Seeds come from the resolved values, so that 0 and 0.0 name the same grid point.
        canonical = {key: _resolved(params, key, value) for key, value in point.items()}
        for replicate in range(spec.experiment["replicates"]):
            seed = (
                seeds[replicate]
                if seeds is not None
                else derive_seed(
                    spec.experiment["seed"], canonical, replicate, spec.experiment["rng"]
                )
            )
            runs.append(NewRun(index, replicate, seed, params, dict(point)))
    return runs

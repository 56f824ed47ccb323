"""Submitting a job: the experiment and its runs, created in one transaction."""

from __future__ import annotations

from typing import Any

from evoplat import code_version
from evoplat.errors import ExperimentExistsError, InputError, NotFoundError
from evoplat.jobs import JobSpec, expand
from evoplat.records import ExperimentRecord, NewExperiment
from evoplat.store import Store, dumps, loads


def stored_spec(spec: JobSpec) -> dict[str, Any]:
    """What the store keeps of a job: the document after overrides and the resolved tables."""
    value: dict[str, Any] = loads(
        dumps(
            {
                "document": spec.document,
                "experiment": spec.experiment,
                "execution": spec.execution,
                "sweep": spec.sweep,
            }
        )
    )
    return value


def check_submittable(store: Store, spec: JobSpec) -> ExperimentRecord | None:
    """The experiment this job was submitted as before, or ``None`` if it is new.

    Raises:
        InputError: an experiment of that name exists with a different job.
    """
    try:
        existing = store.experiment(spec.name)
    except NotFoundError:
        return None
    if existing.spec.get("document") == stored_spec(spec)["document"]:
        return existing
    raise InputError(
        f'an experiment named "{spec.name}" already exists in {store.url} with a different '
        "job; give this one another name with --name"
    )


def submit(store: Store, spec: JobSpec) -> tuple[ExperimentRecord, bool]:
    """Queue the job's runs; returns the experiment and whether it was created now.

    Submitting the same job again (same name, same document) returns the existing experiment.

    Raises:
        InputError: an experiment of that name exists with a different job.
    """
    existing = check_submittable(store, spec)
    if existing is not None:
        return existing, False
    wanted = stored_spec(spec)
    runs = tuple(expand(spec))
    experiment = NewExperiment(
        name=spec.name,
        spec=wanted,
        job_file=spec.source,
        code_version=code_version(),
        seed=spec.experiment["seed"],
        runs=runs,
    )
    try:
        return store.create_experiment(experiment), True
    except ExperimentExistsError:
        # Another submission created it since the check (a job array starting `evoplat run`
        # on many nodes at once): the same job is that experiment; another job is refused.
        existing = check_submittable(store, spec)
        if existing is None:
            raise
        return existing, False

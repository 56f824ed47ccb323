"""A recorded genome's replay page: what ``evoplat replay`` writes and the dashboard serves."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from evoplat.families import decode_stored
from evoplat.jobs import ResolvedRun
from evoplat.records import GenomeRecord, RunRecord
from evoplat.store import TABLE_COLUMNS, StoreReader, loads


def genome_lineage(
    reader: StoreReader, run_id: int, lineage_id: int | None
) -> dict[str, Any] | None:
    """The genome's lineage as the run recorded it: its ``lineages`` row (without ``run_id``)
    with the keys of its JSON ``data`` (e.g. ``coefficients``); ``None`` if the run keeps no
    lineages (Pareto algorithms name a genome's lineage but keep no table of them)."""
    if lineage_id is None:
        return None
    columns = TABLE_COLUMNS["lineages"]
    found = False
    for row in reader.rows("lineages", [run_id]):
        found = True
        values = dict(zip(columns, row, strict=True))
        if values["lineage_id"] != lineage_id:
            continue
        del values["run_id"]
        data = values.pop("data")
        parsed = data if isinstance(data, Mapping) else loads(None if data is None else str(data))
        return {**values, **parsed} if isinstance(parsed, Mapping) else values
    # A run that keeps lineages but none of this genome's: say so rather than "none kept".
    return {"lineage_id": lineage_id} if found else None


def replay_title(run: RunRecord, record: GenomeRecord) -> str:
    """The heading of a replay page: experiment, run, genome, its birth and operator."""
    return (
        f"{run.experiment}: run {run.id}, genome {record.genome_id} "
        f"(generation {record.birth_generation}, {record.operator})"
    )


def replay_page(
    run: RunRecord, record: GenomeRecord, lineage: Mapping[str, Any] | None, url: str
) -> str | None:
    """The family's replay page of a recorded genome, its recorded metrics shown beside the
    replayed ones (``None``: the family has no replay). Simulates; takes seconds."""
    resolved = ResolvedRun.of(run)
    family, params = resolved.family, resolved.family_params
    genome = decode_stored(
        family, record.data, params, url=url, run_id=run.id, genome_id=record.genome_id
    )
    return family.replay_page(
        genome, params, replay_title(run, record), recorded=record.metrics, lineage=lineage
    )

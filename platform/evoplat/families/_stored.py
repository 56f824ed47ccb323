"""Decoding a genome read back from a run database."""

from __future__ import annotations

from typing import Any

from evoplat.errors import CorruptRecordError, GenomeFormatError
from evoplat.families._contract import Family


def decode_stored(
    family: Family[Any],
    data: bytes,
    params: dict[str, Any],
    *,
    url: str,
    run_id: int,
    genome_id: int,
) -> Any:
    """A stored genome, decoded.

    Raises:
        CorruptRecordError: the bytes are not a valid genome of ``family`` - the database was
            changed outside evoplat. The message names the database (``url``, already masked),
            the run and the genome.
    """
    try:
        return family.decode(data, params)
    except GenomeFormatError as exc:
        raise CorruptRecordError(
            f"database {url}: run {run_id}, genome {genome_id}: the stored genome cannot be "
            f"decoded ({exc}); the database was changed outside evoplat"
        ) from None

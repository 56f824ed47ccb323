"""The GRN genome: an N x N matrix of regulatory weights in {-1, 0, 1}, and its codecs."""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from evoplat.families import GenomeFormatError


@dataclass(frozen=True, slots=True)
class GrnGenome:
    """A Boolean gene regulatory network of N genes.

    Attributes:
        cells: the N² weights row-major as signed bytes (0xff is -1): cell ``r * N + c`` is
            a_rc, the influence of gene c on gene r (the update is s_r <- sigma(sum over c of
            a_rc s_c)). Bytes, because numpy reads a batch of them without conversion.
    """

    cells: bytes

    @classmethod
    def of(cls, values: Sequence[int]) -> GrnGenome:
        """A genome from its N² weights."""
        return cls(array("b", values).tobytes())

    @property
    def values(self) -> tuple[int, ...]:
        """The N² weights as integers, row-major."""
        signed = array("b")
        signed.frombytes(self.cells)
        return tuple(signed)

    @property
    def size(self) -> int:
        return math.isqrt(len(self.cells))

    @property
    def connections(self) -> int:
        return len(self.cells) - self.cells.count(0)


def encode(genome: GrnGenome) -> bytes:
    """One byte for N, then the N² weights as signed bytes (0xff is -1)."""
    return bytes((genome.size,)) + genome.cells


def decode(data: bytes, size: int) -> GrnGenome:
    """The inverse of :func:`encode`; checks length and values."""
    n = size
    if len(data) != 1 + n * n or data[0] != n:
        raise GenomeFormatError(
            f"grn genome bytes: expected {1 + n * n} bytes for N={n}, got {len(data)}"
        )
    cells = bytes(data[1:])
    if cells.translate(None, b"\x00\x01\xff"):
        raise GenomeFormatError(f"grn genome bytes: weights out of range for N={n}")
    return GrnGenome(cells)


def to_json(genome: GrnGenome) -> dict[str, Any]:
    """``{"matrix": [[a_11, ..., a_1N], ..., [a_N1, ..., a_NN]]}`` (row r: inputs of gene r)."""
    n = genome.size
    return {"matrix": [list(genome.values[r * n : (r + 1) * n]) for r in range(n)]}


def from_json(obj: Any, size: int) -> GrnGenome:
    """Parse the JSON form (see :func:`to_json`)."""
    n = size
    if not isinstance(obj, dict) or set(obj) != {"matrix"}:
        raise GenomeFormatError('grn genome: expected an object with exactly the key "matrix"')
    rows = obj["matrix"]
    if (
        not isinstance(rows, list)
        or len(rows) != n
        or any(not isinstance(row, list) or len(row) != n for row in rows)
    ):
        raise GenomeFormatError(f"grn genome: matrix must be {n} rows of {n} weights (N={n})")
    values = [v for row in rows for v in row]
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or v not in (-1, 0, 1):
            raise GenomeFormatError(f"grn genome: weights must be -1, 0 or 1, got {v!r}")
    return GrnGenome.of(values)

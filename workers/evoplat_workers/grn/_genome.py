"""The GRN genome: an N x N matrix of regulatory weights in {-1, 0, 1}, and its codecs."""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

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


# Two bits per weight, four weights per byte, the first in the low bits: 0 -> 00, 1 -> 01,
# -1 -> 11 (the low bits of the signed byte 0xff). 10 never occurs.
_CODE_OF_WEIGHT = bytes.maketrans(b"\xff", b"\x03")
_FOUR_WEIGHTS = np.array(
    [
        int.from_bytes(bytes((0, 1, 0, 0xFF)[(b >> shift) & 3] for shift in (0, 2, 4, 6)), "little")
        for b in range(256)
    ],
    dtype="<u4",
)
_BAD_BYTE = np.array(
    [any((b >> shift) & 3 == 2 for shift in (0, 2, 4, 6)) for b in range(256)], dtype=bool
)


def encode(genome: GrnGenome) -> bytes:
    """One byte for N, then the N² weights row-major at two bits each (226 bytes for N = 30):
    the stored form, a quarter of the in-memory one."""
    n = genome.size
    codes = genome.cells.translate(_CODE_OF_WEIGHT) + bytes(-(n * n) % 4)
    x = np.frombuffer(codes, dtype="<u4")
    packed = (x | x >> 6 | x >> 12 | x >> 18).astype(np.uint8)
    return bytes((n,)) + bytes(packed.tobytes())


def decode(data: bytes, size: int) -> GrnGenome:
    """The inverse of :func:`encode`; checks length and values."""
    n = size
    length = 1 + -(-n * n // 4)
    if len(data) != length or data[0] != n:
        raise GenomeFormatError(
            f"grn genome bytes: expected {length} bytes for N={n}, got {len(data)}"
        )
    packed = np.frombuffer(data, dtype=np.uint8, offset=1)
    cells = _FOUR_WEIGHTS[packed].tobytes()
    if _BAD_BYTE[packed].any() or cells[n * n :].count(0) != len(cells) - n * n:
        raise GenomeFormatError(f"grn genome bytes: weights out of range for N={n}")
    return GrnGenome(cells[: n * n])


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

"""The Arrowbot genome: sensor morphology plus a ternary linear controller, and its codecs."""

from __future__ import annotations

from array import array
from dataclasses import dataclass
from typing import Any

from evoplat.families import GenomeFormatError


@dataclass(frozen=True, slots=True)
class ArrowbotGenome:
    """An Arrowbot with N segments.

    Attributes:
        morphology: N integers in 0..N; sensor i sits on segment ``morphology[i]`` (0 = base).
        controller: 2N² integers in {-1, 0, 1}: W row-major (row = motor), then Y row-major.
    """

    morphology: tuple[int, ...]
    controller: tuple[int, ...]

    @property
    def segments(self) -> int:
        return len(self.morphology)

    @property
    def connections(self) -> int:
        """The connection cost: nonzero controller entries."""
        return sum(1 for v in self.controller if v)


def check_genome(morphology: Any, controller: Any, segments: int) -> ArrowbotGenome:
    """Build a genome from plain sequences, checking every value.

    Raises:
        GenomeFormatError: naming the part and what was expected.
    """
    n = segments
    if not isinstance(morphology, list | tuple) or len(morphology) != n:
        raise GenomeFormatError(f"arrowbot genome: morphology must be a list of {n} integers")
    if not isinstance(controller, list | tuple) or len(controller) != 2 * n * n:
        raise GenomeFormatError(
            f"arrowbot genome: controller must be a list of {2 * n * n} integers (2N² for N={n})"
        )
    for m in morphology:
        if isinstance(m, bool) or not isinstance(m, int) or not 0 <= m <= n:
            raise GenomeFormatError(
                f"arrowbot genome: morphology values must be integers in 0..{n}, got {m!r}"
            )
    for c in controller:
        if isinstance(c, bool) or not isinstance(c, int) or c not in (-1, 0, 1):
            raise GenomeFormatError(
                f"arrowbot genome: controller values must be -1, 0 or 1, got {c!r}"
            )
    return ArrowbotGenome(tuple(morphology), tuple(controller))


def encode(genome: ArrowbotGenome) -> bytes:
    """One byte for N, N morphology bytes, then 2N² controller bytes (signed: 0xff is -1)."""
    return bytes((genome.segments, *genome.morphology)) + array("b", genome.controller).tobytes()


def decode(data: bytes, segments: int) -> ArrowbotGenome:
    """The inverse of :func:`encode`; checks length and ranges."""
    n = segments
    if len(data) != 1 + n + 2 * n * n or data[0] != n:
        raise GenomeFormatError(
            f"arrowbot genome bytes: expected {1 + n + 2 * n * n} bytes for N={n}, "
            f"got {len(data)} (first byte {data[0] if data else None})"
        )
    morphology = tuple(data[1 : 1 + n])
    signed = array("b")
    signed.frombytes(data[1 + n :])
    controller = tuple(signed)
    if max(morphology, default=0) > n or max(controller) > 1 or min(controller) < -1:
        raise GenomeFormatError(f"arrowbot genome bytes: values out of range for N={n}")
    return ArrowbotGenome(morphology, controller)


def to_json(genome: ArrowbotGenome) -> dict[str, Any]:
    """``{"morphology": [m_1..m_N], "controller": [w_11..w_NN, y_11..y_NN]}``."""
    return {"morphology": list(genome.morphology), "controller": list(genome.controller)}


def from_json(obj: Any, segments: int) -> ArrowbotGenome:
    """Parse the JSON form (see :func:`to_json`)."""
    if not isinstance(obj, dict) or set(obj) != {"morphology", "controller"}:
        raise GenomeFormatError(
            'arrowbot genome: expected an object with exactly the keys "morphology" and '
            '"controller"'
        )
    return check_genome(obj["morphology"], obj["controller"], segments)

"""Random streams: a run's one source of randomness, with JSON state for exact resume.

``DefaultStream`` wraps numpy's PCG64 generator. Scalar draws come from a small buffer (a numpy
call per scalar would cost more than the mutation it serves); the algorithm calls
:meth:`DefaultStream.boundary` at the end of every generation, which discards what is left of
the buffer, so the state saved at a generation boundary describes the stream completely.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from evoplat.errors import ParamError

RNG_MODES = ("default", "evs-legacy")
"""``[experiment] rng`` values. ``evs-legacy`` replays the original evolution server."""


class DefaultStream:
    """numpy PCG64 with buffered scalar draws.

    ``below(n)`` is ``floor(u * n)`` of one uniform draw (bias below n / 2**53).
    """

    _BLOCK = 256

    def __init__(self, generator: np.random.Generator):
        self._gen = generator
        self._buffer: list[float] = []
        self._pos = 0

    @classmethod
    def seeded(cls, seed: int) -> DefaultStream:
        return cls(np.random.Generator(np.random.PCG64(seed)))

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> DefaultStream:
        bit = np.random.PCG64()
        bit.state = state["pcg64"]
        return cls(np.random.Generator(bit))

    def random(self) -> float:
        if self._pos >= len(self._buffer):
            self._buffer = self._gen.random(self._BLOCK).tolist()
            self._pos = 0
        value = self._buffer[self._pos]
        self._pos += 1
        return value

    def below(self, n: int) -> int:
        if n <= 1:
            if n == 1:
                return 0
            raise ValueError(f"below({n}): n must be at least 1")
        return min(int(self.random() * n), n - 1)

    def uniforms(self, count: int) -> np.ndarray:
        return self._gen.random(count)

    def boundary(self) -> None:
        """End of a generation: drop buffered draws so that :meth:`state` is complete."""
        self._buffer = []
        self._pos = 0

    def state(self) -> dict[str, Any]:
        """JSON state; call only at a boundary (buffered draws are not part of it)."""
        if self._pos < len(self._buffer):
            raise RuntimeError("stream state taken between generation boundaries")
        return {"kind": "pcg64", "pcg64": self._gen.bit_generator.state}


class LegacyStream:
    """The original evolution server's generator: numpy's legacy ``RandomState`` (MT19937).

    The primitives are those of arrowbot-replay.md section 1: ``random()`` is U (two 32-bit
    words), ``below(n)`` is R(n) (masked rejection sampling; R(1) consumes nothing), and
    ``uniforms(k)`` is k draws of U. ``RandomState`` computes exactly these; nothing is
    buffered, so the state is complete at any moment.
    """

    def __init__(self, state: np.random.RandomState):
        self._rs = state

    @classmethod
    def seeded(cls, seed: int) -> LegacyStream:
        if not 0 <= seed < 2**32:
            raise ParamError("experiment.seeds", "seeds below 2**32 in evs-legacy mode", seed)
        return cls(np.random.RandomState(seed))

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> LegacyStream:
        rs = np.random.RandomState()
        rs.set_state(
            (
                "MT19937",
                np.array(state["key"], dtype=np.uint32),
                int(state["pos"]),
                int(state["has_gauss"]),
                float(state["gauss"]),
            )
        )
        return cls(rs)

    def random(self) -> float:
        return float(self._rs.random_sample())

    def below(self, n: int) -> int:
        if n < 1:
            raise ValueError(f"below({n}): n must be at least 1")
        return int(self._rs.randint(0, n))

    def uniforms(self, count: int) -> np.ndarray:
        return np.asarray(self._rs.random_sample(count), dtype=np.float64)

    def boundary(self) -> None:
        """Nothing to do: the legacy stream buffers nothing."""

    def state(self) -> dict[str, Any]:
        _name, key, pos, has_gauss, gauss = self._rs.get_state(legacy=True)
        return {
            "kind": "mt19937",
            "key": [int(v) for v in key],
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        }


Stream = DefaultStream | LegacyStream
"""Either kind of run stream."""


def make_stream(mode: str, seed: int) -> Stream:
    """A fresh stream for RNG ``mode`` seeded with the run seed."""
    if mode == "default":
        return DefaultStream.seeded(seed)
    if mode == "evs-legacy":
        return LegacyStream.seeded(seed)
    raise ParamError("experiment.rng", "one of " + ", ".join(f'"{m}"' for m in RNG_MODES), mode)


def restore_stream(state: dict[str, Any]) -> Stream:
    """The stream whose ``state()`` was ``state``."""
    if state.get("kind") == "pcg64":
        return DefaultStream.from_state(state)
    if state.get("kind") == "mt19937":
        return LegacyStream.from_state(state)
    raise ValueError(f"unknown random stream state kind {state.get('kind')!r}")

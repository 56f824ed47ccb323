"""The original server's random primitives on raw MT19937 words (arrowbot-replay.md section 1),
written independently of evoplat's stream, for golden tests of the legacy draw sequences."""

from __future__ import annotations

import numpy as np


class Words:
    """MT19937 words straight from the generator, and the spec's primitives built on them
    (arrowbot-replay.md section 1), written independently of evoplat's stream."""

    def __init__(self, seed: int):
        _, key, pos, _, _ = np.random.RandomState(seed).get_state(legacy=True)
        self.bits = np.random.MT19937()
        self.bits.state = {"bit_generator": "MT19937", "state": {"key": key, "pos": pos}}

    def w(self) -> int:
        return int(self.bits.random_raw()) & 0xFFFFFFFF

    def u(self) -> float:
        a = self.w() >> 5
        b = self.w() >> 6
        return (a * 67108864 + b) / 9007199254740992

    def r(self, n: int) -> int:
        if n == 1:
            return 0
        mask = 1
        while mask < n - 1:
            mask = (mask << 1) | 1
        while True:
            v = self.w() & mask
            if v <= n - 1:
                return v

    def t(self) -> int:
        return -1 + self.r(3)

    def s(self) -> int:
        return [-1, 1][self.r(2)]

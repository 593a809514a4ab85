"""Per-arena random streams, drawn in chunks so that a step costs no Python loop over arenas.

Arena b of a batch draws from its own ``numpy.random.Generator`` seeded with ``seeds[b]``, so a
run depends only on its own seed, never on which other runs share its batch.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class ArenaUniforms:
    """Uniforms in [0, 1): ``next()`` returns an array (B, *per_step), arena b from ``seeds[b]``."""

    def __init__(self, seeds: Sequence[int], per_step: tuple[int, ...], chunk: int = 64, salt: int = 0):
        self._rngs = [np.random.default_rng([int(s), salt]) for s in seeds]
        self._shape = (chunk, *per_step)
        self._chunk = chunk
        self._i = chunk
        self._buf: np.ndarray | None = None

    def next(self) -> np.ndarray:
        if self._i == self._chunk:
            self._buf = np.stack([r.random(self._shape) for r in self._rngs], 1)  # (chunk, B, ...)
            self._i = 0
        out = self._buf[self._i]
        self._i += 1
        return out
